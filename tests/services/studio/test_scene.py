"""The studio's drawing arrays: box geometry, cell centres, verdict colours, build reveal, and
the inspector's text, on hand-made verdicts (no services)."""

from __future__ import annotations

import numpy as np
import pytest

from deploy.pictures import VERDICT_MAGENTA
from proto.lattice import PITCH_M
from proto.messages import BlockPlacement, Structure, VoxelGrid
from proto.stability import AnalyseReply, BlockVerdict, ConnectionUse
from proto.twin import FootState, StanceState
from services.studio.scene import (
    BLOCK_SHADES,
    BOX_FILL,
    BOXES_PER_ROBOT,
    FOOT_PAD_HEIGHT,
    LOADED_RGB,
    PAD_RGB,
    ROBOT_PALETTE,
    SUPPORT_COLOUR,
    block_order_steps,
    box_mesh,
    cell_centres_m,
    event_blocks,
    event_steps,
    focus_block,
    footprint_pads,
    inspector_markdown,
    most_used_connection,
    next_copy_offset,
    placed_scales,
    robot_boxes,
    robot_colours,
    stances_at,
    structure_blocks,
    verdict_blocks,
    verdict_colours,
    with_placed_extras,
)


def _verdict(
    block_id: str, cells: list[tuple[int, int, int]], status: str, score: float
) -> BlockVerdict:
    return BlockVerdict(
        block_id=block_id,
        status=status,
        score=score,
        residual_n=0.0 if status == "stable" else 1.5,
        max_tension_n=3.0,
        compression_n=2.0,
        cells=np.array(cells, dtype=np.int32),
    )


def _reply(blocks: list[BlockVerdict], connections: list[ConnectionUse]) -> AnalyseReply:
    return AnalyseReply(
        stable=all(b.status == "stable" for b in blocks),
        failing=[b.block_id for b in blocks if b.status != "stable"],
        blocks=blocks,
        connections=connections,
        objective=0.0,
        solve_s=0.0,
        build_s=0.0,
        rows=0,
        cols=0,
        nonzeros=0,
        iterations=0,
        solver_status="optimal",
    )


def _use(block_id: str, other: str | None, used_n: float) -> ConnectionUse:
    return ConnectionUse(
        block_id=block_id,
        other=other,
        kind="ground" if other is None else "snap",
        axis="z",
        used_n=used_n,
        capacity_n=40.0,
        utilisation=used_n / 40.0,
    )


def test_box_faces_point_outwards_and_box_leaves_a_seam() -> None:
    vertices, faces = box_mesh(PITCH_M)
    assert vertices.shape == (8, 3) and faces.shape == (12, 3)
    assert np.allclose(np.ptp(vertices, axis=0), BOX_FILL * PITCH_M)
    tri = vertices[faces].astype(np.float64)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    centroids = tri.mean(axis=1)
    assert np.all(np.sum(normals * centroids, axis=1) > 0)  # the origin is inside


def test_cell_centres_follow_the_grid_convention() -> None:
    centres = cell_centres_m(np.array([[0, 0, 0], [2, 1, 3]]), (1.0, 0.0, -0.5), PITCH_M)
    assert centres.dtype == np.float32
    half = PITCH_M / 2
    np.testing.assert_allclose(centres[0], [1.0 + half, half, -0.5 + half], atol=1e-6)
    step = [2 * PITCH_M, PITCH_M, 3 * PITCH_M]
    np.testing.assert_allclose(centres[1] - centres[0], step, atol=1e-6)


def test_failing_blocks_are_magenta_and_standing_ones_on_the_ramp() -> None:
    reply = _reply(
        [
            _verdict("0:2x1", [(0, 0, 0), (1, 0, 0)], "stable", 0.0),
            _verdict("1:1x1", [(0, 0, 1)], "residual", 1.0),
        ],
        [],
    )
    blocks = verdict_blocks(reply)
    colours = verdict_colours(blocks, reply)
    assert colours.shape == (3, 3) and colours.dtype == np.uint8
    magenta = np.rint(np.array(VERDICT_MAGENTA) * BLOCK_SHADES[1]).astype(np.uint8)
    assert tuple(colours[2]) == tuple(magenta)  # block 1: its shade of magenta
    assert tuple(colours[0]) == tuple(colours[1]) and colours[0, 1] > colours[0, 0]  # green
    other = _reply([_verdict("9:1x1", [(5, 5, 5)], "stable", 0.0)], [])
    assert np.all(verdict_colours(blocks, other)[:2] == LOADED_RGB)  # not named: neutral


