"""The voxeliser's exceptions: broken input, never a verdict.

VoxeliserError            code, message, field: what the service turns into an ErrorReply
├── MeshFormatError       bytes that no loader reads, an unknown file type, an empty mesh
├── ScaleError            a unit or scale that is not a positive finite number
├── GridTooLargeError     the grid over the bounding box exceeds the cell cap
├── MeshTooLargeError     a mesh over the byte, triangle or ray-test budget
└── UnknownStructureError a benchmark structure name that Table D.3 does not list
"""

from __future__ import annotations

from proto.errors import ServiceError


class VoxeliserError(ServiceError):
    """Base of the voxeliser's errors; ``code`` and ``field`` go into the structured reply."""

    code: str = "voxeliser_error"


class MeshFormatError(VoxeliserError):
    code = "bad_mesh"


class ScaleError(VoxeliserError):
    code = "bad_scale"


class GridTooLargeError(VoxeliserError):
    code = "grid_too_large"


class MeshTooLargeError(VoxeliserError):
    code = "mesh_too_large"


class UnknownStructureError(VoxeliserError):
    code = "unknown_structure"
