"""Closed-surface primitives for the benchmark structures, in cell units.

Everything here works in *cell units*: one unit is one lattice pitch, so a cell boundary is an
integer and a cell centre a half-integer. ``structures.py`` scales to metres at the end. Each
builder returns one closed, outward-wound surface (a :class:`CellMesh`); a structure is a set
of such pieces that touch along faces but never overlap in volume, which is what the parity
voxeliser needs (a point inside two overlapping pieces would count as outside).

Two kinds of piece cover every structure:

* :func:`grid_pieces`: the union of lattice cells painted into a boolean grid, split greedily
  into non-overlapping boxes. Box faces lie on cell boundaries, so no cell centre is ever on
  one, and the voxelised count of a painted region is exact.
* :func:`prism_xz`: a planar region in the x-z plane (elevation), given as convex polygons
  that share their edges, extruded along y. Curved parts (arch rings, vaults, wheels, the
  C-pod's bends) and sloped roofs are built this way from :func:`band`, the strip of quads
  between two polylines, and :func:`arc`, sampled circle points.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

Point2 = tuple[float, float]
"""A point (x, z) of an elevation, cell units."""

_SNAP: Final[float] = 1e-9
"""A computed coordinate this close to an integer is set to it, so that arc end points land
exactly on the cell boundaries their neighbours sit on (cos(pi) is exact, sin(pi) is not)."""

_AREA_EPS: Final[float] = 1e-12
"""Twice-area below which a polygon or triangle counts as degenerate."""

ARC_SEGMENTS_PER_RADIAN_CELL: Final[float] = 1.6
"""Arc sampling density: segments per radian per cell of radius, so that a chord's sag stays
under ~0.05 cell whatever the radius."""


def arc_segments(radius: float, sweep_deg: float) -> int:
    """Number of chords for an arc, at least 8, even so that a semicircle has its crown."""
    n = max(8, math.ceil(ARC_SEGMENTS_PER_RADIAN_CELL * radius * math.radians(sweep_deg)))
    return n + (n % 2)


@dataclass(frozen=True)
class CellMesh:
    """A closed triangle surface in cell units, Z up, faces counter-clockwise from outside.

    vertices: (n, 3) float64, cell units. faces: (m, 3) int64 vertex indices.
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]

    def translated(self, offset: Sequence[float]) -> CellMesh:
        """The same surface moved by ``offset`` (3 numbers, cell units)."""
        return CellMesh(self.vertices + np.asarray(offset, dtype=np.float64), self.faces)

    def signed_volume(self) -> float:
        """Enclosed volume in cells; positive when the faces are wound outward."""
        tri = self.vertices[self.faces]
        return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6)


def snap(value: float) -> float:
    """``value`` rounded to the nearest integer when within 1e-9 of it, else unchanged."""
    nearest = round(value)
    return float(nearest) if abs(value - nearest) < _SNAP else float(value)


def arc(
    cx: float, cz: float, radius: float, start_deg: float, end_deg: float, segments: int
) -> list[Point2]:
    """``segments + 1`` points on the circle of centre (cx, cz), from start_deg to end_deg.

    Angles are measured from +x towards +z. The polyline is inscribed in the circle; points
    within 1e-9 of a cell boundary are snapped onto it.
    """
    if segments < 1:
        raise ValueError(f"an arc needs at least one segment, got {segments}")
    angles = np.radians(np.linspace(start_deg, end_deg, segments + 1))
    return [
        (snap(cx + radius * math.cos(float(a))), snap(cz + radius * math.sin(float(a))))
        for a in angles
    ]


