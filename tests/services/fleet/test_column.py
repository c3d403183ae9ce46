"""Climb columns (§5.1.2, Fig. 5.3d): the pedestal, its plates, and a column dragged inside."""

from __future__ import annotations

import pytest

from proto.fleet import ColumnPlacement, Pose, SceneStructure, VillageScene
from proto.messages import BlockPlacement
from services.fleet.column import (
    PEDESTAL_BLOCK,
    PEDESTAL_COURSES,
    column_first,
    ground_stripe,
    next_level,
    pad_stance,
    plan_columns,
    stance_columns,
)
from services.fleet.partition import Stripe, stock_stripes
from services.fleet.scene import SceneError, block_cells, merge_scene

TOWER = [  # three 2x4 blocks (two along x, four along y) a course, five courses
    BlockPlacement(block="2x4", yaw_quarter_turns=0, anchor=(i, 0, k))
    for k in range(5)
    for i in (0, 2, 4)
]


def cells(b: BlockPlacement) -> set[tuple[int, int, int]]:
    return {(int(i), int(j), int(k)) for i, j, k in block_cells(b).tolist()}


@pytest.mark.parametrize("face", ["-x", "+x", "-y", "+y"])
def test_the_pickup_stance_stands_in_the_middle_of_the_2x4_top_facing_the_structure(
    face: str,
) -> None:
    (s,) = [st for st in stock_stripes(TOWER, 4, width=4) if st.face == face]
    stance = pad_stance(s, 4)
    under = stance_columns(stance)
    assert len(s.columns) == 8 and under <= s.columns and len(under) == 4
    outside = s.columns - under  # one cell each end of the 2x4, along the face
    assert len({c[1] if face in ("-x", "+x") else c[0] for c in outside}) == 2
    heading = {"-x": 0, "-y": 1, "+x": 2, "+y": 3}[face]
    assert stance.heading_quarter_turns == heading
    back, front = (stance_columns(stance.model_copy(update={"feet": [f]})) for f in stance.feet)
    axis = 0 if face in ("-x", "+x") else 1
    sign = 1 if face in ("-x", "-y") else -1  # the front foot is nearer the structure
    assert sign * (min(c[axis] for c in front) - min(c[axis] for c in back)) == 1


def test_a_column_beside_the_structure_stands_on_a_preplaced_pedestal() -> None:
    stripes = stock_stripes(TOWER, 2, width=4)
    plans = plan_columns(TOWER, stripes, "pedestal")
    for s in stripes:
        plan = plans[s.robot]
        assert plan.pedestal is not None and plan.pedestal.block == PEDESTAL_BLOCK
        assert {(i, j) for i, j, _ in cells(plan.pedestal)} == s.columns
        assert {k for _, _, k in cells(plan.pedestal)} == set(range(PEDESTAL_COURSES))
        assert plan.start_level == PEDESTAL_COURSES and not plan.reclassified
        (plate,) = plan.plates(2)  # one 2x4x1 plate covers the whole top, one voxel high
        assert plate.block == "2x4" and cells(plate) == {(i, j, 2) for i, j in s.columns}
    assert all(plans[r].plates(3)[0].anchor[2] == 3 for r in plans)
    assert not plan_columns(TOWER, stripes, "plates")[0].pedestal


def test_a_column_dragged_into_the_structure_reclassifies_what_it_overlaps() -> None:
    inside = Stripe(0, "-x", 0, 0, 4)  # over the first block of every course
    (plan,) = plan_columns(TOWER, [inside], "pedestal").values()
    assert plan.reclassified == tuple(range(0, 15, 3))
    assert plan.pedestal is None and plan.start_level == 0  # the structure fills its courses
    assert all(plan.plates(k) == [] for k in range(5))  # nothing left open to close
    assert len(plan.plates(5)) == 1  # above the structure, a whole plate again
    assert next_level(inside, cells(TOWER[0]), 0) == 1


def test_a_half_covered_course_gets_a_2x2_plate_on_its_open_half() -> None:
    half = Stripe(0, "-x", 4, 2, 4)  # j 2..5: the tower covers j 2..3 at i 4..5
    (plan,) = plan_columns(TOWER, [half], "pedestal").values()
    (plate,) = plan.plates(1)
    assert plate.block == "2x2" and cells(plate) == {(i, j, 1) for i in (4, 5) for j in (4, 5)}


def test_reclassified_blocks_come_first_in_their_course_and_the_rest_keep_their_order() -> None:
    order = column_first(TOWER, {3 * k + 2 for k in range(5)})
    assert sorted(order) == list(range(15))
    for k in range(5):
        assert order[3 * k : 3 * k + 3] == [3 * k + 2, 3 * k, 3 * k + 1]


def test_the_ground_stance_stands_beside_the_pedestal_against_the_same_face() -> None:
    (s,) = stock_stripes(TOWER, 1, width=4)
    g = ground_stripe(s)
    assert g.width == 2 and g.face == s.face and not g.columns & s.columns
    assert {i for i, _ in g.columns} == {i for i, _ in s.columns}
    assert ground_stripe(s, g.columns).columns != g.columns  # the other side when taken


def test_a_dragged_column_turns_and_moves_with_its_structure() -> None:
    """The column over the tower's first blocks still covers them once the copy is turned."""
    entry = SceneStructure(
        id="t", name="tower", blocks=TOWER, columns=[ColumnPlacement(robot=0, origin_cells=(0, 0))],
        poses=[Pose(), Pose(offset_cells=(20, 0), yaw_quarter_turns=1)],
    )  # fmt: skip
    layout = merge_scene(VillageScene(name="v", structures=[entry]))
    for copy in layout.structures:
        (col,) = copy.columns
        covered = {(i, j) for i, j, k in block_cells(copy.blocks[0]).tolist()}
        assert covered == set(col.columns)
    assert [c.columns[0].face for c in layout.structures] == ["-x", "-y"]


@pytest.mark.parametrize(
    "columns",
    [
        [ColumnPlacement(robot=1, origin_cells=(0, 0))],  # the fleet has one robot
        [
            ColumnPlacement(robot=0, origin_cells=(0, 0)),
            ColumnPlacement(robot=0, origin_cells=(9, 9)),
        ],
    ],
)
def test_a_column_for_no_robot_or_a_second_for_one_is_refused(
    columns: list[ColumnPlacement],
) -> None:
    entry = SceneStructure(id="t", name="tower", blocks=TOWER, columns=columns)
    with pytest.raises(SceneError) as err:
        merge_scene(VillageScene(name="v", structures=[entry]))
    assert err.value.field == "columns"
