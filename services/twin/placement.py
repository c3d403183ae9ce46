"""Block placements (§4.5, §4.6, Appendix C.3): validating a family's gesture and
collision-aware family selection. The families are ``services.twin.families``; the gesture's
keyframes, seat and sweep are ``services.twin.placement_gesture``.

**Both legs.** Either foot may be the planted one (§4.3): ``Stance.feet[1]`` is the URDF's
foot_b, so with it free the keyframes are solved as ``ik(planted_T_free)``, and with it planted
as ``ik(inv(planted_T_free))``, the chain reversed (as ``services.twin.clips`` does). The twin
assumes the payload gripper rides behind whichever foot swings (Table 2.2: every movement is
available in both leg parities); the parity check is that the arrival stance's moving foot is
the one the family swings (the back foot, or the front one for from-behind).

**Validation** (§4.5: "IK feasibility for both legs at every keyframe of the gesture,
foot-parity match with the arrival stance, and collision checks for the carried block through
the full motion"), in order: the arrival stance is a resting stance (feet level, side by side
across the heading, one cell apart) whose moving foot is the family's; the drop height is
offered and lands on the full-voxel lattice; IK, warm-started keyframe to keyframe, reaches
every keyframe with the free foot level; the seat is free; between consecutive keyframes the
block, the free foot and its gripper sweep only free space and never enter the planted foot's
envelope; and at least one cell of the block whose cell below is not its own (its lowest
course, or a stagger's overhang) rests on a filled slab or the ground. The first failure is
the answer (``FamilyCheck.reason``).

**Selection** (§4.6, Algorithm 3): families in preference order (from-behind first for a first
support, Algorithm 3's bootstrap), each drop height the family offers, each heading that
Eq. 4.1 allows (the robot's own facing first); the candidate stance is the resting stance from
which the family lands the block exactly on the target; a candidate that validates is walked
to with ``stance.plan`` (carrying), and the first walk that arrives is the choice. Validation
runs before the walk because it is the cheaper of the two; the choice is the one the thesis's
walk-then-validate loop makes. A block with no feasible family is a reported answer, never an
exception.

Pure module: no zenoh, no I/O.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Final, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from proto.catalog import block as catalog_block
from proto.lattice import HALF_PITCH_M, HALF_VOXELS_PER_VOXEL, PITCH_M
from services.twin.families import (
    DROP_HEIGHTS_VOXELS,
    FAMILIES,
    QUARTER_TURNS,
    Family,
    block_drop_heights,
    placed_orientation,
)
from services.twin.kinematics import IkSettings, flat_pose, ik
from services.twin.locomotion import ACTIONS, SWITCH_LEG
from services.twin.placement_gesture import (
    Cell,
    Keyframe,
    Payload,
    carry_lift_half,
    foot_point,
    footprint,
    keyframes,
    robot_offset,
    seat,
    sweep_hit,
)
from services.twin.robot import Robot, default_robot
from services.twin.stance import (
    CarriedBlock,
    Goal,
    PlanSettings,
    Step,
    legal_stance,
    plan,
    successor,
)
from services.twin.world import FORWARD, N_HEADINGS, Foot, Stance, World

Reason = Literal["stance", "parity", "out of reach", "ik", "collision", "unsupported"]
"""Why a family fails: not a resting stance; the wrong foot is free; no such drop height (or a
half-voxel stance); IK failed at a keyframe; the sweep or the seat hits something; the seat
has nothing under it."""

MAX_WALKS: Final[int] = 8
"""Walks planned per block before selection gives up (each is an A* search, §4.4)."""


@dataclass(frozen=True)
class FamilyCheck:
    """Outcome of ``validate_family``: ``ok``, or the first ``reason`` it fails (and detail)."""

    ok: bool
    family: str
    drop_height: int
    reason: Reason | None = None
    detail: str = ""
    landing_cells: tuple[Cell, ...] = ()
    """The cells the block lands on (sorted); empty when it never gets that far."""
    keyframes: tuple[Keyframe, ...] = ()
    q_rad: tuple[tuple[float, ...], ...] = ()
    """(n_keyframes, 5) URDF joint angles, rad, one row per keyframe: FK gives the free foot's
    pose in the planted foot's frame when foot_b swings, its inverse when foot_a does."""


