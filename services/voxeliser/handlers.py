"""The voxeliser's procedures as plain functions: request message in, reply message out.

No Zenoh here; ``service.py`` wires these to the bus. Load, clean and voxelise are timed
separately because loading a mesh costs more than voxelising it (field note, §6).
"""

from __future__ import annotations

import time

import numpy as np

from proto.messages import Empty, VoxelGrid
from proto.voxeliser import (
    UNIT_TO_M,
    StructureInfo,
    StructureList,
    StructureMeshReply,
    StructureMeshRequest,
    VoxeliseReply,
    VoxeliseRequest,
)
from services.voxeliser.errors import GridTooLargeError
from services.voxeliser.generalisation import GENERALISATION_SPECS
from services.voxeliser.mesh import TriangleMesh
from services.voxeliser.meshio import export_mesh, load_mesh, prepare
from services.voxeliser.structures import STRUCTURES, get_spec, structure_mesh
from services.voxeliser.voxelise import MAX_GRID_CELLS, voxelise


def _mesh_for(request: VoxeliseRequest) -> tuple[str, TriangleMesh]:
    if request.structure is not None:
        get_spec(request.structure)  # raises UnknownStructureError with the valid names
        mesh = structure_mesh(request.structure)
        factor = UNIT_TO_M[request.unit or "m"] * (request.scale or 1.0)
        if factor != 1.0:
            mesh = TriangleMesh(mesh.vertices_m * factor, mesh.faces)
        return request.structure, mesh
    assert request.mesh is not None  # the request's validator guarantees one source
    return "mesh", load_mesh(request.mesh, request.file_type, request.unit, request.scale)


def _max_cells(request: VoxeliseRequest) -> int:
    """The request's cell cap: it may lower MAX_GRID_CELLS, never raise it."""
    if request.max_cells is None:
        return MAX_GRID_CELLS
    if request.max_cells > MAX_GRID_CELLS:
        raise GridTooLargeError(
            f"max_cells {request.max_cells:,} is over the service's cap of {MAX_GRID_CELLS:,}",
            field="max_cells",
        )
    return request.max_cells


def handle_voxelise(request: VoxeliseRequest) -> VoxeliseReply:
    """Load (or generate), clean and voxelise one mesh at the 75 mm pitch."""
    max_cells = _max_cells(request)
    t0 = time.perf_counter()
    source, mesh = _mesh_for(request)
    prepared = prepare(mesh)
    t1 = time.perf_counter()
    result = voxelise(prepared.mesh, max_cells=max_cells)
    t2 = time.perf_counter()
    origin = tuple(float(v) for v in result.origin_m)
    shape = tuple(int(n) for n in result.shape)
    counts = tuple(int(n) for n in result.per_axis_counts)
    return VoxeliseReply(
        source=source,
        grid=VoxelGrid(
            origin_m=(origin[0], origin[1], origin[2]),
            pitch_m=result.pitch_m,
            shape=(shape[0], shape[1], shape[2]),
            cells=np.ascontiguousarray(result.cells, dtype=np.int32),
        ),
        n_cells=int(result.cells.shape[0]),
        n_triangles=prepared.report.input_triangles,
        n_bodies=prepared.report.bodies,
        per_axis_counts=(counts[0], counts[1], counts[2]),
        disagreement_fraction=float(result.disagreement_fraction),
        warnings=[*prepared.report.warnings, *result.warnings],
        load_s=t1 - t0,
        voxelise_s=t2 - t1,
    )


def handle_structures(_request: Empty) -> StructureList:
    """The benchmark structures of Table D.3, then the generalisation shapes of §6.3."""
    collections = [("table-d3", STRUCTURES), ("generalisation", GENERALISATION_SPECS)]
    return StructureList(
        structures=[
            StructureInfo(
                name=s.name,
                title=s.title,
                voxels_table=s.voxels_table,
                role=s.role,
                description=s.description,
                collection=collection,
            )
            for collection, specs in collections
            for s in specs
        ]
    )


def handle_structure_mesh(request: StructureMeshRequest) -> StructureMeshReply:
    """One benchmark structure's mesh as file bytes (metres, Z up)."""
    mesh = structure_mesh(request.name)
    return StructureMeshReply(
        name=request.name,
        file_type=request.file_type,
        mesh=export_mesh(mesh, request.file_type),
        n_triangles=mesh.n_triangles,
    )
