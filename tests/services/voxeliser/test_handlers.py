"""The voxeliser's procedures as plain functions: what the bus hands them, what they answer."""

from __future__ import annotations

import numpy as np
import pytest

from proto.messages import Empty
from proto.voxeliser import MESH_FILE_TYPES, StructureMeshRequest, VoxeliseRequest
from services.voxeliser.errors import MeshFormatError, UnknownStructureError
from services.voxeliser.handlers import handle_structure_mesh, handle_structures, handle_voxelise
from services.voxeliser.structures import STRUCTURES


def test_structure_by_name_matches_the_table() -> None:
    reply = handle_voxelise(VoxeliseRequest(structure="simple-bench"))
    assert reply.source == "simple-bench"
    assert reply.n_cells == reply.grid.cells.shape[0] == 192
    assert reply.grid.cells.dtype == np.int32
    assert reply.grid.pitch_m == 0.075
    assert reply.grid.origin_m == (0.0, 0.0, 0.0)
    assert reply.warnings == []
    assert reply.per_axis_counts == (192, 192, 192)


def test_scaling_a_structure_scales_its_cells() -> None:
    half = handle_voxelise(VoxeliseRequest(structure="enclosed-bench", scale=0.5))
    full = handle_voxelise(VoxeliseRequest(structure="enclosed-bench"))
    assert half.n_cells == pytest.approx(full.n_cells / 8, rel=0.15)
    tiny = handle_voxelise(VoxeliseRequest(structure="enclosed-bench", unit="mm", scale=1000.0))
    assert tiny.n_cells == full.n_cells


@pytest.mark.parametrize("file_type", MESH_FILE_TYPES)
def test_exported_structures_voxelise_back_to_the_same_cells(file_type: str) -> None:
    exported = handle_structure_mesh(StructureMeshRequest(name="archway", file_type=file_type))
    assert exported.n_triangles > 0
    back = handle_voxelise(VoxeliseRequest(mesh=exported.mesh, file_type=file_type))
    direct = handle_voxelise(VoxeliseRequest(structure="archway"))
    assert np.array_equal(back.grid.cells, direct.grid.cells)


def test_listing_is_table_d3_then_the_generalisation_shapes() -> None:
    listing = handle_structures(Empty())
    table = [s for s in listing.structures if s.collection == "table-d3"]
    shapes = [s for s in listing.structures if s.collection == "generalisation"]
    assert [s.name for s in table] == [s.name for s in STRUCTURES]
    assert len(table) == 14 and table[-1].voxels_table == 9808
    assert len(shapes) >= 13 and all(s.name.startswith("gen-") for s in shapes)
    assert listing.structures == [*table, *shapes]


def test_bad_inputs_raise_the_services_errors() -> None:
    with pytest.raises(UnknownStructureError) as unknown:
        handle_voxelise(VoxeliseRequest(structure="eiffel-tower"))
    assert "simple-bench" in unknown.value.message
    with pytest.raises(MeshFormatError):
        handle_voxelise(VoxeliseRequest(mesh=b"\x00" * 10, file_type="stl"))
    with pytest.raises(UnknownStructureError):
        handle_structure_mesh(StructureMeshRequest(name="nope"))
