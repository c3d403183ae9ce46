"""The triangle mesh the voxeliser works on: plain arrays, no library types."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class TriangleMesh:
    """A triangle mesh in metres, Z up.

    vertices_m: (n_vertices, 3) float64, metres.
    faces: (n_faces, 3) int64 vertex indices, counter-clockwise seen from outside.
    """

    vertices_m: NDArray[np.float64]
    faces: NDArray[np.int64]

    @property
    def n_triangles(self) -> int:
        return int(self.faces.shape[0])

    @property
    def triangles_m(self) -> NDArray[np.float64]:
        """(n_faces, 3, 3) float64: the corner positions of every face, metres."""
        return self.vertices_m[self.faces]

    def bounds_m(self) -> NDArray[np.float64]:
        """(2, 3) float64: min and max corner of the axis-aligned bounding box."""
        if self.vertices_m.shape[0] == 0:
            return np.zeros((2, 3))
        return np.stack([self.vertices_m.min(axis=0), self.vertices_m.max(axis=0)])
