"""The fleet's simulation (§5.1.2-5.1.3) with every cycle planned by a real twin on loopback."""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence

import pytest

from deploy.site import Site
from proto.client import Client, connect
from proto.fleet import (
    ClimbColumnKind,
    ColumnPlacement,
    Feed,
    Pose,
    SceneStructure,
    VillageScene,
)
from proto.messages import BlockPlacement
from proto.twin import BUILD, CYCLE, BuildRequest, CycleReply, CycleRequest, StanceState
from services.fleet import simulate as simulate_module
from services.fleet.scene import block_cells, merge_scene
from services.fleet.simulate import (
    ELEVATOR_HALF_STEP_S,
    HEARTBEAT_TIMEOUT_S,
    Cell,
    FleetResult,
    occupancy_clashes,
    simulate,
)
from tests.support import free_port

pytestmark = pytest.mark.integration

SITE = "fleet-sim"

SQUARE = [  # a 6x6x2 slab of 2x2 blocks, course by course
    BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(i, j, k))
    for k in range(2)
    for i in range(0, 6, 2)
    for j in range(0, 6, 2)
]


LEGS = [  # two 2x4 legs, three courses each, twelve cells apart (the simple bench's)
    BlockPlacement(block="2x4", yaw_quarter_turns=0, anchor=(i, 0, k))
    for k in range(3)
    for i in (0, 12)
]


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Client]:
    with (
        Site(
            name=SITE,
            listen=(f"tcp/127.0.0.1:{free_port()}",),
            services=["twin"],
            log_dir=tmp_path_factory.mktemp("logs"),
            data_dir=tmp_path_factory.mktemp("data"),
        ) as site,
        connect(site=SITE, endpoint=site.endpoint, timeout_s=120) as c,
    ):
        yield c


@pytest.fixture(scope="module")
def alone(client: Client) -> FleetResult:
    """The slab built by one robot."""
    return run(client, square(1))


def run(client: Client, scene: VillageScene, **kw: object) -> FleetResult:
    return simulate(merge_scene(scene), lambda req: client.call(CYCLE, req), **kw)  # type: ignore[arg-type]


def square(
    robots: int, poses: list[Pose] | None = None, column: ClimbColumnKind = "pedestal"
) -> VillageScene:
    entry = SceneStructure(
        id="sq", name="slab", blocks=SQUARE, robots=robots, poses=poses or [Pose()],
        climb_column=column,
    )  # fmt: skip
    return VillageScene(name="village", structures=[entry])


def placed_cells(result: FleetResult, structure: str) -> list[tuple[int, int, int]]:
    return [
        c for e in result.events if e.structure == structure and e.kind == "place" for c in e.cells
    ]


def test_a_one_robot_fleet_is_the_twins_own_build(client: Client) -> None:
    """One robot on one structure, on the twin's own 2x2 pad: the same cycles, moves and
    clock as the twin's build job."""
    fleet = run(client, square(1, column="plates"))
    twin = client.run_job(BUILD, BuildRequest(name="slab", blocks=SQUARE), timeout_s=120)
    (out,) = fleet.structures
    assert out.placed == twin.placements_done == 18 and out.supports == twin.supports_placed
    assert out.moves == twin.total_moves and fleet.sim_time_s == pytest.approx(twin.sim_time_s)
    assert fleet.conflicts == 0 and not out.failed


@pytest.mark.parametrize(("robots", "column"), [(2, "pedestal"), (4, "pedestal"), (4, "plates")])
def test_a_fleet_places_every_block_once_without_two_robots_in_one_column(
    client: Client, alone: FleetResult, robots: int, column: ClimbColumnKind
) -> None:
    result = run(client, square(robots, column=column))
    (out,) = result.structures
    cells = placed_cells(result, "sq")
    assert out.placed == out.placements_planned == 18 and not out.failed
    assert len(cells) == len(set(cells)) == 72
    assert occupancy_clashes(result.events) == []
    assert {e.robot for e in result.events} == {f"sq:{r}" for r in range(robots)}
    if (robots, column) != (4, "pedestal"):  # four 2x4 pedestals crowd a 6x6 slab's lanes
        assert result.sim_time_s < alone.sim_time_s  # more robots, sooner done


