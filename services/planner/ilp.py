"""The staggered-cover MIP of §3.2.2, solved by HiGHS: candidates in, chosen placements out.

This module knows no geometry: ``patterns.py`` enumerates the candidate placements, the
horizontal faces between target cells and the vertically stacked face pairs, and hands them
here as index arrays. The program (``n`` target cells, candidates ``p`` with cell sets ``C_p``,
faces ``f`` between two horizontally adjacent target cells, ``I_p`` the faces internal to ``p``,
stacked pairs ``q = (f, f')`` with ``f`` in layer k directly above ``f'`` in layer k - 1)::

    minimise    W * (n - sum_p |C_p| x_p)  +  sum_q a_q
    subject to  sum_{p : i in C_p} x_p <= 1                      per target cell i
                a_q + sum_{p : f in I_p} x_p + sum_{p : f' in I_p} x_p >= 1     per pair q
                x_p in {0, 1},   0 <= a_q <= 1

The first term counts uncovered cells, weighted by ``W = n_pairs + 1`` so that covering one
more cell always beats any amount of staggering (an exact cover, when one exists, is optimal
before the stagger is considered); the constant ``W * n`` is the model's offset, so at an exact
cover the objective is the aligned-joint count and the MIP gap measures the stagger alone.
``a_q`` is 1 exactly when both faces of the pair are joints (no block holds either face), an
aligned vertical joint; a block that bridges a seam of the layer below zeroes it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Final, Protocol, cast

import highspy
import numpy as np
from numpy.typing import NDArray

HIGHS_THREADS: Final[int] = 1
"""HiGHS threads: one, so solves are reproducible and do not contend with other work."""

DEFAULT_MIP_REL_GAP: Final[float] = 1e-4
"""Relative MIP gap at which HiGHS stops (objective units: aligned joints at an exact cover)."""

KHIGHS_INF: Final[float] = float(highspy.kHighsInf)
"""HiGHS's infinity, for one-sided rows."""

INTEGRALITY_TOL: Final[float] = 0.5
"""A binary column whose value exceeds this is taken as chosen (values are 0 or 1 +- 1e-6)."""


class SolverError(RuntimeError):
    """HiGHS refused the model or an option, or ended without any solution."""


class _Highs(Protocol):
    """The part of ``highspy.Highs`` used here (its stubs do not declare these)."""

    def setOptionValue(self, name: str, value: object) -> highspy.HighsStatus: ...  # noqa: N802 (highspy names)
    def passModel(self, *args: Any) -> highspy.HighsStatus: ...  # noqa: N802 (highspy names)
    def setSolution(self, *args: Any) -> highspy.HighsStatus: ...  # noqa: N802 (highspy names)
    def run(self) -> highspy.HighsStatus: ...
    def getModelStatus(self) -> highspy.HighsModelStatus: ...  # noqa: N802 (highspy names)
    def modelStatusToString(self, status: highspy.HighsModelStatus) -> str: ...  # noqa: N802 (highspy names)
    def getInfo(self) -> Any: ...  # noqa: N802 (highspy names)
    def getSolution(self) -> Any: ...  # noqa: N802 (highspy names)


@dataclass(frozen=True)
class CoverProblem:
    """The MIP's data, all index arrays.

    n_cells: number of target cells. cand_cells: per candidate, (m_p,) int64 cell indices.
    cand_faces: per candidate, (k_p,) int64 indices of the faces internal to it.
    pairs: (n_pairs, 2) int64 face indices (upper face, lower face) stacked vertically.
    """

    n_cells: int
    cand_cells: tuple[NDArray[np.int64], ...]
    cand_faces: tuple[NDArray[np.int64], ...]
    pairs: NDArray[np.int64]

    @property
    def n_cand(self) -> int:
        return len(self.cand_cells)

    @property
    def cover_weight(self) -> float:
        """W: one uncovered cell outweighs every aligned joint together."""
        return float(self.pairs.shape[0] + 1)