def test_a_plan_reveals_its_blocks_in_order() -> None:
    grid = VoxelGrid(
        origin_m=(0.0, 0.0, 0.0), pitch_m=PITCH_M, shape=(2, 4, 2), cells=np.zeros((0, 3))
    )
    structure = Structure(
        name="t",
        grid=grid,
        blocks=[
            BlockPlacement(block="2x4", yaw_quarter_turns=0, anchor=(0, 0, 0)),
            BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(0, 0, 1)),
        ],
    )
    blocks = structure_blocks(structure)
    assert blocks.block_ids == ("0:2x4", "1:2x2")
    assert len(blocks.cells) == 12
    steps = block_order_steps(blocks)
    assert placed_scales(blocks, steps, 0).sum() == 0
    assert placed_scales(blocks, steps, 1).sum() == 8
    assert np.all(placed_scales(blocks, steps, 2) == 1.0)
    # a robot build: walk, place the 2x4 in two halves, walk, place the 2x2
    first = blocks.cells[blocks.block_of_cell == 0]
    placed = [np.zeros((0, 3)), first[:4], first[4:], np.zeros((0, 3)), np.zeros((0, 3))]
    assert event_steps(blocks, placed).tolist() == [3, 6]  # the 2x2 is never placed
    placed[4] = blocks.cells[blocks.block_of_cell == 1]
    assert event_steps(blocks, placed).tolist() == [3, 5]
    placed[3] = np.array([[-2, 0, 0], [-1, 0, 0]])  # a climb plate, no planned block's
    grown = with_placed_extras(blocks, placed)
    assert grown.block_ids == ("0:2x4", "1:2x2", "plate:3")
    assert event_steps(grown, placed).tolist() == [3, 5, 4]


def _stance(i: int, h: int = 0) -> StanceState:
    feet = [FootState(i=i, j=0, h_half_voxels=h, yaw_quarter_turns=0) for i in (i, i + 1)]
    return StanceState(feet=feet, heading_quarter_turns=0, moving=0)


def test_robots_stand_where_the_timeline_left_them() -> None:
    stances = [_stance(0), _stance(5), _stance(1), _stance(2)]
    robots = [0, 1, 0, 0]
    assert stances_at(stances, robots, 2, 0) == [_stance(0), _stance(5)]  # first known stances
    assert stances_at(stances, robots, 2, 3) == [_stance(1), _stance(5)]
    assert stances_at(stances, robots, 2, 4) == [_stance(2), _stance(5)]
    positions, scales, colours = robot_boxes([_stance(0, h=4)], (0.0, 0.0, 0.0), PITCH_M)
    assert positions.shape == scales.shape == colours.shape == (BOXES_PER_ROBOT, 3)
    pads = positions[:4]
    assert np.allclose(pads[:, 2], 2 * PITCH_M + FOOT_PAD_HEIGHT * PITCH_M / 2, atol=1e-6)
    assert np.allclose(positions[4, :2], pads[:, :2].mean(axis=0), atol=1e-6)  # body between
    assert positions[4, 2] > pads[:, 2].max()


def test_the_inspector_opens_on_the_first_failing_block_with_its_margin() -> None:
    reply = _reply(
        [
            _verdict("0:2x1", [(0, 0, 0)], "stable", 0.4),
            _verdict("1:2x1", [(0, 0, 1)], "snap_over_capacity", 1.0),
        ],
        [_use("1:2x1", "0:2x1", 30.0), _use("0:2x1", None, 10.0)],
    )
    focus = focus_block(reply)
    assert focus is not None and focus.block_id == "1:2x1"
    assert most_used_connection(reply, "0:2x1") == _use("1:2x1", "0:2x1", 30.0)
    text = inspector_markdown(reply, focus, 40.0)
    assert "snap_over_capacity" in text and "score 1.00" in text
    assert "30.00 of 40.00 N (75%)" in text and "margin 10.00 N" in text
    assert "`0:2x1`" in text


