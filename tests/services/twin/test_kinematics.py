"""The twin's model and kinematics (§4.1, §4.2): the laws FK, the closed form and IK obey."""

from __future__ import annotations

import hashlib
import math
import time
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from proto.lattice import PITCH_M, ROBOT_MASS_KG
from services.twin.dimensions import GRIPPER_BEHIND_FOOT_M, PITCH_LIMIT_RAD
from services.twin.kinematics import (
    IkSettings,
    fk,
    fk_reference,
    flat_foot_solutions,
    flat_pose,
    ik,
)
from services.twin.robot import default_robot, load_robot, model_hash, urdf_text, write_urdf

F64 = NDArray[np.float64]
ROBOT = default_robot()
SETTINGS = IkSettings()


def _random_q(n: int, seed: int) -> F64:
    return np.random.default_rng(seed).uniform(ROBOT.lower_rad, ROBOT.upper_rad, (n, 5))


def _rotation_error_rad(a: F64, b: F64) -> float:
    cos = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0
    return math.acos(min(1.0, max(-1.0, cos)))


# Table 2.2's reach: the free foot one and two cells away, level or a voxel up or down.
LATTICE_TARGETS = [
    (i, j, k) for i, j in [(1, 0), (2, 0), (0, 1), (0, 2), (1, 1), (2, 1)] for k in (-1, 0, 1)
]


def test_model_weighs_the_robot_and_names_its_frames() -> None:
    assert sum(inertia.mass for inertia in ROBOT.model.inertias) == pytest.approx(ROBOT_MASS_KG)
    names = {frame.name for frame in ROBOT.model.frames}
    assert {"foot_a", "foot_b", "gripper"} <= names
    assert ROBOT.model.nq == 5


def test_urdf_is_deterministic_hashed_and_round_trips(tmp_path: Path) -> None:
    assert model_hash() == hashlib.sha256(urdf_text().encode()).hexdigest()
    assert ROBOT.urdf_sha256 == model_hash()
    path = write_urdf(tmp_path / "urdf" / "milabot_v2.urdf")
    reloaded = load_robot(path.read_text())
    q = _random_q(1, 3)[0]
    assert np.array_equal(fk(q, reloaded).base_T_foot_b, fk(q).base_T_foot_b)


def test_pinocchio_fk_equals_numpy_reference() -> None:
    for q in _random_q(200, 0):
        pose, ref = fk(q), fk_reference(q)
        assert np.abs(pose.base_T_foot_b - ref.base_T_foot_b).max() < 1e-9
        assert np.abs(pose.base_T_gripper - ref.base_T_gripper).max() < 1e-9


def test_zero_configuration_stands_upright() -> None:
    pose = fk(np.zeros(5))
    assert pose.base_T_foot_b[:3, 3] == pytest.approx([0.0, 0.0, 8 * PITCH_M])
    assert pose.base_T_foot_b[2, 2] == pytest.approx(-1.0)  # foot_b's sole faces the sky


@pytest.mark.parametrize("cell", LATTICE_TARGETS)
@pytest.mark.parametrize("heading_rad", [0.0, math.pi / 2, -2.5])
def test_closed_form_reaches_lattice_targets_flat(
    cell: tuple[int, int, int], heading_rad: float
) -> None:
    target = flat_pose(np.array(cell) * PITCH_M, heading_rad)
    solutions = flat_foot_solutions(target[:3, 3], heading_rad)
    assert solutions, f"no branch reaches {cell}"
    for q in solutions:
        assert np.all(np.abs(q) <= ROBOT.upper_rad + 1e-12)
        reached = fk(q).base_T_foot_b
        assert np.abs(reached[:3, 3] - target[:3, 3]).max() < 1e-9
        assert reached[2, 2] == pytest.approx(1.0, abs=1e-12)  # sole level, facing down
        assert np.abs(reached - target).max() < 1e-9
        assert math.cos(q[1] + q[2] + q[3]) == pytest.approx(-1.0)  # last link straight down


def test_closed_form_gives_both_elbows_where_limits_allow() -> None:
    solutions = flat_foot_solutions([2 * PITCH_M, 0.0, 0.0], 0.0)
    assert len(solutions) == 4  # two yaws x two elbows
    assert {bool(np.sign(q[2]) > 0) for q in solutions} == {True, False}
    # The adjacent stripe folds the elbow to 151°: only the fold toward it fits the limits.
    adjacent = flat_foot_solutions([PITCH_M, 0.0, 0.0], 0.0)
    assert adjacent and all(
        abs(q[2]) == pytest.approx(math.radians(151.04), abs=1e-3) for q in adjacent
    )
    assert all(abs(q[2]) <= PITCH_LIMIT_RAD for q in adjacent)


def test_fk_of_ik_returns_the_target() -> None:
    """The law of STYLE.md §8 on 240 random reachable poses: within 0.1 mm, ≥ 97 % solved."""
    solved = 0
    for q in _random_q(240, 1):
        target = fk(q).base_T_foot_b
        result = ik(target)
        if not result.success:
            assert result.reason
            continue
        solved += 1
        reached = fk(result.q_rad).base_T_foot_b
        assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) < SETTINGS.position_tol_m
        assert _rotation_error_rad(reached, target) < SETTINGS.rotation_tol_rad
        assert result.error_m < SETTINGS.position_tol_m
        assert np.all(result.q_rad >= ROBOT.lower_rad) and np.all(result.q_rad <= ROBOT.upper_rad)
    assert solved / 240 >= 0.97


