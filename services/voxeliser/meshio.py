"""Reading meshes into a :class:`TriangleMesh` and cleaning them for the parity voxeliser.

Two steps, both pure (no I/O beyond reading the named file, no messaging):

* :func:`load_mesh` reads STL, OBJ, PLY, OFF or GLB from a path or from bytes and scales the
  coordinates to metres. Binary STL is parsed with ``np.frombuffer``, because trimesh's loader
  costs more than voxelising the mesh; every other format goes through trimesh. The result is
  raw: vertices are not merged, nothing is repaired.
* :func:`prepare` merges exactly coincident vertices, drops degenerate faces, removes extra
  copies of duplicated faces and decides whether the mesh is double-sided, and reports what it
  found, so that a caller can tell a user why a mesh voxelised the way it did.
"""

from __future__ import annotations

import io
import math
import pathlib
from dataclasses import dataclass
from typing import Final

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from services.voxeliser.errors import MeshFormatError, ScaleError, VoxeliserError
from services.voxeliser.mesh import TriangleMesh

SUPPORTED_FILE_TYPES: Final[frozenset[str]] = frozenset({"stl", "obj", "ply", "off", "glb"})
"""File types :func:`load_mesh` reads (lower case, no dot)."""

UNIT_TO_M: Final[dict[str, float]] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
"""Length of one file unit in metres. STL carries no unit, so the caller has to say."""

DOUBLE_SIDED_TWIN_FRACTION: Final[float] = 0.5
"""A mesh in which more than this share of faces has an opposite-orientation twin is treated
as double-sided (every surface drawn from both sides) rather than as solids that touch."""

