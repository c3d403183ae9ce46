"""The locomotion catalog of §4.3 (Table 4.1): 61 moves in six families plus switchLeg, as data.

Table 4.1's badges sum to 62 (4 + 6 + 6 + 5 + 22 + 18 + 1) while §4.3 says "61 actions"; the
two agree when the 61 are the foot moves and ``switchLeg``, which moves nothing, is counted
apart. ``CATALOG`` holds the 61 moves, ``SWITCH_LEG`` the toggle, ``ACTIONS`` all 62.

An action moves one foot, the *moving* one (``Stance.moving``), while the other stays latched.
It is described in the robot frame (forward along the heading, lateral to the left) by:

* the displacement of the moving foot's index cell (as seated across the heading, see
  ``seat_index``), in cells, and its rise in half-voxels;
* the heading change (turns pivot 90 degrees about the planted foot);
* the entry split it accepts: moving-foot height minus planted-foot height, half-voxels, before
  the move. 0 is a *flat* stance, a non-zero split a *stair* (§4.3: "on a stair the feet are
  split by half a voxel"; the tall variants split by a full voxel). The exit split is the entry
  split plus the rise;
* whether the parity flips: every move latches the foot it swung and frees the other, so the
  leading gripper alternates; ``switchLeg`` swaps it in place (§4.3).

Parity is a state, not a separate action: every action exists in both parities because either
gripper can be ``moving`` (§4.3). Naming (camelCase, as the thesis's ``goForward``):

* walk (4): ``goForward`` (the leapfrog, index +2, the stance advances a voxel), ``forwardHalf``
  (the inchworm half stride, index +1, the stance advances half a voxel) and the two backwards;
* climb up/down (6 each): ``climb{Up,Down}{FlatStair,StairFlat,StairStair}{Half,Tall}``, the
  riser half a voxel or a voxel, the moving foot leapfrogging 2 cells forward;
* crest (5): ``crest{Ridge,Dip}{Half,Tall}``, the free foot arching over a planted foot that
  stands higher (ridge) or lower (dip) and landing level with where it started, and
  ``crestRidgeHalfTall``, over a ridge half a voxel above the near side and a voxel above the
  far side (the table does not say which five; this fifth is a choice);
* side-step (22): ``sideStep[Wide]{Flat|Down<transition><size>}{Left,Right}``: one cell laterally
  (two when wide), level or descending; the one-cell set adds the half-voxel stair-to-stair
  descent, so 6 + 5 per direction;
* turn (18): ``turn{Left,Right}[{Up,Down}{FlatStair,StairFlat}{Half,Tall}]``, 9 per direction;
* ``switchLeg`` (1).

Costs follow §4.4's bounds so that its heuristic ``h = d_xy/2 + d_z/2 (+1.4)`` stays a lower
bound: a move costs ``max(1, d/2 + dz/2)`` with ``d`` the Manhattan travel of the foot's stripe
centre in cells and ``dz`` its rise in voxels (goForward: 2 cells for cost 1), and a turn adds
``TURN_COST`` plus ``REALIGN_SLACK``. Keyframes are not here: ``swing_endpoints_m`` gives the
free foot's start and end pose in the planted-foot frame, from which the IK compiles clips.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray

from proto.lattice import HALF_PITCH_M, PITCH_M
from services.twin.world import FORWARD, LEFT, N_HEADINGS, Foot, Stance, to_world

Family = Literal["walk", "climbUp", "climbDown", "crest", "sideStep", "turn", "switchLeg"]
"""The seven families of Table 4.1."""

FAMILY_COUNTS: Final[dict[Family, int]] = {
    "walk": 4,
    "climbUp": 6,
    "climbDown": 6,
    "crest": 5,
    "sideStep": 22,
    "turn": 18,
    "switchLeg": 1,
}
"""Actions per family, the figure badges of Table 4.1: 62 in all, the 61 moves and switchLeg."""

NOMINAL_MOVE_S: Final[float] = 9.0
"""Nominal duration of one movement: §2.2 says "on the order of ten seconds", and §6.5.1 times
the physical v2 at 9.0 s per move. The thesis gives no per-family figure, so all share it."""

MIN_MOVE_COST: Final[float] = 1.0
"""Cost of one movement; goForward covers two voxels for this cost (§4.4)."""

TURN_COST: Final[float] = 1.4
"""Least extra cost of a 90 degree turn, §4.4's bound behind the heuristic's +1.4 term."""

REALIGN_SLACK: Final[float] = 0.5
"""Extra cost a turn carries for the next move: the foot left along the new heading re-seats
across it, moving its stripe centre one cell further (Manhattan) than the nominal stride."""

HALF_HALF_VOXELS: Final[int] = 1
"""The half riser, half a voxel (37.5 mm), in half-voxels (§4.3)."""

TALL_HALF_VOXELS: Final[int] = 2
"""The tall riser, a full voxel (75 mm), in half-voxels (§4.3)."""

CANONICAL_ENTRY: Final[tuple[int, int]] = (-1, 0)
"""The resting stance: the moving foot one cell behind the planted one, feet side by side."""

TURN_LANDING: Final[dict[int, tuple[int, int]]] = {+1: (1, 2), -1: (0, -1)}
"""Where a turn lands the moving foot's index, relative to the planted foot's (old frame):
beside the planted stripe, to the left (+1) or right (-1), covering the planted foot's row and
the one ahead. The index is the stripe's right end, hence the asymmetric numbers."""


