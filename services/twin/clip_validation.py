"""Validation of the core clips in the world (§4.3: "660 of 660 runs (both parities, four
facings, random map offsets) staying within 5 mm at every keyframe and showing no
elbow-configuration jumps").

A *run* places one compiled clip in the world: the planted foot on a random lattice stripe
(column and height drawn from a seeded generator) facing one of the four headings, the moving
foot where the action's entry stance puts it, as ``services.twin.world`` names feet. It checks:

* the clip's first and last keyframe targets, carried into the world by the planted foot's
  pose, are the stance's moving stripe and the stripe ``locomotion.apply_action`` lands it on
  (to ``STRIPE_MATCH_M``): the clip and the stance planner agree in every facing and parity;
* FK of every compiled keyframe, carried the same way, lands within ``KEYFRAME_TOLERANCE_M``
  (and ``KEYFRAME_TOLERANCE_RAD``) of its world target;
* the elbow keeps one branch and no joint jumps (``clips.verdict``).

The *core* actions are every family but crest (``CORE_FAMILIES``): walk, climb up and down,
side-step, turn and switchLeg, the vocabulary any walk is made of; crests are the shortcut "a
climb-up followed by a climb-down" in one motion (Table 4.1). Runs number
clips x facings x offsets, every core clip (each payload and parity) in every facing at
``offsets`` draws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from proto.lattice import HALF_PITCH_M, PITCH_M
from services.twin.clips import (
    Clip,
    ClipLibrary,
    elbow_branches,
    planted_T_free,
    pose_error,
    verdict,
)
from services.twin.locomotion import BY_NAME, MAX_SPLIT_HALF_VOXELS, Family, apply_action
from services.twin.robot import Robot, default_robot
from services.twin.world import N_HEADINGS, Foot, Stance, to_world

F64 = NDArray[np.float64]

CORE_FAMILIES: Final[tuple[Family, ...]] = (
    "walk",
    "climbUp",
    "climbDown",
    "sideStep",
    "turn",
    "switchLeg",
)
"""The families validated as §4.3's core action set (module docstring)."""

OFFSET_SPAN_CELLS: Final[int] = 50
"""Random map offsets draw the planted index cell from [-50, 50]^2: far from the origin, so a
frame error that cancels at the origin shows."""

OFFSET_MAX_HALF_VOXELS: Final[int] = 20
"""... and its sole height from [MAX_SPLIT_HALF_VOXELS, 20] half-voxels (up to ten voxels),
high enough that the lower foot of any split stays above the ground."""

STRIPE_MATCH_M: Final[float] = 1e-9
"""Clip end targets and the stance model's stripes agree to rounding: both are lattice maths."""


@dataclass(frozen=True)
class RunFailure:
    """One failed run: the clip, where it was placed, and why."""

    clip: tuple[str, int, str, str]
    """The clip's key (action, entry split, payload, parity)."""
    facing: int
    """Heading of the planted foot, quarter turns from +x."""
    offset: tuple[int, int, int]
    """The planted foot's index cell and sole height (i, j, h half-voxels)."""
    reason: str


@dataclass(frozen=True)
class ValidationReport:
    """What ``validate`` checked and found."""

    runs: int
    runs_passed: int
    actions: int
    """Distinct core actions validated."""
    clips: int
    """Core clips validated (actions x entry stances x payloads x parities)."""
    facings: int
    offsets: int
    """Random map offsets per clip and facing: runs = clips x facings x offsets."""
    keyframes_checked: int
    worst_error_mm: float
    """Largest world-frame miss of any keyframe's FK from its target, millimetres."""
    branch_jumps: int
    """Runs whose elbow changed branch."""
    failures: tuple[RunFailure, ...]

    @property
    def passed(self) -> bool:
        """Every run passed."""
        return self.runs_passed == self.runs


def foot_pose(foot: Foot) -> F64:
    """(4, 4) world_T_foot of a foot: its stripe centre on its sole, x along its yaw, metres."""
    cx, cy = foot.centre2()
    yaw = foot.yaw * math.pi / 2.0
    c, s = math.cos(yaw), math.sin(yaw)
    out = np.eye(4)
    out[:2, :2] = [[c, -s], [s, c]]
    out[:3, 3] = (cx * PITCH_M / 2.0, cy * PITCH_M / 2.0, foot.h * HALF_PITCH_M)
    return out


