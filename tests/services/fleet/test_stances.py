"""The loads a stance puts on the structure it stands on (§3.1.5's robot as point loads)."""

from __future__ import annotations

import pytest

from proto.lattice import GRAVITY_M_PER_S2, ROBOT_MASS_KG
from proto.twin import FootState, StanceState
from services.fleet.stances import foot_loads


def stance(h: int, j: int = 0) -> StanceState:
    return StanceState(
        feet=[
            FootState(i=0, j=j, h_half_voxels=h, yaw_quarter_turns=0),
            FootState(i=1, j=j, h_half_voxels=h, yaw_quarter_turns=0),
        ],
        heading_quarter_turns=0,
        moving=0,
    )


def test_a_stance_on_the_structure_puts_its_weight_on_the_four_cells_under_its_feet() -> None:
    top = {(i, j, 0) for i in range(2) for j in range(2)}
    loads = foot_loads(stance(2), top)
    assert {c for c, _ in loads} == top
    assert sum(f for _, f in loads) == pytest.approx(ROBOT_MASS_KG * GRAVITY_M_PER_S2)


def test_a_foot_beside_the_structure_loads_only_what_the_structure_holds() -> None:
    half = {(0, 0, 0), (0, 1, 0)}  # only the back foot's stripe is built
    loads = foot_loads(stance(2), half)
    assert {c for c, _ in loads} == half
    assert foot_loads(stance(0), half) == []  # on the ground: nothing on the structure
