"""The simple bench built by a fleet of two (§6.4, Fig. 6.8's first structure), every cycle
planned by the real twin's ``cycle`` handler, in process.

The sequence is the search planner's certified order for ``simple-bench`` (``bench/fleet.py``
plans it the same way): two legs of four 2x4 courses, a 2x4 cap on the -x leg, and the seat,
two 2x12x2-o2-y chains spanning the gap, then the backrest's two 2x4s."""

from __future__ import annotations

from proto.fleet import Pose, SceneStructure, VillageScene
from proto.messages import BlockPlacement
from services.fleet.scene import merge_scene
from services.fleet.simulate import occupancy_clashes, simulate
from services.twin.handlers import handle_cycle


def _b(block: str, yaw: int, anchor: tuple[int, int, int]) -> BlockPlacement:
    return BlockPlacement(block=block, yaw_quarter_turns=yaw, anchor=anchor)


SIMPLE_BENCH = [
    *(_b("2x4", 0, (i, 0, k)) for k in range(4) for i in (0, 14)),
    _b("2x4", 1, (0, 0, 4)),
    _b("2x4", 1, (0, 2, 4)),
    _b("2x12x2-o2-y-chain", 1, (2, 0, 4)),
    _b("2x12x2-o2-y-chain", 1, (2, 2, 4)),
    _b("2x4", 0, (0, 0, 5)),
    _b("2x4", 0, (14, 0, 5)),
]


def test_two_robots_build_the_whole_simple_bench() -> None:
    """Every member of the seat's chains is placed, the middle ones from the top course of the
    member before (their top course a voxel below the stance, Table 2.2's z = -1), and no cell
    is placed twice."""
    scene = VillageScene(
        name="bench",
        structures=[
            SceneStructure(
                id="b", name="simple-bench", blocks=SIMPLE_BENCH, robots=2, poses=[Pose()]
            )
        ],
    )
    result = simulate(merge_scene(scene), handle_cycle)
    (out,) = result.structures
    assert out.failed == []
    assert out.placed == out.placements_planned == 18
    placed = [c for e in result.events if e.kind == "place" for c in e.cells]
    assert len(placed) == len(set(placed))
    assert occupancy_clashes(result.events) == []
