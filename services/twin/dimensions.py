"""Every dimension of the MILAbot v2 twin model, named once (§2.2, §4.1, Figure 4.1).

The chain runs foot_a (planted) -> θ0 yaw (z) -> θ1, θ2, θ3 pitch (y, parallel, horizontal,
in the arm plane) -> θ4 roll about the last link -> foot_b (free). At q = 0 the arm stands
straight up along +z from foot_a; positive pitch tips the next link toward +x (right-hand rule
about +y). foot_b's frame is flipped (a half turn about y) against the last link, so a foot_b
lying flat on the lattice has the same axes as foot_a: z up out of its sole, x ahead.

The real CAD (Smith [25]) is not public, so the lengths below are derived from what the thesis
does say: every actuator module fits one 75 mm voxel envelope, the feet are 2x1 stripes and
the gripper sits behind a foot. They are multiples of the half pitch, so a standing pose sits
on the lattice's own grid. Only these names are tuned when the CAD arrives; ``robot.py`` and
``kinematics.py`` derive everything else from them.
"""

from __future__ import annotations

import math
from typing import Final

from proto.lattice import HALF_PITCH_M, PITCH_M, ROBOT_MASS_KG

# -- envelopes -------------------------------------------------------------------------------

MODULE_SIZE_M: Final[float] = PITCH_M
"""Edge of one actuator module's cube envelope (§2.2: motor, harmonic drive, encoders and
controller 'packaged inside the same voxel-sized envelope')."""

BEAM_WIDTH_M: Final[float] = HALF_PITCH_M
"""Square cross-section of the structural beam between two pitch modules (assumed: half a
module, so a beam never reaches past the modules it joins)."""

FOOT_LENGTH_M: Final[float] = PITCH_M
"""Foot extent along its own x (the heading): one cell. A 2x1 stripe (§2.2) is one cell long."""

FOOT_WIDTH_M: Final[float] = 2.0 * PITCH_M
"""Foot extent along its own y: two cells, the 'two-voxel-wide profile' the v2 foot walks on
(§2.2). The sole centre therefore lies over the edge shared by the foot's two cells."""

FOOT_HEIGHT_M: Final[float] = HALF_PITCH_M
"""Sole to the top flange of a foot (assumed half a voxel: the plate, the toe rack and its
servo). The yaw and roll joints sit on this flange."""

GRIPPER_SIZE_M: Final[float] = PITCH_M
"""Plan edge of the payload gripper's box (assumed one module); its height is the foot's."""

# -- joint-to-joint distances (Figure 4.1: links L0-L3 connect consecutive joints) -----------

LINK_0_M: Final[float] = MODULE_SIZE_M + MODULE_SIZE_M / 2.0
"""L0, θ0 (yaw flange on foot_a) to the θ1 axis: the yaw module, then half the θ1 module
whose axis runs through its centre. 112.5 mm."""

LINK_1_M: Final[float] = 2.0 * PITCH_M
"""L1, θ1 axis to θ2 axis: two pitches (150 mm), one module plus one beam of a module's length.
With L1 = L2 = 2 pitches the free foot reaches every Table 2.2 target: a level step to the
adjacent stripe (75 mm, elbow folded to 151°) out to two cells ahead, one aside and one up
(184 mm, 61 % of the 300 mm reach), keeping clear of the straight-arm singularity."""

LINK_2_M: Final[float] = LINK_1_M
"""L2, θ2 axis to θ3 axis: equal to L1, so the elbow reaches symmetric postures and either
foot can lead (switch legs, Table 2.2)."""

LINK_3_M: Final[float] = LINK_0_M
"""L3, θ3 axis to θ4 (roll flange on foot_b): mirror of L0, half the θ3 module and the roll
module, so the chain is symmetric and either foot can be the planted one."""

SOLE_TO_SHOULDER_M: Final[float] = FOOT_HEIGHT_M + LINK_0_M
"""Height of the θ1 axis above foot_a's sole: two pitches (150 mm)."""

WRIST_TO_SOLE_M: Final[float] = LINK_3_M + FOOT_HEIGHT_M
"""Distance along the last link from the θ3 axis to foot_b's sole: two pitches (150 mm). The
roll axis passes through the θ3 axis, so the wrist point is foot_b's sole + this along its z."""

GRIPPER_BEHIND_FOOT_M: Final[float] = FOOT_LENGTH_M / 2.0 + PITCH_M
"""Distance behind foot_b's sole centre (along its -x) of the gripper's latch point, in the
sole plane (§2.2: the payload gripper 'is offset behind the foot'). 112.5 mm puts the centre
of a carried 2x2 block (the gripper latches into its central void) one block half-width
behind the foot's back face, so the carried block clears the foot."""

# -- joint limits ----------------------------------------------------------------------------

YAW_LIMIT_RAD: Final[float] = math.pi
"""θ0 range ±180°: one full turn about the vertical, so a turn either way about the planted
foot (Table 2.2) never needs a wind-back of more than a half turn."""

PITCH_LIMIT_RAD: Final[float] = math.radians(160.0)
"""θ1, θ2, θ3 range ±160°. The level step to the adjacent stripe folds the elbow to 151°
(L1 = L2 = 150 mm, feet 75 mm apart), so ±135° would lose that step; 160° keeps 9° margin and
stops short of the links folding onto each other (the hollow-shaft module has no hard stop,
the links' envelopes are the limit)."""

ROLL_LIMIT_RAD: Final[float] = math.pi
"""θ4 range ±180°: any heading of foot_b about the last link."""

JOINT_NAMES: Final[tuple[str, ...]] = ("theta0", "theta1", "theta2", "theta3", "theta4")
"""The five revolute joints in chain order (Figure 4.1's θ0 ... θ4)."""

N_JOINTS: Final[int] = len(JOINT_NAMES)
"""Degrees of freedom of the arm."""

JOINT_LIMITS_RAD: Final[tuple[float, ...]] = (
    YAW_LIMIT_RAD,
    PITCH_LIMIT_RAD,
    PITCH_LIMIT_RAD,
    PITCH_LIMIT_RAD,
    ROLL_LIMIT_RAD,
)
"""Symmetric limit |θi| <= this, per joint in ``JOINT_NAMES`` order."""

# -- masses (assumed split of the measured total) --------------------------------------------

MODULE_MASS_KG: Final[float] = 0.55
"""One actuator module with its share of beams and wiring (assumed; five of them)."""

FOOT_MASS_KG: Final[float] = 0.6
"""One locomotion foot with its toe servo and rack (assumed; two of them)."""

GRIPPER_MASS_KG: Final[float] = ROBOT_MASS_KG - N_JOINTS * MODULE_MASS_KG - 2.0 * FOOT_MASS_KG
"""The payload gripper: the remainder, so the model weighs ROBOT_MASS_KG (4.5 kg, §2.2) by
construction. 0.55 kg."""
