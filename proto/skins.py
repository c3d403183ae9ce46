"""Skin panels as lattice geometry (§5.2): rigid modules that register on a face of the lattice
and cover a whole number of cells, 2x1 and 2x2 (§5.2.1), as wall skins on the four side faces
or top skins on upward faces.

A panel is named by the structure cells whose face it covers (``cells``, 2 or 4 of them, in
one plane) and that face (``face``: the outward normal). It is a plate ``PANEL_THICKNESS_M``
thick lying on that face, outside the structure: its volume is in the neighbouring (empty)
cells, the ``volume_cells``, which is where the robots' collision and stance checks meet it.
Its weight, ``PANEL_AREAL_MASS_KG_M2`` over its face, hangs on the blocks that own ``cells``.

Frames and units: lattice cells (i, j, k) at the 75 mm pitch, z up, k = 0 the ground course;
boxes in lattice metres with cell (0, 0, 0)'s minimum corner at the origin.
"""

from __future__ import annotations

from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from proto.lattice import GRAVITY_M_PER_S2, PITCH_M
from proto.messages import Index3, Message

Face = Literal["+x", "-x", "+y", "-y", "+z"]
FACES: Final[tuple[Face, ...]] = ("+x", "-x", "+y", "-y", "+z")
"""Faces a panel may cover: the four walls and the top (a soffit, -z, is not a skin here)."""

WALL_FACES: Final[tuple[Face, ...]] = ("+x", "-x", "+y", "-y")

NORMALS: Final[dict[Face, tuple[int, int, int]]] = {
    "+x": (1, 0, 0),
    "-x": (-1, 0, 0),
    "+y": (0, 1, 0),
    "-y": (0, -1, 0),
    "+z": (0, 0, 1),
}
"""Outward unit normal of each face, in cells."""

Module = Literal["2x1", "2x2"]
MODULE_CELLS: Final[dict[Module, int]] = {"2x1": 2, "2x2": 4}
"""Cells a module covers (§5.2.1's standard modules)."""

PANEL_THICKNESS_M: Final[float] = 0.012
"""A panel plate's thickness: 12 mm plywood, perforated (§5.2.2). The thesis gives no figure;
what matters to the pipeline is that the plate is outside the structure and thinner than a
cell, so it blocks the neighbouring cell's face for a robot's foot or body."""

PANEL_AREAL_MASS_KG_M2: Final[float] = 3.6
"""Mass per face area: 12 mm plywood (about 600 kg/m^3) cut to half its area by the pattern
(§5.2.2: "a fraction of a solid panel"). A 2x2 panel (0.15 m square) weighs 81 g, more than
one 75 mm voxel at the lattice's 137 kg/m^3 (58 g): panels matter to the force balance."""


class Panel(Message):
    """One skin panel: its module, the face it covers and the structure cells under it."""

    module: Module
    face: Face
    cells: list[Index3] = Field(min_length=2, max_length=4)


class SkinLayout(Message):
    """A structure's skin: panels in placing order (once ordered), and the exposed faces no
    panel covers (an opening the target asked for, or a face no module fits), per face."""

    panels: list[Panel]
    bare: dict[str, list[Index3]] = Field(default_factory=dict)
    openings: int = 0
    """Faces left uncovered because the target marks them as openings."""


def panel_area_m2(module: Module) -> float:
    """Face area a module covers, square metres."""
    return MODULE_CELLS[module] * PITCH_M * PITCH_M


def panel_mass_kg(module: Module) -> float:
    """A module's mass, kilograms."""
    return panel_area_m2(module) * PANEL_AREAL_MASS_KG_M2


def panel_weight_n(module: Module) -> float:
    """A module's weight, newtons."""
    return panel_mass_kg(module) * GRAVITY_M_PER_S2


def volume_cells(panel: Panel) -> NDArray[np.int64]:
    """(n, 3) the empty cells the plate lies in: each covered cell moved one along the face's
    normal."""
    normal = np.asarray(NORMALS[panel.face], dtype=np.int64)
    return np.asarray(panel.cells, dtype=np.int64).reshape(-1, 3) + normal


GROUND_REACH_COURSES: Final[int] = 2
"""A wall panel whose top row lies below this course is placed by a robot on the ground
beside the structure (its reach with the arm raised, two voxels); a higher one from a stance
on the top face of its top row of cells, reaching down the face (§5.2.3's reach rule)."""


def stance_cover_cells(panel: Panel) -> list[tuple[int, int, int]]:
    """The cells whose blocks would wall a panel in: the cells over its top row, where the
    robot stands to place it (none for a top skin or a panel reached from the ground)."""
    if panel.face == "+z":
        return []
    top = max(int(c[2]) for c in panel.cells)
    if top < GROUND_REACH_COURSES:
        return []
    return [(int(c[0]), int(c[1]), top + 1) for c in panel.cells if int(c[2]) == top]


def panel_box_m(panel: Panel) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The plate's axis-aligned box (lo, hi), lattice metres: the covered cells' face
    rectangle, extruded PANEL_THICKNESS_M outwards."""
    cells = np.asarray(panel.cells, dtype=np.float64).reshape(-1, 3)
    lo = cells.min(axis=0) * PITCH_M
    hi = (cells.max(axis=0) + 1.0) * PITCH_M
    axis = "xyz".index(panel.face[1])
    if panel.face[0] == "+":
        lo[axis] = hi[axis]
        hi[axis] = hi[axis] + PANEL_THICKNESS_M
    else:
        hi[axis] = lo[axis]
        lo[axis] = lo[axis] - PANEL_THICKNESS_M
    return lo, hi


def boxes_overlap(
    a: tuple[NDArray[np.float64], NDArray[np.float64]],
    b: tuple[NDArray[np.float64], NDArray[np.float64]],
    tol_m: float = 1e-9,
) -> bool:
    """Whether two closed boxes share volume (touching faces or edges do not count)."""
    return bool(np.all(np.minimum(a[1], b[1]) - np.maximum(a[0], b[0]) > tol_m))
