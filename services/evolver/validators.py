"""Buildability validators of target repair (thesis §3.4.1, Appendix C.1): the recognisable
reasons a voxel target cannot be built by the planner, found on the occupancy grid alone.

A target is buildable if every layer can be tiled by the block catalog (every course is a union
of 2-wide rectangles, 2x2 ... 4x2, so of even area) and every cell is supported from below, since
the robots place only from above. The validators below flag the five recurring causes of
§3.4.1 that a grid check can see, split into six rules, in the priority order in which C.1's
repair loop resolves them (``RULES``): grounding a floating base can clear an overhang for free,
the reverse is not true. The sixth cause of §3.4.1, a walled-in void, is not detected here; the
thesis pairs the validators with a probe build for it.

Grids are ``(nx, ny, nz)`` bool arrays indexed ``[x, y, z]``, z = 0 the ground layer; cells are
``(k, 3)`` int64 arrays of ``[x, y, z]`` lattice indices. Neighbours within a layer are
4-connected (``scipy.ndimage.label``'s default structure).

Grouping: ``floating_base`` returns one violation holding the lowest cell of every floating
column (``layer`` None, a column rule); every other rule returns one violation per offending
4-connected component of a layer (``isolated_cell``: one per layer, all its islands), ordered by
layer, then by the component's first cell in (x, y) raster order.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

Grid = NDArray[np.bool_]
"""An ``(nx, ny, nz)`` occupancy grid indexed ``[x, y, z]``, z = 0 the ground layer."""

FLOATING_BASE_LAYERS: Final[tuple[int, int]] = (1, 2)
"""C.1: a column whose lowest occupied voxel sits at z in [1, 2] is a floating base."""

RULES: Final[tuple[str, ...]] = (
    "floating_base",
    "odd_solid_layer",
    "odd_bounding_box",
    "overhang",
    "thin_ribbon",
    "isolated_cell",
)
"""The rules in C.1's priority order: the repair loop always mutates the first violation."""


@dataclass(frozen=True, eq=False)
class Violation:
    """One offending group of cells (``eq=False``: the cells are an array; compare fields)."""

    rule: str
    """One of ``RULES``."""
    cells: NDArray[np.int64]
    """(k, 3) int64 offending cells ``[x, y, z]``, in (z, x, y) order."""
    layer: int | None
    """z of the offending layer for per-layer rules; None for the column rule floating_base."""


@dataclass(frozen=True)
class _Layer:
    """The 4-connected components of one layer."""

    labels: NDArray[np.int32]
    """(nx, ny) component label per cell, 0 empty, 1..n in raster order of first cell."""
    boxes: list[tuple[slice, slice]]
    """Bounding box of label ``i + 1`` at index ``i``, as (x, y) slices."""
    sizes: NDArray[np.int64]
    """Cell count per label (index 0: the empty cells)."""


def as_grid(grid: NDArray[np.generic]) -> Grid:
    """``grid`` as a 3-D bool array (a view when it already is one); ValueError otherwise."""
    out = np.asarray(grid, dtype=np.bool_)
    if out.ndim != 3:
        raise ValueError(f"grid must be (nx, ny, nz), got shape {out.shape}")
    return out


def layer_components(layer: NDArray[np.bool_]) -> _Layer:
    """Label the 4-connected components of one ``(nx, ny)`` layer."""
    labels, n = ndimage.label(layer)
    labels = np.asarray(labels, dtype=np.int32)
    boxes = [b for b in ndimage.find_objects(labels) if b is not None]
    sizes = np.bincount(labels.ravel(), minlength=int(n) + 1).astype(np.int64)
    return _Layer(labels, boxes, sizes)


def _components(grid: Grid) -> list[_Layer]:
    return [layer_components(grid[:, :, z]) for z in range(grid.shape[2])]


def _cells_2d(mask: NDArray[np.bool_], z: int) -> NDArray[np.int64]:
    """Cells ``[x, y, z]`` of a 2-D mask, in (x, y) raster order."""
    xy = np.argwhere(mask).astype(np.int64)
    return np.column_stack([xy, np.full(len(xy), z, dtype=np.int64)])


