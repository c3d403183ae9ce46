"""The three-axis parity voxeliser with a 2-of-3 majority vote (§2.1.1; method (d) of the notes).

The grid is laid over the mesh's bounding box at the lattice pitch and each cell is sampled at
its centre. Along each coordinate axis one ray runs through every column of cell centres; the
triangles are rasterised onto the plane perpendicular to the axis in pure numpy, each hit
toggles inside/outside along its ray, and a cell is occupied when at least two of the three
axes call its centre inside. No ray library, no randomness: the result is identical run to run.

Exactness on shared edges comes from how the point-in-triangle test is evaluated. Each edge
function is computed with the edge's endpoints in a canonical (lexicographic) order, so two
triangles that share an edge compute bitwise the same value, only negated; a sample exactly on
an edge or vertex is decided by the top-left rule, which equals moving the sample by
(-eps, -eps**2) in the projection plane, so it lands in exactly one of the triangles around it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from proto.lattice import PITCH_M
from services.voxeliser.errors import (
    GridTooLargeError,
    MeshFormatError,
    MeshTooLargeError,
    ScaleError,
)
from services.voxeliser.mesh import TriangleMesh
from services.voxeliser.meshio import PreparedMesh

MAX_GRID_CELLS: Final[int] = 4_000_000
"""Cap on nx * ny * nz. Table D.3's structures need at most ~10^4 occupied cells and the
notes' meshes at most ~2 * 10^5 grid cells; a grid past this cap almost always means the
file's units or scale are wrong, and voxelising it would cost seconds and hundreds of MB."""

MAX_RAY_TESTS: Final[int] = 16_000_000
"""Cap on (triangle, grid line) candidate tests over the three axes, counted before any is
run. Table D.3's meshes need at most ~3 * 10^4 and a clean surface on a full MAX_GRID_CELLS
grid ~10^6; past the cap the triangles overlap many times or are slivers whose bounding boxes
span the grid, and rasterising them would take minutes and gigabytes (every hit is kept)."""

CANDIDATE_CHUNK: Final[int] = 1 << 20
"""Upper bound on (triangle, grid line) candidate tests evaluated in one numpy pass; it bounds
the temporary arrays to a few tens of MB whatever the mesh."""

DISAGREEMENT_WARNING_FRACTION: Final[float] = 0.01
"""Axis disagreement above this share of the cells any axis calls inside earns a leak warning.
A closed mesh gives exactly zero unless a cell centre lies on the surface itself."""

_GRID_SLACK: Final[float] = 1e-4
"""Subtracted from extent / pitch before rounding up, so that an extent that is a whole number
of pitches up to rounding (0.75 m / 0.075 m = 10.000000000000002, or the float32 coordinates
of an STL file) gets exactly that many. Safe up to half a cell: a cell whose centre lies past
the bounding box is empty anyway, so the slack never drops an occupied cell."""


@dataclass(frozen=True)
class VoxelResult:
    """Occupied cells of a voxelised mesh.

    cells: (n, 3) int32 cell indices (i, j, k), sorted lexicographically.
    origin_m: (3,) float64, metres: the minimum corner of cell (0, 0, 0), which is the mesh's
        bounding-box minimum; cell centres lie at origin_m + (index + 0.5) * pitch_m.
    shape: (nx, ny, nz), the grid over the bounding box.
    pitch_m: the cell edge length in metres.
    per_axis_counts: (x, y, z) number of cells each single axis calls inside.
    disagreement_fraction: of the cells any axis calls inside, the share on which the three
        axes do not all agree; 0.0 for a closed mesh, large when rays leak through holes.
    warnings: human-readable sentences (the preparation's first, when voxelise_prepared ran).
    occupancy: (nx, ny, nz) bool, True for an occupied cell; cells is its nonzero index list.
    """

    cells: NDArray[np.int32]
    origin_m: NDArray[np.float64]
    shape: tuple[int, int, int]
    pitch_m: float
    per_axis_counts: tuple[int, int, int]
    disagreement_fraction: float
    warnings: tuple[str, ...]
    occupancy: NDArray[np.bool_]

    @property
    def n_cells(self) -> int:
        return int(self.cells.shape[0])

    def centres_m(self) -> NDArray[np.float64]:
        """(n, 3) float64: world positions of the occupied cell centres, metres."""
        return self.origin_m + (self.cells.astype(np.float64) + 0.5) * self.pitch_m


