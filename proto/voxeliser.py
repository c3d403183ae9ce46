"""Calls of the voxeliser service (§2.1.1, Table D.3)."""

from __future__ import annotations

from typing import Final, Literal, Self

from pydantic import Field, model_validator

from proto.messages import Empty, Message, VoxelGrid
from proto.procedures import Procedure

MeshFileType = Literal["stl", "obj", "ply", "off", "glb"]
MESH_FILE_TYPES: Final[tuple[str, ...]] = ("stl", "obj", "ply", "off", "glb")

MeshUnit = Literal["m", "cm", "mm", "in"]
UNIT_TO_M: Final[dict[str, float]] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
"""Length of one file unit in metres. STL carries no unit, so the caller has to say."""


class VoxeliseRequest(Message):
    """Voxelise a mesh given as file bytes, or a benchmark structure given by name."""

    mesh: bytes | None = Field(default=None, description="the mesh file's bytes")
    file_type: MeshFileType | None = Field(default=None, description="format of ``mesh``")
    structure: str | None = Field(default=None, description="a Table D.3 name, e.g. simple-bench")
    unit: MeshUnit | None = Field(default=None, description="unit of the file's coordinates")
    scale: float | None = Field(default=None, gt=0.0, description="factor to metres")
    max_cells: int | None = Field(default=None, gt=0, description="cap on the grid's cells")

    @model_validator(mode="after")
    def _one_source(self) -> Self:
        if (self.mesh is None) == (self.structure is None):
            raise ValueError("give exactly one of mesh (with file_type) or structure")
        if self.mesh is not None and self.file_type is None:
            raise ValueError("a mesh needs its file_type (stl, obj, ply, off, glb)")
        return self


class VoxeliseReply(Message):
    """The occupied cells and what the voxeliser noticed on the way."""

    source: str = Field(description="the structure name or 'mesh'")
    grid: VoxelGrid
    n_cells: int
    n_triangles: int
    n_bodies: int
    per_axis_counts: tuple[int, int, int]
    disagreement_fraction: float = Field(ge=0.0, le=1.0)
    warnings: list[str]
    load_s: float
    voxelise_s: float


class StructureInfo(Message):
    """One named structure: a benchmark of Table D.3 or a generalisation shape of §6.3
    (``collection``; a shape's ``voxels_table`` is its exact voxel count)."""

    name: str
    title: str
    voxels_table: int
    role: str
    description: str
    collection: Literal["table-d3", "generalisation"] = "table-d3"


class StructureList(Message):
    structures: list[StructureInfo]


class StructureMeshRequest(Message):
    name: str
    file_type: MeshFileType = "stl"


class StructureMeshReply(Message):
    name: str
    file_type: MeshFileType
    mesh: bytes
    n_triangles: int


SERVICE: Final[str] = "voxeliser"

VOXELISE: Final = Procedure(SERVICE, "voxelise", VoxeliseRequest, VoxeliseReply)
STRUCTURES: Final = Procedure(SERVICE, "structures", Empty, StructureList)
STRUCTURE_MESH: Final = Procedure(
    SERVICE, "structure_mesh", StructureMeshRequest, StructureMeshReply
)
