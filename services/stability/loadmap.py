"""``load_map``: the largest point load each walkable top cell admits, for stance checks by lookup.

For one state and each walkable top cell k (occupied, nothing above it), P_k is the optimum of
the limit-load LP (note §9.3, §9.5)::

    maximise  lambda_k  over the forces x of ``equilibrium``'s LP, with
        every residual fixed at 0 (the state must balance exactly),
        the downward load lambda_k on k's top face added to the balance rows,
        every tension group <= T - 2 eps and, where crushing is modelled, each block's
        presses summed over its bottom, and over its top, <= C_max - 2 eps (strictly inside
        the verdict's failure tests, which allow eps),
        0 <= lambda_k <= LOAD_MAP_CAP_N.

One HiGHS model holds a lambda column per top cell, all fixed at 0 but the one being asked
about; moving to the next cell changes two columns' bounds, which keeps the basis dual feasible,
so each cell after the first is a warm dual-simplex re-solve.

When the lookup is sound (note §7.7): with the capacities inside the LP, the set of load vectors
F >= 0 for which a balanced force state within capacity exists is the projection of a
polyhedron, hence convex; it holds 0 (the bare state stands) and each P_k e_k. So any F with
sum_k F_k / P_k <= 1, a convex combination of those points, is admissible too: ``stance_is_safe``
answers True. That is an existence statement: ``analyse`` then finds a zero residual (its
residual weight dominates) and, up to its choice among optimal force states, the same margins.
The rule is only sufficient. Loads at several cells can also help one another (a counterweight),
so exceeding it proves nothing, except for the whole load on one cell beyond its P_k; otherwise
``stance_is_safe`` answers None and the caller runs the exact solve.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Final

import highspy
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from proto.lattice import GRAVITY_M_PER_S2, LATERAL_BOUND_N, STRICT_CAPACITY_EPS_N
from services.stability.assemble import ROWS_PER_BLOCK
from services.stability.equilibrium import Problem, prepare
from services.stability.errors import SolverFailedError
from services.stability.highs import KHIGHS_INF, new_highs, run, run_warm_then_cold
from services.stability.loads import foot_split
from services.stability.model import checked_model
from services.stability.types import Block, LoadMap, RobotStance, StabilitySettings

LOAD_MAP_CAP_N: Final[float] = LATERAL_BOUND_N
"""Upper bound on a cell's admissible load: Appendix A.2's finite bound that keeps the program
bounded (a cell straight above the ground admits any load where crushing is not modelled)."""

LOAD_MAP_CAPACITY_MARGIN_N: Final[float] = 2.0 * STRICT_CAPACITY_EPS_N
"""Tension groups and compression sums stay this far below capacity in the limit-load LP,
strictly inside the verdict's failure tests, which allow STRICT_CAPACITY_EPS_N (Appendix A.2's
strict variant f <= T - eps)."""


def top_cells(blocks: Sequence[Block]) -> NDArray[np.int64]:
    """(n, 3) int64: the occupied cells with nothing directly above them, sorted."""
    cells = np.unique(np.concatenate([np.asarray(b.cells, dtype=np.int64) for b in blocks]), axis=0)
    above = {tuple(c) for c in cells}
    keep = [i for i, c in enumerate(cells) if (int(c[0]), int(c[1]), int(c[2]) + 1) not in above]
    return cells[keep]


def load_map(
    blocks: Sequence[Block],
    settings: StabilitySettings = StabilitySettings(),  # noqa: B008 (frozen, immutable)
    cells_of_interest: NDArray[np.int64] | None = None,
) -> LoadMap:
    """The largest admissible downward point load (newtons) on each walkable top cell, or, with
    ``cells_of_interest`` ((m, 3)), on those of them that are walkable top cells (one limit-load
    solve per cell: a stance check asks for the cells under its feet, a few dozen of the
    hundreds a large state has)."""
    t0 = time.perf_counter()
    if not blocks:
        checked_model(settings)
        return LoadMap(np.zeros((0, 3), dtype=np.int64), np.zeros(0), time.perf_counter() - t0)
    problem = prepare(blocks, settings)
    structure, lp, model = problem.structure, problem.lp, problem.model
    cells = top_cells(blocks)
    if cells_of_interest is not None:
        wanted = {tuple(int(v) for v in c) for c in np.asarray(cells_of_interest).reshape(-1, 3)}
        cells = cells[[(int(c[0]), int(c[1]), int(c[2])) in wanted for c in cells]]
        cells = cells.reshape(-1, 3)
    index = structure.lookup(cells)
    n_top = cells.shape[0]

    col_upper = lp.col_upper.copy()
    col_upper[lp.residual_cols.ravel()] = 0.0
    col_upper[lp.max_tension_col] = lp.tension_capacity_n - LOAD_MAP_CAPACITY_MARGIN_N
    row_lower, row_upper = lp.row_lower.copy(), lp.row_upper.copy()

    # one lambda column per top cell: minus its unit load's right-hand side, in its block's rows
    lam = _load_columns(problem, index)
    matrix = sp.hstack([lp.matrix, lam], format="csc")
    row_upper[lp.crush_rows] = settings.c_max_n - LOAD_MAP_CAPACITY_MARGIN_N
    n_col = matrix.shape[1]
    cost = np.concatenate([np.zeros(lp.n_col), -np.ones(n_top)])
    lower = np.concatenate([lp.col_lower, np.zeros(n_top)])
    upper = np.concatenate([col_upper, np.zeros(n_top)])

    # the bare state with the residuals fixed at 0 is a pure feasibility problem, on which the
    # dual simplex without presolve can stall (measured: > 2 min on a 1,000-voxel wall, 0.12 s
    # with presolve): the first solve presolves, the per-cell ones re-solve from its basis
    h = new_highs("on")
    status = h.passModel(
        n_col,
        matrix.shape[0],
        int(matrix.nnz),
        int(highspy.MatrixFormat.kColwise),
        int(highspy.ObjSense.kMinimize),
        0.0,
        cost,
        np.clip(lower, -KHIGHS_INF, KHIGHS_INF),
        np.clip(upper, -KHIGHS_INF, KHIGHS_INF),
        np.clip(row_lower, -KHIGHS_INF, KHIGHS_INF),
        np.clip(row_upper, -KHIGHS_INF, KHIGHS_INF),
        matrix.indptr.astype(np.int32),
        matrix.indices.astype(np.int32),
        matrix.data.astype(np.float64),
        np.zeros(n_col, dtype=np.int32),
    )
    if status != highspy.HighsStatus.kOk:
        raise SolverFailedError(f"HiGHS refused the load-map model ({status})")
    bare = run(h)
    if not bare.optimal and h.getModelStatus() != highspy.HighsModelStatus.kInfeasible:
        raise SolverFailedError(f"the load map's bare state ended {bare.status!r}")
    h.setOptionValue("presolve", "off")
    max_load = np.zeros(n_top)
    iterations, fallbacks = bare.iterations, 0
    if bare.optimal:
        for k in range(n_top):
            col = lp.n_col + k
            h.changeColBounds(col, 0.0, LOAD_MAP_CAP_N)
            solution, warm = run_warm_then_cold(h, matrix.shape[0], n_col)
            fallbacks += not warm
            if not solution.optimal:
                raise SolverFailedError(
                    f"limit-load LP for cell {tuple(int(v) for v in cells[k])} ended "
                    f"{solution.status!r}"
                )
            max_load[k] = max(0.0, -solution.objective)
            iterations += solution.iterations
            h.changeColBounds(col, 0.0, 0.0)
    return LoadMap(
        cells=cells,
        max_load_n=max_load,
        solve_s=time.perf_counter() - t0,
        extra={
            "state_stands": float(bare.optimal),
            "pitch_m": model.pitch_m,
            "layer_height_m": model.layer_height_m,
            "cap_n": LOAD_MAP_CAP_N,
            "iterations": float(iterations),
            "cold_fallbacks": float(fallbacks),
        },
    )


def _load_columns(problem: Problem, cell_index: NDArray[np.int64]) -> sp.csc_matrix:
    """(n_row, n_top) CSC: for each top cell, minus the right-hand side of a 1 N load on its top
    face (``assemble.load_rhs`` per cell), placed in the LP's balance rows."""
    structure, lp = problem.structure, problem.lp
    n_top = cell_index.size
    block_of = structure.owner[cell_index]
    scale = np.array([problem.model.pitch_m, problem.model.pitch_m, problem.model.layer_height_m])
    lever = (
        ((structure.cells[cell_index].astype(np.float64) + 0.5) - problem.topo.com_cells[block_of])
        * scale
        / problem.model.moment_scale_m
    )
    row_in_block = np.array([2, 3, 4], dtype=np.int64)
    values = np.column_stack([np.ones(n_top), lever[:, 1], -lever[:, 0]])
    rows = lp.balance_rows[ROWS_PER_BLOCK * block_of[:, None] + row_in_block]
    cols = np.broadcast_to(np.arange(n_top)[:, None], rows.shape)
    return sp.csc_matrix((-values.ravel(), (rows.ravel(), cols.ravel())), shape=(lp.n_row, n_top))


