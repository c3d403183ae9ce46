"""Build-order rules every service applies the same way (§4.6): chains as their members and
the stagger topological pass.

The top course of a staggered block can overhang cells its own bottom course does not cover,
so the floor under that overhang must be built by another block first, its *provider*.
``stagger_order`` is a stable topological sort: a block depends on every block of the sequence
holding a cell right under one of its overhanging cells, and the pass keeps the given order
except where such a dependency forces a swap (Kahn's algorithm taking the smallest given index
whose providers are all placed). An overhang no block of the sequence provides is not a
dependency (the floor is the terrain's, or missing). A dependency cycle, which no order can
satisfy, is broken at the smallest index left, so the pass always answers.

A chained stagger of Table D.2 is one planner decision but a bonded chain of ``2x4x2-o2-y``
blocks that robots place one at a time (``expand_chains``); its members interlock, so only the
stagger pass gives an order in which each comes straight down: the member whose lower course
lies under another's overhang goes first. The twin's build and the fleet both expand and order
the planner's sequence with these functions.
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence

from proto.catalog import member_placements, placement_cells
from proto.messages import BlockPlacement

Cell = tuple[int, int, int]
"""A full-voxel cell (i, j, k)."""


def cells_of(placement: BlockPlacement) -> list[Cell]:
    """The cells a placement fills, as (i, j, k) tuples."""
    i, j, k = placement.anchor
    arr = placement_cells(placement.block, placement.yaw_quarter_turns, (i, j, k))
    return [(int(i), int(j), int(k)) for i, j, k in arr]


def expand_chains(blocks: Sequence[BlockPlacement]) -> tuple[list[BlockPlacement], list[int]]:
    """The placements the robots make for ``blocks``: every block as it is, every chain as its
    members (module docstring, ``proto.catalog.member_placements``), in the chain's member
    order; and, for each, the index in ``blocks`` it came from."""
    units: list[BlockPlacement] = []
    source: list[int] = []
    for idx, b in enumerate(blocks):
        for name, yaw, anchor in member_placements(b.block, b.yaw_quarter_turns, b.anchor):
            units.append(BlockPlacement(block=name, yaw_quarter_turns=yaw, anchor=anchor))
            source.append(idx)
    return units, source


def overhang_floor(placement: BlockPlacement) -> list[Cell]:
    """The cells right under the overhang of every course above the block's first: the upper
    course's cells whose column the course below does not cover, one voxel down."""
    cells = cells_of(placement)
    by_k: dict[int, set[tuple[int, int]]] = {}
    for i, j, k in cells:
        by_k.setdefault(k, set()).add((i, j))
    k0 = min(by_k)
    out: list[Cell] = []
    for k in sorted(by_k):
        if k == k0:
            continue
        below = by_k.get(k - 1, set())
        out.extend((i, j, k - 1) for i, j in sorted(by_k[k] - below))
    return out


def providers(blocks: Sequence[BlockPlacement]) -> list[set[int]]:
    """For each block, the indices of the blocks in ``blocks`` that fill the floor under its
    overhang (never itself)."""
    owner: dict[Cell, int] = {}
    for idx, b in enumerate(blocks):
        for c in cells_of(b):
            owner.setdefault(c, idx)
    deps: list[set[int]] = []
    for idx, b in enumerate(blocks):
        need = {owner[c] for c in overhang_floor(b) if c in owner}
        need.discard(idx)
        deps.append(need)
    return deps


def stagger_order(blocks: Sequence[BlockPlacement]) -> list[int]:
    """The indices of ``blocks`` in build order: the given order, except that no block comes
    before a provider of the floor under its overhang (§4.6's stable topological pass)."""
    deps = providers(blocks)
    waiting = [len(d) for d in deps]
    users: list[list[int]] = [[] for _ in blocks]
    for idx, d in enumerate(deps):
        for p in d:
            users[p].append(idx)
    ready = [idx for idx, n in enumerate(waiting) if n == 0]
    heapq.heapify(ready)
    done = [False] * len(blocks)
    order: list[int] = []
    for _ in range(len(blocks)):  # each pass places exactly one block
        # A cycle leaves nothing ready: no order satisfies it, break it at the smallest index.
        idx = heapq.heappop(ready) if ready else min(i for i, d in enumerate(done) if not d)
        done[idx] = True
        order.append(idx)
        for u in users[idx]:
            waiting[u] -= 1
            if waiting[u] == 0 and not done[u]:
                heapq.heappush(ready, u)
    return order
