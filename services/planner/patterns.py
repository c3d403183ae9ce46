"""Block patterns for a voxelised target (§3.2.2): which catalog blocks cover which cells.

Two strategies, both returning a ``PatternResult``:

* ``greedy_layers``: the previous pipeline's layer-by-layer cover, the baseline of Fig. 3.8a.
  Every layer is tiled by the same fixed scan, so identical layers get identical tilings and
  their seams line up from course to course;
* ``staggered_ilp``: an exact cover posed as a HiGHS MIP (``ilp.py`` has the program) whose
  objective penalises vertically aligned joints, which pushes it toward running bond.

A *joint* is a horizontal face between two adjacent covered cells of one layer that belong to
different blocks; an *aligned joint* is a joint in layer k directly above a joint in layer
k - 1 (the same face, one layer down). Cells no block can cover (an odd-area layer, a one-cell
ribbon) are reported in ``untileable``, never silently dropped.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from proto.catalog import CATALOG_NAMES, block
from proto.catalog import placement_cells as catalog_placement_cells
from proto.messages import BlockPlacement
from services.planner.ilp import DEFAULT_MIP_REL_GAP, CoverProblem, SolverError, solve_cover

SINGLE_COURSE_BLOCKS: Final[tuple[str, ...]] = ("2x4", "2x3", "2x2")
"""The single-course catalog blocks (Table D.1), largest first: greedy's set."""

GREEDY_ORDER: Final[tuple[tuple[str, int], ...]] = tuple(
    (name, q) for name in SINGLE_COURSE_BLOCKS for q in block(name).distinct_orientations()
)
"""(block, yaw quarter turns) in the order greedy tries them at each cell: largest block first,
q = 0 (long side along y) before q = 1 (long side along x)."""

ILP_BLOCKS: Final[tuple[str, ...]] = CATALOG_NAMES
"""The ILP's default set: all of Table D.1, single-course and two-course blocks."""

DEFAULT_TIME_LIMIT_S: Final[float] = 20.0
"""Default wall-clock limit of one MIP solve, seconds."""

EXACT_PHASE_SHARE: Final[float] = 0.5
"""Share of the time limit the ILP spends looking for an exact cover of the coverable cells
when greedy left cells uncovered, before it falls back to the largest partial cover."""

MIN_PHASE_S: Final[float] = 1.0
"""Least time, seconds, a MIP phase is given even when the limit is spent building it."""

_PAD: Final[int] = 8
"""Cells of margin around the target in the lookup grid: more than any block's extent."""

_AXES: Final[NDArray[np.int64]] = np.array([[1, 0, 0], [0, 1, 0]], dtype=np.int64)
"""The two horizontal face directions, +x and +y."""

_UP: Final[NDArray[np.int64]] = np.array([0, 0, 1], dtype=np.int64)


@dataclass(frozen=True)
class PatternResult:
    """A pattern of one target.

    placements: the blocks, in layer order for greedy (catalog names, yaw, anchor cell).
    untileable: (m, 3) int64 target cells no placement covers, sorted.
    strategy: "greedy" or "ilp". solve_s: wall time of the whole call, seconds.
    mip_gap: the MIP's relative gap (None for greedy). status: "complete" / "partial" for
    greedy, HiGHS's model status for the ILP. aligned_joints: see the module docstring.
    """

    placements: tuple[BlockPlacement, ...]
    untileable: NDArray[np.int64]
    strategy: str
    solve_s: float
    mip_gap: float | None
    status: str
    aligned_joints: int


def placement_cells(p: BlockPlacement) -> NDArray[np.int64]:
    """(n, 3) int64 cells of one placement: anchor + the rotated block's offsets."""
    return catalog_placement_cells(p.block, p.yaw_quarter_turns, p.anchor)


def blocks_of(result: PatternResult) -> list[tuple[str, NDArray[np.int64]]]:
    """(catalog name, (n, 3) int64 cells) of each placement, in order."""
    return [(p.block, placement_cells(p)) for p in result.placements]


def _as_cells(cells: ArrayLike) -> NDArray[np.int64]:
    arr = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
    unique: NDArray[np.int64] = np.unique(arr, axis=0)
    return unique


class _Index:
    """Cell -> row lookup on a padded dense grid. cells: (n, 3) int64, unique and sorted."""

    def __init__(self, cells: NDArray[np.int64]) -> None:
        self.cells = cells
        self.origin = (cells.min(axis=0) if cells.size else np.zeros(3, np.int64)) - _PAD
        top = cells.max(axis=0) if cells.size else np.zeros(3, np.int64)
        shape = tuple(int(v) for v in top - self.origin + _PAD + 1)
        self.grid = np.full(shape, -1, dtype=np.int64)
        rel = cells - self.origin
        self.grid[rel[:, 0], rel[:, 1], rel[:, 2]] = np.arange(cells.shape[0])

    def lookup(self, points: NDArray[np.int64]) -> NDArray[np.int64]:
        """(...,) int64 row of each (..., 3) point, -1 where the point is not a target cell."""
        rel = points - self.origin
        inside = np.all((rel >= 0) & (rel < np.array(self.grid.shape)), axis=-1)
        out = np.full(points.shape[:-1], -1, dtype=np.int64)
        r = rel[inside]
        out[inside] = self.grid[r[:, 0], r[:, 1], r[:, 2]]
        return out


