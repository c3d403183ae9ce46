"""The search planner: depth-first search over the RL planner's own placement table and mask.

It is the honest baseline of §6.2 (field notes: "a search over the identical mask"): the same
``BuildState`` and the same six predicates, so whatever it builds the policy could have built.
At each node it branches on the most constrained unfilled required cell of the lowest
unfinished layer (the one that the fewest legal placements cover, Algorithm X's rule), tries
those placements best-first by the reward's own preferences (a longer stagger chain, then a
larger block), and backtracks on a dead end, within a node budget and a time limit.

After each placement a lookahead backs off at once when some required cell of the layers it
touches has no cover left that could ever be placed (doomed: each overlaps a filled cell, is
blocked from above, can never be seated, or waits on a seat or a sealed cell that no other
block could fill without overlapping it), the trap an eave or a cantilever deck sets when the
cells it must hang from are filled the wrong way. At a node, the placements covering the
most constrained cell come first, then every other legal placement: a cell whose
cover is illegal now (stagger safety waiting for a neighbour, as on a cantilever's deck) may
become coverable later, so restricting the branch to it would lose builds. States are
remembered by a Zobrist hash of the filled cells, so a dead state reached again by commuting
placements is not searched twice; a search that runs out of options has shown that no
sequence under this mask exists (a dead end), one that runs out of budget has not.

The seat-and-seal test of ``doomed`` is the eave's. The policy's mask uses the same lookahead
(``env``), and on tiny-house-v1's 504-voxel eave band (window 1, courses 12-15; cantilever
warm start, default settings) with seed 0 a training episode built the band after 27,148 env
steps with the test; without it the policy stalled at 0.972 coverage after 84,480 steps and
neither the guided nor the plain search finished it. Seeds 1 and 2 still stop on patience at
84,480 steps with it (the guided search finishes seed 2's band, not seed 1's). It costs the
search planner little: 20,000 nodes on that band in 3.0 s with it, 1.6 s without.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Final, NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from services.planner.placements import STAGGER_ROLE
from services.planner.state import BuildState, Workspace

NODE_BUDGET: Final[int] = 20_000
"""Placements the search may try per workspace before it gives up (field notes, Table D:
feasible 16^3 patches need one node per block; 20k is ~50 full backtracks of a large patch)."""

TIME_LIMIT_S: Final[float] = 30.0
"""Wall-clock limit per workspace, seconds."""

_ROLE_RANK: Final[dict[str, int]] = {"triple": 3, "chained": 2, "single": 1, "flat": 0}


@dataclass(frozen=True)
class SearchSettings:
    node_budget: int = NODE_BUDGET
    """Placements tried before giving up."""
    time_limit_s: float = TIME_LIMIT_S
    """Wall-clock limit, seconds."""


@dataclass
class SearchResult:
    """The best build found: complete, or the deepest partial one with why it stopped.

    placements: table rows in build order. legal_counts: legal placements at each step of the
    returned sequence (the branching factor of Fig. 6.3b). stop: "complete", "dead_end" (no
    option left anywhere), "budget" or "time".
    """

    placements: list[int]
    coverage: float
    complete: bool
    stop: str
    nodes: int
    backtracks: int
    solve_s: float
    legal_counts: list[int] = field(default_factory=list)


class Covers(NamedTuple):
    """The data of the doomed-cell lookahead, as one tuple the compiled kernels take.

    start, rows: for each cell, the placements that cover it (CSR: ``rows[start[c]:start[c +
    1]]``). seatable: (n,) placements that could ever be seated (some cell below them is the
    floor or a cell a block may fill). colbits: (n, words) uint64 each placement's footprint
    columns as a bit set (column x * W + y is bit (x * W + y) % 64 of word (x * W + y) // 64).
    The rest are the workspace's placement table, mask tables, required cells and floor, flat
    (``PlacementTable``, ``mask.MaskTables``)."""

    start: NDArray[np.int64]
    rows: NDArray[np.int64]
    seatable: NDArray[np.bool_]
    colbits: NDArray[np.uint64]
    cells: NDArray[np.int64]
    n_cells: NDArray[np.int64]
    cols: NDArray[np.int64]
    col_tops: NDArray[np.int64]
    n_cols: NDArray[np.int64]
    seats: NDArray[np.int64]
    n_seats: NDArray[np.int64]
    seals: NDArray[np.int64]
    n_seals: NDArray[np.int64]
    z_lo: NDArray[np.int64]
    required: NDArray[np.bool_]
    floor: NDArray[np.bool_]
    W: int


def covers(ws: Workspace) -> Covers:
    t, mt = ws.table, ws.tables
    n = len(t)
    owner = np.repeat(np.arange(n, dtype=np.int64), t.n_cells)
    flat = t.cells[t.cells >= 0]
    order = np.argsort(flat, kind="stable")
    counts = np.bincount(flat, minlength=ws.size**3)
    start = np.zeros(ws.size**3 + 1, dtype=np.int64)
    np.cumsum(counts, out=start[1:])
    allowed = ws.allowed.reshape(-1)
    floor = ws.floor.reshape(-1)
    seats = mt.seats
    valid = np.arange(seats.shape[1])[None, :] < mt.n_seats[:, None]
    on_floor = (seats < 0) & valid
    on_cell = (seats >= 0) & valid
    floor_ok = np.where(on_floor, floor[np.where(on_floor, -1 - seats, 0)], False)
    cell_ok = np.where(on_cell, allowed[np.where(on_cell, seats, 0)], False)
    seatable: NDArray[np.bool_] = np.asarray((floor_ok | cell_ok).any(axis=1), dtype=bool)
    colbits = np.zeros((n, (ws.size**2 + 63) // 64), dtype=np.uint64)
    for i in range(n):
        for col in mt.cols[i, : mt.n_cols[i]]:
            colbits[i, col // 64] |= np.uint64(1) << np.uint64(col % 64)
    return Covers(
        start, owner[order], seatable, colbits, t.cells, t.n_cells, mt.cols, mt.col_tops,
        mt.n_cols, mt.seats, mt.n_seats, mt.seals, mt.n_seals, mt.z_lo,
        ws.required.reshape(-1), floor, t.size,
    )  # fmt: skip


@numba.njit(cache=True)
def _alive_cells(
    cv: Covers, occ: NDArray[np.bool_], top: NDArray[np.int64], cells: NDArray[np.int64],
    alive: NDArray[np.bool_], deps: NDArray[np.uint64], stop: bool,
) -> int:  # fmt: skip
    """For each cell of ``cells`` (each an unfilled required cell), whether some cover of it
    could still be placed, in ``alive``, and the columns that cover's life depends on, in
    ``deps`` (a row per cell). Returns the index of the first dead cell, or -1; with ``stop``
    it returns there.

    A cover could still be placed when it could be seated at all, overlaps no filled cell, has
    no filled cell above it in any of its columns (neither ever clears), one of its seats is
    the floor or a filled cell (support, B.4 predicate 5), and every required cell its upper
    course would seal is filled (stagger safety, predicate 4). Failing only the last two, it
    still could when, for a seat and for each unfilled sealed cell, some other block that
    could be placed as far as the filled cells go (the first three tests) covers that cell
    without overlapping the cover: that deeper test is tried last, on the covers the first pass
    held back. While nothing is placed in ``deps``'s columns (the cover's and those blocks'),
    the cover stays alive.

    One loop with no calls: the kernel runs once per lookahead and once per candidate."""
    words = cv.colbits.shape[1]
    mark = np.zeros(occ.size, dtype=np.bool_)
    wanting = np.empty(cv.rows.size, dtype=np.int64)
    first_dead = -1
    for i in range(cells.size):
        c = cells[i]
        found = -1
        n_wanting = 0
        for deep in (False, True):
            n_try = cv.start[c + 1] - cv.start[c] if not deep else n_wanting
            for k in range(n_try):
                p = cv.rows[cv.start[c] + k] if not deep else wanting[k]
                if not deep:  # placeable at all (the deep pass only sees placeable covers)
                    ok = cv.seatable[p]
                    for j in range(cv.n_cells[p]):
                        if ok and occ[cv.cells[p, j]]:
                            ok = False
                    for j in range(cv.n_cols[p]):
                        if ok and top[cv.cols[p, j]] > cv.col_tops[p, j]:
                            ok = False
                    if not ok:
                        continue
                else:
                    for j in range(cv.n_cells[p]):
                        mark[cv.cells[p, j]] = True
                for w in range(words):
                    deps[i, w] = cv.colbits[p, w]
                ok = True
                for j in range(cv.n_seals[p] + cv.n_seats[p]):
                    seal = j < cv.n_seals[p]
                    s = cv.seals[p, j] if seal else cv.seats[p, j - cv.n_seals[p]]
                    if seal:
                        done = not cv.required[s] or occ[s]
                    elif s < 0:
                        done = cv.floor[-1 - s]
                    else:
                        done = occ[s]
                    if not done and deep and s >= 0:  # a filler for s beside p
                        for kk in range(cv.start[s], cv.start[s + 1]):
                            r = cv.rows[kk]
                            fits = cv.seatable[r]
                            for jj in range(cv.n_cells[r]):
                                if fits and (occ[cv.cells[r, jj]] or mark[cv.cells[r, jj]]):
                                    fits = False
                            for jj in range(cv.n_cols[r]):
                                if fits and top[cv.cols[r, jj]] > cv.col_tops[r, jj]:
                                    fits = False
                            if fits:
                                for w in range(words):
                                    deps[i, w] |= cv.colbits[r, w]
                                done = True
                                break
                    if seal and not done:
                        ok = False
                        break
                    if not seal:
                        if done:
                            break  # one seat carries it
                        if j == cv.n_seals[p] + cv.n_seats[p] - 1:
                            ok = False
                if cv.n_seats[p] == 0:
                    ok = False
                if deep:
                    for j in range(cv.n_cells[p]):
                        mark[cv.cells[p, j]] = False
                if ok:
                    found = p
                    break
                if not deep:
                    wanting[n_wanting] = p
                    n_wanting += 1
            if found >= 0:
                break
        alive[i] = found >= 0
        if found < 0 and first_dead < 0:
            first_dead = i
            if stop:
                return first_dead
    return first_dead


@numba.njit(cache=True)
def _open_cells(cv: Covers, occ: NDArray[np.bool_], z_from: int, z_to: int) -> NDArray[np.int64]:
    """The unfilled required cells of layers z_from..z_to, layer by layer."""
    W = cv.W
    n = 0
    for z in range(z_from, z_to + 1):
        for xy in range(W * W):
            n += cv.required[xy * W + z] and not occ[xy * W + z]
    out = np.empty(n, dtype=np.int64)
    i = 0
    for z in range(z_from, z_to + 1):
        for xy in range(W * W):
            c = xy * W + z
            if cv.required[c] and not occ[c]:
                out[i] = c
                i += 1
    return out


@numba.njit(cache=True)
def _doomed(
    cv: Covers, occ: NDArray[np.bool_], top: NDArray[np.int64], z_from: int, z_to: int
) -> bool:
    """Some unfilled required cell of layers z_from..z_to has no cover that could still be
    placed (``_alive_cells``)."""
    cells = _open_cells(cv, occ, z_from, z_to)
    alive = np.zeros(cells.size, dtype=np.bool_)
    deps = np.zeros((cells.size, cv.colbits.shape[1]), dtype=np.uint64)
    return _alive_cells(cv, occ, top, cells, alive, deps, True) >= 0


def doomed(state: BuildState, cov: Covers, z_from: int, z_to: int) -> bool:
    """Whether the state leaves a required cell in layers z_from..z_to that nothing can fill
    (``_alive_cells``)."""
    return bool(_doomed(cov, state.occ, state.top, z_from, min(z_to, cov.W - 1)))


@numba.njit(cache=True)
def _doomed_after(
    cv: Covers, occ: NDArray[np.bool_], top: NDArray[np.int64], open_cells: NDArray[np.int64],
    candidates: NDArray[np.int64], out: NDArray[np.bool_],
) -> None:  # fmt: skip
    """``out[k]``: placing ``candidates[k]`` would leave the state doomed in the layer it
    starts in or the next (``doomed``); ``occ`` and ``top`` are restored after each trial.
    ``open_cells``: the unfilled required cells of every layer some candidate starts in and of
    the next, layer by layer (``_open_cells``).

    Each open cell's witness (a cover that keeps it alive now, and the columns its life
    depends on) is found once; after a candidate, only the cells whose witness shares a column
    with it are tested again. A placement never revives a cell it does not fill (a block that
    fills the seat or seal of a dead cover would have been that cover's filler), so a cell
    dead now stays dead unless the candidate fills it."""
    W = cv.W
    words = cv.colbits.shape[1]
    n = open_cells.size
    alive = np.zeros(n, dtype=np.bool_)
    deps = np.zeros((n, words), dtype=np.uint64)
    _alive_cells(cv, occ, top, open_cells, alive, deps, False)
    layer_start = np.full(W + 1, n, dtype=np.int64)
    for i in range(n - 1, -1, -1):
        layer_start[open_cells[i] % W] = i
    for z in range(W - 1, -1, -1):
        layer_start[z] = min(layer_start[z], layer_start[z + 1])
    again = np.empty(n, dtype=np.int64)
    again_alive = np.zeros(n, dtype=np.bool_)
    again_deps = np.zeros((n, words), dtype=np.uint64)
    saved = top.copy()
    for k in range(candidates.size):
        q = candidates[k]
        for j in range(cv.n_cells[q]):
            c = cv.cells[q, j]
            occ[c] = True
            top[c // W] = max(top[c // W], c % W)
        z0 = cv.z_lo[q]
        doom = False
        m = 0
        for i in range(layer_start[z0], layer_start[min(z0 + 1, W - 1) + 1]):
            c = open_cells[i]
            if occ[c]:
                continue
            if not alive[i]:
                doom = True
                break
            for w in range(words):
                if deps[i, w] & cv.colbits[q, w]:
                    again[m] = c
                    m += 1
                    break
        if not doom and m:
            doom = _alive_cells(cv, occ, top, again[:m], again_alive, again_deps, True) >= 0
        out[k] = doom
        for j in range(cv.n_cells[q]):
            c = cv.cells[q, j]
            occ[c] = False
            top[c // W] = saved[c // W]


def lookahead(state: BuildState, cov: Covers, legal: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The legal placements after which no required cell of the layers they touch is left
    without a cover that could still be placed (``doomed``): the residual guard of B.4
    carried to every cell, one placement ahead. Sound, so it loses no build: a doomed state
    has no completion. When every legal placement dooms the state, ``legal`` itself (the
    episode then ends at its dead end as before)."""
    idx = np.flatnonzero(legal)
    if len(idx) == 0:
        return legal
    z_lo = cov.z_lo[idx]
    cells = _open_cells(cov, state.occ, int(z_lo.min()), min(int(z_lo.max()) + 1, cov.W - 1))
    doomed_after = np.zeros(len(idx), dtype=bool)
    _doomed_after(cov, state.occ, state.top, cells, idx.astype(np.int64), doomed_after)
    if doomed_after.all():
        return legal
    out = np.zeros_like(legal)
    out[idx[~doomed_after]] = True
    return out


def preference(ws: Workspace) -> NDArray[np.int64]:
    """(n,) rank of each placement, higher first: stagger role, then cells."""
    t = ws.table
    role = np.array(
        [_ROLE_RANK[STAGGER_ROLE[t.block_name(i)]] for i in range(len(t))], dtype=np.int64
    )
    rank: NDArray[np.int64] = role * 1000 + t.n_cells
    return rank


def focus_covers(state: BuildState, idx: NDArray[np.int64]) -> NDArray[np.bool_] | None:
    """Of the legal placements ``idx``, those that cover the most constrained open cell: the
    unfilled required cell of the lowest unfinished layer that the fewest of them cover
    (Algorithm X's branching rule). None when none of them covers such a cell."""
    t = state.ws.table
    W = t.size
    cells = t.cells[idx]
    layer = int(np.flatnonzero(state.layer_left)[0]) if state.layer_left.any() else 0
    flat = cells[cells >= 0]
    need = state.ws.required.reshape(-1)[flat] & ~state.occ[flat] & (flat % W == layer)
    counts = np.bincount(flat[need], minlength=W**3)
    open_cells = np.flatnonzero(counts)
    if not len(open_cells):
        return None
    cell = int(open_cells[np.argmin(counts[open_cells])])
    covering: NDArray[np.bool_] = (cells == cell).any(axis=1)
    return covering


def constrained_order(
    state: BuildState, legal: NDArray[np.bool_], rank: NDArray[np.floating] | NDArray[np.int64]
) -> list[int]:
    """Every legal placement: those covering the most constrained open cell first
    (``focus_covers``), each group by ``rank`` (per table row, higher first), so the search
    stays complete while it tries the forced moves early."""
    idx = np.flatnonzero(legal)
    if not len(idx):
        return []
    covers = focus_covers(state, idx)
    if covers is None:
        covers = np.ones(len(idx), dtype=bool)
    order = np.lexsort((idx, -rank[idx], ~covers))
    return [int(i) for i in idx[order]]


Order = Callable[[BuildState, NDArray[np.bool_]], list[int]]
"""Which legal placements a node tries, best first (default: ``constrained_order``)."""


def search_plan(
    ws: Workspace, settings: SearchSettings | None = None, order: Order | None = None
) -> SearchResult:
    """Depth-first search for a sequence covering every required cell of ``ws``.

    order: the placements to try at a node, best first; by default those covering the most
    constrained cell first, each group by the reward's preferences. The learner passes its
    policy's ranking instead (``learn.guided_search``)."""
    settings = settings or SearchSettings()
    rank = preference(ws)
    cov = covers(ws)
    state = BuildState(ws)
    legal = state.legal()
    doomed(state, cov, 0, 0)  # compiled (or loaded) here, so the time limit is the search's
    t0 = time.perf_counter()
    zobrist = np.random.default_rng(0).integers(0, 2**63, size=ws.size**3, dtype=np.int64)
    h = 0
    dead: set[int] = set()

    def choices(st: BuildState, lg: NDArray[np.bool_]) -> list[int]:
        return order(st, lg) if order is not None else constrained_order(st, lg, rank)

    stack: list[tuple[list[int], int]] = [(choices(state, legal), 0)]
    counts: list[int] = [int(legal.sum())]
    best: tuple[float, list[int], list[int]] = (state.coverage, [], [])
    nodes = backtracks = 0
    stop = "dead_end"
    while stack:
        if state.complete:
            stop = "complete"
            break
        if nodes >= settings.node_budget:
            stop = "budget"
            break
        if time.perf_counter() - t0 > settings.time_limit_s:
            stop = "time"
            break
        options, k = stack[-1]
        if k >= len(options):
            stack.pop()
            counts.pop()
            dead.add(h)
            if state.placed:
                h ^= int(np.bitwise_xor.reduce(zobrist[state.cells_of(state.undo())]))
                backtracks += 1
            continue
        stack[-1] = (options, k + 1)
        h_next = h ^ int(np.bitwise_xor.reduce(zobrist[state.cells_of(options[k])]))
        if h_next in dead:
            continue
        state.place(options[k])
        h = h_next
        nodes += 1
        z_lo = int(ws.tables.z_lo[options[k]])
        if doomed(state, cov, z_lo, z_lo + 1):
            dead.add(h)
            h ^= int(np.bitwise_xor.reduce(zobrist[state.cells_of(state.undo())]))
            backtracks += 1
            continue
        legal = state.legal()
        counts.append(int(legal.sum()))
        if state.coverage > best[0]:
            best = (state.coverage, list(state.placed), list(counts))
        stack.append((choices(state, legal), 0))
    if state.complete:
        best = (1.0, list(state.placed), list(counts))
    coverage, placements, legal_counts = best
    return SearchResult(
        placements=placements,
        coverage=coverage,
        complete=coverage >= 1.0 and bool(placements or ws.n_required == 0),
        stop=stop,
        nodes=nodes,
        backtracks=backtracks,
        solve_s=time.perf_counter() - t0,
        legal_counts=legal_counts[: len(placements) + 1],
    )
