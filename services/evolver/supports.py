"""Support-based stabilisation (thesis §3.2.1, Figure 3.9, §6.1): prop an unstable structure up
with sacrificial support blocks until the stability verdict clears.

Two strategies, both iterating *flag, add supports, re-analyse* until the verdict is stable,
the iteration budget is spent, or nothing new can be added (never an endless loop):

* ``simple_columns``: under each flagged block, one column of 2x2 support blocks (catalog
  ``"2x2"``, one cell high) dropped straight down to the ground or to the first layer below
  that holds an occupied cell. The column goes under the part of the block *farthest from what
  holds it* (its contacts with other blocks, supports and the ground): the tip of an overhang.
* ``tree_supports``: from the same starting footprint under each flagged block, a Dijkstra
  search on the lattice of 2x2 footprints down to the ground, to a stable region (cells of
  blocks the oracle does not flag) or into support already placed. Each step goes one layer
  down and at most one cell sideways, so every support block rests on at least half of the one
  below it (a slicer's tree with a 45 degree branch angle). A path pays 4 voxels for each new
  support block and nothing for reusing one, so later branches merge into earlier trunks.
  When several blocks are flagged at once, a round props only those that do not touch one
  already chosen (the others are often held through their clips once a neighbour stands),
  and plans the round four ways (highest or lowest start first; ties broken towards the
  starts' centroid so trunks lean together, or towards straight branches), keeping the plan
  with the fewest new support blocks. The oracle is called once per round, never on plans.

Supports are returned separately from the structure, ids ``"support:0"``, ``"support:1"``...;
they never overlap the structure or each other, and each stands on the ground (layer 0) or on
an occupied cell.

The oracle is injected, this module imports no service. ``Oracle`` takes the blocks as
``(block_id, cells)`` pairs, cells (n, 3) int64 lattice indices (i, j, k), k = 0 the ground
layer, and returns the ids of the failing blocks (empty: stable). In-process, a caller wraps
``services.stability.equilibrium.analyse`` (build ``Block(block_id, cells)`` from each pair and
return ``tuple(v.block_id for v in report.failing)``; the tests do exactly that). When the
evolver runs as a service it will wire the oracle over the bus instead: a function that sends
the blocks as a stability ``analyse`` request to the stability service's queryable, waits for
the reply and returns the failing ids from the report; the strategies here stay unchanged.
"""

from __future__ import annotations

import copy
import heapq
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from proto.catalog import block

BlockCells = tuple[str, NDArray[np.int64]]
"""One block: its id and its (n_cells, 3) int64 lattice cells (i, j, k), k = 0 on the ground."""

Oracle = Callable[[Sequence[BlockCells]], tuple[str, ...]]
"""The stability oracle: blocks in, ids of the failing blocks out (empty tuple: stable)."""

Cell = tuple[int, int, int]
Footprint = tuple[int, int, int]
"""A support block's position: (i, j) of its footprint's minimum corner and its layer k."""

SUPPORT_BLOCK: Final[str] = "2x2"
"""The catalog block every support is built from: a 2x2 footprint, one cell high."""

SUPPORT_PREFIX: Final[str] = "support:"
"""Support ids are this prefix and a running index, never a structure id."""

MAX_ITERATIONS: Final[int] = 20
"""Default budget of add-and-re-analyse rounds (one oracle call each, after the first)."""

MAX_SEARCH_NODES: Final[int] = 20_000
"""Footprints one tree search may expand before it gives up on that branch."""

SEARCH_MARGIN_CELLS: Final[int] = 6
"""How far (cells) outside the structure's (i, j) bounding box a tree branch may wander."""

MIN_BEARING_CELLS: Final[int] = 2
"""Cells of a support block's bottom that must rest on stable cells for a branch to end there
(half of a 2x2 footprint); on the ground (layer 0) a branch always ends."""

SUPPORT_OFFSETS: Final[NDArray[np.int64]] = block(SUPPORT_BLOCK).rotated(0)
"""(4, 3) int64 cell offsets of a support block."""

TREE_ORDERS: Final[tuple[bool, ...]] = (True, False)
"""Orders in which a tree round grows its branches, planned each (True: highest start first,
so lower branches merge into its trunk; False: lowest first, so higher ones land on them)."""

_CELL_VOXELS: Final[int] = int(SUPPORT_OFFSETS.shape[0])
_LATERAL_STEPS: Final[tuple[tuple[int, int], ...]] = ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1))
_NEIGHBOURS: Final[tuple[Cell, ...]] = (
    (1, 0, 0),
    (-1, 0, 0),
    (0, 1, 0),
    (0, -1, 0),
    (0, 0, -1),
    (0, 0, 1),
)


