"""What the voxeliser knows about a named structure (a Table D.3 row or a §6.3 shape)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StructureSpec:
    """One row of Table D.3 and what the generated mesh looks like.

    name: kebab-case id ("simple-bench"). title: the table's name ("Simple bench").
    voxels_table: the table's voxel count at 75 mm. role: the table's "role in this thesis"
    text, "" where the table leaves it blank. description: one line on the mesh and its
    bounding box in cells (x by y by z).
    """

    name: str
    title: str
    voxels_table: int
    role: str
    description: str