def plan_grid(
    mesh: TriangleMesh, pitch_m: float = PITCH_M, max_cells: int = MAX_GRID_CELLS
) -> tuple[NDArray[np.float64], tuple[int, int, int]]:
    """The grid voxelise would use: (origin_m (3,) float64 metres, (nx, ny, nz)).

    Cheap (one pass over the vertices), so a caller can show the grid before voxelising.
    Raises ScaleError for a pitch that is not positive and finite, MeshFormatError for a mesh
    without vertices, and GridTooLargeError when nx * ny * nz exceeds max_cells.
    """
    if not math.isfinite(pitch_m) or pitch_m <= 0.0:
        raise ScaleError(f"pitch must be positive and finite, got {pitch_m}", field="pitch_m")
    # Only vertices that faces use span the grid, so a stray unused vertex cannot grow it;
    # a mesh whose faces prepare removed as loose still spans its remaining vertices.
    used = mesh.vertices_m[mesh.faces.reshape(-1)] if mesh.n_triangles else mesh.vertices_m
    if used.shape[0] == 0:
        raise MeshFormatError("the mesh has no vertices", field="mesh")
    low, high = used.min(axis=0), used.max(axis=0)
    counts = np.maximum(1, np.ceil((high - low) / pitch_m - _GRID_SLACK))
    shape = (int(counts[0]), int(counts[1]), int(counts[2]))
    n_cells = shape[0] * shape[1] * shape[2]
    if n_cells > max_cells:
        raise GridTooLargeError(
            f"the grid over the mesh would be {shape[0]} x {shape[1]} x {shape[2]} = "
            f"{n_cells:,} cells at {pitch_m * 1000:g} mm, over the cap of {max_cells:,}; "
            "the file's units are probably not metres: pass --unit (e.g. mm) or --scale",
            field="scale",
        )
    return low.astype(np.float64), shape


def voxelise(
    mesh: TriangleMesh,
    pitch_m: float = PITCH_M,
    max_cells: int = MAX_GRID_CELLS,
    max_ray_tests: int = MAX_RAY_TESTS,
) -> VoxelResult:
    """Voxelise a mesh in metres at pitch_m by three-axis parity and a 2-of-3 majority.

    The mesh should come from services.voxeliser.meshio.prepare (see voxelise_prepared):
    parity counts a same-orientation duplicate face twice, and a double-sided mesh encloses
    nothing. Raises as plan_grid does, and MeshTooLargeError (field "mesh") when the
    rasteriser would run more than max_ray_tests candidate tests.
    """
    origin_m, shape = plan_grid(mesh, pitch_m, max_cells)
    # Grid units with cell centres on the integers. Converted per vertex, before the faces
    # index it, so that a vertex shared by several faces has bitwise the same coordinates in
    # each: the shared-edge exactness depends on it.
    local = (mesh.vertices_m - origin_m) / pitch_m - 0.5
    corners = local[mesh.faces]
    n_tests = sum(
        int(_grid_lines(corners, shape, axis)[-1].sum(dtype=np.int64)) for axis in range(3)
    )
    if n_tests > max_ray_tests:
        raise MeshTooLargeError(
            f"voxelising the mesh would take {n_tests:,} triangle-ray tests, over the budget "
            f"of {max_ray_tests:,}: its {mesh.n_triangles:,} triangles overlap many times or "
            "are slivers spanning the grid; simplify or remesh it",
            field="mesh",
        )
    inside = [_axis_parity(corners, shape, axis) for axis in range(3)]
    votes = inside[0].view(np.uint8) + inside[1].view(np.uint8) + inside[2].view(np.uint8)
    occupancy = votes >= 2
    per_axis = (int(inside[0].sum()), int(inside[1].sum()), int(inside[2].sum()))
    any_axis = int(np.count_nonzero(votes))
    all_axes = int(np.count_nonzero(votes == 3))
    disagreement = (any_axis - all_axes) / any_axis if any_axis else 0.0

    warnings: list[str] = []
    extent_m = np.ptp(mesh.triangles_m.reshape(-1, 3), axis=0) if mesh.n_triangles else None
    if extent_m is not None and float(extent_m.max()) < pitch_m:
        warnings.append(
            f"the mesh is only {float(extent_m.max()):.3g} m across, less than one "
            f"{pitch_m * 1000:g} mm cell: check the unit or scale"
        )
    if not occupancy.any():
        warnings.append(
            "no cell is inside: the mesh encloses no volume (triangle soup or open surface)"
        )
    if disagreement > DISAGREEMENT_WARNING_FRACTION:
        warnings.append(
            f"the three axes disagree on {disagreement:.1%} of cells: the mesh likely leaks "
            f"(per-axis x/y/z counts {per_axis[0]} / {per_axis[1]} / {per_axis[2]})"
        )
    return VoxelResult(
        cells=np.argwhere(occupancy).astype(np.int32),
        origin_m=origin_m,
        shape=shape,
        pitch_m=float(pitch_m),
        per_axis_counts=per_axis,
        disagreement_fraction=float(disagreement),
        warnings=tuple(warnings),
        occupancy=occupancy,
    )


