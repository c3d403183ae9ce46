"""Block catalog: Table D.1 counts, Table D.2 members, naming rule and exact rotations."""

from __future__ import annotations

import numpy as np
import pytest

from proto.catalog import (
    CATALOG_NAMES,
    INTERFACE_CATALOG_NAMES,
    PLANNER_BLOCK_NAMES,
    BlockNameError,
    block,
    catalog,
    member_placements,
    parse_block_name,
    placement_cells,
    planner_blocks,
    rotate_offsets,
)

TABLE_D1_CELLS = {
    "2x2": 4,
    "2x3": 6,
    "2x4": 8,
    "2x2x2": 8,
    "2x3x2": 12,
    "2x4x2": 16,
    "2x2x2-o1": 8,
    "2x3x2-o1-x": 12,
    "2x3x2-o1-y": 12,
    "2x3x2-o2-y": 12,
    "2x4x2-o1-x": 16,
    "2x4x2-o1-y": 16,
    "2x4x2-o2-y": 16,
    "2x2x2-o1-xy": 8,
    "2x3x2-o1-xy": 12,
    "2x4x2-o1-xy": 16,
    "3x2x2-o2-x": 12,
}


def test_table_d1_has_17_blocks_with_their_cell_counts() -> None:
    assert len(CATALOG_NAMES) == 17
    assert len(INTERFACE_CATALOG_NAMES) == 16
    assert {b.name: b.n_cells for b in catalog()} == TABLE_D1_CELLS


def test_table_d2_planner_set() -> None:
    blocks = planner_blocks()
    assert [b.name for b in blocks] == list(PLANNER_BLOCK_NAMES)
    assert [b.n_cells for b in blocks] == [8, 6, 4, 16, 32, 48, 12]
    chain = block("2x8x2-o2-y-chain")
    assert [m[0] for m in chain.members] == ["2x4x2-o2-y", "2x4x2-o2-y"]
    # lower course spans y 0..7, upper course y 2..9: the members' seams alternate
    assert set(chain.course(0)[:, 1]) == set(range(8))
    assert set(chain.course(1)[:, 1]) == set(range(2, 10))
    assert len(block("2x12x2-o2-y-chain").members) == 3


def test_stagger_offsets_follow_the_name() -> None:
    b = block("2x3x2-o2-y")
    assert b.courses == 2
    lower, upper = b.course(0), b.course(1)
    assert np.array_equal(upper - [0, 2], lower)
    xy = block("2x2x2-o1-xy")
    assert np.array_equal(xy.course(1) - [1, 1], xy.course(0))
    assert block("3x2x2-o2-x").size_cells() == (5, 2, 2)
    assert (block("2x2x2-o1").course(1) - [1, 0]).tolist() == block("2x2x2-o1").course(0).tolist()


@pytest.mark.parametrize("name", [*CATALOG_NAMES, *PLANNER_BLOCK_NAMES])
def test_rotations_are_exact(name: str) -> None:
    b = block(name)
    turns = b.orientations()
    assert len(turns) == 4
    for q, offsets in enumerate(turns):
        assert offsets.dtype == np.int64
        assert offsets.shape == b.offsets.shape
        assert offsets.min(axis=0).tolist() == [0, 0, 0]
        # courses never change under yaw; footprint swaps on odd turns
        assert np.array_equal(np.sort(offsets[:, 2]), np.sort(b.offsets[:, 2]))
        sx, sy, sz = b.size_cells()
        ext = (offsets.max(axis=0) + 1).tolist()
        assert ext == ([sx, sy, sz] if q % 2 == 0 else [sy, sx, sz])
    assert np.array_equal(rotate_offsets(turns[1], 3), b.offsets)
    assert np.array_equal(rotate_offsets(turns[2], 2), b.offsets)


def test_distinct_orientations() -> None:
    assert block("2x2").distinct_orientations() == (0,)
    assert block("2x4").distinct_orientations() == (0, 1)
    assert len(block("2x4x2-o2-y").distinct_orientations()) == 4


@pytest.mark.parametrize("bad", ["", "2x", "2x4-o1", "2x4x2-o1", "0x2", "2x5x2-o2-y-chain", "a"])
def test_bad_names_are_rejected(bad: str) -> None:
    with pytest.raises(BlockNameError):
        parse_block_name(bad)


@pytest.mark.parametrize("yaw", [0, 1, 2, 3])
@pytest.mark.parametrize("name", ["2x8x2-o2-y-chain", "2x12x2-o2-y-chain"])
def test_a_chains_member_placements_tile_it(name: str, yaw: int) -> None:
    """The members a robot places for a chain are Table D.1 blocks that tile the chain."""
    members = member_placements(name, yaw, (3, 5, 2))
    assert {m for m, _, _ in members} == {"2x4x2-o2-y"} and {y for _, y, _ in members} == {yaw}
    got = [tuple(c) for m, y, a in members for c in placement_cells(m, y, a).tolist()]
    want = {tuple(c) for c in placement_cells(name, yaw, (3, 5, 2)).tolist()}
    assert len(got) == len(set(got)) and set(got) == want
    assert member_placements("2x4", yaw, (1, 2, 3)) == [("2x4", yaw, (1, 2, 3))]
