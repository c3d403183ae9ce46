"""The rotate-and-drop gesture of a placement family (§4.5): keyframes, seat and sweep.

The payload gripper latches a block at its top face and sits ``CARRY_LATCH_BEHIND_CELLS``
behind the free foot's sole centre, in the sole plane (``dimensions.GRIPPER_BEHIND_FOOT_M``),
so the block hangs under the latch point with its top in the free foot's sole plane and turns
with the foot. Keyframes, in the planted foot's robot frame (x along the heading, y to the
left, origin at the planted stripe's centre, cells)::

    carry    the block over the body, its top (the latch point) CARRY_TOP above the higher
             sole, so a one-course block's bottom is LIFT above it and a two-course block
             hangs a voxel lower, as ``services.twin.stance.CarriedBlock`` has it during
             the walk (``carry_lift_half``)
    swing    the latch point swept about the planted foot's axis in steps of at most
             SWING_STEP_DEG (polar interpolation of radius and angle, the block's yaw
             following the family's swing linearly); from-behind has no swing and translates
             in steps of at most TRANSLATE_STEP_CELLS. The height blends linearly from the
             carry height to the transit height: HOVER above the seat, and at least clear of
             the planted foot's envelope
    present  the last swing keyframe: over the seat at the transit height, yawed by Δ_family
    seat     lowered onto the seat, the block's bottom at the drop height

The sweep between two keyframes is the plan-view bounding box of both poses (each course of
the block over its own heights, and the free foot with its gripper), over the heights both
span.

Coordinates: cell (i, j) spans [i - 0.5, i + 0.5] here, so stripe centres are
``Foot.centre2() / 2``. Pure module: no zenoh, no I/O, no pinocchio.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

from proto.catalog import block as catalog_block
from proto.lattice import HALF_PITCH_M, HALF_VOXELS_PER_VOXEL
from services.twin.dimensions import FOOT_HEIGHT_M
from services.twin.families import CARRY_LATCH_BEHIND_CELLS, QUARTER_TURNS, Family
from services.twin.world import (
    FORWARD,
    LEFT,
    N_HEADINGS,
    STANCE_HEADROOM_HALF_VOXELS,
    Foot,
    Stance,
    World,
)

Cell = tuple[int, int, int]
"""A full-voxel cell (i, j, k)."""

LIFT_HALF_VOXELS: Final[int] = STANCE_HEADROOM_HALF_VOXELS
"""Carry height of a one-course block's bottom above the higher sole: the stance planner's
``CarriedBlock.lift_half`` (§4.4), so the gesture starts where the walk left the block."""

CARRY_TOP_HALF_VOXELS: Final[int] = LIFT_HALF_VOXELS + HALF_VOXELS_PER_VOXEL
"""Carry height of the latch point (the block's top, in the free foot's sole plane) above the
higher sole, for every block. The carry posture is the arm's, not the payload's: a two-course
block hangs one voxel lower under the same latch point. (Lifting its bottom to LIFT instead puts
the free foot 300 mm over the planted sole, past the arm's L1 + L2 = 300 mm reach, so no
two-course block could start a gesture.)"""

HOVER_HALF_VOXELS: Final[int] = 1
"""Clearance of the block's bottom over its seat while it is swung into place, before the
vertical drop (assumed: half a voxel, 37.5 mm; the thesis gives no figure)."""

SWING_STEP_DEG: Final[float] = 30.0
"""Largest yaw between swing keyframes; the sweep between two is their bounding box, which at
30° under-covers the arc's bulge by at most 1 - cos 15° (3.4 %) of the radius."""

TRANSLATE_STEP_CELLS: Final[float] = 0.5
"""Largest latch-point travel between keyframes of a straight (from-behind) transfer."""

FOOT_ENVELOPE_HALF_VOXELS: Final[int] = HALF_VOXELS_PER_VOXEL
"""Height of the planted foot's envelope the block must not enter: the foot and its yaw
module, one voxel (§2.2: each module fits one voxel envelope)."""

FOOT_HEIGHT_HALF_VOXELS: Final[int] = round(FOOT_HEIGHT_M / HALF_PITCH_M)
"""Sole-to-flange height of the free foot and its gripper, half-voxels
(``dimensions.FOOT_HEIGHT_M``): the slab the pair sweeps above the block's top."""

