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

The chain expansion and the stagger pass live in ``proto.order`` (the fleet applies them too)
and are re-exported here. Pure module: no zenoh, no I/O.
"""

from __future__ import annotations

from collections.abc import Sequence

from proto.catalog import block as catalog_block
from proto.messages import BlockPlacement
from proto.order import (
    Cell,
    cells_of,
    expand_chains,
    overhang_floor,
    providers,
    stagger_order,
)

__all__ = [
    "SOLID_CUBE_BLOCK",
    "Cell",
    "auto_order",
    "cells_of",
    "expand_chains",
    "overhang_floor",
    "providers",
    "solid_cube_blocks",
    "stagger_order",
]

SOLID_CUBE_BLOCK = "2x2"
"""The block the solid cubes of §6.5 (Fig. 6.9) are built from."""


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
