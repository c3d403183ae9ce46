"""The stance planner's plain reference search (§4.4): ``services.twin.stance.plan`` as it was
before its successor tables, kept so a test can hold the fast path to it.

The same weighted A* (f = g + w h, ties broken by push order, the node budget, the region and
the pre-check), but over ``Stance`` objects with ``successor`` asked about every action of every
expanded stance. ``plan`` must give the same status, path (actions and stances, spelt alike) and
cost for every search (``tests/services/twin/test_stance_equivalence.py``).
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Iterable
from typing import Final

from services.twin.locomotion import (
    ACTIONS,
    MAX_SPLIT_HALF_VOXELS,
    SWING_CLEARANCE_HALF_VOXELS,
    SWITCH_LEG,
    Action,
    seat_index,
    stance_after,
)
from services.twin.stance import (
    CarriedBlock,
    Goal,
    PlanResult,
    PlanSettings,
    PlanStatus,
    Step,
    at_goal,
    heuristic,
    legal_stance,
    node_budget,
    search_region,
    successor,
)
from services.twin.world import STANCE_HEADROOM_HALF_VOXELS, Column, Foot, Region, Stance, World


def _moves(
    world: World,
    stance: Stance,
    by_split: dict[int, list[Action]],
    carried: CarriedBlock | None,
    region: Region,
    memo: dict[object, list[tuple[Action, Foot]]],
) -> list[tuple[Action, Stance]]:
    """Legal successors of a stance. Legality depends only on the geometry (which foot moves,
    the stripes, the heading), so the two grippers' versions of one geometry share the work."""
    moving, planted = stance.feet[stance.moving], stance.feet[1 - stance.moving]
    geometry = (moving.key, planted.key, stance.heading % 4)
    landings = memo.get(geometry)
    if landings is None:
        landings = []
        seat = seat_index(moving, stance.heading % 4, planted)
        for action in by_split.get(moving.h - planted.h, ()):
            if action.family == "switchLeg":
                continue
            nxt = successor(world, stance, action, carried, region, seat)
            if nxt is not None:
                landings.append((action, nxt.feet[stance.moving]))
        memo[geometry] = landings
    out = [(a, stance_after(stance, a, landed)) for a, landed in landings]
    out.append((SWITCH_LEG, Stance(stance.feet, stance.heading, 1 - stance.moving)))
    return out


def plan_reference(
    world: World,
    start: Stance,
    goal: Goal,
    carried: CarriedBlock | None = None,
    settings: PlanSettings | None = None,
) -> PlanResult:
    """The reference search: what ``services.twin.stance.plan`` answers, the plain way."""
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
    if settings.precheck and not reachable_reference(world, start, goal.foot, region):
        return answer("unreachable", "no foot can reach the goal stripe (pre-check)")

    by_split: dict[int, list[Action]] = {}
    for a in ACTIONS:
        for split in range(-MAX_SPLIT_HALF_VOXELS, MAX_SPLIT_HALF_VOXELS + 1):
            if a.entry_split_half is None or a.entry_split_half == split:
                by_split.setdefault(split, []).append(a)
    moves_memo: dict[object, list[tuple[Action, Foot]]] = {}
    tie = itertools.count()
    best_g = {start.key: 0.0}
    parent: dict[object, tuple[object, Action, Stance] | None] = {start.key: None}
    frontier = [(settings.weight * heuristic(start, goal), next(tie), 0.0, start)]
    closed: set[object] = set()
    expanded = 0
    while frontier and expanded < budget:
        _, _, g, stance = heapq.heappop(frontier)
        key = stance.key
        if key in closed:
            continue
        closed.add(key)
        if at_goal(stance, goal):
            steps: list[Step] = []
            link = parent[key]
            while link is not None:
                prev, action, reached = link
                steps.append(Step(action, reached))
                link = parent[prev]
            path = tuple(reversed(steps))
            return answer("found", f"{len(path)} moves", expanded, path, g)
        expanded += 1
        for action, nxt in _moves(world, stance, by_split, carried, region, moves_memo):
            g2 = g + action.cost
            k2 = nxt.key
            if k2 in closed or g2 >= best_g.get(k2, float("inf")):
                continue
            best_g[k2] = g2
            parent[k2] = (key, action, nxt)
            f2 = g2 + settings.weight * heuristic(nxt, goal)
            heapq.heappush(frontier, (f2, next(tie), g2, nxt))
    while frontier and frontier[0][3].key in closed:  # stale duplicates are not open stances
        heapq.heappop(frontier)
    if frontier:
        return answer(
            "budget_spent", f"{budget} nodes expanded without reaching the goal", expanded
        )
    return answer(
        "exhausted", "every stance in the region was searched; none is the goal", expanded
    )


