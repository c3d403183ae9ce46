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
from typing import Any, Final

import numpy as np
import trimesh
from numpy.typing import NDArray

from proto.voxeliser import UNIT_TO_M
from services.voxeliser.errors import (
    MeshFormatError,
    MeshTooLargeError,
    ScaleError,
    VoxeliserError,
)
from services.voxeliser.mesh import TriangleMesh

SUPPORTED_FILE_TYPES: Final[frozenset[str]] = frozenset({"stl", "obj", "ply", "off", "glb"})
"""File types :func:`load_mesh` reads (lower case, no dot)."""

MAX_MESH_BYTES: Final[int] = 64 * 2**20
"""Cap on a mesh file's size. A binary STL of MAX_MESH_TRIANGLES is 50 MB; past this a text
format takes trimesh tens of seconds to parse, longer than any caller waits."""

MAX_MESH_TRIANGLES: Final[int] = 1_000_000
"""Cap on a loaded mesh's triangles. Table D.3's meshes have at most ~10^3 and a 75 mm grid of
MAX_GRID_CELLS cannot resolve more than ~10^5; cleaning a million takes about a second."""

MAX_ABS_COORDINATE_M: Final[float] = 1e9
"""Cap on any vertex coordinate's magnitude, metres (after the unit and scale). Far past any
site (and past UTM coordinates), it keeps every difference and cross product of coordinates
finite, so an absurd file is refused here instead of overflowing in the arithmetic."""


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
    if len(data) > MAX_MESH_BYTES:
        raise MeshTooLargeError(
            f"the mesh file is {len(data):,} bytes, over the cap of {MAX_MESH_BYTES:,}",
            field="mesh",
        )
    try:
        vertices, faces = _parse(data, kind)
    except VoxeliserError:
        raise
    except Exception as exc:
        # The one place loader failures are translated: trimesh raises anything from ValueError
        # to KeyError or struct.error on bad bytes, none of which should reach the service.
        raise MeshFormatError(f"cannot parse the bytes as {kind}: {exc}", field="mesh") from exc
    if faces.shape[0] > MAX_MESH_TRIANGLES:
        raise MeshTooLargeError(
            f"the mesh has {faces.shape[0]:,} triangles, over the cap of {MAX_MESH_TRIANGLES:,}; "
            "simplify it first",
            field="mesh",
        )
    with np.errstate(over="ignore"):  # an overflow becomes inf, which validate_mesh refuses
        mesh = TriangleMesh(vertices_m=vertices * factor, faces=faces)
    validate_mesh(mesh)
    return mesh


def export_mesh(mesh: TriangleMesh, file_type: str) -> bytes:
    """Write a mesh in metres as file bytes: STL, OBJ, PLY, OFF or GLB.

    The inverse of :func:`load_mesh`: a GLB is written in glTF's Y-up frame, so that any glTF
    reader (and ``load_mesh``) sees it upright. Raises MeshFormatError (field "file_type").
    """
    kind = _file_type(b"", file_type)
    vertices = mesh.vertices_m
    if kind == "glb":
        vertices = vertices @ _GLTF_Y_UP_TO_Z_UP  # row vectors: applies the inverse rotation
    buffer = io.BytesIO()
    try:
        trimesh.Trimesh(vertices, mesh.faces, process=False).export(buffer, file_type=kind)
    except Exception as exc:  # trimesh's exporters raise a variety of errors
        raise MeshFormatError(f"cannot write the mesh as {kind}: {exc}", "file_type") from exc
    return buffer.getvalue()


def validate_mesh(mesh: TriangleMesh) -> None:
    """Raise MeshFormatError (field "mesh") unless the mesh has faces, finite coordinates no
    larger than MAX_ABS_COORDINATE_M and face indices that name existing vertices."""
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
    largest_m = float(np.abs(vertices).max()) if vertices.size else 0.0
    if largest_m > MAX_ABS_COORDINATE_M:
        raise MeshFormatError(
            f"a vertex lies {largest_m:.3g} m from the origin, past the limit of "
            f"{MAX_ABS_COORDINATE_M:g} m: check the unit or scale",
            field="mesh",
        )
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


# -- cleaning --------------------------------------------------------------------------------


@dataclass(frozen=True)
class PrepareReport:
    """What :func:`prepare` found and changed; counts are triangles unless named otherwise.

    input_triangles / output_triangles: faces before and after cleaning.
    degenerate_removed: faces with a repeated vertex (after merging) or exactly zero area.
    duplicates_removed: extra copies of a face with the same vertices and orientation.
    twin_pairs_removed: opposite-orientation pairs reduced to one face (double-sided mesh only).
    opposite_pairs_kept: opposite pairs left in place because the mesh is not double-sided:
        faces shared by touching solids, which cancel correctly under parity.
    loose_removed: faces that share no edge with any other face (triangle soup); alone they
        bound no volume, and under parity each would flip every cell behind it.
    double_sided: the opposite pairs were judged a surface drawn from both sides, not faces
        shared by touching solids (see _remove_duplicates for the test).
    bodies: connected components of the cleaned mesh over shared vertices.
    open_edges: edges of the cleaned mesh used by exactly one face (holes in the surface).
    misoriented_edges: edges used by two or more faces but not equally often in each
        direction, the mark of inconsistently wound faces (parity does not mind).
    warnings: human-readable sentences for the user, in the order found.
    """

    input_triangles: int
    output_triangles: int
    degenerate_removed: int
    duplicates_removed: int
    twin_pairs_removed: int
    opposite_pairs_kept: int
    loose_removed: int
    double_sided: bool
    bodies: int
    open_edges: int
    misoriented_edges: int
    warnings: tuple[str, ...]


