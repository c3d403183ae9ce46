"""``analyse``: the per-block stability verdict of one assembly state (§3.1, Algorithm 2).

The LP, after StableLego (Liu et al., RA-L 2024) as the thesis adapts it (§3.1.3-3.1.6), with
Algorithm 2's objective; where each force acts is ``model.py``'s, the matrices ``assemble.py``'s.
For every block b (centre of mass c_b, weight G_b = m_b g, external loads L_b) and every force
F of Table 3.2 acting on it at point p::

    minimise   sum_b sum_r (r+_br + r-_br)  +  alpha sum_b m_b  +  beta sum_{pull j} f_j

    subject to, per block b and row r in (Fx, Fy, Fz, tau_x / s, tau_y / s):     (eqs. 3.2, 3.3)
        sum_F [F]_r + [G_b + L_b]_r + r+_br - r-_br = 0,   tau = (p - c_b) x F,  s = pitch
    per vertical interface (cells of two blocks, or a cell and the ground), contact points k:
        P_k >= 0 press; U_k >= 0 pull (LEGO only); Kx, Ky free (interlock blocking);
        one column per force, +F on the upper block, -F on the lower one        (eq. 3.4)
    per interface with clips (MILAbot; the ground is a base plate with the same clips):
        T(x+), T(x-), T(y+), T(y-) >= 0, pulling the upper block down at the top-face edges,
        T(x+) + T(x-) <= m_b,  T(y+) + T(y-) <= m_b,  b the upper block           (eq. 3.6)
    per knob contact k (LEGO):      U_k <= m_b
    per same-layer side contact:    H >= 0, pushing the two blocks apart
    per block:  r+, r- >= 0;   0 <= m_b <= T_snap (MILAbot; no bound in LEGO, whose knob pull
                capacity is checked after the solve, as StableLego does);
                sum of P over its bottom interfaces <= C_max, and over its top ones (MILAbot)

Alpha weighs each block's largest *pulling* force (Alg. 2 line 17 and StableLego; eq. 3.8's
max(S, P) is the compression, which the note §1 resolves in favour of Alg. 2). The bilinear
complementarity of eq. 3.5, P U = 0, is not a constraint: beta > 0 on every pull makes every
optimum complementary (lowering P and U at one point by min(P, U) keeps the balance and lowers
the cost), which the tests check on real solves. The model is bounded below by 0 and always
feasible (the residuals absorb anything), so HiGHS's answer is an optimum or a solver failure.
Solved with HiGHS dual simplex (``highs.py``); the verdict per block is ``verdict.py``'s.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from services.stability.assemble import LpModel, assemble, load_rhs
from services.stability.errors import SolverFailedError
from services.stability.highs import Solution, cold_presolve, new_highs, pass_lp, run
from services.stability.loads import CellLoads, combine, point_loads, robot_loads
from services.stability.model import ConnectionModel, checked_model
from services.stability.structure import IndexedStructure, Topology, index_blocks, topology
from services.stability.types import (
    Block,
    LpSize,
    PointLoad,
    RobotStance,
    StabilityReport,
    StabilitySettings,
)
from services.stability.verdict import block_forces, connection_uses, verdicts


@dataclass(frozen=True)
class Problem:
    """A validated structure with its topology and assembled LP (gravity only)."""

    structure: IndexedStructure
    topo: Topology
    model: ConnectionModel
    settings: StabilitySettings
    lp: LpModel

    def row_bounds(self, loads: CellLoads) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(n_row,) lower and upper row bounds with ``loads`` added to gravity."""
        lower, upper = self.lp.row_lower.copy(), self.lp.row_upper.copy()
        extra = load_rhs(self.structure, self.topo, self.model, loads.cell, loads.force_n)
        lower[self.lp.balance_rows] += extra
        upper[self.lp.balance_rows] += extra
        return lower, upper


def prepare(blocks: Sequence[Block], settings: StabilitySettings) -> Problem:
    """Validate and assemble; block i is taken as placed at build step i."""
    model = checked_model(settings)
    return prepare_indexed(index_blocks(blocks, model), model, settings)


def prepare_indexed(
    structure: IndexedStructure, model: ConnectionModel, settings: StabilitySettings
) -> Problem:
    """Assemble an already validated, non-empty structure."""
    topo = topology(structure)
    return Problem(structure, topo, model, settings, assemble(structure, topo, model, settings))


def solve_cold(
    problem: Problem, row_lower: NDArray[np.float64], row_upper: NDArray[np.float64]
) -> Solution:
    """One cold solve (presolve by size); retried once with the other presolve setting."""
    solution: Solution | None = None
    first = cold_presolve(problem.lp.n_col)
    for presolve in (first, "off" if first == "on" else "on"):
        h = new_highs(presolve)
        pass_lp(h, problem.lp, row_lower, row_upper)
        solution = run(h)
        if solution.optimal:
            return solution
    assert solution is not None
    raise SolverFailedError(f"HiGHS ended with status {solution.status!r}")


def analyse(
    blocks: Sequence[Block],
    robots: Sequence[RobotStance] = (),
    loads: Sequence[PointLoad] = (),
    settings: StabilitySettings = StabilitySettings(),  # noqa: B008 (frozen, immutable)
) -> StabilityReport:
    """The verdict on one assembly state: per block, per connection, and overall.

    blocks: the placed blocks; robots: the robots standing on them (eq. 3.7); loads: plain
    downward point loads. Raises a ``StabilityError`` for malformed input or a failed solve;
    an unstable structure is an answer (``stable=False``).
    """
    t0 = time.perf_counter()
    model = checked_model(settings)
    structure = index_blocks(blocks, model)
    cell_loads = combine(robot_loads(structure, model, robots), point_loads(structure, loads))
    if structure.n_blocks == 0:
        build_s = time.perf_counter() - t0
        return StabilityReport(True, (), (), 0.0, 0.0, build_s, LpSize(0, 0, 0), 0, "Empty")
    problem = prepare_indexed(structure, model, settings)
    row_lower, row_upper = problem.row_bounds(cell_loads)
    build_s = time.perf_counter() - t0
    solution = solve_cold(problem, row_lower, row_upper)
    return report(problem, solution, build_s)


def report(problem: Problem, solution: Solution, build_s: float) -> StabilityReport:
    """The ``StabilityReport`` of a solved ``problem``."""
    forces = block_forces(problem.lp, problem.topo, problem.model, problem.settings, solution.x)
    lp = problem.lp
    return StabilityReport(
        stable=bool(forces.failing.size == 0),
        blocks=verdicts(problem.structure.block_ids, forces),
        connections=connection_uses(problem.structure, problem.topo, lp, problem.model, solution.x),
        objective=solution.objective,
        solve_s=solution.solve_s,
        build_s=build_s,
        lp=LpSize(rows=lp.n_row, cols=lp.n_col, nonzeros=int(lp.matrix.nnz)),
        iterations=solution.iterations,
        solver_status=solution.status,
    )