def _component_cells(layer: _Layer, label: int, z: int) -> NDArray[np.int64]:
    bx, by = layer.boxes[label - 1]
    cells = _cells_2d(layer.labels[bx, by] == label, z)
    cells[:, 0] += bx.start
    cells[:, 1] += by.start
    return cells


def same_layer_neighbours(grid: Grid) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Per cell: whether x-1 or x+1 is occupied, and whether y-1 or y+1 is (same layer)."""
    hx = np.zeros_like(grid)
    hx[1:] |= grid[:-1]
    hx[:-1] |= grid[1:]
    hy = np.zeros_like(grid)
    hy[:, 1:] |= grid[:, :-1]
    hy[:, :-1] |= grid[:, 1:]
    return hx, hy


def isolated_mask(grid: Grid) -> NDArray[np.bool_]:
    """Occupied cells with no same-layer neighbour at all (1x1 islands)."""
    hx, hy = same_layer_neighbours(grid)
    return grid & ~hx & ~hy


def ribbon_mask(grid: Grid) -> NDArray[np.bool_]:
    """Occupied cells with neighbours on exactly one in-layer axis (one-voxel-wide runs)."""
    hx, hy = same_layer_neighbours(grid)
    return grid & np.logical_xor(hx, hy)


def overhang_mask(grid: Grid, depth: int) -> NDArray[np.bool_]:
    """Roof-exposed cells at z >= 1 (the cell above empty or outside the grid) with an empty cell
    among (x, y, z - 1) ... (x, y, max(z - depth, 0))."""
    if depth < 1:
        raise ValueError("depth must be >= 1")
    exposed = grid.copy()
    exposed[:, :, :-1] &= ~grid[:, :, 1:]
    exposed[:, :, 0] = False
    supported = np.ones_like(grid)
    for k in range(1, min(depth, grid.shape[2] - 1) + 1):
        supported[:, :, k:] &= grid[:, :, :-k]
    return exposed & ~supported


def _floating(g: Grid, comps: list[_Layer], depth: int) -> Iterator[Violation]:
    occupied = g.any(axis=2)
    lowest = np.argmax(g, axis=2)
    lo, hi = FLOATING_BASE_LAYERS
    mask = occupied & (lowest >= lo) & (lowest <= hi)
    if mask.any():
        xy = np.argwhere(mask).astype(np.int64)
        cells = np.column_stack([xy, lowest[mask].astype(np.int64)])
        order = np.lexsort((cells[:, 1], cells[:, 0], cells[:, 2]))
        yield Violation("floating_base", cells[order], None)


def _odd_boxes(comps: list[_Layer], solid: bool) -> Iterator[Violation]:
    rule = "odd_solid_layer" if solid else "odd_bounding_box"
    for z, layer in enumerate(comps):
        for i, (bx, by) in enumerate(layer.boxes):
            w, h = bx.stop - bx.start, by.stop - by.start
            is_solid = int(layer.sizes[i + 1]) == w * h
            if is_solid == solid and (w % 2 or h % 2):
                yield Violation(rule, _component_cells(layer, i + 1, z), z)


def _by_component(rule: str, mask: NDArray[np.bool_], comps: list[_Layer]) -> Iterator[Violation]:
    """One violation per (layer, component) holding the flagged cells of ``mask``, components
    in label (raster) order, cells in (x, y) order."""
    for z in np.flatnonzero(mask.any(axis=(0, 1))):
        xs, ys = np.nonzero(mask[:, :, z])
        labels = comps[int(z)].labels[xs, ys]
        order = np.argsort(labels, kind="stable")
        cells = np.column_stack([xs, ys, np.full(len(xs), z)]).astype(np.int64)[order]
        cuts = np.flatnonzero(np.diff(labels[order])) + 1
        for group in np.split(cells, cuts):
            yield Violation(rule, group, int(z))


def _rule(name: str, g: Grid, comps: list[_Layer], depth: int) -> Iterator[Violation]:
    """The violations of rule ``name``, lazily, on a grid labelled once (``comps``)."""
    if name == "floating_base":
        yield from _floating(g, comps, depth)
    elif name in ("odd_solid_layer", "odd_bounding_box"):
        yield from _odd_boxes(comps, solid=name == "odd_solid_layer")
    elif name == "overhang":
        yield from _by_component(name, overhang_mask(g, depth), comps)
    elif name == "thin_ribbon":
        yield from _by_component(name, ribbon_mask(g), comps)
    elif name == "isolated_cell":
        mask = isolated_mask(g)
        for z in np.flatnonzero(mask.any(axis=(0, 1))):
            yield Violation(name, _cells_2d(mask[:, :, z], int(z)), int(z))
    else:
        raise ValueError(f"unknown rule {name!r}")


def check(rule: str, grid: Grid, depth: int = 1) -> list[Violation]:
    """The violations of one rule (one of ``RULES``) on ``grid``, overhang at ``depth``."""
    g = as_grid(grid)
    if depth < 1:
        raise ValueError("depth must be >= 1")
    return list(_rule(rule, g, _components(g), depth))


def floating_base(grid: Grid, depth: int = 1) -> list[Violation]:
    """Columns whose lowest occupied voxel is at z in [1, 2] (C.1 rule 1); ``depth`` unused."""
    return check("floating_base", grid, depth)


def odd_solid_layer(grid: Grid, depth: int = 1) -> list[Violation]:
    """Components that are solid rectangles with an odd side, 1x1 included (C.1 rule 2)."""
    return check("odd_solid_layer", grid, depth)


def odd_bounding_box(grid: Grid, depth: int = 1) -> list[Violation]:
    """Non-rectangular components whose bounding box has an odd side (C.1 rule 3)."""
    return check("odd_bounding_box", grid, depth)


def overhang(grid: Grid, depth: int = 1) -> list[Violation]:
    """Roof-exposed cells not supported ``depth`` layers down, per component (C.1 rule 4)."""
    return check("overhang", grid, depth)


def thin_ribbon(grid: Grid, depth: int = 1) -> list[Violation]:
    """Cells with same-layer neighbours on one axis only, per component (C.1 rule 5)."""
    return check("thin_ribbon", grid, depth)


def isolated_cell(grid: Grid, depth: int = 1) -> list[Violation]:
    """Cells with no same-layer neighbour (1x1 islands), one violation per layer (C.1 rule 6)."""
    return check("isolated_cell", grid, depth)


Validator = Callable[[Grid, int], list[Violation]]
"""A validator: (grid, overhang depth) in, its rule's violations out."""

VALIDATORS: Final[dict[str, Validator]] = {
    "floating_base": floating_base,
    "odd_solid_layer": odd_solid_layer,
    "odd_bounding_box": odd_bounding_box,
    "overhang": overhang,
    "thin_ribbon": thin_ribbon,
    "isolated_cell": isolated_cell,
}
"""Each rule's validator, keyed as in ``RULES``."""


def iter_violations(grid: Grid, depth: int = 1) -> Iterator[Violation]:
    """The violations of ``grid`` lazily, in ``RULES`` order (the layers are labelled once):
    ``next`` gives the first violation without computing the rest."""
    g = as_grid(grid)
    if depth < 1:
        raise ValueError("depth must be >= 1")
    comps = _components(g)
    for name in RULES:
        yield from _rule(name, g, comps, depth)


def collect_violations(grid: Grid, depth: int = 1) -> list[Violation]:
    """Every violation of ``grid``, in ``RULES`` order: C.1's COLLECTVIOLATIONS."""
    return list(iter_violations(grid, depth))


def first_violation(grid: Grid, depth: int = 1) -> Violation | None:
    """``collect_violations(grid, depth)[0]``, or None when there is none, computed lazily."""
    return next(iter_violations(grid, depth), None)
