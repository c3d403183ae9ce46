"""The keyframes of one swing: where the free foot goes, pose by pose, in the planted foot's frame.

§4.3 compiles every action to ``KEYFRAMES_PER_CLIP`` = 22 inverse-kinematics keyframes. A
keyframe here is ``planted_T_free`` (4, 4) float64, metres: the free foot's sole centre and axes
in the planted foot's frame (``locomotion.swing_endpoints_m``'s base frame: origin at the planted
stripe centre on its sole, x along the heading, y left, z up). The gesture has three phases:

* **lift**: ``LIFT_KEYFRAMES`` steps straight up from the start stripe by ``LIFT_M``, so the toe
  leaves its socket before the foot moves sideways;
* **arch**: from above the start to above the end, the sole rising to an apex
  ``SWING_CLEARANCE_HALF_VOXELS`` above the highest sole it passes (start, end and the planted
  foot's, the only step the canonical frame knows), ``PAYLOAD_CLEARANCE_M`` higher when a block
  is carried; the heading turns linearly for a turn;
* **lower**: the lift mirrored, straight down onto the end stripe.

The foot stays level throughout, so every keyframe has §4.2's closed form as an exact seed. Its
plan path is the straight segment from start to end, except where that segment passes within
``YAW_AXIS_CLEARANCE_M`` of the planted foot's θ0 axis (the leapfrogs, climbs and crests pass
right over it): there θ0 = atan2(wrist) is singular, and an arm kept elbow-up must turn half
around during the pass. Such a swing instead sweeps around the axis, radius and bearing
interpolated linearly (a compass step), on the left or the right (``bow_sides``); the compiler
tries both. ``switchLeg`` moves no foot: its gesture holds the start pose.

Pure module: numpy and the catalog only.
"""

from __future__ import annotations

import math
from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray

from proto.lattice import HALF_PITCH_M
from services.twin.locomotion import SWING_CLEARANCE_HALF_VOXELS, Action, swing_endpoints_m

F64 = NDArray[np.float64]

Payload = Literal["empty", "carrying"]
"""Payload state of a clip: the gripper empty, or carrying a 2x2 block (§4.3)."""

PAYLOADS: Final[tuple[Payload, ...]] = ("empty", "carrying")
"""Both payload states, in library order."""

KEYFRAMES_PER_CLIP: Final[int] = 22
"""Inverse-kinematics keyframes per compiled clip (§4.3: "compiled to 22 inverse-kinematics
keyframes on the real URDF")."""

LIFT_KEYFRAMES: Final[int] = 3
"""Steps of the vertical lift (and of the lower): keyframes 0..3 rise, 18..21 descend, so the
arch has 16 keyframes including its two ends (3 + 16 + 3 = 22)."""

LIFT_M: Final[float] = HALF_PITCH_M
"""Height of the vertical lift off the start stripe (and of the final drop onto the end one):
half a voxel, the lattice's smallest height step, assumed to clear the toe rack's socket (the
thesis gives no figure)."""

SWING_CLEARANCE_M: Final[float] = SWING_CLEARANCE_HALF_VOXELS * HALF_PITCH_M
"""Apex of the sole above the highest sole it passes: the catalog's swing clearance, two voxels
(``locomotion.SWING_CLEARANCE_HALF_VOXELS``; §2.2, §4.3 "arching over the planted foot")."""

PAYLOAD_CLEARANCE_M: Final[float] = HALF_PITCH_M
"""Extra apex height while carrying a block. The thesis says only that clips differ by payload
state; half a voxel (the lattice's smallest step) is assumed, and it is also the most the tall
swings leave within the arm's 300 mm reach with margin from the straight-arm singularity."""

YAW_AXIS_CLEARANCE_M: Final[float] = HALF_PITCH_M
"""Least plan distance a straight swing may keep from the planted θ0 axis; a segment passing
closer sweeps around the axis instead (module docstring). Half a voxel keeps θ0's rate bounded
(a straight swing past the axis at distance d turns θ0 at ~v/d)."""

BowSide = Literal[1, -1]
"""Side of a swept swing: +1 around the planted foot's left (counter-clockwise), -1 its right."""

_ARCH_KEYFRAMES: Final[int] = KEYFRAMES_PER_CLIP - 2 * LIFT_KEYFRAMES


def _heading_rad(pose: F64) -> float:
    return math.atan2(float(pose[1, 0]), float(pose[0, 0]))


def _closest_approach_m(start_xy: F64, end_xy: F64) -> float:
    """Plan distance from the origin (the θ0 axis) to the segment start_xy -> end_xy."""
    d = end_xy - start_xy
    span = float(d @ d)
    t = 0.0 if span == 0.0 else min(1.0, max(0.0, -float(start_xy @ d) / span))
    return float(np.linalg.norm(start_xy + t * d))


def sweeps(action: Action, start_offset_cells: tuple[int, int] | None = None) -> bool:
    """Whether the action's swing sweeps around the planted θ0 axis rather than going straight."""
    start, end = swing_endpoints_m(action, start_offset_cells)
    return _closest_approach_m(start[:2, 3], end[:2, 3]) < YAW_AXIS_CLEARANCE_M


def bow_sides(action: Action, start_offset_cells: tuple[int, int] | None = None) -> tuple[int, ...]:
    """The plan paths worth trying: (0,) for a straight swing, else both sides (1, -1)."""
    return (1, -1) if sweeps(action, start_offset_cells) else (0,)


