"""The building-sequence executor (§4.6, §5.1.2): the stagger pass, a 4³ solid cube by one and by
two robots, an infeasible block reported while the rest is built, and real mode (step-on)."""

from __future__ import annotations

import random
from functools import cache

import pytest

from proto.messages import BlockPlacement
from services.twin.build import (
    PICKUP_S,
    PLACE_S,
    BuildResult,
    BuildSettings,
    build_structure,
    plan_cycle,
    same_place,
)
from services.twin.stagger import (
    auto_order,
    cells_of,
    expand_chains,
    overhang_floor,
    providers,
    solid_cube_blocks,
    stagger_order,
)
from services.twin.stance import legal_stance
from services.twin.world import World

# -- the stagger pass ------------------------------------------------------------------------


def staggered_wall() -> list[BlockPlacement]:
    """A wall along x: a course of 2x2s on the ground, staggered 2x2x2-o1 blocks standing on it
    whose top course overhangs by one cell, and a 2x2 course closing the top."""
    blocks = [BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(i, 0, 0)) for i in (0, 2, 4)]
    blocks += [
        BlockPlacement(block="2x2x2-o1", yaw_quarter_turns=0, anchor=(0, 0, 1)),
        BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(2, 0, 1)),
        BlockPlacement(block="2x2x2-o1", yaw_quarter_turns=0, anchor=(4, 0, 1)),
    ]
    return blocks


def test_a_staggered_block_overhangs_onto_its_provider() -> None:
    wall = staggered_wall()
    assert overhang_floor(wall[3]) == [(2, 0, 1), (2, 1, 1)]
    assert providers(wall)[3] == {4}  # the 2x2 at (2, 0, 1) holds the floor under the overhang
    assert providers(wall)[4] == set() and providers(wall)[0] == set()


def test_a_valid_order_is_left_unchanged() -> None:
    wall = staggered_wall()
    valid = [0, 1, 2, 4, 3, 5]
    blocks = [wall[i] for i in valid]
    assert stagger_order(blocks) == list(range(len(blocks)))


@pytest.mark.parametrize("seed", range(20))
def test_no_block_is_placed_before_its_provider(seed: int) -> None:
    wall = staggered_wall()
    random.Random(seed).shuffle(wall)
    order = stagger_order(wall)
    assert sorted(order) == list(range(len(wall)))
    position = {idx: n for n, idx in enumerate(order)}
    for idx, deps in enumerate(providers(wall)):
        assert all(position[p] < position[idx] for p in deps)
    # Stable: a block with no providers keeps its place relative to the others like it.
    free = [i for i in order if not providers(wall)[i]]
    assert free == sorted(free)


def test_cube_order_is_by_height_then_across_the_layer() -> None:
    cube = solid_cube_blocks(4)
    assert len(cube) == 16 and {b.block for b in cube} == {"2x2"}
    heights = [min(c[2] for c in cells_of(b)) for b in cube]
    assert heights == sorted(heights)
    assert auto_order(cube) == list(range(16))
    assert len({c for b in cube for c in cells_of(b)}) == 64
    with pytest.raises(ValueError):
        solid_cube_blocks(3)


# -- the executor ----------------------------------------------------------------------------


@cache
def cube(robots: int = 1, real: bool = False) -> BuildResult:
    return build_structure(solid_cube_blocks(4), robots, BuildSettings(real_mode=real))


def replay_is_legal(result: BuildResult) -> None:
    """The clock runs forward without overlaps, and every stance of the timeline is legal in
    the world as built at that moment."""
    slabs: set[tuple[int, int, int]] = set()
    world = World(frozenset())
    clock = 0.0
    for e in result.events:
        assert e.time_s == pytest.approx(clock) and e.duration_s > 0
        clock = e.time_s + e.duration_s
        if e.cells:
            assert all(world.is_free(c) for c in e.cells)
            slabs |= {(i, j, 2 * k + d) for i, j, k in e.cells for d in (0, 1)}
            world = World(frozenset(slabs))
        assert legal_stance(world, e.stance), (e.kind, e.action, e.stance)
    assert clock == pytest.approx(result.sim_time_s)


