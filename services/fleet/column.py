"""Climb columns: Figure 5.3d's pedestal and plates, and columns dragged into a structure (§5.1.2).

**The pedestal column** (``"pedestal"``, Fig. 5.3d). Each robot's climb column is a 2x4
footprint flush against its face (two cells deep, four along the face: ``partition.Stripe``
with ``width`` 4). At the start a 2x4x2 pedestal stands on it, two courses high: it is
*pre-placed* (no robot places it; it is in the world from t = 0 and counted as support
material, ``StructureOutcome.preplaced``). The robot's pickup stance is on the column top, in
the middle of the 2x4 facing the structure, back foot on the outer pair, the source stock
behind the column (the elevator brings it up). Each climb step is one 2x4x1 climb plate, the
catalog's ``2x4`` (Table D.1; the naming rule reads ``2x4x1`` as the same cells), dropped on
the whole column top, raising it by exactly one voxel (stage 3), so column and structure rise
together (stage 4).

Table 2.2's reach is z = -1 to +2 voxels from the stance: from the top of a two-course
pedestal the lowest course a robot reaches is course 1, not course 0. A robot with a pedestal
therefore lays the blocks its column does not reach (top course below the pedestal's top) from
the ground first, standing at a 2x2 *ground stance* beside its column (``ground_stripe``),
and moves onto the column top with the first cycle that needs it (that cycle's walk home is
the climb onto the column, through the courses it built; the twin plans it, or reports why not).

**The twin's pad** (``"plates"``): a 2x2 footprint, nothing pre-placed, 2x2 climb plates from
the ground up (``services.twin.build``'s own column), kept so a one-robot fleet is the twin's own
build.

**A column dragged into a structure** (§5.1.2, Fig. 5.2's last panel): a robot's column may be
given anywhere, its footprint over the structure's cells. Every structure block with a cell in
the column's footprint is *reclassified as support*: its robot is the column's, it comes first
in its course (before the other blocks of its lowest course, the certified order otherwise
kept) and is placed as a climb step (the robot's walk home ends on the column top above it).
It is still a block of the structure, placed and counted once (``StructureOutcome.reclassified``
lists them). Climb plates are added only where the structure leaves the column open: a course
whose footprint no structure block touches gets a whole plate; in a course the structure
covers in part, each 2x2 half it leaves wholly open gets a 2x2 plate, and smaller gaps stay
open (the catalog has no smaller plate; a stance needs one supported cell per foot). The
pedestal is pre-placed only where its two courses are clear of the structure.

Pure module: no zenoh, no I/O.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Final

from proto.catalog import placement_cells
from proto.fleet import ClimbColumnKind
from proto.lattice import HALF_VOXELS_PER_VOXEL
from proto.messages import BlockPlacement
from proto.twin import FootState, StanceState
from services.fleet.partition import COLUMN_WIDTH_CELLS, PAD_CELLS, Column, Stripe

Cell = tuple[int, int, int]

PEDESTAL_BLOCK: Final[str] = "2x4x2"
"""Fig. 5.3d's pre-placed pedestal, a Table D.1 block, two courses high."""
PEDESTAL_COURSES: Final[int] = 2
"""The pedestal's height, courses (its name's last figure)."""
CLIMB_PLATE: Final[Mapping[str, str]] = {"pedestal": "2x4", "plates": "2x2"}
"""The plate that raises a whole column top by one voxel: Fig. 5.3d's 2x4x1 (the catalog's
``2x4``), the twin's 2x2."""
HALF_PLATE: Final[str] = "2x2"
"""The plate that closes an open 2x2 half of a column the structure covers in part."""


def column_width(kind: ClimbColumnKind) -> int:
    """Cells along the face of a column of this kind."""
    return COLUMN_WIDTH_CELLS[kind]


def _yaw_along(stripe: Stripe) -> int:
    """The yaw that lays a 2xN block (two along x, N along y) along the stripe's face."""
    return 0 if stripe.face in ("-x", "+x") else 1


def pad_stance(stripe: Stripe, h_half_voxels: int = 0) -> StanceState:
    """The pickup stance on a column: facing the structure, in the middle of the column along
    its face, the back foot (``feet[0]``, the moving one) on the outer pair of cells, the soles
    at ``h_half_voxels``."""
    s = (stripe.width - PAD_CELLS) // 2
    i, j, h = stripe.pad_i, stripe.pad_j, h_half_voxels
    if stripe.face == "-x":
        back, front, heading = (i, j + s, 0), (i + 1, j + s, 0), 0
    elif stripe.face == "+x":
        back, front, heading = (i + 1, j + 1 + s, 2), (i, j + 1 + s, 2), 2
    elif stripe.face == "-y":
        back, front, heading = (i + 1 + s, j, 1), (i + 1 + s, j + 1, 1), 1
    else:
        back, front, heading = (i + s, j + 1, 3), (i + s, j, 3), 3
    feet = [
        FootState(i=fi, j=fj, h_half_voxels=h, yaw_quarter_turns=yaw)
        for fi, fj, yaw in (back, front)
    ]
    return StanceState(feet=feet, heading_quarter_turns=heading, moving=0)


def stance_columns(s: StanceState) -> set[Column]:
    """The plan cells a stance's soles rest on."""
    return {(c[0], c[1]) for f in s.feet for c in f.stripe_cells()}


def column_stance(stripe: Stripe, level: int) -> StanceState:
    """The pickup stance on the column top at ``level`` voxels."""
    return pad_stance(stripe, HALF_VOXELS_PER_VOXEL * level)


