"""The FE cross-check (§3.1.1, Figure 3.2): beam theory, equilibrium, linearity, symmetry, and
the staircase on which it and the force balance disagree."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from proto.lattice import CELL_WEIGHT_N, GRAVITY_M_PER_S2, PITCH_M, ROBOT_WEIGHT_N
from services.stability.equilibrium import analyse
from services.stability.errors import BadLoadError, BadStructureError, BlockOutsideGridError
from services.stability.examples import staircase, staircase_robot
from services.stability.fe import (
    FE_BEARING_STRENGTH_PA,
    FE_DENSITY_KG_PER_M3,
    FE_MAX_ELEMENTS,
    YOUNGS_MODULUS_PA,
    FeLoadError,
    FeStructureError,
    HexMesh,
    fe_analyse,
    mesh_cells,
    self_weight_n,
    solve_mesh,
)
from services.stability.types import Block, RobotStance

BEAM_TOLERANCE = 0.10
"""The issue's acceptance bound on FE against Euler-Bernoulli."""


def box_cells(nx: int, ny: int, nz: int, origin: tuple[int, int, int] = (0, 0, 0)) -> NDArray:
    """(nx ny nz, 3) int64 cells of a box with min cell ``origin``."""
    grid = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1)
    return grid.reshape(-1, 3).astype(np.int64) + np.asarray(origin, dtype=np.int64)


def clamped_beam(length_cells: int, width_cells: int, refine: int) -> tuple[HexMesh, NDArray]:
    """A square beam along +x from x = 0, the mesh and its clamp (every node on x = 0)."""
    mesh = mesh_cells(box_cells(length_cells, width_cells, width_cells), refine)
    return mesh, np.isclose(mesh.nodes_m[:, 0], 0.0)


def end_face_load_n(mesh: HexMesh, length_m: float, force_n: float) -> NDArray:
    """(n_nodes, 3) a downward resultant ``force_n`` spread evenly over the end face x = L:
    tributary weights 1, 2, ..., 2, 1 along y and z, the consistent load of a uniform traction."""
    end = np.isclose(mesh.nodes_m[:, 0], length_m)
    jy = np.rint(mesh.nodes_m[end, 1] / mesh.size_m).astype(np.int64)
    jz = np.rint(mesh.nodes_m[end, 2] / mesh.size_m).astype(np.int64)
    n = int(jy.max())
    weight = np.full(n + 1, 2.0)
    weight[[0, -1]] = 1.0
    weight /= weight.sum()
    force = np.zeros((mesh.n_nodes, 3))
    force[end, 2] = -force_n * weight[jy] * weight[jz]
    return force


def tip_deflection_m(mesh: HexMesh, displacement_m: NDArray, length_m: float) -> float:
    """Mean downward displacement of the end face's nodes."""
    end = np.isclose(mesh.nodes_m[:, 0], length_m)
    return float(-displacement_m[end, 2].mean())


@pytest.mark.parametrize(
    ("length_cells", "width_cells", "refine"), [(20, 1, 1), (24, 2, 1), (16, 2, 2)]
)
def test_cantilever_under_self_weight_matches_euler_bernoulli(
    length_cells: int, width_cells: int, refine: int
) -> None:
    mesh, clamp = clamped_beam(length_cells, width_cells, refine)
    weight = self_weight_n(mesh, np.full(mesh.n_elements, FE_DENSITY_KG_PER_M3))
    solution = solve_mesh(mesh, clamp, weight)
    length_m, side_m = length_cells * PITCH_M, width_cells * PITCH_M
    load_n_per_m = FE_DENSITY_KG_PER_M3 * GRAVITY_M_PER_S2 * side_m**2
    second_moment_m4 = side_m**4 / 12.0
    expected_m = load_n_per_m * length_m**4 / (8.0 * YOUNGS_MODULUS_PA * second_moment_m4)
    got_m = tip_deflection_m(mesh, solution.displacement_m, length_m)
    assert got_m == pytest.approx(expected_m, rel=BEAM_TOLERANCE)


@pytest.mark.parametrize(("length_cells", "width_cells", "refine"), [(20, 1, 1), (16, 2, 2)])
def test_cantilever_under_tip_load_matches_euler_bernoulli(
    length_cells: int, width_cells: int, refine: int
) -> None:
    mesh, clamp = clamped_beam(length_cells, width_cells, refine)
    length_m, side_m = length_cells * PITCH_M, width_cells * PITCH_M
    tip_n = 10.0
    solution = solve_mesh(mesh, clamp, end_face_load_n(mesh, length_m, tip_n))
    expected_m = tip_n * length_m**3 / (3.0 * YOUNGS_MODULUS_PA * side_m**4 / 12.0)
    got_m = tip_deflection_m(mesh, solution.displacement_m, length_m)
    assert got_m == pytest.approx(expected_m, rel=BEAM_TOLERANCE)
    assert solution.reaction_n == pytest.approx([0.0, 0.0, tip_n], abs=1e-6)


