"""Generalisation shapes of target evolution (thesis §6.3, Table 6.1; causes of §3.4.1).

Fourteen small targets, each built to exercise one rule of the evolver's validators (or, for
the control, none), used by the repair tests, ``bench/evolver.py`` and ``latticetwin evolve``
(they are structures of the voxeliser, named ``gen-*``; ``GENERALISATION_SPECS``). Every
shape lies in a 16x16x16 workspace (``WORKSPACE``, the planner's patch size, §3.3) with non-
negative coordinates and at least ``GROWTH_MARGIN`` free cells on its +x and +y sides, so that
padding has room to grow. Cells are ``[x, y, z]`` lattice indices (75 mm voxels), z = 0 the
ground layer.

The cantilevers and the deck stand on a 2x4-footprint column four courses high (z = 0..3) that
carries a one-course deck at z = 4 overhanging it. The decks themselves are tileable by the
catalog (3x4 by two 3x2 blocks, 5x4 by a 2x4 and two 3x2): the strict validator still flags an
odd side, which is the conservatism §3.4.2 pairs with a probe build.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from services.voxeliser.shapes import CellMesh, grid_pieces
from services.voxeliser.spec import StructureSpec

WORKSPACE: Final[tuple[int, int, int]] = (16, 16, 16)
"""(nx, ny, nz) cells of the workspace every shape fits in (one planner patch)."""

GROWTH_MARGIN: Final[int] = 2
"""Free cells every shape leaves on the workspace's +x and +y sides."""

COLUMN_HEIGHT: Final[int] = 4
"""Courses of the 2x4 column under the cantilever and deck shapes (z = 0..3)."""


@dataclass(frozen=True, eq=False)
class Shape:
    """One generalisation target (``eq=False``: the cells are an array)."""

    name: str
    """Key in ``SHAPES``."""
    description: str
    """What it is and which validator rule it exercises."""
    cells: NDArray[np.int64]
    """(n, 3) int64 occupied cells ``[x, y, z]``, unique, in (x, y, z) order."""

    def grid(self, shape: tuple[int, int, int] = WORKSPACE) -> NDArray[np.bool_]:
        """The shape as a fresh ``shape``-sized bool occupancy grid indexed [x, y, z]."""
        out = np.zeros(shape, dtype=np.bool_)
        out[self.cells[:, 0], self.cells[:, 1], self.cells[:, 2]] = True
        return out


def box(x: int, y: int, z: int, sx: int, sy: int, sz: int) -> NDArray[np.int64]:
    """Cells of the solid box with minimum corner (x, y, z) and size sx x sy x sz cells."""
    g = np.mgrid[x : x + sx, y : y + sy, z : z + sz]
    return g.reshape(3, -1).T.astype(np.int64)


def _union(*parts: NDArray[np.int64]) -> NDArray[np.int64]:
    return np.unique(np.concatenate(parts), axis=0)


def _minus(cells: NDArray[np.int64], hole: NDArray[np.int64]) -> NDArray[np.int64]:
    drop = {tuple(int(v) for v in c) for c in hole}
    return np.array([c for c in cells if tuple(int(v) for v in c) not in drop], dtype=np.int64)


def cantilever(overhang_cells: int) -> NDArray[np.int64]:
    """A 2x4 column four courses high carrying a one-course (2 + overhang) x 4 deck at z = 4
    that overhangs the column by ``overhang_cells`` along +x."""
    return _union(
        box(0, 0, 0, 2, 4, COLUMN_HEIGHT), box(0, 0, COLUMN_HEIGHT, 2 + overhang_cells, 4, 1)
    )