@dataclass(frozen=True)
class SupportResult:
    """What a strategy added and where it ended.

    supports: the support blocks, (id, (4, 3) int64 cells), in the order they were placed.
    support_voxels / structure_voxels: cell counts; fraction = support / structure voxels.
    iterations: add-and-re-analyse rounds run. stable: the last verdict cleared. failing: ids
    the last verdict still flags. reason: "stable", "budget exhausted", "no path" (tree) or
    "nothing to add" (columns). seconds: wall-clock time, oracle calls included.
    """

    supports: tuple[BlockCells, ...]
    support_voxels: int
    structure_voxels: int
    fraction: float
    iterations: int
    stable: bool
    failing: tuple[str, ...]
    reason: str
    seconds: float


def footprint_cells(fp: Footprint) -> list[Cell]:
    """The four cells of a support block at ``fp``."""
    i, j, k = fp
    return [(i + int(d[0]), j + int(d[1]), k + int(d[2])) for d in SUPPORT_OFFSETS]


class _Scene:
    """Occupancy of the structure and the supports placed so far: cell -> block id."""

    def __init__(self, blocks: Sequence[BlockCells]) -> None:
        self.structure: list[BlockCells] = [
            (bid, np.asarray(cells, dtype=np.int64).reshape(-1, 3)) for bid, cells in blocks
        ]
        self.owner: dict[Cell, str] = {}
        self.cells_of: dict[str, list[Cell]] = {}
        for bid, cells in self.structure:
            if bid.startswith(SUPPORT_PREFIX):
                raise ValueError(f"structure id {bid!r} uses the support prefix")
            own = [(int(c[0]), int(c[1]), int(c[2])) for c in cells]
            self.cells_of[bid] = own
            for c in own:
                self.owner[c] = bid
        self.supports: list[BlockCells] = []
        self.support_at: dict[Footprint, str] = {}
        all_cells = np.concatenate([c for _, c in self.structure]) if self.structure else None
        if all_cells is None or all_cells.size == 0:
            self.lo, self.hi = (0, 0), (0, 0)
        else:
            self.lo = (int(all_cells[:, 0].min()), int(all_cells[:, 1].min()))
            self.hi = (int(all_cells[:, 0].max()), int(all_cells[:, 1].max()))

    def all_blocks(self) -> list[BlockCells]:
        return self.structure + self.supports

    def is_support(self, bid: str) -> bool:
        return bid.startswith(SUPPORT_PREFIX)

    def free(self, fp: Footprint) -> bool:
        return fp[2] >= 0 and all(c not in self.owner for c in footprint_cells(fp))

    def add(self, fp: Footprint) -> str:
        """Place a support block at ``fp`` (its cells must be free); returns its id."""
        cells = footprint_cells(fp)
        if fp[2] < 0 or any(c in self.owner for c in cells):
            raise ValueError(f"support at {fp} overlaps an occupied cell")
        bid = f"{SUPPORT_PREFIX}{len(self.supports)}"
        for c in cells:
            self.owner[c] = bid
        self.cells_of[bid] = cells
        self.support_at[fp] = bid
        self.supports.append((bid, np.asarray(cells, dtype=np.int64)))
        return bid

    def touching(self, bid: str) -> set[str]:
        """Ids of the blocks sharing a face with ``bid``."""
        out: set[str] = set()
        for c in self.cells_of.get(bid, []):
            for d in _NEIGHBOURS:
                owner = self.owner.get((c[0] + d[0], c[1] + d[1], c[2] + d[2]))
                if owner is not None and owner != bid:
                    out.add(owner)
        return out

    def start(self, bid: str) -> Footprint | None:
        """The footprint just under ``bid`` farthest from what holds it, or ``None``.

        Candidates are free footprints one layer under the block's cells (all four cells
        under the block if any such exist, else at least MIN_BEARING_CELLS). The block is held
        by its contacts: its cells on the ground or next to (beside, below, above) a cell of
        another block. The chosen candidate maximises the smallest distance from its centre
        to a contact cell; ties go to the lowest (k, i, j)."""
        own = self.cells_of.get(bid, [])
        mine = set(own)
        contacts: list[Cell] = []
        for c in own:
            if c[2] == 0:
                contacts.append(c)
                continue
            for d in _NEIGHBOURS:
                n = (c[0] + d[0], c[1] + d[1], c[2] + d[2])
                if n in self.owner and n not in mine:
                    contacts.append(c)
                    break
        best: tuple[tuple[int, float, int, int, int], Footprint] | None = None
        pts = np.asarray(contacts, dtype=np.float64).reshape(-1, 3)
        for c in own:
            for di in (0, -1):
                for dj in (0, -1):
                    fp = (c[0] + di, c[1] + dj, c[2] - 1)
                    if not self.free(fp):
                        continue
                    bearing = sum((x, y, z + 1) in mine for x, y, z in footprint_cells(fp))
                    if bearing < MIN_BEARING_CELLS:
                        continue
                    centre = np.array([fp[0] + 0.5, fp[1] + 0.5, fp[2] + 1.0])
                    dist = float(np.min(np.linalg.norm(pts - centre, axis=1))) if len(pts) else 0.0
                    key = (int(bearing == _CELL_VOXELS), dist, -fp[2], -fp[0], -fp[1])
                    if best is None or key > best[0]:
                        best = (key, fp)
        return None if best is None else best[1]


