"""certify: one HiGHS model grown block by block must agree with a cold solve of every prefix."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from proto.lattice import SNAP_FIT_FRESH_N
from services.stability import highs as highs_module
from services.stability.certify import certify
from services.stability.equilibrium import analyse
from services.stability.examples import cantilever, place, running_bond, stack, staircase
from services.stability.highs import HighsModel, Solution
from services.stability.types import Block, RobotStance, StabilitySettings


def _robot_on(block: Block) -> RobotStance:
    """A robot with two 2x1 feet (along x) on the top of ``block``: one at its low-y edge, one
    at its high-y edge."""
    cells = np.asarray(block.cells)
    top = cells[cells[:, 2] == cells[:, 2].max()]
    low = top[top[:, 1] == top[:, 1].min()]
    high = top[top[:, 1] == top[:, 1].max()]
    low, high = low[np.argsort(low[:, 0])][:2], high[np.argsort(high[:, 0])][-2:]
    return RobotStance(feet_cells=(low, high))


def _corbel() -> list[Block]:
    """Cantilevers built out step by step: a 2x2x2 column, then 2x4 blocks hung off it on both
    sides, then a beam over them."""
    return [
        place("2x2x2", (0, 0, 0), "column"),
        place("2x4", (0, -2, 2), "left", quarter_turns=0),
        place("2x4", (2, 0, 2), "right", quarter_turns=1),
        place("6x2", (-2, 0, 3), "beam"),
    ]


def _leaning_wall(length: int, courses: int, lean: int) -> list[Block]:
    """A running-bond wall whose every course is shifted ``lean`` cells further along +x than
    the one below: it overhangs more with height and fails partway up."""
    return [
        Block(b.block_id, b.cells + np.array([lean * int(b.cells[0, 2]), 0, 0], dtype=np.int64))
        for b in running_bond(length, 2, courses)
    ]


CASES: dict[str, tuple[list[Block], bool, tuple[float, ...]]] = {
    # name: (blocks in build order, a robot on the newest block at every step, T_snap values)
    "staircase": (staircase(), False, (4.0, 20.0, 40.0)),
    "staircase walked": (staircase(), True, (40.0, 400.0)),
    "cantilevers": (cantilever(22) + [], False, (SNAP_FIT_FRESH_N,)),
    "corbel": (_corbel(), True, (8.0, 40.0)),
    "stack": (stack(5), True, (40.0,)),
    "stack built top down": (stack(3)[::-1], False, (40.0,)),
    "wall 240": (running_bond(20, 2, 6), False, (8.0, 40.0)),
    "wall 240 walked": (running_bond(12, 4, 5), True, (40.0,)),
    "slab 384": (running_bond(16, 4, 3, "2x4x2"), False, (40.0,)),
    "leaning wall 320": (_leaning_wall(16, 10, 2), False, (8.0,)),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_warm_and_cold_verdicts_agree_on_every_prefix(name: str) -> None:
    blocks, walked, sweep = CASES[name]
    stances = [[_robot_on(b)] for b in blocks] if walked else []
    for t_snap in sweep:
        settings = StabilitySettings(t_snap_n=t_snap)
        report = certify(blocks, stances, settings)
        assert len(report.steps) == len(blocks)
        for s, step in enumerate(report.steps):
            cold_report = analyse(blocks[: s + 1], stances[s] if stances else (), settings=settings)
            assert step.stable == cold_report.stable, (name, t_snap, s)
            assert step.objective == pytest.approx(cold_report.objective, rel=1e-6, abs=1e-9)
        cold_first = next(
            (
                s
                for s in range(len(blocks))
                if not analyse(
                    blocks[: s + 1], stances[s] if stances else (), settings=settings
                ).stable
            ),
            None,
        )
        assert report.first_failing_step == cold_first
        assert report.all_stand == (cold_first is None)


def test_the_first_failure_names_block_and_cause() -> None:
    report = certify(cantilever(22), settings=StabilitySettings(t_snap_n=SNAP_FIT_FRESH_N))
    assert not report.all_stand and report.first_failing_step == 1
    assert [(v.block_id, v.status) for v in report.first_failing] == [
        ("beam", "snap_over_capacity")
    ]
    assert report.steps[0].stable and not report.steps[1].stable


def test_growth_is_warm() -> None:
    blocks = running_bond(20, 4, 4)
    report = certify(blocks)
    assert report.all_stand and report.cold_fallbacks == 0
    assert all(step.warm for step in report.steps[1:])
    iterations = np.array([step.iterations for step in report.steps[1:]])
    cold = analyse(blocks)
    assert np.median(iterations) < cold.iterations / 10


def test_a_failed_warm_run_falls_back_to_a_cold_one(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every warm run is made to come back unsolved; each step is then solved cold, counted,
    and the verdicts are unchanged."""
    real_run = highs_module.run
    calls = {"n": 0}

    def flaky(h: HighsModel) -> Solution:
        calls["n"] += 1
        solution = real_run(h)
        if calls["n"] % 2:  # the first run of each step
            return replace(solution, optimal=False, status="Iteration limit reached")
        return solution

    monkeypatch.setattr(highs_module, "run", flaky)
    blocks = staircase()
    report = certify(blocks, settings=StabilitySettings(t_snap_n=20.0))
    assert report.cold_fallbacks == len(blocks)
    assert not any(step.warm for step in report.steps)
    monkeypatch.setattr(highs_module, "run", real_run)
    again = certify(blocks, settings=StabilitySettings(t_snap_n=20.0))
    assert [s.stable for s in report.steps] == [s.stable for s in again.steps]
    assert again.cold_fallbacks == 0