def band(lower: Sequence[Point2], upper: Sequence[Point2]) -> list[list[Point2]]:
    """The quads between two polylines with the same number of points, as polygons.

    Quad k is lower[k], lower[k+1], upper[k+1], upper[k]. Where the two polylines meet (a
    shared point) the quad collapses to a triangle, which :func:`prism_xz` handles; each quad
    must be convex, which holds for the trapezoids and annulus segments used here.
    """
    if len(lower) != len(upper) or len(lower) < 2:
        raise ValueError(
            f"a band needs two polylines of equal length >= 2, got {len(lower)} and {len(upper)}"
        )
    return [[lower[k], lower[k + 1], upper[k + 1], upper[k]] for k in range(len(lower) - 1)]


def half_ring(cx: float, cz: float, r_in: float, r_out: float) -> list[list[Point2]]:
    """Elevation of a semicircular ring above its springing line z = cz (an arch or vault)."""
    n = arc_segments(r_out, 180.0)
    return band(arc(cx, cz, r_in, 180.0, 0.0, n), arc(cx, cz, r_out, 180.0, 0.0, n))


def under_arc(cx: float, cz: float, r: float) -> list[list[Point2]]:
    """Elevation of the half-disc under a semicircle of radius r springing at z = cz."""
    top = arc(cx, cz, r, 180.0, 0.0, arc_segments(r, 180.0))
    return band([(x, cz) for x, _ in top], top)


def over_arc(cx: float, cz: float, r: float, z_top: float) -> list[list[Point2]]:
    """Elevation between a semicircular intrados of radius r (springing at cz) and z_top."""
    curve = arc(cx, cz, r, 180.0, 0.0, arc_segments(r, 180.0))
    return band(curve, [(x, z_top) for x, _ in curve])


def disc(cx: float, cz: float, r: float) -> list[list[Point2]]:
    """Elevation of a full disc, as vertical strips between its lower and upper halves."""
    top = arc(cx, cz, r, 180.0, 0.0, arc_segments(r, 180.0))
    return band([(x, 2 * cz - z) for x, z in top], top)


def prism_xz(polygons: Sequence[Sequence[Point2]], y0: float, y1: float) -> CellMesh:
    """Extrude an elevation region along y from y0 to y1 into one closed surface.

    polygons: convex polygons in the x-z plane, either orientation, that tile the region and
    share whole edges (no vertex of one lies inside an edge of another). Repeated consecutive
    points are dropped, so degenerate quads become triangles. The caps are fan-triangulated,
    the sides are one quad per boundary edge. Raises ValueError for overlapping polygons, a
    collinear corner, or a result that is not outward-wound.
    """
    if not y1 > y0:
        raise ValueError(f"a prism needs y1 > y0, got {y0} and {y1}")
    index: dict[Point2, int] = {}
    points: list[Point2] = []

    def vertex(p: Point2) -> int:
        key = (snap(p[0]), snap(p[1]))
        if key not in index:
            index[key] = len(points)
            points.append(key)
        return index[key]

    loops: list[list[int]] = []
    for polygon in polygons:
        ids: list[int] = []
        for p in polygon:
            i = vertex(p)
            if not ids or ids[-1] != i:
                ids.append(i)
        while len(ids) > 1 and ids[0] == ids[-1]:
            ids.pop()
        if len(ids) < 3:
            continue
        area2 = _area2([points[i] for i in ids])
        if abs(area2) < _AREA_EPS:
            continue
        if area2 < 0:
            ids.reverse()
        for k in range(len(ids)):
            before, corner, after = (points[ids[(k + m) % len(ids)]] for m in range(3))
            if abs(_area2([before, corner, after])) < _AREA_EPS:
                raise ValueError(f"polygon corner {corner} is collinear with its neighbours")
        loops.append(ids)

    directed: set[tuple[int, int]] = set()
    for ids in loops:
        for k in range(len(ids)):
            edge = (ids[k], ids[(k + 1) % len(ids)])
            if edge in directed:
                raise ValueError(
                    f"polygons overlap along the edge {points[edge[0]]}-{points[edge[1]]}"
                )
            directed.add(edge)
    boundary = sorted(e for e in directed if (e[1], e[0]) not in directed)

    n = len(points)
    xz = np.asarray(points, dtype=np.float64)
    vertices = np.concatenate(
        [
            np.column_stack([xz[:, 0], np.full(n, float(y0)), xz[:, 1]]),
            np.column_stack([xz[:, 0], np.full(n, float(y1)), xz[:, 1]]),
        ]
    )
    faces: list[tuple[int, int, int]] = []
    for ids in loops:
        for k in range(1, len(ids) - 1):
            a, b, c = ids[0], ids[k], ids[k + 1]
            # Counter-clockwise in (x, z) faces -y: right for the y0 cap, reversed for y1.
            faces.append((a, b, c))
            faces.append((c + n, b + n, a + n))
    for a, b in boundary:
        faces.append((a, a + n, b + n))
        faces.append((a, b + n, b))
    mesh = CellMesh(vertices, np.asarray(faces, dtype=np.int64))
    if not mesh.signed_volume() > 0.0:
        raise ValueError("the prism is not wound outward")
    return mesh


