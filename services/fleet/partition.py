"""Work partition and gated waves for one structure's fleet (§5.1.2, Fig. 5.3a-c).

**Stock stripes.** A structure's robots draw from stock stripes around its footprint: the
front/back pair first (the -x and +x faces), then the left/right bands (-y, +y), then a second
stripe on each face and so on, each face split into equal spans, one per stripe on it. A stripe
is the footprint of the climb column a robot stands on to pick up, flush against the face: two
cells deep and ``width`` cells along the face (Fig. 5.3d's 2x4 pedestal and column, or the
twin's own 2x2 pad; ``services.fleet.column``). Within its span a stripe stands where its
column can rise highest (``climb_limit``), the nearest such place to the span's centre: a face
is the footprint's bounding box, and the structure may touch it only here and there (a cart's
wheels, a tower under a cantilever's arm), so a stripe at the centre of the face can stand
where nothing rises beside it and its robot would never leave the ground. Where its column
rises higher there, a stripe stands up to a column's depth in from the face, its first two
courses above its start clear of structure: under eaves, flush against the walls below. A face
whose every place keeps the column where the bare ground would (nothing rises beside it) is
skipped for the face, of those where the structure does lift a column and another stripe fits,
with the fewest stripes so far (the next in the given order on a tie), its robot having no work
above its start there; where no face is such, it keeps its own. A stripe may also be given (a
column dragged anywhere, into the structure too, §5.1.2).

**Partition.** Every block goes to the robot of the nearest stripe: the plan distance, in
cells, from the block's footprint centre to the stripe's pad centre (ties to the lower robot
index), among the stripes whose pad can rise to the block's course (a pad stands at its
start, two courses on a pre-placed pedestal, and is raised by climb plates dropped from the
structure beside it, so a column with nothing built near it stays at its start). No rule is
authored per structure: move a robot to another face and the partition re-evaluates (§5.1.2).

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

MAX_DEPTH_CELLS: Final[int] = PAD_CELLS
"""How far in from its face of the footprint's bounding box a stripe may stand: the box's face
is the widest course's edge (a roof's eaves), so the walls below may stand a column's depth in."""

CLEAR_COURSES: Final[int] = 2
"""Courses above its start a stripe standing in from the face must find clear of structure: an
overhang above it is fine (its blocks there become the column's climb steps, a column dragged
into the structure, ``services.fleet.column``), a wall at its foot is not."""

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


def _stripe_at(
    robot: int,
    face: Face,
    along: int,
    width: int,
    box: tuple[int, int, int, int],
    depth: int = 0,
) -> Stripe:
    """The stripe flush against ``face`` of the footprint ``box`` whose minimum corner along
    the face is ``along``, moved ``depth`` cells in from the face (under an overhang)."""
    i0, j0, i1, j1 = box
    if face == "-x":
        return Stripe(robot, face, i0 - PAD_CELLS + depth, along, width)
    if face == "+x":
        return Stripe(robot, face, i1 + 1 - depth, along, width)
    if face == "-y":
        return Stripe(robot, face, along, j0 - PAD_CELLS + depth, width)
    return Stripe(robot, face, along, j1 + 1 - depth, width)


def _clear_below(courses: Mapping[Column, set[int]], stripe: Stripe, course: int) -> bool:
    """No structure cell in the stripe's column below ``course``."""
    return all(k >= course for c in stripe.columns for k in courses.get(c, ()))


def _place_on_face(
    courses: Mapping[Column, set[int]],
    robot: int,
    face: Face,
    slot: int,
    n: int,
    width: int,
    box: tuple[int, int, int, int],
    start_level: int,
) -> Stripe:
    """Slot ``slot`` of ``n`` on ``face``: the place centred in the slot's span of the face,
    unless another place wholly inside the span lets its column rise higher (``climb_limit``);
    then, of the places that rise highest, the one with the most structure flush against it
    (``_flush_cells``), then the nearest to the centre (the lower corner on a tie). The
    centred place where the span is narrower than the stripe."""
    i0, j0, i1, j1 = box
    lo, hi = (j0, j1) if face in ("-x", "+x") else (i0, i1)
    length = hi - lo + 1
    centre = lo + length * (2 * slot + 1) // (2 * n) - width // 2
    first, last = lo + length * slot // n, lo + length * (slot + 1) // n - width
    if last < first:
        return _stripe_at(robot, face, centre, width, box)

    def rank(place: tuple[int, int]) -> tuple[int, bool, bool, int, int, int]:
        a, depth = place
        st = _stripe_at(robot, face, a, width, box, depth)
        limit = climb_limit(courses, st, start_level)
        return limit, depth == 0, a == centre, _flush_cells(courses, st), -abs(a - centre), -a

    places = [
        (a, d)
        for a in range(first, last + 1)
        for d in range(MAX_DEPTH_CELLS + 1)
        if d == 0
        or _clear_below(
            courses, _stripe_at(robot, face, a, width, box, d), CLEAR_COURSES + start_level
        )
    ]
    a, depth = max(places, key=rank)
    return _stripe_at(robot, face, a, width, box, depth)