def test_a_4_cube_is_built_by_one_robot() -> None:
    blocks = solid_cube_blocks(4)
    result = cube()
    assert result.failed == () and result.placements_done == 16
    placed = {p.block: p.cells for p in result.placements if p.block is not None}
    assert placed == {i: tuple(sorted(cells_of(b))) for i, b in enumerate(blocks)}
    replay_is_legal(result)
    assert result.total_moves == sum(p.moves for p in result.placements)
    assert result.total_moves == sum(1 for e in result.events)  # a move per event
    assert result.sim_time_s == pytest.approx(9.0 * result.total_moves)
    assert result.moves_per_placement == pytest.approx(result.total_moves / 16)
    kinds = [e.kind for e in result.events]
    assert kinds.count("pickup") == kinds.count("place") + kinds.count("support")
    assert PICKUP_S == PLACE_S == 9.0
    # Every pickup happens on the stock pad, facing the structure (the pad only rises).
    start = result.start_stances[0]
    pad = {c for f in start.feet for c in f.stripe()}
    for e in result.events:
        if e.kind == "pickup":
            assert e.stance.heading == start.heading
            assert {c for f in e.stance.feet for c in f.stripe()} == pad
    assert same_place(result.start_stances[0], start)


def test_two_robots_take_turns() -> None:
    result = cube(robots=2)
    assert result.failed == () and result.placements_done == 16
    assert {e.robot for e in result.events} == {0, 1}
    assert [p.robot for p in result.placements if p.block is not None] == [i % 2 for i in range(16)]
    replay_is_legal(result)  # one clock: events never overlap in time
    starts = result.start_stances
    assert starts[0].heading != starts[1].heading  # pads on opposite faces


def test_an_infeasible_block_is_reported_and_the_rest_built() -> None:
    """A block floating three voxels up (nothing under it) and one whose cells an earlier block
    already fills: both reported with a reason, the blocks around them still built."""
    blocks = [
        BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(0, 0, 0)),
        BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(4, 0, 3)),
        BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(0, 0, 0)),
        BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(2, 0, 0)),
    ]
    result = build_structure(blocks, settings=BuildSettings(climb_column=False))
    assert [f.block for f in result.failed] == [1, 2]
    assert "occupied" in result.failed[1].reason and result.failed[0].reason
    assert [p.block for p in result.placements] == [0, 3] and result.placements_done == 2
    replay_is_legal(result)


def test_real_mode_steps_on_and_builds_the_same_cube() -> None:
    """§5.1.2: the same structure, the step-on premium paid in walking (moves and time) only."""
    ideal, real = cube(), cube(real=True)
    assert real.failed == () and real.placements_done == 16
    assert {p.cells for p in real.placements} == {p.cells for p in ideal.placements}
    assert any(e.kind == "step_on" for e in real.events)
    assert any(p.stepped_on for p in real.placements)
    replay_is_legal(real)
    assert real.total_moves >= ideal.total_moves
    assert real.sim_time_s >= ideal.sim_time_s


# -- two-course blocks -----------------------------------------------------------------------


def test_a_box_of_two_course_blocks_is_built() -> None:
    """A 4x4x2 box of four 2x2x2 blocks: every block placed where it was planned."""
    blocks = [
        BlockPlacement(block="2x2x2", yaw_quarter_turns=0, anchor=(i, j, 0))
        for i in (2, 0)
        for j in (0, 2)
    ]
    result = build_structure(blocks)
    assert result.failed == () and result.placements_done == 4
    placed = {p.block: p.cells for p in result.placements if p.block is not None}
    assert placed == {i: tuple(sorted(cells_of(b))) for i, b in enumerate(blocks)}
    replay_is_legal(result)


def test_a_staggered_pair_in_planner_order_is_built() -> None:
    """Two 2x4x2-o2-y laid end to end (a 2x8x2-o2-y-chain's members, the planner's block): the
    first one's overhang rests on the second one's lower course, so the stagger pass builds
    the second first, and both are placed."""
    blocks = [
        BlockPlacement(block="2x4x2-o2-y", yaw_quarter_turns=0, anchor=(0, 0, 0)),
        BlockPlacement(block="2x4x2-o2-y", yaw_quarter_turns=0, anchor=(0, 4, 0)),
    ]
    assert providers(blocks) == [{1}, set()]
    result = build_structure(blocks)
    assert result.order == (1, 0)
    assert result.failed == () and result.placements_done == 2
    placed = {p.block: p.cells for p in result.placements if p.block is not None}
    assert placed == {i: tuple(sorted(cells_of(b))) for i, b in enumerate(blocks)}
    replay_is_legal(result)


