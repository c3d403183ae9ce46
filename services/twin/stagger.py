"""Building-sequence order (§4.6): the stagger topological pass and the automatic order.

**Stagger pass.** The top course of a staggered block can overhang cells its own bottom course
does not cover, so the floor under that overhang must be built by another block first, its
*provider* (§4.6). ``stagger_order`` is a stable topological sort: a block depends on every
block of the sequence holding a cell right under one of its overhanging cells, and the pass
keeps the given order except where such a dependency forces a swap (Kahn's algorithm taking
the smallest given index whose providers are all placed). An overhang no block of the
sequence provides is not a dependency (the floor is the terrain's, or missing, which the
executor's support check reports). A dependency cycle, which no order can satisfy, is broken at
the smallest index left, so the pass always answers.

**Chains.** A chained stagger of Table D.2 (``2x8x2-o2-y-chain``, ``2x12x2-o2-y-chain``) is one
decision of the planner (§3.3's macro placements) but a bonded chain of ``2x4x2-o2-y`` blocks
on the lattice, and Table D.1, the catalog the executor places from, holds the member and not
the chain: ``expand_chains`` turns each chain into its members, which the robot carries and
places one at a time (a 2x8x2 chain is 600 mm long, twice the arm). The stagger pass then
orders the members: each one's overhang rests on the previous one's lower course.

**Automatic order.** When no planned sequence is supplied, blocks are ordered by height and
then across the layer (§4.6): by their lowest course, then from the far side of the layer
(largest i) toward the stock stripe on the -x side, then by j, so a robot never has to reach
over blocks it has just placed.

Pure module: no zenoh, no I/O.
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence

from proto.catalog import block as catalog_block
from proto.catalog import member_placements, placement_cells
from proto.messages import BlockPlacement

Cell = tuple[int, int, int]
"""A full-voxel cell (i, j, k)."""

SOLID_CUBE_BLOCK = "2x2"
"""The block the solid cubes of §6.5 (Fig. 6.9) are built from."""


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


def auto_order(blocks: Sequence[BlockPlacement]) -> list[int]:
    """§4.6's order when no sequence is supplied: by lowest course, then across the layer from
    the far side (largest i) toward the -x stock stripe, then by j."""

    def key(idx: int) -> tuple[int, int, int, int]:
        cells = cells_of(blocks[idx])
        return (min(c[2] for c in cells), -max(c[0] for c in cells), min(c[1] for c in cells), idx)

    return sorted(range(len(blocks)), key=key)


def solid_cube_blocks(n: int, origin: Cell = (0, 0, 0)) -> list[BlockPlacement]:
    """2x2 blocks filling an n x n x n cube (n even) from ``origin``, in the automatic order:
    layer by layer, each layer from the far (+x) side toward the -x stock stripe."""
    if n <= 0 or n % 2:
        raise ValueError(f"a cube of 2x2 blocks needs an even edge, not {n}")
    size = catalog_block(SOLID_CUBE_BLOCK).size_cells()
    ox, oy, oz = origin
    blocks = [
        BlockPlacement(block=SOLID_CUBE_BLOCK, yaw_quarter_turns=0, anchor=(ox + i, oy + j, oz + k))
        for k in range(0, n, size[2])
        for i in range(0, n, size[0])
        for j in range(0, n, size[1])
    ]
    return [blocks[i] for i in auto_order(blocks)]