@dataclass(frozen=True)
class Attempt:
    """One candidate selection rejected: family, drop height, heading and why."""

    family: str
    drop_height: int
    heading: int
    reason: str


@dataclass(frozen=True)
class PlacementSettings:
    """Selection settings; the defaults are §4.6's."""

    drop_heights: tuple[int, ...] = DROP_HEIGHTS_VOXELS
    """Drop heights to try, in order (each also needs the family to offer it); a block of two
    courses then tries each with its top course there (``families.block_drop_heights``)."""
    max_walks: int = MAX_WALKS
    """Walks planned before giving up on the block."""
    plan_settings: PlanSettings | None = None
    """The stance planner's settings for each walk (None: §4.4's)."""
    ik_settings: IkSettings = field(default_factory=IkSettings)
    """The keyframes' IK settings."""


@dataclass(frozen=True)
class PlacementChoice:
    """The answer of ``choose_placement``."""

    status: Literal["placed", "infeasible"]
    reason: str
    family: Family | None = None
    stance: Stance | None = None
    """The arrival stance (physical foot order) the gesture runs from."""
    drop_height: int | None = None
    walk: tuple[Step, ...] = ()
    n_turns: int = 0
    """Signed quarter turns walked (Eq. 4.1's n_turns)."""
    placed_orientation: int | None = None
    landing_cells: tuple[Cell, ...] = ()
    check: FamilyCheck | None = None
    attempts: tuple[Attempt, ...] = ()
    """Every rejected candidate, in try order."""
    walks_planned: int = 0
    elapsed_s: float = 0.0


# -- validation ------------------------------------------------------------------------------


def _fail(
    family: Family,
    drop: int,
    reason: Reason,
    detail: str,
    cells: tuple[Cell, ...] = (),
    frames: tuple[Keyframe, ...] = (),
    qs: tuple[tuple[float, ...], ...] = (),
) -> FamilyCheck:
    return FamilyCheck(False, family.name, drop, reason, detail, cells, frames, qs)


IK_CHAIN_MEMO_SIZE: Final[int] = 65_536
"""Keyframe chains ``ik_chain`` remembers before it starts afresh."""

_IK_CHAINS: dict[
    tuple[int, IkSettings, tuple[bytes, ...]],
    tuple[Robot, int, str | None, tuple[tuple[float, ...], ...]],
] = {}


def ik_chain(
    targets: Sequence[NDArray[np.float64]], settings: IkSettings, rob: Robot
) -> tuple[int, str | None, tuple[tuple[float, ...], ...]]:
    """IK along a gesture's keyframe targets, each seeded with the previous solution:
    (index of the first target that fails or -1, its reason, the solutions before it).

    ``ik`` is a pure function of its inputs (its restarts draw from ``settings.rng_seed``) and
    the targets are poses in the planted foot's frame, so every placement from the same
    relative stance, drop and family (each copy of a structure, each retry of a choice) asks
    the same chain. It is remembered on the targets' exact bytes, the settings and the robot
    (held alive with the answer, so its id names it), and solved once.
    """
    key = (id(rob), settings, tuple(t.tobytes() for t in targets))
    known = _IK_CHAINS.get(key)
    if known is not None and known[0] is rob:
        return known[1], known[2], known[3]
    qs: list[tuple[float, ...]] = []
    q_prev: ArrayLike | None = None
    failed, why = -1, None
    for n, target in enumerate(targets):
        res = ik(target, q_prev, settings, rob)
        if not res.success:
            failed, why = n, res.reason
            break
        q_prev = res.q_rad
        qs.append(tuple(float(v) for v in res.q_rad))
    if len(_IK_CHAINS) >= IK_CHAIN_MEMO_SIZE:
        _IK_CHAINS.clear()
    _IK_CHAINS[key] = (rob, failed, why, tuple(qs))
    return failed, why, tuple(qs)