def _rect(cells: Iterable[Column]) -> list[Column]:
    """Every column of the bounding rectangle of ``cells``."""
    cs = list(cells)
    i0, i1 = min(c[0] for c in cs), max(c[0] for c in cs)
    j0, j1 = min(c[1] for c in cs), max(c[1] for c in cs)
    return [(i, j) for i in range(i0, i1 + 1) for j in range(j0, j1 + 1)]


_MAX_INDEX_TRAVEL: Final[int] = 2 + max(
    abs(a.forward_cells) + abs(a.lateral_cells) for a in ACTIONS
)
"""Longest Manhattan travel of a foot's stored index cell in one action (the pre-check's edges):
the action's displacement plus up to 2 cells between the stored and the seated index
(``services.twin.locomotion.seat_index``)."""

_MAX_RISE: Final[int] = max(abs(a.rise_half) for a in ACTIONS)
"""Largest rise or drop of a foot in one action, half-voxels."""

_NEIGHBOURS: Final[tuple[Column, ...]] = ((1, 0), (-1, 0), (0, 1), (0, -1))


def _foot_heights(world: World, region: Region, col: Column) -> tuple[int, ...]:
    """Heights at which column ``col`` can be the index cell of a legal stripe: clear with
    headroom, and supported itself or beside a neighbour that is clear and supported there."""
    i, j = col
    out = []
    candidates = set(world.surfaces_half(i, j))
    for di, dj in _NEIGHBOURS:
        candidates.update(world.surfaces_half(i + di, j + dj))
    for h in sorted(candidates):
        if h > region.h_max or not world.is_clear(i, j, h, h + STANCE_HEADROOM_HALF_VOXELS):
            continue
        if world.is_supported(i, j, h) or any(
            world.stripe_legal(((i, j), (i + di, j + dj)), h) for di, dj in _NEIGHBOURS
        ):
            out.append(h)
    return tuple(out)


def reachable_reference(world: World, start: Stance, goal: Foot, region: Region) -> bool:
    """The plain pre-check (``services.twin.reachability.reachable``): can a single foot walk
    from either start foot to the goal stripe?

    Floods index cells (column, height) that could hold a legal stripe, joined when one
    action's travel and rise allow it and the columns between them leave the swing a clear
    band at some height the planted foot allows, ignoring heading, parity and the other foot.
    Every stance path moves each foot along such edges, so False proves the goal unreachable in
    the region. Best-first towards the goal, so a reachable goal is usually met early.
    """
    targets = {(c, goal.h) for c in goal.stripe()}
    offsets = [
        (di, dj)
        for di in range(-_MAX_INDEX_TRAVEL, _MAX_INDEX_TRAVEL + 1)
        for dj in range(-_MAX_INDEX_TRAVEL, _MAX_INDEX_TRAVEL + 1)
        if 0 < abs(di) + abs(dj) <= _MAX_INDEX_TRAVEL
    ]
    heights: dict[Column, tuple[int, ...]] = {}
    band: dict[tuple[int, int, int], bool] = {}

    def clear_band(i: int, j: int, floor: int) -> bool:
        key = (i, j, floor)
        if key not in band:
            band[key] = world.is_clear(i, j, floor, floor + SWING_CLEARANCE_HALF_VOXELS)
        return band[key]

    def swing_possible(a: Column, ha: int, b: Column, hb: int) -> bool:
        # The swing box holds the rectangle between the index cells; its floor is the highest
        # of the two soles and the planted one, which is within MAX_SPLIT of both ends.
        cols = _rect((a, b))
        top = max(ha, hb)
        for floor in range(top, max(top, min(ha, hb) + MAX_SPLIT_HALF_VOXELS) + 1):
            if all(clear_band(i, j, floor) for i, j in cols):
                return True
        return False

    def priority(node: tuple[Column, int]) -> int:
        (i, j), h = node
        return abs(i - goal.i) + abs(j - goal.j) + abs(h - goal.h)

    seen = {((f.i, f.j), f.h) for f in start.feet}
    frontier = [(priority(n), n) for n in seen]
    heapq.heapify(frontier)
    n_columns = (region.i_max - region.i_min + 1) * (region.j_max - region.j_min + 1)
    for _ in range(n_columns * (region.h_max + 1) + 1):  # each node is popped at most once
        if not frontier:
            return False
        _, node = heapq.heappop(frontier)
        if node in targets:
            return True
        (i, j), h = node
        for di, dj in offsets:
            col = (i + di, j + dj)
            if not (
                region.i_min <= col[0] <= region.i_max and region.j_min <= col[1] <= region.j_max
            ):
                continue
            if col not in heights:
                heights[col] = _foot_heights(world, region, col)
            for h2 in heights[col]:
                nxt = (col, h2)
                if abs(h2 - h) > _MAX_RISE or nxt in seen:
                    continue
                if swing_possible((i, j), h, col, h2):
                    seen.add(nxt)
                    heapq.heappush(frontier, (priority(nxt), nxt))
    return False
