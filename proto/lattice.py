"""Lattice constants and grid conventions: the one place they live.

Every number here is from Appendix A of the design document (Tables A.1 and A.2) unless its
docstring says otherwise. Services import these names; none writes the numbers again.

Grid conventions (§2.1.1, Appendix A):

* Z is up, units are metres, the world frame is right-handed.
* A grid is fixed by ``origin_m``, the world position of the *minimum corner* of cell
  ``(0, 0, 0)``, and the pitch ``PITCH_M``. Cell ``(i, j, k)`` spans
  ``origin_m + [i, i+1) * PITCH_M`` along x (and likewise along y, z); its centre is
  ``origin_m + (index + 0.5) * PITCH_M``.
* Layer ``k = 0`` stands on the ground plane ``z = origin_m[2]``.
* Heights that the elevator and the robot's stance reason about come in half-voxel steps
  (``HALF_PITCH_M``); a height in half-voxels is an integer ``h`` with ``z = h * HALF_PITCH_M``
  above the ground plane.
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

# -- Table A.2: geometry and material ---------------------------------------------------------

PITCH_M: Final[float] = 0.075
"""Lattice pitch a (Table A.2): 75 mm, the only supported pitch."""

HALF_PITCH_M: Final[float] = PITCH_M / 2.0

HALF_VOXELS_PER_VOXEL: Final[int] = 2
"""Heights are counted in half-voxels (``HALF_PITCH_M``): a full voxel is two."""
"""Half a cell, h in Table A.2; the unit of elevator and stance heights."""

DENSITY_KG_PER_M3: Final[float] = 137.0
"""Effective density rho of the timber voxel (Table A.2), fixed."""

CELL_MASS_KG: Final[float] = DENSITY_KG_PER_M3 * PITCH_M**3
"""Mass per cell, rho * a^3 = 0.0578 kg (Table A.2)."""

GRAVITY_M_PER_S2: Final[float] = 9.8
"""Gravitational acceleration g (Table A.2)."""

CELL_WEIGHT_N: Final[float] = CELL_MASS_KG * GRAVITY_M_PER_S2
"""Weight of one cell, 0.566 N (Table A.2)."""

ROBOT_MASS_KG: Final[float] = 4.5
"""Mass of one MILAbot v2 (Table A.2), injected through its feet (§3.1.5)."""

ROBOT_WEIGHT_N: Final[float] = ROBOT_MASS_KG * GRAVITY_M_PER_S2
"""Weight of one robot, 44.1 N: 78 cell weights (Table A.2)."""

GROUND_CONTACT_BELOW_CENTRE_M: Final[float] = 2.0 * HALF_PITCH_M
"""Ground contact plane at z_c - 2h (Table A.2): with z_c the centre height of a ground-layer
cell and h the half-cell, the plane lies this far below z_c (cell-relative, as the table says)."""

# -- Table A.1: measured capacities ----------------------------------------------------------

SNAP_FIT_FRESH_N: Final[float] = 40.0
"""Vertical snap-fit pull-apart capacity per cell, fresh (Table A.1); the design default."""

SNAP_FIT_WORN_N: Final[float] = 8.0
"""Vertical snap-fit capacity per cell after a few insert/remove cycles (Table A.1)."""

DOVETAIL_SIDE_N: Final[float] = 250.0
"""Side dovetail capacity, 2x2 to 2x2 (Table A.1). Reference only: side ties are not
design-limiting and the solver leaves them effectively unbounded (see LATERAL_BOUND_N)."""

CRUSHING_LOAD_MIN_N: Final[float] = 10_000.0
"""Block crushing load C_max, lower bound and design value (Table A.1)."""

CRUSHING_LOAD_MAX_N: Final[float] = 14_000.0
"""Block crushing load, upper bound of the measured range (Table A.1)."""

BEARING_STRENGTH_PA: Final[float] = 1.78e6
"""C_max spread over one 75 x 75 mm face (Table A.1); only the FE cross-check uses it."""

BEARING_STRENGTH_UPPER_PA: Final[float] = 2.49e6
"""Bearing strength at the upper crushing bound (Table A.1)."""

# -- Appendix A.2: solver constants ----------------------------------------------------------

LATERAL_BOUND_N: Final[float] = 1.0e6
"""Finite bound on side and lateral snap variables (Appendix A.2), to keep the LP bounded."""

STRICT_CAPACITY_EPS_N: Final[float] = 1.0e-4
"""epsilon of the strict capacity variant f <= T - epsilon (Appendix A.2)."""

OBJECTIVE_ALPHA: Final[float] = 1.0e-3
"""Weight alpha on the maximum tension in the objective of Algorithm 2 (Appendix A.2)."""

OBJECTIVE_BETA: Final[float] = 1.0e-6
"""Weight beta on the summed tension in the objective of Algorithm 2 (Appendix A.2)."""


# -- Grid conventions ------------------------------------------------------------------------


def cell_centre_m(index: ArrayLike, origin_m: ArrayLike = (0.0, 0.0, 0.0)) -> NDArray[np.float64]:
    """World position of cell centres.

    index: (..., 3) integer cell indices. origin_m: (3,) world position of cell (0,0,0)'s min
    corner. Returns (..., 3) float64 metres.
    """
    idx = np.asarray(index, dtype=np.float64)
    return np.asarray(origin_m, dtype=np.float64) + (idx + 0.5) * PITCH_M


def cell_index(point_m: ArrayLike, origin_m: ArrayLike = (0.0, 0.0, 0.0)) -> NDArray[np.int64]:
    """Index of the cell containing each point (cells are half-open, min corner included).

    point_m: (..., 3) world positions in metres. Returns (..., 3) int64.
    """
    rel = (np.asarray(point_m, dtype=np.float64) - np.asarray(origin_m, dtype=np.float64)) / PITCH_M
    return np.floor(rel).astype(np.int64)


def half_voxels_to_m(height_half_voxels: int) -> float:
    """Height above the ground plane, in metres, of an integer number of half-voxels."""
    return height_half_voxels * HALF_PITCH_M


def m_to_half_voxels(height_m: float) -> int:
    """Nearest whole number of half-voxels for a height above the ground plane."""
    return round(height_m / HALF_PITCH_M)