def entry_stance(clip: Clip, facing: int, offset: tuple[int, int, int]) -> Stance:
    """The stance a clip starts from with the planted foot at ``offset`` facing ``facing``.

    Parity "a" plants foot_a, so foot_b moves: ``Stance.feet`` is (foot_a, foot_b) and
    ``moving`` is 1; parity "b" the reverse.
    """
    action = BY_NAME[clip.action]
    i, j, h = offset
    planted = Foot(i, j, h, facing)
    di, dj = to_world(facing, *action.entry_offset_cells)
    moving = Foot(i + di, j + dj, h + clip.entry_split_half, facing)
    if clip.parity == "a":
        return Stance((planted, moving), facing, 1)
    return Stance((moving, planted), facing, 0)


def check_run(
    clip: Clip, facing: int, offset: tuple[int, int, int], robot: Robot
) -> tuple[str | None, float]:
    """One run: (why it fails or None, worst keyframe error m)."""
    if not clip.ok:
        return f"clip failed to compile: {clip.reason}", float(np.max(clip.error_m))
    stance = entry_stance(clip, facing, offset)
    after = apply_action(stance, BY_NAME[clip.action])
    if after is None:
        return "the action does not accept the clip's entry stance", math.inf
    world_T_planted = foot_pose(stance.planted_foot)
    world_targets = world_T_planted @ clip.targets
    ends = (stance.moving_foot, after.feet[stance.moving])
    for name, k, foot in (("start", 0, ends[0]), ("end", -1, ends[1])):
        miss_m, miss_rad = pose_error(foot_pose(foot), world_targets[k])
        if miss_m > STRIPE_MATCH_M or miss_rad > STRIPE_MATCH_M:
            return f"{name} keyframe is off the stance's stripe by {miss_m * 1e3:.3f} mm", miss_m
    errors = np.array(
        [
            pose_error(target, world_T_planted @ planted_T_free(q, clip.parity, robot))
            for target, q in zip(world_targets, clip.q_rad, strict=True)
        ]
    )
    step_rad = float(np.abs(np.diff(clip.q_rad, axis=0)).max())
    reason = verdict(errors[:, 0], errors[:, 1], elbow_branches(clip.q_rad), step_rad)
    return reason, float(errors[:, 0].max())


def validate(
    library: ClipLibrary,
    facings: int = N_HEADINGS,
    offsets: int = 3,
    seed: int = 0,
    families: tuple[Family, ...] = CORE_FAMILIES,
    robot: Robot | None = None,
) -> ValidationReport:
    """Run every core clip of ``library`` in each of ``facings`` headings at ``offsets`` random
    map offsets (seeded by ``seed``); see the module docstring for what a run checks."""
    rob = default_robot() if robot is None else robot
    rng = np.random.default_rng(seed)
    core = [c for c in library.clips if BY_NAME[c.action].family in families]
    failures: list[RunFailure] = []
    worst_m, jumps, runs = 0.0, 0, 0
    for clip in core:
        branch = elbow_branches(clip.q_rad)
        flipped = bool(branch[0] == 0 or np.any(branch != branch[0]))
        for facing in range(facings):
            for _ in range(offsets):
                i, j = (int(v) for v in rng.integers(-OFFSET_SPAN_CELLS, OFFSET_SPAN_CELLS + 1, 2))
                h = int(rng.integers(MAX_SPLIT_HALF_VOXELS, OFFSET_MAX_HALF_VOXELS + 1))
                reason, error_m = check_run(clip, facing, (i, j, h), rob)
                runs += 1
                jumps += flipped
                worst_m = max(worst_m, error_m)
                if reason is not None:
                    failures.append(RunFailure(clip.key, facing, (i, j, h), reason))
    return ValidationReport(
        runs=runs,
        runs_passed=runs - len(failures),
        actions=len({c.action for c in core}),
        clips=len(core),
        facings=facings,
        offsets=offsets,
        keyframes_checked=runs * (len(core[0].q_rad) if core else 0),
        worst_error_mm=worst_m * 1e3,
        branch_jumps=jumps,
        failures=tuple(failures),
    )
