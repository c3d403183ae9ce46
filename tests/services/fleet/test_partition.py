"""Stock stripes, the nearest-stripe work partition and gated waves (§5.1.2, Fig. 5.3a-c)."""

from __future__ import annotations

import pytest

from proto.messages import BlockPlacement
from services.fleet.partition import (
    PAD_CELLS,
    Stripe,
    climb_limit,
    climb_limits,
    footprint,
    gated_waves,
    partition,
    stock_stripes,
)
from services.fleet.scene import block_cells

BENCH = [  # the simple bench's order: two 2x4 legs four courses high, then the seat
    *(BlockPlacement(block="2x4", yaw_quarter_turns=0, anchor=(i, 0, k))
      for k in range(4) for i in (0, 14)),
    BlockPlacement(block="2x4", yaw_quarter_turns=1, anchor=(0, 0, 4)),
    BlockPlacement(block="2x4", yaw_quarter_turns=1, anchor=(0, 2, 4)),
    BlockPlacement(block="2x12x2-o2-y-chain", yaw_quarter_turns=1, anchor=(2, 0, 4)),
    BlockPlacement(block="2x12x2-o2-y-chain", yaw_quarter_turns=1, anchor=(2, 2, 4)),
]  # fmt: skip
SQUARE = [
    BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(i, j, k))
    for k in range(2) for i in range(0, 8, 2) for j in range(0, 8, 2)
]  # fmt: skip


def pad(stripe: object) -> set[tuple[int, int]]:
    i, j = stripe.pad_i, stripe.pad_j  # type: ignore[attr-defined]
    return {(i + a, j + b) for a in range(PAD_CELLS) for b in range(PAD_CELLS)}


@pytest.mark.parametrize("robots", [1, 2, 3, 4, 5, 8])
def test_stripes_stand_flush_against_the_footprint_and_apart(robots: int) -> None:
    stripes = stock_stripes(SQUARE, robots)
    assert [s.robot for s in stripes] == list(range(robots))
    assert footprint(SQUARE) == (0, 0, 7, 7)
    plan = {(c[0], c[1]) for b in SQUARE for c in block_cells(b).tolist()}
    seen: set[tuple[int, int]] = set()
    for s in stripes:
        cells = pad(s)
        assert not cells & plan and not cells & seen  # outside the structure, pads disjoint
        seen |= cells
        touching = {
            (i + di, j + dj) for i, j in cells for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
        }
        assert touching & plan, f"{s} is not flush against the footprint"
    assert [s.face for s in stripes][:4] == ["-x", "+x", "-y", "+y"][: min(robots, 4)]


def test_one_stripe_is_centred_on_its_face() -> None:
    (s,) = stock_stripes(SQUARE, 1)
    assert (s.face, s.pad_i, s.pad_j) == ("-x", -2, 3)


def test_the_bench_legs_go_to_the_robots_at_their_ends() -> None:
    stripes = stock_stripes(BENCH, 2)
    owners = partition(BENCH, stripes)
    assert owners[:8] == [0, 1] * 4  # each leg to the stripe at its end
    assert len(owners) == len(BENCH) and set(owners) <= {0, 1}


def test_moving_a_robot_to_another_face_repartitions_the_work() -> None:
    front_back = partition(SQUARE, stock_stripes(SQUARE, 2, faces=("-x", "+x")))
    left_right = partition(SQUARE, stock_stripes(SQUARE, 2, faces=("-y", "+y")))
    assert front_back != left_right
    for b, r in zip(SQUARE, front_back, strict=True):  # the half nearer each stripe
        assert r == (0 if b.anchor[0] < 4 else 1)
    for b, r in zip(SQUARE, left_right, strict=True):
        assert r == (0 if b.anchor[1] < 4 else 1)


@pytest.mark.parametrize("robots", [1, 2, 4])
def test_waves_release_course_by_course_and_keep_each_robots_order(robots: int) -> None:
    owners = partition(BENCH, stock_stripes(BENCH, robots))
    waves = gated_waves(BENCH, owners)
    assert [w.course for w in waves] == [0, 1, 2, 3, 4]
    every = [i for w in waves for i in w.blocks]
    assert sorted(every) == list(range(len(BENCH))) and len(every) == len(set(every))
    for w in waves:
        for robot, queue in w.queues.items():
            assert list(queue) == sorted(queue)  # the certified order within the tier
            assert all(owners[i] == robot for i in queue)
    with pytest.raises(ValueError):
        gated_waves(BENCH, owners[:-1])


def test_a_block_goes_to_a_robot_whose_column_can_climb_to_it() -> None:
    """A cantilever: a column at -x and an arm over empty ground toward +x. The arm is nearer
    the +x stripe, but nothing is built beside that pad to drop climb plates from, so its pad
    stays on the ground and the arm goes to the -x robot, whose column rises with the column."""
    column = [BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(0, 0, k)) for k in range(4)]
    arm = BlockPlacement(block="2x4", yaw_quarter_turns=1, anchor=(2, 0, 3))
    blocks = [*column, arm]
    stripes = stock_stripes(blocks, 2, faces=("-x", "+x"))
    # a plate at course c from soles at c or c + 1: the ground lifts the +x pad one course
    assert climb_limits(blocks, stripes) == {0: 5, 1: 1}
    owners = partition(blocks, stripes)
    assert owners == [0, 0, 0, 0, 0]
    ground = BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(4, 0, 0))
    assert partition([*blocks, ground], stripes)[-1] == 1  # on the ground: the nearest robot


