"""Forward and inverse kinematics of MILAbot v2 (§4.1, §4.2).

Every pose is in the **base** frame: foot_a's sole centre, z up, x ahead, on the 75 mm
lattice. ``fk`` uses pinocchio; ``fk_reference`` is the same chain in plain numpy, kept as the
test oracle. Voxel indices (§4.1's (g_x, g_y, g_z)) are base-frame metres over the pitch, so a
foot_b landing, heading unchanged, on the stripe shifted by (i, j, k) cells reports (i, j, k).

``flat_foot_solutions`` is the closed form for a level free foot. The wrist point (the θ3
axis) is the sole + WRIST_TO_SOLE_M along the foot's z, so: θ0 = atan2 of the wrist (or its
antipode), θ1 and θ2 solve the planar two-link problem from the shoulder (two elbows), and a
level foot needs the last link pointing straight down, θ1 + θ2 + θ3 = π, so θ3 = π - θ1 - θ2.
Then the foot's rotation is Rz(θ0) Ry(π) Rz(θ4) Ry(π) = Rz(θ0 - θ4), so θ4 = θ0 - heading.

``ik`` is damped least squares on the weighted SE(3) error e = log6(current⁻¹ target),
J = -Jlog6 J_local, step dq = -(JᵀJ + λI)⁻¹ Jᵀ e, with §4.2's four mechanisms: (a) branch
seeds from the closed form (flat targets) or from the wrist's atan2 and its antipode with both
elbows (others), the best valid branch kept; (b) a step that raises the error is rolled back
and λ grows, an accepted one shrinks λ; (c) ``q_prev`` is the first seed, and the solution kept
is the valid one nearest ``q_prev`` (the continuity cost is in the choice, never in the solve,
where it stalls convergence); (d) Gaussian restarts around the best seed when every seed fails.
An attempt also ends when it stalls (little progress over a window). An unreachable target is
an answer (``success=False`` and a reason), not an exception.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from proto.lattice import PITCH_M
from services.twin.dimensions import (
    FOOT_HEIGHT_M,
    GRIPPER_BEHIND_FOOT_M,
    LINK_0_M,
    LINK_1_M,
    LINK_2_M,
    LINK_3_M,
    N_JOINTS,
    SOLE_TO_SHOULDER_M,
    WRIST_TO_SOLE_M,
)
from services.twin.robot import Robot, default_robot

F64 = NDArray[np.float64]

REACH_SLACK_M: Final[float] = 1e-6
"""Slack on the reach check (wrist within L1 + L2 of the shoulder), far below the 0.1 mm
position tolerance and far above rounding, so a target at full stretch is still tried."""


@dataclass(frozen=True)
class IkSettings:
    """Tolerances, weights and budgets of ``ik`` (§4.2; values as the field note measured)."""

    position_tol_m: float = 1e-4
    """Converged when the sole is within this of the target: 0.1 mm, STYLE.md's FK∘IK law."""
    rotation_tol_rad: float = 1e-3
    """... and its rotation within this angle (1 mrad: 0.15 mm at a 150 mm lever)."""
    rotation_weight_m_per_rad: float = 0.3
    """Weight of the angular error against the metric one (1 for metres) in the cost."""
    max_iterations: int = 100
    """DLS steps per attempt (accepted or rolled back)."""
    restarts: int = 8
    """Perturbed restarts once every seed has failed (mechanism d)."""
    restart_sigma_rad: float = 0.6
    """Standard deviation of the Gaussian perturbation of a restart seed, per joint."""
    damping_init: float = 1e-3
    """Initial λ, in the cost's units (m²); J entries are ~0.1-0.3 m/rad."""
    damping_min: float = 1e-9
    """Lower clamp of λ: near the solution the step is Gauss-Newton."""
    damping_max: float = 1e3
    """Upper clamp of λ: a step this damped is ~1e-4 of the gradient, i.e. stuck."""
    damping_grow: float = 10.0
    """λ factor after a rolled-back step (mechanism b)."""
    damping_shrink: float = 0.3
    """λ factor after an accepted step."""
    stall_window: int = 6
    """An attempt ends when the cost fell by less than ``stall_progress`` over this many steps."""
    stall_progress: float = 0.02
    """Relative progress under which a window counts as stalled (2 %)."""
    flat_tol_rad: float = 1e-9
    """A target whose sole normal is within this of vertical is flat: the closed form seeds it."""
    seed_foot_pitch: bool = False
    """Seed θ3, θ4 of a non-flat target from its own foot rotation (exact for reachable poses,
    so a cold solve takes ~0 steps) rather than the level-foot values §4.2's seeding implies.
    Off by default, so the DLS and its fallbacks do the work the thesis describes."""
    rng_seed: int = 0
    """Seed of the restart perturbations, so every solve is reproducible."""


