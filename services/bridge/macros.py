"""The macro table (§5.3.2's ``gen_macros.py``) and what each twin or fleet event sends.

The table is generated from the twin's validated clip library (its ``macros`` procedure), never
kept by hand: a macro is one clip's 22 keyframe poses and its move time, keyed like the clip by
(action, payload, parity, entry split). It is cached in the bridge's data folder as
``macros-<model hash>.msgpack`` (the same file the emulator, or a robot's flashing tool, loads)
and refreshed when the twin's library key changes.

**Event to command.** A ``RobotEvent`` names the action and the stance it left the robot in; the
clip variant comes from the stance *before* it (the robot's previous event): parity "a" when
``moving`` is 1 (foot_a planted, ``clip_validation``'s convention), else "b"; the entry split is
the moving foot's height above the planted one; the payload is "carrying" on a walk, "empty" on
a return or step-on. Pickups and placement gestures are not locomotion macros, and the event
carries no joint poses for them, so each is reported as ``no_macro`` with its reason, per action.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Final

from proto import codec
from proto.bridge import MacroCommand
from proto.errors import DecodeError
from proto.twin import MacroPoses, MacrosReply, RobotEvent, StanceState

MacroKey = tuple[str, str, str, int]
"""(action, payload, parity, entry split)."""

LOCOMOTION_KINDS: Final[dict[str, str]] = {
    "walk": "carrying",
    "return": "empty",
    "step_on": "empty",
}
"""Event kinds that are catalog actions, with the payload their clips are compiled for."""

CACHE_PREFIX: Final[str] = "macros-"
HASH_CHARS_IN_NAME: Final[int] = 16


def key_of(command: MacroCommand) -> MacroKey:
    return (command.action, command.payload, command.parity, command.entry_split_half)


@dataclass(frozen=True)
class NoMacro:
    """An event that cannot be mirrored: its action and why (reported, never skipped)."""

    action: str
    reason: str


class MacroTable:
    """The twin's macros, looked up by clip key."""

    def __init__(self, reply: MacrosReply, from_cache: bool = False) -> None:
        self.reply = reply
        self.from_cache = from_cache
        self._macros: dict[MacroKey, MacroPoses] = {
            (m.action, m.payload, m.parity, m.entry_split_half): m for m in reply.macros
        }
        self._missing: dict[MacroKey, str] = {
            (m.action, m.payload, m.parity, m.entry_split_half): m.reason for m in reply.missing
        }

    @property
    def tag(self) -> str:
        """A short name of the table (its library key's head), what a robot reports holding."""
        return self.reply.library_key[:HASH_CHARS_IN_NAME]

    def __len__(self) -> int:
        return len(self._macros)

    def get(self, command: MacroCommand) -> MacroPoses | None:
        return self._macros.get(key_of(command))

    def why_missing(self, command: MacroCommand) -> str:
        key = key_of(command)
        if key in self._missing:
            return f"its clip failed validation: {self._missing[key]}"
        if command.action not in self.reply.actions:
            return "not a catalog action"
        return "no clip of this variant in the library"

    def missing_names(self) -> list[str]:
        """Every variant without a macro, named."""
        return [f"{a} ({p}, {q}, split {s}): {r}" for (a, p, q, s), r in self._missing.items()]


def cache_path(folder: Path, model_hash: str) -> Path:
    return folder / f"{CACHE_PREFIX}{model_hash[:HASH_CHARS_IN_NAME]}.msgpack"


def save_table(folder: Path, reply: MacrosReply) -> Path:
    """Write the table (atomically) under its model hash; returns the file."""
    folder.mkdir(parents=True, exist_ok=True)
    path = cache_path(folder, reply.model_hash)
    scratch = path.with_suffix(".tmp")
    scratch.write_bytes(codec.encode(reply))
    scratch.replace(path)
    return path


def load_table_file(path: Path) -> MacrosReply:
    """A table written by ``save_table``; raises DecodeError or OSError."""
    return codec.decode(path.read_bytes(), MacrosReply)


def load_cached(folder: Path) -> MacrosReply | None:
    """The newest cached table in ``folder``, or None (unreadable files are passed over)."""
    files = sorted(folder.glob(f"{CACHE_PREFIX}*.msgpack"), key=lambda p: p.stat().st_mtime)
    for path in reversed(files):
        try:
            return load_table_file(path)
        except (OSError, DecodeError):
            continue
    return None


def parity_of(before: StanceState) -> str:
    """The clip parity of the next action from a stance: "a" when foot_a (``feet[0]``) is
    planted, i.e. ``moving`` is 1."""
    return "a" if before.moving == 1 else "b"


def split_of(before: StanceState) -> int:
    """Height of the moving foot above the planted one, half-voxels (the clip's entry split)."""
    moving = before.feet[before.moving].h_half_voxels
    planted = before.feet[1 - before.moving].h_half_voxels
    return moving - planted


class Translator:
    """Turns one robot's events into macro commands; remembers the stance each one left."""

    def __init__(self) -> None:
        self._before: StanceState | None = None

    def command(self, event: RobotEvent, table: MacroTable | None) -> MacroCommand | NoMacro:
        before, self._before = self._before, event.stance
        payload = LOCOMOTION_KINDS.get(event.kind)
        if payload is None:
            return NoMacro(
                event.action,
                f"a {event.kind} gesture is not a locomotion macro and the event carries no "
                "joint poses for it",
            )
        if before is None:
            return NoMacro(event.action, "the stance before it is unknown (earlier events unseen)")
        split = split_of(before)
        if not -2 <= split <= 2:
            return NoMacro(event.action, f"entry split {split} half-voxels is outside the catalog")
        command = MacroCommand(
            action=event.action,
            payload="carrying" if payload == "carrying" else "empty",
            parity="a" if parity_of(before) == "a" else "b",
            entry_split_half=split,
        )
        if table is None:
            return NoMacro(event.action, "no macro table yet (the twin has not answered macros)")
        if table.get(command) is None:
            return NoMacro(event.action, table.why_missing(command))
        return command