def validate_family(
    world: World,
    stance: Stance,
    family: Family,
    block: Payload,
    drop_height: int,
    robot: Robot | None = None,
    ik_settings: IkSettings | None = None,
) -> FamilyCheck:
    """Whether ``family`` can drop the carried ``block`` at ``drop_height`` voxels (relative to
    the planted sole) from ``stance``: the checks of the module docstring, first failure
    returned."""
    rob = default_robot() if robot is None else robot
    settings = ik_settings or IkSettings()
    planted, moving = stance.planted_foot, stance.moving_foot
    heading = stance.heading % N_HEADINGS
    if any((f.yaw - heading) % 2 for f in stance.feet) or planted.h != moving.h:
        return _fail(family, drop_height, "stance", "feet not level and across the heading")
    offset = robot_offset(stance, moving)
    want = (-1.0, 0.0) if family.swing_foot == "back" else (1.0, 0.0)
    if offset == (-want[0], 0.0):
        return _fail(family, drop_height, "parity", f"the {family.swing_foot} foot is planted")
    if offset != want:
        return _fail(family, drop_height, "stance", f"feet {offset} apart, not a resting stance")
    if drop_height not in block_drop_heights(family, catalog_block(block.name).courses):
        return _fail(family, drop_height, "out of reach", "the family has no such drop height")
    seat_bottom = planted.h + HALF_VOXELS_PER_VOXEL * drop_height
    if planted.h % HALF_VOXELS_PER_VOXEL or seat_bottom < 0:
        return _fail(family, drop_height, "out of reach", "the seat is off the voxel lattice")
    cells, _ = seat(stance, family, block, seat_bottom)
    frames = keyframes(stance, family, block, drop_height)
    _, _, height = footprint(block)
    targets: list[NDArray[np.float64]] = []
    for kf in frames:
        fx, fy = foot_point(kf)
        z_m = (kf.bottom_half + height - planted.h) * HALF_PITCH_M
        planted_T_free = flat_pose((fx * PITCH_M, fy * PITCH_M, z_m), kf.yaw_rad)
        # feet[1] is the URDF's foot_b: free, it is the chain's tip; planted, the chain is
        # solved reversed, foot_a's pose in foot_b's frame (the leg that swings is foot_a).
        target = planted_T_free if stance.moving == 1 else np.linalg.inv(planted_T_free)
        targets.append(np.asarray(target, dtype=np.float64))
    failed, why, q_all = ik_chain(targets, settings, rob)
    if failed >= 0:
        reason: Reason = "out of reach" if (why or "").startswith("out of reach") else "ik"
        detail = f"{frames[failed].name}: {why}"
        return _fail(family, drop_height, reason, detail, cells, frames, q_all)
    if not all(world.is_free(c) for c in cells):
        return _fail(family, drop_height, "collision", "the seat is occupied", cells, frames, q_all)
    for a, b in itertools.pairwise(frames):
        hit = sweep_hit(world, stance, block, a, b)
        if hit is not None:
            return _fail(family, drop_height, "collision", hit, cells, frames, q_all)
    # Support: a cell whose cell below is not the block's own rests on a filled slab or the
    # ground. That is every cell of the lowest course, and a stagger's overhang too: a block
    # whose lower course lands on the floor, or whose overhang lands on its provider, is held.
    own = set(cells)
    under = [(i, j, k) for i, j, k in cells if (i, j, k - 1) not in own]
    if not any(world.is_filled(i, j, HALF_VOXELS_PER_VOXEL * k - 1) for i, j, k in under):
        detail = "nothing under the block"
        return _fail(family, drop_height, "unsupported", detail, cells, frames, q_all)
    return FamilyCheck(True, family.name, drop_height, None, "", cells, frames, q_all)


# -- selection -------------------------------------------------------------------------------


def symmetry_period(name: str) -> int:
    """Smallest number of quarter turns (1, 2 or 4) that maps the block onto itself."""
    b = catalog_block(name)
    base = b.rotated(0)
    for period in (1, 2):
        if np.array_equal(b.rotated(period), base):
            return period
    return QUARTER_TURNS


def is_first_support(world: World, cells: Sequence[Cell]) -> bool:
    """Whether the block is a first support (Algorithm 3, line 11): on the ground with nothing
    built in any column of its footprint or beside it. Selection then tries the from-behind
    families first, which also covers Algorithm 3's fallback to them after every other fails."""
    if min(c[2] for c in cells) != 0:
        return False
    near = {(i + di, j + dj) for i, j, _ in cells for di in (-1, 0, 1) for dj in (-1, 0, 1)}
    return not (near & world.occupied_columns())


