"""The model registry: a real SQLite file (WAL) and checkpoint files under a data folder."""

from __future__ import annotations

import sqlite3
from contextlib import closing
from pathlib import Path

import pytest

from services.planner.registry import Entry, ModelRegistry, RegistryError, entry_id

RECIPE = {"settings": {"n_envs": 4, "num_iters": 20_000}, "warm_start": None}


class Clock:
    """A settable clock, so "latest" does not depend on the wall clock's resolution."""

    def __init__(self) -> None:
        self.t = 1_000.0

    def __call__(self) -> float:
        self.t += 1.0
        return self.t


def test_round_trip_and_reopen(tmp_path: Path) -> None:
    clock = Clock()
    with ModelRegistry(tmp_path, clock) as reg:
        assert reg.journal_mode == "wal"
        assert reg.latest("cantilever") is None and reg.entries() == []
        a = reg.register("cantilever", RECIPE, 0, 1024, 2.9, {"coverage": 1.0}, b"PK-a")
        b = reg.register("cantilever", RECIPE, 1, 2048, 4.1, {"coverage": 1.0}, b"PK-b")
        c = reg.register(
            "box", RECIPE, 0, 1024, 3.4, {"coverage": 1.0, "stop": "complete"}, b"PK-c"
        )
        assert len({a, b, c}) == 3
        latest = reg.latest("cantilever")
        assert isinstance(latest, Entry) and latest.entry_id == b
        assert latest.checkpoint() == b"PK-b" and latest.steps == 2048 and latest.seed == 1
        assert latest.recipe == RECIPE
        assert latest.checkpoint_path == tmp_path / "planner" / "models" / "cantilever" / f"{b}.zip"
        assert [e.entry_id for e in reg.entries("cantilever")] == [a, b]
        assert {e.structure for e in reg.entries()} == {"cantilever", "box"}
    assert (tmp_path / "planner" / "models.sqlite").is_file()
    with closing(sqlite3.connect(tmp_path / "planner" / "models.sqlite")) as db:
        assert db.execute("SELECT COUNT(*) FROM models").fetchone()[0] == 3
    with ModelRegistry(tmp_path, clock) as reg:
        assert len(reg.entries()) == 3
        entry = reg.get(c)
        assert entry is not None and entry.result == {"coverage": 1.0, "stop": "complete"}
        assert entry.checkpoint() == b"PK-c"


def test_reregistering_replaces_the_entry(tmp_path: Path) -> None:
    with ModelRegistry(tmp_path, Clock()) as reg:
        first = reg.register("arch", RECIPE, 3, 1024, 5.0, {"coverage": 0.9}, b"old")
        again = reg.register("arch", RECIPE, 3, 4096, 9.0, {"coverage": 1.0}, b"new")
        assert first == again == entry_id("arch", RECIPE, 3)
        (entry,) = reg.entries("arch")
        assert entry.steps == 4096 and entry.result == {"coverage": 1.0}
        assert entry.checkpoint() == b"new"
        other = reg.register("arch", {**RECIPE, "warm_start": "cantilever"}, 3, 1, 1.0, {}, b"x")
        assert other != first and len(reg.entries("arch")) == 2


def test_unsafe_structure_names_are_refused(tmp_path: Path) -> None:
    with ModelRegistry(tmp_path) as reg, pytest.raises(RegistryError):
        reg.register("../escape", RECIPE, 0, 1, 1.0, {}, b"x")


def test_a_foreign_schema_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "planner" / "models.sqlite"
    path.parent.mkdir(parents=True)
    with closing(sqlite3.connect(path)) as db:
        db.execute("PRAGMA user_version=99")
        db.commit()
    with pytest.raises(RegistryError):
        ModelRegistry(tmp_path)
