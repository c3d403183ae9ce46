"""The compiled motion-clip library of §4.3: every action's gesture solved to joint angles.

"Each action is compiled to 22 inverse-kinematics keyframes on the real URDF, per entry stance,
payload state, and parity" (§4.3). A clip is one such compilation: the gesture of
``gestures.swing_keyframes`` solved keyframe by keyframe with ``kinematics.ik``, each solve
warm-started from the previous keyframe's angles (§4.2's mechanism c), so the joints move
continuously. It passes when every keyframe's FK lands within ``KEYFRAME_TOLERANCE_M`` of its
target and the elbow stays on one branch; a failure is kept, with its reason, never dropped.

**Parity.** Either foot may be planted (§4.3). Parity "a" plants foot_a, the URDF's root, and
solves ``ik(planted_T_free)`` directly. Parity "b" plants foot_b: the model still gives
``foot_a_T_foot_b``, so it solves ``ik(inv(planted_T_free))`` on the same URDF, and FK is
inverted back to check it. No symmetry is assumed (it holds: the chain reversed is the chain
with q = (θ4, -θ3, -θ2, -θ1, θ0), which the tests check). ``q_rad`` is always the physical θ0-θ4.

**Elbow branch.** The elbow is θ2 (between L1 and L2): its sign is the branch, and it can only
change through the straight arm (θ2 = 0) or a jump. The first keyframe takes the elbow-up
closed-form solutions (the θ2 axis highest above the planted sole; the other branch puts the
elbow module against the lattice), each in both spellings of a full-turn joint standing on its
±π limit (``_spellings``); the compiler solves each start on each plan path
(``gestures.bow_sides``) and keeps the passing clip with the least joint travel. A step of any
joint over ``MAX_JOINT_STEP_RAD`` between keyframes (a wind-back through a limit) also fails.

**Entry stances.** Each of the 61 moves accepts one entry split (``Action.entry_split_half``)
from its canonical offset, so it gives one entry stance; switchLeg accepts any split and gets
one per split the catalog can leave (-2 ... +2 half-voxels). With two payloads and two parities
the library holds (61 + 5) x 2 x 2 = 264 clips. The thesis's 1,286 is not a multiple of the
four payload-parity pairs, so it counts entry stances this catalog does not define (other start
offsets, the foot a turn leaves lying along the heading); ``gestures.swing_keyframes``
takes a start offset, so adding them means threading one through ``compile_clip``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray

from services.twin.dimensions import FOOT_WIDTH_M
from services.twin.gestures import (
    KEYFRAMES_PER_CLIP,
    PAYLOADS,
    Payload,
    bow_sides,
    swing_keyframes,
)
from services.twin.kinematics import IkSettings, fk, flat_foot_solutions, ik
from services.twin.locomotion import ACTIONS, MAX_SPLIT_HALF_VOXELS, Action
from services.twin.robot import Robot, default_robot

F64 = NDArray[np.float64]

Parity = Literal["a", "b"]
"""Which foot is planted: "a" foot_a (the URDF's root) with foot_b swinging, "b" the reverse."""

PARITIES: Final[tuple[Parity, ...]] = ("a", "b")
"""Both parities, in library order."""

KEYFRAME_TOLERANCE_M: Final[float] = 0.005
"""Largest miss of a keyframe's sole from its lattice target: 5 mm (§4.3: "staying within 5 mm
at every keyframe")."""

KEYFRAME_TOLERANCE_RAD: Final[float] = KEYFRAME_TOLERANCE_M / (FOOT_WIDTH_M / 2.0)
"""Largest rotation miss: the angle that moves the stripe's far end by the same 5 mm (the
thesis states only the distance; a tilted or yawed foot misses its stripe at its ends)."""

MAX_JOINT_STEP_RAD: Final[float] = math.radians(45.0)
"""Largest change of any joint between consecutive keyframes that still counts as continuous:
a half-turn sweep spreads θ0's 180° over 16 arch keyframes (~12° each), whereas a wind-back
through a joint limit jumps by ~360°."""

CLIP_IK_SETTINGS: Final[IkSettings] = IkSettings(
    position_tol_m=1e-7, rotation_tol_rad=1e-7, seed_foot_pitch=True
)
"""The solver's settings for compilation: tolerances far below the lattice's so a stripe is
met exactly (the closed form seeds every level keyframe; DLS converges quadratically near it),
and exact branch seeds for any foot rotation."""

SWITCH_SPLITS_HALF: Final[tuple[int, ...]] = tuple(
    range(-MAX_SPLIT_HALF_VOXELS, MAX_SPLIT_HALF_VOXELS + 1)
)
"""Entry splits of switchLeg's clips: every split a catalog move enters or leaves."""


@dataclass(frozen=True)
class Clip:
    """One compiled clip; arrays per keyframe k = 0 .. KEYFRAMES_PER_CLIP - 1.

    targets: (22, 4, 4) float64 ``planted_T_free`` targets, metres (``gestures``).
    q_rad: (22, 5) float64 physical joint angles θ0-θ4, radians.
    error_m, error_rad: (22,) float64, each keyframe's FK miss (sole distance, rotation angle).
    elbow_branch: (22,) int8, sign of θ2 (+1, -1; 0 on the straight arm).
    """

    action: str
    entry_split_half: int
    """The entry stance: moving-foot height minus planted, half-voxels (0 flat, else stair)."""
    payload: Payload
    parity: Parity
    targets: F64
    q_rad: F64
    error_m: F64
    error_rad: F64
    elbow_branch: NDArray[np.int8]
    max_joint_step_rad: float
    """Largest change of any joint between consecutive keyframes."""
    ok: bool
    reason: str | None = None
    """Why the clip failed (None when ``ok``)."""

    @property
    def key(self) -> tuple[str, int, Payload, Parity]:
        """(action, entry split, payload, parity): the clip's name in the library."""
        return (self.action, self.entry_split_half, self.payload, self.parity)

    @property
    def entry_stance(self) -> str:
        """flat or stair."""
        return "flat" if self.entry_split_half == 0 else "stair"


def planted_T_free(  # noqa: N802 - frames in the name (STYLE.md), as kinematics.Pose
    q_rad: F64, parity: Parity, robot: Robot | None = None
) -> F64:
    """(4, 4) the free foot's pose in the planted foot's frame by FK of ``q_rad``, metres."""
    foot_a_T_foot_b = fk(q_rad, robot).base_T_foot_b
    if parity == "a":
        return foot_a_T_foot_b
    return np.asarray(np.linalg.inv(foot_a_T_foot_b), dtype=np.float64)


def pose_error(target: F64, actual: F64) -> tuple[float, float]:
    """(distance m, rotation angle rad) between two (4, 4) poses."""
    dist_m = float(np.linalg.norm(actual[:3, 3] - target[:3, 3]))
    cos = (float(np.trace(target[:3, :3].T @ actual[:3, :3])) - 1.0) / 2.0
    return dist_m, math.acos(min(1.0, max(-1.0, cos)))


def elbow_branches(q_rad: F64) -> NDArray[np.int8]:
    """(n,) int8 sign of θ2 for (n, 5) joint angles."""
    return np.sign(q_rad[:, 2]).astype(np.int8)


def verdict(
    error_m: F64, error_rad: F64, branch: NDArray[np.int8], max_step_rad: float
) -> str | None:
    """Why a solved gesture fails §4.3's checks, or None when it passes."""
    worst = int(np.argmax(error_m))
    if error_m[worst] > KEYFRAME_TOLERANCE_M:
        return f"keyframe {worst} misses its target by {error_m[worst] * 1e3:.2f} mm"
    worst = int(np.argmax(error_rad))
    if error_rad[worst] > KEYFRAME_TOLERANCE_RAD:
        return f"keyframe {worst} is rotated {error_rad[worst]:.4f} rad off its target"
    flips = np.flatnonzero(branch != branch[0])
    if branch[0] == 0 or flips.size:
        at = 0 if branch[0] == 0 else int(flips[0])
        return f"elbow branch jumps at keyframe {at} (straight arm or flip)"
    if max_step_rad > MAX_JOINT_STEP_RAD:
        return f"joint jump of {max_step_rad:.3f} rad between keyframes"
    return None


def _elbow_height_m(q_rad: F64, parity: Parity, robot: Robot) -> float:
    """Height of the θ2 axis above the planted sole at ``q_rad``."""
    fk(q_rad, robot)  # updates robot.data's joint placements
    p = np.ones(4)
    p[:3] = robot.data.oMi[robot.model.getJointId("theta2")].translation
    planted_T_base = np.eye(4) if parity == "a" else np.linalg.inv(fk(q_rad, robot).base_T_foot_b)
    return float((planted_T_base @ p)[2])


def _start_branches(target: F64, parity: Parity, robot: Robot) -> list[F64]:
    """The elbow-up closed-form solutions of the first keyframe (both θ0 mirror images)."""
    base_target = target if parity == "a" else np.linalg.inv(target)
    heading = math.atan2(float(base_target[1, 0]), float(base_target[0, 0]))
    sols = flat_foot_solutions(base_target[:3, 3], heading, robot)
    if not sols:
        return []
    heights = [_elbow_height_m(q, parity, robot) for q in sols]
    top = max(heights)
    return [
        spelled
        for q, h in zip(sols, heights, strict=True)
        if h > top - 1e-9
        for spelled in _spellings(q, robot)
    ]


def _spellings(q_rad: F64, robot: Robot) -> list[F64]:
    """``q_rad`` and, for a full-turn joint standing exactly on its ±π limit, the same pose
    with that joint on the other limit: the two are one pose but not one joint position (the
    range is closed, so a joint on +π can turn down and one on -π up), and which a swing needs
    depends on the way it turns."""
    out = [q_rad]
    for j in range(len(q_rad)):
        if robot.upper_rad[j] - robot.lower_rad[j] < 2.0 * math.pi - 1e-9:
            continue
        if abs(abs(q_rad[j]) - math.pi) < _ON_LIMIT_RAD:
            for q in list(out):
                other = q.copy()
                other[j] = -math.copysign(math.pi, q[j])  # the limit itself, not past it
                out.append(other)
    return out


_ON_LIMIT_RAD: Final[float] = 1e-6
"""A full-turn joint this close to ±π stands on its limit: ten times CLIP_IK_SETTINGS's
rotation tolerance, within which the solver may leave a joint that should sit on it."""


def _nearest_spelling(q_rad: F64, q_prev: F64, robot: Robot) -> F64:
    """The spelling of ``q_rad`` nearest ``q_prev`` (the solver wraps full-turn joints into
    [-π, π), so a joint that reached +π comes back as -π)."""
    return min(_spellings(q_rad, robot), key=lambda q: float(np.abs(q - q_prev).sum()))


def _solve(
    targets: F64, q0: F64, parity: Parity, robot: Robot, give_up: bool
) -> tuple[F64, F64, F64] | None:
    """Warm-started IK along ``targets`` from ``q0``: (q (22, 5), error_m, error_rad).

    With ``give_up``, None as soon as a keyframe breaks continuity (a joint step over
    MAX_JOINT_STEP_RAD or an elbow flip): such a candidate cannot pass, so the rest is not solved.
    """
    q_all = np.empty((len(targets), 5))
    errors = np.empty((len(targets), 2))
    q_prev = q0
    for k, target in enumerate(targets):
        if k:  # keyframe 0 is q0 itself, the closed form of the start stripe, spelled as given
            base_target = target if parity == "a" else np.linalg.inv(target)
            # ik compares its solutions with q_prev joint by joint, and spells a joint on ±π
            # as -π, so a q_prev standing on a limit is tried in each of its spellings
            solved = (
                ik(base_target, sp, CLIP_IK_SETTINGS, robot).q_rad
                for sp in _spellings(q_prev, robot)
            )
            q_prev = min(
                (_nearest_spelling(q, q_all[k - 1], robot) for q in solved),
                key=lambda q: float(np.abs(q - q_all[k - 1]).sum()),
            )
            step_rad = float(np.abs(q_prev - q_all[k - 1]).max())
            flipped = np.sign(q_prev[2]) != np.sign(q_all[0, 2])
            if give_up and (step_rad > MAX_JOINT_STEP_RAD or flipped):
                return None
        q_all[k] = q_prev
        errors[k] = pose_error(target, planted_T_free(q_prev, parity, robot))
    return q_all, errors[:, 0], errors[:, 1]


def compile_clip(
    action: Action,
    payload: Payload,
    parity: Parity,
    entry_split_half: int | None = None,
    robot: Robot | None = None,
) -> Clip:
    """Compile one clip; ``entry_split_half`` defaults to the action's own (0 for switchLeg).

    Every candidate (plan path side x elbow-up start spelling) is solved; the passing one with
    the least joint travel is kept. When none passes, all are solved in full and the failure
    nearest to passing is kept, with its reason.
    """
    rob = default_robot() if robot is None else robot
    split = action.entry_split_half if action.entry_split_half is not None else 0
    if entry_split_half is not None:
        if action.entry_split_half is not None and entry_split_half != split:
            raise ValueError(f"{action.name} accepts split {split}, not {entry_split_half}")
        split = entry_split_half
    candidates = []
    for side in bow_sides(action):
        targets = swing_keyframes(action, payload, side, entry_split_half=split)
        candidates += [(targets, q0) for q0 in _start_branches(targets[0], parity, rob)]
    best: Clip | None = None
    for give_up in (True, False):
        for targets, q0 in candidates:
            solved = _solve(targets, q0, parity, rob, give_up)
            if solved is None:
                continue
            q, err_m, err_rad = solved
            branch = elbow_branches(q)
            step = float(np.abs(np.diff(q, axis=0)).max())
            reason = verdict(err_m, err_rad, branch, step)
            clip = Clip(
                action.name, split, payload, parity, targets, q, err_m, err_rad, branch, step,
                reason is None, reason,
            )  # fmt: skip
            if best is None or _rank(clip) < _rank(best):
                best = clip
        if best is not None and best.ok:
            return best
    if best is None:
        empty = np.full((KEYFRAMES_PER_CLIP, 5), np.nan)
        inf = np.full(KEYFRAMES_PER_CLIP, np.inf)
        zero_branch = np.zeros(KEYFRAMES_PER_CLIP, dtype=np.int8)
        reason = "start stripe has no elbow-up solution within the joint limits"
        targets = swing_keyframes(action, payload, bow_sides(action)[0], entry_split_half=split)
        best = Clip(
            action.name, split, payload, parity, targets, empty, inf, inf, zero_branch,
            math.inf, False, reason,
        )  # fmt: skip
    return best


def _rank(clip: Clip) -> tuple[bool, float, float]:
    """Order of preference among candidate compilations: passing, least travel, worst miss."""
    travel = float(np.abs(np.diff(clip.q_rad, axis=0)).sum())
    return (not clip.ok, travel, float(clip.error_m.max()))


def clip_specs(actions: Iterable[Action] = ACTIONS) -> list[tuple[Action, int, Payload, Parity]]:
    """Every (action, entry split, payload, parity) the library compiles, in library order."""
    out: list[tuple[Action, int, Payload, Parity]] = []
    for action in actions:
        splits = (
            SWITCH_SPLITS_HALF if action.entry_split_half is None else (action.entry_split_half,)
        )
        for split in splits:
            for payload in PAYLOADS:
                for parity in PARITIES:
                    out.append((action, split, payload, parity))
    return out


@dataclass(frozen=True)
class ClipLibrary:
    """Every compiled clip, with the key (``clip_cache.library_key``) it was compiled under."""

    clips: tuple[Clip, ...]
    key: str
    compile_s: float
    """Wall time of the compilation, seconds (as recorded in the cache when loaded)."""
    from_cache: bool = False
    """Whether the library was loaded from disk rather than compiled in this process."""
    _index: dict[tuple[str, int, str, str], Clip] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_index", {c.key: c for c in self.clips})

    def get(self, action: str, entry_split_half: int, payload: Payload, parity: Parity) -> Clip:
        """The clip of one (action, entry split, payload, parity); KeyError if not compiled."""
        return self._index[(action, entry_split_half, payload, parity)]

    @property
    def failed(self) -> tuple[Clip, ...]:
        """The clips that did not pass, each with its reason."""
        return tuple(c for c in self.clips if not c.ok)

    @property
    def n_keyframes(self) -> int:
        """Keyframes over all clips."""
        return len(self.clips) * KEYFRAMES_PER_CLIP


def compile_library(
    robot: Robot | None = None, actions: Iterable[Action] = ACTIONS, key: str = ""
) -> ClipLibrary:
    """Compile every clip of ``clip_specs(actions)`` (the whole catalog by default).

    ``key`` names the compilation (``clip_cache.library_key``); ``load_or_compile`` passes it.
    """
    rob = default_robot() if robot is None else robot
    t0 = time.perf_counter()
    clips = tuple(
        compile_clip(action, payload, parity, split, rob)
        for action, split, payload, parity in clip_specs(actions)
    )
    return ClipLibrary(clips, key, time.perf_counter() - t0)