def _spread(scene: _Scene, flagged: Sequence[str]) -> list[str]:
    """A subset of ``flagged`` in which no two blocks share a face (greedy, in order): a
    propped block holds its flagged neighbours through their clips, so the next verdict often
    clears them without a branch of their own."""
    chosen: list[str] = []
    blocked: set[str] = set()
    for bid in flagged:
        if bid in blocked:
            continue
        chosen.append(bid)
        blocked |= scene.touching(bid)
    return chosen


def _column(scene: _Scene, top: Footprint) -> list[Footprint]:
    """Footprints of a column from ``top`` straight down to the ground or to the first layer
    whose footprint holds an occupied cell (the column then stands on it)."""
    column: list[Footprint] = []
    i, j, k = top
    while k >= 0 and scene.free((i, j, k)):
        column.append((i, j, k))
        k -= 1
    return column


def _flagged(scene: _Scene, failing: Iterable[str]) -> list[str]:
    """The failing ids that name blocks of this scene, in scene order."""
    fail = set(failing)
    return [bid for bid, _ in scene.all_blocks() if bid in fail]


def _run(
    blocks: Sequence[BlockCells],
    oracle: Oracle,
    max_iterations: int,
    add_round: Callable[[_Scene, tuple[str, ...]], int],
    stuck_reason: str,
) -> SupportResult:
    """The shared loop: analyse, and while anything fails and budget is left, add supports
    with ``add_round`` (returns how many blocks it placed) and analyse again."""
    if max_iterations < 0:
        raise ValueError("max_iterations must be >= 0")
    t0 = time.perf_counter()
    scene = _Scene(blocks)
    failing = tuple(oracle(scene.all_blocks()))
    iterations = 0
    reason = "stable"
    while failing:
        if iterations >= max_iterations:
            reason = "budget exhausted"
            break
        if add_round(scene, failing) == 0:
            reason = stuck_reason
            break
        iterations += 1
        failing = tuple(oracle(scene.all_blocks()))
    structure_voxels = sum(int(c.shape[0]) for _, c in scene.structure)
    support_voxels = sum(int(c.shape[0]) for _, c in scene.supports)
    return SupportResult(
        supports=tuple(scene.supports),
        support_voxels=support_voxels,
        structure_voxels=structure_voxels,
        fraction=support_voxels / structure_voxels if structure_voxels else 0.0,
        iterations=iterations,
        stable=not failing,
        failing=failing,
        reason=reason,
        seconds=time.perf_counter() - t0,
    )


def simple_columns(
    blocks: Sequence[BlockCells], oracle: Oracle, max_iterations: int = MAX_ITERATIONS
) -> SupportResult:
    """§3.2.1's simple remedy: each round, under every flagged block, one 2x2 column straight
    down (from the footprint farthest from the block's contacts) to the ground or the first
    occupied layer; re-analyse; repeat. Ends "stable", "budget exhausted" after
    ``max_iterations`` rounds, or "nothing to add" when no flagged block has a free footprint
    under it left."""

    def add_round(scene: _Scene, failing: tuple[str, ...]) -> int:
        placed = 0
        for bid in _flagged(scene, failing):
            top = scene.start(bid)
            if top is None:
                continue
            for fp in _column(scene, top):
                scene.add(fp)
                placed += 1
        return placed

    return _run(blocks, oracle, max_iterations, add_round, "nothing to add")