def test_grounded_column_shortens_by_rho_g_h_squared_over_2e() -> None:
    layers = 20
    report = fe_analyse([Block("column", box_cells(1, 1, layers))])
    height_m = layers * PITCH_M
    top = np.isclose(report.nodes_m[:, 2], height_m)
    shortening_m = float(-report.displacement_m[top, 2].mean())
    expected_m = FE_DENSITY_KG_PER_M3 * GRAVITY_M_PER_S2 * height_m**2 / (2.0 * YOUNGS_MODULUS_PA)
    assert shortening_m == pytest.approx(expected_m, rel=0.03)
    # the base carries the weight, rho g H, spread over the column's face
    assert report.peak_von_mises_pa == pytest.approx(
        FE_DENSITY_KG_PER_M3 * GRAVITY_M_PER_S2 * height_m, rel=0.1
    )


def test_ground_reaction_balances_self_weight_and_robot() -> None:
    blocks = staircase()
    report = fe_analyse(blocks, [staircase_robot()])
    weight_n = sum(len(b.cells) for b in blocks) * CELL_WEIGHT_N + ROBOT_WEIGHT_N
    assert report.applied_load_n == pytest.approx(weight_n, rel=1e-12)
    assert report.ground_reaction_n == pytest.approx([0.0, 0.0, weight_n], abs=1e-6)
    ground_nodes = int(np.count_nonzero(report.nodes_m[:, 2] == 0.0))
    assert report.n_dofs == 3 * (report.n_nodes - ground_nodes)


def test_explicit_block_mass_sets_its_density() -> None:
    cells = box_cells(2, 2, 1)
    light = fe_analyse([Block("b", cells)])
    heavy = fe_analyse([Block("b", cells, mass_kg=2.0 * 4 * CELL_WEIGHT_N / GRAVITY_M_PER_S2)])
    assert heavy.applied_load_n == pytest.approx(2.0 * light.applied_load_n)
    assert heavy.max_displacement_m == pytest.approx(2.0 * light.max_displacement_m)


def test_staircase_fe_and_force_balance_disagree() -> None:
    """Figure 3.2's point: the bonded continuum barely moves and stays far below bearing
    strength with the robot on the top step, while the force balance rejects the state.

    The thesis's numbers are not what this code gives, and the test pins what it does give:
    the figure's 0.0413 cm peak is about this model's bare-structure peak (0.40 mm); with the
    robot the peak is 3.8 mm at refine = 1 (and grows with refinement, 5.6 mm at 4, the
    single-cell corner joints being re-entrant), though each joint adds under a millimetre.
    The force balance fails two of six blocks (s1 over its snap capacity, s5 unbalanced), not
    the four the caption states."""
    bare = fe_analyse(staircase())
    loaded = fe_analyse(staircase(), [staircase_robot()])
    assert bare.within_bearing and loaded.within_bearing
    assert loaded.peak_von_mises_pa < 0.1 * FE_BEARING_STRENGTH_PA
    assert bare.max_displacement_m < 1e-3
    assert loaded.max_displacement_m > 5.0 * bare.max_displacement_m
    assert loaded.max_displacement_m < 5e-3
    # the top step moves most; each step adds less than a millimetre to the one below it
    assert loaded.block_ids[int(np.argmax(loaded.block_max_displacement_m))] == "s5"
    assert loaded.block_max_displacement_m.max() == pytest.approx(loaded.max_displacement_m)
    assert np.all(np.diff(loaded.block_max_displacement_m) > 0.0)
    assert np.all(np.diff(loaded.block_max_displacement_m) < 1e-3)

    assert analyse(staircase()).stable
    balance = analyse(staircase(), [staircase_robot()])
    assert not balance.stable
    assert {v.block_id: v.status for v in balance.failing} == {
        "s1": "snap_over_capacity",
        "s5": "residual",
    }


def test_refining_raises_peak_stress_far_more_than_peak_displacement() -> None:
    """§3.1.1: refining the staircase raises the peak von Mises stress at the corner joints
    far more than it moves the peak displacement."""
    stance = [staircase_robot()]
    coarse = fe_analyse(staircase(), stance, refine=1)
    fine = fe_analyse(staircase(), stance, refine=3)
    stress_growth = fine.peak_von_mises_pa / coarse.peak_von_mises_pa
    displacement_growth = fine.max_displacement_m / coarse.max_displacement_m
    assert stress_growth > 2.5
    assert 1.0 < displacement_growth < 1.6


