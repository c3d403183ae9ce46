"""Robot load injection (§3.1.5, eq. 3.7) and point loads."""

from __future__ import annotations

import numpy as np
import pytest

from proto.lattice import GRAVITY_M_PER_S2, PITCH_M, ROBOT_WEIGHT_N
from services.stability.examples import running_bond
from services.stability.loads import foot_split, point_loads, robot_loads
from services.stability.model import MILABOT
from services.stability.structure import IndexedStructure, index_blocks
from services.stability.types import PointLoad, RobotStance

L1 = np.array([0.0, 0.0, 0.0])
L2 = np.array([4.0, 0.0, 0.0])


@pytest.mark.parametrize(
    ("com", "t"),
    [
        (None, 0.5),
        (np.array([1.0, 3.0, 2.0]), 0.25),  # projected onto the segment, height ignored
        (np.array([4.0, -1.0, 0.0]), 1.0),
        (np.array([-2.0, 0.0, 0.0]), 0.0),  # clamped
        (np.array([9.0, 0.0, 0.0]), 1.0),  # clamped
    ],
)
def test_foot_split_projects_and_clamps(com: np.ndarray | None, t: float) -> None:
    assert foot_split((L1, L2), com) == pytest.approx(t)


def test_coincident_feet_split_evenly() -> None:
    assert foot_split((L1, L1), np.array([3.0, 0.0, 0.0])) == 0.5


def _structure() -> IndexedStructure:
    return index_blocks(running_bond(12, 2, 2), MILABOT)


def test_robot_weight_is_spread_over_its_foot_cells() -> None:
    structure = _structure()
    foot_a = np.array([[0, 0, 1], [1, 0, 1]])
    foot_b = np.array([[6, 0, 1], [7, 0, 1]])
    # centre of mass a quarter of the way from foot a to foot b (centroids at x = 1 and 7 cells)
    com = (2.5 * PITCH_M, 0.5 * PITCH_M, 3 * PITCH_M)
    loads = robot_loads(structure, MILABOT, [RobotStance((foot_a, foot_b), com_m=com)])
    assert loads.total_n() == pytest.approx(ROBOT_WEIGHT_N)
    per_cell = dict(zip(map(int, loads.cell), loads.force_n, strict=True))
    on_a = [per_cell[int(i)] for i in structure.lookup(foot_a)]
    on_b = [per_cell[int(i)] for i in structure.lookup(foot_b)]
    assert on_a == pytest.approx([0.375 * ROBOT_WEIGHT_N] * 2)
    assert on_b == pytest.approx([0.125 * ROBOT_WEIGHT_N] * 2)


def test_robot_mass_is_its_own() -> None:
    structure = _structure()
    feet = (np.array([[0, 0, 1], [1, 0, 1]]), np.array([[0, 1, 1], [1, 1, 1]]))
    loads = robot_loads(structure, MILABOT, [RobotStance(feet, mass_kg=2.0)])
    assert loads.total_n() == pytest.approx(2.0 * GRAVITY_M_PER_S2)


def test_point_loads_land_on_their_cells() -> None:
    structure = _structure()
    loads = point_loads(structure, [PointLoad((3, 1, 1), 7.0), PointLoad((3, 1, 1), 1.0)])
    assert loads.total_n() == 8.0
    assert structure.cells[loads.cell].tolist() == [[3, 1, 1], [3, 1, 1]]
