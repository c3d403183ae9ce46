"""The twin's ``macros``: one macro per validated clip, every failed clip named, and nothing
compiled when the caller's table is current."""

from __future__ import annotations

import dataclasses

import numpy as np

from proto.twin import MacrosRequest
from services.twin.clips import ClipLibrary, compile_library
from services.twin.handlers import handle_macros
from services.twin.locomotion import BY_NAME


def test_macros_are_the_clips_keyframes_and_failures_are_named() -> None:
    compiled = compile_library(actions=[BY_NAME["goForward"]], key="k" * 64)
    broken = dataclasses.replace(compiled.clips[0], ok=False, reason="keyframe 3 misses")
    library = ClipLibrary((broken, *compiled.clips[1:]), compiled.key, compiled.compile_s)
    calls: list[int] = []

    def lib() -> ClipLibrary:
        calls.append(1)
        return library

    reply = handle_macros(MacrosRequest(), library.key, lib)
    assert not reply.unchanged and reply.library_key == library.key and calls == [1]
    assert len(reply.macros) == len(library.clips) - 1 and len(reply.missing) == 1
    assert reply.missing[0].reason == "keyframe 3 misses"
    assert "goForward" in reply.actions and "switchLeg" in reply.actions
    for macro in reply.macros:
        clip = library.get(macro.action, macro.entry_split_half, macro.payload, macro.parity)
        assert macro.joint_angles_rad.shape == (22, 5) and macro.duration_s == 9.0
        assert np.array_equal(macro.joint_angles_rad, clip.q_rad)
    same = handle_macros(MacrosRequest(known_library_key=library.key), library.key, lib)
    assert same.unchanged and not same.macros and calls == [1]