@dataclass(frozen=True)
class PreparedMesh:
    """A cleaned mesh and its report.

    mesh: vertices merged and compacted to those the kept faces use, faces in input order.
    When every face was removed as loose, mesh has no faces but keeps the loose faces'
    vertices, so that the voxeliser can still lay (and report) the grid over the input.
    """

    mesh: TriangleMesh
    report: PrepareReport


def prepare(mesh: TriangleMesh) -> PreparedMesh:
    """Clean a raw mesh for the parity voxeliser and report what was found.

    Merges exactly coincident vertices, drops degenerate faces, removes same-orientation
    duplicate faces (under parity two copies cancel each other), keeps one face of each
    opposite-orientation pair when the pairs are a double-sided surface (which would
    otherwise enclose nothing) but both when they are faces shared by touching solids, and
    drops loose faces that share no edge with another. Raises MeshFormatError when the mesh
    is malformed or every face is degenerate.
    """
    validate_mesh(mesh)
    vertices, merged = _merge_rows(mesh.vertices_m)
    faces = merged[mesh.faces]

    corners = vertices[faces]
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    degenerate = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
    degenerate |= (faces[:, 0] == faces[:, 2]) | ~cross.any(axis=1)
    faces = faces[~degenerate]
    if faces.shape[0] == 0:
        raise MeshFormatError("every triangle of the mesh is degenerate", field="mesh")

    faces, n_duplicates, n_pairs, double_sided = _remove_duplicates(faces)
    n_deduplicated = faces.shape[0] + (n_pairs if double_sided else 0)
    edge, uses, ascending = _edges(faces)
    loose = (uses[edge] == 1).all(axis=1)
    if loose.all():
        vertices, _ = _compact(vertices, faces)
        faces = np.zeros((0, 3), dtype=np.int64)
        open_edges = misoriented = bodies = 0
    else:
        vertices, faces = _compact(vertices, faces[~loose])
        edge, uses, ascending = _edges(faces)
        open_edges = int((uses == 1).sum())
        misoriented = int(((2 * ascending != uses) & (uses >= 2)).sum())
        bodies = _count_bodies(vertices.shape[0], faces)

    warnings: list[str] = []
    if double_sided:
        warnings.append(
            f"the mesh is double-sided ({2 * n_pairs} of {n_deduplicated} faces have an "
            "opposite twin): kept one face of each pair"
        )
    if n_duplicates:
        warnings.append(f"removed {n_duplicates} duplicate faces (same vertices and orientation)")
    if loose.any():
        warnings.append(
            f"removed {int(loose.sum())} loose triangles that share no edge with another "
            "face: they bound no volume (triangle soup)"
        )
    if open_edges:
        warnings.append(
            f"{open_edges} edges are open (the surface has holes): inside may be ill-defined"
        )
    # After a double-sided mesh is halved the kept faces' orientation is arbitrary, so an
    # inconsistent-winding warning would only be noise there.
    if misoriented and not double_sided:
        warnings.append(f"{misoriented} edges join inconsistently wound faces")
    report = PrepareReport(
        input_triangles=mesh.n_triangles,
        output_triangles=int(faces.shape[0]),
        degenerate_removed=int(degenerate.sum()),
        duplicates_removed=n_duplicates,
        twin_pairs_removed=n_pairs if double_sided else 0,
        opposite_pairs_kept=0 if double_sided else n_pairs,
        loose_removed=int(loose.sum()),
        double_sided=double_sided,
        bodies=bodies,
        open_edges=open_edges,
        misoriented_edges=misoriented,
        warnings=tuple(warnings),
    )
    return PreparedMesh(mesh=TriangleMesh(vertices_m=vertices, faces=faces), report=report)


