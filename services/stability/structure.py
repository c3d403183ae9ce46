"""Blocks as validated arrays, and which cells touch which: the topology the LP is built on.

``index_blocks`` checks the input (the only place that raises for a bad structure) and packs it
into flat arrays; ``topology`` finds, vectorised, every vertical interface between cells of
different blocks (and to the ground under layer 0) and every same-layer side contact between
different blocks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from services.stability.errors import (
    BadStructureError,
    BlockOutsideGridError,
    OverlappingBlocksError,
)
from services.stability.model import ConnectionModel
from services.stability.types import Block

GROUND: Final[int] = -1
"""Block index standing for the ground in ``Topology.iface_lower``."""

_MAX_KEY_SPAN: Final[int] = 2**62
"""Largest bounding-box volume (cells, padded) whose linear keys fit in int64."""


@dataclass(frozen=True)
class IndexedStructure:
    """Validated blocks as flat arrays.

    cells: (N, 3) int64 lattice indices, grouped by block in input order.
    owner: (N,) int64 block index of each cell. block_start: (B + 1,) int64 offsets of each
    block's cells. mass_kg: (B,) float64.
    """

    block_ids: tuple[str, ...]
    cells: NDArray[np.int64]
    owner: NDArray[np.int64]
    block_start: NDArray[np.int64]
    mass_kg: NDArray[np.float64]
    _origin: NDArray[np.int64]
    _dims: NDArray[np.int64]
    _sorted_keys: NDArray[np.int64]
    _sorted_index: NDArray[np.int64]

    @property
    def n_blocks(self) -> int:
        return len(self.block_ids)

    def _keys(self, cells: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        rel = cells - self._origin
        inside = np.all((rel >= 0) & (rel < self._dims), axis=1)
        rel = np.where(inside[:, None], rel, 0)
        keys = (rel[:, 0] * self._dims[1] + rel[:, 1]) * self._dims[2] + rel[:, 2]
        return keys.astype(np.int64), inside

    def lookup(self, cells: NDArray[np.int64]) -> NDArray[np.int64]:
        """(n,) int64: the index into ``cells`` of each queried (n, 3) cell, or -1 if empty."""
        query = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
        if self._sorted_keys.size == 0:
            return np.full(query.shape[0], -1, dtype=np.int64)
        keys, inside = self._keys(query)
        pos = np.searchsorted(self._sorted_keys, keys)
        pos = np.minimum(pos, self._sorted_keys.size - 1)
        hit = inside & (self._sorted_keys[pos] == keys)
        return np.where(hit, self._sorted_index[pos], -1).astype(np.int64)


def _block_cells(i: int, block: Block) -> NDArray[np.int64]:
    field = f"blocks[{i}].cells"
    raw = np.asarray(block.cells)
    if raw.ndim != 2 or raw.shape[1] != 3 or raw.shape[0] == 0:
        raise BadStructureError(
            f"block {block.block_id!r} has cells of shape {raw.shape}; expected (n, 3), n >= 1",
            field,
        )
    if not np.issubdtype(raw.dtype, np.integer):
        raise BadStructureError(
            f"block {block.block_id!r} has {raw.dtype} cells; lattice indices are integers", field
        )
    cells = raw.astype(np.int64)
    low = cells[:, 2] < 0
    if low.any():
        bad = tuple(int(v) for v in cells[int(np.argmax(low))])
        raise BlockOutsideGridError(
            f"block {block.block_id!r} has cell {bad} below the ground layer (k < 0)", field
        )
    if np.unique(cells, axis=0).shape[0] != cells.shape[0]:
        raise BadStructureError(f"block {block.block_id!r} lists a cell twice", field)
    return cells


def _block_mass(i: int, block: Block, model: ConnectionModel) -> float:
    field = f"blocks[{i}].mass_kg"
    if block.mass_kg is None:
        if model.cell_mass_kg is None:
            raise BadStructureError(
                f"block {block.block_id!r} gives no mass and the {model.name} model has no "
                "mass per cell",
                field,
            )
        return model.cell_mass_kg * int(np.asarray(block.cells).shape[0])
    mass = float(block.mass_kg)
    if not np.isfinite(mass) or mass <= 0.0:
        raise BadStructureError(f"block {block.block_id!r} has mass {mass} kg", field)
    return mass


def index_blocks(blocks: Sequence[Block], model: ConnectionModel) -> IndexedStructure:
    """Validate ``blocks`` and pack them; raises a ``BadStructureError`` naming the culprit."""
    ids: list[str] = []
    parts: list[NDArray[np.int64]] = []
    masses: list[float] = []
    seen: dict[str, int] = {}
    for i, block in enumerate(blocks):
        if not isinstance(block, Block):
            raise BadStructureError(f"blocks[{i}] is a {type(block).__name__}, not a Block")
        if block.block_id in seen:
            raise BadStructureError(
                f"block id {block.block_id!r} is used by blocks[{seen[block.block_id]}] and "
                f"blocks[{i}]",
                f"blocks[{i}].block_id",
            )
        seen[block.block_id] = i
        parts.append(_block_cells(i, block))
        masses.append(_block_mass(i, block, model))
        ids.append(block.block_id)
    counts = np.array([p.shape[0] for p in parts], dtype=np.int64)
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    cells = np.concatenate(parts) if parts else np.zeros((0, 3), dtype=np.int64)
    owner = np.repeat(np.arange(len(parts), dtype=np.int64), counts)
    if cells.shape[0]:
        origin = cells.min(axis=0) - 1
        dims = cells.max(axis=0) - origin + 2
    else:
        origin = np.zeros(3, dtype=np.int64)
        dims = np.ones(3, dtype=np.int64)
    if float(np.prod(dims.astype(np.float64))) >= _MAX_KEY_SPAN:
        raise BadStructureError(f"the blocks span {tuple(int(d) for d in dims)} cells", "blocks")
    structure = IndexedStructure(
        block_ids=tuple(ids),
        cells=cells,
        owner=owner,
        block_start=start,
        mass_kg=np.array(masses, dtype=np.float64),
        _origin=origin.astype(np.int64),
        _dims=dims.astype(np.int64),
        _sorted_keys=np.zeros(0, dtype=np.int64),
        _sorted_index=np.zeros(0, dtype=np.int64),
    )
    keys, _ = structure._keys(cells)
    order = np.argsort(keys, kind="stable").astype(np.int64)
    sorted_keys = keys[order]
    dup = np.flatnonzero(sorted_keys[1:] == sorted_keys[:-1])
    if dup.size:
        a, b = int(order[dup[0]]), int(order[dup[0] + 1])
        first, second = sorted((int(owner[a]), int(owner[b])))
        cell = tuple(int(v) for v in cells[a])
        raise OverlappingBlocksError(
            f"blocks {ids[first]!r} and {ids[second]!r} both occupy cell {cell}",
            f"blocks[{second}].cells",
        )
    object.__setattr__(structure, "_sorted_keys", sorted_keys)
    object.__setattr__(structure, "_sorted_index", order)
    return structure


@dataclass(frozen=True)
class Topology:
    """Who touches whom.

    iface_cell: (n_v,) int64 index of the upper cell of each vertical interface;
    iface_upper / iface_lower: (n_v,) int64 blocks above and below (``GROUND`` for the ground).
    side_cell: (n_h,) int64 index of the lower-coordinate cell of each side contact, side_axis
    (n_h,) int64 0 for x, 1 for y; side_lo / side_hi: (n_h,) int64 the blocks on the low and high
    side. com_cells: (B, 3) float64 block centres of mass, cell units (cell (i,j,k) has its
    centre at (i + 1/2, j + 1/2, k + 1/2)). narrow: (B,) bool, footprint one cell wide.
    """

    iface_cell: NDArray[np.int64]
    iface_upper: NDArray[np.int64]
    iface_lower: NDArray[np.int64]
    side_cell: NDArray[np.int64]
    side_axis: NDArray[np.int64]
    side_lo: NDArray[np.int64]
    side_hi: NDArray[np.int64]
    com_cells: NDArray[np.float64]
    narrow: NDArray[np.bool_]


def topology(structure: IndexedStructure) -> Topology:
    """Interfaces and side contacts of a validated structure (vectorised)."""
    cells, owner, n_blocks = structure.cells, structure.owner, structure.n_blocks
    below = structure.lookup(cells - np.array([0, 0, 1], dtype=np.int64))
    on_ground = cells[:, 2] == 0
    stacked = (below >= 0) & (owner[np.maximum(below, 0)] != owner)
    iface_cell = np.flatnonzero(on_ground | stacked).astype(np.int64)
    iface_lower = np.where(on_ground[iface_cell], GROUND, owner[np.maximum(below[iface_cell], 0)])
    side_cells: list[NDArray[np.int64]] = []
    side_axes: list[NDArray[np.int64]] = []
    side_hi_cells: list[NDArray[np.int64]] = []
    for axis in (0, 1):
        step = np.zeros(3, dtype=np.int64)
        step[axis] = 1
        nbr = structure.lookup(cells + step)
        hit = np.flatnonzero((nbr >= 0) & (owner[np.maximum(nbr, 0)] != owner)).astype(np.int64)
        side_cells.append(hit)
        side_hi_cells.append(nbr[hit])
        side_axes.append(np.full(hit.size, axis, dtype=np.int64))
    side_cell = np.concatenate(side_cells)
    counts = np.diff(structure.block_start).astype(np.float64)
    centres = cells.astype(np.float64) + 0.5
    com = np.zeros((n_blocks, 3), dtype=np.float64)
    for d in range(3):
        com[:, d] = np.bincount(owner, weights=centres[:, d], minlength=n_blocks) / counts
    span = np.zeros((n_blocks, 2), dtype=np.int64)
    for d in range(2):
        hi = np.full(n_blocks, np.iinfo(np.int64).min, dtype=np.int64)
        lo = np.full(n_blocks, np.iinfo(np.int64).max, dtype=np.int64)
        np.maximum.at(hi, owner, cells[:, d])
        np.minimum.at(lo, owner, cells[:, d])
        span[:, d] = hi - lo + 1
    return Topology(
        iface_cell=iface_cell,
        iface_upper=owner[iface_cell],
        iface_lower=iface_lower.astype(np.int64),
        side_cell=side_cell,
        side_axis=np.concatenate(side_axes),
        side_lo=owner[side_cell],
        side_hi=owner[np.concatenate(side_hi_cells)],
        com_cells=com,
        narrow=span.min(axis=1) < 2,
    )
