"""HiGHS, configured once: dual simplex on a model passed whole as CSC (note §7.3, §10).

Every ``Highs`` the service makes comes from ``new_highs``, so the options are the same
everywhere, and the thread count is the same for every instance of the process: HiGHS fixes its
scheduler with the first instance and a later, different ``threads`` makes ``run()`` return
"Not Set" (note §7.3).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any, Final, Protocol, cast

import highspy
import numpy as np
from numpy.typing import NDArray

from services.stability.assemble import LpModel
from services.stability.errors import SolverFailedError

HIGHS_THREADS: Final[int] = 1
"""Threads of every HiGHS instance: dual simplex is serial, and on the 2-core machine the second
core is better left to the caller (note §9.6, batch solves in a second process)."""

DUAL_SIMPLEX: Final[int] = 1
"""HiGHS ``simplex_strategy`` for the dual simplex: 3-8x faster than IPX here (note §0.5, §7.3),
and a vertex solution with exact zeros, so verdicts need no barrier-noise allowance."""

PRIMAL_SIMPLEX: Final[int] = 4
"""HiGHS ``simplex_strategy`` for the primal simplex, used for warm re-solves after a block is
added: the old basis stays primal feasible except for the new block's five balance rows, while
the new columns make it dual infeasible. Measured on a 960-voxel running-bond wall: median 42
iterations per added block with the primal simplex against 384 (and up to 1e5) with the dual."""

PRESOLVE: Final[str] = "off"
"""HiGHS presolve for small cold solves and for every warm re-solve."""

PRESOLVE_MIN_COLS: Final[int] = 20_000
"""Cold solves of LPs with at least this many columns run with presolve on. Measured here
(dual simplex, running-bond structures): presolve off is faster up to ~1,000 voxels (1.4 vs
5.7 ms at 96, 48 vs 63 ms at a 1,000-voxel slab), on is faster from ~3,000 voxels (0.40 vs
0.53 s at 33k columns, 2.1 vs 4.5 s at 10,000 voxels / 111k columns); the field note saw the
same split between stable and failing structures (§7.3)."""


WARM_ITERATIONS_PER_ROW: Final[float] = 1.0
"""Iteration cap of a warm re-solve, per row of the model: cold dual-simplex solves of these
LPs take 0.25-0.35 iterations per row (bench/stability.py), so a warm run past one per row has
cost more than several cold solves and is stopped and redone cold (note §7.4: "cap the
iterations and fall back to a cold solve")."""

WARM_ITERATIONS_MIN: Final[int] = 1_000
"""Floor of the warm iteration cap, for small models."""

NO_ITERATION_LIMIT: Final[int] = 2_147_483_647
"""HiGHS's default ``simplex_iteration_limit`` (kHighsIInf): no cap."""


def warm_iteration_cap(n_row: int) -> int:
    """The simplex iteration cap of a warm re-solve of a model with ``n_row`` rows."""
    return max(WARM_ITERATIONS_MIN, int(WARM_ITERATIONS_PER_ROW * n_row))


def cold_presolve(n_col: int) -> str:
    """The presolve setting for a cold solve of an LP with ``n_col`` columns."""
    return "on" if n_col >= PRESOLVE_MIN_COLS else PRESOLVE


KHIGHS_INF: Final[float] = float(highspy.kHighsInf)


class HighsModel(Protocol):
    """The part of ``highspy.Highs`` the service uses (its stubs do not declare these)."""

    def setOptionValue(self, name: str, value: object) -> highspy.HighsStatus: ...  # noqa: N802 (highspy names)
    def passModel(self, *args: Any) -> highspy.HighsStatus: ...  # noqa: N802 (highspy names)
    def addCols(self, *args: Any) -> highspy.HighsStatus: ...  # noqa: N802 (highspy names)
    def addRows(self, *args: Any) -> highspy.HighsStatus: ...  # noqa: N802 (highspy names)
    def changeRowsBounds(self, *args: Any) -> highspy.HighsStatus: ...  # noqa: N802 (highspy names)
    def changeColBounds(self, col: int, lower: float, upper: float) -> highspy.HighsStatus: ...  # noqa: N802 (highspy names)
    def clearSolver(self) -> highspy.HighsStatus: ...  # noqa: N802 (highspy names)
    def run(self) -> highspy.HighsStatus: ...
    def getModelStatus(self) -> highspy.HighsModelStatus: ...  # noqa: N802 (highspy names)
    def modelStatusToString(self, status: highspy.HighsModelStatus) -> str: ...  # noqa: N802 (highspy names)
    def getInfo(self) -> Any: ...  # noqa: N802 (highspy names)
    def getSolution(self) -> Any: ...  # noqa: N802 (highspy names)


def new_highs(presolve: str = PRESOLVE, strategy: int = DUAL_SIMPLEX) -> HighsModel:
    """A silent HiGHS instance with the service's options."""
    h = cast(HighsModel, highspy.Highs())  # type: ignore[no-untyped-call]
    for name, value in (
        ("output_flag", False),
        ("threads", HIGHS_THREADS),
        ("solver", "simplex"),
        ("simplex_strategy", strategy),
        ("presolve", presolve),
    ):
        if h.setOptionValue(name, value) != highspy.HighsStatus.kOk:
            raise SolverFailedError(f"HiGHS rejected option {name}={value!r}")
    return h


def _finite(values: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.clip(values, -KHIGHS_INF, KHIGHS_INF).astype(np.float64)


def pass_lp(
    h: HighsModel,
    lp: LpModel,
    row_lower: NDArray[np.float64],
    row_upper: NDArray[np.float64],
    col_upper: NDArray[np.float64] | None = None,
) -> None:
    """Pass ``lp`` to ``h`` in one call (CSC), with the given row bounds."""
    m = lp.matrix
    status = h.passModel(
        lp.n_col,
        lp.n_row,
        int(m.nnz),
        int(highspy.MatrixFormat.kColwise),
        int(highspy.ObjSense.kMinimize),
        0.0,
        lp.col_cost,
        _finite(lp.col_lower),
        _finite(lp.col_upper if col_upper is None else col_upper),
        _finite(row_lower),
        _finite(row_upper),
        m.indptr.astype(np.int32),
        m.indices.astype(np.int32),
        m.data.astype(np.float64),
        np.zeros(lp.n_col, dtype=np.int32),
    )
    if status != highspy.HighsStatus.kOk:
        raise SolverFailedError(f"HiGHS refused the model ({status})")


@dataclass(frozen=True)
class Solution:
    """One HiGHS run: x (n_col,) float64 column values, status, iterations, seconds."""

    x: NDArray[np.float64]
    status: str
    optimal: bool
    objective: float
    iterations: int
    solve_s: float


def run(h: HighsModel) -> Solution:
    """Run ``h`` and read its primal solution."""
    t0 = time.perf_counter()
    h.run()
    solve_s = time.perf_counter() - t0
    model_status = h.getModelStatus()
    info = h.getInfo()
    return Solution(
        x=np.asarray(h.getSolution().col_value, dtype=np.float64),
        status=h.modelStatusToString(model_status),
        optimal=model_status == highspy.HighsModelStatus.kOptimal,
        objective=float(info.objective_function_value),
        iterations=int(info.simplex_iteration_count),
        solve_s=solve_s,
    )


def run_warm_then_cold(h: HighsModel, n_row: int, n_col: int) -> tuple[Solution, bool]:
    """Re-solve ``h`` from its basis under the warm iteration cap; if that does not reach an
    optimum, drop the basis and solve cold (presolve by size). Returns the solution (its
    ``solve_s`` the sum of both runs) and whether the warm run sufficed."""
    h.setOptionValue("simplex_iteration_limit", warm_iteration_cap(n_row))
    warm = run(h)
    h.setOptionValue("simplex_iteration_limit", NO_ITERATION_LIMIT)
    if warm.optimal:
        return warm, True
    h.clearSolver()
    h.setOptionValue("presolve", cold_presolve(n_col))
    cold = run(h)
    h.setOptionValue("presolve", PRESOLVE)
    return replace(cold, solve_s=warm.solve_s + cold.solve_s), False