FOOT_HALF_EXTENT_CELLS: Final[tuple[float, float]] = (0.5, 1.0)
"""Half length (along the foot's x) and half width of a foot's plan box: a 2x1 stripe (§2.2)."""

GRIPPER_HALF_EXTENT_CELLS: Final[float] = 0.5
"""Half edge of the payload gripper's plan box (``dimensions.GRIPPER_SIZE_M``, one cell)."""

EDGE_EPS: Final[float] = 1e-6
"""Boxes that merely touch a cell's face do not overlap it."""


@dataclass(frozen=True)
class Payload:
    """The carried block: its catalog name and its world yaw at the stance, quarter turns."""

    name: str = "2x2"
    yaw_q: int = 0


@dataclass(frozen=True)
class Keyframe:
    """One gesture keyframe: latch point (forward, left) in cells from the planted stripe
    centre, the block's yaw relative to the heading (rad) and its bottom (half-voxels, world)."""

    name: str
    latch_cells: tuple[float, float]
    yaw_rad: float
    bottom_half: int


# -- geometry --------------------------------------------------------------------------------


def robot_offset(stance: Stance, foot: Foot) -> tuple[float, float]:
    """(forward, left) of ``foot``'s stripe centre from the planted one's, cells."""
    (px, py), (fx, fy) = stance.planted_foot.centre2(), foot.centre2()
    h = stance.heading % N_HEADINGS
    dx, dy = (fx - px) / 2, (fy - py) / 2
    return (dx * FORWARD[h][0] + dy * FORWARD[h][1], dx * LEFT[h][0] + dy * LEFT[h][1])


def to_world_cells(stance: Stance, fl: tuple[float, float]) -> tuple[float, float]:
    """A robot-frame point (forward, left), cells, as world cell-centre coordinates."""
    px, py = stance.planted_foot.centre2()
    h = stance.heading % N_HEADINGS
    (fx, fy), (lx, ly) = FORWARD[h], LEFT[h]
    return (px / 2 + fl[0] * fx + fl[1] * lx, py / 2 + fl[0] * fy + fl[1] * ly)


def _rotate(xy: tuple[float, float], angle_rad: float) -> tuple[float, float]:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return (c * xy[0] - s * xy[1], s * xy[0] + c * xy[1])


def footprint(
    payload: Payload, heading: int = 0
) -> tuple[tuple[float, float], tuple[float, float], int]:
    """In the robot frame of ``heading`` (forward, left; cells): the carried block's plan box,
    min and max corners relative to the latch point (the centre of the top course, where the
    gripper latches), and its height in half-voxels."""
    offsets = catalog_block(payload.name).rotated(payload.yaw_q - heading)
    top = offsets[offsets[:, 2] == offsets[:, 2].max()]
    cx = (top[:, 0].min() + top[:, 0].max()) / 2
    cy = (top[:, 1].min() + top[:, 1].max()) / 2
    lo = (float(offsets[:, 0].min() - 0.5 - cx), float(offsets[:, 1].min() - 0.5 - cy))
    hi = (float(offsets[:, 0].max() + 0.5 - cx), float(offsets[:, 1].max() + 0.5 - cy))
    return lo, hi, int(offsets[:, 2].max() + 1) * HALF_VOXELS_PER_VOXEL


def course_boxes(
    payload: Payload, heading: int = 0
) -> tuple[tuple[tuple[float, float], tuple[float, float], int], ...]:
    """Like ``footprint``, one course at a time: each course's plan box (min and max corners
    relative to the latch point, robot frame of ``heading``, cells) and its course index dz
    (0 the lowest), bottom course first. A staggered block's courses are offset from each
    other, so its bounding box covers cells it does not fill (the cell under an overhang, where
    its provider stands, and the corner a diagonal stagger leaves open); the sweep checks each
    course's own box over its own heights instead."""
    offsets = catalog_block(payload.name).rotated(payload.yaw_q - heading)
    top = offsets[offsets[:, 2] == offsets[:, 2].max()]
    cx = (top[:, 0].min() + top[:, 0].max()) / 2
    cy = (top[:, 1].min() + top[:, 1].max()) / 2
    out: list[tuple[tuple[float, float], tuple[float, float], int]] = []
    for dz in range(int(offsets[:, 2].max()) + 1):
        c = offsets[offsets[:, 2] == dz]
        lo = (float(c[:, 0].min() - 0.5 - cx), float(c[:, 1].min() - 0.5 - cy))
        hi = (float(c[:, 0].max() + 0.5 - cx), float(c[:, 1].max() + 0.5 - cy))
        out.append((lo, hi, dz))
    return tuple(out)


