"""Placement tables: every target-valid placement of the Table D.2 blocks in one workspace.

The policy chooses among the rows of one table (§3.3.4, action-space reduction): each row is a
block of Table D.2 in one yaw orientation at one anchor, with every cell inside the workspace
and inside the target. The table is built once per target, vectorised over anchors.

Workspace arrays are indexed ``[x, y, z]`` (the grid convention of ``proto.lattice``) and a
cell's linear index is ``(x * W + y) * W + z`` for a workspace of W cells a side.

The funnel of Fig. 6.3 counts placements the thesis's way: "one for every cell against every
block type in every orientation", with two orientations for a single-course block and four for
a two-course one, so 4,096 cells x 22 = 90,112 in a 16^3 workspace and 49,860 in bounds. The
table itself keeps one row per distinct cell set (a 2x2 turned a quarter is the same block), so
``on_target`` in the funnel is the table's size.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Final

import numpy as np
from numpy.typing import NDArray

from proto.catalog import PLANNER_BLOCK_NAMES, Block, block

WORKSPACE_CELLS: Final[int] = 16
"""Cells along each side of one planner workspace (a 16^3 patch, §3.3.4)."""

MAX_BLOCK_CELLS: Final[int] = 48
"""Cells of the largest Table D.2 block, the triple stagger 2x12x2-o2-y-chain (3 x 16)."""

STAGGER_ROLE: Final[dict[str, str]] = {
    "2x4": "flat",
    "2x3": "flat",
    "2x2": "flat",
    "2x4x2-o2-y": "single",
    "2x8x2-o2-y-chain": "chained",
    "2x12x2-o2-y-chain": "triple",
    "3x2x2-o2-x": "single",
}
"""Table D.2's role of each block, as the reward's stagger terms (Table B.2) read it."""


def thesis_orientations(b: Block) -> int:
    """Orientations the funnel of Fig. 6.3 counts per block: 2 single-course, 4 two-course."""
    return 2 if b.courses == 1 else 4


@dataclass(frozen=True)
class Funnel:
    """The action-space funnel of Fig. 6.3 for one workspace and target (placement counts)."""

    conceivable: int
    in_bounds: int
    on_target: int


@dataclass(frozen=True)
class PlacementTable:
    """The target-valid placements of one workspace.

    block_ids: (n,) int64 Table D.2 ids. yaws: (n,) int64 quarter turns. anchors: (n, 3) int64
    minimum corners (x, y, z). cells: (n, MAX_BLOCK_CELLS) int64 linear cell indices, padded
    with -1 after the first n_cells[i]. n_cells: (n,) int64.
    """

    size: int
    block_ids: NDArray[np.int64]
    yaws: NDArray[np.int64]
    anchors: NDArray[np.int64]
    cells: NDArray[np.int64]
    n_cells: NDArray[np.int64]
    funnel: Funnel

    def __len__(self) -> int:
        return int(self.block_ids.shape[0])

    def cells_xyz(self, i: int) -> NDArray[np.int64]:
        """(n_cells, 3) int64 cells (x, y, z) of placement ``i``."""
        return unravel(self.cells[i, : self.n_cells[i]], self.size)

    def block_name(self, i: int) -> str:
        return PLANNER_BLOCK_NAMES[int(self.block_ids[i])]

    @cached_property
    def _by_cells(self) -> dict[bytes, int]:
        return {np.sort(self.cells[i, : self.n_cells[i]]).tobytes(): i for i in range(len(self))}

    def without(self, rows: NDArray[np.int64]) -> PlacementTable:
        """The table less ``rows`` (placements the buildability checker has ruled out)."""
        keep = np.ones(len(self), dtype=bool)
        keep[np.asarray(rows, dtype=np.int64)] = False
        return PlacementTable(
            size=self.size,
            block_ids=self.block_ids[keep],
            yaws=self.yaws[keep],
            anchors=self.anchors[keep],
            cells=self.cells[keep],
            n_cells=self.n_cells[keep],
            funnel=Funnel(self.funnel.conceivable, self.funnel.in_bounds, int(keep.sum())),
        )

    def index_of(self, cells_xyz: NDArray[np.int64]) -> int | None:
        """The row whose cell set is exactly ``cells_xyz`` ((k, 3) cells), or None."""
        linear = np.sort(ravel(np.asarray(cells_xyz, dtype=np.int64), self.size))
        return self._by_cells.get(linear.tobytes())


def ravel(cells_xyz: NDArray[np.int64], size: int = WORKSPACE_CELLS) -> NDArray[np.int64]:
    """(k, 3) cells to (k,) linear indices ``(x * size + y) * size + z``."""
    c = np.asarray(cells_xyz, dtype=np.int64).reshape(-1, 3)
    out: NDArray[np.int64] = (c[:, 0] * size + c[:, 1]) * size + c[:, 2]
    return out


def unravel(linear: NDArray[np.int64], size: int = WORKSPACE_CELLS) -> NDArray[np.int64]:
    """(k,) linear indices to (k, 3) cells (x, y, z)."""
    lin = np.asarray(linear, dtype=np.int64)
    out: NDArray[np.int64] = np.stack(
        [lin // (size * size), (lin // size) % size, lin % size], axis=1
    )
    return out


def _fits(allowed: NDArray[np.bool_], offsets: NDArray[np.int64]) -> NDArray[np.bool_]:
    """(ax, ay, az) bool over in-bounds anchors: every cell anchor + offset is allowed."""
    ext = offsets.max(axis=0) + 1
    shape = tuple(int(s) - int(e) + 1 for s, e in zip(allowed.shape, ext, strict=True))
    if min(shape) <= 0:
        return np.zeros((0, 0, 0), dtype=bool)
    ok = np.ones(shape, dtype=bool)
    for dx, dy, dz in offsets:
        ok &= allowed[dx : dx + shape[0], dy : dy + shape[1], dz : dz + shape[2]]
    return ok


def placement_table(
    allowed: NDArray[np.bool_], block_names: tuple[str, ...] = PLANNER_BLOCK_NAMES
) -> PlacementTable:
    """Every placement of ``block_names`` lying entirely on ``allowed`` ((W, W, W) bool)."""
    allowed = np.asarray(allowed, dtype=bool)
    size = int(allowed.shape[0])
    if allowed.shape != (size, size, size):
        raise ValueError(f"a workspace is a cube of cells, not {allowed.shape}")
    ids: list[NDArray[np.int64]] = []
    yaws: list[NDArray[np.int64]] = []
    anchors: list[NDArray[np.int64]] = []
    cells: list[NDArray[np.int64]] = []
    counts: list[NDArray[np.int64]] = []
    conceivable = in_bounds = 0
    everywhere = np.ones_like(allowed)
    for name in block_names:
        b = block(name)
        block_id = PLANNER_BLOCK_NAMES.index(name)
        per_orientation_bounds: list[int] = []
        for q in b.distinct_orientations():
            offsets = b.rotated(q)
            per_orientation_bounds.append(int(_fits(everywhere, offsets).sum()))
            fit = np.argwhere(_fits(allowed, offsets)).astype(np.int64)
            if not len(fit):
                continue
            placed = fit[:, None, :] + offsets[None, :, :]
            linear = (placed[..., 0] * size + placed[..., 1]) * size + placed[..., 2]
            row = np.full((len(fit), MAX_BLOCK_CELLS), -1, dtype=np.int64)
            row[:, : offsets.shape[0]] = linear
            ids.append(np.full(len(fit), block_id, dtype=np.int64))
            yaws.append(np.full(len(fit), q, dtype=np.int64))
            anchors.append(fit)
            cells.append(row)
            counts.append(np.full(len(fit), offsets.shape[0], dtype=np.int64))
        n_orient = thesis_orientations(b)
        conceivable += size**3 * n_orient
        # in bounds, counted per thesis orientation: distinct ones repeat for symmetric blocks
        in_bounds += sum(
            per_orientation_bounds[k % len(per_orientation_bounds)] for k in range(n_orient)
        )
    if ids:
        table_cells = np.concatenate(cells)
        table = PlacementTable(
            size=size,
            block_ids=np.concatenate(ids),
            yaws=np.concatenate(yaws),
            anchors=np.concatenate(anchors),
            cells=table_cells,
            n_cells=np.concatenate(counts),
            funnel=Funnel(conceivable, in_bounds, int(table_cells.shape[0])),
        )
    else:
        empty = np.zeros(0, dtype=np.int64)
        table = PlacementTable(
            size=size,
            block_ids=empty,
            yaws=empty,
            anchors=np.zeros((0, 3), dtype=np.int64),
            cells=np.zeros((0, MAX_BLOCK_CELLS), dtype=np.int64),
            n_cells=empty,
            funnel=Funnel(conceivable, in_bounds, 0),
        )
    return table