def test_a_robot_that_drops_out_leaves_its_work_to_the_others(client: Client) -> None:
    """sq:1 drops out at 2,000 s (after its cycle in progress): the slab is still finished."""
    result = run(client, square(2), drop_s={"sq:1": 2000.0})
    (out,) = result.structures
    assert out.placed == 18 and not out.failed and result.reassigned > 0
    starts = [e.time_s for e in result.events if e.robot == "sq:1" and e.kind == "pickup"]
    assert starts and max(starts) < 2000.0  # no cycle of its own begins after it drops out
    assert len(set(placed_cells(result, "sq"))) == 72
    assert occupancy_clashes(result.events) == []


def test_a_village_builds_its_copies_in_parallel(client: Client, alone: FleetResult) -> None:
    """Two copies of the slab, one robot each, on one clock: both finish as soon as one alone."""
    village = run(client, square(1, [Pose(), Pose(offset_cells=(14, 0), yaw_quarter_turns=1)]))
    assert [s.copy_id for s in village.structures] == ["sq-1", "sq-2"]
    assert all(s.placed == 18 and not s.failed for s in village.structures)
    assert {e.robot for e in village.events} == {"sq-1:0", "sq-2:0"}
    assert village.sim_time_s == pytest.approx(alone.sim_time_s, rel=0.2)
    assert not set(placed_cells(village, "sq-1")) & set(placed_cells(village, "sq-2"))
    assert occupancy_clashes(village.events) == []


def pickups(result: FleetResult) -> list[tuple[float, float, str]]:
    return [
        (e.time_s, e.time_s + e.duration_s, e.robot) for e in result.events if e.kind == "pickup"
    ]


def most_at_once(spans: list[tuple[float, float, str]]) -> int:
    edges = sorted([(t0, 1) for t0, _, _ in spans] + [(t1, -1) for _, t1, _ in spans])
    now = top = 0
    for _, step in edges:  # an end at t sorts before a start at t
        now += step
        top = max(top, now)
    return top


@pytest.mark.parametrize("capacity", [1, 2])
def test_a_shared_feed_never_serves_more_robots_than_its_capacity(
    client: Client, capacity: int
) -> None:
    """Two legs twelve cells apart, a robot at each end: with a feed of its own each, both pick
    up at once; drawing from one feed point of capacity 1 they never do, with capacity 2 they
    may."""

    def legs(feeds: list[Feed]) -> VillageScene:
        entry = SceneStructure(id="legs", name="legs", blocks=LEGS, robots=2, feeds=feeds)
        return VillageScene(name="fed", structures=[entry])

    result = run(client, legs([Feed(robots=[0, 1], capacity=capacity)]))
    (out,) = result.structures
    assert out.placed == len(LEGS) and not out.failed
    spans = pickups(result)
    assert {r for _, _, r in spans} == {"legs:0", "legs:1"}
    assert most_at_once(spans) == capacity
    assert occupancy_clashes(result.events) == []
    own = run(client, legs([]))
    assert most_at_once(pickups(own)) == 2
    assert (result.feed_waits > 0) == (capacity == 1)
    assert result.sim_time_s >= own.sim_time_s


def test_stance_checks_see_the_other_robots_standing_meanwhile(client: Client) -> None:
    """The judge gets, with each stance, the stances other robots hold at the same time: none
    for a lone robot, some when two robots climb the bench's two legs at once."""
    seen: dict[int, list[int]] = {}

    def recorder(robots: int):  # type: ignore[no-untyped-def]
        def judge(blocks: object, stances: list[object], others: list[list[object]]) -> None:
            assert len(others) == len(stances)
            seen.setdefault(robots, []).extend(len(o) for o in others)

        return judge

    for robots in (1, 2):
        entry = SceneStructure(id="lg", name="legs", blocks=LEGS, robots=robots)
        scene = VillageScene(name="legs", structures=[entry])
        result = run(client, scene, judge=recorder(robots))
        if robots == 2:  # (one robot on one stripe does not reach the far leg's top)
            assert result.structures[0].placed == len(LEGS)
    assert seen[1] and max(seen[1]) == 0
    assert seen[2] and max(seen[2]) > 0


