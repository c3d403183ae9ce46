"""The MILAbot v2 URDF, generated from ``dimensions.py``, and its pinocchio model (§4.1).

The URDF is a string built here rather than a file checked in, so the model can never drift
from the named dimensions; ``write_urdf`` puts it on disk for viewers, and ``model_hash`` (the
sha256 of the text) keys anything compiled from the model, such as locomotion clips.

Links and what they carry, each volume a box (visual and collision alike; §2.2: the twin
models the feet and the gripper 'as the volumes they occupy')::

    foot_a   root, the planted foot: the 2x1 foot plate, sole at the origin
    link0    after θ0 (yaw): the yaw module and the θ1 module, stacked
    link1    after θ1: a beam, then the θ2 module on the θ2 axis
    link2    after θ2: a beam, then the θ3 module on the θ3 axis
    link3    after θ3: the roll module
    link4    after θ4 (roll): nothing; foot_b is fixed to it, flipped
    foot_b   the free foot: the plate, sole at the origin, z out of the sole
    gripper  the payload gripper, latch point at the origin, behind foot_b

Inertials are the boxes' masses (dimensions.py's split, 4.5 kg in all) as solid boxes.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, Final

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from services.twin.dimensions import (
    BEAM_WIDTH_M,
    FOOT_HEIGHT_M,
    FOOT_LENGTH_M,
    FOOT_MASS_KG,
    FOOT_WIDTH_M,
    GRIPPER_BEHIND_FOOT_M,
    GRIPPER_MASS_KG,
    GRIPPER_SIZE_M,
    JOINT_LIMITS_RAD,
    JOINT_NAMES,
    LINK_0_M,
    LINK_1_M,
    LINK_2_M,
    LINK_3_M,
    MODULE_MASS_KG,
    MODULE_SIZE_M,
)

ROBOT_NAME: Final[str] = "milabot_v2"
"""The URDF's robot name."""

FOOT_A_FRAME: Final[str] = "foot_a"
"""Frame at the planted foot's sole centre; the base of every pose the twin reports."""

FOOT_B_FRAME: Final[str] = "foot_b"
"""Frame at the free foot's sole centre, z out of the sole, x its heading."""

GRIPPER_FRAME: Final[str] = "gripper"
"""Frame at the payload gripper's latch point, axes as foot_b's."""

_FRAMES: Final[tuple[str, str, str]] = (FOOT_A_FRAME, FOOT_B_FRAME, GRIPPER_FRAME)

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Box:
    """One solid box on a link: size (3,) metres, centre (3,) metres in the link frame."""

    size_m: Vec3
    centre_m: Vec3
    mass_kg: float


def _module(z_m: float) -> Box:
    return Box((MODULE_SIZE_M,) * 3, (0.0, 0.0, z_m), MODULE_MASS_KG)


def _beam(z0_m: float, z1_m: float) -> Box:
    """A massless beam along z between two module faces (its mass is in the modules')."""
    return Box((BEAM_WIDTH_M, BEAM_WIDTH_M, z1_m - z0_m), (0.0, 0.0, (z0_m + z1_m) / 2.0), 0.0)


_FOOT_BOX: Final[Box] = Box(
    (FOOT_LENGTH_M, FOOT_WIDTH_M, FOOT_HEIGHT_M), (0.0, 0.0, FOOT_HEIGHT_M / 2.0), FOOT_MASS_KG
)
_HALF_MODULE_M: Final[float] = MODULE_SIZE_M / 2.0

LINK_BOXES: Final[dict[str, tuple[Box, ...]]] = {
    FOOT_A_FRAME: (_FOOT_BOX,),
    "link0": (_module(_HALF_MODULE_M), _module(LINK_0_M)),
    "link1": (_beam(_HALF_MODULE_M, LINK_1_M - _HALF_MODULE_M), _module(LINK_1_M)),
    "link2": (_beam(_HALF_MODULE_M, LINK_2_M - _HALF_MODULE_M), _module(LINK_2_M)),
    "link3": (_module(LINK_3_M - _HALF_MODULE_M),),
    "link4": (),
    FOOT_B_FRAME: (_FOOT_BOX,),
    GRIPPER_FRAME: (
        Box(
            (GRIPPER_SIZE_M, GRIPPER_SIZE_M, FOOT_HEIGHT_M),
            (0.0, 0.0, FOOT_HEIGHT_M / 2.0),
            GRIPPER_MASS_KG,
        ),
    ),
}
"""The volumes of each link, in its own frame."""


@dataclass(frozen=True)
class _Joint:
    name: str
    parent: str
    child: str
    xyz_m: Vec3
    rpy_rad: Vec3
    axis: Vec3 | None
    """None for a fixed joint."""
    limit_rad: float = 0.0
    """Symmetric limit of a revolute joint."""


_Z: Final[Vec3] = (0.0, 0.0, 1.0)
_Y: Final[Vec3] = (0.0, 1.0, 0.0)
_JOINTS: Final[tuple[_Joint, ...]] = (
    _Joint(
        JOINT_NAMES[0],
        FOOT_A_FRAME,
        "link0",
        (0, 0, FOOT_HEIGHT_M),
        (0, 0, 0),
        _Z,
        JOINT_LIMITS_RAD[0],
    ),
    _Joint(JOINT_NAMES[1], "link0", "link1", (0, 0, LINK_0_M), (0, 0, 0), _Y, JOINT_LIMITS_RAD[1]),
    _Joint(JOINT_NAMES[2], "link1", "link2", (0, 0, LINK_1_M), (0, 0, 0), _Y, JOINT_LIMITS_RAD[2]),
    _Joint(JOINT_NAMES[3], "link2", "link3", (0, 0, LINK_2_M), (0, 0, 0), _Y, JOINT_LIMITS_RAD[3]),
    _Joint(JOINT_NAMES[4], "link3", "link4", (0, 0, LINK_3_M), (0, 0, 0), _Z, JOINT_LIMITS_RAD[4]),
    _Joint("foot_b_mount", "link4", FOOT_B_FRAME, (0, 0, FOOT_HEIGHT_M), (0, np.pi, 0), None),
    _Joint(
        "gripper_mount",
        FOOT_B_FRAME,
        GRIPPER_FRAME,
        (-GRIPPER_BEHIND_FOOT_M, 0, 0),
        (0, 0, 0),
        None,
    ),
)