@dataclass(frozen=True)
class Pose:
    """FK of one configuration. base_T_*: (4, 4) float64 homogeneous transforms, metres."""

    base_T_foot_b: F64
    base_T_gripper: F64

    @property
    def base_p_gripper_m(self) -> F64:
        """(3,) the gripper's latch point, metres."""
        return self.base_T_gripper[:3, 3].copy()

    @property
    def foot_b_voxel(self) -> F64:
        """(3,) foot_b's sole centre in voxel indices (pitches from foot_a's)."""
        return to_voxel(self.base_T_foot_b[:3, 3])

    @property
    def gripper_voxel(self) -> F64:
        """(3,) the gripper's latch point in voxel indices, §4.1's (g_x, g_y, g_z)."""
        return to_voxel(self.base_T_gripper[:3, 3])


@dataclass(frozen=True)
class IkResult:
    """Outcome of one ``ik`` solve.

    q_rad: (5,) float64, the solution (or the best attempt when ``success`` is False).
    error_m, error_rad: the sole's distance and rotation angle from the target at q_rad.
    iterations: DLS steps over all attempts; seeds_tried: attempts run (seeds and restarts).
    reason: why it failed, None on success.
    """

    q_rad: F64
    success: bool
    error_m: float
    error_rad: float
    iterations: int
    seeds_tried: int
    reason: str | None = None


def to_voxel(base_p_m: ArrayLike) -> F64:
    """Base-frame positions (..., 3) metres -> voxel indices (..., 3) float64, in pitches."""
    return np.asarray(base_p_m, dtype=np.float64) / PITCH_M