def test_a_robot_that_stalls_mid_cycle_is_found_by_its_heartbeat_and_its_body_stays(
    client: Client,
) -> None:
    """lg:1 stalls on its leg in the middle of a cycle: nothing of it happens after the stall,
    its body stays where its last move left it (a load on the stance checks from then on, an
    obstacle: a block it stands in is reported, not placed through it), and its work is
    re-auctioned to lg:0 only once its heartbeat has been missing HEARTBEAT_TIMEOUT_S. Stalled
    at home instead (before its first cycle), it leaves lg:0 the whole bench (all of it lg:0
    reaches), its blocks
    waiting for the detection."""
    entry = SceneStructure(id="lg", name="legs", blocks=LEGS, robots=2)
    scene = VillageScene(name="legs", structures=[entry])
    normal = run(client, scene)
    leg = {(c[0], c[1]) for b in LEGS if b.anchor[0] == 12 for c in block_cells(b).tolist()}
    on_leg = [
        e for e in normal.events
        if e.robot == "lg:1" and e.kind not in ("place", "pickup")
        and any(f.h_half_voxels > 0 and (c[0], c[1]) in leg
                for f in e.stance.feet for c in f.stripe_cells())
    ]  # fmt: skip
    assert on_leg, "lg:1 never stands on its leg"
    stand = on_leg[0]
    stall_s = stand.time_s + stand.duration_s + 0.5  # that move done, the next under way
    checked: list[list[object]] = []

    def judge(blocks: object, stances: list[object], others: list[list[object]]) -> None:
        checked.extend(others)

    result = run(client, scene, stall_s={"lg:1": stall_s}, judge=judge)
    (out,) = result.structures
    mine = [e for e in result.events if e.robot == "lg:1"]
    assert max(e.time_s + e.duration_s for e in mine) <= stall_s
    assert mine[-1].stance == stand.stance  # the body stays where its last move left it
    assert out.placed + len(out.failed) == len(LEGS) and result.reassigned > 0
    assert all("occupied" in why or "reach" in why for _, _, why in out.failed), out.failed
    cells = placed_cells(result, "lg")
    assert len(cells) == len(set(cells))
    assert any(stand.stance in o for o in checked)  # the body loads later stance checks
    assert occupancy_clashes(result.events) == []

    at_home = run(client, scene, stall_s={"lg:1": 1.0})
    (home_out,) = at_home.structures
    # as a lone robot, lg:0 does not reach the far leg above its first course (from its
    # pedestal; see the one-robot case)
    assert home_out.placed + len(home_out.failed) == len(LEGS) and home_out.placed >= 4
    assert {e.robot for e in at_home.events if e.kind == "place"} == {"lg:0"}
    first = min(e.time_s for e in at_home.events if e.robot == "lg:0" and e.kind == "pickup"
                and e.block is not None and e.block % 2 == 1)  # fmt: skip
    assert first >= 1.0 + HEARTBEAT_TIMEOUT_S  # lg:1's blocks wait for the detection