def test_a_standing_structure_focuses_its_highest_score() -> None:
    reply = _reply(
        [_verdict("0:a", [(0, 0, 0)], "stable", 0.2), _verdict("1:b", [(1, 0, 0)], "stable", 0.7)],
        [],
    )
    focus = focus_block(reply)
    assert focus is not None and focus.block_id == "1:b"
    assert "no connection carries load" in inspector_markdown(reply, focus, 8.0)


def test_event_blocks_are_one_block_per_placing_event_at_its_step() -> None:
    empty = np.zeros((0, 3), dtype=np.int32)
    cells = [empty, np.array([[0, 0, 0], [1, 0, 0]]), empty, np.array([[5, 5, 0]]), empty]
    blocks, steps = event_blocks(cells)
    assert blocks.block_ids == ("e1", "e3")
    assert steps.tolist() == [2, 4]
    assert blocks.cells.tolist() == [[0, 0, 0], [1, 0, 0], [5, 5, 0]]
    assert blocks.block_of_cell.tolist() == [0, 0, 1]
    assert placed_scales(blocks, steps, 3).tolist() == [1.0, 1.0, 0.0]
    none, no_steps = event_blocks([empty, empty])
    assert none.n_blocks == 0 and len(none.cells) == 0 and no_steps.tolist() == []


def test_standing_blocks_come_last_and_stand_from_step_zero_in_the_support_colour() -> None:
    pedestal = np.array([[0, 0, 0], [0, 1, 0]])
    blocks, steps = event_blocks([np.zeros((0, 3)), np.array([[3, 0, 0]])], [pedestal])
    assert blocks.block_ids == ("e1", "p0") and steps.tolist() == [2, 0]
    assert placed_scales(blocks, steps, 0).tolist() == [0.0, 1.0, 1.0]  # there before any move
    colours = robot_colours(blocks, [0, -1])
    support = np.rint(np.asarray(SUPPORT_COLOUR) * BLOCK_SHADES[1])
    assert colours[1:].tolist() == [support.tolist(), support.tolist()]


def test_robot_colours_follow_the_palette_and_its_shades() -> None:
    blocks, _ = event_blocks([np.array([[0, 0, 0]]), np.array([[1, 0, 0], [2, 0, 0]])])
    colours = robot_colours(blocks, [1, 11])  # robot 11 wraps onto robot 1's colour
    first = np.rint(np.asarray(ROBOT_PALETTE[1]) * BLOCK_SHADES[0])
    second = np.rint(np.asarray(ROBOT_PALETTE[1]) * BLOCK_SHADES[1])
    assert colours.dtype == np.uint8 and colours.shape == (3, 3)
    assert colours.tolist() == [first.tolist(), second.tolist(), second.tolist()]


def test_a_duplicated_copy_goes_past_every_other_by_the_gap() -> None:
    assert next_copy_offset([], 5) == (0, 0)
    assert next_copy_offset([(0, 2, 9, 4)], 5) == (15, 2)
    assert next_copy_offset([(0, 0, 9, 4), (15, 0, 19, 9), (3, 20, 12, 30)], 4) == (24, 0)


def test_footprint_pads_cover_each_footprint_on_the_ground() -> None:
    positions, scales, colours = footprint_pads(
        [(0, 0, 9, 3), (15, 0, 18, 9)], (0.0, 0.0, 0.0), 0.1
    )
    assert positions.shape == scales.shape == colours.shape == (2, 3)
    assert positions[0].tolist() == pytest.approx([0.5, 0.2, FOOT_PAD_HEIGHT * 0.1 / 2])
    # the unit box is BOX_FILL a pitch: a scale of n / BOX_FILL spans n cells exactly
    assert (scales[1, :2] * BOX_FILL).tolist() == pytest.approx([4.0, 10.0])
    assert colours.tolist() == [list(PAD_RGB)] * 2
