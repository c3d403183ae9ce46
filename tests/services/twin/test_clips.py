"""The compiled clip library of §4.3: gestures, IK compilation, the disk cache and validation.

A subset of the catalog (a leapfrog, a climb, a turn and switchLeg) is compiled once per module;
the whole library is the bench's business (it takes ~20 s)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from services.twin.clip_cache import cache_paths, library_key, load_or_compile
from services.twin.clip_validation import validate
from services.twin.clips import (
    KEYFRAME_TOLERANCE_M,
    SWITCH_SPLITS_HALF,
    ClipLibrary,
    clip_specs,
    compile_clip,
    compile_library,
    elbow_branches,
    planted_T_free,
    pose_error,
)
from services.twin.gestures import (
    KEYFRAMES_PER_CLIP,
    LIFT_KEYFRAMES,
    PAYLOAD_CLEARANCE_M,
    SWING_CLEARANCE_M,
    YAW_AXIS_CLEARANCE_M,
    bow_sides,
    swing_keyframes,
)
from services.twin.kinematics import fk
from services.twin.locomotion import (
    ACTIONS,
    BY_NAME,
    CATALOG,
    SWITCH_LEG,
    Action,
    swing_endpoints_m,
)
from services.twin.robot import load_robot, urdf_text

SUBSET = tuple(BY_NAME[n] for n in ("goForward", "climbUpFlatStairHalf", "turnLeft", "switchLeg"))
"""The actions compiled here: 3 moves x 4 + switchLeg's 5 splits x 4 = 32 clips."""

STRIPE_TOL_M = 1e-4
"""A clip's first and last keyframe put the free foot on its stripe to 0.1 mm (STYLE.md)."""


@pytest.fixture(scope="module")
def library() -> ClipLibrary:
    return compile_library(actions=SUBSET)


def test_library_spans_actions_entry_stances_payloads_and_parities() -> None:
    specs = clip_specs(ACTIONS)
    assert len(specs) == (len(CATALOG) + len(SWITCH_SPLITS_HALF)) * 2 * 2 == 264
    assert len({(a.name, split, payload, parity) for a, split, payload, parity in specs}) == 264


def test_every_clip_has_22_keyframes_and_passes(library: ClipLibrary) -> None:
    assert len(library.clips) == 32
    assert library.n_keyframes == 32 * KEYFRAMES_PER_CLIP
    for clip in library.clips:
        assert clip.q_rad.shape == (KEYFRAMES_PER_CLIP, 5)
        assert clip.targets.shape == (KEYFRAMES_PER_CLIP, 4, 4)
        assert clip.ok, (clip.key, clip.reason)
        assert clip.reason is None


def test_fk_of_every_keyframe_meets_its_target(library: ClipLibrary) -> None:
    for clip in library.clips:
        for target, q in zip(clip.targets, clip.q_rad, strict=True):
            miss_m, _ = pose_error(target, planted_T_free(q, clip.parity))
            assert miss_m <= KEYFRAME_TOLERANCE_M
            assert miss_m <= STRIPE_TOL_M  # the solver's own tolerance is far tighter


def test_start_and_end_keyframes_sit_exactly_on_their_stripes(library: ClipLibrary) -> None:
    for clip in library.clips:
        action = BY_NAME[clip.action]
        if action is SWITCH_LEG:
            continue  # its hold is checked against the stance model by validation
        start, end = swing_endpoints_m(action)
        for k, stripe in ((0, start), (-1, end)):
            miss_m, miss_rad = pose_error(stripe, planted_T_free(clip.q_rad[k], clip.parity))
            assert miss_m <= STRIPE_TOL_M and miss_rad <= 1e-6, (clip.key, k)


def test_no_elbow_branch_flips_and_the_elbow_stays_up(library: ClipLibrary) -> None:
    for clip in library.clips:
        branch = elbow_branches(clip.q_rad)
        assert branch[0] != 0 and np.all(branch == branch[0]), clip.key
        assert clip.max_joint_step_rad < math.radians(45.0)


def test_reverse_parity_is_the_chain_relabelled(library: ClipLibrary) -> None:
    """foot_a in foot_b's frame is FK of (θ4, -θ3, -θ2, -θ1, θ0): the chain is symmetric."""
    relabel = np.array([1.0, -1.0, -1.0, -1.0, 1.0])
    for clip in library.clips:
        if clip.parity != "b":
            continue
        for q in clip.q_rad:
            mirrored = fk(q[[4, 3, 2, 1, 0]] * relabel).base_T_foot_b
            assert np.abs(mirrored - planted_T_free(q, "b")).max() < 1e-9