def test_each_block_comes_up_the_climb_column_on_the_elevator(
    client: Client, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A robot builds a 4x4 tower of 2x2 blocks four courses high, its pad rising a plate a
    course: every pickup waits for the elevator to come down from the last one and climb, in
    half-voxel steps, to the pad top it picks from (Figure 5.4). At 2 s a step a cycle always
    outlasts the ride; an elevator fifteen times slower holds the build up."""
    tower = [
        BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(i, j, k))
        for k in range(4)
        for i in (0, 2)
        for j in (0, 2)
    ]
    scene = VillageScene(
        name="tower", structures=[SceneStructure(id="tw", name="tower", blocks=tower)]
    )
    for step_s in (ELEVATOR_HALF_STEP_S, 15 * ELEVATOR_HALF_STEP_S):
        monkeypatch.setattr(simulate_module, "ELEVATOR_HALF_STEP_S", step_s)
        result = run(client, scene)
        (out,) = result.structures
        assert out.placed == len(tower) and out.supports >= 1 and not out.failed
        picks = sorted((e for e in result.events if e.kind == "pickup"), key=lambda e: e.time_s)
        rides = 0
        for before, after in itertools.pairwise(picks):
            down, up = before.stance.feet[0].h_half_voxels, after.stance.feet[0].h_half_voxels
            rides += down + up
            ready = before.time_s + before.duration_s + (down + up) * step_s
            assert after.time_s >= ready - 1e-9
        assert out.elevator_half_steps >= rides > 0
        if step_s == ELEVATOR_HALF_STEP_S:
            assert out.elevator_wait_s == 0.0
            quick = result.sim_time_s
        else:
            assert out.elevator_wait_s > 0.0
            assert result.sim_time_s == pytest.approx(quick + out.elevator_wait_s)


TOWER = [  # three 2x4 blocks (two along x, four along y) a course, five courses: a 6x4x5 block
    BlockPlacement(block="2x4", yaw_quarter_turns=0, anchor=(i, 0, k))
    for k in range(5)
    for i in (0, 2, 4)
]


def tower(robots: int, columns: list[ColumnPlacement] | None = None) -> VillageScene:
    entry = SceneStructure(
        id="tw", name="tower", blocks=TOWER, robots=robots, columns=columns or []
    )
    return VillageScene(name="tower", structures=[entry])


def test_figure_5_3d_a_preplaced_pedestal_rises_a_2x4x1_plate_a_course(client: Client) -> None:
    """Two robots build the 6x4x5 tower from Figure 5.3d's columns: each pedestal (2x4x2,
    flush against its face) is in the world from the first cycle the twin plans and is placed
    by no one; every climb plate is one 2x4x1 covering the whole column top, one voxel above
    the last (the robot's next pickup stands on it); every block lands once."""
    requests: list[CycleRequest] = []

    def planner(req: CycleRequest) -> CycleReply:
        requests.append(req)
        return client.call(CYCLE, req)

    judged: list[tuple[list[tuple[str, frozenset[Cell]]], list[StanceState]]] = []

    def judge(
        blocks: Sequence[tuple[str, tuple[Cell, ...]]],
        stances: Sequence[StanceState],
        _: Sequence[Sequence[StanceState]],
    ) -> int | None:
        judged.append(([(b, frozenset(c)) for b, c in blocks], list(stances)))
        return None

    result = simulate(merge_scene(tower(2)), planner, judge=judge)
    (out,) = result.structures
    pedestals = [{tuple(c) for c in block_cells(p).tolist()} for p in out.preplaced]
    assert [p.block for p in out.preplaced] == ["2x4x2", "2x4x2"]
    first_world = {tuple(c) for c in requests[0].cells.tolist()}
    for cells in pedestals:
        assert len(cells) == 16 and {k for _, _, k in cells} == {0, 1}
        assert cells <= first_world  # there from t = 0
    placed = [c for e in result.events if e.kind in ("place", "support") for c in e.cells]
    assert len(placed) == len(set(placed)) and not set(placed) & set().union(*pedestals)
    assert out.placed + len({b for b, _, _ in out.failed if b is not None}) == len(TOWER)
    assert out.placed == len(TOWER) and not out.failed
    assert len(set(placed_cells(result, "tw"))) == 8 * len(TOWER)
    for robot in ("tw:0", "tw:1"):
        mine = sorted((e for e in result.events if e.robot == robot), key=lambda e: e.time_s)
        plates = [e for e in mine if e.kind == "support"]
        assert plates, f"{robot} never raised its column"
        courses = []
        for e in plates:
            ks = {k for _, _, k in e.cells}
            assert len(e.cells) == 8 and len(ks) == 1  # a whole 2x4 top, one course
            (k,) = ks
            courses.append(k)
            column = {(i, j) for i, j, _ in e.cells}
            assert any(column == {(i, j) for i, j, _ in p} for p in pedestals)
            after = [x for x in mine if x.kind == "pickup" and x.time_s > e.time_s]
            if after:  # the next pickup stands on the plate's top
                assert {f.h_half_voxels for f in after[0].stance.feet} == {2 * (k + 1)}
        assert courses == list(range(2, 2 + len(courses)))  # from the pedestal's top, +1 each
    assert occupancy_clashes(result.events) == []
    # the stance checks carry the robots on the pedestals and plates as blocks of the state
    plate_cells = {frozenset(e.cells) for e in result.events if e.kind == "support"}
    assert judged and all({frozenset(p) for p in pedestals} <= {c for _, c in b} for b, _ in judged)
    assert plate_cells <= {c for b, _ in judged for _, c in b}
    assert any(
        any((f.i, f.j, 1) in p and f.h_half_voxels == 4 for f in st.feet for p in pedestals)
        for _, sts in judged for st in sts
    )  # fmt: skip


def test_a_column_dragged_into_the_structure_climbs_on_the_blocks_it_overlaps(
    client: Client,
) -> None:
    """The column dragged over the tower's first block of every course: those five blocks are
    reported reclassified as support and each lands once, first in its course, by the column's
    robot; the structure closes the column, so no climb plate is added, fewer than the plates
    the same robot needs with its column outside."""
    outside = run(client, tower(1))
    inside = run(client, tower(1, [ColumnPlacement(robot=0, origin_cells=(0, 0), face="-x")]))
    (o_out,), (i_out,) = outside.structures, inside.structures
    assert o_out.placed == i_out.placed == len(TOWER) and not o_out.failed and not i_out.failed
    assert i_out.reclassified == [0, 3, 6, 9, 12] and not o_out.reclassified
    assert i_out.supports < o_out.supports and i_out.supports == 0
    assert not i_out.preplaced and len(o_out.preplaced) == 1
    places = [e for e in inside.events if e.kind == "place"]
    assert sorted(e.block or 0 for e in places) == list(range(len(TOWER)))  # each block once
    assert all(e.block is not None for e in places)
    for k in range(5):  # first in its course
        course = sorted((e for e in places if e.cells[0][2] == k), key=lambda e: e.time_s)
        assert course[0].block == 3 * k
    assert len(set(placed_cells(inside, "tw"))) == 8 * len(TOWER)
    assert occupancy_clashes(inside.events) == []


def one_structure(blocks: list[BlockPlacement], robots: int) -> VillageScene:
    entry = SceneStructure(id="s", name="s", blocks=blocks, robots=robots, poses=[Pose()])
    return VillageScene(name="village", structures=[entry])


def test_a_chain_is_placed_member_by_member_in_the_stagger_order(client: Client) -> None:
    """A 2x8x2 chain's second member's lower course lies under the first's overhang: only the
    stagger pass's order (second member first) lets each come straight down."""
    chain = BlockPlacement(block="2x8x2-o2-y-chain", yaw_quarter_turns=0, anchor=(0, 0, 0))
    result = run(client, one_structure([chain], 1))
    (out,) = result.structures
    assert out.placements_planned == 2 and out.placed == 2 and not out.failed
    cells = placed_cells(result, "s")
    assert sorted(cells) == sorted(tuple(c) for c in block_cells(chain).tolist())


def test_an_order_with_a_higher_course_first_builds_every_block(client: Client) -> None:
    """Two touching 2x4 columns, the first whole before the second (as a stitched order may
    list them): the second's first course cannot wait on the first's upper courses, which the
    tiers release only after it, so the build goes course by course and places all six."""
    columns = [
        BlockPlacement(block="2x4", yaw_quarter_turns=0, anchor=(i, 0, k))
        for i in (0, 2)
        for k in range(3)
    ]
    for robots in (1, 2):
        result = run(client, one_structure(columns, robots))
        (out,) = result.structures
        assert out.placed == out.placements_planned == 6 and not out.failed, robots
        cells = placed_cells(result, "s")
        assert len(cells) == len(set(cells)) == 48


def test_blocks_no_robot_can_start_are_reported_not_lost(
    client: Client, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Should the order rules ever leave every robot waiting (here two legs made to wait on
    each other), the build ends with each block left reported, none silently dropped."""
    monkeypatch.setattr(
        simulate_module, "touching_earlier", lambda units: [{1}, {0}] + [set()] * (len(units) - 2)
    )
    result = run(client, one_structure(LEGS[:2], 1))
    (out,) = result.structures
    assert out.placed == 0 and sorted(b for b, _, _ in out.failed) == [0, 1]
    assert all("never started" in why for _, _, why in out.failed)


CANTILEVER_HALF = [  # the bench's half cantilever: a 2x4 tower, its arm at courses 6-7 to +x
    *(BlockPlacement(block="2x4", yaw_quarter_turns=0, anchor=(0, 0, k)) for k in range(7)),
    BlockPlacement(block="2x4x2-o2-y", yaw_quarter_turns=1, anchor=(0, 0, 6)),
    BlockPlacement(block="2x4x2-o2-y", yaw_quarter_turns=1, anchor=(0, 2, 6)),
    BlockPlacement(block="2x4", yaw_quarter_turns=0, anchor=(4, 0, 7)),
]


def test_a_block_one_robot_cannot_place_is_handed_on_to_one_that_can(client: Client) -> None:
    """Two robots on the half cantilever: the +x face stands under the arm, where no column
    leaves its pedestal, so the second robot takes the -y face beside the tower. Its column
    there cannot rise either (no stance drops its first climb plate, ``column_stops``), and
    the blocks it was given are not reported while the other robot has not tried them: they
    are handed on, and every block is placed exactly once."""
    result = run(client, one_structure(CANTILEVER_HALF, 2))
    (out,) = result.structures
    assert out.handed_on > 0 and {robot for robot, _, _ in out.column_stops} == {"s:1"}
    assert out.placed == out.placements_planned == len(CANTILEVER_HALF) and not out.failed
    cells = placed_cells(result, "s")
    assert len(cells) == len(set(cells)) == sum(len(block_cells(b)) for b in CANTILEVER_HALF)
    assert occupancy_clashes(result.events) == []
