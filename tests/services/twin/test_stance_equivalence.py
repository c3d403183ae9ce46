"""The stance planner's fast path equals its plain reference (§4.4).

``stance.plan`` expands stances through ``stance_tables``' relative-move tables and per-search
legality grid, and its pre-check floods over the same grid; ``stance_reference`` keeps the plain
search over ``Stance`` objects and ``successor``, and the plain flood. On random worlds of
blocks, overhangs and half blocks, random start stances (legal or not, some spelt with yaws and
headings outside 0..3) and random goals, carrying and not, with and without the pre-check, with
small node budgets and explicit regions, both must give the same answer: status, reason, path
(actions and stances, spelt alike), cost and expansions. Beneath them, every byte of the grid's
tables is the ``World`` query it replaces.
"""

from __future__ import annotations

import random

import numpy as np
import pytest

from services.twin.locomotion import MAX_SPLIT_HALF_VOXELS
from services.twin.reachability import reachable
from services.twin.stance import (
    CarriedBlock,
    Goal,
    PlanSettings,
    legal_stance,
    plan,
    search_region,
)
from services.twin.stance_kernel import _box_clear, _foot_ok
from services.twin.stance_reference import _foot_heights, plan_reference, reachable_reference
from services.twin.stance_tables import LegalityGrid
from services.twin.world import LEFT, Foot, Region, Stance, World

N_SEARCHES = 300
"""Random searches compared, fast path against reference."""

SITE_CELLS = 7
"""Random worlds stand on columns 0 .. SITE_CELLS - 1 in i and j."""


def random_world(rng: random.Random) -> World:
    """Stacks of voxels with gaps and overhangs, a few half blocks on top or floating, and in
    half the worlds a few blocked slabs (a robot's body, a skin panel: obstruct, carry nothing),
    some inside the solid ones."""
    cells: set[tuple[int, int, int]] = set()
    for _ in range(rng.randint(0, 14)):
        i0, j0 = rng.randrange(SITE_CELLS - 1), rng.randrange(SITE_CELLS - 1)
        k0 = rng.choice((0, 0, 0, 1, 2))
        di, dj, dk = rng.randint(1, 3), rng.randint(1, 2), rng.randint(1, 3)
        cells |= {
            (i, j, k)
            for i in range(i0, i0 + di)
            for j in range(j0, j0 + dj)
            for k in range(k0, k0 + dk)
        }
    halves = {
        (rng.randrange(SITE_CELLS), rng.randrange(SITE_CELLS), rng.randrange(6))
        for _ in range(rng.randint(0, 4))
    }
    solid = World.from_cells(cells, halves)
    if rng.random() < 0.5:
        return solid
    blocked = {
        (rng.randrange(-1, SITE_CELLS + 1), rng.randrange(-1, SITE_CELLS + 1), rng.randrange(8))
        for _ in range(rng.randint(1, 12))
    }
    return World(solid.slabs, frozenset(blocked))


def random_foot(rng: random.Random, world: World, near: Foot | None = None) -> Foot:
    """A foot on some surface of the site (or within two cells of ``near``), any yaw."""
    if near is None:
        i, j = rng.randrange(-1, SITE_CELLS + 1), rng.randrange(-1, SITE_CELLS + 1)
    else:
        i, j = near.i + rng.randint(-2, 2), near.j + rng.randint(-2, 2)
    h = rng.choice(world.surfaces_half(i, j) or (0,))  # a blocked ground has none
    if near is not None and rng.random() < 0.7:
        h = near.h + rng.randint(-MAX_SPLIT_HALF_VOXELS, MAX_SPLIT_HALF_VOXELS)
    return Foot(i, j, max(h, 0), rng.randrange(4))


def random_start(rng: random.Random, world: World) -> Stance:
    """Mostly legal stances: the feet side by side or apart, any heading and parity; one in
    ten spelt with a yaw or heading outside 0..3."""
    for _ in range(50):
        a = random_foot(rng, world)
        heading = rng.randrange(4)
        if rng.random() < 0.5:  # resting: the second foot beside the first, across the heading
            lx, ly = LEFT[heading]
            b = Foot(a.i + 2 * lx, a.j + 2 * ly, a.h, heading)
            a = Foot(a.i, a.j, a.h, heading)
        else:
            b = random_foot(rng, world, near=a)
        stance = Stance((a, b), heading, rng.randrange(2))
        if legal_stance(world, stance) or rng.random() < 0.05:
            break
    if rng.random() < 0.1:
        a, b = stance.feet
        stance = Stance((Foot(a.i, a.j, a.h, a.yaw + 4), b), stance.heading + 4, stance.moving)
    return stance


Case = tuple[World, Stance, Goal, CarriedBlock | None, PlanSettings]
"""One search's inputs: world, start, goal, carried block, settings."""