def _plan_path_m(start_xy: F64, end_xy: F64, s: F64, side: int) -> F64:
    """(n, 2) plan positions at arch parameters ``s`` (n,) in [0, 1]; side 0 is straight."""
    if side == 0:
        return start_xy + s[:, None] * (end_xy - start_xy)
    r0, r1 = float(np.linalg.norm(start_xy)), float(np.linalg.norm(end_xy))
    b0 = math.atan2(float(start_xy[1]), float(start_xy[0]))
    b1 = math.atan2(float(end_xy[1]), float(end_xy[0]))
    turn = (b1 - b0) % (2.0 * math.pi)  # counter-clockwise sweep in [0, 2π)
    if side < 0:
        turn -= 2.0 * math.pi
    r, b = r0 + s * (r1 - r0), b0 + s * turn
    return np.stack([r * np.cos(b), r * np.sin(b)], axis=1)


def _arch_height_m(z_a: float, z_b: float, z_apex: float, s: F64) -> F64:
    """Sole height along the arch: a quarter sine up from z_a to the apex at s = 0.5, another
    down to z_b, so the apex is reached exactly and the path is smooth there."""
    bump = np.sin(np.pi * s)
    return np.where(s <= 0.5, z_a + (z_apex - z_a) * bump, z_b + (z_apex - z_b) * bump)


_ARCH_SAMPLES: Final[int] = 1025
"""Samples of the dense arch that ``_even_spacing`` measures its length on (odd, so the apex
is one of them)."""


def _even_spacing(
    start_xy: F64, end_xy: F64, z_a: float, z_b: float, z_apex: float, side: int
) -> F64:
    """(_ARCH_KEYFRAMES,) arch parameters spaced evenly along the sole's path, so a tall arch
    does not crowd its keyframes at the apex and leave big steps on its flanks. The apex
    (s = 0.5) is always a keyframe: each half gets its share of keyframes by its length."""
    dense = np.linspace(0.0, 1.0, _ARCH_SAMPLES)
    path = np.column_stack(
        [_plan_path_m(start_xy, end_xy, dense, side), _arch_height_m(z_a, z_b, z_apex, dense)]
    )
    length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    mid = _ARCH_SAMPLES // 2  # dense[mid] is s = 0.5: _ARCH_SAMPLES is odd
    steps = _ARCH_KEYFRAMES - 1
    first = min(steps - 1, max(1, round(steps * float(length[mid] / length[-1]))))
    lengths = np.concatenate(
        [
            np.linspace(0.0, float(length[mid]), first + 1),
            np.linspace(float(length[mid]), float(length[-1]), steps - first + 1)[1:],
        ]
    )
    return np.asarray(np.interp(lengths, length, dense), dtype=np.float64)


def swing_keyframes(
    action: Action,
    payload: Payload = "empty",
    side: int = 0,
    start_offset_cells: tuple[int, int] | None = None,
    entry_split_half: int = 0,
) -> F64:
    """The gesture of one swing: (KEYFRAMES_PER_CLIP, 4, 4) float64 ``planted_T_free``, metres.

    Keyframe 0 is the start stripe and the last the end stripe, exactly as
    ``swing_endpoints_m`` gives them. ``side`` picks the plan path (``bow_sides``): 0 straight,
    +1 or -1 a sweep around the left or right of the planted axis. ``entry_split_half`` is used
    only by switchLeg (which accepts any split): the height of the held foot, half-voxels.
    """
    if action.family == "switchLeg":
        offset = start_offset_cells or action.entry_offset_cells
        hold = np.eye(4)
        hold[:3, 3] = swing_endpoints_m(action, offset)[0][:3, 3]
        hold[2, 3] = entry_split_half * HALF_PITCH_M
        return np.repeat(hold[None], KEYFRAMES_PER_CLIP, axis=0)
    if side not in bow_sides(action, start_offset_cells):
        raise ValueError(f"{action.name}: plan path side {side} not in {bow_sides(action)}")
    start, end = swing_endpoints_m(action, start_offset_cells)
    z0, z1 = float(start[2, 3]), float(end[2, 3])
    apex_m = max(z0, z1, 0.0) + SWING_CLEARANCE_M
    if payload == "carrying":
        apex_m += PAYLOAD_CLEARANCE_M
    s = _even_spacing(start[:2, 3], end[:2, 3], z0 + LIFT_M, z1 + LIFT_M, apex_m, side)
    xy = _plan_path_m(start[:2, 3], end[:2, 3], s, side)
    z = _arch_height_m(z0 + LIFT_M, z1 + LIFT_M, apex_m, s)
    h0, h1 = _heading_rad(start), _heading_rad(end)
    dh = (h1 - h0 + math.pi) % (2.0 * math.pi) - math.pi  # a turn is a quarter, never more
    lift = np.linspace(0.0, LIFT_M, LIFT_KEYFRAMES + 1)[:-1]
    rows = [(start[:2, 3], z0 + dz, h0) for dz in lift]
    rows += [(xy[k], float(z[k]), h0 + float(s[k]) * dh) for k in range(_ARCH_KEYFRAMES)]
    rows += [(end[:2, 3], z1 + dz, h1) for dz in lift[::-1]]
    out = np.empty((KEYFRAMES_PER_CLIP, 4, 4))
    for k, (p_xy, p_z, heading) in enumerate(rows):
        c, sn = math.cos(heading), math.sin(heading)
        out[k] = np.eye(4)
        out[k, :2, :2] = [[c, -sn], [sn, c]]
        out[k, :3, 3] = (p_xy[0], p_xy[1], p_z)
    out[0], out[-1] = start, end  # the stripes exactly, not re-derived from a heading
    return out
