"""The hardware link (§5.3.2, Figure 5.11): the robot's binary packets and the bridge's calls.

**Packets** cross one WebSocket between the bridge and a robot's ESP32 (or the emulator), one
binary frame each: a header ``<BBIH`` (command byte, I2C address, sequence number, body length)
and a body. The thesis's vocabulary (§5.3.2)::

    bridge -> robot   MACRO     0x10  one gait macro by its action id, with its clip variant
                                      (payload, parity, entry split: the twin's clip key)
                      JOINTS    0x11  five angles, float32, *robot-frame* radians (the bridge
                                      adds the robot's calibration zero), and a move time
                      CMD       0x12  a raw string for the robot's debug parser
                      RESUME    0x13  release a macro paused mid-sequence
    robot -> bridge   PAUSED    0x22  a macro paused (sequence: the command it paused in)
                      RESUMED   0x23  it goes on

and what §7.1 asks for on long runs, which the thesis lacks::

    robot -> bridge   HELLO     0x20  first frame of a connection: the last sequence number
                                      the robot finished (so a reconnect resends exactly the
                                      rest) and the tag of its macro table
                      DONE      0x21  one command finished (sequence: that command), a status
    either way        HEARTBEAT 0x14  a liveness probe, answered in kind

Sequence numbers count commands per robot from 1 within one bridge session (the bridge names
its session in the ``X-LT-Session`` handshake header; a robot that sees a new session forgets
the old numbers). RESUME, HEARTBEAT and HELLO carry sequence 0: they are control, not commands,
and are never queued behind them. The I2C address is the module a packet is for
(``JOINT_ADDRESSES``, θ0-θ4) or ``ROBOT_ADDRESS`` for the whole robot; every packet the
bridge sends today is for the whole robot.

**Calls** of the bridge service (``lt/{site}/@v1/bridge/rpc/...``) and the events it publishes
on ``lt/{site}/@v1/bridge/evt/robots/{robot}``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Annotated, Final, Literal

from pydantic import Field

from proto.messages import Empty, Message
from proto.procedures import Procedure

# -- packets ---------------------------------------------------------------------------------

MACRO: Final[int] = 0x10
JOINTS: Final[int] = 0x11
CMD: Final[int] = 0x12
RESUME: Final[int] = 0x13
HEARTBEAT: Final[int] = 0x14
HELLO: Final[int] = 0x20
DONE: Final[int] = 0x21
PAUSED: Final[int] = 0x22
RESUMED: Final[int] = 0x23

ROBOT_ADDRESS: Final[int] = 0x00
"""I2C address meaning the whole robot (the ESP32 itself)."""

JOINT_ADDRESSES: Final[tuple[int, ...]] = (0x10, 0x11, 0x12, 0x13, 0x14)
"""I2C addresses of the five actuator modules, θ0 yaw to θ4 roll (§2.2)."""

N_JOINTS: Final[int] = 5

HEADER: Final = struct.Struct("<BBIH")
"""command byte, I2C address, sequence number (u32), body length (u16)."""

MAX_BODY_BYTES: Final[int] = 1024
"""Largest body a packet may carry (an action id or a debug string is a few dozen bytes)."""

_MACRO_BODY: Final = struct.Struct("<BBb")
_JOINTS_BODY: Final = struct.Struct("<6f")
_HELLO_BODY: Final = struct.Struct("<I")
_DONE_BODY: Final = struct.Struct("<B")

PAYLOADS: Final[tuple[str, ...]] = ("empty", "carrying")
"""Payload states, in wire order (the twin's clip payloads, §4.3)."""
PARITIES: Final[tuple[str, ...]] = ("a", "b")
"""Parities, in wire order: "a" plants foot_a, "b" foot_b (the twin's clip parity, §4.3)."""

DoneStatus = Literal["done", "unknown_macro", "bad_command"]
DONE_STATUSES: Final[tuple[DoneStatus, ...]] = ("done", "unknown_macro", "bad_command")
"""What a DONE reports, in wire order."""

Payload = Literal["empty", "carrying"]
Parity = Literal["a", "b"]


class PacketError(ValueError):
    """A frame that is not a well-formed packet: wrong length, command, address or body."""


@dataclass(frozen=True)
class MacroPacket:
    seq: int
    action: str
    payload: Payload
    parity: Parity
    entry_split_half: int
    address: int = ROBOT_ADDRESS


@dataclass(frozen=True)
class JointsPacket:
    seq: int
    joint_angles_rad: tuple[float, float, float, float, float]
    """Robot-frame radians: the twin's angles plus the robot's calibration zero."""
    move_time_s: float
    address: int = ROBOT_ADDRESS


@dataclass(frozen=True)
class CmdPacket:
    seq: int
    text: str
    address: int = ROBOT_ADDRESS


@dataclass(frozen=True)
class ControlPacket:
    """RESUME, HEARTBEAT, PAUSED or RESUMED: a command byte and a sequence number only."""

    command: int
    seq: int = 0
    address: int = ROBOT_ADDRESS


@dataclass(frozen=True)
class HelloPacket:
    last_done_seq: int
    table_tag: str = ""
    address: int = ROBOT_ADDRESS


@dataclass(frozen=True)
class DonePacket:
    seq: int
    status: DoneStatus = "done"
    address: int = ROBOT_ADDRESS


Packet = MacroPacket | JointsPacket | CmdPacket | ControlPacket | HelloPacket | DonePacket
CommandPacket = MacroPacket | JointsPacket | CmdPacket
"""The packets that are commands: numbered, queued in order, acknowledged by DONE."""

_CONTROL: Final[frozenset[int]] = frozenset({RESUME, HEARTBEAT, PAUSED, RESUMED})


def _text(body: bytes, what: str) -> str:
    try:
        return body.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise PacketError(f"{what} is not UTF-8") from exc


def encode_packet(packet: Packet) -> bytes:
    """The packet's frame: header and body."""
    if isinstance(packet, MacroPacket):
        command, seq = MACRO, packet.seq
        body = _MACRO_BODY.pack(
            PAYLOADS.index(packet.payload), PARITIES.index(packet.parity), packet.entry_split_half
        ) + packet.action.encode("utf-8")
    elif isinstance(packet, JointsPacket):
        command, seq = JOINTS, packet.seq
        body = _JOINTS_BODY.pack(*packet.joint_angles_rad, packet.move_time_s)
    elif isinstance(packet, CmdPacket):
        command, seq, body = CMD, packet.seq, packet.text.encode("utf-8")
    elif isinstance(packet, ControlPacket):
        if packet.command not in _CONTROL:
            raise PacketError(f"0x{packet.command:02x} is not a control command")
        command, seq, body = packet.command, packet.seq, b""
    elif isinstance(packet, HelloPacket):
        command, seq = HELLO, 0
        body = _HELLO_BODY.pack(packet.last_done_seq) + packet.table_tag.encode("utf-8")
    else:
        command, seq = DONE, packet.seq
        body = _DONE_BODY.pack(DONE_STATUSES.index(packet.status))
    if len(body) > MAX_BODY_BYTES:
        raise PacketError(f"a body of {len(body)} bytes is over {MAX_BODY_BYTES}")
    return HEADER.pack(command, packet.address, seq, len(body)) + body


def decode_packet(frame: bytes | str) -> Packet:
    """Parse one frame; raises PacketError on anything that is not a well-formed packet."""
    if isinstance(frame, str):
        raise PacketError("a text frame: packets are binary")
    if len(frame) < HEADER.size:
        raise PacketError(f"a frame of {len(frame)} bytes is shorter than the header")
    command, address, seq, n = HEADER.unpack_from(frame)
    body = frame[HEADER.size :]
    if len(body) != n:
        raise PacketError(f"the header says {n} body bytes, the frame has {len(body)}")
    if address != ROBOT_ADDRESS and address not in JOINT_ADDRESSES:
        raise PacketError(f"I2C address 0x{address:02x} is no module of the robot")
    if command == MACRO:
        if n <= _MACRO_BODY.size:
            raise PacketError("a MACRO needs a variant and an action id")
        payload, parity, split = _MACRO_BODY.unpack_from(body)
        if payload >= len(PAYLOADS) or parity >= len(PARITIES):
            raise PacketError("a MACRO's payload or parity is out of range")
        return MacroPacket(
            seq,
            _text(body[_MACRO_BODY.size :], "the action id"),
            "carrying" if payload else "empty",
            "b" if parity else "a",
            split,
            address,
        )
    if command == JOINTS:
        if n != _JOINTS_BODY.size:
            raise PacketError(f"a JOINTS body is {_JOINTS_BODY.size} bytes, not {n}")
        *q, move_s = _JOINTS_BODY.unpack(body)
        return JointsPacket(seq, (q[0], q[1], q[2], q[3], q[4]), move_s, address)
    if command == CMD:
        return CmdPacket(seq, _text(body, "a CMD"), address)
    if command in _CONTROL:
        if n:
            raise PacketError(f"control command 0x{command:02x} carries no body")
        return ControlPacket(command, seq, address)
    if command == HELLO:
        if n < _HELLO_BODY.size:
            raise PacketError("a HELLO needs the last done sequence number")
        (last,) = _HELLO_BODY.unpack_from(body)
        return HelloPacket(last, _text(body[_HELLO_BODY.size :], "the table tag"), address)
    if command == DONE:
        if n != _DONE_BODY.size:
            raise PacketError(f"a DONE body is one byte, not {n}")
        (status,) = _DONE_BODY.unpack(body)
        if status >= len(DONE_STATUSES):
            raise PacketError(f"DONE status {status} is unknown")
        return DonePacket(seq, DONE_STATUSES[status], address)
    raise PacketError(f"unknown command byte 0x{command:02x}")


def describe_packet(packet: Packet) -> str:
    """One line naming a packet (what dry-run mode prints beside its bytes)."""
    if isinstance(packet, MacroPacket):
        return (
            f"MACRO #{packet.seq} {packet.action} ({packet.payload}, parity {packet.parity}, "
            f"split {packet.entry_split_half})"
        )
    if isinstance(packet, JointsPacket):
        q = ", ".join(f"{v:.4f}" for v in packet.joint_angles_rad)
        return f"JOINTS #{packet.seq} [{q}] rad in {packet.move_time_s:.2f} s"
    if isinstance(packet, CmdPacket):
        return f"CMD #{packet.seq} {packet.text!r}"
    if isinstance(packet, HelloPacket):
        return f"HELLO last done #{packet.last_done_seq} table {packet.table_tag!r}"
    if isinstance(packet, DonePacket):
        return f"DONE #{packet.seq} {packet.status}"
    names = {RESUME: "RESUME", HEARTBEAT: "HEARTBEAT", PAUSED: "PAUSED", RESUMED: "RESUMED"}
    return f"{names.get(packet.command, hex(packet.command))} #{packet.seq}"


TOKEN_HEADER: Final[str] = "Authorization"
"""Handshake header carrying the robot's token, as ``Bearer <token>``."""

SESSION_HEADER: Final[str] = "X-LT-Session"
"""Handshake header naming the bridge session the sequence numbers belong to."""


# -- calls -----------------------------------------------------------------------------------

RobotName = Annotated[str, Field(pattern=r"^[A-Za-z0-9_.\-]+$", min_length=1, max_length=64)]
"""A robot's name on the bus: one key chunk."""


class MacroCommand(Message):
    """One gait macro by its action id and clip variant (what a MACRO packet carries)."""

    action: str = Field(min_length=1, max_length=64)
    payload: Payload = "empty"
    parity: Parity = "a"
    entry_split_half: int = Field(default=0, ge=-2, le=2)


class LinkRequest(Message):
    """Turn a robot's hardware link on or off, or change it; fields left None keep their value
    (a robot not yet known needs ``url`` and a token). ``twin_robot``: the robot id the twin's
    and the fleet's events name it by (default: the next free id)."""

    robot: RobotName
    url: str | None = None
    token: str | None = Field(default=None, min_length=1)
    hardware: bool | None = None
    dry_run: bool | None = None
    twin_robot: int | None = Field(default=None, ge=0)
    calibration_zero_rad: list[float] | None = Field(default=None, min_length=5, max_length=5)


class RobotRequest(Message):
    robot: RobotName


class DryRunRequest(Message):
    """Dry-run mode on (print every packet instead of sending it) or off."""

    robot: RobotName
    on: bool = True


class SendRequest(Message):
    """Send one command by hand (through the robot's queue, in order): a macro, a pose in
    twin-frame radians (converted against the calibration zero), or a debug string."""

    robot: RobotName
    macro: MacroCommand | None = None
    joint_angles_rad: list[float] | None = Field(default=None, min_length=5, max_length=5)
    move_time_s: float = Field(default=9.0, gt=0.0, le=600.0)
    cmd: str | None = Field(default=None, min_length=1, max_length=256)


Outcome = Literal["sent", "acked", "dry_run", "rejected", "no_macro"]
"""What became of a command (the ``outcome`` label of ``lt_bridge_commands_total``)."""


class SendReply(Message):
    robot: str
    seq: int | None
    outcome: Outcome
    reason: str = ""


class LinkStatus(Message):
    """One robot's link: where, whether connected, its queue, and every command's fate."""

    robot: str
    twin_robot: int
    url: str
    hardware: bool
    dry_run: bool
    connected: bool
    paused: bool
    queue_depth: int
    in_flight: int
    last_seq: int
    last_acked_seq: int
    counts: dict[str, int]
    """Commands by outcome (sent, acked, dry_run, rejected, no_macro)."""
    no_macro: dict[str, int]
    """Actions that had no macro, with how many times each."""
    reconnects: int
    last_error: str
    robot_table_tag: str
    """The macro table the robot said it holds (its HELLO), empty if it named none."""


class MacroTableInfo(Message):
    """The bridge's macro table: from which model, how many macros, which actions lack one."""

    loaded: bool
    model_hash: str
    library_key: str
    macros: int
    actions: int
    missing: list[str]
    from_cache: bool


class BridgeStatus(Message):
    robots: list[LinkStatus]
    macro_table: MacroTableInfo


EventKind = Literal[
    "connected",
    "disconnected",
    "refused",
    "sent",
    "acked",
    "paused",
    "resumed",
    "dry_run",
    "rejected",
    "no_macro",
    "backpressure",
    "bad_packet",
]


class BridgeEvent(Message):
    """What happened on a robot's link. ``latency_s``: an ack's time from the command's
    arrival at the bridge to its DONE; ``source_time_s``: the twin's or fleet's simulated
    time of the command's event."""

    robot: str
    kind: EventKind
    seq: int | None = None
    action: str = ""
    detail: str = ""
    latency_s: float | None = None
    source_time_s: float | None = None
    time_unix_s: float


SERVICE: Final[str] = "bridge"
STATUS: Final = Procedure(SERVICE, "status", Empty, BridgeStatus)
LINK: Final = Procedure(SERVICE, "link", LinkRequest, LinkStatus)
DRY_RUN: Final = Procedure(SERVICE, "dry_run", DryRunRequest, LinkStatus)
RESUME_ROBOT: Final = Procedure(SERVICE, "resume", RobotRequest, LinkStatus)
SEND: Final = Procedure(SERVICE, "send", SendRequest, SendReply)
EVENT_TOPIC: Final[str] = "robots"
"""The bridge's events: ``evt(site, "bridge", "robots", robot)``."""
COMMAND_SOURCES: Final[tuple[str, ...]] = ("twin", "fleet", "studio")
"""Sources whose ``evt/robots/{id}`` RobotEvents the bridge relays: the twin's and the
fleet's builds as they run, and the studio's playback of a build (what the page plays, the
robot does)."""
