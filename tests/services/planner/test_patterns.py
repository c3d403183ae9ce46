"""Block patterns (§3.2.2): greedy layer cover and the staggered HiGHS MIP, on real solves."""

from __future__ import annotations

from typing import Final

import numpy as np
import pytest
from numpy.typing import NDArray

from proto.catalog import CATALOG_NAMES
from proto.messages import BlockPlacement
from services.planner.patterns import (
    SINGLE_COURSE_BLOCKS,
    PatternResult,
    aligned_joints,
    blocks_of,
    greedy_layers,
    placement_cells,
    staggered_ilp,
)
from services.stability.equilibrium import analyse
from services.stability.types import Block, StabilitySettings
from services.voxeliser.structures import structure_mesh
from services.voxeliser.voxelise import voxelise

SOLVE_S: Final[float] = 20.0
"""Time limit of the small solves: far more than they need (all prove optimality in < 2 s)."""


TIGHT_LIMIT_S: Final[float] = 5.0
"""A limit the covered shelter's MIP (1,536 cells) hits: its gap is still open after 20 s."""


def box(nx: int, ny: int, nz: int, x0: int = 0, y0: int = 0, z0: int = 0) -> NDArray[np.int64]:
    """(nx*ny*nz, 3) int64 cells of a box with min corner (x0, y0, z0)."""
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1)
    return g.reshape(-1, 3).astype(np.int64) + np.array([x0, y0, z0], dtype=np.int64)


def as_set(cells: NDArray[np.int64]) -> set[tuple[int, int, int]]:
    return {(int(c[0]), int(c[1]), int(c[2])) for c in cells}


def covered(result: PatternResult) -> list[tuple[int, int, int]]:
    """Every cell of every placement, with repeats."""
    return [c for _, cells in blocks_of(result) for c in as_set(cells)]


def assert_partition(result: PatternResult, target: NDArray[np.int64]) -> None:
    """Placements and untileable cells cover the target, each cell exactly once, nothing else."""
    cells = covered(result)
    assert len(cells) == len(set(cells)), "a cell is covered twice"
    assert set(cells).isdisjoint(as_set(result.untileable))
    assert set(cells) | as_set(result.untileable) == as_set(target)
    assert all(p.block in CATALOG_NAMES for p in result.placements)


WALL: Final[NDArray[np.int64]] = box(8, 2, 4)
"""A wall 8 long (x), 2 thick (y), 4 high."""

L_SLABS: Final[NDArray[np.int64]] = np.concatenate([box(6, 2, 3), box(2, 4, 3, y0=2)])
"""An L of three layers: a 6x2 leg and a 2x4 leg."""

SHAPES: Final[dict[str, NDArray[np.int64]]] = {
    "wall": WALL,
    "L": L_SLABS,
    "box": box(6, 6, 3),
    "simple-bench": voxelise(structure_mesh("simple-bench")).cells.astype(np.int64),
}


@pytest.mark.parametrize("name", list(SHAPES))
def test_ilp_is_an_exact_cover(name: str) -> None:
    target = SHAPES[name]
    result = staggered_ilp(target, time_limit_s=SOLVE_S)
    assert result.untileable.shape == (0, 3)
    assert_partition(result, target)
    assert len(covered(result)) == target.shape[0]
    assert result.strategy == "ilp"
    assert result.status == "Optimal"
    assert result.mip_gap is not None and result.mip_gap <= 1e-4


@pytest.mark.parametrize("name", list(SHAPES))
def test_greedy_is_an_exact_cover_where_it_can(name: str) -> None:
    target = SHAPES[name]
    result = greedy_layers(target)
    assert_partition(result, target)
    assert result.untileable.shape == (0, 3)
    assert result.status == "complete" and result.mip_gap is None
    assert {p.block for p in result.placements} <= set(SINGLE_COURSE_BLOCKS)


def test_greedy_is_deterministic_and_tiles_every_layer_alike() -> None:
    a, b = greedy_layers(WALL), greedy_layers(WALL[::-1])
    assert a.placements == b.placements
    layers: dict[int, set[tuple[str, int, int, int]]] = {}
    for p in a.placements:
        layers.setdefault(p.anchor[2], set()).add((p.block, p.yaw_quarter_turns, *p.anchor[:2]))
    assert len(layers) == 4 and all(t == layers[0] for t in layers.values())


def test_ilp_staggers_the_seams_greedy_aligns() -> None:
    greedy = greedy_layers(WALL)
    ilp = staggered_ilp(WALL, time_limit_s=SOLVE_S, blocks=SINGLE_COURSE_BLOCKS)
    # Greedy: two 4x2 blocks per layer, seam at x = 3|4 on both rows, aligned in 3 layer pairs.
    assert greedy.aligned_joints == 2 * 3
    assert aligned_joints(greedy.placements) == greedy.aligned_joints
    assert ilp.aligned_joints == 0
    assert greedy.aligned_joints > ilp.aligned_joints
    assert_partition(ilp, WALL)


