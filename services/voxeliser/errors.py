"""The voxeliser's exceptions: broken input, never a verdict.

    VoxeliserError            code, message, field: what the service turns into an ErrorReply
    ├── MeshFormatError       bytes that no loader reads, an unknown file type, an empty mesh
    ├── ScaleError            a unit or scale that is not a positive finite number
    ├── GridTooLargeError     the grid over the bounding box exceeds the cell cap
    └── UnknownStructureError a benchmark structure name that Table D.3 does not list
"""

from __future__ import annotations


class VoxeliserError(Exception):
    """Base of the voxeliser's errors; ``code`` and ``field`` go into the structured reply."""

    code: str = "voxeliser_error"

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field


class MeshFormatError(VoxeliserError):
    code = "bad_mesh"


class ScaleError(VoxeliserError):
    code = "bad_scale"


class GridTooLargeError(VoxeliserError):
    code = "grid_too_large"


class UnknownStructureError(VoxeliserError):
    code = "unknown_structure"