def test_the_planners_staggered_wall_is_built() -> None:
    """The search planner's order for an 8x2x2 wall (a 2x4, a 2x4x2-o2-y across it and two 2x2
    closing the top course): every block placed, in the given order."""
    blocks = [
        BlockPlacement(block="2x4", yaw_quarter_turns=1, anchor=(0, 0, 0)),
        BlockPlacement(block="2x4x2-o2-y", yaw_quarter_turns=1, anchor=(2, 0, 0)),
        BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(0, 0, 1)),
        BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(6, 0, 1)),
    ]
    result = build_structure(blocks)
    assert result.failed == () and result.placements_done == 4
    assert len({c for b in blocks for c in cells_of(b)}) == 32
    replay_is_legal(result)


@pytest.mark.parametrize("yaw", [0, 1, 2, 3])
@pytest.mark.parametrize("name", ["2x8x2-o2-y-chain", "2x12x2-o2-y-chain"])
def test_a_chain_is_placed_as_its_members(name: str, yaw: int) -> None:
    """A Table D.2 chain expands into Table D.1's 2x4x2-o2-y members that tile exactly its
    cells, each overhang resting on the member before it in the stagger order."""
    chain = BlockPlacement(block=name, yaw_quarter_turns=yaw, anchor=(3, 5, 2))
    units, source = expand_chains([BlockPlacement(block="2x2", yaw_quarter_turns=0,
                                                  anchor=(0, 0, 0)), chain])  # fmt: skip
    members = units[1:]
    assert source == [0] + [1] * len(members)
    assert len(members) == int(name.split("x")[1]) // 4
    assert {m.block for m in members} == {"2x4x2-o2-y"}
    cells = [c for m in members for c in cells_of(m)]
    assert len(cells) == len(set(cells)) and set(cells) == set(cells_of(chain))
    deps = providers(members)
    order = stagger_order(members)
    for pos, idx in enumerate(order):  # every member's provider is one placed before it
        assert deps[idx] <= set(order[:pos])
    assert sum(bool(d) for d in deps) == len(members) - 1  # all but the first rest on another


def test_the_planners_two_course_box_is_built() -> None:
    """The search planner's order for a 6x4x4 box: two courses of a 2x4 and two 2x4x2-o2-y
    across, a 2x4 closing each top course. The pad is raised to each block's top course, so
    after a two-course block the structure stands a voxel above it, not two (where the next
    climb plate had nowhere to be placed from)."""
    spec = [
        ("2x4", 0, (0, 0, 0)), ("2x4x2-o2-y", 1, (0, 0, 0)), ("2x4x2-o2-y", 1, (0, 2, 0)),
        ("2x4", 0, (4, 0, 1)), ("2x4", 0, (0, 0, 2)), ("2x4x2-o2-y", 1, (0, 0, 2)),
        ("2x4x2-o2-y", 1, (0, 2, 2)), ("2x4", 0, (4, 0, 3)),
    ]  # fmt: skip
    blocks = [BlockPlacement(block=n, yaw_quarter_turns=y, anchor=a) for n, y, a in spec]
    result = build_structure(blocks)
    assert result.failed == () and result.placements_done == result.placements_planned == 8
    assert len({c for b in blocks for c in cells_of(b)}) == 6 * 4 * 4
    replay_is_legal(result)


def test_a_chain_on_a_wall_is_built_member_by_member() -> None:
    """A 2x2 under the overhang of a 2x8x2-o2-y-chain's upper course, then the chain, whose two
    members are placed one after the other (the one resting on the 2x2 first)."""
    blocks = [
        BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(0, 0, 0)),
        BlockPlacement(block="2x8x2-o2-y-chain", yaw_quarter_turns=1, anchor=(0, 0, 0)),
    ]
    result = build_structure(blocks)
    assert result.placements_planned == 3
    assert result.failed == (), result.failed
    assert [p.block for p in result.placements if p.block is not None] == [0, 1, 1]
    replay_is_legal(result)


