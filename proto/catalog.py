"""The block catalog: Table D.1 (placement catalog) and Table D.2 (the planner's set).

A block is a set of cell offsets per course, so a staggered block is not a special case:
its upper course is simply offset from its lower one (Appendix D.1). Blocks are built from
their names by the naming rule under Table 2.1, never typed out cell by cell:

    {nx}x{ny}[x{courses}][-o{offset}[-{axes}]][-chain]

* ``nx x ny`` is the footprint in cells, ``nx`` along x and ``ny`` along y;
* ``courses`` (default 1) is the number of stacked courses;
* ``-o{offset}`` shifts every course above the first by ``offset`` cells relative to the one
  below, along ``axes`` (``x``, ``y`` or ``xy``); a 2x2 footprint is symmetric, so its axis may
  be left off (``2x2x2-o1``) and means ``x``;
* ``-chain`` (Table D.2) is a bonded chain of ``2x4x2-o{offset}-y`` blocks laid end to end
  along the offset axis: ``2x8x2-o2-y-chain`` is two of them, ``2x12x2-o2-y-chain`` three.
  One action places the whole chain (§3.3, macro placements).

Offsets are (dx, dy, dz) integer cells from the block's anchor, the minimum corner of its
footprint-aligned bounding box, so every offset is non-negative. Yaw orientations turn a
block by quarter turns about +z and re-anchor it at the new bounding box's minimum corner.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cache
from typing import Final

import numpy as np
from numpy.typing import NDArray

_NAME_RE: Final = re.compile(
    r"^(?P<nx>\d+)x(?P<ny>\d+)(?:x(?P<courses>\d+))?"
    r"(?:-o(?P<offset>\d+)(?:-(?P<axes>xy|x|y))?)?(?P<chain>-chain)?$"
)

CHAIN_MEMBER_LENGTH_CELLS: Final[int] = 4
"""Length along the chain axis of one member of a chained stagger (a 2x4x2 block)."""

YAW_QUARTER_TURNS: Final[tuple[int, ...]] = (0, 1, 2, 3)
"""The four yaw orientations: 0, 90, 180 and 270 degrees about +z."""


class BlockNameError(ValueError):
    """A block name that does not follow the naming rule under Table 2.1."""


@dataclass(frozen=True)
class BlockName:
    """A parsed block name."""

    nx: int
    ny: int
    courses: int
    offset_cells: int
    offset_axes: str
    chain: bool


def parse_block_name(name: str) -> BlockName:
    """Parse a name such as ``2x4x2-o2-y`` by the naming rule under Table 2.1."""
    match = _NAME_RE.match(name)
    if match is None:
        raise BlockNameError(f"block name {name!r} does not match NxM[xC][-oK[-x|y|xy]][-chain]")
    nx, ny = int(match["nx"]), int(match["ny"])
    courses = int(match["courses"] or 1)
    offset = int(match["offset"] or 0)
    axes = match["axes"] or ""
    chain = match["chain"] is not None
    if min(nx, ny, courses) < 1:
        raise BlockNameError(f"block name {name!r} has a zero dimension")
    if offset and courses < 2:
        raise BlockNameError(f"block name {name!r} offsets a course but has only one")
    if offset and not axes:
        if nx != ny:
            raise BlockNameError(
                f"block name {name!r}: a non-square footprint needs an offset axis"
            )
        axes = "x"
    if chain:
        if axes not in ("x", "y") or offset == 0:
            raise BlockNameError(f"chain {name!r} needs an offset along one axis")
        length = nx if axes == "x" else ny
        if length % CHAIN_MEMBER_LENGTH_CELLS or length < 2 * CHAIN_MEMBER_LENGTH_CELLS:
            raise BlockNameError(
                f"chain {name!r}: length {length} is not a multiple of "
                f"{CHAIN_MEMBER_LENGTH_CELLS} of at least two members"
            )
    return BlockName(nx, ny, courses, offset, axes, chain)


@dataclass(frozen=True)
class Block:
    """A catalog block: its name and its cells.

    offsets: (n_cells, 3) int64 cell offsets (dx, dy, dz) from the anchor, sorted, all >= 0.
    members: for a chain, the (name, (dx, dy, dz)) of each constituent block; empty otherwise.
    """

    name: str
    offsets: NDArray[np.int64]
    members: tuple[tuple[str, tuple[int, int, int]], ...] = ()

    @property
    def n_cells(self) -> int:
        return int(self.offsets.shape[0])

    @property
    def courses(self) -> int:
        return int(self.offsets[:, 2].max()) + 1

    def course(self, dz: int) -> NDArray[np.int64]:
        """(n, 2) int64: the (dx, dy) offsets of the cells in course ``dz``."""
        course: NDArray[np.int64] = self.offsets[self.offsets[:, 2] == dz][:, :2]
        return course

    def size_cells(self) -> tuple[int, int, int]:
        """Bounding-box size (x, y, z) in cells."""
        ext = self.offsets.max(axis=0) + 1
        return (int(ext[0]), int(ext[1]), int(ext[2]))

    def rotated(self, quarter_turns: int) -> NDArray[np.int64]:
        """(n_cells, 3) int64 offsets after ``quarter_turns`` yaw turns about +z, re-anchored;
        read-only and computed once per block and turn (the twin asks thousands of times)."""
        return _rotated(self.name, quarter_turns % 4)

    def orientations(self) -> tuple[NDArray[np.int64], ...]:
        """The four yaw orientations' offsets, in YAW_QUARTER_TURNS order (may repeat)."""
        return tuple(self.rotated(q) for q in YAW_QUARTER_TURNS)

    def distinct_orientations(self) -> tuple[int, ...]:
        """The quarter-turn counts that give distinct cell sets (1, 2 or 4 of them)."""
        seen: list[bytes] = []
        keep: list[int] = []
        for q in YAW_QUARTER_TURNS:
            key = self.rotated(q).tobytes()
            if key not in seen:
                seen.append(key)
                keep.append(q)
        return tuple(keep)


