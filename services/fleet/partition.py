"""Work partition and gated waves for one structure's fleet (§5.1.2, Fig. 5.3a-c).

**Stock stripes.** A structure's robots draw from stock stripes around its footprint: the
front/back pair first (the -x and +x faces), then the left/right bands (-y, +y), then a second
stripe on each face and so on, the stripes of one face spread evenly along it. A stripe is the
footprint of the climb column a robot stands on to pick up, flush against the face: two cells
deep and ``width`` cells along the face (Fig. 5.3d's 2x4 pedestal and column, or the twin's own
2x2 pad; ``services.fleet.column``). A stripe may also be given (a column dragged anywhere,
into the structure too, §5.1.2).

**Partition.** Every block goes to the robot of the nearest stripe: the plan distance, in
cells, from the block's footprint centre to the stripe's pad centre (ties to the lower robot
index), among the stripes whose pad can rise to the block's course (a pad is raised by climb
plates dropped from the structure beside it, so a face with nothing built near it keeps its
robot on the ground). No rule is authored per structure: move a robot to another face and the
partition re-evaluates (§5.1.2).

**Gated waves.** Blocks are grouped into tiers by their lowest course; tier k is released only
once tier k - 1 is complete (Fig. 5.3c), so no robot builds itself into a dead end above work
that is not there yet. Within a tier each robot keeps the certified order of its own blocks.

Pure module: no zenoh, no I/O.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Final, Literal

import numpy as np

from proto.catalog import placement_cells
from proto.messages import BlockPlacement

Face = Literal["-x", "+x", "-y", "+y"]
"""A face of a footprint."""

FACE_ORDER: Final[tuple[Face, ...]] = ("-x", "+x", "-y", "+y")
"""The order stripes are handed out: the front/back pair, then the left/right bands."""

PAD_CELLS: Final[int] = 2
"""A climb column is two cells deep from the face (Fig. 5.3d), and the twin's stock pad 2x2."""

COLUMN_WIDTH_CELLS: Final[Mapping[str, int]] = {"pedestal": 4, "plates": PAD_CELLS}
"""A climb column's extent along its face by kind: Fig. 5.3d's 2x4 pedestal and plates, the
twin's 2x2 pad (``services.fleet.column``)."""

CLIMB_REACH_CELLS: Final[int] = 2
"""How far from its pad (plan cells) the structure a robot stands on to drop a climb plate
may be: the pad's own width (the gestures reach a 2x2 seat from a stripe beside it)."""

Column = tuple[int, int]


@dataclass(frozen=True)
class Stripe:
    """A robot's stock stripe: the face it stands against (the robot faces away from it,
    towards the structure) and its column's minimum corner; ``width`` cells along the face,
    ``PAD_CELLS`` deep."""

    robot: int
    face: Face
    pad_i: int
    pad_j: int
    width: int = PAD_CELLS

    @property
    def size_cells(self) -> tuple[int, int]:
        """The column's extent in plan, (along i, along j)."""
        return (PAD_CELLS, self.width) if self.face in ("-x", "+x") else (self.width, PAD_CELLS)

    @property
    def columns(self) -> frozenset[Column]:
        """The plan cells of the column's footprint."""
        di, dj = self.size_cells
        return frozenset((self.pad_i + a, self.pad_j + b) for a in range(di) for b in range(dj))

    @property
    def centre(self) -> tuple[float, float]:
        """The column's centre in plan, cell units (a cell's centre is at index + 0.5)."""
        di, dj = self.size_cells
        return self.pad_i + di / 2, self.pad_j + dj / 2


def footprint(blocks: Sequence[BlockPlacement]) -> tuple[int, int, int, int]:
    """(i0, j0, i1, j1), inclusive, of every block's cells."""
    cells = np.concatenate(
        [placement_cells(b.block, b.yaw_quarter_turns, b.anchor) for b in blocks]
    )
    lo, hi = cells.min(axis=0), cells.max(axis=0)
    return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])