SWING_CLEARANCE_HALF_VOXELS: Final[int] = 4
"""Clear height the swinging foot needs above the highest sole it passes: two voxels, the
foot's own envelope and the leg's arch (§2.2, §4.3's "arching over the planted foot")."""

MAX_FOOT_SPAN_CELLS: Final[int] = 2
"""Largest offset between the feet's stripe centres along x or y, cells, plus the half cell a
foot left along the heading by a turn sits off the grid: the reach of the catalog's strides
(no measured reach limit is given in the thesis)."""

MAX_SPLIT_HALF_VOXELS: Final[int] = 2
"""Largest height difference between the feet: the tall stair split, one voxel; no catalog
action enters or leaves a larger one (§4.3)."""


@dataclass(frozen=True)
class Action:
    """One catalog action (see the module docstring for the frame and the conventions)."""

    name: str
    family: Family
    forward_cells: int
    """Displacement of the moving foot's index along the heading, cells."""
    lateral_cells: int
    """Displacement of the moving foot's index to the left, cells."""
    rise_half: int
    """Rise of the moving foot, half-voxels (negative descends)."""
    turn_quarters: int
    """Heading change: +1 a left turn, -1 a right turn, else 0."""
    entry_split_half: int | None
    """The step-height limit: the split (moving minus planted height, half-voxels) the action
    accepts, exactly; with ``rise_half`` it fixes the step. None: any split (switchLeg)."""
    entry_offset_cells: tuple[int, int]
    """Canonical start of the moving index relative to the planted one (forward, lateral)."""
    entry_offset_required: bool
    """Whether the moving foot must start exactly there, aligned (turns pivot a set stance)."""
    flips_parity: bool
    """Whether the other gripper leads afterwards."""
    cost: float
    """Search cost, consistent with §4.4's heuristic (module docstring)."""
    duration_s: float
    """Nominal execution time."""

    @property
    def exit_split_half(self) -> int | None:
        """Split after the move, half-voxels (None where any split is accepted)."""
        if self.entry_split_half is None:
            return None
        return self.entry_split_half + self.rise_half

    @property
    def entry_stance(self) -> str:
        """Stance kind before the move: flat (feet level), stair (feet split) or any."""
        return _stance_kind(self.entry_split_half)

    @property
    def exit_stance(self) -> str:
        """Stance kind after the move: flat, stair or any."""
        return _stance_kind(self.exit_split_half)


def _stance_kind(split: int | None) -> str:
    return "any" if split is None else ("flat" if split == 0 else "stair")


def _canonical_stance(action_entry: tuple[int, int], split: int, heading: int = 0) -> Stance:
    """Planted foot at the origin, the moving foot at a robot-frame offset, both aligned."""
    di, dj = to_world(heading, *action_entry)
    planted = Foot(0, 0, 0, heading)
    return Stance((Foot(di, dj, split, heading), planted), heading, 0)


