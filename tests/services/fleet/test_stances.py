"""The loads a stance puts on the structure it stands on (§3.1.5's robot as point loads)."""

from __future__ import annotations

import numpy as np
import pytest

from proto.lattice import GRAVITY_M_PER_S2, ROBOT_MASS_KG
from proto.twin import FootState, StanceState
from services.fleet.stances import foot_loads, stability_judge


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


def test_other_robots_standing_meanwhile_load_the_same_check() -> None:
    """Alone, a robot's feet use two thirds of what the load map admits; with another robot
    standing meanwhile the convexity rule cannot pass them (4/3), and the exact check gets
    both robots' loads."""
    top = {(i, j, 0) for i in range(2) for j in range(4)}
    blocks = [("b0", tuple(sorted(top)))]
    share_n = ROBOT_MASS_KG * GRAVITY_M_PER_S2 / 4
    limit_n = 6.0 * share_n  # per cell: a robot's four shares sum to 4/6, two robots' to 8/6

    def load_map(_blocks: object) -> tuple[np.ndarray, np.ndarray]:
        cells = np.array(sorted(top), dtype=np.int64)
        return cells, np.full(len(cells), limit_n)

    asked: list[list[tuple[tuple[int, int, int], float]]] = []

    def stands(_blocks: object, loads: list[tuple[tuple[int, int, int], float]]) -> bool:
        asked.append(list(loads))
        return False

    judge, counts = stability_judge(load_map, stands)
    here, there = stance(2, j=0), stance(2, j=2)
    assert judge(blocks, [here]) is None and counts["by_map"] == 1
    assert judge(blocks, [here], [[there]]) == 0  # together: exact, and it does not stand
    assert counts == {"by_map": 1, "exact": 1, "rejected": 1}
    assert len(asked[0]) == 8 and sum(f for _, f in asked[0]) == pytest.approx(8 * share_n)
