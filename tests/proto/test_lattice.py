"""Appendix A constants and the grid conventions."""

from __future__ import annotations

import numpy as np
import pytest

from proto import lattice


def test_appendix_a_values() -> None:
    assert lattice.PITCH_M == 0.075
    assert pytest.approx(0.0578, abs=5e-5) == lattice.CELL_MASS_KG
    assert pytest.approx(0.566, abs=5e-4) == lattice.CELL_WEIGHT_N
    assert pytest.approx(44.1) == lattice.ROBOT_WEIGHT_N
    assert (
        round(lattice.ROBOT_WEIGHT_N / lattice.CELL_WEIGHT_N) == 78
    )  # "one robot weighs 78 cell weights"
    assert lattice.SNAP_FIT_FRESH_N / lattice.SNAP_FIT_WORN_N == 5.0
    assert (
        round(lattice.CRUSHING_LOAD_MIN_N / (3 * lattice.SNAP_FIT_WORN_N)) == 417
    )  # C_max / 3T, §3.1.1
    assert (
        pytest.approx(lattice.BEARING_STRENGTH_PA, rel=0.01)
        == lattice.CRUSHING_LOAD_MIN_N / lattice.PITCH_M**2
    )


def test_cell_index_and_centre_are_inverse() -> None:
    rng = np.random.default_rng(0)
    idx = rng.integers(-50, 50, size=(200, 3))
    origin = np.array([0.3, -1.2, 0.0])
    assert np.array_equal(lattice.cell_index(lattice.cell_centre_m(idx, origin), origin), idx)
    assert lattice.cell_centre_m((0, 0, 0)).tolist() == [0.0375, 0.0375, 0.0375]


def test_half_voxel_heights() -> None:
    assert lattice.half_voxels_to_m(3) == pytest.approx(0.1125)
    assert lattice.m_to_half_voxels(0.1125) == 3