def stance_is_safe(load_map: LoadMap, stance: RobotStance) -> bool | None:
    """Whether ``stance`` is safe on the state of ``load_map`` by the convexity rule.

    True: sum over its foot cells of F_k / P_k <= 1 (sound, see the module docstring). False:
    the whole weight lands on one cell and exceeds that cell's P_k. None: the rule does not
    decide (a foot off the map's walkable cells, or the sum above 1): do an exact solve.
    """
    pitch = load_map.extra.get("pitch_m")
    height = load_map.extra.get("layer_height_m")
    if pitch is None or height is None:
        return None
    lookup = {tuple(int(v) for v in c): i for i, c in enumerate(load_map.cells)}
    feet: list[NDArray[np.int64]] = []
    for foot in stance.feet_cells:
        cells = np.asarray(foot, dtype=np.int64).reshape(-1, 3)
        if cells.shape[0] == 0 or any(tuple(int(v) for v in c) not in lookup for c in cells):
            return None
        feet.append(cells)
    if len(feet) != 2:
        return None
    scale = np.array([pitch, pitch, height])
    centroids = tuple(((f + [0.5, 0.5, 1.0]) * scale).mean(axis=0) for f in feet)
    com = None if stance.com_m is None else np.asarray(stance.com_m, dtype=np.float64)
    t = foot_split((centroids[0], centroids[1]), com)
    weight_n = stance.mass_kg * GRAVITY_M_PER_S2
    load: dict[int, float] = {}
    for foot, share in zip(feet, (1.0 - t, t), strict=True):
        for c in foot:
            i = lookup[(int(c[0]), int(c[1]), int(c[2]))]
            load[i] = load.get(i, 0.0) + weight_n * share / foot.shape[0]
    ratio = 0.0
    for i, force in load.items():
        if force <= 0.0:
            continue
        capacity = float(load_map.max_load_n[i])
        if capacity <= 0.0:
            ratio = np.inf
            break
        ratio += force / capacity
    if ratio <= 1.0:
        return True
    loaded = [i for i, f in load.items() if f > 0.0]
    if len(loaded) == 1 and load[loaded[0]] > float(load_map.max_load_n[loaded[0]]):
        return False
    return None