@pytest.mark.parametrize("act", ACTIONS, ids=[a.name for a in ACTIONS])
def test_gesture_lifts_arches_and_lowers_level(act: Action) -> None:
    for side in bow_sides(act):
        empty = swing_keyframes(act, "empty", side)
        carrying = swing_keyframes(act, "carrying", side)
        assert empty.shape == (KEYFRAMES_PER_CLIP, 4, 4)
        assert np.allclose(empty[:, 2, :3], [0.0, 0.0, 1.0])  # level throughout
        if act is SWITCH_LEG:
            assert np.allclose(empty, empty[0])
            continue
        start, end = swing_endpoints_m(act)
        assert np.array_equal(empty[0], start) and np.array_equal(empty[-1], end)
        lift, lower = empty[: LIFT_KEYFRAMES + 1], empty[-LIFT_KEYFRAMES - 1 :]
        assert np.allclose(lift[:, :2, 3], start[:2, 3]) and np.all(np.diff(lift[:, 2, 3]) > 0)
        assert np.allclose(lower[:, :2, 3], end[:2, 3]) and np.all(np.diff(lower[:, 2, 3]) < 0)
        apex_m = max(start[2, 3], end[2, 3], 0.0) + SWING_CLEARANCE_M
        assert empty[:, 2, 3].max() == pytest.approx(apex_m, abs=1e-3)
        assert carrying[:, 2, 3].max() == pytest.approx(apex_m + PAYLOAD_CLEARANCE_M, abs=1e-3)
        plan_m = np.linalg.norm(empty[:, :2, 3], axis=1)
        assert plan_m.min() >= YAW_AXIS_CLEARANCE_M - 1e-9  # never over the θ0 axis
        heading = np.unwrap(np.arctan2(empty[:, 1, 0], empty[:, 0, 0]))
        assert heading[-1] - heading[0] == pytest.approx(act.turn_quarters * math.pi / 2)


def test_an_unreachable_gesture_is_a_failed_clip_with_a_reason() -> None:
    too_far = replace(BY_NAME["goForward"], name="goFar", forward_cells=8)
    clip = compile_clip(too_far, "empty", "a")
    assert not clip.ok
    assert clip.reason is not None and "misses its target" in clip.reason


def test_cache_round_trips_and_a_changed_model_recompiles(tmp_path: Path) -> None:
    actions = (BY_NAME["sideStepFlatLeft"],)
    first = load_or_compile(tmp_path, actions=actions)
    npz_path, json_path = cache_paths(tmp_path, first.key)
    assert npz_path.is_file() and json_path.is_file() and not first.from_cache
    again = load_or_compile(tmp_path, actions=actions)
    assert again.from_cache and again.key == first.key
    assert again.compile_s == pytest.approx(first.compile_s)
    for a, b in zip(first.clips, again.clips, strict=True):
        assert a.key == b.key and a.ok == b.ok and a.reason == b.reason
        for name in ("targets", "q_rad", "error_m", "error_rad", "elbow_branch"):
            assert np.array_equal(getattr(a, name), getattr(b, name))
    other_model = load_robot(urdf_text().replace('effort="10"', 'effort="11"'))
    assert library_key(other_model, actions) != first.key
    assert library_key(actions=(BY_NAME["sideStepFlatRight"],)) != first.key
    recompiled = load_or_compile(tmp_path, other_model, actions)
    assert not recompiled.from_cache and recompiled.key != first.key
    assert len(list(tmp_path.glob("clips-*.npz"))) == 2


def test_validation_of_the_subset_passes_in_both_parities_and_four_facings(
    library: ClipLibrary,
) -> None:
    report = validate(library, facings=4, offsets=2, seed=0)
    assert (report.actions, report.clips) == (4, 32)
    assert report.runs == 32 * 4 * 2 == report.runs_passed
    assert report.keyframes_checked == report.runs * KEYFRAMES_PER_CLIP
    assert report.passed and report.branch_jumps == 0 and not report.failures
    assert report.worst_error_mm < 0.1


def test_validation_catches_a_broken_clip(library: ClipLibrary) -> None:
    good = library.get("goForward", 0, "empty", "a")
    q = good.q_rad.copy()
    q[10, 2] = -q[10, 2]  # the elbow flipped at one keyframe
    broken = ClipLibrary((replace(good, q_rad=q),), "broken", 0.0)
    report = validate(broken, facings=1, offsets=1)
    assert report.runs == 1 and report.runs_passed == 0 and report.branch_jumps == 1
    assert "misses its target" in report.failures[0].reason
