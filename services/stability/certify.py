"""``certify``: decide every prefix of a build with one HiGHS model grown block by block.

The LP of ``assemble`` is sorted by the build step at which each column and row appears, so
the LP of blocks 0..s is its leading block. ``GrowingLp`` keeps one ``Highs`` and at step s
adds the step's columns (with their entries in rows that already exist) and then its rows
(with their entries in all columns so far), so every entry is added exactly once; a stance
change is a change of the balance rows' bounds. Each step re-solves from the previous basis; a
warm run that does not reach an optimum is redone cold on the same model (``clearSolver``) and
counted as a fallback.

The warm runs use the primal simplex, not the dual the field note suggests (§7.4, §10): after
a block is added the old basis is still primal feasible except in the new block's five balance
rows, but the new columns (free lateral blocking pairs among them) leave it dual infeasible. On
a 960-voxel running-bond wall the dual simplex took a median of 384 iterations per added block
(some steps 1e5), the primal 41, about 3 ms a block (``highs.PRIMAL_SIMPLEX``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from services.stability.equilibrium import Problem, prepare_indexed
from services.stability.errors import BadLoadError, SolverFailedError
from services.stability.highs import (
    KHIGHS_INF,
    PRIMAL_SIMPLEX,
    Solution,
    new_highs,
    run_warm_then_cold,
)
from services.stability.loads import CellLoads, robot_loads
from services.stability.model import checked_model
from services.stability.structure import index_blocks
from services.stability.types import (
    Block,
    BlockVerdict,
    CertifyReport,
    RobotStance,
    StabilitySettings,
    StepVerdict,
)
from services.stability.verdict import block_forces, verdicts


def _slice(
    indptr: NDArray[np.int32],
    indices: NDArray[np.int32],
    data: NDArray[np.float64],
    start: int,
    stop: int,
    below: int,
) -> tuple[NDArray[np.int32], NDArray[np.int32], NDArray[np.float64]]:
    """Compressed vectors start..stop-1 keeping only entries with index < ``below``: returns
    (stop - start,) starts, indices, values as HiGHS's addCols / addRows take them."""
    lo, hi = int(indptr[start]), int(indptr[stop])
    idx, val = indices[lo:hi], data[lo:hi]
    keep = idx < below
    owner = np.repeat(np.arange(stop - start), np.diff(indptr[start : stop + 1]))[keep]
    starts = np.searchsorted(owner, np.arange(stop - start)).astype(np.int32)
    return starts, idx[keep].astype(np.int32), val[keep]


