"""Loading meshes from files and bytes, units and scale, and the cleaning step."""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import trimesh
from numpy.typing import NDArray

from services.voxeliser.errors import MeshFormatError, ScaleError
from services.voxeliser.mesh import TriangleMesh
from services.voxeliser.meshio import SUPPORTED_FILE_TYPES, load_mesh, prepare
from services.voxeliser.voxelise import voxelise, voxelise_prepared

MeshLoader = Callable[[str], TriangleMesh]

# A box that is not a cube, off the origin, so that a lost transform or a swapped axis shows.
EXTENTS = (0.75, 0.45, 0.30)
OFFSET = (0.2, -0.1, 0.05)

# glTF is Y-up and the twin Z-up: an exporter that follows the spec writes (x, z, -y).
Z_UP_TO_GLTF = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)


def make_box() -> trimesh.Trimesh:
    box: trimesh.Trimesh = trimesh.creation.box(extents=EXTENTS)
    box.apply_translation(np.array(EXTENTS) / 2 + OFFSET)
    return box


def file_bytes(tm: trimesh.Trimesh | trimesh.Scene, file_type: str) -> bytes:
    data = tm.export(file_type=file_type)
    return data.encode() if isinstance(data, str) else bytes(data)


def cells_of(mesh: TriangleMesh) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    result = voxelise_prepared(prepare(mesh))
    return result.origin_m, result.cells


# -- formats ---------------------------------------------------------------------------------


@pytest.mark.parametrize("file_type", ["obj", "ply", "off", "glb"])
def test_every_format_gives_the_cells_of_the_stl(file_type: str) -> None:
    box = make_box()
    origin, cells = cells_of(load_mesh(file_bytes(box, "stl"), "stl"))
    assert cells.shape[0] == 10 * 6 * 4
    if file_type == "glb":
        box = box.copy()
        box.apply_transform(Z_UP_TO_GLTF)
    other_origin, other_cells = cells_of(load_mesh(file_bytes(box, file_type), file_type))
    np.testing.assert_allclose(other_origin, origin, atol=1e-12)
    np.testing.assert_array_equal(other_cells, cells)


def test_glb_scene_is_flattened_with_node_transforms_and_turned_z_up() -> None:
    scene = trimesh.Scene()
    scene.add_geometry(trimesh.creation.box(extents=(0.3, 0.6, 0.9)), transform=np.eye(4))
    moved = np.eye(4)
    moved[:3, 3] = (2.0, 0.0, 0.0)
    scene.add_geometry(trimesh.creation.box(extents=(0.3, 0.6, 0.9)), transform=moved)
    mesh = load_mesh(file_bytes(scene, "glb"), "glb")
    assert mesh.n_triangles == 24
    # glTF (x, y, z) is the twin's (x, -z, y): the 0.9 m glTF depth becomes the y extent.
    np.testing.assert_allclose(mesh.bounds_m(), [[-0.15, -0.45, -0.3], [2.15, 0.45, 0.3]])


def test_ascii_stl_loads_like_binary() -> None:
    box = make_box()
    ascii_stl = trimesh.exchange.stl.export_stl_ascii(box).encode()
    assert ascii_stl.startswith(b"solid")
    binary = load_mesh(file_bytes(box, "stl"), "stl")
    text = load_mesh(ascii_stl, "stl")
    np.testing.assert_allclose(text.bounds_m(), binary.bounds_m(), atol=1e-6)
    np.testing.assert_array_equal(cells_of(text)[1], cells_of(binary)[1])


def test_binary_stl_is_parsed_raw_and_matches_trimesh(meshes_dir: Path) -> None:
    path = meshes_dir / "tm_busted.stl"
    mesh = load_mesh(path)
    reference = trimesh.load(path, process=False)
    assert isinstance(reference, trimesh.Trimesh)
    assert mesh.n_triangles == len(reference.faces) == 3878
    assert mesh.vertices_m.dtype == np.float64 and mesh.faces.dtype == np.int64
    np.testing.assert_array_equal(mesh.triangles_m, np.asarray(reference.triangles))


def test_path_as_str_or_path_and_type_from_suffix(tmp_path: Path) -> None:
    target = tmp_path / "box.PLY"
    target.write_bytes(file_bytes(make_box(), "ply"))
    from_path, from_str = load_mesh(target), load_mesh(str(target))
    np.testing.assert_array_equal(from_path.vertices_m, from_str.vertices_m)
    assert from_path.n_triangles == 12


# -- units and scale -------------------------------------------------------------------------


def test_unit_mm_scales_by_a_thousandth() -> None:
    data = file_bytes(make_box(), "stl")
    metres = load_mesh(data, "stl")
    millimetres = load_mesh(data, "stl", unit="mm")
    np.testing.assert_allclose(millimetres.vertices_m, metres.vertices_m * 0.001)
    both = load_mesh(data, "stl", unit="mm", scale=1000.0)
    np.testing.assert_allclose(both.vertices_m, metres.vertices_m)
    np.testing.assert_allclose(load_mesh(data, "stl", scale=2.0).vertices_m, metres.vertices_m * 2)


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_scale_raises(scale: float) -> None:
    with pytest.raises(ScaleError) as info:
        load_mesh(file_bytes(make_box(), "stl"), "stl", scale=scale)
    assert info.value.field == "scale"


def test_unknown_unit_raises() -> None:
    with pytest.raises(ScaleError) as info:
        load_mesh(file_bytes(make_box(), "stl"), "stl", unit="furlong")
    assert info.value.field == "unit"


# -- broken input ----------------------------------------------------------------------------


