"""Fixtures for the voxeliser tests: the shared real meshes, their manifest, reference oracles.

The real meshes live outside the repository, in ``shared/meshes`` beside the checkout
(``<repo>/../shared/meshes``); the path is resolved here once, from the repository root.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from pathlib import Path

import igl
import numpy as np
import pytest
from numpy.typing import NDArray

from services.voxeliser.mesh import TriangleMesh
from services.voxeliser.meshio import load_mesh

REPO_ROOT = Path(__file__).resolve().parents[3]
MESHES_DIR = REPO_ROOT.parent / "shared" / "meshes"

MeshLoader = Callable[[str], TriangleMesh]


@cache
def _manifest() -> dict[str, dict[str, str]]:
    """MANIFEST.md's table: mesh name (file stem) -> {column header: cell text}."""
    lines = (MESHES_DIR / "MANIFEST.md").read_text(encoding="utf-8").splitlines()
    rows = [
        [cell.strip() for cell in line.strip().strip("|").split("|")]
        for line in lines
        if line.startswith("|")
    ]
    header = next(row for row in rows if row[0] == "file")
    table: dict[str, dict[str, str]] = {}
    for row in rows:
        if row[0].startswith("`"):
            cells = dict(zip(header, row, strict=True))
            table[Path(cells["file"].strip("`")).stem] = cells
    return table


@pytest.fixture(scope="session")
def meshes_dir() -> Path:
    if not (MESHES_DIR / "MANIFEST.md").is_file():
        pytest.skip(f"shared meshes not found at {MESHES_DIR}")
    return MESHES_DIR


@pytest.fixture(scope="session")
def manifest(meshes_dir: Path) -> dict[str, dict[str, str]]:
    """Each shared mesh's manifest row, keyed by file stem; ``scale`` is the factor to metres."""
    return _manifest()


@pytest.fixture(scope="session")
def manifest_mesh(meshes_dir: Path) -> MeshLoader:
    """Load a shared mesh by stem at its manifest scale (raw, not prepared); cached."""

    @cache
    def load(name: str) -> TriangleMesh:
        scale = float(_manifest()[name]["scale"])
        return load_mesh(meshes_dir / f"{name}.stl", scale=scale)

    return load


def _winding_number(mesh: TriangleMesh, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """libigl's fast winding number of the mesh at each point, (n,) float64."""
    vertices = np.ascontiguousarray(mesh.vertices_m, dtype=np.float64)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    result: NDArray[np.float64] = igl.fast_winding_number(
        vertices, faces, np.ascontiguousarray(points_m)
    )
    return result


def _skew_ray_parity(mesh: TriangleMesh, points_m: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Brute-force oracle: parity of crossings along one skew ray per point, (n,) bool.

    Möller-Trumbore against every triangle, vectorised over the points; the direction is
    generic, so no ray meets an edge or vertex in practice. Independent of face orientation,
    unlike the winding number, and of the voxeliser's axis-aligned machinery. For small
    meshes only (cost: points x triangles).
    """
    direction = np.array([0.5773, 0.5779, 0.5769]) + np.array([1e-3, -2e-3, 3e-3]) * np.pi
    direction /= np.linalg.norm(direction)
    crossings = np.zeros(points_m.shape[0], dtype=np.int64)
    for a, b, c in mesh.triangles_m:
        e1, e2 = b - a, c - a
        p = np.cross(direction, e2)
        det = float(e1 @ p)
        if det == 0.0:
            continue
        s = points_m - a
        u = (s @ p) / det
        q = np.cross(s, e1)
        v = (q @ direction) / det
        t = (q @ e2) / det
        crossings += (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    return (crossings & 1).astype(np.bool_)


@pytest.fixture(scope="session")
def winding_number() -> Callable[[TriangleMesh, NDArray[np.float64]], NDArray[np.float64]]:
    """Reference: winding_number(mesh, points_m (n, 3)) -> (n,) float64 (libigl)."""
    return _winding_number


@pytest.fixture(scope="session")
def skew_parity() -> Callable[[TriangleMesh, NDArray[np.float64]], NDArray[np.bool_]]:
    """Reference: skew_parity(mesh, points_m (n, 3)) -> (n,) bool, see _skew_ray_parity."""
    return _skew_ray_parity


@pytest.fixture(scope="session")
def cell_mesh() -> Callable[..., TriangleMesh]:
    """Build a mesh whose faces lie on cell boundaries of a 75 mm lattice.

    cell_mesh(occupied, origin_m, closed_cubes=False): occupied is an (nx, ny, nz) bool
    array. By default the mesh is the set's boundary (interior faces omitted); with
    closed_cubes every occupied cell is its own closed cube, so neighbours touch through
    exactly opposite twin faces, as an exporter that writes one cube per voxel does.
    Vertices are shared on the lattice, faces wound outwards. Diagonals of the square faces
    run through cell-centre lines, which exercises the rasteriser's tie rule.
    """
    from proto.lattice import PITCH_M

    def build(
        occupied: NDArray[np.bool_],
        origin_m: NDArray[np.float64] | tuple[float, float, float] = (0.0, 0.0, 0.0),
        closed_cubes: bool = False,
    ) -> TriangleMesh:
        nx, ny, nz = occupied.shape
        padded = np.pad(occupied, 1)
        faces: list[NDArray[np.int64]] = []
        for axis in range(3):
            u, v = (axis + 1) % 3, (axis + 2) % 3
            for side in (-1, 1):
                neighbour = np.roll(padded, -side, axis=axis)
                mask = padded if closed_cubes else padded & ~neighbour
                cells = np.argwhere(mask[1:-1, 1:-1, 1:-1])
                base = cells.copy()
                if side == 1:
                    base[:, axis] += 1
                quad = []
                for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                    corner = base.copy()
                    corner[:, u] += du
                    corner[:, v] += dv
                    quad.append((corner[:, 0] * (ny + 1) + corner[:, 1]) * (nz + 1) + corner[:, 2])
                q0, q1, q2, q3 = quad
                # (u, v, axis) is right-handed, so q0 q1 q2 winds towards +axis; the -axis
                # side reverses each triangle but keeps the diagonal q0-q2, so that the two
                # faces between touching cubes are exact opposite twins.
                if side == 1:
                    faces += [np.stack([q0, q1, q2], 1), np.stack([q0, q2, q3], 1)]
                else:
                    faces += [np.stack([q0, q2, q1], 1), np.stack([q0, q3, q2], 1)]
        i, j, k = np.meshgrid(
            np.arange(nx + 1), np.arange(ny + 1), np.arange(nz + 1), indexing="ij"
        )
        lattice = np.stack([i, j, k], axis=-1).reshape(-1, 3).astype(np.float64)
        vertices = lattice * PITCH_M + np.asarray(origin_m, dtype=np.float64)
        return TriangleMesh(vertices_m=vertices, faces=np.concatenate(faces).astype(np.int64))

    return build
