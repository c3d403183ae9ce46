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

    def load_map(_blocks: object, wanted: object) -> tuple[np.ndarray, np.ndarray]:
        cells = np.array(sorted(top & set(wanted)), dtype=np.int64)  # type: ignore[call-overload]
        return cells, np.full(len(cells), limit_n)

    asked: list[list[tuple[tuple[int, int, int], float]]] = []

    def stands(_blocks: object, loads: list[tuple[tuple[int, int, int], float]]) -> bool:
        asked.append(list(loads))
        return False

    judge, counts = stability_judge(load_map, stands)
    here, there = stance(2, j=0), stance(2, j=2)
    assert judge(blocks, [here]) is None and counts["by_map"] == 1
    assert judge(blocks, [here], [[there]]) == 0  # together: exact, and it does not stand
    assert counts == {"by_map": 1, "exact": 1, "rejected": 1, "mapped_cells": 8}
    assert len(asked[0]) == 8 and sum(f for _, f in asked[0]) == pytest.approx(8 * share_n)


def test_the_load_map_is_asked_only_for_the_cells_the_checks_load_once_a_state() -> None:
    """A wide deck: the first check maps the four cells under its feet, a second check on the
    same state only the cells it adds, and the next state starts afresh."""
    top = {(i, j, 0) for i in range(8) for j in range(8)}
    blocks = [("deck", tuple(sorted(top)))]
    calls: list[set[tuple[int, int, int]]] = []

    def load_map(
        state: list[tuple[str, tuple[tuple[int, int, int], ...]]],
        wanted: list[tuple[int, int, int]],
    ) -> tuple[np.ndarray, ...]:
        calls.append(set(wanted))
        built = {c for _, cs in state for c in cs}
        tops = {(i, j, k) for i, j, k in built if (i, j, k + 1) not in built}
        cells = np.array(sorted(tops & set(wanted)), dtype=np.int64).reshape(-1, 3)
        return cells, np.full(len(cells), 1e4)

    judge, counts = stability_judge(load_map, lambda _b, _l: True)
    assert judge(blocks, [stance(2, j=0)]) is None
    assert judge(blocks, [stance(2, j=0), stance(2, j=2)]) is None
    assert calls == [
        {(i, j, 0) for i in (0, 1) for j in (0, 1)},
        {(i, j, 0) for i in (0, 1) for j in (2, 3)},
    ]
    grown = [*blocks, ("plate", ((0, 0, 1), (0, 1, 1), (1, 0, 1), (1, 1, 1)))]
    assert judge(grown, [stance(4, j=0)]) is None
    assert calls[-1] == {(i, j, 1) for i in (0, 1) for j in (0, 1)}
    assert counts["mapped_cells"] == 12 and counts["by_map"] == 4 and counts["exact"] == 0
