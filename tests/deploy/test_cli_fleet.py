"""``latticetwin fleet build --column-at``: a robot's climb column placed by hand (§5.1.2)."""

from __future__ import annotations

import pytest

from deploy.cli_common import CliError
from deploy.cli_fleet import _columns
from proto.fleet import ColumnPlacement


def test_a_column_is_given_as_robot_corner_and_face() -> None:
    assert _columns(["1=4,-2,+y", "0=0,0"]) == [
        ColumnPlacement(robot=1, origin_cells=(4, -2), face="+y"),
        ColumnPlacement(robot=0, origin_cells=(0, 0), face="-x"),
    ]


@pytest.mark.parametrize("bad", ["1=4", "x=1,2", "1=1,2,up", "1=1,2,+x,3"])
def test_a_malformed_column_is_a_clear_error(bad: str) -> None:
    with pytest.raises(CliError, match="ROBOT=I,J"):
        _columns([bad])