_GLTF_Y_UP_TO_Z_UP: Final[NDArray[np.float64]] = np.array(
    [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
)
"""Rotation taking glTF's +Y-up frame (glTF 2.0 spec, section 3.4) to the twin's +Z-up frame:
(x, y, z) -> (x, -z, y)."""

_STL_HEADER_BYTES: Final[int] = 80
_STL_COUNT_BYTES: Final[int] = 4
_STL_RECORD_DTYPE: Final[np.dtype[np.void]] = np.dtype(
    [("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")]
)
"""One 50-byte binary STL facet record: normal, three corners, attribute byte count."""


# -- loading ---------------------------------------------------------------------------------


def load_mesh(
    source: str | pathlib.Path | bytes,
    file_type: str | None = None,
    unit: str | None = None,
    scale: float | None = None,
) -> TriangleMesh:
    """Read a mesh file and return it in metres.

    source: a path (``str`` or ``Path``) or the file's bytes. file_type: "stl", "obj", "ply",
    "off" or "glb" (case and a leading dot are ignored); taken from the path's suffix when
    omitted, and required for bytes. unit: "m", "cm", "mm" or "in", the length of one file unit;
    scale: an explicit factor from file units to metres. Both given: the factors multiply;
    neither: the coordinates are taken as metres. A GLB is a scene: its meshes are flattened
    with their node transforms and rotated from glTF's Y-up to Z-up.

    Returns the raw mesh: (n, 3) float64 vertices in metres and (m, 3) int64 faces, vertices not
    merged (see :func:`prepare`). Raises MeshFormatError (field "file_type" or "mesh") for an
    unknown type, unreadable bytes, no faces or non-finite coordinates, and ScaleError (field
    "unit" or "scale") for an unknown unit or a scale that is not positive and finite.
    """
    factor = _factor_to_m(unit, scale)
    kind = _file_type(source, file_type)
    if isinstance(source, bytes):
        data = source
    else:
        try:
            data = pathlib.Path(source).read_bytes()
        except OSError as exc:
            raise MeshFormatError(f"cannot read mesh file {source}: {exc}", field="mesh") from exc
    try:
        vertices, faces = _parse(data, kind)
    except VoxeliserError:
        raise
    except Exception as exc:
        # The one place loader failures are translated: trimesh raises anything from ValueError
        # to KeyError or struct.error on bad bytes, none of which should reach the service.
        raise MeshFormatError(f"cannot parse the bytes as {kind}: {exc}", field="mesh") from exc
    mesh = TriangleMesh(vertices_m=vertices * factor, faces=faces)
    validate_mesh(mesh)
    return mesh


def validate_mesh(mesh: TriangleMesh) -> None:
    """Raise MeshFormatError (field "mesh") unless the mesh has faces, finite coordinates and
    face indices that name existing vertices."""
    vertices, faces = mesh.vertices_m, mesh.faces
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise MeshFormatError(
            f"expected (n, 3) vertices and (m, 3) faces, got {vertices.shape} and {faces.shape}",
            field="mesh",
        )
    if faces.shape[0] == 0:
        raise MeshFormatError("the mesh has no triangles", field="mesh")
    if not np.isfinite(vertices).all():
        raise MeshFormatError("the mesh has non-finite vertex coordinates", field="mesh")
    if faces.min() < 0 or faces.max() >= vertices.shape[0]:
        raise MeshFormatError("a face refers to a vertex that does not exist", field="mesh")


def _factor_to_m(unit: str | None, scale: float | None) -> float:
    """The combined factor from file units to metres."""
    factor = 1.0
    if unit is not None:
        if unit not in UNIT_TO_M:
            known = ", ".join(sorted(UNIT_TO_M))
            raise ScaleError(f"unknown unit {unit!r}; use one of {known}", field="unit")
        factor = UNIT_TO_M[unit]
    if scale is not None:
        if isinstance(scale, bool) or not isinstance(scale, int | float):
            raise ScaleError(f"scale must be a number, got {scale!r}", field="scale")
        if not math.isfinite(scale) or scale <= 0.0:
            raise ScaleError(f"scale must be positive and finite, got {scale}", field="scale")
        factor *= float(scale)
    return factor


def _file_type(source: str | pathlib.Path | bytes, file_type: str | None) -> str:
    """Normalise the file type, from the argument or the path's suffix."""
    if file_type is None:
        if isinstance(source, bytes):
            raise MeshFormatError("file_type is required when the mesh is bytes", "file_type")
        file_type = pathlib.Path(source).suffix
    kind = file_type.lower().lstrip(".")
    if kind not in SUPPORTED_FILE_TYPES:
        known = ", ".join(sorted(SUPPORTED_FILE_TYPES))
        raise MeshFormatError(f"unknown mesh type {file_type!r}; use one of {known}", "file_type")
    return kind


def _parse(data: bytes, kind: str) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertices (file units) and faces from the file's bytes."""
    if kind == "stl":
        binary = _parse_binary_stl(data)
        if binary is not None:
            return binary
    loaded = trimesh.load(io.BytesIO(data), file_type=kind, process=False)
    if isinstance(loaded, trimesh.Scene):
        return _flatten_scene(loaded, y_up=kind == "glb")
    if isinstance(loaded, trimesh.Trimesh):
        return _arrays(loaded.vertices, loaded.faces)
    raise MeshFormatError(f"the {kind} file holds no triangle mesh", field="mesh")


def _parse_binary_stl(data: bytes) -> tuple[NDArray[np.float64], NDArray[np.int64]] | None:
    """Binary STL straight from the buffer; None when the size says it is not binary STL.

    Every facet gets its own three vertices (binary STL is not indexed); :func:`prepare`
    merges them.
    """
    offset = _STL_HEADER_BYTES + _STL_COUNT_BYTES
    if len(data) < offset:
        return None
    n_facets = int.from_bytes(data[_STL_HEADER_BYTES:offset], "little")
    if len(data) != offset + n_facets * _STL_RECORD_DTYPE.itemsize:
        return None
    records = np.frombuffer(data, dtype=_STL_RECORD_DTYPE, count=n_facets, offset=offset)
    vertices = records["corners"].reshape(-1, 3).astype(np.float64)
    faces = np.arange(3 * n_facets, dtype=np.int64).reshape(-1, 3)
    return vertices, faces


def _flatten_scene(
    scene: trimesh.Scene, y_up: bool
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Concatenate every triangle mesh in the scene graph, each moved by its node transform."""
    vertex_parts: list[NDArray[np.float64]] = []
    face_parts: list[NDArray[np.int64]] = []
    n_vertices = 0
    for node in scene.graph.nodes_geometry:
        transform, geometry_name = scene.graph[node]
        geometry = scene.geometry.get(geometry_name)
        if not isinstance(geometry, trimesh.Trimesh) or len(geometry.faces) == 0:
            continue  # points, paths and empty meshes have no volume to voxelise
        vertices, faces = _arrays(geometry.vertices, geometry.faces)
        matrix = np.asarray(transform, dtype=np.float64)
        vertex_parts.append(vertices @ matrix[:3, :3].T + matrix[:3, 3])
        face_parts.append(faces + n_vertices)
        n_vertices += vertices.shape[0]
    if not face_parts:
        raise MeshFormatError("the file holds no triangles", field="mesh")
    vertices = np.concatenate(vertex_parts)
    if y_up:
        vertices = vertices @ _GLTF_Y_UP_TO_Z_UP.T
    return vertices, np.concatenate(face_parts)


def _arrays(vertices: object, faces: object) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Plain float64 / int64 copies of a trimesh mesh's arrays (trimesh returns subclasses)."""
    return np.array(vertices, dtype=np.float64), np.array(faces, dtype=np.int64)