def test_doubling_the_load_doubles_the_displacement() -> None:
    mesh, clamp = clamped_beam(6, 2, 1)
    weight = self_weight_n(mesh, np.full(mesh.n_elements, FE_DENSITY_KG_PER_M3))
    once = solve_mesh(mesh, clamp, weight)
    twice = solve_mesh(mesh, clamp, 2.0 * weight)
    np.testing.assert_allclose(twice.displacement_m, 2.0 * once.displacement_m, rtol=1e-9)
    np.testing.assert_allclose(twice.von_mises_pa, 2.0 * once.von_mises_pa, rtol=1e-9)

    blocks = staircase()
    bare = fe_analyse(blocks).displacement_m
    robot = staircase_robot()
    heavy = RobotStance(robot.feet_cells, mass_kg=2.0 * robot.mass_kg)
    one = fe_analyse(blocks, [robot]).displacement_m - bare
    two = fe_analyse(blocks, [heavy]).displacement_m - bare
    np.testing.assert_allclose(two, 2.0 * one, rtol=1e-8, atol=1e-15)


def test_mirror_symmetric_structure_deflects_symmetrically() -> None:
    """A T: a 2x2 pier and a 10x2 bar on it, symmetric about x = a and y = a; with a robot on
    each end, also placed symmetrically."""
    pier = Block("pier", box_cells(2, 2, 3))
    bar = Block("bar", box_cells(10, 2, 1, origin=(-4, 0, 3)))
    feet_left = (
        np.array([[-4, 0, 3], [-3, 0, 3]], dtype=np.int64),
        np.array([[-4, 1, 3], [-3, 1, 3]], dtype=np.int64),
    )
    feet_right = (
        np.array([[5, 0, 3], [4, 0, 3]], dtype=np.int64),
        np.array([[5, 1, 3], [4, 1, 3]], dtype=np.int64),
    )
    report = fe_analyse([pier, bar], [RobotStance(feet_left), RobotStance(feet_right)], refine=2)
    nodes, u = report.nodes_m, report.displacement_m
    centre_m = PITCH_M  # both mirror planes x = a and y = a

    def index_of(points: NDArray) -> NDArray:
        keys = np.round(points / PITCH_M * 4).astype(np.int64) @ np.array([10**6, 10**3, 1])
        node_keys = np.round(nodes / PITCH_M * 4).astype(np.int64) @ np.array([10**6, 10**3, 1])
        order = np.argsort(node_keys)
        found = order[np.searchsorted(node_keys[order], keys)]
        assert np.array_equal(node_keys[found], keys)
        return found

    mirror_x = index_of(nodes * [-1, 1, 1] + [2 * centre_m, 0, 0])
    np.testing.assert_allclose(u[mirror_x], u * [-1, 1, 1], atol=1e-12 * np.abs(u).max() + 1e-18)
    mirror_y = index_of(nodes * [1, -1, 1] + [0, 2 * centre_m, 0])
    np.testing.assert_allclose(u[mirror_y], u * [1, -1, 1], atol=1e-12 * np.abs(u).max() + 1e-18)
    assert report.max_displacement_m > 0.0


def test_bad_input_is_a_value_error_from_the_service_hierarchy() -> None:
    with pytest.raises(FeStructureError, match="no blocks"):
        fe_analyse([])
    with pytest.raises(FeStructureError, match="below the ground") as below:
        fe_analyse([Block("b", np.array([[0, 0, -1]], dtype=np.int64))])
    assert isinstance(below.value, ValueError)
    assert isinstance(below.value, BadStructureError)
    assert isinstance(below.value.__cause__, BlockOutsideGridError)
    with pytest.raises(FeStructureError, match="FE_MAX_ELEMENTS"):
        fe_analyse([Block("b", box_cells(1, 1, 1))], refine=int(FE_MAX_ELEMENTS ** (1 / 3)) + 1)
    with pytest.raises(FeStructureError, match="refine"):
        fe_analyse([Block("b", box_cells(1, 1, 1))], refine=0)
    with pytest.raises(FeStructureError, match="both occupy"):
        fe_analyse([Block("a", box_cells(1, 1, 1)), Block("b", box_cells(1, 1, 1))])
    with pytest.raises(FeStructureError, match="not tied to the ground"):
        # a block touching the ground block only along an edge hinges about it
        fe_analyse([Block("a", box_cells(1, 1, 1)), Block("b", box_cells(1, 1, 1, (1, 0, 1)))])
    with pytest.raises(FeLoadError, match="not occupied") as foot:
        fe_analyse(staircase(), [RobotStance((np.array([[9, 9, 9]]), np.array([[9, 9, 8]])))])
    assert isinstance(foot.value, ValueError)
    assert isinstance(foot.value, BadLoadError)
