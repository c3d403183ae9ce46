"""A robot whose climb column stops still places what it reaches from the top it has (§5.1.2).

Every cycle is planned by the real twin's ``cycle`` handler, in process."""

from __future__ import annotations

from proto.fleet import ColumnPlacement, Pose, SceneStructure, VillageScene
from proto.messages import BlockPlacement
from services.fleet.scene import block_cells, merge_scene
from services.fleet.simulate import occupancy_clashes, simulate
from services.twin.handlers import handle_cycle

PLINTH = [  # a 2x8 plinth two courses high, a two-course 2x4x2 on its -y half
    *(
        BlockPlacement(block="2x4", yaw_quarter_turns=0, anchor=(0, j, k))
        for k in range(2)
        for j in (0, 4)
    ),
    BlockPlacement(block="2x4x2", yaw_quarter_turns=0, anchor=(0, 0, 2)),
]

COLUMN = ColumnPlacement(robot=0, origin_cells=(-4, 2), face="-x")
"""The robot's pedestal two cells off the plinth's -x face: level with the plinth's top, but
too far from it for any stance to drop the climb plate of course 2 on the column."""


def test_a_stopped_column_does_not_keep_the_robot_from_a_block_in_reach() -> None:
    """The 2x4x2's top course (3) is above the pedestal's top (course 2), so the robot first
    tries to raise its column, which stops (``column_stops``). The block is still in reach
    from where the robot stands: it walks onto the plinth's other half and drops the block at
    drop 0, the twin validating the stance and the gesture, so all five are placed (handed
    straight on, as before, the one robot's block was reported unplaced)."""
    scene = VillageScene(
        name="village",
        structures=[
            SceneStructure(
                id="s", name="s", blocks=PLINTH, robots=1, poses=[Pose()], columns=[COLUMN]
            )
        ],
    )
    result = simulate(merge_scene(scene), handle_cycle)
    (out,) = result.structures
    assert [robot for robot, _, _ in out.column_stops] == ["s:0"]
    assert out.placed == out.placements_planned == len(PLINTH) and not out.failed
    placed = [c for e in result.events if e.kind == "place" for c in e.cells]
    assert len(placed) == len(set(placed))
    assert set(placed) >= {tuple(int(v) for v in c) for c in block_cells(PLINTH[-1]).tolist()}
    assert occupancy_clashes(result.events) == []