def flat_pose(base_p_m: ArrayLike, heading_rad: float) -> F64:
    """(4, 4) base_T_foot_b of a level foot at ``base_p_m`` (3,) with its x at ``heading_rad``."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    out = np.eye(4)
    out[:2, :2] = [[c, -s], [s, c]]
    out[:3, 3] = np.asarray(base_p_m, dtype=np.float64)
    return out


def fk(q_rad: ArrayLike, robot: Robot | None = None) -> Pose:
    """Poses of foot_b and the gripper at joint angles ``q_rad`` (5,), via pinocchio."""
    rob = default_robot() if robot is None else robot
    pin.framesForwardKinematics(rob.model, rob.data, _q(q_rad))
    return Pose(
        base_T_foot_b=np.array(rob.data.oMf[rob.foot_b_id].homogeneous),
        base_T_gripper=np.array(rob.data.oMf[rob.gripper_id].homogeneous),
    )


def _rot(axis: str, angle_rad: float) -> F64:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    out = np.eye(4)
    if axis == "z":
        out[:2, :2] = [[c, -s], [s, c]]
    else:  # about y: z toward x for a positive angle
        out[0, 0], out[0, 2], out[2, 0], out[2, 2] = c, s, -s, c
    return out


def _shift(x_m: float = 0.0, z_m: float = 0.0) -> F64:
    out = np.eye(4)
    out[0, 3], out[2, 3] = x_m, z_m
    return out


def fk_reference(q_rad: ArrayLike) -> Pose:
    """``fk`` in plain numpy from ``dimensions.py``, independent of the URDF (test oracle)."""
    q = _q(q_rad)
    joints = zip((FOOT_HEIGHT_M, LINK_0_M, LINK_1_M, LINK_2_M, LINK_3_M), "zyyyz", q, strict=True)
    base_T_foot_b = np.eye(4)
    for offset_m, axis, angle_rad in joints:  # each joint sits offset_m up its parent's z
        base_T_foot_b = base_T_foot_b @ _shift(z_m=offset_m) @ _rot(axis, angle_rad)
    base_T_foot_b = base_T_foot_b @ _shift(z_m=FOOT_HEIGHT_M) @ _rot("y", math.pi)
    return Pose(base_T_foot_b, base_T_foot_b @ _shift(x_m=-GRIPPER_BEHIND_FOOT_M))


def _wrap(angle_rad: F64 | float) -> F64:
    """Angles into [-π, π)."""
    return np.asarray((np.asarray(angle_rad) + math.pi) % (2.0 * math.pi) - math.pi)


def _branches(
    base_p_wrist_m: F64, heading_rad: float, base_R_foot_b: F64 | None = None
) -> list[F64]:
    """Every (θ0, θ1, θ2) from the wrist point, both yaws and both elbows, unclipped.

    Without ``base_R_foot_b`` θ3, θ4 are the level foot's, π - θ1 - θ2 and θ0 - heading: exact
    for a level target. With it (3, 3), they come from the foot's own rotation: the chain gives
    R = Rz(θ0) Ry(φ) Rz(θ4) Ry(π) with φ = θ1 + θ2 + θ3, so Rz(-θ0) R Ry(π) = Ry(φ) Rz(θ4)
    yields φ from its third column and θ4 from what is left: exact for any reachable pose.
    """
    wx, wy, wz = base_p_wrist_m
    r_m = math.hypot(wx, wy)
    yaw_rad = math.atan2(wy, wx) if r_m > REACH_SLACK_M else heading_rad
    dz_m = wz - SOLE_TO_SHOULDER_M
    cos_elbow = (r_m**2 + dz_m**2 - LINK_1_M**2 - LINK_2_M**2) / (2.0 * LINK_1_M * LINK_2_M)
    if abs(cos_elbow) > 1.0 + REACH_SLACK_M / LINK_1_M:
        return []
    elbow_rad = math.acos(min(1.0, max(-1.0, cos_elbow)))
    out: list[F64] = []
    for yaw, reach_m in ((yaw_rad, r_m), (yaw_rad + math.pi, -r_m)):
        lean_rad = math.atan2(reach_m, dz_m)  # shoulder-to-wrist, from vertical toward x
        for elbow in (elbow_rad, -elbow_rad):
            t1 = lean_rad - math.atan2(
                LINK_2_M * math.sin(elbow), LINK_1_M + LINK_2_M * math.cos(elbow)
            )
            q = np.array([yaw, t1, elbow, math.pi - t1 - elbow, yaw - heading_rad])
            if base_R_foot_b is not None:
                arm = _rot("z", -yaw)[:3, :3] @ base_R_foot_b @ _FLIP
                pitch_rad = math.atan2(arm[0, 2], arm[2, 2])
                rest = _rot("y", -pitch_rad)[:3, :3] @ arm
                q[3], q[4] = pitch_rad - t1 - elbow, math.atan2(rest[1, 0], rest[0, 0])
            out.append(_wrap(q))
    return out


_FLIP: Final[F64] = np.diag([-1.0, 1.0, -1.0])
"""Ry(π), foot_b's half turn against the last link (its own inverse)."""


def _within(q: F64, robot: Robot) -> bool:
    return bool(np.all(q >= robot.lower_rad - 1e-12) and np.all(q <= robot.upper_rad + 1e-12))


def flat_foot_solutions(
    base_p_m: ArrayLike, heading_rad: float, robot: Robot | None = None
) -> list[F64]:
    """Closed-form IK for a level foot_b at ``base_p_m`` (3,) facing ``heading_rad``.

    Returns each branch (yaw or its antipode, elbow up or down) that lies within the joint
    limits, as (5,) float64 radians; an empty list when none does or the target is out of reach.
    """
    rob = default_robot() if robot is None else robot
    wrist_m = np.asarray(base_p_m, dtype=np.float64) + np.array([0.0, 0.0, WRIST_TO_SOLE_M])
    return [q for q in _branches(wrist_m, heading_rad) if _within(q, rob)]


# -- numerical IK ----------------------------------------------------------------------------