def test_a_chained_bridge_over_a_gap_is_built() -> None:
    """The simple bench's seat over a shorter pair of legs: a 2x12x2-o2-y chain spanning the
    gap. Its middle member is in reach only from the top course of the one before it, two
    voxels above its bottom: the gripper holds its top course a voxel below the stance."""
    blocks = [
        BlockPlacement(block="2x4", yaw_quarter_turns=0, anchor=(0, 0, 0)),
        BlockPlacement(block="2x4", yaw_quarter_turns=0, anchor=(14, 0, 0)),
        BlockPlacement(block="2x4", yaw_quarter_turns=1, anchor=(0, 0, 1)),
        BlockPlacement(block="2x4", yaw_quarter_turns=1, anchor=(0, 2, 1)),
        BlockPlacement(block="2x12x2-o2-y-chain", yaw_quarter_turns=1, anchor=(2, 0, 1)),
    ]
    result = build_structure(blocks)
    assert result.failed == (), result.failed
    assert result.placements_done == result.placements_planned == 7
    replay_is_legal(result)


def test_a_planned_cycle_is_the_executors_cycle() -> None:
    """``plan_cycle`` (the ``cycle`` procedure's planner) gives the moves the executor plays for
    the first block of the 4³ cube: same actions, durations and stances, same landing."""
    result = cube()
    first = result.placements[0]
    events = [e for e in result.events if e.time_s < first.end_s]
    blocks = solid_cube_blocks(4)
    b = blocks[result.order[0]]
    planned = plan_cycle(
        World(frozenset()), result.start_stances[0], result.start_stances[0], b.block,
        cells_of(b), b.yaw_quarter_turns,
    )  # fmt: skip
    assert not isinstance(planned, str)
    assert [(s.kind, s.action, s.duration_s, s.stance) for s in planned.steps] == [
        (e.kind, e.action, e.duration_s, e.stance) for e in events
    ]
    assert planned.landed == first.cells and planned.moves == first.moves
    assert planned.duration_s == pytest.approx(first.end_s - first.start_s)


def test_step_on_takes_the_cheapest_tread() -> None:
    """Real mode steps onto the tread of the placed block whose step-on and walk home take
    the least time, not the first tread that has both walks."""
    from dataclasses import replace

    from services.twin.build import (
        STEP_ON_NODE_BUDGET,
        _tread_goals,
        select_placement,
        step_on_walks,
        stock_stance,
        walk_to,
    )
    from services.twin.stance import Goal, PlanSettings, plan

    blocks = solid_cube_blocks(4)
    home = stock_stance([c for b in blocks for c in cells_of(b)], "-x", 0)
    s = BuildSettings()
    first = blocks[0]
    world = World(frozenset())
    picked = select_placement(world, home, home, first.block, cells_of(first),
                              first.yaw_quarter_turns, support=False, settings=s)  # fmt: skip
    assert not isinstance(picked, str)
    choice = picked[0]
    assert choice.stance is not None
    landed = list(choice.landing_cells)
    after = world.with_slabs({(i, j, 2 * k + d) for i, j, k in landed for d in (0, 1)})
    on, back = step_on_walks(after, choice.stance, home, landed, s)
    assert on is not None and back is not None
    chosen_s = sum(st.action.duration_s for st in (*on, *back))
    short = replace(PlanSettings(), node_budget=STEP_ON_NODE_BUDGET)
    totals = []
    for tread in _tread_goals(landed):
        if not after.stripe_legal(tread.stripe(), tread.h):
            continue
        walk_on = plan(after, choice.stance, Goal(tread), None, short)
        if walk_on.status != "found":
            continue
        end = walk_on.path[-1].stance if walk_on.path else choice.stance
        walk_back = walk_to(after, end, home, None)
        if walk_back is not None:
            totals.append(sum(st.action.duration_s for st in (*walk_on.path, *walk_back)))
    assert len(totals) > 1 and chosen_s == min(totals)
