"""Stance A* (§4.4): flat walks, the twelve-course staircase of Fig. 4.4 in one search, proofs of
unreachability, clean answers at the region and budget limits, and carrying a block."""

from __future__ import annotations

import pytest

from services.twin.locomotion import BY_NAME, SWITCH_LEG
from services.twin.reachability import reachable
from services.twin.stance import (
    ASTAR_NODE_BUDGET,
    ASTAR_NODE_BUDGET_CARRYING,
    REGION_MARGIN_CELLS,
    CarriedBlock,
    Goal,
    PlanResult,
    PlanSettings,
    at_goal,
    legal_stance,
    node_budget,
    plan,
    search_region,
    successor,
)
from services.twin.world import Foot, Region, Stance, World

START = Stance((Foot(-1, 1, 0, 0), Foot(0, 1, 0, 0)), 0, 0)
"""Resting stance on the floor facing +x, feet side by side over columns j = 1, 2."""


def staircase(courses: int, tread_cells: int, riser_half: int, x0: int = 4) -> World:
    """Solid steps rising along +x from column x0, four cells wide (j = 0..3)."""
    heights = {
        (x, j): n * riser_half
        for n in range(1, courses + 1)
        for x in range(x0 + tread_cells * (n - 1), x0 + tread_cells * n)
        for j in range(4)
    }
    return World.from_heights(heights)


def assert_executable(world: World, start: Stance, result: PlanResult, goal: Goal) -> None:
    """Replaying the path move by move through the legality check reproduces every stance."""
    assert result.status == "found"
    stance = start
    for step in result.path:
        nxt = successor(world, stance, step.action)
        assert nxt == step.stance, step.action.name
        assert legal_stance(world, nxt)
        stance = nxt
    assert at_goal(stance, goal)
    assert result.cost == pytest.approx(sum(s.action.cost for s in result.path))


def test_flat_walk_is_a_row_of_strides() -> None:
    world = World(frozenset())
    goal = Goal(Foot(10, 1, 0, 0))
    result = plan(world, START, goal)
    assert_executable(world, START, result, goal)
    assert {s.action.name for s in result.path} == {"goForward"}
    assert result.cost == 10.0 and result.expanded < 50


def test_goal_facing_and_parity_are_honoured() -> None:
    world = World(frozenset())
    goal = Goal(Foot(1, 8, 0, 1), heading=1, moving=1)
    result = plan(world, START, goal)
    assert_executable(world, START, result, goal)
    assert result.path[-1].stance.heading == 1 and result.path[-1].stance.moving == 1
    assert any(s.action.family == "turn" for s in result.path)


@pytest.mark.parametrize(
    ("courses", "tread", "riser"),
    [(12, 2, 2), (12, 1, 1), (6, 1, 2), (8, 3, 1)],
    ids=["12-voxel-courses", "12-half-courses", "6-steep", "8-half-deep"],
)
def test_staircase_climb_in_one_search(courses: int, tread: int, riser: int) -> None:
    """Fig. 4.4: from the floor to the top cell of the stair in one search, no replanning."""
    world = staircase(courses, tread, riser)
    goal = Goal(Foot(4 + tread * courses - 1, 1, courses * riser, 0))
    result = plan(world, START, goal)
    assert_executable(world, START, result, goal)
    assert result.path[-1].stance.feet[0].h == courses * riser or (
        result.path[-1].stance.feet[1].h == courses * riser
    )
    assert any(s.action.family == "climbUp" for s in result.path)
    assert result.expanded < ASTAR_NODE_BUDGET // 100


def test_staircase_descent() -> None:
    world = staircase(6, 2, 2)
    top = Stance((Foot(14, 2, 12, 2), Foot(15, 2, 12, 2)), 2, 1)  # facing -x on the top tread
    assert legal_stance(world, top)
    goal = Goal(Foot(0, 1, 0, 0))
    result = plan(world, top, goal)
    assert_executable(world, top, result, goal)
    assert any(s.action.family == "climbDown" for s in result.path)


def walled_in(height_cells: int) -> World:
    """A ring wall around columns 9..13 x -2..3, one cell thick."""
    return World.from_cells(
        (i, j, k)
        for i in range(8, 15)
        for j in range(-3, 5)
        for k in range(height_cells)
        if not (9 <= i <= 13 and -2 <= j <= 3)
    )


def tunnel_wall() -> World:
    """A wall three voxels high across x = 6 (j = -3..6) with a two-cell tunnel two voxels high
    at j = 1, 2: tall enough for the robot's headroom, too low for a carried block."""
    return World.from_cells(
        (6, j, k) for j in range(-3, 7) for k in range(3) if not (j in (1, 2) and k < 2)
    )