def _candidate(
    family: Family, payload: Payload, heading: int, planted_h: int, target: Sequence[Cell]
) -> Stance:
    """The resting stance from which ``family`` lands ``payload`` on ``target``: found at the
    origin and translated, since a landing moves with the stance cell for cell."""
    probe_planted = Foot(0, 0, planted_h, heading)
    fx, fy = FORWARD[heading]
    back = (fx, fy) if family.swing_foot == "front" else (-fx, -fy)
    probe = Stance((Foot(back[0], back[1], planted_h, heading), probe_planted), heading, 0)
    cells, _ = seat(probe, family, payload, planted_h)  # only the plan position is used
    di = min(c[0] for c in target) - min(c[0] for c in cells)
    dj = min(c[1] for c in target) - min(c[1] for c in cells)
    planted = Foot(di, dj, planted_h, heading)
    moving = Foot(back[0] + di, back[1] + dj, planted_h, heading)
    return Stance((moving, planted), heading, 0)


SETTLE_MOVES: Final[int] = 2
"""Moves of the other foot tried, once a walk has put one foot on the planted stripe, to bring
the other onto its stripe with the first one latched (the stance planner's goal is one stripe,
reached by either foot, so its arrival need not be the whole stance, §4.4)."""


def _same_geometry(a: Stance, b: Stance) -> bool:
    return a.heading % 4 == b.heading % 4 and {f.key for f in a.feet} == {f.key for f in b.feet}


def _settle(
    world: World, here: Stance, cand: Stance, carried: CarriedBlock
) -> tuple[Step, ...] | None:
    """Up to SETTLE_MOVES moves of the foot off the planted stripe (each after a switchLeg if
    the planted one would move), ending in ``cand``'s geometry; breadth first, None if none."""
    anchor = cand.planted_foot.key
    frontier: list[tuple[Stance, tuple[Step, ...]]] = [(here, ())]
    seen = {here.key}
    for _ in range(SETTLE_MOVES):
        nxt: list[tuple[Stance, tuple[Step, ...]]] = []
        for stance, path in frontier:
            if stance.moving_foot.key == anchor:
                stance = Stance(stance.feet, stance.heading, 1 - stance.moving)
                path = (*path, Step(SWITCH_LEG, stance))
            for action in ACTIONS:
                after = successor(world, stance, action, carried)
                if after is None or action is SWITCH_LEG or after.key in seen:
                    continue
                seen.add(after.key)
                steps = (*path, Step(action, after))
                if _same_geometry(after, cand):
                    return steps
                nxt.append((after, steps))
        frontier = nxt
    return None


def walk_stances(
    world: World, start: Stance, cand: Stance, carried: CarriedBlock, settings: PlanSettings | None
) -> tuple[tuple[Step, ...], Stance | None, str]:
    """A walk from ``start`` ending exactly in ``cand``'s geometry with its moving foot free:
    a plan to the planted stripe (``stance.plan``), then ``_settle`` for the other foot, then a
    switchLeg if the wrong foot is free."""
    steps: tuple[Step, ...] = ()
    here = start
    if not _same_geometry(here, cand):
        goal = Goal(cand.planted_foot, heading=cand.heading)
        result = plan(world, here, goal, carried, settings)
        if result.status != "found":
            return (), None, f"walk {result.status}: {result.reason}"
        steps = result.path
        here = steps[-1].stance if steps else here
    if not _same_geometry(here, cand):
        settle = _settle(world, here, cand, carried)
        if settle is None:
            return (), None, "the walk arrives in another stance and cannot settle"
        steps, here = (*steps, *settle), settle[-1].stance
    if here.moving_foot.key != cand.moving_foot.key:
        here = Stance(here.feet, here.heading, 1 - here.moving)
        steps = (*steps, Step(SWITCH_LEG, here))
    return steps, here, ""


