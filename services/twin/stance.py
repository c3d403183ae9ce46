"""Stance-level planning (§4.4): weighted A* over stances with the catalog as its actions.

State: both feet (index cell, sole height, yaw), the heading and the leading gripper
(``services.twin.world.Stance``). Actions: ``services.twin.locomotion.ACTIONS``. Search:

    f = g + ASTAR_WEIGHT * h,   h = min over feet of (d_xy / 2 + d_z / 2) + 1.4 [wrong facing]

with d_xy the Manhattan distance, in cells, from a foot's stripe centre to the goal stripe's,
d_z the height difference in voxels, and the 1.4 added when a goal facing is asked for and the
robot does not have it. The reference point is the foot nearer the goal, because the goal is
reached by whichever foot lands on it. Action costs are built to bound each move's drop in h
(``services.twin.locomotion``), so h is a lower bound and the weight is the only source of
suboptimality (§4.4).

Legality is checked at expansion (§4.4), in ``successor``: the landing stripe is free with
headroom and has a supported cell, the split matches the action, the feet stay within reach and
share no column, the swing is clear, a carried block's sweep is clear, and the parity follows
the action. The swing is modelled as the box of columns spanned by the free foot's start and
end stripes, clear from the highest of the start, end and planted soles up to
``SWING_CLEARANCE_HALF_VOXELS`` above it (and each end's own column from its sole up).

A foot that a turn left lying along the heading re-seats across it on its next move
(``services.twin.locomotion.seat_index``), so every move depends on the stripes alone and the
two grippers' versions of one geometry share their legality checks.

``successor`` states the rule for one move; the search does not call it. Its geometric half is
the same for every stance with the same feet relative to the planted one, and its world half is
the same for a whole search, so ``plan`` expands through ``services.twin.stance_tables``: each
move's geometry worked out once (with the catalog's own functions), the world's answers as the
byte tables of ``LegalityGrid`` over the search region, and the states as integer codes. The
loop runs compiled (``services.twin.stance_kernel``, numba) and is otherwise the plain one kept
in ``services.twin.stance_reference``; a test holds every answer (status, path, cost,
expansions) to it.

Before searching, ``services.twin.reachability.reachable`` floods foot positions ignoring
heading, parity and the other foot: a sound over-approximation, so a goal it cannot reach is
unreachable outright. Results are answers (``PlanResult.status``), never exceptions.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Final, Literal

from services.twin import stance_kernel
from services.twin.locomotion import (
    MAX_FOOT_SPAN_CELLS,
    MAX_SPLIT_HALF_VOXELS,
    SWING_CLEARANCE_HALF_VOXELS,
    TURN_COST,
    Action,
    landing_foot,
    stance_after,
)
from services.twin.reachability import reachable_in
from services.twin.stance_tables import LegalityGrid, stripe_bounds
from services.twin.world import (
    N_HEADINGS,
    STANCE_HEADROOM_HALF_VOXELS,
    Foot,
    Region,
    Stance,
    World,
)

ASTAR_WEIGHT: Final[float] = 2.2
"""Inflation of the heuristic, f = g + 2.2 h (§4.4)."""

ASTAR_NODE_BUDGET: Final[int] = 30_000
"""Expanded-node budget of one search (§4.4)."""

ASTAR_NODE_BUDGET_CARRYING: Final[int] = 50_000
"""Budget while carrying a block, raised for the long walks to a placement (§4.4)."""

WRONG_FACING_COST: Final[float] = TURN_COST
"""Heuristic term when the goal asks for a facing the robot lacks: at least one turn (§4.4)."""

REGION_MARGIN_CELLS: Final[int] = 3
"""Columns around start, goal and terrain that the search may use (§4.4's bounded region)."""

PlanStatus = Literal["found", "unreachable", "exhausted", "budget_spent"]
"""found: a path; unreachable: start/goal illegal, goal outside the region, or the pre-check
proves no foot can get there; exhausted: every stance in the region searched, none is the goal
(a proof); budget_spent: the node budget ran out first (no proof either way)."""


@dataclass(frozen=True)
class CarriedBlock:
    """A block riding on the robot, as the box it sweeps (§4.4, §4.5.1).

    It occupies the columns under the body (the bounding rectangle of both stripes), from
    ``lift_half`` above the higher sole up for ``height_half``; during a move it sweeps the box
    spanning its place before and after.
    """

    height_half: int = 2
    lift_half: int = STANCE_HEADROOM_HALF_VOXELS


@dataclass(frozen=True)
class Goal:
    """A foot stripe to stand on, optionally with the heading and leading gripper to arrive with."""

    foot: Foot
    """The stripe (either foot may stand on it) and its sole height."""
    heading: int | None = None
    """Facing to arrive with, quarter turns from +x; None: any."""
    moving: int | None = None
    """Gripper that leads on arrival (the parity, ``Stance.moving``); None: either."""


@dataclass(frozen=True)
class PlanSettings:
    """Search settings; the defaults are §4.4's."""

    weight: float = ASTAR_WEIGHT
    """Heuristic inflation w in f = g + w h."""
    node_budget: int | None = None
    """None: ASTAR_NODE_BUDGET, or ASTAR_NODE_BUDGET_CARRYING when carrying."""
    margin_cells: int = REGION_MARGIN_CELLS
    """Margin of the automatic region."""
    region: Region | None = None
    """An explicit search region; None: start, goal and terrain plus the margin."""
    precheck: bool = True
    """Run the reachability flood first (off only to test the search's own proofs)."""


@dataclass(frozen=True)
class Step:
    """One planned move and the stance it leaves the robot in."""

    action: Action
    stance: Stance


@dataclass(frozen=True)
class PlanResult:
    """The answer of one search."""

    status: PlanStatus
    path: tuple[Step, ...]
    """The moves in order, empty unless found (or already at the goal)."""
    cost: float
    """Summed action cost of the path."""
    expanded: int
    """Stances expanded by A* (0 when answered before searching)."""
    elapsed_s: float
    """Wall time of the whole call, pre-check included."""
    reason: str
    """One line saying why, for logs and the studio."""


def search_region(world: World, feet: Iterable[Foot], margin_cells: int) -> Region:
    """Columns spanned by the feet and the terrain, grown by the margin; heights up to the
    highest surface (no sole can stand above it)."""
    cols = [c for f in feet for c in f.stripe()] + list(world.occupied_columns())
    i_s, j_s = [c[0] for c in cols], [c[1] for c in cols]
    return Region(
        min(i_s) - margin_cells,
        max(i_s) + margin_cells,
        min(j_s) - margin_cells,
        max(j_s) + margin_cells,
        world.max_height_half(),
    )


def legal_stance(world: World, stance: Stance, region: Region | None = None) -> bool:
    """Both stripes legal and in the region, no shared column, within reach and split."""
    a, b = stance.feet
    if region is not None and not all(region.contains(f.stripe(), f.h) for f in (a, b)):
        return False
    if set(a.stripe()) & set(b.stripe()) or abs(a.h - b.h) > MAX_SPLIT_HALF_VOXELS:
        return False
    return world.stripe_legal(a.stripe(), a.h) and world.stripe_legal(b.stripe(), b.h)


def successor(
    world: World,
    stance: Stance,
    action: Action,
    carried: CarriedBlock | None = None,
    region: Region | None = None,
    seat: tuple[int, int] | None = None,
) -> Stance | None:
    """The stance ``action`` leads to if §4.4's legality holds for it, else None.

    ``stance`` is assumed legal; only what the move changes is checked. ``seat`` is the moving
    foot's seated index, if already known (``services.twin.locomotion.landing_foot``).
    """
    if action.family == "switchLeg":
        return Stance(stance.feet, stance.heading, 1 - stance.moving)
    landed = landing_foot(stance, action, seat)
    if landed is None:
        return None
    start, planted = stance.feet[stance.moving], stance.feet[1 - stance.moving]
    cells = landed.stripe()
    if region is not None and not region.contains(cells, landed.h):
        return None
    (lx2, ly2), (px2, py2) = landed.centre2(), planted.centre2()
    if max(abs(lx2 - px2), abs(ly2 - py2)) > 2 * MAX_FOOT_SPAN_CELLS + 1:
        return None
    if abs(landed.h - planted.h) > MAX_SPLIT_HALF_VOXELS or set(cells) & set(planted.stripe()):
        return None
    if not world.stripe_legal(cells, landed.h):
        return None
    # Swing: the box over both ends, clear from the highest sole to the arch. Each end's own
    # column below that floor is within its stripe's headroom (splits and rises are at most a
    # headroom), which the stance rule has already cleared.
    floor = max(start.h, landed.h, planted.h)
    i0, i1, j0, j1 = stripe_bounds((start, landed))
    if not world.box_clear(i0, i1, j0, j1, floor, floor + SWING_CLEARANCE_HALF_VOXELS):
        return None
    if carried is not None:
        # The block rides over the body before and after; it sweeps the box spanning both.
        i0, i1, j0, j1 = stripe_bounds((start, planted, landed))
        lo = max(start.h, planted.h) + carried.lift_half
        hi = max(landed.h, planted.h) + carried.lift_half
        if not world.box_clear(i0, i1, j0, j1, min(lo, hi), max(lo, hi) + carried.height_half):
            return None
    return stance_after(stance, action, landed)


def heuristic(stance: Stance, goal: Goal) -> float:
    """§4.4's h: from the foot nearer the goal, d_xy / 2 + d_z / 2, +1.4 for a wrong facing."""
    gx, gy = goal.foot.centre2()
    best = min(
        0.25 * (abs(x - gx) + abs(y - gy)) + 0.25 * abs(f.h - goal.foot.h)
        for f in stance.feet
        for x, y in (f.centre2(),)
    )
    if goal.heading is not None and stance.heading % 4 != goal.heading % 4:
        best += WRONG_FACING_COST
    return best


def at_goal(stance: Stance, goal: Goal) -> bool:
    """Whether a foot stands on the goal stripe with the asked heading and leading gripper."""
    if goal.heading is not None and stance.heading % 4 != goal.heading % 4:
        return False
    if goal.moving is not None and stance.moving != goal.moving:
        return False
    return any(f.key == goal.foot.key for f in stance.feet)


def node_budget(carried: CarriedBlock | None, settings: PlanSettings) -> int:
    """Expansions one search may spend: the settings' own, else §4.4's 30,000 or, carrying,
    50,000."""
    if settings.node_budget is not None:
        return settings.node_budget
    return ASTAR_NODE_BUDGET_CARRYING if carried is not None else ASTAR_NODE_BUDGET


def _search(
    grid: LegalityGrid, start: Stance, goal: Goal, weight: float, budget: int
) -> tuple[PlanStatus, str, int, tuple[Step, ...], float]:
    """§4.4's weighted A* from a legal start to a goal in the region, over integer codes.

    The loop is the reference's (``stance_reference.plan_reference``) step for step, run as
    ``services.twin.stance_kernel``'s compiled kernel: the same heap entries in the same order
    (ties by push count), the same closed set, best-g test and budget, legal moves from
    ``stance_tables``' relative moves checked against the grid. Returns (status, reason,
    expanded, path, cost).
    """
    status, expanded, cost, rows = stance_kernel.search(
        grid, start, goal.foot, None if goal.heading is None else goal.heading % N_HEADINGS,
        goal.moving, heuristic(start, goal), weight, budget, WRONG_FACING_COST,
    )  # fmt: skip
    if status == stance_kernel.FOUND:
        path = tuple(
            Step(action, Stance((grid.foot(a, start), grid.foot(b, start)), hd, mv))
            for action, a, b, hd, mv in rows
        )
        return "found", f"{len(path)} moves", expanded, path, cost
    if status == stance_kernel.BUDGET_SPENT:
        return (
            "budget_spent",
            f"{budget} nodes expanded without reaching the goal",
            expanded,
            (),
            0.0,
        )
    return (
        "exhausted",
        "every stance in the region was searched; none is the goal",
        expanded,
        (),
        0.0,
    )


def plan(
    world: World,
    start: Stance,
    goal: Goal,
    carried: CarriedBlock | None = None,
    settings: PlanSettings | None = None,
) -> PlanResult:
    """Weighted A* from ``start`` to ``goal`` over the catalog (§4.4); see the module docstring."""
    settings = settings or PlanSettings()
    t0 = time.perf_counter()
    budget = node_budget(carried, settings)
    region = settings.region or search_region(
        world, (*start.feet, goal.foot), settings.margin_cells
    )

    def answer(status: PlanStatus, reason: str, expanded: int = 0, path: tuple[Step, ...] = (),
               cost: float = 0.0) -> PlanResult:  # fmt: skip
        return PlanResult(status, path, cost, expanded, time.perf_counter() - t0, reason)

    if not legal_stance(world, start, region):
        return answer("unreachable", "the start stance is not legal in the region")
    if not region.contains(goal.foot.stripe(), goal.foot.h):
        return answer("unreachable", "the goal stripe lies outside the search region")
    if not world.stripe_legal(goal.foot.stripe(), goal.foot.h):
        return answer("unreachable", "the goal stripe is occupied, unsupported or lacks headroom")
    grid = LegalityGrid(
        world,
        region,
        None if carried is None else carried.lift_half,
        0 if carried is None else carried.height_half,
    )
    if settings.precheck and not reachable_in(grid, start, goal.foot):
        return answer("unreachable", "no foot can reach the goal stripe (pre-check)")
    return answer(*_search(grid, start, goal, settings.weight, budget))