def _sorted_unique(offsets: NDArray[np.int64]) -> NDArray[np.int64]:
    unique: NDArray[np.int64] = np.unique(offsets, axis=0).astype(np.int64)
    return unique


def rotate_offsets(offsets: NDArray[np.int64], quarter_turns: int) -> NDArray[np.int64]:
    """Turn (n, 3) cell offsets by ``quarter_turns`` x 90 degrees about +z and re-anchor.

    One quarter turn maps (x, y) to (-y, x), counter-clockwise seen from above; the result is
    shifted so its bounding box starts at zero, and sorted. Exact in integers.
    """
    out = np.asarray(offsets, dtype=np.int64).copy()
    for _ in range(quarter_turns % 4):
        out = np.stack([-out[:, 1], out[:, 0], out[:, 2]], axis=1)
    out -= out.min(axis=0)
    return _sorted_unique(out)


def _course_offsets(parsed: BlockName) -> NDArray[np.int64]:
    cells: list[tuple[int, int, int]] = []
    for dz in range(parsed.courses):
        shift_x = dz * parsed.offset_cells if "x" in parsed.offset_axes else 0
        shift_y = dz * parsed.offset_cells if "y" in parsed.offset_axes else 0
        cells.extend(
            (shift_x + dx, shift_y + dy, dz) for dx in range(parsed.nx) for dy in range(parsed.ny)
        )
    return _sorted_unique(np.array(cells, dtype=np.int64))