def random_case(rng: random.Random) -> Case:
    """A random world, start and goal, carrying or not, with small budgets; one in five in an
    explicit region with a random height limit."""
    world = random_world(rng)
    start = random_start(rng, world)
    for _ in range(20):  # mostly a standable goal
        foot = random_foot(rng, world, near=start.feet[0] if rng.random() < 0.3 else None)
        if world.stripe_legal(foot.stripe(), foot.h) or rng.random() < 0.05:
            break
    goal = Goal(
        foot,
        heading=rng.choice((None, None, 0, 1, 2, 3)),
        moving=rng.choice((None, None, 0, 1)),
    )
    carried = rng.choice(
        (None, None, CarriedBlock(), CarriedBlock(rng.randint(0, 4), rng.randint(0, 6)))
    )
    region: Region | None = None
    if rng.random() < 0.2:
        auto = search_region(world, (*start.feet, goal.foot), 1)
        region = Region(auto.i_min, auto.i_max, auto.j_min, auto.j_max, rng.randint(0, 8))
    settings = PlanSettings(
        node_budget=rng.choice((150, 400, 1000)),
        margin_cells=rng.choice((1, 2, 3)),
        region=region,
        precheck=rng.random() < 0.7,
    )
    return world, start, goal, carried, settings


@pytest.mark.parametrize("seed", range(3))
def test_fast_plan_equals_the_reference_on_random_searches(seed: int) -> None:
    rng = random.Random(seed)
    statuses: set[str] = set()
    for n in range(N_SEARCHES // 3):
        world, start, goal, carried, settings = random_case(rng)
        fast = plan(world, start, goal, carried, settings)
        ref = plan_reference(world, start, goal, carried, settings)
        case = f"seed {seed} case {n}: {start} -> {goal}, {carried}, {settings}"
        assert (fast.status, fast.reason) == (ref.status, ref.reason), case
        assert fast.expanded == ref.expanded, case
        assert fast.path == ref.path, case
        assert fast.cost == ref.cost, case
        statuses.add(fast.status)
    assert {"found", "unreachable", "budget_spent", "exhausted"} <= statuses  # every branch


def test_fast_precheck_equals_the_reference_flood() -> None:
    rng = random.Random(7)
    answers: set[bool] = set()
    for _ in range(300):
        world = random_world(rng)
        start = random_start(rng, world)
        goal = random_foot(rng, world)
        region = search_region(world, (*start.feet, goal), rng.choice((1, 3)))
        if not legal_stance(world, start, region) or not region.contains(goal.stripe(), goal.h):
            continue
        fast = reachable(world, start, goal, region)
        assert fast == reachable_reference(world, start, goal, region), (start, goal)
        answers.add(fast)
    assert answers == {True, False}


def test_grid_tables_answer_as_the_world_does() -> None:
    """Each byte of ``LegalityGrid``'s tables is the ``World`` query it stands for."""
    rng = random.Random(11)
    for _ in range(20):
        world = random_world(rng)
        region = search_region(world, (Foot(0, 0, 0, 0),), rng.randint(0, 3))
        lift = rng.choice((None, rng.randint(-1, 5)))
        grid = LegalityGrid(world, region, lift, rng.randint(0, 3))
        index_ok = grid.index_ok()
        n_i, n_j, n_half = rng.randint(1, 4), rng.randint(1, 4), rng.randint(0, 5)
        box = grid.box_clear(n_i, n_j, n_half)
        for _ in range(300):
            i = rng.randint(region.i_min - 2, region.i_max + 2)
            j = rng.randint(region.j_min - 2, region.j_max + 2)
            h = rng.randint(-1, region.h_max + 2)
            yaw = rng.randrange(4)
            foot = Foot(i, j, h, yaw)
            legal = region.contains(foot.stripe(), h) and world.stripe_legal(foot.stripe(), h)
            assert bool(grid.foot_ok(yaw)[grid.flat(i, j, h)]) == legal, foot
            if region.contains([(i, j), (i + n_i - 1, j + n_j - 1)], max(h, 0)):
                clear = world.box_clear(i, i + n_i - 1, j, j + n_j - 1, h, h + n_half)
                assert bool(box[grid.flat(i, j, h)]) == clear, (i, j, h, n_i, n_j, n_half)
                heights = _foot_heights(world, region, (i, j))
                assert bool(index_ok[grid.flat(i, j, h)]) == (h in heights), (i, j, h)


def test_kernel_legality_reads_the_grid_tables() -> None:
    """The compiled search's legality (``stance_kernel``, read from the grid's column sums)
    answers as ``LegalityGrid``'s byte tables do at every flat index of random grids."""
    rng = random.Random(13)
    left = np.array([LEFT[y] for y in range(4)], np.int64)
    for _ in range(8):
        world = random_world(rng)
        region = search_region(world, (Foot(0, 0, 0, 0),), rng.randint(0, 3))
        grid = LegalityGrid(world, region, rng.choice((None, rng.randint(-1, 5))), 2)
        r = grid.region
        bounds = np.array([r.i_min, r.i_max, r.j_min, r.j_max, r.h_max], np.int64)
        cum = np.ascontiguousarray(grid.column_sums)
        solid = np.ascontiguousarray(grid.solid_slabs)
        s_i, s_j, h0, size = grid.stride_i, grid.stride_j, grid.h0, grid.size
        n_i, n_j, n_half = rng.randint(1, 4), rng.randint(1, 4), rng.randint(0, 4)
        box = grid.box_clear(n_i, n_j, n_half)
        feet = [grid.foot_ok(yaw) for yaw in range(4)]
        for p in range(size):
            for yaw in range(4):
                got = _foot_ok(
                    cum, solid, p, yaw, left, s_i, s_j, h0, grid.i0, grid.j0, size, bounds
                )
                assert got == bool(feet[yaw][p]), (p, yaw)
            assert _box_clear(cum, p, n_i, n_j, n_half, s_i, s_j, h0, size) == bool(box[p]), p