def stock_stripes(
    blocks: Sequence[BlockPlacement],
    robots: int,
    faces: Sequence[Face] = FACE_ORDER,
    width: int = PAD_CELLS,
    start_level: int = 0,
) -> list[Stripe]:
    """One stripe per robot (module docstring): robot r on face ``faces[r % len(faces)]``, or,
    where the structure lets no column there rise higher than the bare ground does from
    ``start_level`` (the columns' top at t = 0, voxels) or the face has no room for another
    stripe, the face that does and has with the fewest stripes so far (the first in ``faces``
    from r's own on a tie; its own where none); each face's
    stripes in equal spans along it, each ``width`` cells along it and where its column rises
    highest in its span (``_place_on_face``)."""
    if robots < 1:
        raise ValueError(f"a fleet needs at least one robot, not {robots}")
    box = footprint(blocks)
    courses = _courses(blocks)

    def rises(face: Face) -> bool:  # the structure lifts it above the bare ground's rise
        best = _place_on_face(courses, 0, face, 0, 1, width, box, start_level)
        return climb_limit(courses, best, start_level) > climb_limit({}, best, start_level)

    def room(face: Face) -> int:  # stripes that fit side by side along the face
        i0, j0, i1, j1 = box
        return max(1, ((j1 - j0 + 1) if face in ("-x", "+x") else (i1 - i0 + 1)) // width)

    rising = {f: rises(f) for f in faces}
    members: dict[Face, list[int]] = {f: [] for f in faces}
    for r in range(robots):
        turn = [faces[(r + n) % len(faces)] for n in range(len(faces))]
        open_ = [f for f in turn if rising[f] and len(members[f]) < room(f)]
        # the rising face with the fewest stripes yet, its own first on a tie: where a face
        # does not rise its robot does not crowd the next one while another has fewer
        face = min(open_, key=lambda f: len(members[f])) if open_ else turn[0]
        members[face].append(r)
    out: list[Stripe] = []
    for face, rs in members.items():
        for slot, r in enumerate(rs):
            out.append(_place_on_face(courses, r, face, slot, len(rs), width, box, start_level))
    return sorted(out, key=lambda s: s.robot)


def block_centre(b: BlockPlacement) -> tuple[float, float]:
    """The block's footprint centre in plan, cell units."""
    cells = placement_cells(b.block, b.yaw_quarter_turns, b.anchor)
    return float(cells[:, 0].mean()) + 0.5, float(cells[:, 1].mean()) + 0.5


def _courses(blocks: Sequence[BlockPlacement]) -> dict[Column, set[int]]:
    """Plan cell -> the courses the blocks fill in it."""
    courses: dict[Column, set[int]] = {}
    for b in blocks:
        for i, j, k in placement_cells(b.block, b.yaw_quarter_turns, b.anchor).tolist():
            courses.setdefault((i, j), set()).add(k)
    return courses


def _near(courses: Mapping[Column, set[int]], stripe: Stripe) -> list[int]:
    """The courses of every structure cell within ``CLIMB_REACH_CELLS`` of the stripe's pad,
    one entry per cell."""
    r = CLIMB_REACH_CELLS
    di, dj = stripe.size_cells
    return [
        k
        for i in range(stripe.pad_i - r, stripe.pad_i + di + r)
        for j in range(stripe.pad_j - r, stripe.pad_j + dj + r)
        for k in courses.get((i, j), ())
    ]


def climb_limit(courses: Mapping[Column, set[int]], stripe: Stripe, start_level: int = 0) -> int:
    """The highest course a stripe's pad can rise to from ``start_level`` (its top at t = 0,
    voxels): a climb plate at course c raises it past c, and the plate is dropped (drop -1 or
    0, ``services.twin.build.PLATE_DROP_HEIGHTS``) by the robot standing with its soles at c
    or c + 1, on the ground (c = 0) or on a structure cell of course c - 1 or c within
    ``CLIMB_REACH_CELLS`` of the pad. ``courses``: plan cell -> the courses filled there."""
    near = {-1, *_near(courses, stripe)}  # -1: the ground
    k = start_level
    while k - 1 in near or k in near:
        k += 1
    return k


def _flush_cells(courses: Mapping[Column, set[int]], stripe: Stripe) -> int:
    """Structure cells (one per course) flush against the stripe's column, across the face:
    where Fig. 5.3d's pedestal stands against the structure, which the robot builds from the
    column top and steps onto to drop the next climb plate."""
    di, dj = stripe.size_cells
    i, j = stripe.pad_i, stripe.pad_j
    row = {
        "-x": [(i + di, j + b) for b in range(dj)],
        "+x": [(i - 1, j + b) for b in range(dj)],
        "-y": [(i + a, j + dj) for a in range(di)],
        "+y": [(i + a, j - 1) for a in range(di)],
    }[stripe.face]
    return sum(len(courses.get(c, ())) for c in row)


def climb_limits(
    blocks: Sequence[BlockPlacement],
    stripes: Sequence[Stripe],
    start_levels: Mapping[int, int] | None = None,
) -> dict[int, int]:
    """For each stripe's robot, the highest course its pad can rise to (``climb_limit``);
    ``start_levels``: robot -> its pad's top at t = 0 (default 0, the ground)."""
    courses = _courses(blocks)
    starts = start_levels or {}
    return {s.robot: climb_limit(courses, s, starts.get(s.robot, 0)) for s in stripes}


def partition(
    blocks: Sequence[BlockPlacement],
    stripes: Sequence[Stripe],
    fixed: Mapping[int, int] | None = None,
    start_levels: Mapping[int, int] | None = None,
) -> list[int]:
    """For each block, the robot of the nearest stripe whose pad can rise to the block's top
    course (``climb_limits`` from ``start_levels``; the nearest of all where none can), ties to
    the lower index; ``fixed``: block index -> robot, blocks whose robot is given (a column's
    own blocks)."""
    limits = climb_limits(blocks, stripes, start_levels)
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
