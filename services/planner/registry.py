"""The planner's model registry: trained policies under a site's data folder.

Layout, next to the job store (``<data_dir>/<service>/...``, ARCHITECTURE.md, Long work)::

    <data_dir>/planner/models.sqlite                         one row per entry (WAL mode)
    <data_dir>/planner/models/<structure>/<entry_id>.zip      the SB3 checkpoint of that entry

An entry is keyed by (structure, recipe, seed): registering the same triple again replaces the
row and its checkpoint file, so a retrained policy never leaves a stale twin. The recipe is the
dict that says how the policy was trained (settings, warm start, target hash); it is stored as
canonical JSON and hashed into the entry id. The checkpoint file is written first (atomically,
through a temporary file) and the row second, so a row never points at a missing file.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from proto.sqlite import open_store

SERVICE_DIR: Final[str] = "planner"
"""The planner's folder under a site's data folder."""

DB_FILE_NAME: Final[str] = "models.sqlite"
"""``<data_dir>/planner/models.sqlite``."""

MODELS_DIR: Final[str] = "models"
"""``<data_dir>/planner/models/<structure>/<entry_id>.zip``."""

SCHEMA_VERSION: Final[int] = 1
"""``PRAGMA user_version`` this code writes; another version is refused."""


ENTRY_HASH_HEX: Final[int] = 16
"""Hex digits of the (structure, recipe, seed) SHA-256 kept in an entry id."""

_SAFE_NAME: Final[re.Pattern[str]] = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")

_SCHEMA: Final[str] = """
CREATE TABLE IF NOT EXISTS models (
    entry_id        TEXT PRIMARY KEY,
    structure       TEXT NOT NULL,
    recipe          TEXT NOT NULL,
    seed            INTEGER NOT NULL,
    steps           INTEGER NOT NULL,
    wall_s          REAL NOT NULL,
    result          TEXT NOT NULL,
    checkpoint      TEXT NOT NULL,
    created_unix_s  REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS models_by_structure ON models (structure, created_unix_s);
"""


class RegistryError(RuntimeError):
    """The registry file is unusable (wrong schema, refused WAL) or a name is unsafe."""


@dataclass(frozen=True)
class Entry:
    """One registered policy. ``checkpoint_path`` is the SB3 zip; ``steps`` the PPO env steps
    and ``wall_s`` the training seconds it cost; ``result`` what the run reported (coverage,
    stop, ...); ``created_unix_s`` when it was (last) registered."""

    entry_id: str
    structure: str
    recipe: dict[str, Any]
    seed: int
    steps: int
    wall_s: float
    result: dict[str, Any]
    checkpoint_path: Path
    created_unix_s: float

    def checkpoint(self) -> bytes:
        """The checkpoint's bytes (a ``warm_start`` for ``learn.train_patch``)."""
        return self.checkpoint_path.read_bytes()


def canonical_json(value: dict[str, Any]) -> str:
    """Sorted-key compact JSON, so equal recipes hash and compare equal."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)


def entry_id(structure: str, recipe: dict[str, Any], seed: int) -> str:
    """The id of the (structure, recipe, seed) entry: ``<structure>-<16 hex>``."""
    key = canonical_json({"structure": structure, "recipe": recipe, "seed": seed})
    return f"{structure}-{hashlib.sha256(key.encode()).hexdigest()[:ENTRY_HASH_HEX]}"


class ModelRegistry:
    """Trained policies of one site: a SQLite index plus one checkpoint file per entry."""

    def __init__(self, data_dir: Path, clock: Callable[[], float] = time.time) -> None:
        self.root = Path(data_dir) / SERVICE_DIR
        self.path = self.root / DB_FILE_NAME
        self.models_dir = self.root / MODELS_DIR
        self._clock = clock
        self._lock = threading.Lock()
        self._db = open_store(self.path, _SCHEMA, SCHEMA_VERSION, "registry", RegistryError)

    @property
    def journal_mode(self) -> str:
        with self._lock:
            return str(self._db.execute("PRAGMA journal_mode").fetchone()[0]).lower()

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def __enter__(self) -> ModelRegistry:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def register(
        self,
        structure: str,
        recipe: dict[str, Any],
        seed: int,
        steps: int,
        wall_s: float,
        result: dict[str, Any],
        checkpoint: bytes,
    ) -> str:
        """Store a trained policy; replaces the entry of the same (structure, recipe, seed).
        Returns the entry id."""
        if not _SAFE_NAME.match(structure):
            raise RegistryError(f"structure name {structure!r} is not a safe folder name")
        eid = entry_id(structure, recipe, seed)
        folder = self.models_dir / structure
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{eid}.zip"
        tmp = path.with_suffix(".zip.tmp")
        tmp.write_bytes(checkpoint)
        os.replace(tmp, path)
        row = (
            eid,
            structure,
            canonical_json(recipe),
            int(seed),
            int(steps),
            float(wall_s),
            canonical_json(result),
            str(path.relative_to(self.root)),
            self._clock(),
        )
        with self._lock:
            self._db.execute(
                "INSERT OR REPLACE INTO models (entry_id, structure, recipe, seed, steps, wall_s,"
                " result, checkpoint, created_unix_s) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                row,
            )
        return eid

    def get(self, eid: str) -> Entry | None:
        """The entry of this id, or None."""
        with self._lock:
            row = self._db.execute(f"{_SELECT} WHERE entry_id = ?", (eid,)).fetchone()
        return None if row is None else self._entry(row)

    def latest(self, structure: str) -> Entry | None:
        """The most recently registered entry of ``structure``, or None."""
        with self._lock:
            row = self._db.execute(
                f"{_SELECT} WHERE structure = ? ORDER BY created_unix_s DESC, rowid DESC LIMIT 1",
                (structure,),
            ).fetchone()
        return None if row is None else self._entry(row)

    def entries(self, structure: str | None = None) -> list[Entry]:
        """Every entry (of one structure, if given), oldest first."""
        with self._lock:
            if structure is None:
                rows = self._db.execute(f"{_SELECT} ORDER BY created_unix_s, rowid").fetchall()
            else:
                rows = self._db.execute(
                    f"{_SELECT} WHERE structure = ? ORDER BY created_unix_s, rowid",
                    (structure,),
                ).fetchall()
        return [self._entry(r) for r in rows]

    def _entry(self, row: tuple[Any, ...]) -> Entry:
        eid, structure, recipe, seed, steps, wall_s, result, checkpoint, created = row
        return Entry(
            entry_id=eid,
            structure=structure,
            recipe=json.loads(recipe),
            seed=int(seed),
            steps=int(steps),
            wall_s=float(wall_s),
            result=json.loads(result),
            checkpoint_path=self.root / checkpoint,
            created_unix_s=float(created),
        )


_SELECT: Final[str] = (
    "SELECT entry_id, structure, recipe, seed, steps, wall_s, result, checkpoint, created_unix_s"
    " FROM models"
)
