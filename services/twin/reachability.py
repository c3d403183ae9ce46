"""The stance planner's cheap reachability pre-check (§4.4): a flood over foot positions.

A* proves a goal unreachable only by exhausting its region, which for an open site means the
whole budget. Most hopeless goals are hopeless for a single foot already: walled in by more
than any climb, or on a column no stripe can stand on. ``reachable`` floods the index cells a
foot could stand on, joined where one catalog action could carry a foot between them (travel,
rise, and a swing band clear at some height the planted foot allows), and ignores heading,
parity and the other foot. Every stance path moves each foot along such edges, so a goal the
flood misses is unreachable in the region: a proof, returned before any expansion.

The flood reads ``services.twin.stance_tables.LegalityGrid``'s tables: which (column, height)
can hold a stripe's index cell, and a summed-area table of columns blocked for the swing, so an
edge costs a few lookups; ``services.twin.stance_reference.reachable_reference`` is the plain
version it is tested against.
"""

from __future__ import annotations

import functools
import heapq
from typing import Final

from services.twin.locomotion import (
    ACTIONS,
    MAX_SPLIT_HALF_VOXELS,
    SWING_CLEARANCE_HALF_VOXELS,
)
from services.twin.stance_tables import LegalityGrid
from services.twin.world import Column, Foot, Region, Stance, World

_MAX_INDEX_TRAVEL: Final[int] = 2 + max(
    abs(a.forward_cells) + abs(a.lateral_cells) for a in ACTIONS
)
"""Longest Manhattan travel of a foot's stored index cell in one action (the pre-check's edges):
the action's displacement plus up to 2 cells between the stored and the seated index
(``services.twin.locomotion.seat_index``)."""

_MAX_RISE: Final[int] = max(abs(a.rise_half) for a in ACTIONS)
"""Largest rise or drop of a foot in one action, half-voxels."""

_OFFSETS: Final[tuple[Column, ...]] = tuple(
    (di, dj)
    for di in range(-_MAX_INDEX_TRAVEL, _MAX_INDEX_TRAVEL + 1)
    for dj in range(-_MAX_INDEX_TRAVEL, _MAX_INDEX_TRAVEL + 1)
    if 0 < abs(di) + abs(dj) <= _MAX_INDEX_TRAVEL
)
"""The flood's edges, (di, dj) of the index cell."""


@functools.lru_cache(maxsize=64)
def _edges(
    stride_i: int, stride_j: int, t_i: int, t_j: int
) -> tuple[tuple[int, int, int, int, int, int, int], ...]:
    """The flood's edges in a grid of these strides: (di, dj, flat offset of the column, and the
    four corner offsets of the swing rectangle in the summed-area table, ``LegalityGrid.
    blocked_sums``, whose row strides are t_i and t_j)."""
    return tuple(
        (di, dj, di * stride_i + dj * stride_j,
         (max(0, di) + 1) * t_i + (max(0, dj) + 1) * t_j, min(0, di) * t_i + (max(0, dj) + 1) * t_j,
         (max(0, di) + 1) * t_i + min(0, dj) * t_j, min(0, di) * t_i + min(0, dj) * t_j)
        for di, dj in _OFFSETS
    )  # fmt: skip


def reachable(world: World, start: Stance, goal: Foot, region: Region) -> bool:
    """Cheap pre-check: can a single foot walk from either start foot to the goal stripe?

    Floods index cells (column, height) that could hold a legal stripe, joined when one
    action's travel and rise allow it and the columns between them leave the swing a clear
    band at some height the planted foot allows, ignoring heading, parity and the other foot.
    Every stance path moves each foot along such edges, so False proves the goal unreachable in
    the region. ``start`` must stand in the region.
    """
    return reachable_in(LegalityGrid(world, region), start, goal)


def reachable_in(grid: LegalityGrid, start: Stance, goal: Foot) -> bool:
    """``reachable`` over a search's grid (its region and world), sharing its tables.

    The answer is whether a target is connected to a start node, so the order of the flood
    does not change it; it goes best-first towards the goal, so a reachable goal is usually met
    after a few nodes.
    """
    region = grid.region
    i_min, i_max, j_min, j_max = region.i_min, region.i_max, region.j_min, region.j_max
    index_ok = grid.index_ok()
    sums = grid.blocked_sums(SWING_CLEARANCE_HALF_VOXELS)
    _, n_j, n_h = grid.shape()
    t_i, t_j = (n_j + 1) * n_h, n_h
    top_h = region.h_max + 1
    edges = _edges(grid.stride_i, grid.stride_j, t_i, t_j)
    heights: dict[int, list[int]] = {}
    """Per column (its flat index at h = 0): the heights its cell can be a stripe's index at."""
    targets = {grid.flat(i, j, goal.h) for i, j in goal.stripe()}
    seen = {grid.flat(f.i, f.j, f.h) for f in start.feet}
    if seen & targets:
        return True
    frontier = [
        (abs(f.i - goal.i) + abs(f.j - goal.j) + abs(f.h - goal.h), f.i, f.j, f.h)
        for f in start.feet
    ]
    heapq.heapify(frontier)
    while frontier:
        _, i, j, h = heapq.heappop(frontier)
        here = grid.flat(i, j, 0)
        corner = (i - grid.i0) * t_i + (j - grid.j0) * t_j - grid.h0
        for di, dj, d_flat, c11, c01, c10, c00 in edges:
            i2, j2 = i + di, j + dj
            if i2 < i_min or i2 > i_max or j2 < j_min or j2 > j_max:
                continue
            col = here + d_flat
            hs = heights.get(col)
            if hs is None:
                hs = heights[col] = []
                k = index_ok.find(1, col, col + top_h)
                while k >= 0:
                    hs.append(k - col)
                    k = index_ok.find(1, k + 1, col + top_h)
            for h2 in hs:
                node = col + h2
                if h2 - h > _MAX_RISE or h - h2 > _MAX_RISE or node in seen:
                    continue
                # The swing box holds the rectangle between the index cells; its floor is the
                # highest of the two soles and the planted one, within MAX_SPLIT of both ends.
                top, low = (h, h2) if h > h2 else (h2, h)
                for floor in range(top, max(top, low + MAX_SPLIT_HALF_VOXELS) + 1):
                    at = corner + floor
                    if sums[at + c11] - sums[at + c01] - sums[at + c10] + sums[at + c00] == 0:
                        break
                else:
                    continue
                if node in targets:
                    return True
                seen.add(node)
                priority = abs(i2 - goal.i) + abs(j2 - goal.j) + abs(h2 - goal.h)
                heapq.heappush(frontier, (priority, i2, j2, h2))
    return False