def voxelise_prepared(
    prepared: PreparedMesh, pitch_m: float = PITCH_M, max_cells: int = MAX_GRID_CELLS
) -> VoxelResult:
    """Voxelise a prepared mesh; the result's warnings start with the preparation's.

    The service's pipeline is ``voxelise_prepared(prepare(load_mesh(...)))``.
    """
    result = voxelise(prepared.mesh, pitch_m, max_cells)
    return dataclasses.replace(result, warnings=prepared.report.warnings + result.warnings)


def _grid_lines(
    corners: NDArray[np.float64], shape: tuple[int, int, int], axis: int
) -> tuple[
    NDArray[np.float64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]
]:
    """The grid lines along ``axis`` inside each triangle's projected bounding box.

    corners: (m, 3, 3) float64 in grid units. Returns (area2 (m,): twice the signed projected
    area, u_lo, v_lo, span_v, n_candidates (m,) int64: the first line in u and v, the lines
    in v, and the candidate tests); an edge-on face (zero projected area) has no candidates,
    since a ray along its plane neither enters nor leaves through it.
    """
    u, v = (axis + 1) % 3, (axis + 2) % 3
    n_u, n_v = shape[u], shape[v]
    pu, pv = corners[:, :, u], corners[:, :, v]
    area2 = (pu[:, 1] - pu[:, 0]) * (pv[:, 2] - pv[:, 0]) - (pv[:, 1] - pv[:, 0]) * (
        pu[:, 2] - pu[:, 0]
    )
    u_lo = np.maximum(np.ceil(pu.min(axis=1)), 0.0).astype(np.int64)
    u_hi = np.minimum(np.floor(pu.max(axis=1)), n_u - 1).astype(np.int64)
    v_lo = np.maximum(np.ceil(pv.min(axis=1)), 0.0).astype(np.int64)
    v_hi = np.minimum(np.floor(pv.max(axis=1)), n_v - 1).astype(np.int64)
    span_v = np.maximum(v_hi - v_lo + 1, 0)
    n_candidates = np.where(area2 != 0.0, np.maximum(u_hi - u_lo + 1, 0) * span_v, 0)
    return area2, u_lo, v_lo, span_v, n_candidates