def _group_rows(rows: NDArray[Any]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Group identical rows of an (m, k) array exactly.

    Returns (group (m,) int64: a group id per row, first (g,) int64: the index of each group's
    first row in input order). A stable lexsort instead of np.unique(axis=0), which is several
    times slower on the row counts seen here.
    """
    order = np.lexsort(rows.T[::-1])
    ordered = rows[order]
    starts = np.ones(rows.shape[0], dtype=np.bool_)
    starts[1:] = (ordered[1:] != ordered[:-1]).any(axis=1)
    group = np.empty(rows.shape[0], dtype=np.int64)
    group[order] = np.cumsum(starts) - 1
    return group, order[starts].astype(np.int64)


def _merge_rows(
    vertices: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Merge equal vertices: (unique vertices (u, 3), new index per old vertex (n,)).

    Equality is exact (0.0 and -0.0 count as equal): no tolerance, so nothing moves.
    """
    group, first = _group_rows(vertices)
    return vertices[first], group


def _remove_duplicates(faces: NDArray[np.int64]) -> tuple[NDArray[np.int64], int, int, bool]:
    """Drop same-orientation copies, then decide what opposite-orientation twins are.

    faces: (m, 3) with no repeated index. Returns the kept faces in input order, the number
    of duplicates removed, the number of opposite pairs found, and whether the mesh was
    judged double-sided (in which case the second face of each pair was removed).

    Parity is well defined only on a surface that uses every edge an even number of times.
    Touching solids satisfy that with both faces of each shared pair kept (they cancel), and
    keeping one face would leave a loose sheet whose rim edges are odd; a double-sided
    surface satisfies it with one face of each pair, and with both it encloses nothing. So
    the mesh is double-sided when halving the pairs leaves no more odd edges than keeping
    them. (A share-of-twins threshold cannot tell the two apart: a mesh exported as one
    closed cube per voxel has more than 90 % of its faces twinned.)
    """
    rows = np.arange(faces.shape[0])
    # Rotate each face so that its smallest index comes first: the cyclic order left says the
    # orientation, and (smallest, lower, higher) says which vertex set it is.
    start = np.argmin(faces, axis=1)
    rolled = faces[rows[:, None], (start[:, None] + np.arange(3)) % 3]
    forward = rolled[:, 1] < rolled[:, 2]
    low, high = np.minimum(rolled[:, 1], rolled[:, 2]), np.maximum(rolled[:, 1], rolled[:, 2])
    vertex_set, _ = _group_rows(np.stack([rolled[:, 0], low, high], axis=1))
    # The first face of each (vertex set, orientation) stays; later copies are duplicates.
    _, first = _group_rows(np.stack([vertex_set, forward], axis=1))
    first = np.sort(first)
    faces, vertex_set = faces[first], vertex_set[first]
    n_duplicates = rows.shape[0] - first.shape[0]
    paired = np.bincount(vertex_set)[vertex_set] == 2
    n_pairs = int(paired.sum()) // 2
    if n_pairs == 0:
        return faces, n_duplicates, 0, False
    # Which face of a pair stays does not matter to parity: the first in the file.
    second = paired.copy()
    second[_group_rows(vertex_set[:, None])[1]] = False
    edge, _, _ = _edges(faces)
    odd_kept = _odd_edges(edge[~paired])
    odd_halved = _odd_edges(edge[~second])
    if odd_halved <= odd_kept:
        return faces[~second], n_duplicates, n_pairs, True
    return faces, n_duplicates, n_pairs, False


def _odd_edges(edge: NDArray[np.int64]) -> int:
    """Number of edges used an odd number of times by faces whose edge ids are given (k, 3)."""
    return int(np.count_nonzero(np.bincount(edge.reshape(-1)) & 1))


def _edges(
    faces: NDArray[np.int64],
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """The undirected edges of the faces.

    Returns (edge (m, 3): the edge id of each face's sides, uses (e,): faces per edge,
    ascending (e,): how many of those walk the edge from its lower to its higher vertex).
    In a closed, consistently wound surface every edge is walked as often in one direction
    as in the other, touching solids included.
    """
    tails = faces.reshape(-1)
    heads = faces[:, [1, 2, 0]].reshape(-1)
    pairs = np.stack([np.minimum(tails, heads), np.maximum(tails, heads)], axis=1)
    edge, first = _group_rows(pairs)
    uses = np.bincount(edge, minlength=first.shape[0])
    ascending = np.bincount(edge, weights=tails < heads, minlength=first.shape[0])
    return edge.reshape(-1, 3), uses, ascending.astype(np.int64)


def _compact(
    vertices: NDArray[np.float64], faces: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Drop vertices no face uses and renumber the faces."""
    used, renumbered = np.unique(faces, return_inverse=True)
    return vertices[used], renumbered.reshape(faces.shape).astype(np.int64)


def _count_bodies(n_vertices: int, faces: NDArray[np.int64]) -> int:
    """Connected components over shared vertices (every vertex is used after _compact).

    Numpy only (scipy is not a runtime dependency): hook each edge's two roots to the smaller,
    flatten by pointer jumping, repeat until no edge joins two roots. Labels only decrease,
    so it ends; for meshes it takes a handful of rounds.
    """
    tails = faces.reshape(-1)
    heads = faces[:, [1, 2, 0]].reshape(-1)
    label = np.arange(n_vertices, dtype=np.int64)
    while True:
        root_tail, root_head = label[tails], label[heads]
        joined = root_tail != root_head
        if not joined.any():
            return int(np.count_nonzero(label == np.arange(n_vertices)))
        root_tail, root_head = root_tail[joined], root_head[joined]
        low = np.minimum(root_tail, root_head)
        np.minimum.at(label, root_tail, low)
        np.minimum.at(label, root_head, low)
        while True:
            jumped = label[label]
            if np.array_equal(jumped, label):
                break
            label = jumped
