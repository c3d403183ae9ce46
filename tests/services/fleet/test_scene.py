"""Handoffs decoded on the shared grid, village scenes merged on one lattice (§5.1.1, §5.1.3)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from proto.fleet import Feed, Handoff, Pose, SceneStructure, VillageScene, robot_id
from proto.lattice import PITCH_M
from proto.messages import BlockPlacement
from services.fleet.scene import (
    SceneError,
    block_cells,
    decode_handoff,
    merge_scene,
    pose_blocks,
)

WALL = [  # the search planner's 8x2x2 wall: a 2x4, a stagger across it, two 2x2 on top
    BlockPlacement(block="2x4", yaw_quarter_turns=1, anchor=(0, 0, 0)),
    BlockPlacement(block="2x4x2-o2-y", yaw_quarter_turns=1, anchor=(2, 0, 0)),
    BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(0, 0, 1)),
    BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(6, 0, 1)),
]
MIXED = [  # one of each shape family, a chain among them, on a 2-wide footing
    BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(0, 0, 0)),
    BlockPlacement(block="2x8x2-o2-y-chain", yaw_quarter_turns=1, anchor=(0, 0, 0)),
    BlockPlacement(block="3x2x2-o2-x", yaw_quarter_turns=0, anchor=(0, 3, 0)),
]


def cells(blocks: list[BlockPlacement]) -> set[tuple[int, int, int]]:
    return {tuple(c) for b in blocks for c in block_cells(b).tolist()}  # type: ignore[misc]


def handoff(**change: object) -> Handoff:
    base = dict(
        name="wall",
        catalog=["2x2", "2x4", "2x4x2-o2-y"],
        pitch_m=PITCH_M,
        cells=np.array(sorted(cells(WALL)), dtype=np.int32),
        blocks=WALL,
        robots=2,
    )
    base.update(change)
    return Handoff(**base)  # type: ignore[arg-type]


def test_a_handoff_is_decoded_with_its_order_unchanged() -> None:
    decoded = decode_handoff(handoff(certified=True))
    assert decoded.blocks == tuple(WALL) and decoded.certified and decoded.robots == 2
    assert decoded.cells == cells(WALL) and len(decoded.cells) == 32


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"pitch_m": 0.05}, "pitch_m"),
        ({"catalog": ["2x2", "2x4"]}, "blocks"),
        ({"blocks": WALL[:3]}, "blocks"),  # a cell of the target left unfilled
        ({"blocks": [*WALL, WALL[0]]}, "blocks"),  # a cell filled twice
        (
            {
                "blocks": [
                    *WALL[:3],
                    BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(6, 0, 2)),
                ]
            },
            "blocks",
        ),
        ({"supports": [WALL[0]]}, "supports"),
    ],
)
def test_a_handoff_that_is_not_the_certified_structure_is_refused(
    change: dict[str, object], field: str
) -> None:
    with pytest.raises(SceneError) as err:
        decode_handoff(handoff(**change))
    assert err.value.field == field and err.value.code == "bad_scene"


def test_cells_that_are_not_n_by_3_are_refused_by_the_contract_itself() -> None:
    with pytest.raises(ValidationError, match=r"\(n, 3\)"):
        handoff(cells=np.zeros((4, 2), dtype=np.int32))


@pytest.mark.parametrize("yaw", [0, 1, 2, 3])
def test_a_pose_turns_and_moves_every_block_rigidly(yaw: int) -> None:
    posed = pose_blocks(MIXED, Pose(offset_cells=(10, 20), yaw_quarter_turns=yaw))
    before = np.array(sorted(cells(MIXED)))
    after = np.array(sorted(cells(posed)))
    assert len(after) == len(before)
    assert after[:, 0].min() == 10 and after[:, 1].min() == 20 and after[:, 2].min() == 0
    turned = before.copy()
    for _ in range(yaw):  # the same cells, turned as the catalog turns: (x, y) -> (-y, x)
        turned = np.stack([-turned[:, 1], turned[:, 0], turned[:, 2]], axis=1)
    turned = turned - turned.min(axis=0) + np.array([10, 20, 0])
    assert {tuple(c) for c in turned.tolist()} == cells(posed)
    assert [b.block for b in posed] == [b.block for b in MIXED]  # order and blocks kept
    assert [b.yaw_quarter_turns for b in posed] == [(b.yaw_quarter_turns + yaw) % 4 for b in MIXED]


def test_four_quarter_turns_are_the_identity() -> None:
    posed = MIXED
    for _ in range(4):
        posed = pose_blocks(posed, Pose(yaw_quarter_turns=1))
    assert posed == MIXED


def scene(*structures: SceneStructure) -> VillageScene:
    return VillageScene(name="village", structures=list(structures))


def test_a_village_duplicates_structures_and_namespaces_robots() -> None:
    wall = SceneStructure(
        id="wall", name="wall", blocks=WALL, robots=2,
        poses=[Pose(), Pose(offset_cells=(20, 0)), Pose(offset_cells=(0, 20), yaw_quarter_turns=1)],
    )  # fmt: skip
    bench = SceneStructure(
        id="bench", name="bench", blocks=MIXED, poses=[Pose(offset_cells=(40, 40))]
    )
    layout = merge_scene(scene(wall, bench))
    assert [s.copy_id for s in layout.structures] == ["wall-1", "wall-2", "wall-3", "bench"]
    assert layout.robots == ("wall-1:0", "wall-1:1", "wall-2:0", "wall-2:1", "wall-3:0",
                             "wall-3:1", "bench:0")  # fmt: skip
    assert robot_id("bench", 0) == "bench:0"
    assert layout.n_placements == 3 * len(WALL) + len(MIXED)
    every = [c for s in layout.structures for c in s.cells]
    assert len(every) == len(set(every)) == 3 * 32 + len(cells(MIXED))


def test_structures_that_overlap_or_crowd_each_other_are_refused() -> None:
    a = SceneStructure(id="a", name="a", blocks=WALL)
    on_top = SceneStructure(id="b", name="b", blocks=WALL, poses=[Pose(offset_cells=(4, 0))])
    with pytest.raises(SceneError, match="b overlaps a"):
        merge_scene(scene(a, on_top))
    near = SceneStructure(id="b", name="b", blocks=WALL, poses=[Pose(offset_cells=(0, 4))])
    with pytest.raises(SceneError, match="stands 2 cells from a"):
        merge_scene(scene(a, near))
    far = SceneStructure(id="b", name="b", blocks=WALL, poses=[Pose(offset_cells=(0, 6))])
    assert len(merge_scene(scene(a, far)).structures) == 2
    with pytest.raises(SceneError, match="unique"):
        merge_scene(scene(a, a))


def test_a_feed_names_robots_of_its_structure_once() -> None:
    ok = SceneStructure(id="a", name="a", blocks=WALL, robots=3,
                        feeds=[Feed(robots=[0, 2], capacity=1)])  # fmt: skip
    (placed,) = merge_scene(scene(ok)).structures
    assert placed.feeds == (((0, 2), 1),)
    for feeds in ([Feed(robots=[3])], [Feed(robots=[0]), Feed(robots=[0, 1])]):
        bad = SceneStructure(id="a", name="a", blocks=WALL, robots=3, feeds=feeds)
        with pytest.raises(SceneError) as err:
            merge_scene(scene(bad))
        assert err.value.field == "feeds"
