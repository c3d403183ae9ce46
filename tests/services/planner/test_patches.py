"""Patch decomposition and symmetry reuse (Appendix C.4): the split's invariants, cuts that keep
patches buildable, dedupe, the catalog's mirror closure, mirrored plans and the stitched order."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from numpy.typing import NDArray

from proto.catalog import PLANNER_BLOCK_NAMES, block
from services.planner.patches import (
    PATCH_CELLS,
    REPEAT_MIN_VOXELS,
    Decomposition,
    SymmetryPlane,
    decompose,
    global_cells,
    mirror_cells,
    plan_cells,
    reconstruct,
    repeat_bands,
    stitch,
)
from services.planner.state import BuildState, workspace
from services.planner.tasks import PatchPlan, PatchTask, solve_patch


def cells_of(grid: NDArray[np.bool_]) -> NDArray[np.int64]:
    return np.argwhere(grid).astype(np.int64)


def arch() -> NDArray[np.int64]:
    """40 x 10 x 36: two 8-wide legs 20 layers high, halves corbelling one cell a layer toward
    the crown, a crown that closes at z = 28 and narrows above; symmetric about x = 20, y = 5."""
    g = np.zeros((40, 10, 36), dtype=bool)
    g[0:8, :, 0:20] = True
    g[32:40, :, 0:20] = True
    for z in range(20, 28):
        reach = 8 + (z - 19)
        g[0:reach, :, z] = True
        g[40 - reach : 40, :, z] = True
    for z in range(28, 36):
        g[z - 28 : 40 - (z - 28), :, z] = True
    return cells_of(g)


def pier_wall() -> NDArray[np.int64]:
    """A wall 2 thick and 18 long (y) with window openings at z = 2..5 that leave a 3-wide
    pier at y = 0..2 and a 2-wide pier at y = 15..16: a cut at y = 16 would split it 1 + 1."""
    g = np.zeros((2, 18, 8), dtype=bool)
    g[:, :, :] = True
    g[:, 3:15, 2:6] = False
    g[:, 17, 2:6] = False
    return cells_of(g)


def window_wall(length: int = 64, height: int = 6) -> NDArray[np.int64]:
    """A long wall 2 thick with a window every 16 cells (openings y = 16k + 4 .. 16k + 11 at
    z = 2..3): a repetitive target whose patches repeat."""
    g = np.ones((2, length, height), dtype=bool)
    for k in range(length // 16):
        g[:, 16 * k + 4 : 16 * k + 12, 2:4] = False
    return cells_of(g)


def check_invariants(target: NDArray[np.int64], d: Decomposition, banded: bool = False) -> None:
    # every cell in exactly one patch
    got = global_cells(d)
    assert len(got) == len(target)
    assert len(np.unique(got, axis=0)) == len(got)
    assert set(map(tuple, got.tolist())) == set(map(tuple, target.tolist()))
    grid = np.zeros(tuple(target.max(axis=0) + 2), dtype=bool)
    grid[tuple(target.T)] = True
    for p in d.patches:
        assert p.required.shape == (PATCH_CELLS,) * 3 and p.floor.shape == (PATCH_CELLS,) * 2
        nx, ny, nz = p.extent
        assert max(p.extent) <= PATCH_CELLS
        assert not p.allowed[nx:].any() and not p.allowed[:, ny:].any()
        assert not p.allowed[:, :, nz:].any()
        assert banded or p.offset[2] % PATCH_CELLS == 0  # bottom-aligned
        x0, y0, z0 = p.offset
        if z0 == 0:
            assert p.floor.all()
        else:
            expect = np.zeros((PATCH_CELLS, PATCH_CELLS), dtype=bool)
            expect[:nx, :ny] = grid[x0 : x0 + nx, y0 : y0 + ny, z0 - 1]
            assert np.array_equal(p.floor, expect)
    assert set(d.unique_ids) == {p.representative for p in d.patches}
    # a window's bands stack from its bottom-aligned base, layer after layer
    for w in {p.window for p in d.patches}:
        bands = sorted((p.offset[2], p.extent[2]) for p in d.patches if p.window == w)
        assert bands[0][0] % PATCH_CELLS == 0
        for (z0, nz), (z1, _) in itertools.pairwise(bands):
            assert z1 == z0 + nz


def solve(d: Decomposition) -> dict[int, PatchPlan]:
    return {
        pid: solve_patch(PatchTask(pid, d.patch(pid).required, d.patch(pid).allowed,
                                   d.patch(pid).floor))
        for pid in d.unique_ids
    }  # fmt: skip


@pytest.fixture(scope="module")
def arch_split() -> tuple[NDArray[np.int64], Decomposition]:
    target = arch()
    return target, decompose(target)


def test_arch_invariants_and_symmetry(arch_split: tuple[NDArray[np.int64], Decomposition]) -> None:
    target, d = arch_split
    check_invariants(target, d)
    assert set(d.planes) == {SymmetryPlane("x", 20.0), SymmetryPlane("y", 5.0)}
    assert len(d.patches) >= 8  # 40 wide, 36 high: 3 x 3 boxes, less the empty one under the crown
    # the split is mirror-symmetric about x = 20, so the right half reuses the left
    for chunk in d.cuts:
        assert list(chunk.x) == [40 - c for c in reversed(chunk.x)]
    assert len(d.unique_ids) < len(d.patches)
    assert any(p.mirror == (True, False) for p in d.patches)


def test_asymmetric_target_has_no_planes() -> None:
    g = np.zeros((6, 4, 8), dtype=bool)
    g[0:2, 0:4, 0:6] = True
    g[0:6, 0:4, 6:8] = True
    d = decompose(cells_of(g))
    assert d.planes == (SymmetryPlane("y", 2.0),)
    assert len(d.patches) == 1  # fits one workspace: never cut, symmetric or not


def test_pier_wall_is_cut_beside_the_pier_and_every_patch_builds() -> None:
    target = pier_wall()
    d = decompose(target)
    check_invariants(target, d)
    ((cuts,),) = (chunk.y for chunk in d.cuts)
    assert len(cuts) == 3 and cuts[1] not in (16, 17), cuts  # never through the 2-wide pier
    plans = solve(d)
    assert all(plan.complete for plan in plans.values()), {k: p.stop for k, p in plans.items()}


def test_repetitive_wall_dedupes() -> None:
    target = window_wall()
    d = decompose(target)
    check_invariants(target, d)
    assert len(d.patches) >= 4
    assert len(d.unique_ids) <= len(d.patches) // 2
    identical = [p for p in d.patches if not p.unique and p.mirror == (False, False)]
    assert identical, "translated repeats collapse onto one representative"


@pytest.mark.parametrize("name", PLANNER_BLOCK_NAMES)
@pytest.mark.parametrize("axis", [0, 1])
def test_catalog_is_mirror_closed(name: str, axis: int) -> None:
    b = block(name)
    yaws = {q: b.rotated(q) for q in range(4)}
    for q, offsets in yaws.items():
        mirrored = offsets.copy()
        mirrored[:, axis] = -mirrored[:, axis]
        mirrored -= mirrored.min(axis=0)
        key = mirrored[np.lexsort(mirrored.T[::-1])].tobytes()
        assert any(o[np.lexsort(o.T[::-1])].tobytes() == key for o in yaws.values()), (name, q)


def _asymmetric_target() -> NDArray[np.bool_]:
    g = np.zeros((PATCH_CELLS,) * 3, dtype=bool)
    g[0:2, 0:4, 0:6] = True  # column
    g[0:6, 0:4, 6:8] = True  # deck reaching out along +x
    g[6:10, 2:6, 0:2] = True  # a low block off to one side
    return g


@pytest.mark.parametrize("mirror", [(True, False), (False, True), (True, True)])
def test_mirrored_plan_replays_legally(mirror: tuple[bool, bool]) -> None:
    source_grid = _asymmetric_target()
    src_cells = cells_of(source_grid)
    extent = (int(src_cells[:, 0].max()) + 1, int(src_cells[:, 1].max()) + 1)
    (src,) = decompose(src_cells).patches
    (tgt,) = decompose(mirror_cells(src_cells, extent, mirror)).patches
    plan = solve(decompose(src_cells))[0]
    assert plan.complete
    mirrored = reconstruct(plan, src, tgt, mirror)
    ws = workspace(tgt.required, tgt.allowed, tgt.floor)
    state = BuildState(ws)
    for cells in plan_cells(mirrored):
        row = ws.table.index_of(cells)
        assert row is not None and state.legal()[row]
        state.place(row)
    assert state.complete


def test_reconstructed_patches_match_their_own_targets(
    arch_split: tuple[NDArray[np.int64], Decomposition],
) -> None:
    _, d = arch_split
    plans = solve(d)
    for p in d.patches:
        if p.unique:
            continue
        rep = d.patch(p.representative)
        plan = reconstruct(plans[rep.patch_id], rep, p, p.mirror)
        ws = workspace(p.required, p.allowed, p.floor)
        state = BuildState(ws)
        for cells in plan_cells(plan):
            row = ws.table.index_of(cells)
            assert row is not None and state.legal()[row]
            state.place(row)
        assert state.coverage == pytest.approx(plans[rep.patch_id].coverage)


def test_stitch_keeps_patch_order_and_rises_course_by_course() -> None:
    target = window_wall(length=40, height=20)
    d = decompose(target)
    assert len({p.offset[2] for p in d.patches}) == 2  # two z chunks
    plans = solve(d)
    steps = stitch(d, plans)
    # each patch's own order, and every patch's placements present
    for p in d.patches:
        own = [s.patch_step for s in steps if s.patch_id == p.patch_id]
        assert own == sorted(own)
        rep_plan = plans[p.representative]
        assert len(own) == len(rep_plan.block_ids)
    # lower chunks first; within a chunk the running lowest layer never goes down
    chunk = [d.patch(s.patch_id).offset[2] for s in steps]
    assert chunk == sorted(chunk)
    running: dict[int, int] = {}
    keys = []
    for s in steps:
        running[s.patch_id] = max(running.get(s.patch_id, -1), int(s.cells[:, 2].min()))
        keys.append((d.patch(s.patch_id).offset[2], running[s.patch_id]))
    assert keys == sorted(keys)
    # global cells are the patch cells moved by their offsets; complete plans cover the target
    if all(plan.complete for plan in plans.values()):
        built = np.concatenate([s.cells for s in steps])
        assert len(np.unique(built, axis=0)) == len(built) == len(target)
    for s in steps:
        assert s.block_name in PLANNER_BLOCK_NAMES
        np.testing.assert_array_equal(s.cells.min(axis=0), np.asarray(s.anchor))


# --- vertical repeat bands (Appendix C.4) -------------------------------------------------------


def _layers(pattern: str) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """A 6 x 6 patch, one layer per letter: a, a 4 x 4 square; b, the square less a window
    that a carries over (b stands on a, a overhangs b); c, the 6 x 6 slab overhanging a; d, c
    less a corner."""
    kinds = {k: np.zeros((6, 6), dtype=bool) for k in "abcd"}
    kinds["a"][0:4, 0:4] = True
    kinds["b"][0:4, 0:4] = True
    kinds["b"][1:3, 0:1] = False
    kinds["c"][:, :] = True
    kinds["d"][:, :] = True
    kinds["d"][5, 5] = False
    g = np.stack([kinds[k] for k in pattern], axis=2)
    return g, g.copy()


def test_repeat_bands_cut_runs_by_the_period_and_never_under_an_overhang() -> None:
    req, alw = _layers("aaaabbbbaaaaaacd")
    # a's run: cut inside; b stands on a, so its run is cut at its start too; a over b
    # overhangs (the lintel), so no cut at 8; c over a overhangs, and c, d do not repeat
    assert repeat_bands(req, alw) == [(0, 2), (2, 4), (4, 6), (6, 10), (10, 12), (12, 16)]


def test_repeat_bands_need_two_repeats_and_an_odd_layer_joins_what_follows() -> None:
    req, alw = _layers("aaa")
    assert repeat_bands(req, alw) == [(0, 3)]  # one and a half periods: no repeat
    req, alw = _layers("aaaaabb")
    assert repeat_bands(req, alw) == [(0, 2), (2, 4), (4, 7)]  # a run of 5: its fifth joins b
    req, alw = _layers("bbbbbbcd")
    assert repeat_bands(req, alw) == [(0, 2), (2, 4), (4, 8)]


def tall_wall(height: int = PATCH_CELLS) -> NDArray[np.int64]:
    """A 4 x 16 wall ``height`` courses tall: one 16^3 window of identical layers."""
    return cells_of(np.ones((4, 16, height), dtype=bool))


def test_a_tall_wall_is_planned_as_two_bands_and_stacked() -> None:
    target = tall_wall()
    assert len(target) > REPEAT_MIN_VOXELS
    assert len(decompose(target).patches) == 1
    d = decompose(target, repeats=True)
    check_invariants(target, d, banded=True)
    assert [p.offset[2] for p in d.patches] == list(range(0, PATCH_CELLS, 2))
    # the ground band, and one band on a finished course that every band above repeats
    assert len(d.unique_ids) == 2
    assert all(p.representative == 1 for p in d.patches[1:])
    plans = solve(d)
    assert all(plan.complete for plan in plans.values())
    steps = stitch(d, plans)
    built = np.concatenate([s.cells for s in steps])
    assert len(np.unique(built, axis=0)) == len(built) == len(target)
    lowest = [int(s.cells[:, 2].min()) for s in steps]
    assert lowest == sorted(lowest)  # course by course, band after band
    # a two-course stagger fits a band of the period's two layers
    assert any(int(np.ptp(s.cells[:, 2])) == 1 for s in steps)


def test_small_patches_and_whole_windows_are_not_cut() -> None:
    small = tall_wall(height=8)  # 512 voxels: one window, as the thesis trains small targets
    assert len(decompose(small, repeats=True).patches) == 1
    assert len(decompose(tall_wall(), repeats=True, whole=frozenset({0})).patches) == 1