def _make(
    name: str,
    family: Family,
    move: tuple[int, int, int],
    entry_split: int | None,
    entry: tuple[int, int] = CANONICAL_ENTRY,
    turn: int = 0,
) -> Action:
    """Build an action and derive its cost from the stripe-centre travel it causes."""
    forward, lateral, rise = move
    draft = Action(
        name, family, forward, lateral, rise, turn, entry_split, entry, turn != 0,
        family != "switchLeg", 0.0, NOMINAL_MOVE_S,
    )  # fmt: skip
    start = _canonical_stance(entry, entry_split or 0)
    end = apply_action(start, draft)
    assert end is not None
    (x0, y0), (x1, y1) = start.feet[0].centre2(), end.feet[0].centre2()
    travel_cells = (abs(x1 - x0) + abs(y1 - y0)) / 2
    bound = 0.5 * travel_cells + 0.5 * abs(rise) / 2
    cost = max(MIN_MOVE_COST, bound) + ((TURN_COST + REALIGN_SLACK) if turn else 0.0)
    return replace(draft, cost=round(cost, 6))


_SIZES: Final = (("Half", HALF_HALF_VOXELS), ("Tall", TALL_HALF_VOXELS))
_SIDES: Final = (("Left", 1), ("Right", -1))


def _transitions(sign: int, r: int, stair_stair: bool) -> list[tuple[str, int, int]]:
    """(name, entry split, rise) of the flat/stair transitions over a riser r, up (sign +1)
    or down (-1): FlatStair 0 -> sign r, StairFlat -sign r -> 0, StairStair -sign r -> sign r."""
    out = [("FlatStair", 0, sign * r), ("StairFlat", -sign * r, sign * r)]
    if stair_stair:
        out.append(("StairStair", -sign * r, 2 * sign * r))
    return out


def _build_catalog() -> tuple[Action, ...]:
    acts = [
        _make("goForward", "walk", (2, 0, 0), 0),
        _make("forwardHalf", "walk", (1, 0, 0), 0, entry=(1, 0)),
        _make("goBackward", "walk", (-2, 0, 0), 0, entry=(1, 0)),
        _make("backwardHalf", "walk", (-1, 0, 0), 0),
    ]
    climbs: tuple[tuple[Family, str, int], ...] = (("climbUp", "Up", 1), ("climbDown", "Down", -1))
    for family, word, sign in climbs:
        for size, r in _SIZES:
            for tname, split, rise in _transitions(sign, r, stair_stair=True):
                acts.append(_make(f"climb{word}{tname}{size}", family, (2, 0, rise), split))
    for size, r in _SIZES:
        acts.append(_make(f"crestRidge{size}", "crest", (2, 0, 0), -r))
        acts.append(_make(f"crestDip{size}", "crest", (2, 0, 0), r))
    acts.append(_make("crestRidgeHalfTall", "crest", (2, 0, -1), -HALF_HALF_VOXELS))
    for side, lat in _SIDES:
        for wide, width in (("", 1), ("Wide", 2)):
            acts.append(_make(f"sideStep{wide}Flat{side}", "sideStep", (0, lat * width, 0), 0))
            for size, r in _SIZES:
                ss = width == 1 and r == HALF_HALF_VOXELS
                for tname, split, rise in _transitions(-1, r, stair_stair=ss):
                    name = f"sideStep{wide}Down{tname}{size}{side}"
                    acts.append(_make(name, "sideStep", (0, lat * width, rise), split))
    for side, turn in _SIDES:
        f, lat = TURN_LANDING[turn]
        disp = (f - CANONICAL_ENTRY[0], lat - CANONICAL_ENTRY[1])
        acts.append(_make(f"turn{side}", "turn", (*disp, 0), 0, turn=turn))
        for word, sign in (("Up", 1), ("Down", -1)):
            for size, r in _SIZES:
                for tname, split, rise in _transitions(sign, r, stair_stair=False):
                    name = f"turn{side}{word}{tname}{size}"
                    acts.append(_make(name, "turn", (*disp, rise), split, turn=turn))
    return tuple(acts)


def apply_action(stance: Stance, action: Action) -> Stance | None:
    """The stance an action leads to, in world coordinates for any of the four facings, or
    None when the stance does not match the action's entry (split, or a turn's set start).

    Geometry only: whether the lattice allows it is ``services.twin.stance.successor``.
    """
    if action.family == "switchLeg":
        return Stance(stance.feet, stance.heading, 1 - stance.moving)
    landed = landing_foot(stance, action)
    return None if landed is None else stance_after(stance, action, landed)