def test_ilp_with_two_course_blocks_staggers_too() -> None:
    ilp = staggered_ilp(WALL, time_limit_s=SOLVE_S)
    assert_partition(ilp, WALL)
    assert ilp.untileable.shape == (0, 3)
    assert ilp.aligned_joints == 0


def test_odd_area_layer_leaves_one_cell_untileable() -> None:
    # Layer 1 is 5x5, odd: four 2x3 blocks in a pinwheel cover all but its centre.
    target = np.concatenate([box(6, 6, 1), box(5, 5, 1, z0=1)])
    ilp = staggered_ilp(target, time_limit_s=SOLVE_S)
    assert_partition(ilp, target)
    assert ilp.status == "Optimal"
    assert ilp.untileable.shape == (1, 3)
    assert ilp.untileable[0, 2] == 1  # the odd layer's, and only one
    greedy = greedy_layers(target)
    assert_partition(greedy, target)
    assert greedy.status == "partial"
    assert greedy.untileable.shape[0] >= 1 and set(greedy.untileable[:, 2].tolist()) == {1}


def test_three_by_three_layer_loses_a_one_cell_ribbon() -> None:
    # Every block is two cells wide, so a 3x3 layer holds at most one 2x3: 3 cells are left.
    target = np.concatenate([box(4, 4, 1), box(3, 3, 1, z0=1)])
    ilp = staggered_ilp(target, time_limit_s=SOLVE_S)
    assert_partition(ilp, target)
    assert ilp.untileable.shape == (3, 3)
    assert set(ilp.untileable[:, 2].tolist()) == {1}


def test_one_cell_ribbon_is_untileable() -> None:
    ribbon = box(4, 1, 1, z0=1)  # one cell wide, on top of a 4x4 slab
    target = np.concatenate([box(4, 4, 1), ribbon])
    for result in (greedy_layers(target), staggered_ilp(target, time_limit_s=SOLVE_S)):
        assert_partition(result, target)
        assert as_set(result.untileable) == as_set(ribbon)


def test_nothing_coverable() -> None:
    target = box(1, 5, 2)
    for result in (greedy_layers(target), staggered_ilp(target, time_limit_s=SOLVE_S)):
        assert result.placements == ()
        assert as_set(result.untileable) == as_set(target)


def test_time_limit_returns_an_incumbent_with_its_gap() -> None:
    target = voxelise(structure_mesh("covered-shelter")).cells.astype(np.int64)
    result = staggered_ilp(target, time_limit_s=TIGHT_LIMIT_S)
    assert result.status == "Time limit reached"
    assert result.mip_gap is not None and 0.0 < result.mip_gap <= 1.0
    assert_partition(result, target)
    assert result.untileable.shape == (0, 3)
    # The incumbent is at least greedy's (HiGHS starts from it).
    assert result.aligned_joints <= greedy_layers(target).aligned_joints


def test_empty_target() -> None:
    empty = np.zeros((0, 3), dtype=np.int64)
    for result in (greedy_layers(empty), staggered_ilp(empty, time_limit_s=SOLVE_S)):
        assert result.placements == () and result.untileable.shape == (0, 3)
        assert result.aligned_joints == 0


@pytest.mark.parametrize("name", ["2x3x2-o1-xy", "2x4x2-o2-y", "3x2x2-o2-x", "2x2x2-o1"])
@pytest.mark.parametrize("q", [0, 1, 2, 3])
def test_a_lone_two_course_block_is_found(name: str, q: int) -> None:
    placement = BlockPlacement(block=name, yaw_quarter_turns=q, anchor=(1, 2, 3))
    target = placement_cells(placement)
    result = staggered_ilp(target, time_limit_s=SOLVE_S, blocks=(name,))
    assert result.untileable.shape == (0, 3)
    assert len(result.placements) == 1
    assert as_set(placement_cells(result.placements[0])) == as_set(target)


def unstable_voxels(result: PatternResult) -> int:
    """Cells of the blocks the stability analysis rejects at T_snap = 40 N."""
    blocks = [Block(f"{i}:{n}", c) for i, (n, c) in enumerate(blocks_of(result))]
    report = analyse(blocks, settings=StabilitySettings(t_snap_n=40.0))
    size = {b.block_id: int(b.cells.shape[0]) for b in blocks}
    return sum(size[v.block_id] for v in report.failing)


def test_staggered_simple_bench_stands_where_greedy_does_not() -> None:
    target = SHAPES["simple-bench"]
    assert unstable_voxels(greedy_layers(target)) > 0
    assert unstable_voxels(staggered_ilp(target, time_limit_s=SOLVE_S)) == 0
