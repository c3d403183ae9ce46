"""The one way a LatticeTwin store opens its SQLite file (ARCHITECTURE.md, Long work).

Job stores and the model registry share it: WAL mode (checked, not assumed), autocommit, one
connection usable from the service's threads behind the caller's lock, a schema version in
``PRAGMA user_version`` that a newer or foreign file fails on rather than being overwritten.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Final

BUSY_TIMEOUT_S: Final[float] = 5.0
"""How long a write waits for another connection's lock before failing."""


def open_store(
    path: Path, schema_sql: str, version: int, what: str, error: type[Exception]
) -> sqlite3.Connection:
    """Open (creating) ``path`` in WAL mode with ``schema_sql`` at schema ``version``; raises
    ``error`` (closing the file) when SQLite refuses WAL or the file holds another schema.
    ``what`` names the file in messages ("store", "registry")."""
    path.parent.mkdir(parents=True, exist_ok=True)
    db = sqlite3.connect(
        path, timeout=BUSY_TIMEOUT_S, isolation_level=None, check_same_thread=False
    )
    try:
        mode = db.execute("PRAGMA journal_mode=WAL").fetchone()[0]
        if str(mode).lower() != "wal":
            raise error(f"{path}: SQLite refused WAL mode (got {mode!r})")
        db.execute("PRAGMA synchronous=NORMAL")
        found = int(db.execute("PRAGMA user_version").fetchone()[0])
        if found not in (0, version):
            raise error(f"{path}: {what} schema {found}, not {version}")
        db.executescript(schema_sql)
        db.execute(f"PRAGMA user_version={version}")
    except BaseException:
        db.close()
        raise
    return db
