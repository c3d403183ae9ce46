"""The clip library on disk: compiled once per model, catalog and keyframe settings (§4.3).

"Because each clip is validated once, offline, the planner can treat locomotion as a discrete
search over a trusted action set" (§4.3). ``load_or_compile`` keeps that promise cheaply: the
library is written as ``clips-<key>.npz`` (the arrays) beside ``clips-<key>.json`` (a small
index: the full key, the model hash, the compile time and each clip's name, verdict and
reason), and reloaded whenever the key matches. The key (``library_key``) hashes everything a
clip depends on: the URDF (``Robot.urdf_sha256``, i.e. ``robot.model_hash()`` for the default
model), every compiled action's fields, the gesture constants, the solver settings and the
pass/fail limits; change any of them and the next call recompiles into a new file.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path
from typing import Final, cast

import numpy as np

from services.twin import gestures
from services.twin.clips import (
    CLIP_IK_SETTINGS,
    KEYFRAME_TOLERANCE_M,
    KEYFRAME_TOLERANCE_RAD,
    MAX_JOINT_STEP_RAD,
    SWITCH_SPLITS_HALF,
    Clip,
    ClipLibrary,
    Parity,
    compile_library,
)
from services.twin.gestures import Payload
from services.twin.locomotion import ACTIONS, Action
from services.twin.robot import Robot, default_robot

CACHE_FORMAT: Final[int] = 1
"""Version of the file layout below and of the gesture and compile code; part of the key, so
bumping it recompiles. The key sees every named constant, not code: bump this on a change to
how ``gestures`` shapes a swing or ``clips`` chooses a solution."""

KEY_CHARS_IN_NAME: Final[int] = 16
"""Hex digits of the key in the file names (64 bits: collisions are not a practical concern,
and the index holds the full key, which is what a load checks)."""

_ARRAYS: Final[tuple[str, ...]] = ("targets", "q_rad", "error_m", "error_rad", "elbow_branch")
"""The per-keyframe arrays of ``Clip``, stacked over clips in the npz."""


def library_key(robot: Robot | None = None, actions: Iterable[Action] = ACTIONS) -> str:
    """sha256 (hex) of everything the compiled clips depend on (module docstring)."""
    rob = default_robot() if robot is None else robot
    settings = {
        "format": CACHE_FORMAT,
        "model": rob.urdf_sha256,
        "actions": [asdict(a) for a in actions],
        "keyframes": {
            "per_clip": gestures.KEYFRAMES_PER_CLIP,
            "lift_keyframes": gestures.LIFT_KEYFRAMES,
            "lift_m": gestures.LIFT_M,
            "swing_clearance_m": gestures.SWING_CLEARANCE_M,
            "payload_clearance_m": gestures.PAYLOAD_CLEARANCE_M,
            "yaw_axis_clearance_m": gestures.YAW_AXIS_CLEARANCE_M,
            "switch_splits_half": list(SWITCH_SPLITS_HALF),
        },
        "ik": asdict(CLIP_IK_SETTINGS),
        "checks": [KEYFRAME_TOLERANCE_M, KEYFRAME_TOLERANCE_RAD, MAX_JOINT_STEP_RAD],
    }
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()


def cache_paths(cache_dir: Path, key: str) -> tuple[Path, Path]:
    """(npz, json) paths of the library compiled under ``key``."""
    stem = f"clips-{key[:KEY_CHARS_IN_NAME]}"
    return cache_dir / f"{stem}.npz", cache_dir / f"{stem}.json"


def save_library(library: ClipLibrary, cache_dir: Path, robot: Robot | None = None) -> Path:
    """Write ``library`` under its key into ``cache_dir`` (created); returns the npz path."""
    rob = default_robot() if robot is None else robot
    npz_path, json_path = cache_paths(cache_dir, library.key)
    cache_dir.mkdir(parents=True, exist_ok=True)
    arrays = {name: np.stack([getattr(c, name) for c in library.clips]) for name in _ARRAYS}
    np.savez_compressed(npz_path, **arrays)  # type: ignore[arg-type]
    index = {
        "key": library.key,
        "model_hash": rob.urdf_sha256,
        "compile_s": library.compile_s,
        "clips": [
            {
                "action": c.action,
                "entry_split_half": c.entry_split_half,
                "payload": c.payload,
                "parity": c.parity,
                "max_joint_step_rad": c.max_joint_step_rad,
                "ok": c.ok,
                "reason": c.reason,
            }
            for c in library.clips
        ],
    }
    json_path.write_text(json.dumps(index, indent=1))
    return npz_path


def load_library(cache_dir: Path, key: str) -> ClipLibrary | None:
    """The library compiled under ``key`` from ``cache_dir``, or None when it is not there (or
    its index names another key)."""
    npz_path, json_path = cache_paths(cache_dir, key)
    if not (npz_path.is_file() and json_path.is_file()):
        return None
    index = json.loads(json_path.read_text())
    if index.get("key") != key:
        return None
    with np.load(npz_path) as data:
        arrays = {name: np.array(data[name]) for name in _ARRAYS}
    clips = tuple(
        Clip(
            action=str(meta["action"]),
            entry_split_half=int(meta["entry_split_half"]),
            payload=cast(Payload, meta["payload"]),
            parity=cast(Parity, meta["parity"]),
            targets=arrays["targets"][n],
            q_rad=arrays["q_rad"][n],
            error_m=arrays["error_m"][n],
            error_rad=arrays["error_rad"][n],
            elbow_branch=arrays["elbow_branch"][n],
            max_joint_step_rad=float(meta["max_joint_step_rad"]),
            ok=bool(meta["ok"]),
            reason=meta["reason"],
        )
        for n, meta in enumerate(index["clips"])
    )
    return ClipLibrary(clips, key, float(index["compile_s"]), from_cache=True)


def load_or_compile(
    cache_dir: Path, robot: Robot | None = None, actions: Iterable[Action] = ACTIONS
) -> ClipLibrary:
    """The library for this model, catalog and settings: loaded from ``cache_dir`` when its key
    is there, else compiled and written there first."""
    rob = default_robot() if robot is None else robot
    acts = tuple(actions)
    key = library_key(rob, acts)
    cached = load_library(cache_dir, key)
    if cached is not None:
        return cached
    library = compile_library(rob, acts, key)
    save_library(library, cache_dir, rob)
    return library
