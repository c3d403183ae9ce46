"""Example structures shared by the tests and the bench: built from ``proto.catalog`` blocks.

* ``staircase()``: the six-block staircase "loaded like Figures 3.6 and 3.7", and the robot on
  its top step (``staircase_robot()``);
* ``cantilever(k)``: a beam overhanging a 2x2 column by k cells (the hand calculation of the
  k at which it fails is in ``tests/services/stability/test_equilibrium.py``);
* ``stack(n)``: a column of n 2x2x2 blocks;
* ``running_bond(...)``: walls and slabs of 2x4 or 2x4x2 blocks in running bond (the bench's
  structures of 100 to 10,000 voxels).
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import NDArray

from proto.catalog import block
from services.stability.types import Block, RobotStance


def place(name: str, anchor: tuple[int, int, int], block_id: str, quarter_turns: int = 0) -> Block:
    """The catalog block ``name`` turned by ``quarter_turns`` with its anchor at ``anchor``."""
    offsets = block(name).rotated(quarter_turns)
    return Block(block_id, offsets + np.asarray(anchor, dtype=np.int64))


STAIR_BLOCK: Final[str] = "2x2"
"""Each step of the staircase: a 2x2 block (Table D.1)."""

STAIR_STEPS: Final[int] = 6
"""Blocks in the staircase (Figure 3.6 has six)."""

STAIR_STEP_CELLS: Final[tuple[int, int]] = (1, 1)
"""How far each step reaches out over the one below, (x, y) cells: a diagonal stair in which
every step rests on one corner cell of the step below and overhangs it by three."""


def staircase(steps: int = STAIR_STEPS) -> list[Block]:
    """Blocks ``s0`` (on the ground) to ``s{steps-1}``: 2x2 blocks, each one layer up and
    STAIR_STEP_CELLS further out than the one below, so every step hangs off a single corner
    interface of its support and the whole flight leans out over the ground block."""
    dx, dy = STAIR_STEP_CELLS
    return [place(STAIR_BLOCK, (dx * i, dy * i, i), f"s{i}") for i in range(steps)]


def staircase_robot(steps: int = STAIR_STEPS) -> RobotStance:
    """A robot on the top step, its two 2x1 feet side by side along x covering the step's four
    top cells (centre of mass unknown: 50/50, eq. 3.7)."""
    dx, dy = STAIR_STEP_CELLS
    k = steps - 1
    x, y = dx * k, dy * k
    foot_a = np.array([[x, y, k], [x + 1, y, k]], dtype=np.int64)
    foot_b = np.array([[x, y + 1, k], [x + 1, y + 1, k]], dtype=np.int64)
    return RobotStance(feet_cells=(foot_a, foot_b))


def stack(n: int, name: str = "2x2x2") -> list[Block]:
    """A column of ``n`` copies of ``name`` straight above one another, ids ``c0``...``c{n-1}``."""
    height = block(name).size_cells()[2]
    return [place(name, (0, 0, height * i), f"c{i}") for i in range(n)]


def cantilever(k: int) -> list[Block]:
    """A 2x2x2 column and on it a (k + 2) x 2 beam whose last k cells overhang along +x.

    The beam is named by the catalog's naming rule (``"{k+2}x2"``), the one block outside
    Table D.1 the examples use: an overhang held by clips has to be a single block.
    """
    return [place("2x2x2", (0, 0, 0), "column"), place(f"{k + 2}x2", (0, 0, 2), "beam")]


def running_bond(length_x: int, width_y: int, courses: int, name: str = "2x4") -> list[Block]:
    """A wall (width 2) or slab of ``name`` blocks ("2x4" or "2x4x2"), 4 along x and 2 along y,
    in running bond: each row and each course shifted by half a block against its neighbours,
    row ends filled with 2x2 (or 2x2x2) blocks. Lengths in cells, even; ``courses`` counts
    block courses (a 2x4x2 course is two layers). Blocks are listed course by course, so the
    list is a build order."""
    if length_x % 2 or width_y % 2 or length_x < 4:
        raise ValueError("running_bond needs an even length >= 4 and an even width")
    height = block(name).size_cells()[2]
    filler = "2x2" if height == 1 else "2x2x2"
    blocks: list[Block] = []
    for c in range(courses):
        z = c * height
        for r in range(width_y // 2):
            y = 2 * r
            x = 2 if (c + r) % 2 else 0
            if x:
                blocks.append(place(filler, (0, y, z), f"f{c}.{r}.0"))
            while x + 4 <= length_x:
                blocks.append(place(name, (x, y, z), f"b{c}.{r}.{x}", quarter_turns=1))
                x += 4
            if x < length_x:
                blocks.append(place(filler, (x, y, z), f"f{c}.{r}.{x}"))
    return blocks


def voxels(blocks: list[Block]) -> int:
    """Total cells of ``blocks``."""
    return int(sum(np.asarray(b.cells).shape[0] for b in blocks))


def cells_of(blocks: list[Block]) -> NDArray[np.int64]:
    """(n, 3) int64 all cells of ``blocks``."""
    return np.concatenate([np.asarray(b.cells, dtype=np.int64) for b in blocks])