def aligned_joints(placements: Sequence[BlockPlacement]) -> int:
    """Number of aligned vertical joints among the placements' cells (module docstring)."""
    if not placements:
        return 0
    parts = [placement_cells(p) for p in placements]
    cells = np.concatenate(parts)
    owner_of = np.concatenate([np.full(len(c), i) for i, c in enumerate(parts)])
    order = np.lexsort((cells[:, 2], cells[:, 1], cells[:, 0]))
    cells, owner_of = cells[order], owner_of[order]
    index = _Index(cells)
    count = 0
    below = index.lookup(cells - _UP)
    for e in _AXES:
        nb = index.lookup(cells + e)
        nb_below = index.lookup(cells - _UP + e)
        ok = (nb >= 0) & (below >= 0) & (nb_below >= 0)
        i = np.flatnonzero(ok)
        joint_here = owner_of[i] != owner_of[nb[i]]
        joint_below = owner_of[below[i]] != owner_of[nb_below[i]]
        count += int(np.count_nonzero(joint_here & joint_below))
    return count


def greedy_layers(cells: ArrayLike) -> PatternResult:
    """The previous pipeline's layer-by-layer cover (Fig. 3.8a baseline). Deterministic.

    cells: (n, 3) integer target cells. Layers are tiled bottom up; in each, cells are scanned
    in (x, y) order and at the first uncovered one the first ``GREEDY_ORDER`` entry whose cells
    (anchored there) are all uncovered target cells of the layer is placed. A cell where none
    fits is untileable.
    """
    t0 = time.perf_counter()
    target = _as_cells(cells)
    free = {tuple(int(v) for v in c) for c in target}
    placements: list[BlockPlacement] = []
    stuck: list[tuple[int, int, int]] = []
    order = np.lexsort((target[:, 1], target[:, 0], target[:, 2]))
    shapes = [(n, q, block(n).rotated(q)) for n, q in GREEDY_ORDER]
    for c in target[order]:
        anchor = (int(c[0]), int(c[1]), int(c[2]))
        if anchor not in free:
            continue
        for name, q, offsets in shapes:
            footprint = [tuple(int(v) for v in anchor + o) for o in offsets]
            if all(f in free for f in footprint):
                free.difference_update(footprint)
                placements.append(BlockPlacement(block=name, yaw_quarter_turns=q, anchor=anchor))
                break
        else:
            free.discard(anchor)
            stuck.append(anchor)
    untileable = _as_cells(np.array(stuck, dtype=np.int64).reshape(-1, 3))
    return PatternResult(
        placements=tuple(placements),
        untileable=untileable,
        strategy="greedy",
        solve_s=time.perf_counter() - t0,
        mip_gap=None,
        status="complete" if untileable.shape[0] == 0 else "partial",
        aligned_joints=aligned_joints(placements),
    )


@dataclass(frozen=True)
class _Candidates:
    """Every placement lying entirely on target cells. cells: per candidate, target rows."""

    placements: tuple[BlockPlacement, ...]
    cells: tuple[NDArray[np.int64], ...]
    faces: tuple[NDArray[np.int64], ...]


def _faces(index: _Index) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """face_id: (n, 2) int64, the face between cell i and its +x / +y neighbour, -1 if that is
    not a target cell; pairs: (n_pairs, 2) int64 (face, the same face one layer down)."""
    cells = index.cells
    face_id = np.full((cells.shape[0], 2), -1, dtype=np.int64)
    for d, e in enumerate(_AXES):
        has = index.lookup(cells + e) >= 0
        face_id[has, d] = 0
    mask = face_id >= 0
    face_id[mask] = np.arange(int(mask.sum()))
    below = index.lookup(cells - _UP)
    pairs: list[NDArray[np.int64]] = []
    for d in range(2):
        i = np.flatnonzero((face_id[:, d] >= 0) & (below >= 0))
        lower = face_id[below[i], d]
        keep = lower >= 0
        pairs.append(np.stack([face_id[i[keep], d], lower[keep]], axis=1))
    return face_id, np.concatenate(pairs).astype(np.int64)