def stock_stripes(
    blocks: Sequence[BlockPlacement],
    robots: int,
    faces: Sequence[Face] = FACE_ORDER,
    width: int = PAD_CELLS,
) -> list[Stripe]:
    """One stripe per robot (module docstring): robot r on face ``faces[r % len(faces)]``,
    the stripes of one face at equal spacing along it, each ``width`` cells along it."""
    if robots < 1:
        raise ValueError(f"a fleet needs at least one robot, not {robots}")
    i0, j0, i1, j1 = footprint(blocks)
    per_face = {f: [r for r in range(robots) if faces[r % len(faces)] == f] for f in faces}
    out: list[Stripe] = []
    for face, members in per_face.items():
        n = len(members)
        for slot, r in enumerate(members):
            if face in ("-x", "+x"):  # along j
                lo, hi = j0, j1
            else:
                lo, hi = i0, i1
            # the slot's centre along the face, as a pad's minimum corner
            along = lo + (hi - lo + 1) * (2 * slot + 1) // (2 * n) - width // 2
            if face == "-x":
                out.append(Stripe(r, face, i0 - PAD_CELLS, along, width))
            elif face == "+x":
                out.append(Stripe(r, face, i1 + 1, along, width))
            elif face == "-y":
                out.append(Stripe(r, face, along, j0 - PAD_CELLS, width))
            else:
                out.append(Stripe(r, face, along, j1 + 1, width))
    return sorted(out, key=lambda s: s.robot)


def block_centre(b: BlockPlacement) -> tuple[float, float]:
    """The block's footprint centre in plan, cell units."""
    cells = placement_cells(b.block, b.yaw_quarter_turns, b.anchor)
    return float(cells[:, 0].mean()) + 0.5, float(cells[:, 1].mean()) + 0.5


def climb_limits(blocks: Sequence[BlockPlacement], stripes: Sequence[Stripe]) -> dict[int, int]:
    """For each stripe's robot, the highest course its pad can rise to: a climb plate at
    course c is dropped by the robot standing on the structure beside the pad at course c or
    c + 1, so the pad rises past c only where the structure has a cell of course c or c + 1
    within ``CLIMB_REACH_CELLS`` of the pad."""
    courses: dict[Column, set[int]] = {}
    for b in blocks:
        for i, j, k in placement_cells(b.block, b.yaw_quarter_turns, b.anchor).tolist():
            courses.setdefault((i, j), set()).add(k)
    out: dict[int, int] = {}
    r = CLIMB_REACH_CELLS
    for s in stripes:
        near: set[int] = set()
        di, dj = s.size_cells
        for i in range(s.pad_i - r, s.pad_i + di + r):
            for j in range(s.pad_j - r, s.pad_j + dj + r):
                near |= courses.get((i, j), set())
        k = 0
        while k in near or k + 1 in near:
            k += 1
        out[s.robot] = k
    return out


def partition(
    blocks: Sequence[BlockPlacement],
    stripes: Sequence[Stripe],
    fixed: Mapping[int, int] | None = None,
) -> list[int]:
    """For each block, the robot of the nearest stripe whose pad can rise to the block's top
    course (``climb_limits``; the nearest of all where none can), ties to the lower index;
    ``fixed``: block index -> robot, blocks whose robot is given (a column's own blocks)."""
    limits = climb_limits(blocks, stripes)
    fixed = fixed or {}
    out: list[int] = []
    for n, b in enumerate(blocks):
        if n in fixed:
            out.append(fixed[n])
            continue
        ci, cj = block_centre(b)
        k_top = int(placement_cells(b.block, b.yaw_quarter_turns, b.anchor)[:, 2].max())
        able = [s for s in stripes if limits[s.robot] >= k_top] or list(stripes)
        best = min(able, key=lambda s: (abs(s.centre[0] - ci) + abs(s.centre[1] - cj), s.robot))
        out.append(best.robot)
    return out


@dataclass(frozen=True)
class Wave:
    """One tier: the blocks whose lowest course is ``course``, each robot's in certified order."""

    course: int
    queues: dict[int, tuple[int, ...]]
    """robot -> indices into the structure's blocks."""

    @property
    def blocks(self) -> tuple[int, ...]:
        return tuple(sorted(i for q in self.queues.values() for i in q))


def gated_waves(blocks: Sequence[BlockPlacement], owners: Sequence[int]) -> list[Wave]:
    """The tiers of ``blocks`` by lowest course, bottom first (module docstring)."""
    if len(owners) != len(blocks):
        raise ValueError(f"{len(owners)} owners for {len(blocks)} blocks")
    by_course: dict[int, dict[int, list[int]]] = {}
    for idx, (b, robot) in enumerate(zip(blocks, owners, strict=True)):
        k = int(placement_cells(b.block, b.yaw_quarter_turns, b.anchor)[:, 2].min())
        by_course.setdefault(k, {}).setdefault(robot, []).append(idx)
    return [
        Wave(k, {r: tuple(q) for r, q in sorted(by_course[k].items())}) for k in sorted(by_course)
    ]