CANTILEVER = [  # a 2x2 column four courses high at -x, its arm over empty ground toward +x
    *(BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(0, 0, k)) for k in range(4)),
    BlockPlacement(block="2x4", yaw_quarter_turns=1, anchor=(2, 0, 3)),
]
CART = [  # two wheels on the -y edge, a deck on a beam from course 2 (the gap between them)
    *(BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(i, 0, k))
      for k in range(3) for i in (0, 10)),
    *(BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(i, 2, k))
      for k in range(2, 4) for i in range(0, 12, 2)),
]  # fmt: skip


def test_a_pedestal_column_starts_two_courses_up_whatever_stands_beside_it() -> None:
    """A column with nothing built beside it stays at its start: the ground for the twin's
    pad (one plate, dropped from the ground), two courses for a pre-placed pedestal."""
    stripes = stock_stripes(CANTILEVER, 2, faces=("-x", "+x"), width=4, start_level=2)
    assert climb_limits(CANTILEVER, stripes, {0: 2, 1: 2}) == {0: 5, 1: 2}
    assert climb_limits(CANTILEVER, stripes) == {0: 5, 1: 1}


def test_a_stripe_slides_along_its_face_to_where_its_column_can_rise() -> None:
    """The -y face's centre is the gap between the wheels, where nothing is built below
    course 2: a column there, at the face, stays on its pedestal. Flush against a wheel it
    rises to course 4; standing a column's depth in, in the gap between the wheels and against
    the deck's beam, to course 5, and its robot gets the blocks it can reach there."""
    (s,) = stock_stripes(CART, 1, faces=("-y",), width=4, start_level=2)
    courses: dict[tuple[int, int], set[int]] = {}
    for b in CART:
        for i, j, k in block_cells(b).tolist():
            courses.setdefault((i, j), set()).add(k)
    centred = Stripe(0, "-y", 4, -2, 4)  # the old place: the face's centre
    assert climb_limit(courses, centred, 2) == 2
    assert climb_limit(courses, Stripe(0, "-y", 2, -2, 4), 2) == 4  # flush against a wheel
    assert (s.face, s.pad_j) == ("-y", 0) and climb_limit(courses, s, 2) == 5
    assert not s.columns & set(courses)  # in the gap, clear of the wheels
    owners = partition(CART, [s], start_levels={0: 2})
    assert owners == [0] * len(CART)


def test_a_face_nothing_rises_beside_goes_to_the_next_face_that_does() -> None:
    """The cantilever's +x face stands under the arm: no column there leaves its pedestal,
    so the second robot of two takes the -y face, beside the column, and gets work there."""
    stripes = stock_stripes(CANTILEVER, 2, width=4, start_level=2)
    assert [s.face for s in stripes] == ["-x", "-y"]
    assert climb_limits(CANTILEVER, stripes, {0: 2, 1: 2}) == {0: 5, 1: 5}
    assert not stripes[0].columns & stripes[1].columns
    # with only the -x face left to it, the second robot keeps its own face (no room)
    assert [s.face for s in stock_stripes(CANTILEVER, 2, faces=("-x", "+x"))] == ["-x", "+x"]


def eaves(overhang: int) -> list[BlockPlacement]:
    """An 8x8 core four courses high under a roof whose eaves overhang -y and +y."""
    return [
        *(BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(i, j, k))
          for k in range(4) for i in range(0, 8, 2) for j in range(overhang, overhang + 8, 2)),
        *(BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(i, j, 4))
          for i in range(0, 8, 2) for j in range(0, 2 * overhang + 8, 2)),
    ]  # fmt: skip


def test_a_stripe_stands_under_the_eaves_against_the_wall() -> None:
    """The footprint's -y and +y faces are the eaves' edges, two cells off the walls: the
    stripes there stand a column's depth in, under the eaves, flush against the walls, and
    their columns rise with the walls (the eave above becomes the column's climb step)."""
    blocks = eaves(2)
    stripes = stock_stripes(blocks, 4, width=4, start_level=2)
    assert [s.face for s in stripes] == ["-x", "+x", "-y", "+y"]
    assert (stripes[2].pad_j, stripes[3].pad_j) == (0, 10)  # the walls: j = 2 .. 9
    limits = climb_limits(blocks, stripes, dict.fromkeys(range(4), 2))
    assert limits[2] >= 5 and limits[3] >= 5
    assert {2, 3} <= set(partition(blocks, stripes, start_levels=dict.fromkeys(range(4), 2)))


def test_robots_of_faces_that_do_not_rise_spread_over_the_faces_that_do() -> None:
    """Eaves four cells deep: no column on the -y or +y face rises off its pedestal, so those
    faces' robots go to the -x and +x faces, one each, not both to -x."""
    blocks = eaves(4)
    stripes = stock_stripes(blocks, 4, width=4, start_level=2)
    assert [s.face for s in stripes] == ["-x", "+x", "-x", "+x"]
    limits = climb_limits(blocks, stripes, dict.fromkeys(range(4), 2))
    assert all(limits[r] > 2 for r in range(4))  # every column rises off its pedestal
    for a in range(4):
        for b in range(a):
            assert not stripes[a].columns & stripes[b].columns