def carry_lift_half(payload: Payload) -> int:
    """The carried block's bottom above the higher sole, half-voxels: its top at
    CARRY_TOP_HALF_VOXELS, but never into the feet's envelopes (``CarriedBlock.lift_half`` of
    the walk to the placement, so the walk and the gesture carry the block alike)."""
    _, _, height = footprint(payload)
    return max(FOOT_ENVELOPE_HALF_VOXELS, CARRY_TOP_HALF_VOXELS - height)


def seat(
    stance: Stance, family: Family, payload: Payload, bottom_half: int
) -> tuple[tuple[Cell, ...], tuple[float, float]]:
    """The cells the block lands on and its actual latch point (robot frame): the family's latch
    point, snapped (rounding half up, world frame) so the footprint sits on the lattice."""
    yaw = (payload.yaw_q + family.delta_q) % QUARTER_TURNS
    offsets = catalog_block(payload.name).rotated(yaw)
    top = offsets[offsets[:, 2] == offsets[:, 2].max()]
    cx = (top[:, 0].min() + top[:, 0].max()) / 2
    cy = (top[:, 1].min() + top[:, 1].max()) / 2
    gx, gy = to_world_cells(stance, family.latch_cells)
    ax, ay = math.floor(gx - cx + 0.5), math.floor(gy - cy + 0.5)
    k = bottom_half // HALF_VOXELS_PER_VOXEL
    cells = tuple(sorted((int(x) + ax, int(y) + ay, int(z) + k) for x, y, z in offsets))
    px, py = stance.planted_foot.centre2()
    wx, wy = ax + cx - px / 2, ay + cy - py / 2
    h = stance.heading % N_HEADINGS
    (fx, fy), (lx, ly) = FORWARD[h], LEFT[h]
    return cells, (wx * fx + wy * fy, wx * lx + wy * ly)


def keyframes(
    stance: Stance, family: Family, payload: Payload, drop_height: int
) -> tuple[Keyframe, ...]:
    """The gesture's keyframes (module docstring) from a resting ``stance``."""
    planted, moving = stance.planted_foot, stance.moving_foot
    mf, ml = robot_offset(stance, moving)
    start = (mf / 2, ml / 2)  # body centre: midway between the stripe centres
    carry = max(planted.h, moving.h) + carry_lift_half(payload)
    seat_bottom = planted.h + HALF_VOXELS_PER_VOXEL * drop_height
    transit = max(seat_bottom + HOVER_HALF_VOXELS, planted.h + FOOT_ENVELOPE_HALF_VOXELS)
    _, end = seat(stance, family, payload, seat_bottom)
    yaw_end = math.radians(family.swing_deg)
    out = [Keyframe("carry", start, 0.0, carry)]
    if family.swing_deg == 0.0:
        n = max(1, math.ceil(math.dist(start, end) / TRANSLATE_STEP_CELLS))
        path = [
            (start[0] + t / n * (end[0] - start[0]), start[1] + t / n * (end[1] - start[1]))
            for t in range(1, n + 1)
        ]
    else:
        r0, a0 = math.hypot(*start), math.atan2(start[1], start[0])
        r1, a1 = math.hypot(*end), math.atan2(end[1], end[0])
        turn = (a1 - a0) % (2 * math.pi)
        da = turn if family.swing_deg > 0 else turn - 2 * math.pi
        n = max(1, math.ceil(abs(family.swing_deg) / SWING_STEP_DEG))
        path = [
            (r * math.cos(a), r * math.sin(a))
            for t in range(1, n + 1)
            for r, a in ((r0 + t / n * (r1 - r0), a0 + t / n * da),)
        ]
        path[-1] = end
    for t, p in enumerate(path, start=1):
        bottom = carry + round(t / n * (transit - carry))  # height blends into the swing
        out.append(Keyframe("swing", p, t / n * yaw_end, bottom))
    last = out[-1]
    out[-1] = Keyframe("present", last.latch_cells, last.yaw_rad, last.bottom_half)
    out.append(Keyframe("seat", end, yaw_end, seat_bottom))
    return tuple(out)