def _v(values: tuple[float, ...]) -> str:
    return " ".join(f"{float(v):.17g}" for v in values)


def _inertial(boxes: tuple[Box, ...]) -> str:
    """The boxes' combined inertial (parallel axis theorem), about their joint centroid."""
    mass_kg = sum(b.mass_kg for b in boxes)
    if mass_kg <= 0.0:
        return ""
    centres = np.array([b.centre_m for b in boxes])
    masses = np.array([b.mass_kg for b in boxes])
    com_m = masses @ centres / mass_kg
    inertia = np.zeros((3, 3))
    for box, centre in zip(boxes, centres, strict=True):
        sx, sy, sz = box.size_m
        own = box.mass_kg / 12.0 * np.diag([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2])
        r = centre - com_m
        inertia += own + box.mass_kg * (r @ r * np.eye(3) - np.outer(r, r))
    i = inertia
    return (
        f'    <inertial><origin xyz="{_v(tuple(com_m))}"/><mass value="{mass_kg:.17g}"/>'
        f'<inertia ixx="{i[0, 0]:.17g}" ixy="{i[0, 1]:.17g}" ixz="{i[0, 2]:.17g}" '
        f'iyy="{i[1, 1]:.17g}" iyz="{i[1, 2]:.17g}" izz="{i[2, 2]:.17g}"/></inertial>\n'
    )


def _link(name: str, boxes: tuple[Box, ...]) -> str:
    body = _inertial(boxes)
    for box in boxes:
        shape = f'<origin xyz="{_v(box.centre_m)}"/><geometry><box size="{_v(box.size_m)}"/>'
        body += f"    <visual>{shape}</geometry></visual>\n"
        body += f"    <collision>{shape}</geometry></collision>\n"
    return f'  <link name="{name}">\n{body}  </link>\n'


def _joint(j: _Joint) -> str:
    kind = "fixed" if j.axis is None else "revolute"
    text = f'  <joint name="{j.name}" type="{kind}">\n'
    text += f'    <parent link="{j.parent}"/><child link="{j.child}"/>\n'
    text += f'    <origin xyz="{_v(j.xyz_m)}" rpy="{_v(j.rpy_rad)}"/>\n'
    if j.axis is not None:
        text += f'    <axis xyz="{_v(j.axis)}"/>\n'
        text += f'    <limit lower="{-j.limit_rad:.17g}" upper="{j.limit_rad:.17g}" '
        text += 'effort="10" velocity="3"/>\n'
    return text + "  </joint>\n"


@cache
def urdf_text() -> str:
    """The URDF of MILAbot v2 as XML text, deterministic (same dimensions, same bytes)."""
    text = f'<?xml version="1.0"?>\n<robot name="{ROBOT_NAME}">\n'
    text += "".join(_link(name, boxes) for name, boxes in LINK_BOXES.items())
    text += "".join(_joint(j) for j in _JOINTS)
    return text + "</robot>\n"


def model_hash() -> str:
    """sha256 (hex) of ``urdf_text()``: the cache key of anything compiled from the model."""
    return hashlib.sha256(urdf_text().encode()).hexdigest()


def write_urdf(path: Path | str) -> Path:
    """Write ``urdf_text()`` to ``path`` (parents created) and return the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(urdf_text())
    return out


@dataclass(frozen=True, eq=False)
class Robot:
    """A loaded model: pinocchio's ``model`` and its scratch ``data``, and the frame ids.

    ``data`` is mutated by every kinematics call, so one Robot serves one thread at a time.
    lower_rad, upper_rad: (5,) float64 joint limits, as the URDF states them.
    """

    model: Any
    data: Any
    foot_a_id: int
    foot_b_id: int
    gripper_id: int
    lower_rad: NDArray[np.float64]
    upper_rad: NDArray[np.float64]
    urdf_sha256: str


def load_robot(urdf: str | None = None) -> Robot:
    """Build the pinocchio model from ``urdf`` (default ``urdf_text()``), fixed base at foot_a."""
    text = urdf_text() if urdf is None else urdf
    model = pin.buildModelFromXML(text)
    frame_ids = [int(model.getFrameId(n, pin.FrameType.BODY)) for n in _FRAMES]
    if any(fid >= model.nframes for fid in frame_ids):
        raise ValueError(f"URDF lacks one of the frames {_FRAMES}")
    return Robot(
        model=model,
        data=model.createData(),
        foot_a_id=frame_ids[0],
        foot_b_id=frame_ids[1],
        gripper_id=frame_ids[2],
        lower_rad=np.array(model.lowerPositionLimit, dtype=np.float64),
        upper_rad=np.array(model.upperPositionLimit, dtype=np.float64),
        urdf_sha256=hashlib.sha256(text.encode()).hexdigest(),
    )


@cache
def default_robot() -> Robot:
    """The process-wide Robot built from ``urdf_text()``, loaded on first use."""
    return load_robot()