@pytest.mark.parametrize(
    "world",
    [staircase(6, 2, 2), staircase(6, 1, 1), staircase(4, 1, 2), walled_in(1), tunnel_wall()],
    ids=["stair", "half-stair", "steep-stair", "low-ring", "tunnel"],
)
def test_precheck_never_rejects_a_plannable_goal(world: World) -> None:
    """Soundness of the flood: wherever A* finds a path, the pre-check lets it through."""
    found = 0
    for i in range(1, 17, 3):
        for j, yaw in ((0, 0), (1, 0), (2, 1)):
            foot = Foot(i, j, world.top_height_half(i, j), yaw)
            if not world.stripe_legal(foot.stripe(), foot.h):
                continue
            settings = PlanSettings(precheck=False, node_budget=500)
            if plan(world, START, Goal(foot), settings=settings).status == "found":
                found += 1
                region = search_region(world, (*START.feet, foot), REGION_MARGIN_CELLS)
                assert reachable(world, START, foot, region), foot
    assert found >= 4


def test_walled_in_goal_is_proven_unreachable_by_the_precheck() -> None:
    result = plan(walled_in(3), START, Goal(Foot(11, 0, 0, 0)))
    assert result.status == "unreachable" and "pre-check" in result.reason
    assert result.expanded == 0 and result.elapsed_s < 1.0
    assert result.path == ()


def test_a_wall_the_robot_can_climb_is_not_rejected() -> None:
    """One voxel high: climb onto the ring, cross it, climb down inside."""
    world = walled_in(1)
    goal = Goal(Foot(11, 0, 0, 0))
    result = plan(world, START, goal)
    assert_executable(world, START, result, goal)


def test_a_closed_pit_is_searched_to_exhaustion() -> None:
    """Without the pre-check the search itself proves it: every stance in the pit, no goal."""
    start = Stance((Foot(10, 0, 0, 0), Foot(11, 0, 0, 0)), 0, 0)
    result = plan(
        walled_in(3), start, Goal(Foot(2, 0, 0, 0)), settings=PlanSettings(precheck=False)
    )
    assert result.status == "exhausted"
    assert 0 < result.expanded < ASTAR_NODE_BUDGET


def test_goal_outside_the_region_is_answered() -> None:
    region = Region(-5, 5, -5, 5, 4)
    result = plan(
        World(frozenset()), START, Goal(Foot(20, 1, 0, 0)), settings=PlanSettings(region=region)
    )
    assert result.status == "unreachable" and "outside" in result.reason


def test_budget_spent_is_not_a_proof() -> None:
    """With the pre-check off and a small budget, the walled-in goal ends in budget_spent, not
    in a proof; the full budget on the same search would be needed to say more."""
    settings = PlanSettings(node_budget=200, precheck=False)
    result = plan(walled_in(3), START, Goal(Foot(11, 0, 0, 0)), settings=settings)
    assert result.status == "budget_spent" and result.expanded == 200 and result.path == ()


def test_illegal_goal_and_start_are_answers() -> None:
    world = walled_in(3)
    in_wall = plan(world, START, Goal(Foot(8, 0, 0, 0)))
    assert in_wall.status == "unreachable" and "goal" in in_wall.reason
    floating = Stance((Foot(-1, 1, 3, 0), Foot(0, 1, 3, 0)), 0, 0)
    assert plan(world, floating, Goal(Foot(2, 1, 0, 0))).status == "unreachable"


def test_start_at_goal_is_an_empty_path() -> None:
    result = plan(World(frozenset()), START, Goal(Foot(0, 1, 0, 0)))
    assert result.status == "found" and result.path == () and result.cost == 0.0


def test_parity_alone_costs_one_move() -> None:
    """Standing on the goal with the wrong gripper leading: a switchLeg, or a stride with the
    other foot, each one move."""
    result = plan(World(frozenset()), START, Goal(Foot(0, 1, 0, 0), moving=1))
    assert result.status == "found" and result.cost == 1.0 and len(result.path) == 1
    assert result.path[0].action in (SWITCH_LEG, BY_NAME["goForward"])


def test_carrying_raises_the_budget() -> None:
    assert node_budget(None, PlanSettings()) == ASTAR_NODE_BUDGET == 30_000
    assert node_budget(CarriedBlock(), PlanSettings()) == ASTAR_NODE_BUDGET_CARRYING == 50_000
    assert node_budget(CarriedBlock(), PlanSettings(node_budget=7)) == 7


def test_a_carried_block_is_not_swept_through_the_tunnel() -> None:
    world = tunnel_wall()
    goal = Goal(Foot(10, 1, 0, 0))
    bare = plan(world, START, goal)
    assert_executable(world, START, bare, goal)
    assert bare.cost == 10.0  # straight through the tunnel
    carried = CarriedBlock()
    loaded = plan(world, START, goal, carried=carried)
    assert loaded.status == "found" and loaded.cost > bare.cost
    stance = START
    for step in loaded.path:
        nxt = successor(world, stance, step.action, carried)
        assert nxt == step.stance
        stance = nxt
    # the block never passes the wall's line inside the tunnel's columns
    assert all(not any(f.i == 6 and f.j in (1, 2) for f in s.stance.feet) for s in loaded.path)
    # the bare path, replayed with the block, collides somewhere
    stance, collided = START, False
    for step in bare.path:
        nxt = successor(world, stance, step.action, carried)
        if nxt is None:
            collided = True
            break
        stance = nxt
    assert collided
