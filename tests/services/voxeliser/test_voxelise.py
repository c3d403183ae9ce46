"""The three-axis parity voxeliser: exact counts on constructed meshes, agreement with
independent references on the shared real meshes, and its failure modes."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import trimesh
from numpy.typing import NDArray

from proto.lattice import PITCH_M
from services.voxeliser.errors import GridTooLargeError, MeshFormatError, ScaleError
from services.voxeliser.mesh import TriangleMesh
from services.voxeliser.meshio import prepare
from services.voxeliser.voxelise import (
    MAX_GRID_CELLS,
    VoxelResult,
    plan_grid,
    voxelise,
    voxelise_prepared,
)

CellMesh = Callable[..., TriangleMesh]
MeshLoader = Callable[[str], TriangleMesh]
Reference = Callable[[TriangleMesh, NDArray[np.float64]], NDArray[Any]]


def as_mesh(tm: trimesh.Trimesh) -> TriangleMesh:
    return TriangleMesh(
        vertices_m=np.asarray(tm.vertices, dtype=np.float64),
        faces=np.asarray(tm.faces, dtype=np.int64),
    )


def rotation_matrix(axis: tuple[float, float, float], angle: float) -> NDArray[np.float64]:
    """(3, 3) rotation by angle (radians) about axis (Rodrigues)."""
    k = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    rotation: NDArray[np.float64] = (
        np.eye(3) + math.sin(angle) * cross + (1.0 - math.cos(angle)) * (cross @ cross)
    )
    return rotation


def grid_centres(result: VoxelResult) -> NDArray[np.float64]:
    """(nx*ny*nz, 3) centres of every grid cell in C order, metres."""
    index = np.argwhere(np.ones(result.shape, dtype=np.bool_))
    return result.origin_m + (index + 0.5) * result.pitch_m


# -- constructed meshes ----------------------------------------------------------------------


def test_cube_of_ten_cells_a_side_gives_exactly_1000() -> None:
    side = 10 * PITCH_M
    box = trimesh.creation.box(extents=(side, side, side))
    box.apply_translation((side / 2 + 1.3, side / 2 - 2.1, side / 2 + 0.4))
    result = voxelise(prepare(as_mesh(box)).mesh)
    assert result.shape == (10, 10, 10)
    assert result.n_cells == 1000
    assert result.per_axis_counts == (1000, 1000, 1000)
    assert result.disagreement_fraction == 0.0
    assert result.warnings == ()
    np.testing.assert_allclose(result.origin_m, (1.3, -2.1, 0.4))


def test_box_off_the_pitch_counts_the_centres_inside() -> None:
    extents = np.array([0.52, 0.31, 0.10])
    box = trimesh.creation.box(extents=extents)
    result = voxelise(as_mesh(box))
    # The grid starts at the box's minimum corner; along each axis the centres inside are
    # those with (i + 0.5) * pitch < extent.
    per_axis = np.ceil(extents / PITCH_M - 0.5).astype(int)
    assert result.shape == (7, 5, 2)
    assert result.n_cells == int(np.prod(per_axis)) == 7 * 4 * 1


def test_rotated_box_matches_the_analytic_point_test() -> None:
    extents = np.array([0.9, 0.4, 0.55])
    box = trimesh.creation.box(extents=extents)
    rotation = rotation_matrix((0.3, -0.7, 1.1), 0.9)
    box.apply_transform(np.block([[rotation, np.zeros((3, 1))], [np.zeros((1, 3)), 1.0]]))
    result = voxelise(as_mesh(box))
    local = grid_centres(result) @ rotation  # back into the box's own frame
    expected = (np.abs(local) < extents / 2).all(axis=1).reshape(result.shape)
    assert result.n_cells == int(expected.sum())
    np.testing.assert_array_equal(result.occupancy, expected)


def test_sphere_matches_its_volume_within_two_percent() -> None:
    radius = 0.6
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    result = voxelise(as_mesh(sphere))
    analytic = 4.0 / 3.0 * np.pi * radius**3 / PITCH_M**3
    assert result.n_cells == pytest.approx(analytic, rel=0.02)
    assert result.disagreement_fraction == 0.0


@pytest.mark.parametrize("seed", range(8))
def test_boundary_of_a_random_cell_set_gives_back_that_set(seed: int, cell_mesh: CellMesh) -> None:
    rng = np.random.default_rng(seed)
    occupied = rng.random(tuple(rng.integers(2, 14, size=3))) < 0.45
    occupied[0, 0, 0] = occupied[-1, -1, -1] = True  # the set spans the whole box
    mesh = cell_mesh(occupied, origin_m=rng.normal(size=3))
    result = voxelise(prepare(mesh).mesh)
    assert result.shape == occupied.shape
    np.testing.assert_array_equal(result.occupancy, occupied)
    assert result.disagreement_fraction == 0.0


def test_touching_cubes_cancel_their_shared_faces(cell_mesh: CellMesh) -> None:
    # One closed cube per cell: > 90 % of the faces have an opposite twin, yet this is not a
    # double-sided mesh, and halving the pairs would leave sheets inside the solid.
    occupied = np.ones((6, 5, 4), dtype=np.bool_)
    occupied[2:4, 1:3, 1:] = False  # a notch, so that not every face is interior
    prepared = prepare(cell_mesh(occupied, closed_cubes=True))
    assert not prepared.report.double_sided
    assert prepared.report.opposite_pairs_kept > 0
    result = voxelise(prepared.mesh)
    np.testing.assert_array_equal(result.occupancy, occupied)


def test_face_orientation_does_not_change_the_cells(manifest_mesh: MeshLoader) -> None:
    prepared = prepare(manifest_mesh("tm_busted")).mesh
    flip = np.random.default_rng(3).random(prepared.n_triangles) < 0.5
    faces = prepared.faces.copy()
    faces[flip] = faces[flip][:, ::-1]
    flipped = voxelise(TriangleMesh(vertices_m=prepared.vertices_m, faces=faces))
    np.testing.assert_array_equal(flipped.occupancy, voxelise(prepared).occupancy)


def test_result_layout() -> None:
    result = voxelise(as_mesh(trimesh.creation.icosphere(subdivisions=2, radius=0.3)))
    assert result.cells.dtype == np.int32 and result.cells.shape[1] == 3
    order = np.lexsort(result.cells.T[::-1])
    np.testing.assert_array_equal(order, np.arange(result.n_cells))
    np.testing.assert_array_equal(np.argwhere(result.occupancy), result.cells)
    assert result.occupancy.shape == result.shape and result.pitch_m == PITCH_M
    assert sum(result.per_axis_counts) >= 2 * result.n_cells
    np.testing.assert_allclose(np.abs(result.centres_m()).max(), 0.3, atol=PITCH_M)


def test_identical_result_twice(manifest_mesh: MeshLoader) -> None:
    mesh = prepare(manifest_mesh("gz_bus_shelter")).mesh
    first, second = voxelise(mesh), voxelise(mesh)
    np.testing.assert_array_equal(first.cells, second.cells)
    np.testing.assert_array_equal(first.origin_m, second.origin_m)
    assert first.per_axis_counts == second.per_axis_counts
    assert first.warnings == second.warnings


# -- the shared real meshes ------------------------------------------------------------------

# Closed (or effectively closed) meshes from the manifest, against libigl's winding number
# (|w| >= 0.5 at the cell centres). "union": 1 - XOR / (cells either calls inside), the
# stricter measure, asserted >= 99 % where it holds. "grid": cells where both agree over all
# grid cells, used where the union measure fails for a reason that is not a voxeliser error:
#   tm_featuretype: all 26 differing centres lie exactly on the surface (w = 0.500);
#   aws_shoe_rack: 36 centres where two shelves interpenetrate (w = 2): parity counts two
#     crossings there and calls them outside, the known limit of parity on overlapping solids.
# tm_multibody is not here: its faces are inconsistently wound, so its winding number is no
# reference (see test_multibody_with_inconsistent_winding).
WINDING_REFERENCE = [
    ("gz_nist_stairs", "union"),
    ("gz_bus_shelter", "union"),
    ("tm_busted", "union"),
    ("aws_chair_a", "union"),
    ("tm_wallhole", "union"),
    ("gz_pier", "union"),
    ("tm_teapot", "union"),
    ("gz_cafe_table", "union"),  # after prepare has halved its double-sided faces
    ("tm_featuretype", "grid"),
    ("aws_shoe_rack", "grid"),
]


@pytest.mark.parametrize(("name", "measure"), WINDING_REFERENCE)
def test_agrees_with_the_winding_number(
    name: str,
    measure: str,
    manifest_mesh: MeshLoader,
    winding_number: Reference,
    record_property: Callable[..., None],
) -> None:
    prepared = prepare(manifest_mesh(name))
    result = voxelise_prepared(prepared)
    reference = (np.abs(winding_number(prepared.mesh, grid_centres(result))) >= 0.5).reshape(
        result.shape
    )
    xor = int((reference ^ result.occupancy).sum())
    union = int((reference | result.occupancy).sum())
    agreement = {"union": 1.0 - xor / union, "grid": 1.0 - xor / reference.size}
    record_property("agreement", {**agreement, "xor": xor, "union": union})
    assert agreement[measure] >= 0.99, (name, result.n_cells, int(reference.sum()), agreement)


def test_multibody_with_inconsistent_winding(
    manifest_mesh: MeshLoader, skew_parity: Reference
) -> None:
    # Two boxes whose faces are wound inconsistently (trimesh: winding not consistent). Parity
    # does not look at orientation; a brute-force parity along a skew ray is the reference.
    prepared = prepare(manifest_mesh("tm_multibody"))
    assert prepared.report.bodies == 2
    assert prepared.report.misoriented_edges > 0
    result = voxelise_prepared(prepared)
    reference = skew_parity(prepared.mesh, grid_centres(result)).reshape(result.shape)
    assert result.n_cells == 1704
    assert int((reference ^ result.occupancy).sum()) == 0
    assert result.disagreement_fraction == 0.0


def test_every_shared_mesh_voxelises(
    manifest: dict[str, dict[str, str]], manifest_mesh: MeshLoader
) -> None:
    assert len(manifest) >= 16
    for name in manifest:
        result = voxelise_prepared(prepare(manifest_mesh(name)))
        assert 0.0 <= result.disagreement_fraction <= 1.0
        assert all(n >= 0 for n in result.per_axis_counts)
        assert result.n_cells <= int(np.prod(result.shape)) <= MAX_GRID_CELLS


def test_triangle_soup_has_no_inside_and_says_so(manifest_mesh: MeshLoader) -> None:
    prepared = prepare(manifest_mesh("tm_soup"))
    assert prepared.report.loose_removed == 100
    result = voxelise_prepared(prepared)
    assert result.n_cells == 0
    assert result.shape == (19, 19, 19)  # the grid still covers the input
    assert any("loose triangles" in w for w in result.warnings)
    assert any("no cell is inside" in w for w in result.warnings)


def test_soup_unprepared_is_flagged_as_leaking(manifest_mesh: MeshLoader) -> None:
    # Straight to the voxeliser, the loose triangles toggle parity at random; the three axes
    # then disagree on most cells, which is what the disagreement warning is for.
    result = voxelise(manifest_mesh("tm_soup"))
    assert result.disagreement_fraction > 0.5
    assert any("likely leaks" in w for w in result.warnings)


def test_double_sided_cafe_table_still_gives_a_solid(manifest_mesh: MeshLoader) -> None:
    raw = manifest_mesh("gz_cafe_table")
    assert voxelise(raw).n_cells == 0  # every face cancels its twin
    prepared = prepare(raw)
    assert prepared.report.double_sided
    assert prepared.report.twin_pairs_removed == 34
    assert prepared.report.output_triangles == 34
    result = voxelise_prepared(prepared)
    assert result.n_cells == 3184  # the field note's count after removing the twins
    assert any("double-sided" in w for w in result.warnings)


# -- failure modes ---------------------------------------------------------------------------


def test_grid_over_the_cap_raises() -> None:
    box = as_mesh(trimesh.creation.box(extents=(30.0, 20.0, 10.0)))  # a mm file read as metres
    with pytest.raises(GridTooLargeError) as info:
        voxelise(box)
    message = info.value.message
    assert "400 x 267 x 134" in message and "14,311,200" in message and "--unit" in message
    assert info.value.field == "scale"
    with pytest.raises(GridTooLargeError):
        plan_grid(as_mesh(trimesh.creation.box(extents=(1.0, 1.0, 1.0))), max_cells=1000)
    assert plan_grid(as_mesh(trimesh.creation.box(extents=(1.0, 1.0, 1.0))))[1] == (14, 14, 14)


def test_open_surface_encloses_nothing() -> None:
    square = TriangleMesh(
        vertices_m=np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=np.float64),
        faces=np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64),
    )
    result = voxelise_prepared(prepare(square))
    assert result.shape == (14, 14, 1)
    assert result.n_cells == 0
    assert any("no cell is inside" in w for w in result.warnings)
    assert any("open" in w for w in result.warnings)


@pytest.mark.parametrize("pitch", [0.0, -0.075, float("nan"), float("inf")])
def test_bad_pitch_raises(pitch: float) -> None:
    with pytest.raises(ScaleError):
        voxelise(as_mesh(trimesh.creation.box()), pitch_m=pitch)


def test_mesh_without_vertices_raises() -> None:
    empty = TriangleMesh(vertices_m=np.zeros((0, 3)), faces=np.zeros((0, 3), dtype=np.int64))
    with pytest.raises(MeshFormatError):
        voxelise(empty)


def test_a_mesh_smaller_than_a_cell_says_so() -> None:
    box = trimesh.creation.box(extents=(0.01, 0.02, 0.03))
    result = voxelise(
        TriangleMesh(np.asarray(box.vertices, float), np.asarray(box.faces, np.int64))
    )
    assert result.n_cells == 0
    assert any("less than one 75 mm cell" in w for w in result.warnings)