def _candidates(index: _Index, face_id: NDArray[np.int64], names: Sequence[str]) -> _Candidates:
    placements: list[BlockPlacement] = []
    cand_cells: list[NDArray[np.int64]] = []
    cand_faces: list[NDArray[np.int64]] = []
    for name in names:
        b = block(name)
        for q in b.distinct_orientations():
            offs = b.rotated(q)
            anchors = index.cells - offs[0]  # every fit holds some target cell at offs[0]
            rows = index.lookup(anchors[:, None, :] + offs[None, :, :])  # (n, m)
            fits = np.flatnonzero(np.all(rows >= 0, axis=1))
            # Internal faces: offset o with o + e also in the block, per axis.
            inner: list[tuple[int, int]] = []
            keys = {tuple(int(v) for v in o): k for k, o in enumerate(offs)}
            for d, e in enumerate(_AXES):
                for k, o in enumerate(offs):
                    if tuple(int(v) for v in o + e) in keys:
                        inner.append((k, d))
            for a in fits:
                anchor = anchors[a]
                r = rows[a]
                placements.append(
                    BlockPlacement(
                        block=name,
                        yaw_quarter_turns=q,
                        anchor=(int(anchor[0]), int(anchor[1]), int(anchor[2])),
                    )
                )
                cand_cells.append(r)
                cand_faces.append(np.array([face_id[r[k], d] for k, d in inner], dtype=np.int64))
    return _Candidates(tuple(placements), tuple(cand_cells), tuple(cand_faces))


def _left(deadline: float) -> float:
    """Seconds to ``deadline`` (a ``time.perf_counter`` value), at least ``MIN_PHASE_S``."""
    return max(MIN_PHASE_S, deadline - time.perf_counter())


def staggered_ilp(
    cells: ArrayLike,
    time_limit_s: float = DEFAULT_TIME_LIMIT_S,
    blocks: Sequence[str] = ILP_BLOCKS,
    mip_rel_gap: float = DEFAULT_MIP_REL_GAP,
) -> PatternResult:
    """A staggered exact cover of ``cells`` by catalog blocks, as a HiGHS MIP.

    cells: (n, 3) integer target cells. One binary x_p per placement of a block of ``blocks``
    (every distinct yaw, every anchor) lying entirely on target cells; per target cell
    ``sum x_p <= 1``; per vertically stacked pair of horizontal faces (f in layer k above f' in
    layer k - 1) a continuous ``a_q >= 1 - s_f - s_f'`` where ``s_f`` = the sum of x_p over the
    placements holding face f inside them, so ``a_q`` = 1 exactly at an aligned joint. Minimise
    ``W * uncovered cells + sum a_q`` with ``W = n_pairs + 1``: the largest cover first (an exact
    cover whenever one exists), then the fewest aligned joints. Cells left uncovered are the
    ``untileable`` ones. A joint face next to an uncovered cell also counts in the MIP (there
    being no block there), but not in ``aligned_joints``, which counts covered cells only.

    Solved in phases within ``time_limit_s`` seconds in all. When the greedy layer cover (the
    MIP's start when ``blocks`` holds its blocks) is exact, an exact cover exists, and the rows
    become ``sum x_p = 1`` with ``W = 0``: the same optimum, found far faster (the equalities
    propagate where the weighted inequalities do not). Otherwise the exact program (``= 1`` on
    every cell some candidate holds) gets ``EXACT_PHASE_SHARE`` of the time; if it is
    infeasible or finds nothing, the weighted largest-cover program above gets the rest,
    started from greedy's cover so a time limit returns at least that. Raises ``SolverError``
    if HiGHS ends with no cover at all, which only a run without that start can.
    ``mip_gap`` is the incumbent's relative gap, ``status`` HiGHS's model status ("Optimal",
    "Time limit reached", ...).
    """
    t0 = time.perf_counter()
    target = _as_cells(cells)
    index = _Index(target)
    face_id, pairs = _faces(index)
    cand = _candidates(index, face_id, blocks)
    problem = CoverProblem(target.shape[0], cand.cells, cand.faces, pairs)
    start: NDArray[np.bool_] | None = None
    greedy_exact = False
    if set(SINGLE_COURSE_BLOCKS) <= set(blocks):
        greedy = greedy_layers(target)
        slot = {(p.block, p.yaw_quarter_turns, p.anchor): k for k, p in enumerate(cand.placements)}
        start = np.zeros(problem.n_cand, dtype=bool)
        for p in greedy.placements:
            start[slot[(p.block, p.yaw_quarter_turns, p.anchor)]] = True
        greedy_exact = greedy.untileable.shape[0] == 0
    deadline = t0 + time_limit_s
    if greedy_exact:
        solution = solve_cover(problem, _left(deadline), mip_rel_gap, start, exact=True)
    else:
        solution = solve_cover(
            problem, EXACT_PHASE_SHARE * _left(deadline), mip_rel_gap, exact=True
        )
        if not solution.feasible:
            solution = solve_cover(problem, _left(deadline), mip_rel_gap, start)
    if not solution.feasible:
        raise SolverError(f"HiGHS found no cover at all ({solution.status})")
    chosen = [cand.placements[k] for k in np.flatnonzero(solution.chosen)]
    covered = np.zeros(target.shape[0], dtype=bool)
    for k in np.flatnonzero(solution.chosen):
        covered[cand.cells[k]] = True
    return PatternResult(
        placements=tuple(chosen),
        untileable=target[~covered],
        strategy="ilp",
        solve_s=time.perf_counter() - t0,
        mip_gap=solution.mip_gap,
        status=solution.status,
        aligned_joints=aligned_joints(chosen),
    )