def choose_placement(
    world: World,
    robot_stance: Stance,
    block_cells: ArrayLike,
    block_orientation: int,
    carried_orientation: int,
    *,
    block_name: str = "2x2",
    settings: PlacementSettings | None = None,
    robot: Robot | None = None,
) -> PlacementChoice:
    """The first family, in preference order, that validates from a stance the robot can walk
    to and lands ``block_name`` on ``block_cells`` ((n, 3) cells) at ``block_orientation``
    (quarter turns), the block being carried at world yaw ``carried_orientation`` now.

    Raises ValueError if the cells are not the named block at that orientation (broken input);
    an infeasible placement is an answer (``status="infeasible"``)."""
    t0 = time.perf_counter()
    s = settings or PlacementSettings()
    arr = np.asarray(block_cells, dtype=np.int64).reshape(-1, 3)
    target = tuple(sorted((int(i), int(j), int(k)) for i, j, k in arr))
    shape = catalog_block(block_name).rotated(block_orientation)
    expect = tuple(sorted(tuple(int(v) for v in row + arr.min(axis=0)) for row in shape))
    if target != expect:
        raise ValueError(
            f"cells {target} are not a {block_name} at orientation {block_orientation}"
        )
    attempts: list[Attempt] = []

    def infeasible(reason: str, walks: int = 0) -> PlacementChoice:
        return PlacementChoice("infeasible", reason, attempts=tuple(attempts),
                               walks_planned=walks, elapsed_s=time.perf_counter() - t0)  # fmt: skip

    if not all(world.is_free(c) for c in target):
        return infeasible("the target cells are occupied")
    order = list(FAMILIES)
    if is_first_support(world, target):  # Algorithm 3: the from-behind drop bootstraps
        order.sort(key=lambda f: f.style != "from_behind")
    period = symmetry_period(block_name)
    # The walk carries the block where the gesture's carry keyframe has it (a two-course block
    # hangs a voxel lower under the same latch point, ``carry_lift_half``).
    carried = CarriedBlock(
        height_half=catalog_block(block_name).courses * HALF_VOXELS_PER_VOXEL,
        lift_half=carry_lift_half(Payload(block_name)),
    )
    landed = frozenset((i, j, HALF_VOXELS_PER_VOXEL * k + d) for i, j, k in target for d in (0, 1))
    k_low = min(c[2] for c in target)
    courses = catalog_block(block_name).courses
    cur = robot_stance.heading % N_HEADINGS
    # The robot's own facing first, then a quarter turn either way, then about-face.
    headings = sorted(range(N_HEADINGS), key=lambda h: min((h - cur) % 4, (cur - h) % 4))
    walks = 0
    for family in order:
        offered = block_drop_heights(family, courses)
        tried = (*s.drop_heights, *(d - (courses - 1) for d in s.drop_heights))
        for drop in (d for d in dict.fromkeys(tried) if d in offered):
            planted_h = HALF_VOXELS_PER_VOXEL * (k_low - drop)
            if planted_h < 0:
                continue
            for heading in headings:
                n_mod = (heading - robot_stance.heading) % N_HEADINGS
                placed = placed_orientation(carried_orientation, n_mod, family)
                if (placed - block_orientation) % period:
                    continue
                payload = Payload(block_name, (carried_orientation + n_mod) % QUARTER_TURNS)
                cand = _candidate(family, payload, heading, planted_h, target)

                def reject(why: str, f: Family = family, d: int = drop, h: int = heading) -> None:
                    attempts.append(Attempt(f.name, d, h, why))

                if not legal_stance(world, cand):
                    reject("stance: the candidate stance is not legal")
                    continue
                check = validate_family(world, cand, family, payload, drop, robot, s.ik_settings)
                if not check.ok:
                    reject(f"{check.reason}: {check.detail}")
                    continue
                if check.landing_cells != target:
                    reject("the landing misses the target")
                    continue
                # The robot stands on the arrival stance again once the block is down, so the
                # block must not land on its stripes or in their headroom (a variant that drops
                # the block where the swinging foot stood would strand it: no walk home).
                if not legal_stance(world.with_slabs(landed), cand):
                    reject("stance: the block lands on the arrival stance's stripes")
                    continue
                if walks >= s.max_walks:
                    return infeasible(f"{walks} walks planned, none arrived", walks)
                walks += 1
                steps, arrival, why = walk_stances(
                    world, robot_stance, cand, carried, s.plan_settings
                )
                if arrival is None:
                    reject(why)
                    continue
                n_turns = sum(st.action.turn_quarters for st in steps)
                return PlacementChoice(
                    "placed", f"{family.name} at drop {drop} after {len(steps)} moves",
                    family, arrival, drop, steps, n_turns,
                    placed_orientation(carried_orientation, n_turns, family),
                    check.landing_cells, check, tuple(attempts), walks,
                    time.perf_counter() - t0,
                )  # fmt: skip
    return infeasible("no family validates from a reachable stance", walks)