@pytest.mark.parametrize("file_type", sorted(SUPPORTED_FILE_TYPES))
def test_garbage_bytes_raise_mesh_format_error(file_type: str) -> None:
    rng = np.random.default_rng(7)
    for data in [b"", b"garbage, not a mesh", b"\x00\x01\x02" * 40, rng.bytes(1000)]:
        with pytest.raises(MeshFormatError) as info:
            load_mesh(data, file_type)
        assert info.value.field == "mesh"


def test_type_is_required_for_bytes_and_must_be_known() -> None:
    data = file_bytes(make_box(), "stl")
    with pytest.raises(MeshFormatError) as info:
        load_mesh(data)
    assert info.value.field == "file_type"
    with pytest.raises(MeshFormatError) as info:
        load_mesh(data, "dae")
    assert info.value.field == "file_type"
    assert load_mesh(data, ".STL").n_triangles == 12


def test_missing_file_raises(tmp_path: Path) -> None:
    with pytest.raises(MeshFormatError):
        load_mesh(tmp_path / "nowhere.stl")


def binary_stl(corners: NDArray[np.float32]) -> bytes:
    """A binary STL of (m, 3, 3) float32 corners."""
    records = np.zeros(
        corners.shape[0], dtype=[("n", "<f4", 3), ("c", "<f4", (3, 3)), ("a", "<u2")]
    )
    records["c"] = corners
    return b"\x00" * 80 + struct.pack("<I", corners.shape[0]) + records.tobytes()


def test_empty_and_non_finite_stl_raise() -> None:
    with pytest.raises(MeshFormatError, match="no triangles"):
        load_mesh(binary_stl(np.zeros((0, 3, 3), np.float32)), "stl")
    corners = np.eye(3, dtype=np.float32)[None].copy()
    corners[0, 1, 1] = np.nan
    with pytest.raises(MeshFormatError, match="non-finite"):
        load_mesh(binary_stl(corners), "stl")


def test_out_of_range_face_raises() -> None:
    mesh = TriangleMesh(vertices_m=np.eye(3), faces=np.array([[0, 1, 3]], dtype=np.int64))
    with pytest.raises(MeshFormatError):
        prepare(mesh)


# -- prepare ---------------------------------------------------------------------------------


def test_prepare_merges_vertices_and_drops_degenerate_faces() -> None:
    box = load_mesh(file_bytes(make_box(), "stl"), "stl")
    assert box.vertices_m.shape[0] == 36  # binary STL: three corners per facet
    extra = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]) + 5.0  # collinear
    vertices = np.concatenate([box.vertices_m, extra])
    faces = np.concatenate([box.faces, [[36, 37, 38], [0, 0, 1]]])
    prepared = prepare(TriangleMesh(vertices_m=vertices, faces=faces))
    assert prepared.mesh.vertices_m.shape[0] == 8  # merged, and the unused ones dropped
    assert prepared.report.degenerate_removed == 2
    assert prepared.report.output_triangles == 12
    assert prepared.report.bodies == 1
    assert prepared.report.open_edges == prepared.report.misoriented_edges == 0
    assert prepared.report.warnings == ()


def test_prepare_removes_same_orientation_duplicates() -> None:
    box = as_raw(make_box())
    doubled = TriangleMesh(box.vertices_m, np.concatenate([box.faces, box.faces[:5]]))
    assert voxelise(doubled).n_cells != voxelise(box).n_cells  # parity cancels the copies
    prepared = prepare(doubled)
    assert prepared.report.duplicates_removed == 5
    assert any("duplicate" in w for w in prepared.report.warnings)
    np.testing.assert_array_equal(voxelise(prepared.mesh).cells, voxelise(box).cells)


def test_prepare_halves_a_double_sided_mesh() -> None:
    box = as_raw(make_box())
    both_sides = TriangleMesh(box.vertices_m, np.concatenate([box.faces, box.faces[:, ::-1]]))
    prepared = prepare(both_sides)
    assert prepared.report.double_sided
    assert prepared.report.twin_pairs_removed == 12
    np.testing.assert_array_equal(prepared.mesh.faces, box.faces)


def test_prepare_keeps_a_double_sided_open_sheet_paired() -> None:
    # A lone sheet drawn from both sides bounds nothing: halving it would make it toggle
    # parity behind it, so its pairs stay and cancel.
    sheet = TriangleMesh(
        vertices_m=np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=np.float64),
        faces=np.array([[0, 1, 2], [0, 2, 3], [2, 1, 0], [3, 2, 0]], dtype=np.int64),
    )
    prepared = prepare(sheet)
    assert not prepared.report.double_sided
    assert prepared.report.opposite_pairs_kept == 2


def test_prepare_reports_bodies_of_the_shared_meshes(
    manifest: dict[str, dict[str, str]], manifest_mesh: MeshLoader
) -> None:
    for name, row in manifest.items():
        report = prepare(manifest_mesh(name)).report
        assert report.input_triangles == int(row["triangles"]), name
        if name == "tm_soup":
            assert report.bodies == 0 and report.loose_removed == 100  # all loose
        else:
            assert report.bodies == int(row["bodies"]), name


def test_prepare_rejects_an_all_degenerate_mesh() -> None:
    line = TriangleMesh(
        vertices_m=np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]),
        faces=np.array([[0, 1, 2]], dtype=np.int64),
    )
    with pytest.raises(MeshFormatError, match="degenerate"):
        prepare(line)


def as_raw(tm: trimesh.Trimesh) -> TriangleMesh:
    return TriangleMesh(
        vertices_m=np.asarray(tm.vertices, dtype=np.float64),
        faces=np.asarray(tm.faces, dtype=np.int64),
    )