def _axis_parity(
    corners: NDArray[np.float64], shape: tuple[int, int, int], axis: int
) -> NDArray[np.bool_]:
    """Inside/outside of every cell centre by parity along one axis.

    corners: (m, 3, 3) float64 triangle corners in grid units (centres on the integers).
    Returns (nx, ny, nz) bool.
    """
    u, v = (axis + 1) % 3, (axis + 2) % 3
    n_u, n_v, n_a = shape[u], shape[v], shape[axis]
    pu, pv, pw = corners[:, :, u], corners[:, :, v], corners[:, :, axis]
    area2, u_lo, v_lo, span_v, n_candidates = _grid_lines(corners, shape, axis)
    live = n_candidates > 0
    pu, pv, pw, area2 = pu[live], pv[live], pw[live], area2[live]
    u_lo, v_lo, span_v, n_candidates = u_lo[live], v_lo[live], span_v[live], n_candidates[live]
    front = area2 > 0.0

    floats, flags = _edge_parameters(pu, pv, pw, area2, front)
    hit_columns: list[NDArray[np.int64]] = []
    hit_depths: list[NDArray[np.float64]] = []
    ends = np.cumsum(n_candidates)
    first = 0
    while first < ends.shape[0]:
        done = int(ends[first - 1]) if first else 0
        last = max(int(np.searchsorted(ends, done + CANDIDATE_CHUNK, side="right")), first + 1)
        tri = np.repeat(np.arange(first, last), n_candidates[first:last])
        offset = np.arange(tri.shape[0]) + done - (ends[tri] - n_candidates[tri])
        iu = u_lo[tri] + offset // span_v[tri]
        iv = v_lo[tri] + offset % span_v[tri]
        f, g = floats[:, tri], flags[:, tri]
        qu, qv = iu.astype(np.float64), iv.astype(np.float64)
        e = [f[4 * k + 2] * (qv - f[4 * k + 1]) - f[4 * k + 3] * (qu - f[4 * k]) for k in range(3)]
        # Per edge: which side (after the tie rule) the sample is on, compared with the side
        # the triangle's interior is on; all three must match.
        hit = ((e[0] > 0.0) | ((e[0] == 0.0) & g[3])) == g[0]
        for k in (1, 2):
            hit &= ((e[k] > 0.0) | ((e[k] == 0.0) & g[3 + k])) == g[k]
        depth = f[12][hit] + e[1][hit] * f[13][hit] + e[2][hit] * f[14][hit]
        hit_columns.append(iu[hit] * n_v + iv[hit])
        hit_depths.append(depth)
        first = last

    # Hits are not merged. The tie rule already gives one hit per surface sheet; two hits at
    # bitwise the same depth on one ray are either two faces at a grazing fold (which must
    # cancel, whatever their winding) or coincident copies of a face, which prepare removes.
    column = np.concatenate(hit_columns) if hit_columns else np.zeros(0, np.int64)
    depth = np.concatenate(hit_depths) if hit_depths else np.zeros(0)
    # Each hit toggles every cell whose centre lies beyond it: count hits into the first such
    # cell, then a running sum along the ray gives the parity.
    after = np.clip(np.floor(depth) + 1.0, 0.0, n_a).astype(np.int64)
    counts = np.bincount(column * (n_a + 1) + after, minlength=n_u * n_v * (n_a + 1))
    toggles = (counts & 1).astype(np.uint8).reshape(n_u, n_v, n_a + 1)[:, :, :n_a]
    parity = (np.cumsum(toggles, axis=2, dtype=np.uint8) & 1).astype(np.bool_)
    return np.transpose(parity, np.argsort([u, v, axis]))


def _edge_parameters(
    pu: NDArray[np.float64],
    pv: NDArray[np.float64],
    pw: NDArray[np.float64],
    area2: NDArray[np.float64],
    front: NDArray[np.bool_],
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Per-triangle constants of the rasteriser, packed row-wise for one gather per chunk.

    pu, pv, pw: (m, 3) corner coordinates in the projection plane and along the ray;
    area2: (m,) twice the signed projected area, never zero; front: area2 > 0.
    Returns floats (15, m): for edge k (opposite corner k) rows 4k..4k+3 hold the canonical
    start point (u, v) and direction (du, dv); rows 12..14 hold the depth of corner 0 and the
    factors turning edge functions 1 and 2 into depth offsets. And flags (6, m): rows 0..2
    the side of edge k the interior is on in canonical terms, rows 3..5 the tie-rule verdict
    for a sample exactly on edge k.
    """
    floats = np.empty((15, pu.shape[0]))
    flags = np.empty((6, pu.shape[0]), dtype=np.bool_)
    for k in range(3):
        a, b = (k + 1) % 3, (k + 2) % 3
        swap = (pu[:, a] > pu[:, b]) | ((pu[:, a] == pu[:, b]) & (pv[:, a] > pv[:, b]))
        start_u, start_v = np.where(swap, pu[:, b], pu[:, a]), np.where(swap, pv[:, b], pv[:, a])
        du = np.where(swap, pu[:, a], pu[:, b]) - start_u
        dv = np.where(swap, pv[:, a], pv[:, b]) - start_v
        floats[4 * k : 4 * k + 4] = start_u, start_v, du, dv
        # The interior is where the triangle's own edge function has the sign of its area;
        # swapping the endpoints negates it, exactly.
        flags[k] = front ^ swap
        # Top-left rule: the sign of the edge function at the sample moved by (-eps, -eps**2)
        # is that of dv, or of -du when the edge is parallel to the u axis.
        flags[3 + k] = (dv > 0.0) | ((dv == 0.0) & (du < 0.0))
        if k:
            # Barycentric weight of corner k is its (actual-orientation) edge function over
            # area2; depth = w0 + sum_k weight_k * (w_k - w0).
            sign = np.where(swap, -1.0, 1.0)
            floats[12 + k] = sign * (pw[:, k] - pw[:, 0]) / area2
    floats[12] = pw[:, 0]
    return floats, flags