def box(lo: Sequence[float], hi: Sequence[float]) -> CellMesh:
    """The closed box between corners lo and hi (3 numbers each, cell units)."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    return prism_xz([[(x0, z0), (x1, z0), (x1, z1), (x0, z1)]], y0, y1)


Box = tuple[tuple[int, int, int], tuple[int, int, int]]
"""A box of cells: (lo, hi) integer corners, hi exclusive."""


def grid_boxes(occupancy: NDArray[np.bool_]) -> list[Box]:
    """Split the occupied cells of a 3-D boolean grid into non-overlapping boxes.

    Greedy: the first free cell in (z, y, x) order grows along x, then y, then z as far as
    every cell it takes is occupied and free. Deterministic; the boxes cover the cells exactly.
    """
    todo = np.array(occupancy, dtype=np.bool_)
    nx, ny, nz = todo.shape
    boxes: list[Box] = []
    for k, j, i in zip(*np.nonzero(np.transpose(todo, (2, 1, 0))), strict=True):
        k, j, i = int(k), int(j), int(i)
        if not todo[i, j, k]:
            continue
        i1 = i + 1
        while i1 < nx and todo[i1, j, k]:
            i1 += 1
        j1 = j + 1
        while j1 < ny and todo[i:i1, j1, k].all():
            j1 += 1
        k1 = k + 1
        while k1 < nz and todo[i:i1, j:j1, k1].all():
            k1 += 1
        todo[i:i1, j:j1, k:k1] = False
        boxes.append(((i, j, k), (i1, j1, k1)))
    return boxes


def grid_pieces(occupancy: NDArray[np.bool_], offset: Sequence[int] = (0, 0, 0)) -> list[CellMesh]:
    """Closed boxes covering the occupied cells of ``occupancy``, moved by ``offset`` cells."""
    ox, oy, oz = offset
    return [
        box((i0 + ox, j0 + oy, k0 + oz), (i1 + ox, j1 + oy, k1 + oz))
        for (i0, j0, k0), (i1, j1, k1) in grid_boxes(occupancy)
    ]


def merge(pieces: Sequence[CellMesh]) -> CellMesh:
    """All pieces as one vertex and face list (no vertex merging, no booleans)."""
    if not pieces:
        raise ValueError("nothing to merge")
    offsets = np.cumsum([0] + [p.vertices.shape[0] for p in pieces[:-1]])
    return CellMesh(
        np.concatenate([p.vertices for p in pieces]),
        np.concatenate([p.faces + off for p, off in zip(pieces, offsets, strict=True)]),
    )


def _area2(poly: Sequence[Point2]) -> float:
    """Twice the signed area of a polygon in (x, z); positive counter-clockwise."""
    total = 0.0
    for k in range(len(poly)):
        (xa, za), (xb, zb) = poly[k], poly[(k + 1) % len(poly)]
        total += xa * zb - xb * za
    return total