def landing_foot(
    stance: Stance, action: Action, seat: tuple[int, int] | None = None
) -> Foot | None:
    """Where the moving foot lands (a foot moved by the action), or None on an entry mismatch.

    The displacement applies to the moving foot's index *as seated across the heading*
    (``seat_index``; pass it as ``seat`` when trying many actions from one stance), so the
    answer depends on the stripe, never on how the foot is spelled.
    """
    moving, planted = stance.feet[stance.moving], stance.feet[1 - stance.moving]
    split = action.entry_split_half
    if split is not None and moving.h - planted.h != split:
        return None
    heading = stance.heading % N_HEADINGS
    mi, mj = seat if seat is not None else seat_index(moving, heading, planted)
    if action.entry_offset_required:
        if (moving.yaw - heading) % 2 or (planted.yaw - heading) % 2:
            return None  # a turn pivots a set stance: both feet across the heading
        pi, pj = seat_index(planted, heading, moving)
        if (mi - pi, mj - pj) != to_world(heading, *action.entry_offset_cells):
            return None
    di, dj = to_world(heading, action.forward_cells, action.lateral_cells)
    new_heading = (heading + action.turn_quarters) % N_HEADINGS
    return Foot(mi + di, mj + dj, moving.h + action.rise_half, new_heading)


def seat_index(foot: Foot, heading: int, other: Foot) -> tuple[int, int]:
    """The index cell of ``foot`` spelled across ``heading`` (its right end, yaw = heading).

    A foot lying along the heading (left so by a turn) has no such spelling: it is taken as
    re-seated half a cell towards ``other`` along and across the heading (REALIGN_SLACK pays
    for the extra cell), a rule that is the same in every facing and mirror-symmetric.
    """
    cx, cy = foot.centre2()
    fx, fy = FORWARD[heading]
    lx, ly = LEFT[heading]
    if (foot.yaw - heading) % 2:
        ox, oy = other.centre2()
        along = (ox - cx) * fx + (oy - cy) * fy
        across = (ox - cx) * lx + (oy - cy) * ly
        sf = 1 if along >= 0 else -1
        sl = 1 if across >= 0 else -1
        cx, cy = cx + sf * fx + sl * lx, cy + sf * fy + sl * ly
    return ((cx - lx) // 2, (cy - ly) // 2)


def stance_after(stance: Stance, action: Action, landed: Foot) -> Stance:
    """The stance once the moving foot has landed at ``landed``, with the action's parity."""
    planted = stance.feet[1 - stance.moving]
    feet = (landed, planted) if stance.moving == 0 else (planted, landed)
    parity = 1 - stance.moving if action.flips_parity else stance.moving
    return Stance(feet, landed.yaw, parity)


def swing_endpoints_m(
    action: Action, start_offset_cells: tuple[int, int] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The free foot's start and end pose, ``base_T_foot`` (4, 4) float64 in metres, for clip
    compilation.

    The base frame is the planted foot's: origin at its stripe centre on its sole, x along the
    heading, y to the left, z up. The foot pose is its stripe centre on its sole, yawed as it
    lies. ``start_offset_cells`` (forward, lateral) overrides the canonical entry offset.
    """
    entry = start_offset_cells or action.entry_offset_cells
    start = _canonical_stance(entry, action.entry_split_half or 0)
    end = apply_action(start, action)
    if end is None:
        raise ValueError(f"{action.name} does not start from offset {entry}")
    return _pose_in_base(start.feet[1], start.feet[0]), _pose_in_base(end.feet[1], end.feet[0])


def _pose_in_base(planted: Foot, foot: Foot) -> NDArray[np.float64]:
    (px, py), (fx, fy) = planted.centre2(), foot.centre2()
    yaw = (foot.yaw - planted.yaw) * np.pi / 2
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = [
        (fx - px) * PITCH_M / 2,
        (fy - py) * PITCH_M / 2,
        (foot.h - planted.h) * HALF_PITCH_M,
    ]
    return T


CATALOG: Final[tuple[Action, ...]] = _build_catalog()
"""The 61 foot moves of Table 4.1, in family order."""

SWITCH_LEG: Final[Action] = _make("switchLeg", "switchLeg", (0, 0, 0), None)
"""The seventh family: swap the leading gripper in place (§4.3)."""

ACTIONS: Final[tuple[Action, ...]] = (*CATALOG, SWITCH_LEG)
"""Everything the stance planner may do: the 61 moves and switchLeg."""

BY_NAME: Final[dict[str, Action]] = {a.name: a for a in ACTIONS}
"""Every action by name."""
