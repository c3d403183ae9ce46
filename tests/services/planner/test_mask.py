"""The action mask (Appendix B.4): the numba fast path equals the plain reference, and each
predicate forbids what it says it forbids."""

from __future__ import annotations

import numpy as np
import pytest

from services.planner.mask import RECTANGLES, _reference_tileable, legal_reference, tileable
from services.planner.placements import WORKSPACE_CELLS as W
from services.planner.placements import placement_table, ravel
from services.planner.state import BuildState, workspace


def _row(ws, name: str, yaw: int, anchor: tuple[int, int, int]) -> int:
    from proto.catalog import placement_cells

    row = ws.table.index_of(placement_cells(name, yaw, anchor))
    assert row is not None, (name, yaw, anchor)
    return row


def _cantilever() -> np.ndarray:
    req = np.zeros((W, W, W), dtype=bool)
    req[0:2, 0:4, 0:6] = True
    req[0:6, 0:4, 6:8] = True
    return req


def test_funnel_counts_match_the_thesis_for_any_target() -> None:
    """Fig. 6.3a: 90,112 conceivable placements in 16^3, 49,860 in bounds."""
    req = np.zeros((W, W, W), dtype=bool)
    req[0:4, 0:4, 0:2] = True
    funnel = placement_table(req).funnel
    assert funnel.conceivable == 90_112
    assert funnel.in_bounds == 49_860


def test_every_row_lies_on_the_target_and_is_found_by_its_cells() -> None:
    req = _cantilever()
    table = placement_table(req)
    flat = req.reshape(-1)
    for i in range(len(table)):
        cells = table.cells_xyz(i)
        assert flat[ravel(cells)].all()
        assert table.index_of(cells) == i


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_path_equals_reference_on_random_states(seed: int) -> None:
    rng = np.random.default_rng(seed)
    req = np.zeros((W, W, W), dtype=bool)
    req[1:9, 2:8, 0:3] = True
    req[3:5, 2:12, 3:5] = True  # a deck overhanging the box
    allowed = req.copy()
    if seed == 2:
        allowed[9:11, 2:8, 0:3] = True  # optional scaffold beside the box
    ws = workspace(req, allowed)
    checked = 0
    for _ in range(6):
        s = BuildState(ws)
        while True:
            fast = s.legal()
            ref = legal_reference(ws.table, s.occupancy(), ws.required, ws.allowed, ws.floor)
            np.testing.assert_array_equal(fast, ref)
            checked += 1
            if not fast.any():
                break
            s.place(int(rng.choice(np.flatnonzero(fast))))
    assert checked > 20


def test_layer_order_support_and_column_clear() -> None:
    ws = workspace(_cantilever())
    s = BuildState(ws)
    legal = s.legal()
    # layer order: nothing above layer 0 is legal on an empty workspace
    assert all(ws.table.anchors[i, 2] == 0 for i in np.flatnonzero(legal))
    for z in range(6):
        s.place(_row(ws, "2x4", 0, (0, 0, z)))
    legal = s.legal()
    # support: a flat block on the deck entirely beyond the column has nothing below it
    assert not legal[_row(ws, "2x2", 0, (4, 0, 6))]
    assert legal[_row(ws, "2x4", 0, (0, 0, 6))]


def test_stagger_safety_and_the_cantilever_stagger() -> None:
    ws = workspace(_cantilever())
    s = BuildState(ws)
    for z in range(6):
        s.place(_row(ws, "2x4", 0, (0, 0, z)))
    # the stagger whose upper course reaches back over x = 0..1 seals those cells while empty
    back = _row(ws, "2x4x2-o2-y", 1, (0, 0, 6))
    assert not s.legal()[back]
    s.place(_row(ws, "2x4", 0, (0, 0, 6)))
    assert s.legal()[back]  # now it hangs from the filled cells under its upper course


def test_residual_guard_forbids_a_one_cell_slit() -> None:
    req = np.zeros((W, W, W), dtype=bool)
    req[0:5, 0:2, 0] = True  # a 5x2 strip: 10 cells
    ws = workspace(req)
    s = BuildState(ws)
    legal = s.legal()
    # a 2x2 at x = 1..2 leaves a 1x2 sliver at x = 0 that no block can fill
    assert not legal[_row(ws, "2x2", 0, (1, 0, 0))]
    assert legal[_row(ws, "2x2", 0, (0, 0, 0))]
    s.guard = False
    assert s.legal()[_row(ws, "2x2", 0, (1, 0, 0))]


def test_exact_tiling_rejects_a_balanced_slit_free_region() -> None:
    """4x5 less two corners on one side: even, colour-balanced, every cell in a 2x2 window,
    yet no union of course rectangles covers it; the full 4x5 is covered."""
    full = np.ones((4, 5), dtype=bool)
    notched = full.copy()
    notched[0, 4] = notched[3, 4] = False
    for region, expected in ((full, True), (notched, False)):
        xs, ys = np.nonzero(region)
        cells = (xs * W + ys).astype(np.int64)
        assert tileable(cells, len(cells), W, RECTANGLES, 10**6) is expected
        assert (
            _reference_tileable({(int(x), int(y)) for x, y in zip(xs, ys, strict=True)}) is expected
        )


def test_place_and_undo_restore_the_state() -> None:
    ws = workspace(_cantilever())
    s = BuildState(ws)
    before = (s.occ.copy(), s.top.copy(), s.layer_left.copy(), s.legal())
    s.place(_row(ws, "2x4", 0, (0, 0, 0)))
    s.place(_row(ws, "2x4", 0, (0, 0, 1)))
    assert s.covered == 16
    s.undo()
    s.undo()
    after = (s.occ, s.top, s.layer_left, s.legal())
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a, b)