def _shapes() -> dict[str, Shape]:
    h = COLUMN_HEIGHT
    items: list[tuple[str, str, NDArray[np.int64]]] = [
        *(
            (
                f"gen-cantilever-{k}",
                f"2x4 column {h} courses high with a one-course {2 + k}x4 deck at z = {h} "
                f"overhanging by {k} cell(s): overhang"
                + (" and odd_solid_layer (odd deck span)" if k % 2 else ""),
                cantilever(k),
            )
            for k in (1, 2, 3)
        ),
        (
            "gen-deck",
            f"2x4 column {h} courses high under a wider one-course 6x6 deck overhanging it on all "
            "four sides: overhang",
            _union(box(2, 1, 0, 2, 4, h), box(0, 0, h, 6, 6, 1)),
        ),
        (
            "gen-bridge",
            "two 2x6 piers four courses high under a two-course 12x6 deck spanning the eight "
            "cells between them (240 voxels, Table 6.1's bridge): no rule fires (the deck's "
            "lower course is not roof-exposed); the probe decides whether the span corbels",
            _union(box(0, 0, 0, 2, 6, h), box(10, 0, 0, 2, 6, h), box(0, 0, h, 12, 6, 2)),
        ),
        (
            "gen-tower",
            "solid 5x7 tower ten courses high (350 voxels): odd_solid_layer on every course; "
            "grows to 6x8x10 = 480",
            box(0, 0, 0, 5, 7, 10),
        ),
        (
            "gen-portal-short-leg",
            "portal of two 2x4 legs under a 10x4 lintel at z = 6, the right leg stopping at "
            "z = 2: floating_base (then overhang under the lintel)",
            _union(box(0, 0, 0, 2, 4, 6), box(8, 0, 2, 2, 4, 4), box(0, 0, 6, 10, 4, 1)),
        ),
        (
            "gen-odd-deck-5x7",
            "one-course 5x7 deck on the ground (Figure 3.15 b): odd_solid_layer",
            box(0, 0, 0, 5, 7, 1),
        ),
        (
            "gen-odd-deck-3x6",
            "3x6 slab two courses high on the ground: odd_solid_layer (odd x span)",
            box(0, 0, 0, 3, 6, 2),
        ),
        (
            "gen-ribbon-wall",
            "L-shaped wall one voxel thick (arms 8 and 6 cells, bounding box 8x6), three "
            "courses high: thin_ribbon",
            _union(box(0, 0, 0, 8, 1, 3), box(0, 1, 0, 1, 5, 3)),
        ),
        (
            "gen-islands",
            "6x6 ground slab with two 1x1 islands on top at z = 1: isolated_cell (and "
            "odd_solid_layer, which fires first since a 1x1 island is a 1x1 rectangle)",
            _union(box(0, 0, 0, 6, 6, 1), np.array([[1, 1, 1], [4, 3, 1]], dtype=np.int64)),
        ),
        (
            "gen-odd-u",
            "U two courses high: a 5x2 bar with two 2x2 arms, a 1x2 notch between them, "
            "bounding box 5x4 and not solid: odd_bounding_box",
            _minus(box(0, 0, 0, 5, 4, 2), box(2, 2, 0, 1, 2, 2)),
        ),
        (
            "gen-pocket",
            "closed 6x6x6 box with a walled-in 2x2 void at z = 1 under a lid four courses "
            "thick: an enclosed void (§3.4.1), which the validators do NOT catch (the lid is "
            "beyond the overhang check's depth 3); only a probe build finds it",
            _minus(box(0, 0, 0, 6, 6, 6), box(2, 2, 1, 2, 2, 1)),
        ),
        (
            "gen-control",
            "4x4x2 solid box on the ground: buildable as-is, no rule fires",
            box(0, 0, 0, 4, 4, 2),
        ),
    ]
    return {name: Shape(name, text, _union(cells)) for name, text, cells in items}


SHAPES: Final[dict[str, Shape]] = _shapes()
"""The generalisation shapes by name (§6.3)."""

GENERALISATION_SPECS: Final[tuple[StructureSpec, ...]] = tuple(
    StructureSpec(
        s.name,
        s.name.removeprefix("gen-").replace("-", " ").capitalize(),
        len(s.cells),
        "§6.3 generalisation shape (target evolution)",
        s.description,
    )
    for s in SHAPES.values()
)
"""The shapes as voxeliser structures: their exact voxel counts stand in the table column."""


def shape_pieces(name: str) -> list[CellMesh]:
    """The shape's closed boxes in cell units (the voxeliser's mesh of it)."""
    shape = SHAPES[name]
    occ = np.zeros(tuple(int(v) + 1 for v in shape.cells.max(axis=0)), dtype=np.bool_)
    occ[tuple(shape.cells.T)] = True
    return grid_pieces(occ)
