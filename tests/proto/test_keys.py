"""Key expressions: the layout of ARCHITECTURE.md, validated chunks."""

from __future__ import annotations

import pytest

from proto import keys


def test_layout() -> None:
    assert keys.rpc("s1", "voxeliser", "voxelise") == "lt/s1/@v1/voxeliser/rpc/voxelise"
    assert keys.evt("s1", "twin", "robot", "r1") == "lt/s1/@v1/twin/evt/robot/r1"
    assert keys.evt_any("s1", "twin", "robots") == "lt/s1/@v1/twin/evt/robots/*"
    assert keys.alive("s1", "planner", "h-1") == "lt/s1/@v1/@alive/planner/h-1"
    assert keys.alive_all("s1") == "lt/s1/@v1/@alive/**"
    assert keys.job("s1", "abc", "progress") == "lt/s1/@v1/jobs/abc/progress"
    assert keys.parse_alive(keys.alive("s1", "twin", "x")) == ("s1", "twin", "x")


@pytest.mark.parametrize("bad", ["", "a/b", "*", "a*", "@x", "a b", "$*"])
def test_reserved_characters_are_refused(bad: str) -> None:
    with pytest.raises(keys.KeyExprError):
        keys.rpc(bad, "voxeliser", "voxelise")
    with pytest.raises(keys.KeyExprError):
        keys.rpc("s1", "voxeliser", bad)


def test_parse_alive_refuses_other_keys() -> None:
    with pytest.raises(keys.KeyExprError):
        keys.parse_alive("lt/s1/@v1/voxeliser/rpc/voxelise")
