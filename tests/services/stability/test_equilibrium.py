"""Physics of the MILAbot model on real HiGHS solves: balance, load paths, capacity, monotonicity,
the cantilever's hand calculation and the staircase of Figures 3.6 and 3.7."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from proto.lattice import (
    CELL_MASS_KG,
    CELL_WEIGHT_N,
    GRAVITY_M_PER_S2,
    ROBOT_WEIGHT_N,
    SNAP_FIT_FRESH_N,
    SNAP_FIT_WORN_N,
)
from services.stability.equilibrium import Problem, analyse, prepare, solve_cold
from services.stability.examples import (
    cantilever,
    place,
    running_bond,
    stack,
    staircase,
    staircase_robot,
)
from services.stability.loads import CellLoads, combine, point_loads, robot_loads
from services.stability.structure import GROUND
from services.stability.types import (
    UTILISATION_TOL,
    Block,
    PointLoad,
    RobotStance,
    StabilitySettings,
)
from services.stability.verdict import group_tension_n

SWEEP_N = (4.0, 8.0, 20.0, 40.0, 400.0)


def _solve(
    blocks: list[Block], loads: CellLoads | None = None, settings: StabilitySettings | None = None
) -> tuple[Problem, NDArray[np.float64]]:
    problem = prepare(blocks, settings or StabilitySettings())
    lower, upper = problem.row_bounds(loads or CellLoads.none())
    return problem, solve_cold(problem, lower, upper).x


def _ground_reaction_n(problem: Problem, x: NDArray[np.float64]) -> float:
    """Net upward force the ground exerts: presses minus clip tensions on ground interfaces."""
    lp, topo = problem.lp, problem.topo
    ground = topo.iface_lower == GROUND
    press = float(x[lp.press_col[ground[lp.press_iface]]].sum())
    clips = float(group_tension_n(lp, x)[ground[lp.group_iface]].sum())
    return press - clips


def test_a_block_on_the_ground_is_carried_by_its_weight() -> None:
    blocks = [place("2x4", (0, 0, 0), "a")]
    problem, x = _solve(blocks)
    weight = 8 * CELL_MASS_KG * GRAVITY_M_PER_S2
    assert _ground_reaction_n(problem, x) == pytest.approx(weight, rel=1e-6)
    assert analyse(blocks).stable


def test_supports_carry_weight_and_loads() -> None:
    blocks = running_bond(12, 2, 3)
    structure_weight = sum(len(b.cells) for b in blocks) * CELL_WEIGHT_N
    problem = prepare(blocks, StabilitySettings())
    robot = RobotStance(
        feet_cells=(np.array([[2, 0, 2], [3, 0, 2]]), np.array([[2, 1, 2], [3, 1, 2]]))
    )
    loads = combine(
        point_loads(problem.structure, [PointLoad((8, 1, 2), 12.5)]),
        robot_loads(problem.structure, problem.model, [robot]),
    )
    _, x = _solve(blocks, loads)
    expected = structure_weight + 12.5 + ROBOT_WEIGHT_N
    assert _ground_reaction_n(problem, x) == pytest.approx(expected, rel=1e-6)


def test_a_stack_stands() -> None:
    report = analyse(stack(6))
    assert report.stable
    assert all(b.residual_n == 0.0 for b in report.blocks)


def test_a_block_with_no_path_to_the_ground_fails() -> None:
    blocks = [*stack(2), place("2x2", (5, 5, 3), "floating")]
    report = analyse(blocks)
    assert not report.stable
    assert [(b.block_id, b.status) for b in report.failing] == [("floating", "residual")]
    floating = report.blocks[-1]
    assert floating.residual_n == pytest.approx(4 * CELL_WEIGHT_N, rel=1e-9)


def test_every_connection_stays_within_capacity() -> None:
    for t_snap in SWEEP_N:
        report = analyse(staircase(), [staircase_robot()], settings=StabilitySettings(t_snap))
        assert report.connections
        assert all(c.utilisation <= 1.0 + UTILISATION_TOL for c in report.connections)
        assert report.lp.rows > 0 and report.lp.cols > report.lp.rows and report.iterations > 0


def _tip_robot(blocks: list[Block]) -> RobotStance:
    """A robot on the top cells farthest out along +x+y of the highest block."""
    top = np.asarray(blocks[-1].cells)
    top = top[top[:, 2] == top[:, 2].max()]
    x1, y1 = top[:, 0].max(), top[:, 1].max()
    k = top[0, 2]
    return RobotStance(
        feet_cells=(
            np.array([[x1 - 1, y1, k], [x1, y1, k]]),
            np.array([[x1 - 1, y1 - 1, k], [x1, y1 - 1, k]]),
        )
    )


MONOTONE_STRUCTURES = {
    "staircase": staircase(),
    "cantilever 3": cantilever(3),
    "cantilever 9": cantilever(9),
    "stack": stack(4),
    "wall": running_bond(12, 2, 3),
}


@pytest.mark.parametrize("name", sorted(MONOTONE_STRUCTURES))
def test_failures_never_fall_as_capacity_falls_or_a_robot_steps_on(name: str) -> None:
    blocks = MONOTONE_STRUCTURES[name]
    robot = _tip_robot(blocks)
    bare, loaded = [], []
    for t_snap in SWEEP_N:
        settings = StabilitySettings(t_snap_n=t_snap)
        bare.append(len(analyse(blocks, settings=settings).failing))
        loaded.append(len(analyse(blocks, [robot], settings=settings).failing))
    assert bare == sorted(bare, reverse=True), bare
    assert loaded == sorted(loaded, reverse=True), loaded
    assert all(w >= b for w, b in zip(loaded, bare, strict=True)), (bare, loaded)


def _cantilever_failure_k(t_snap_n: float) -> int:
    """The overhang k at which the (k + 2) x 2 beam of ``examples.cantilever`` first fails.

    The beam sits on the 2x2 top of the column: four interfaces, cells x in {0, 1}, y in {0, 1}.
    It tips about the front of the interlocks, the contact points (1/8, +-1/8) of the x = 1
    cells, at x_p = 1 + 1/2 + 1/8 = 1.625 cells. Presses can act only behind that line, so
    the couple that holds the beam is the clips behind it pulling down, each eq. 3.6 pair at
    most T_snap:

    * x pairs: the x- clip of each interface (x = 0 for the x = 0 cells, x = 1 for the x = 1
      cells; the x+ clip of an x = 1 cell is in front of the pivot), levers 1.625 and 0.625,
      two interfaces each: 2 (1.625 + 0.625) T = 4.5 T;
    * y pairs: a y clip sits at the cell's centre line, x = 0.5 or 1.5, levers 1.125 and 0.125,
      two interfaces each (y- on the y = 0 cells, y+ on the y = 1 cells, so the couple about x
      vanishes): 2 (1.125 + 0.125) T = 2.5 T.

    Holding moment 7 T (cell newtons). The beam weighs W = 2 (k + 2) w (w = CELL_WEIGHT_N) at
    x = (k + 2) / 2, so its tipping moment is W ((k + 2)/2 - 1.625) = 2 (k + 2) w (k/2 - 5/8).
    The press at the pivot supplies W + sum T, always possible. The column's own ground
    interfaces have the same geometry and its weight adds a restoring moment, so the beam's
    interface governs. It fails at the first k with 2 (k + 2) w (k/2 - 5/8) > 7 T_snap:
    k = 10 at 8 N (worn) and k = 22 at 40 N (fresh).
    """
    holding = 7.0 * t_snap_n
    k = 1
    while 2 * (k + 2) * CELL_WEIGHT_N * (k / 2 - 5 / 8) <= holding:
        k += 1
    return k


@pytest.mark.parametrize("t_snap_n", [SNAP_FIT_WORN_N, SNAP_FIT_FRESH_N])
def test_cantilever_fails_where_the_hand_calculation_says(t_snap_n: float) -> None:
    k = _cantilever_failure_k(t_snap_n)
    assert k == {SNAP_FIT_WORN_N: 10, SNAP_FIT_FRESH_N: 22}[t_snap_n]
    settings = StabilitySettings(t_snap_n=t_snap_n)
    holds = analyse(cantilever(k - 1), settings=settings)
    breaks = analyse(cantilever(k), settings=settings)
    assert holds.stable
    assert [(b.block_id, b.status) for b in breaks.failing] == [("beam", "snap_over_capacity")]
    assert breaks.blocks[0].status == "stable"


STAIRCASE_BARE = {4.0: 4, 20.0: 2, 40.0: 0, 400.0: 0}
"""Blocks of ``examples.staircase`` that fail, per T_snap (thesis Figure 3.6: 5, 2, 0, 0)."""

STAIRCASE_ROBOT = {40.0: 2, 400.0: 0}
"""The same with a 4.5 kg robot on the top step (Figure 3.7: 4 of 6 at 40 N, 0 at 400 N)."""


def test_staircase_like_figures_3_6_and_3_7() -> None:
    bare = {
        t: len(analyse(staircase(), settings=StabilitySettings(t_snap_n=t)).failing)
        for t in STAIRCASE_BARE
    }
    robot = {
        t: len(analyse(staircase(), [staircase_robot()], settings=StabilitySettings(t)).failing)
        for t in STAIRCASE_ROBOT
    }
    assert bare == STAIRCASE_BARE
    assert robot == STAIRCASE_ROBOT
    at_40 = analyse(staircase(), settings=StabilitySettings(t_snap_n=40.0))
    # "all six are stable with the snap-fits running close to capacity"
    assert max(b.max_tension_n for b in at_40.blocks) > 0.8 * 40.0