@dataclass
class _Attempt:
    q: F64
    cost: float
    error_m: float
    error_rad: float
    iterations: int
    converged: bool


class _Solver:
    """One ``ik`` call's DLS: the target, the settings and the robot's scratch data."""

    def __init__(self, robot: Robot, target: pin.SE3, settings: IkSettings) -> None:
        self.rob, self.target, self.s = robot, target, settings
        w = settings.rotation_weight_m_per_rad
        self.weights = np.array([1.0, 1.0, 1.0, w, w, w])
        full_turn = (robot.upper_rad - robot.lower_rad) >= 2.0 * math.pi - 1e-9
        self.wrap_idx = np.flatnonzero(full_turn)

    def limit(self, q: F64) -> F64:
        """A copy of ``q``: full-turn joints wrapped (same pose), the others clipped."""
        q = np.array(q, dtype=np.float64)
        q[self.wrap_idx] = (q[self.wrap_idx] + math.pi) % (2.0 * math.pi) - math.pi
        np.maximum(q, self.rob.lower_rad, out=q)
        return np.minimum(q, self.rob.upper_rad, out=q)

    def evaluate(self, q: F64) -> tuple[F64, float, float, float, pin.SE3]:
        """Weighted error (6,), cost, error_m, error_rad and current⁻¹ target at ``q``."""
        rob = self.rob
        pin.forwardKinematics(rob.model, rob.data, q)
        pin.updateFramePlacement(rob.model, rob.data, rob.foot_b_id)
        current_T_target = rob.data.oMf[rob.foot_b_id].actInv(self.target)
        err = pin.log6(current_T_target).vector * self.weights
        t_m = current_T_target.translation
        error_m = math.sqrt(float(t_m @ t_m))
        error_rad = math.sqrt(float(err[3:] @ err[3:])) / float(self.weights[3])
        return err, float(err @ err), error_m, error_rad, current_T_target

    def converged(self, error_m: float, error_rad: float) -> bool:
        return error_m < self.s.position_tol_m and error_rad < self.s.rotation_tol_rad

    def solve(self, seed: F64) -> _Attempt:
        """DLS from ``seed`` with backtracking and stall detection (mechanism b)."""
        s, model, data, fid = self.s, self.rob.model, self.rob.data, self.rob.foot_b_id
        q = self.limit(seed)
        err, cost, error_m, error_rad, c_T_t = self.evaluate(q)
        lam, costs, jac = s.damping_init, [cost], None
        it = 0
        while not self.converged(error_m, error_rad) and it < s.max_iterations:
            it += 1
            if jac is None:
                j_local = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
                jac = -self.weights[:, None] * (pin.Jlog6(c_T_t.inverse()) @ j_local)
            dq = -np.linalg.solve(jac.T @ jac + lam * np.eye(N_JOINTS), jac.T @ err)
            q_try = self.limit(q + dq)
            trial = self.evaluate(q_try)
            if trial[1] < cost:
                q, (err, cost, error_m, error_rad, c_T_t), jac = q_try, trial, None
                lam = max(lam * s.damping_shrink, s.damping_min)
            else:
                lam = min(lam * s.damping_grow, s.damping_max)
            costs.append(cost)
            window = s.stall_window
            if len(costs) > window and cost > (1.0 - s.stall_progress) * costs[-1 - window]:
                break
        done = self.converged(error_m, error_rad)
        return _Attempt(q, cost, error_m, error_rad, it, done)


def _q(q_rad: ArrayLike) -> F64:
    q = np.asarray(q_rad, dtype=np.float64)
    if q.shape != (N_JOINTS,) or not np.all(np.isfinite(q)):
        raise ValueError(f"q_rad must be {N_JOINTS} finite angles, got {q!r}")
    return q