def foot_point(kf: Keyframe) -> tuple[float, float]:
    """The free foot's sole centre (robot frame, cells): the latch point plus the offset ahead
    along the foot's own x, which turns with the block."""
    return (
        kf.latch_cells[0] + CARRY_LATCH_BEHIND_CELLS * math.cos(kf.yaw_rad),
        kf.latch_cells[1] + CARRY_LATCH_BEHIND_CELLS * math.sin(kf.yaw_rad),
    )


def _box_corners(
    centre: tuple[float, float], yaw_rad: float, lo: tuple[float, float], hi: tuple[float, float]
) -> list[tuple[float, float]]:
    return [
        (centre[0] + x, centre[1] + y)
        for x, y in (_rotate((a, b), yaw_rad) for a in (lo[0], hi[0]) for b in (lo[1], hi[1]))
    ]


def _columns(stance: Stance, corners_robot: Sequence[tuple[float, float]]) -> list[tuple[int, int]]:
    """World columns whose cells overlap the world bounding box of robot-frame points."""
    pts = [to_world_cells(stance, c) for c in corners_robot]
    x0, x1 = min(p[0] for p in pts), max(p[0] for p in pts)
    y0, y1 = min(p[1] for p in pts), max(p[1] for p in pts)
    i0, i1 = math.floor(x0 - 0.5 + EDGE_EPS) + 1, math.ceil(x1 + 0.5 - EDGE_EPS) - 1
    j0, j1 = math.floor(y0 - 0.5 + EDGE_EPS) + 1, math.ceil(y1 + 0.5 - EDGE_EPS) - 1
    return [(i, j) for i in range(i0, i1 + 1) for j in range(j0, j1 + 1)]


def block_columns(stance: Stance, payload: Payload, kf: Keyframe) -> list[tuple[int, int]]:
    """World columns the carried block's courses' plan boxes overlap at keyframe ``kf``."""
    cols: set[tuple[int, int]] = set()
    for lo, hi, _ in course_boxes(payload, stance.heading):
        cols.update(_columns(stance, _box_corners(kf.latch_cells, kf.yaw_rad, lo, hi)))
    return sorted(cols)


def sweep_hit(
    world: World, stance: Stance, payload: Payload, a: Keyframe, b: Keyframe
) -> str | None:
    """None if the block, the free foot and its gripper sweep only free space from ``a`` to
    ``b``, else what they hit."""
    _, _, height = footprint(payload, stance.heading)
    planted = stance.planted_foot
    planted_cols = set(planted.stripe())
    p_lo, p_hi = planted.h, planted.h + FOOT_ENVELOPE_HALF_VOXELS
    foot_lo = (-FOOT_HALF_EXTENT_CELLS[0], -FOOT_HALF_EXTENT_CELLS[1])
    grip = GRIPPER_HALF_EXTENT_CELLS
    # One part per course, each over its own heights (``course_boxes``), not the block's
    # bounding box: a stagger's overhang would otherwise hit its own provider. The free foot and
    # its gripper ride above the top course.
    parts: list[tuple[str, list[tuple[float, float]], int, int]] = [
        (
            "block",
            [c for k in (a, b) for c in _box_corners(k.latch_cells, k.yaw_rad, c_lo, c_hi)],
            min(a.bottom_half, b.bottom_half) + HALF_VOXELS_PER_VOXEL * dz,
            max(a.bottom_half, b.bottom_half) + HALF_VOXELS_PER_VOXEL * (dz + 1),
        )
        for c_lo, c_hi, dz in course_boxes(payload, stance.heading)
    ]
    parts += [
        (
            "free foot",
            [
                c
                for k in (a, b)
                for c in _box_corners(foot_point(k), k.yaw_rad, foot_lo, FOOT_HALF_EXTENT_CELLS)
            ]
            + [
                c
                for k in (a, b)
                for c in _box_corners(k.latch_cells, k.yaw_rad, (-grip, -grip), (grip, grip))
            ],
            min(a.bottom_half, b.bottom_half) + height,
            max(a.bottom_half, b.bottom_half) + height + FOOT_HEIGHT_HALF_VOXELS,
        ),
    ]
    for what, corners, z0, z1 in parts:
        for i, j in _columns(stance, corners):
            if not world.is_clear(i, j, z0, z1):
                return f"{what} hits the structure at column {(i, j)} ({a.name} -> {b.name})"
            if (i, j) in planted_cols and z0 < p_hi and z1 > p_lo:
                return f"{what} hits the planted foot ({a.name} -> {b.name})"
    return None
