"""The search planner on the RL planner's table and mask."""

from __future__ import annotations

import numpy as np

from services.planner.placements import WORKSPACE_CELLS as W
from services.planner.search import SearchSettings, search_plan
from services.planner.state import BuildState, workspace


def _replay_is_legal(ws, rows: list[int]) -> BuildState:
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
