"""The stance planner's cheap reachability pre-check (§4.4): a flood over foot positions.

A* proves a goal unreachable only by exhausting its region, which for an open site means the
whole budget. Most hopeless goals are hopeless for a single foot already: walled in by more
than any climb, or on a column no stripe can stand on. ``reachable`` floods the index cells a
foot could stand on, joined where one catalog action could carry a foot between them (travel,
rise, and a swing band clear at some height the planted foot allows), and ignores heading,
parity and the other foot. Every stance path moves each foot along such edges, so a goal the
flood misses is unreachable in the region: a proof, returned before any expansion.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable
from typing import Final

from services.twin.locomotion import (
    ACTIONS,
    MAX_SPLIT_HALF_VOXELS,
    SWING_CLEARANCE_HALF_VOXELS,
)
from services.twin.world import STANCE_HEADROOM_HALF_VOXELS, Column, Foot, Region, Stance, World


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


def reachable(world: World, start: Stance, goal: Foot, region: Region) -> bool:
    """Cheap pre-check: can a single foot walk from either start foot to the goal stripe?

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