def ik(
    base_T_foot_b: ArrayLike,
    q_prev: ArrayLike | None = None,
    settings: IkSettings = IkSettings(),
    robot: Robot | None = None,
) -> IkResult:
    """Joint angles placing foot_b at ``base_T_foot_b`` ((4, 4), metres), nearest ``q_prev``.

    Seeds, in order: ``q_prev``; then the branch seeds (``_branches``), always when they are
    exact (a flat target, or ``seed_foot_pitch``; only those within the limits), otherwise only
    when ``q_prev`` is absent or failed; then restarts, if nothing converged. The kept solution
    is the converged one nearest ``q_prev`` (nearest q = 0, the arm upright, without it).
    """
    rob = default_robot() if robot is None else robot
    target_h = np.asarray(base_T_foot_b, dtype=np.float64)
    if target_h.shape != (4, 4) or not np.all(np.isfinite(target_h)):
        raise ValueError(f"base_T_foot_b must be a finite (4, 4) transform, got {target_h!r}")
    rot, p_m = target_h[:3, :3], target_h[:3, 3]
    if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-9) or np.linalg.det(rot) < 0.0:
        raise ValueError(f"base_T_foot_b's rotation is not a rotation: {rot!r}")
    q_ref = np.zeros(N_JOINTS) if q_prev is None else _q(q_prev)
    wrist_m = p_m + rot[:, 2] * WRIST_TO_SOLE_M
    shoulder_to_wrist_m = float(np.linalg.norm(wrist_m - [0.0, 0.0, SOLE_TO_SHOULDER_M]))
    reach_m = LINK_1_M + LINK_2_M
    solver = _Solver(rob, pin.SE3(rot, p_m), settings)
    if shoulder_to_wrist_m > reach_m + REACH_SLACK_M:
        reason = f"out of reach: wrist {shoulder_to_wrist_m:.4f} m from the shoulder > {reach_m} m"
        return _failure(solver, q_ref, reason, [])
    attempts: list[_Attempt] = []
    seeds: list[F64] = []

    def run(seed: F64) -> _Attempt:
        attempt = solver.solve(seed)
        attempts.append(attempt)
        seeds.append(seed)
        return attempt

    warm_ok = q_prev is not None and run(q_ref).converged
    heading_rad = math.atan2(rot[1, 0], rot[0, 0])
    flat = math.atan2(math.hypot(rot[0, 2], rot[1, 2]), rot[2, 2]) <= settings.flat_tol_rad
    exact_seeds = flat or settings.seed_foot_pitch  # cheap to verify; out of limits = invalid
    if exact_seeds or not warm_ok:
        foot_rot = None if flat or not settings.seed_foot_pitch else rot
        branches = _branches(wrist_m, heading_rad, foot_rot)
        in_limits = [q for q in branches if _within(q, rob)]
        if flat and not in_limits and not warm_ok:  # the closed form is complete: provably out
            reason = "every closed-form branch breaks a joint limit"
            return _failure(solver, q_ref, reason, attempts)
        for seed in in_limits if exact_seeds and (in_limits or flat) else branches:
            run(seed)
    if attempts and not any(a.converged for a in attempts):
        best_seed = seeds[int(np.argmin([a.cost for a in attempts]))]
        rng = np.random.default_rng(settings.rng_seed)
        for _ in range(settings.restarts):
            noise = rng.normal(0.0, settings.restart_sigma_rad, N_JOINTS)
            if run(best_seed + noise).converged:
                break
    iterations = sum(a.iterations for a in attempts)
    valid = [a for a in attempts if a.converged]
    if valid:
        best = min(valid, key=lambda a: float(np.linalg.norm(a.q - q_ref)))
        return IkResult(best.q, True, best.error_m, best.error_rad, iterations, len(attempts))
    if not attempts:  # unreachable: the reach check leaves every other target a branch seed
        return _failure(solver, q_ref, "no branch seed", attempts)
    best = min(attempts, key=lambda a: a.cost)
    reason = (
        f"no seed converged: best {best.error_m * 1e3:.3f} mm, {best.error_rad:.4f} rad "
        f"after {len(attempts)} attempts"
    )
    return IkResult(best.q, False, best.error_m, best.error_rad, iterations, len(attempts), reason)


def _failure(solver: _Solver, q_rad: F64, reason: str, attempts: list[_Attempt]) -> IkResult:
    """A failure decided by geometry rather than by the DLS, with the error at ``q_rad``."""
    _, _, error_m, error_rad, _ = solver.evaluate(q_rad)
    iterations = sum(a.iterations for a in attempts)
    return IkResult(q_rad, False, error_m, error_rad, iterations, len(attempts), reason)