def next_level(stripe: Stripe, occupied: set[Cell] | frozenset[Cell], level: int) -> int:
    """The lowest level, from ``level`` up, at which the column stance's cells are clear: the
    column top once the cells in ``occupied`` stand on it."""
    under = stance_columns(pad_stance(stripe))
    while any((i, j, level) in occupied for i, j in under):
        level += 1
    return level


def pedestal_of(stripe: Stripe) -> BlockPlacement:
    """The 2x4x2 pedestal on the stripe's footprint, from the ground."""
    return BlockPlacement(
        block=PEDESTAL_BLOCK, yaw_quarter_turns=_yaw_along(stripe),
        anchor=(stripe.pad_i, stripe.pad_j, 0),
    )  # fmt: skip


def ground_stripe(stripe: Stripe, taken: Iterable[Column] = ()) -> Stripe:
    """The 2x2 ground stance of a pedestal's robot: beside its column, flush against the same
    face, on the side towards the larger index, else on the other side, else behind the column
    (the stock's side), the first that holds no cell of ``taken`` (other columns and ground
    stances, the structure); the first side where every one does."""
    di, dj = stripe.size_cells
    i, j, d = stripe.pad_i, stripe.pad_j, PAD_CELLS
    mid = (stripe.width - PAD_CELLS) // 2
    if stripe.face in ("-x", "+x"):
        behind = (i - d if stripe.face == "-x" else i + di, j + mid)
        sides = [(i, j + dj), (i, j - d), behind]
    else:
        behind = (i + mid, j - d if stripe.face == "-y" else j + dj)
        sides = [(i + di, j), (i - d, j), behind]
    blocked = set(taken)
    cands = [Stripe(stripe.robot, stripe.face, a, b) for a, b in sides]
    for cand in cands:
        if not cand.columns & blocked:
            return cand
    return cands[0]


@dataclass(frozen=True)
class ColumnPlan:
    """One robot's climb column on one structure: its footprint, its pre-placed pedestal (None
    where there is none), the structure units it reclassifies as support, and the plan cells of
    its footprint each course's structure cells cover."""

    kind: ClimbColumnKind
    stripe: Stripe
    pedestal: BlockPlacement | None
    reclassified: tuple[int, ...]
    covered: Mapping[int, frozenset[Column]]
    """course -> footprint cells the structure's blocks fill in that course."""

    @property
    def start_level(self) -> int:
        """The column top at t = 0, voxels."""
        return PEDESTAL_COURSES if self.pedestal is not None else 0

    def plates(self, course: int) -> list[BlockPlacement]:
        """The climb plates that close the column at ``course`` (module docstring): a whole
        plate where the structure leaves the course open, else one 2x2 per open half."""
        s = self.stripe
        covered = self.covered.get(course, frozenset())
        if not covered:
            whole = BlockPlacement(
                block=CLIMB_PLATE[self.kind], yaw_quarter_turns=_yaw_along(s),
                anchor=(s.pad_i, s.pad_j, course),
            )  # fmt: skip
            return [whole]
        out: list[BlockPlacement] = []
        di, dj = s.size_cells
        steps = [(0, b) for b in range(0, dj, PAD_CELLS)] if dj > di else [
            (a, 0) for a in range(0, di, PAD_CELLS)
        ]  # fmt: skip
        for a, b in steps:
            half = {(s.pad_i + a + x, s.pad_j + b + y) for x in range(2) for y in range(2)}
            if not half & covered and half <= s.columns:
                out.append(BlockPlacement(block=HALF_PLATE, yaw_quarter_turns=0,
                                          anchor=(s.pad_i + a, s.pad_j + b, course)))  # fmt: skip
        return out


def plan_columns(
    units: Sequence[BlockPlacement], stripes: Sequence[Stripe], kind: ClimbColumnKind
) -> dict[int, ColumnPlan]:
    """Each stripe's column (module docstring): robot -> its plan. A unit with a cell in two
    columns' footprints is the lower robot's."""
    cells = [placement_cells(b.block, b.yaw_quarter_turns, b.anchor).tolist() for b in units]
    claimed: set[int] = set()
    out: dict[int, ColumnPlan] = {}
    for s in sorted(stripes, key=lambda x: x.robot):
        foot = s.columns
        covered: dict[int, set[Column]] = {}
        mine: list[int] = []
        for u, cs in enumerate(cells):
            hit = [(i, j, k) for i, j, k in cs if (i, j) in foot]
            if not hit:
                continue
            for i, j, k in hit:
                covered.setdefault(k, set()).add((i, j))
            if u not in claimed:
                claimed.add(u)
                mine.append(u)
        clear = all(k not in covered for k in range(PEDESTAL_COURSES))
        pedestal = pedestal_of(s) if kind == "pedestal" and clear else None
        out[s.robot] = ColumnPlan(
            kind, s, pedestal, tuple(mine), {k: frozenset(v) for k, v in covered.items()}
        )
    return out


def column_first(units: Sequence[BlockPlacement], reclassified: set[int]) -> list[int]:
    """The units' order with each reclassified unit moved to the front of its course (its
    lowest course, the gated waves' tier), the certified order otherwise kept: unit indices."""

    def low(u: int) -> int:
        b = units[u]
        return int(placement_cells(b.block, b.yaw_quarter_turns, b.anchor)[:, 2].min())

    first = {low(u) for u in reclassified}
    order: list[int] = []
    emitted: set[int] = set()
    for u in range(len(units)):
        k = low(u)
        if k in first:
            first.discard(k)
            for v in sorted(reclassified):
                if low(v) == k:
                    order.append(v)
                    emitted.add(v)
        if u not in emitted:
            order.append(u)
            emitted.add(u)
    return order