@dataclass(frozen=True)
class CoverSolution:
    """HiGHS's answer. chosen: (n_cand,) bool; feasible: HiGHS holds a solution (else chosen
    is all False and mip_gap infinite); status: HiGHS's model status in words;
    mip_gap: relative gap of the returned incumbent (0 at proven optimality); objective and
    bound in the program's units; solve_s: HiGHS's wall time, seconds."""

    chosen: NDArray[np.bool_]
    feasible: bool
    status: str
    mip_gap: float
    objective: float
    bound: float
    solve_s: float


@dataclass(frozen=True)
class _Csc:
    """A sparse matrix, compressed by column: (n_col + 1,) start, (nnz,) index and value."""

    start: NDArray[np.int32]
    index: NDArray[np.int32]
    value: NDArray[np.float64]


def _csc(rows: NDArray[np.int64], cols: NDArray[np.int64], n_col: int) -> _Csc:
    """Unit entries at (rows, cols) compressed by column; duplicates add up."""
    stride = int(rows.max(initial=0)) + 1
    keys, counts = np.unique(cols * stride + rows, return_counts=True)
    col, row = np.divmod(keys, stride)
    start = np.searchsorted(col, np.arange(n_col + 1)).astype(np.int32)
    return _Csc(start, row.astype(np.int32), counts.astype(np.float64))


def _matrix(problem: CoverProblem) -> _Csc:
    """(n_cells + n_pairs, n_cand + n_pairs) constraint matrix, CSC."""
    rows: list[NDArray[np.int64]] = []
    cols: list[NDArray[np.int64]] = []
    n_pairs = int(problem.pairs.shape[0])
    # Face -> pair rows it enters (a face can be the upper face of one pair, lower of another).
    face_rows: dict[int, list[int]] = {}
    for q in range(n_pairs):
        for f in problem.pairs[q]:
            face_rows.setdefault(int(f), []).append(problem.n_cells + q)
    for p in range(problem.n_cand):
        rows.append(problem.cand_cells[p])
        cols.append(np.full(problem.cand_cells[p].shape[0], p, dtype=np.int64))
        pair_rows = [r for f in problem.cand_faces[p] for r in face_rows.get(int(f), ())]
        rows.append(np.asarray(pair_rows, dtype=np.int64))
        cols.append(np.full(len(pair_rows), p, dtype=np.int64))
    rows.append(problem.n_cells + np.arange(n_pairs, dtype=np.int64))
    cols.append(problem.n_cand + np.arange(n_pairs, dtype=np.int64))
    r = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
    c = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
    # Duplicates (a two-course block holding both faces of a pair) sum to coefficient 2.
    return _csc(r, c, problem.n_cand + n_pairs)


def _start_values(problem: CoverProblem, start: NDArray[np.bool_]) -> NDArray[np.float64]:
    """A full column vector for the start ``start`` (chosen candidates), a_q at their minimum."""
    n_faces = (
        max(
            [int(problem.pairs.max(initial=-1))]
            + [int(f.max(initial=-1)) for f in problem.cand_faces]
        )
        + 1
    )
    internal = np.zeros(n_faces, dtype=bool)
    for p in np.flatnonzero(start):
        internal[problem.cand_faces[p]] = True
    a = np.zeros(problem.pairs.shape[0], dtype=np.float64)
    if internal.size:
        a[~internal[problem.pairs[:, 0]] & ~internal[problem.pairs[:, 1]]] = 1.0
    return np.concatenate([start.astype(np.float64), a])


