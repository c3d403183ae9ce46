"""The search planner: depth-first search over the RL planner's own placement table and mask.

It is the honest baseline of §6.2 (field notes: "a search over the identical mask"): the same
``BuildState`` and the same six predicates, so whatever it builds the policy could have built.
At each node it branches on the most constrained unfilled required cell of the lowest
unfinished layer (the one that the fewest legal placements cover, Algorithm X's rule), tries
those placements best-first by the reward's own preferences (a longer stagger chain, then a
larger block), and backtracks on a dead end, within a node budget and a time limit.

After each placement a lookahead backs off at once when some required cell of the layers it
touches has no cover left that could ever be placed (doomed: each overlaps a filled cell, is
blocked from above or can never be seated), the trap an eave or a cantilever deck sets when
the cells it must hang from are filled the wrong way. The placements covering that cell come
first, then every other legal placement: a cell whose
cover is illegal now (stagger safety waiting for a neighbour, as on a cantilever's deck) may
become coverable later, so restricting the branch to it would lose builds. States are
remembered by a Zobrist hash of the filled cells, so a dead state reached again by commuting
placements is not searched twice; a search that runs out of options has shown that no
sequence under this mask exists (a dead end), one that runs out of budget has not.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Final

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


@dataclass(frozen=True)
class Covers:
    """For each cell, the placements that cover it (CSR: ``rows[start[c]:start[c + 1]]``),
    and which placements could ever be seated (some cell below them is the floor or a cell a
    block may fill): the data of the search's doomed-cell lookahead."""

    start: NDArray[np.int64]
    rows: NDArray[np.int64]
    seatable: NDArray[np.bool_]


def covers(ws: Workspace) -> Covers:
    t = ws.table
    n = len(t)
    owner = np.repeat(np.arange(n, dtype=np.int64), t.n_cells)
    flat = t.cells[t.cells >= 0]
    order = np.argsort(flat, kind="stable")
    counts = np.bincount(flat, minlength=ws.size**3)
    start = np.zeros(ws.size**3 + 1, dtype=np.int64)
    np.cumsum(counts, out=start[1:])
    allowed = ws.allowed.reshape(-1)
    floor = ws.floor.reshape(-1)
    seats = ws.tables.seats
    valid = np.arange(seats.shape[1])[None, :] < ws.tables.n_seats[:, None]
    on_floor = (seats < 0) & valid
    on_cell = (seats >= 0) & valid
    floor_ok = np.where(on_floor, floor[np.where(on_floor, -1 - seats, 0)], False)
    cell_ok = np.where(on_cell, allowed[np.where(on_cell, seats, 0)], False)
    seatable: NDArray[np.bool_] = np.asarray((floor_ok | cell_ok).any(axis=1), dtype=bool)
    return Covers(start, owner[order], seatable)


@numba.njit(cache=True)
def _doomed(
    start: NDArray[np.int64], rows: NDArray[np.int64], seatable: NDArray[np.bool_],
    cells: NDArray[np.int64], n_cells: NDArray[np.int64], cols: NDArray[np.int64],
    col_tops: NDArray[np.int64], n_cols: NDArray[np.int64], occ: NDArray[np.bool_],
    top: NDArray[np.int64], required: NDArray[np.bool_], z_from: int, z_to: int, W: int,
) -> bool:  # fmt: skip
    """True when some unfilled required cell in layers z_from..z_to has no cover left that
    could still be placed: each overlaps a filled cell, has a filled cell above it in one of
    its columns (neither ever clears) or can never be seated."""
    for x in range(W):
        for y in range(W):
            for z in range(z_from, z_to + 1):
                c = (x * W + y) * W + z
                if not required[c] or occ[c]:
                    continue
                alive = False
                for k in range(start[c], start[c + 1]):
                    p = rows[k]
                    if not seatable[p]:
                        continue
                    ok = True
                    for j in range(n_cells[p]):
                        if occ[cells[p, j]]:
                            ok = False
                            break
                    if ok:
                        for j in range(n_cols[p]):
                            if top[cols[p, j]] > col_tops[p, j]:
                                ok = False
                                break
                    if ok:
                        alive = True
                        break
                if not alive:
                    return True
    return False


def doomed(state: BuildState, cov: Covers, z_from: int, z_to: int) -> bool:
    """Whether the state leaves a required cell in layers z_from..z_to that nothing can fill."""
    t, mt = state.ws.table, state.ws.tables
    required = state.ws.required.reshape(-1)
    z_top = min(z_to, t.size - 1)
    found: bool = _doomed(
        cov.start, cov.rows, cov.seatable, t.cells, t.n_cells, mt.cols, mt.col_tops,
        mt.n_cols, state.occ, state.top, required, z_from, z_top, t.size,
    )  # fmt: skip
    return bool(found)


@numba.njit(cache=True)
def _doomed_after(
    start: NDArray[np.int64], rows: NDArray[np.int64], seatable: NDArray[np.bool_],
    cells: NDArray[np.int64], n_cells: NDArray[np.int64], cols: NDArray[np.int64],
    col_tops: NDArray[np.int64], n_cols: NDArray[np.int64], occ: NDArray[np.bool_],
    top: NDArray[np.int64], required: NDArray[np.bool_], z_lo: NDArray[np.int64],
    candidates: NDArray[np.int64], W: int, out: NDArray[np.bool_],
) -> None:  # fmt: skip
    """``out[k]``: placing ``candidates[k]`` would leave the state doomed (``_doomed`` over
    the layers it starts in and the next, as the search's lookahead checks); ``occ`` and
    ``top`` are restored after each trial."""
    saved = top.copy()
    for k in range(candidates.size):
        q = candidates[k]
        for j in range(n_cells[q]):
            c = cells[q, j]
            occ[c] = True
            xy, z = c // W, c % W
            if z > top[xy]:
                top[xy] = z
        z0 = z_lo[q]
        out[k] = _doomed(
            start, rows, seatable, cells, n_cells, cols, col_tops, n_cols, occ, top, required,
            z0, min(z0 + 1, W - 1), W,
        )  # fmt: skip
        for j in range(n_cells[q]):
            c = cells[q, j]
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
    t, mt = state.ws.table, state.ws.tables
    doomed_after = np.zeros(len(idx), dtype=bool)
    _doomed_after(
        cov.start, cov.rows, cov.seatable, t.cells, t.n_cells, mt.cols, mt.col_tops,
        mt.n_cols, state.occ, state.top, state.ws.required.reshape(-1), mt.z_lo,
        idx.astype(np.int64), t.size, doomed_after,
    )  # fmt: skip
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