def test_foot_pitch_seeds_are_exact_for_reachable_poses() -> None:
    exact = IkSettings(seed_foot_pitch=True)
    for q in _random_q(100, 2):
        target = fk(q).base_T_foot_b
        result = ik(target, settings=exact)
        assert result.success and result.iterations == 0
        assert np.linalg.norm(fk(result.q_rad).base_T_foot_b[:3, 3] - target[:3, 3]) < 1e-9


def test_ik_of_a_flat_target_is_the_closed_form() -> None:
    target = flat_pose([2 * PITCH_M, PITCH_M, PITCH_M], 0.7)
    result = ik(target)
    assert result.success and result.iterations == 0
    assert any(np.allclose(result.q_rad, q) for q in flat_foot_solutions(target[:3, 3], 0.7))


def _arch_path() -> tuple[list[F64], F64]:
    """22 keyframes of the free foot lifting off the stripe two cells ahead, arching a quarter
    turn about the planted foot with its toe dipping ~11°, and landing two cells aside."""
    q_from = flat_foot_solutions([2 * PITCH_M, 0.0, 0.0], 0.0)[0]
    q_to = flat_foot_solutions([0.0, 2 * PITCH_M, 0.0], math.pi / 2)[0]
    lift = np.array([0.0, -0.35, -0.35, 0.9, 0.0])
    path = np.array(
        [(1 - s) * q_from + s * q_to + math.sin(math.pi * s) * lift for s in np.linspace(0, 1, 22)]
    )
    return [fk(q).base_T_foot_b for q in path], path


def test_warm_start_follows_a_gesture_without_branch_flips() -> None:
    targets, path = _arch_path()
    heights_m = [t[2, 3] for t in targets]
    assert max(heights_m) > PITCH_M and heights_m[0] == pytest.approx(0.0, abs=1e-12)
    warm, q_prev = [], None
    for target in targets:
        result = ik(target, q_prev=q_prev)
        assert result.success
        warm.append(result)
        q_prev = result.q_rad
    cold = [ik(target) for target in targets]
    assert all(r.success for r in cold)
    q_warm = np.array([r.q_rad for r in warm])
    path_step = np.abs(np.diff(path, axis=0)).max()
    assert np.abs(np.diff(q_warm, axis=0)).max() <= path_step + 1e-3
    assert np.all(np.sign(q_warm[:, 2]) == np.sign(q_warm[0, 2]))  # one elbow throughout
    assert sum(r.iterations for r in warm) < sum(r.iterations for r in cold)


def test_warm_start_keeps_the_branch_nearest_the_previous_solution() -> None:
    target = flat_pose([2 * PITCH_M, 0.0, 0.0], 0.0)
    for q in flat_foot_solutions(target[:3, 3], 0.0):
        result = ik(target, q_prev=q + 0.05)
        assert result.success and np.allclose(result.q_rad, q, atol=1e-3)  # that branch


def test_far_target_fails_cleanly_and_fast() -> None:
    start = time.perf_counter()
    result = ik(flat_pose([1.0, 0.0, 0.0], 0.0))
    assert time.perf_counter() - start < 0.05
    assert not result.success and result.reason and "reach" in result.reason
    assert result.iterations == 0 and result.error_m > 0.5


def test_flat_target_past_the_elbow_limit_is_refused() -> None:
    result = ik(flat_pose([0.02, 0.0, 0.0], 0.0))  # feet overlapping: a 172° fold
    assert not result.success and result.reason and "limit" in result.reason


def test_pose_off_the_arm_plane_fails_with_bounded_restarts() -> None:
    """Five joints cannot roll the foot about its heading: a sideways tilt is unreachable."""
    target = flat_pose([2 * PITCH_M, 0.0, 0.0], 0.0)
    c, s = math.cos(0.3), math.sin(0.3)
    target[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])  # rolled about x
    result = ik(target)
    assert not result.success and result.reason and "converged" in result.reason
    assert result.seeds_tried <= 4 + SETTINGS.restarts
    assert result.iterations <= result.seeds_tried * SETTINGS.max_iterations


@pytest.mark.parametrize("cell", [(2, 0, 0), (-1, 1, 1), (0, -2, -1)])
def test_voxel_report_of_a_foot_on_a_cell_is_its_index(cell: tuple[int, int, int]) -> None:
    target = flat_pose(np.array(cell) * PITCH_M, 0.0)
    result = ik(target)
    assert result.success
    pose = fk(result.q_rad)
    assert pose.foot_b_voxel == pytest.approx(cell, abs=SETTINGS.position_tol_m / PITCH_M)
    behind = np.array(cell) - [GRIPPER_BEHIND_FOOT_M / PITCH_M, 0.0, 0.0]
    assert pose.gripper_voxel == pytest.approx(behind, abs=SETTINGS.position_tol_m / PITCH_M)


def test_malformed_input_raises() -> None:
    with pytest.raises(ValueError, match="transform"):
        ik(np.eye(3))
    with pytest.raises(ValueError, match="rotation"):
        ik(np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="q_rad"):
        fk(np.zeros(4))