def _chain(name: str, parsed: BlockName) -> Block:
    along_x = parsed.offset_axes == "x"
    length = parsed.nx if along_x else parsed.ny
    width = parsed.ny if along_x else parsed.nx
    member_name = (
        f"{CHAIN_MEMBER_LENGTH_CELLS}x{width}"
        if along_x
        else f"{width}x{CHAIN_MEMBER_LENGTH_CELLS}"
    ) + f"x{parsed.courses}-o{parsed.offset_cells}-{parsed.offset_axes}"
    member = block(member_name)
    parts: list[NDArray[np.int64]] = []
    members: list[tuple[str, tuple[int, int, int]]] = []
    for m in range(length // CHAIN_MEMBER_LENGTH_CELLS):
        step = m * CHAIN_MEMBER_LENGTH_CELLS
        shift = (step, 0, 0) if along_x else (0, step, 0)
        parts.append(member.offsets + np.array(shift, dtype=np.int64))
        members.append((member_name, shift))
    return Block(name, _sorted_unique(np.concatenate(parts)), tuple(members))


@cache
def _rotated(name: str, quarter_turns: int) -> NDArray[np.int64]:
    """``Block.rotated`` once per name and turn (a name fixes the block's cells), read-only."""
    out = rotate_offsets(block(name).offsets, quarter_turns)
    out.setflags(write=False)
    return out


@cache
def block(name: str) -> Block:
    """The block a name describes, built by the naming rule (cached)."""
    parsed = parse_block_name(name)
    if parsed.chain:
        return _chain(name, parsed)
    return Block(name, _course_offsets(parsed))


CATALOG_NAMES: Final[tuple[str, ...]] = (
    # single course
    "2x2",
    "2x3",
    "2x4",
    # two courses, aligned
    "2x2x2",
    "2x3x2",
    "2x4x2",
    # two courses, staggered
    "2x2x2-o1",
    "2x3x2-o1-x",
    "2x3x2-o1-y",
    "2x3x2-o2-y",
    "2x4x2-o1-x",
    "2x4x2-o1-y",
    "2x4x2-o2-y",
    "2x2x2-o1-xy",
    "2x3x2-o1-xy",
    "2x4x2-o1-xy",
    "3x2x2-o2-x",
)
"""Table D.1, in the table's order: the catalog the simulator and executor place from."""

INTERFACE_CATALOG_NAMES: Final[tuple[str, ...]] = CATALOG_NAMES[:-1]
"""The sixteen blocks of Table 2.1; ``3x2x2-o2-x`` is in the catalog but not the interface."""

PLANNER_BLOCK_NAMES: Final[tuple[str, ...]] = (
    "2x4",
    "2x3",
    "2x2",
    "2x4x2-o2-y",
    "2x8x2-o2-y-chain",
    "2x12x2-o2-y-chain",
    "3x2x2-o2-x",
)
"""Table D.2: the seven blocks the policy chooses among; the index is the block id."""


def catalog() -> tuple[Block, ...]:
    """Every block of Table D.1, in order."""
    return tuple(block(n) for n in CATALOG_NAMES)


def planner_blocks() -> tuple[Block, ...]:
    """The blocks of Table D.2, indexed by their planner id."""
    return tuple(block(n) for n in PLANNER_BLOCK_NAMES)


def placement_cells(
    name: str, yaw_quarter_turns: int, anchor: tuple[int, int, int]
) -> NDArray[np.int64]:
    """(n, 3) int64 cells of a placed block: anchor + the rotated block's offsets.

    Raises BlockNameError for a name the naming rule does not read."""
    return block(name).rotated(yaw_quarter_turns) + np.asarray(anchor, dtype=np.int64)


def _turned(offsets: NDArray[np.int64], quarter_turns: int) -> NDArray[np.int64]:
    """(n, 3) offsets turned as ``rotate_offsets`` turns them, neither re-anchored nor sorted."""
    out = np.asarray(offsets, dtype=np.int64)
    for _ in range(quarter_turns % 4):
        out = np.stack([-out[:, 1], out[:, 0], out[:, 2]], axis=1)
    return out


def member_placements(
    name: str, yaw_quarter_turns: int, anchor: tuple[int, int, int]
) -> list[tuple[str, int, tuple[int, int, int]]]:
    """A placed block as the Table D.1 blocks a robot places: a chain's members (name, yaw,
    anchor) in the chain's member order, each tiling its share of the chain's cells under the
    chain's own turn; any other block as itself."""
    spec = block(name)
    if not spec.members:
        return [(name, yaw_quarter_turns, anchor)]
    low = _turned(spec.offsets, yaw_quarter_turns).min(axis=0)
    out: list[tuple[str, int, tuple[int, int, int]]] = []
    for member_name, shift in spec.members:
        member = block(member_name).offsets + np.asarray(shift, dtype=np.int64)
        cells = _turned(member, yaw_quarter_turns) - low + np.asarray(anchor, dtype=np.int64)
        corner = (int(cells[:, 0].min()), int(cells[:, 1].min()), int(cells[:, 2].min()))
        out.append((member_name, yaw_quarter_turns, corner))
    return out


def placement_id(index: int, name: str) -> str:
    """The block id of the index-th placement of a structure: ``"{index}:{name}"``."""
    return f"{index}:{name}"
