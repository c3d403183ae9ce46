"""The search planner: depth-first search over the RL planner's own placement table and mask.

It is the honest baseline of §6.2 (field notes: "a search over the identical mask"): the same
``BuildState`` and the same six predicates, so whatever it builds the policy could have built.
At each node it branches on the most constrained unfilled required cell of the lowest
unfinished layer (the one that the fewest legal placements cover, Algorithm X's rule), tries
those placements best-first by the reward's own preferences (a longer stagger chain, then a
larger block), and backtracks on a dead end, within a node budget and a time limit.

The placements covering that cell come first, then every other legal placement: a cell whose
cover is illegal now (stagger safety waiting for a neighbour, as on a cantilever's deck) may
become coverable later, so restricting the branch to it would lose builds. States are
remembered by a Zobrist hash of the filled cells, so a dead state reached again by commuting
placements is not searched twice; a search that runs out of options has shown that no
sequence under this mask exists (a dead end), one that runs out of budget has not.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Final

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


def preference(ws: Workspace) -> NDArray[np.int64]:
    """(n,) rank of each placement, higher first: stagger role, then cells."""
    t = ws.table
    role = np.array(
        [_ROLE_RANK[STAGGER_ROLE[t.block_name(i)]] for i in range(len(t))], dtype=np.int64
    )
    rank: NDArray[np.int64] = role * 1000 + t.n_cells
    return rank


def _options(state: BuildState, legal: NDArray[np.bool_], rank: NDArray[np.int64]) -> list[int]:
    """Every legal placement: those covering the most constrained open cell first, each group
    best first, so the search stays complete while it tries the forced moves early."""
    idx = np.flatnonzero(legal)
    if not len(idx):
        return []
    t = state.ws.table
    W = t.size
    cells = t.cells[idx]
    valid = cells >= 0
    layer = int(np.flatnonzero(state.layer_left)[0]) if state.layer_left.any() else 0
    flat = cells[valid]
    need = state.ws.required.reshape(-1)[flat] & ~state.occ[flat] & (flat % W == layer)
    counts = np.bincount(flat[need], minlength=W**3)
    open_cells = np.flatnonzero(counts)
    covers = np.ones(len(idx), dtype=bool)
    if len(open_cells):
        cell = int(open_cells[np.argmin(counts[open_cells])])
        covers = (cells == cell).any(axis=1)
    order = np.lexsort((idx, -rank[idx], ~covers))
    return [int(i) for i in idx[order]]


def search_plan(ws: Workspace, settings: SearchSettings | None = None) -> SearchResult:
    """Depth-first search for a sequence covering every required cell of ``ws``."""
    settings = settings or SearchSettings()
    t0 = time.perf_counter()
    rank = preference(ws)
    state = BuildState(ws)
    zobrist = np.random.default_rng(0).integers(0, 2**63, size=ws.size**3, dtype=np.int64)
    h = 0
    dead: set[int] = set()
    legal = state.legal()
    stack: list[tuple[list[int], int]] = [(_options(state, legal, rank), 0)]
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
        legal = state.legal()
        counts.append(int(legal.sum()))
        if state.coverage > best[0]:
            best = (state.coverage, list(state.placed), list(counts))
        stack.append((_options(state, legal, rank), 0))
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