def _search(
    scene: _Scene, start: Footprint, stable_cells: set[Cell], pull: tuple[float, float] | None
) -> list[Footprint] | None:
    """Cheapest branch from ``start`` down to a goal, as footprints top to bottom, or ``None``.

    Cost, compared lexicographically: new support voxels (reused support blocks cost 0), then
    the summed lateral distance of its footprints from ``pull`` (the flagged starts' centroid)
    or, without one, the number of sideways steps. A footprint is a goal on layer 0 or when at
    least MIN_BEARING_CELLS of the cells under it belong to stable blocks (structure or
    support). Gives up after MAX_SEARCH_NODES expansions."""
    lo_i, lo_j = scene.lo[0] - SEARCH_MARGIN_CELLS, scene.lo[1] - SEARCH_MARGIN_CELLS
    hi_i, hi_j = scene.hi[0] + SEARCH_MARGIN_CELLS, scene.hi[1] + SEARCH_MARGIN_CELLS

    def usable(fp: Footprint) -> bool:
        return (
            lo_i <= fp[0] <= hi_i
            and lo_j <= fp[1] <= hi_j
            and (fp in scene.support_at or scene.free(fp))
        )

    def node_cost(fp: Footprint, prev: Footprint | None) -> tuple[int, float]:
        voxels = 0 if fp in scene.support_at else _CELL_VOXELS
        if pull is not None:
            return voxels, abs(fp[0] + 0.5 - pull[0]) + abs(fp[1] + 0.5 - pull[1])
        sideways = 0.0 if prev is None or prev[:2] == fp[:2] else 1.0
        return voxels, sideways

    def goal(fp: Footprint) -> bool:
        if fp[2] == 0:
            return True
        below = sum((i, j, k - 1) in stable_cells for i, j, k in footprint_cells(fp))
        return below >= MIN_BEARING_CELLS

    if not usable(start):
        return None
    first = node_cost(start, None)
    heap: list[tuple[int, float, int, Footprint]] = [(first[0], first[1], 0, start)]
    best: dict[Footprint, tuple[int, float]] = {start: first}
    parent: dict[Footprint, Footprint | None] = {start: None}
    expanded = 0
    tick = 0
    while heap:
        voxels, extra, _, fp = heapq.heappop(heap)
        if best.get(fp, (voxels, extra)) < (voxels, extra):
            continue
        if goal(fp):
            path = [fp]
            while (p := parent[path[-1]]) is not None:
                path.append(p)
            return path[::-1]
        expanded += 1
        if expanded > MAX_SEARCH_NODES:
            return None
        for di, dj in _LATERAL_STEPS:
            nxt = (fp[0] + di, fp[1] + dj, fp[2] - 1)
            if nxt[2] < 0 or not usable(nxt):
                continue
            step = node_cost(nxt, fp)
            cost = (voxels + step[0], extra + step[1])
            if nxt not in best or cost < best[nxt]:
                best[nxt] = cost
                parent[nxt] = fp
                tick += 1
                heapq.heappush(heap, (cost[0], cost[1], tick, nxt))
    return None


def _tree_plan(
    scene: _Scene,
    fail: set[str],
    starts: Sequence[Footprint],
    pull: tuple[float, float] | None,
) -> list[Footprint]:
    """The new support footprints of one round's branches from ``starts``, in that order
    (each branch may land on the ones before it), planned on a copy: ``scene`` is unchanged."""
    trial = copy.deepcopy(scene)
    stable_cells = {c for c, owner in trial.owner.items() if owner not in fail}
    placed: list[Footprint] = []
    for start in starts:
        if not (start in trial.support_at or trial.free(start)):
            continue
        path = _search(trial, start, stable_cells, pull)
        for fp in path or []:
            if fp not in trial.support_at:
                stable_cells.update(trial.cells_of[trial.add(fp)])
                placed.append(fp)
    return placed


def _tree_plans(
    scene: _Scene, fail: set[str], starts: Sequence[Footprint]
) -> Iterable[list[Footprint]]:
    """Candidate rounds (TREE_ORDERS x with and without the centroid pull); the caller keeps
    the one with the fewest new support blocks, the first on a tie."""
    unique = sorted(set(starts))
    pulls: list[tuple[float, float] | None] = [None]
    if len(unique) > 1:
        pulls.insert(
            0,
            (
                float(np.mean([s[0] + 0.5 for s in unique])),
                float(np.mean([s[1] + 0.5 for s in unique])),
            ),
        )
    for high_first in TREE_ORDERS:
        ordered = sorted(unique, key=lambda s: (-s[2] if high_first else s[2], s[0], s[1]))
        for pull in pulls:
            yield _tree_plan(scene, fail, ordered, pull)


def tree_supports(
    blocks: Sequence[BlockCells], oracle: Oracle, max_iterations: int = MAX_ITERATIONS
) -> SupportResult:
    """§3.2.1's smart tree supports: each round, from under every flagged block (the same
    starting footprint as ``simple_columns``), the cheapest branch down to the ground, a stable
    region or support already placed (reuse is free, so branches merge into shared trunks);
    re-analyse; repeat. Ends "stable", "budget exhausted" after ``max_iterations`` rounds, or
    "no path" when no flagged block gets a new branch."""

    def add_round(scene: _Scene, failing: tuple[str, ...]) -> int:
        fail = set(failing)
        proppable = [bid for bid in _flagged(scene, failing) if scene.start(bid) is not None]
        starts = [s for bid in _spread(scene, proppable) if (s := scene.start(bid)) is not None]
        best: list[Footprint] | None = None
        for plan in _tree_plans(scene, fail, starts):
            if plan and (best is None or len(plan) < len(best)):
                best = plan
        for fp in best or []:
            scene.add(fp)
        return len(best or [])

    return _run(blocks, oracle, max_iterations, add_round, "no path")