class GrowingLp:
    """One HiGHS model that follows a build: ``add_step`` places the next block."""

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        lp = problem.lp
        self._csc = lp.matrix
        self._csr = lp.matrix.tocsr()
        self._csr.sort_indices()
        steps = np.arange(problem.structure.n_blocks)
        self._col_end = np.searchsorted(lp.col_step, steps, side="right")
        self._row_end = np.searchsorted(lp.row_step, steps, side="right")
        self._row_lower = lp.row_lower.copy()
        self._row_upper = lp.row_upper.copy()
        self.highs = new_highs("off", PRIMAL_SIMPLEX)
        self.step = -1
        self.cold_fallbacks = 0

    @property
    def n_col(self) -> int:
        return int(self._col_end[self.step]) if self.step >= 0 else 0

    @property
    def n_row(self) -> int:
        return int(self._row_end[self.step]) if self.step >= 0 else 0

    def set_loads(self, loads: CellLoads) -> None:
        """Make ``loads`` (on placed blocks) the loads of every row, existing or to come."""
        lower, upper = self.problem.row_bounds(loads)
        existing = self.n_row
        changed = np.flatnonzero(
            (lower[:existing] != self._row_lower[:existing])
            | (upper[:existing] != self._row_upper[:existing])
        ).astype(np.int32)
        self._row_lower, self._row_upper = lower, upper
        if changed.size:
            self.highs.changeRowsBounds(
                changed.size, changed, _clip(lower[changed]), _clip(upper[changed])
            )

    def add_step(self) -> None:
        """Add the next block's columns and rows (bounds from the loads last set)."""
        s = self.step + 1
        c0, r0 = self.n_col, self.n_row
        c1, r1 = int(self._col_end[s]), int(self._row_end[s])
        lp = self.problem.lp
        csc, csr = self._csc, self._csr
        starts, idx, val = _slice(csc.indptr, csc.indices, csc.data, c0, c1, r0)
        self.highs.addCols(
            c1 - c0,
            lp.col_cost[c0:c1],
            _clip(lp.col_lower[c0:c1]),
            _clip(lp.col_upper[c0:c1]),
            idx.size,
            starts,
            idx,
            val,
        )
        starts, idx, val = _slice(csr.indptr, csr.indices, csr.data, r0, r1, c1)
        self.highs.addRows(
            r1 - r0,
            _clip(self._row_lower[r0:r1]),
            _clip(self._row_upper[r0:r1]),
            idx.size,
            starts,
            idx,
            val,
        )
        self.step = s

    def solve(self) -> tuple[Solution, bool]:
        """Re-solve from the current basis under the warm iteration cap; on failure clear it
        and solve cold. Returns the solution and whether the warm run sufficed."""
        solution, warm = run_warm_then_cold(self.highs, self.n_row, self.n_col)
        if not warm:
            self.cold_fallbacks += 1
        if not solution.optimal:
            raise SolverFailedError(
                f"HiGHS ended with status {solution.status!r} at build step {self.step}"
            )
        return solution, warm


def _clip(values: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.clip(values, -KHIGHS_INF, KHIGHS_INF)


def certify(
    blocks_in_order: Sequence[Block],
    stances_per_step: Sequence[Sequence[RobotStance]] = (),
    settings: StabilitySettings = StabilitySettings(),  # noqa: B008 (frozen, immutable)
) -> CertifyReport:
    """Decide every prefix of the build that places ``blocks_in_order`` in order.

    stances_per_step: the robots standing after each placement (one list per block, possibly
    empty), or nothing at all for a bare build. Returns every step's verdict and the first step
    that fails, with its failing blocks and their causes.
    """
    t0 = time.perf_counter()
    model = checked_model(settings)
    structure = index_blocks(blocks_in_order, model)
    n = structure.n_blocks
    if stances_per_step and len(stances_per_step) != n:
        raise BadLoadError(
            f"{len(stances_per_step)} stance lists for {n} blocks; give one per block or none",
            "stances",
        )
    if n == 0:
        return CertifyReport(True, None, (), (), time.perf_counter() - t0)
    problem = prepare_indexed(structure, model, settings)
    grow = GrowingLp(problem)
    steps: list[StepVerdict] = []
    first: int | None = None
    first_failing: tuple[BlockVerdict, ...] = ()
    for s in range(n):
        t_update = time.perf_counter()
        if stances_per_step:
            stance = stances_per_step[s]
            grow.set_loads(robot_loads(structure, model, stance, f"stances[{s}]", upto_block=s))
        grow.add_step()
        update_s = time.perf_counter() - t_update
        solution, warm = grow.solve()
        forces = block_forces(problem.lp, problem.topo, model, settings, solution.x, s)
        failing = verdicts(structure.block_ids, forces, forces.failing)
        steps.append(
            StepVerdict(
                step=s,
                block_id=structure.block_ids[s],
                stable=not failing,
                failing=failing,
                solve_s=solution.solve_s,
                warm=warm and s > 0,
                update_s=update_s,
                iterations=solution.iterations,
                objective=solution.objective,
            )
        )
        if failing and first is None:
            first, first_failing = s, failing
    return CertifyReport(
        all_stand=first is None,
        first_failing_step=first,
        first_failing=first_failing,
        steps=tuple(steps),
        total_s=time.perf_counter() - t0,
        cold_fallbacks=grow.cold_fallbacks,
    )
