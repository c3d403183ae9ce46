"""The buildability checker (§3.3.1): YES for a planned cantilever, and each cause at its step.

The stability verdicts come from the stability package's pure ``certify`` through a small
adapter, the oracle the planner service will reach over the bus."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest
from numpy.typing import NDArray

from proto.catalog import placement_cells
from services.planner.buildability import (
    CertifyOutcome,
    RobotSetup,
    Stance,
    check_buildability,
    robot_stances,
)
from services.planner.search import search_plan
from services.planner.state import workspace
from services.stability.certify import certify
from services.stability.types import Block, RobotStance


def pure_oracle(
    blocks: Sequence[tuple[str, NDArray[np.int64]]], stances: Sequence[Sequence[Stance]]
) -> CertifyOutcome:
    report = certify(
        [Block(block_id, cells) for block_id, cells in blocks],
        [[RobotStance(s.feet_cells, mass_kg=s.mass_kg) for s in step] for step in stances],
    )
    failing = tuple(b.block_id for b in report.first_failing)
    return CertifyOutcome(report.all_stand, report.first_failing_step, failing, report.total_s)


def planned_cantilever() -> list[NDArray[np.int64]]:
    required = np.zeros((16, 16, 16), dtype=bool)
    required[0:2, 0:4, 0:6] = True
    required[0:6, 0:4, 6:8] = True
    ws = workspace(required)
    result = search_plan(ws)
    assert result.complete
    return [ws.table.cells_xyz(i) for i in result.placements]


def corbel(step_cells: int, courses: int) -> list[NDArray[np.int64]]:
    """A 2x2 on the ground and 2x4 blocks (long along x), each one course up and
    ``step_cells`` further out than the one below: a cantilever grown from a 1-block column."""
    steps = [placement_cells("2x2", 0, (0, 0, 0))]
    steps += [placement_cells("2x4", 1, (step_cells * k, 0, 1 + k)) for k in range(courses)]
    return steps


@pytest.mark.parametrize("mode", ["none", "nearest_top"])
def test_planned_cantilever_is_buildable(mode: str) -> None:
    steps = planned_cantilever()
    report = check_buildability(steps, pure_oracle, RobotSetup(mode=mode))  # type: ignore[arg-type]
    assert report.buildable, report
    assert report.cause is None and report.first_failing_step is None
    assert report.steps_checked == len(steps)
    assert report.solve_s > 0


def test_robot_stands_on_top_cells_next_to_the_block() -> None:
    steps = planned_cantilever()
    stances = robot_stances(steps, RobotSetup())
    filled: set[tuple[int, int, int]] = set()
    for cells, standing in zip(steps, stances, strict=True):
        if int(cells[:, 2].min()) == 0:
            assert standing == []  # first layer: the robot is on the ground
        for stance in standing:
            feet = np.concatenate(stance.feet_cells)
            assert feet.shape == (4, 3)
            for x, y, z in feet.tolist():
                assert (x, y, z) in filled  # on the prefix
                assert not any((x, y, zz) in filled for zz in range(z + 1, z + 20))  # a top cell
            assert not {tuple(c) for c in feet[:, :2].tolist()} & {
                tuple(c) for c in cells[:, :2].tolist()
            }  # never under the block it places
        filled |= {(int(a), int(b), int(c)) for a, b, c in cells}
    assert any(stances), "a robot stands on the structure for the upper blocks"


def test_block_placed_under_another_is_blocked_from_above() -> None:
    steps = [
        placement_cells("2x2", 0, (0, 0, 0)),
        placement_cells("2x4", 0, (0, 0, 1)),  # overhangs y = 2..3
        placement_cells("2x2", 0, (0, 2, 0)),  # would slide in under the overhang
    ]
    report = check_buildability(steps, pure_oracle)
    assert not report.buildable
    assert (report.first_failing_step, report.cause) == (2, "blocked_from_above")


def test_floating_block_is_unseated() -> None:
    steps = [placement_cells("2x2", 0, (0, 0, 0)), placement_cells("2x2", 0, (4, 0, 1))]
    report = check_buildability(steps, pure_oracle)
    assert (report.first_failing_step, report.cause) == (1, "unseated")
    assert check_buildability(steps[1:], pure_oracle).cause == "unseated"


def test_overlap() -> None:
    steps = [placement_cells("2x4", 0, (0, 0, 0)), placement_cells("2x2", 0, (1, 1, 0))]
    report = check_buildability(steps, pure_oracle)
    assert (report.first_failing_step, report.cause) == (1, "overlap")


def test_cantilever_that_tips_fails_unstable_at_the_step_it_tips() -> None:
    steps = corbel(step_cells=3, courses=10)
    report = check_buildability(steps, pure_oracle, RobotSetup(mode="none"))
    assert not report.buildable and report.cause == "unstable"
    s = report.first_failing_step
    assert s is not None and 2 < s < len(steps)
    assert report.failing_block_ids
    # the prefix before it stands, the prefix up to it does not (each checked on its own)
    assert check_buildability(steps[:s], pure_oracle, RobotSetup(mode="none")).buildable
    assert not check_buildability(steps[: s + 1], pure_oracle, RobotSetup(mode="none")).buildable


def test_stability_failure_before_a_geometric_one_is_reported_first() -> None:
    steps = corbel(step_cells=3, courses=10)
    floating = placement_cells("2x2", 0, (40, 40, 5))
    report = check_buildability([*steps, floating], pure_oracle, RobotSetup(mode="none"))
    assert report.cause == "unstable"


def test_robot_weight_makes_a_standing_corbel_fail() -> None:
    steps = [placement_cells("2x2", 0, (0, 0, 0)), placement_cells("2x2", 0, (0, 0, 1))]
    steps += [placement_cells("2x4", 1, (2 * k, 0, 2 + k)) for k in range(8)]
    assert check_buildability(steps, pure_oracle, RobotSetup(mode="none")).buildable
    loaded = check_buildability(steps, pure_oracle, RobotSetup())
    assert loaded.cause == "unstable"