def solve_cover(
    problem: CoverProblem,
    time_limit_s: float,
    mip_rel_gap: float = DEFAULT_MIP_REL_GAP,
    start: NDArray[np.bool_] | None = None,
    exact: bool = False,
) -> CoverSolution:
    """Solve the program of the module docstring with HiGHS, within ``time_limit_s`` seconds.

    start: (n_cand,) bool, a feasible choice (any non-overlapping set) given to HiGHS as its
    first incumbent, so a time limit always returns at least that. exact: the caller knows an
    exact cover exists (or asks for one): the rows of cells that some candidate holds become
    ``= 1`` and ``W = 0`` (the same optimum); the model may then be infeasible, answered as
    ``feasible=False``. Raises ``SolverError`` if HiGHS refuses the model or an option.
    """
    n_pairs = int(problem.pairs.shape[0])
    w = 0.0 if exact else problem.cover_weight
    if problem.n_cand == 0:  # nothing fits: every cell is uncovered, and that is optimal
        empty = np.zeros(0, dtype=bool)
        feasible = not exact or problem.n_cells == 0
        return CoverSolution(empty, feasible, "Optimal", 0.0, w * problem.n_cells, 0.0, 0.0)
    n_col = problem.n_cand + n_pairs
    n_row = problem.n_cells + n_pairs
    sizes = np.array([c.shape[0] for c in problem.cand_cells], dtype=np.float64)
    cost = np.concatenate([-w * sizes, np.ones(n_pairs)])
    integrality = np.concatenate(
        [np.ones(problem.n_cand, dtype=np.int32), np.zeros(n_pairs, dtype=np.int32)]
    )
    coverable = np.zeros(problem.n_cells, dtype=np.float64)
    for c in problem.cand_cells:
        coverable[c] = 1.0
    cover_lower = coverable if exact else np.zeros(problem.n_cells)
    row_lower = np.concatenate([cover_lower, np.ones(n_pairs)])
    row_upper = np.concatenate([np.ones(problem.n_cells), np.full(n_pairs, KHIGHS_INF)])
    m = _matrix(problem)
    h = cast(_Highs, highspy.Highs())  # type: ignore[no-untyped-call]
    for name, value in (
        ("output_flag", False),
        ("threads", HIGHS_THREADS),
        ("time_limit", float(time_limit_s)),
        ("mip_rel_gap", float(mip_rel_gap)),
        ("random_seed", 0),
    ):
        if h.setOptionValue(name, value) != highspy.HighsStatus.kOk:
            raise SolverError(f"HiGHS rejected option {name}={value!r}")
    status = h.passModel(
        n_col,
        n_row,
        int(m.index.shape[0]),
        int(highspy.MatrixFormat.kColwise),
        int(highspy.ObjSense.kMinimize),
        w * problem.n_cells,
        cost,
        np.zeros(n_col),
        np.ones(n_col),
        row_lower,
        row_upper,
        m.start,
        m.index,
        m.value,
        integrality,
    )
    if status != highspy.HighsStatus.kOk:
        raise SolverError(f"HiGHS refused the cover model ({status})")
    if start is not None:
        values = _start_values(problem, start)
        idx = np.arange(n_col, dtype=np.int32)
        if h.setSolution(n_col, idx, values) == highspy.HighsStatus.kError:
            raise SolverError("HiGHS rejected the start solution")
    t0 = time.perf_counter()
    h.run()
    solve_s = time.perf_counter() - t0
    info = h.getInfo()
    model_status = h.getModelStatus()
    if int(info.primal_solution_status) == 0:
        none = np.zeros(problem.n_cand, dtype=bool)
        words = h.modelStatusToString(model_status)
        return CoverSolution(none, False, words, float("inf"), float("inf"), 0.0, solve_s)
    x = np.asarray(h.getSolution().col_value, dtype=np.float64)
    chosen = x[: problem.n_cand] > INTEGRALITY_TOL
    gap = float(info.mip_gap)
    return CoverSolution(
        chosen=chosen,
        feasible=True,
        status=h.modelStatusToString(model_status),
        mip_gap=gap if np.isfinite(gap) else float("inf"),
        objective=float(info.objective_function_value),
        bound=float(info.mip_dual_bound),
        solve_s=solve_s,
    )
