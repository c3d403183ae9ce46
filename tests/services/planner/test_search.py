"""The search planner on the RL planner's table and mask."""

from __future__ import annotations

import numpy as np

from proto.catalog import PLANNER_BLOCK_NAMES
from services.planner.placements import WORKSPACE_CELLS as W
from services.planner.search import SearchSettings, covers, doomed, lookahead, search_plan
from services.planner.state import BuildState, Workspace, workspace


def _replay_is_legal(ws: Workspace, rows: list[int]) -> BuildState:
    s = BuildState(ws)
    for r in rows:
        assert s.legal()[r]
        s.place(r)
    return s


def test_cantilever_builds_with_staggers() -> None:
    req = np.zeros((W, W, W), dtype=bool)
    req[0:2, 0:4, 0:6] = True
    req[0:6, 0:4, 6:8] = True
    ws = workspace(req)
    r = search_plan(ws)
    assert r.complete and r.stop == "complete"
    s = _replay_is_legal(ws, r.placements)
    assert s.complete
    names = {ws.table.block_name(i) for i in r.placements}
    assert "2x4x2-o2-y" in names  # the deck cannot be reached with flat blocks alone
    assert len(r.legal_counts) == len(r.placements) + 1


def test_box_builds_without_backtracking() -> None:
    req = np.zeros((W, W, W), dtype=bool)
    req[2:12, 3:13, 0:5] = True
    ws = workspace(req)
    r = search_plan(ws)
    assert r.complete
    assert _replay_is_legal(ws, r.placements).complete


def test_untileable_target_is_a_reported_dead_end() -> None:
    req = np.zeros((W, W, W), dtype=bool)
    req[0:3, 0:3, 0] = True  # 9 cells: every block covers an even number in a layer
    r = search_plan(workspace(req), SearchSettings(node_budget=1000, time_limit_s=5.0))
    assert not r.complete
    assert r.stop == "dead_end"
    assert r.coverage < 1.0


def _eave_corner() -> tuple[Workspace, list[int]]:
    """A corner of tiny-house-v1's eave band (its window 1, x 0-5, y 10-15, courses 12-15):
    two wall courses on the finished course below, an eave course overhanging the wall on
    both sides, and a roof course over it all. And a prefix that walls up with 2x2s and then
    lays a 2x4 along the eave's inner edge."""
    req = np.zeros((W, W, W), dtype=bool)
    floor = np.zeros((W, W), dtype=bool)
    for z in (0, 1):  # the wall: an L two cells thick
        req[0:2, 0:4, z] = req[2:6, 2:4, z] = True
    floor[0:2, 0:4] = floor[2:6, 2:4] = True
    req[0:4, 0:6, 2] = req[4:6, 2:4, 2] = True  # the eave
    req[0:6, 0:6, 3] = True  # the roof
    ws = workspace(req, req, floor)
    prefix = [("2x2", 0, (x, y, z)) for z in (0, 1) for x, y in ((0, 0), (0, 2), (2, 2), (4, 2))]
    prefix.append(("2x4", 0, (0, 0, 2)))
    t = ws.table
    rows = [
        int(np.flatnonzero(
            (t.block_ids == PLANNER_BLOCK_NAMES.index(name)) & (t.yaws == yaw)
            & (t.anchors == anchor).all(axis=1)
        )[0])
        for name, yaw, anchor in prefix
    ]  # fmt: skip
    return ws, rows


def _completable(state: BuildState, budget: list[int]) -> bool:
    """Exhaustive depth-first search from ``state`` (``budget``: nodes left, shared)."""
    if state.complete:
        return True
    for i in np.flatnonzero(state.legal()):
        budget[0] -= 1
        assert budget[0] > 0, "the exhaustive search ran out of budget"
        state.place(int(i))
        found = _completable(state, budget)
        state.undo()
        if found:
            return True
    return False


def test_doomed_sees_a_seat_no_other_block_can_fill() -> None:
    """After the 2x4 along the eave's inner edge, the eave's outer corner (x 2-3, y 4-5) can
    only be covered by a flat block over nothing or a 3x2x2 stagger whose upper course rests
    on that 2x4's course: its seat (x 3, y 4-5) could only be filled by a block that overlaps
    the stagger itself. ``doomed`` calls the state dead there (the cover test of a seat looks
    for a filler beside the cover), and an exhaustive search agrees; one placement earlier the
    lookahead drops the 2x4."""
    ws, rows = _eave_corner()
    state = _replay_is_legal(ws, rows)
    cov = covers(ws)
    assert doomed(state, cov, 0, W - 1)
    assert not _completable(state, [200_000])
    state.undo()
    assert not doomed(state, cov, 0, W - 1)
    legal = state.legal()
    assert legal[rows[-1]] and not lookahead(state, cov, legal)[rows[-1]]


def test_doomed_never_calls_a_completable_state_dead() -> None:
    """Soundness: at every prefix of a complete build (the eave corner, a cantilever, a box)
    no cell of any layer is called doomed."""
    cantilever = np.zeros((W, W, W), dtype=bool)
    cantilever[0:2, 0:4, 0:6] = True
    cantilever[0:6, 0:4, 6:8] = True
    box = np.zeros((W, W, W), dtype=bool)
    box[2:8, 3:9, 0:4] = True
    for ws in (_eave_corner()[0], workspace(cantilever), workspace(box)):
        result = search_plan(ws)
        assert result.complete
        cov = covers(ws)
        state = BuildState(ws)
        for row in result.placements:
            assert not doomed(state, cov, 0, W - 1)
            state.place(row)
        assert state.complete
