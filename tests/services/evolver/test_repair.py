"""Target repair of §3.4 / Appendix C.1: the six validators on hand-built grids and on the
generalisation shapes of §6.3, the mutations (additive but for isolated-cell removal), and
Algorithm 1's loop (ends "ok", "stuck" or "budget", never loops)."""

from __future__ import annotations

import time
from typing import Final

import numpy as np
import pytest
from numpy.typing import NDArray

from services.evolver.repair import (
    MAX_PAD_ITERATIONS,
    MAX_REPAIR_STEPS,
    REPAIR_DEPTHS,
    mutate,
    repair_progressive,
    repair_until_ok,
)
from services.evolver.validators import (
    RULES,
    VALIDATORS,
    Violation,
    check,
    collect_violations,
    first_violation,
)
from services.voxeliser.generalisation import GROWTH_MARGIN, SHAPES, WORKSPACE, box

SHAPE_OF_RULE: Final[dict[str, str]] = {
    "floating_base": "gen-portal-short-leg",
    "odd_solid_layer": "gen-tower",
    "odd_bounding_box": "gen-odd-u",
    "overhang": "gen-cantilever-1",
    "thin_ribbon": "gen-ribbon-wall",
    "isolated_cell": "gen-islands",
}
"""The shape built to exercise each rule."""

ORDINARY: Final[tuple[str, ...]] = tuple(
    n for n in SHAPES if n not in ("gen-pocket", "gen-control")
)


def grid_of(cells: NDArray[np.int64], shape: tuple[int, int, int] = (8, 8, 6)) -> NDArray[np.bool_]:
    g = np.zeros(shape, dtype=np.bool_)
    g[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    return g


def cells_of(*triples: tuple[int, int, int]) -> NDArray[np.int64]:
    return np.array(triples, dtype=np.int64).reshape(-1, 3)


TINY: Final[dict[str, NDArray[np.bool_]]] = {
    "floating_base": grid_of(box(0, 0, 1, 2, 2, 2)),
    "odd_solid_layer": grid_of(box(0, 0, 0, 3, 2, 1)),
    "odd_bounding_box": grid_of(cells_of((0, 0, 0), (1, 0, 0), (2, 0, 0), (0, 1, 0), (1, 1, 0))),
    "overhang": grid_of(np.concatenate([box(0, 0, 0, 2, 2, 2), box(0, 0, 2, 4, 2, 1)])),
    "thin_ribbon": grid_of(np.concatenate([box(0, 0, 0, 4, 1, 1), box(0, 1, 0, 1, 3, 1)])),
    "isolated_cell": grid_of(cells_of((3, 3, 0))),
}
"""One hand-built grid per rule."""


def buildable() -> list[NDArray[np.bool_]]:
    return [SHAPES["gen-control"].grid(), grid_of(box(0, 0, 0, 4, 4, 3))]


@pytest.mark.parametrize("rule", RULES)
def test_each_validator_fires_on_its_shape_and_tiny_grid(rule: str) -> None:
    for g in (SHAPES[SHAPE_OF_RULE[rule]].grid(), TINY[rule]):
        found = VALIDATORS[rule](g, 1)
        assert found and all(v.rule == rule for v in found)
        assert rule in {v.rule for v in collect_violations(g)}
        for v in found:
            assert v.cells.dtype == np.int64 and v.cells.shape[1] == 3
            assert g[v.cells[:, 0], v.cells[:, 1], v.cells[:, 2]].all()


@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("depth", REPAIR_DEPTHS)
def test_validators_are_silent_on_buildable_targets(rule: str, depth: int) -> None:
    for g in buildable():
        assert check(rule, g, depth) == []
        assert collect_violations(g, depth) == []
        assert first_violation(g, depth) is None


def test_violations_come_in_priority_order() -> None:
    g = SHAPES["gen-islands"].grid() | SHAPES["gen-portal-short-leg"].grid()
    found = collect_violations(g)
    ranks = [RULES.index(v.rule) for v in found]
    assert ranks == sorted(ranks)
    first = first_violation(g)
    assert first is not None and first.rule == found[0].rule == "floating_base"
    assert found[0].layer is None and all(v.layer is not None for v in found[1:])


def test_floating_base_is_limited_to_layers_one_and_two() -> None:
    assert check("floating_base", grid_of(box(0, 0, 2, 2, 2, 2))) != []
    assert check("floating_base", grid_of(box(0, 0, 3, 2, 2, 2))) == []


def test_overhang_depth_and_thick_overhangs() -> None:
    # a 2x2 column 3 courses high, a two-course 4x2 arm on top of it at z = 3..4
    g = grid_of(np.concatenate([box(0, 0, 0, 2, 2, 3), box(0, 0, 3, 4, 2, 2)]))
    assert check("overhang", g, 1) == []  # the top course stands on the lower one
    (v,) = check("overhang", g, 2)
    assert {tuple(c) for c in v.cells.tolist()} == {(2, 0, 4), (3, 0, 4), (2, 1, 4), (3, 1, 4)}
    assert v.layer == 4  # the lower course is not roof-exposed: never flagged
    (v3,) = check("overhang", g, 3)
    assert np.array_equal(v3.cells, v.cells)  # over the column, z = 3, 2, 1 are all occupied


@pytest.mark.parametrize("name", list(SHAPES))
def test_mutations_only_add_except_isolated_cell_removal(name: str) -> None:
    g = SHAPES[name].grid()
    result = repair_progressive(g)
    dropped = np.zeros_like(g)
    for m in result.mutations:
        assert m.rule in RULES and m.reason
        if m.rule != "isolated_cell":
            assert len(m.removed) == 0
        dropped[m.removed[:, 0], m.removed[:, 1], m.removed[:, 2]] = True
    assert not (g & ~dropped & ~result.grid).any()
    assert result.grid.shape == g.shape


def test_isolated_cell_removal_takes_every_island_in_one_pass() -> None:
    g = grid_of(np.concatenate([box(0, 0, 0, 4, 4, 1), cells_of((1, 1, 1), (3, 3, 2), (6, 6, 0))]))
    (v,) = [v for v in collect_violations(g) if v.rule == "isolated_cell" and v.layer == 0]
    new, m = mutate(g, v)
    assert m is not None and len(m.added) == 0
    assert sorted(map(tuple, m.removed.tolist())) == [(1, 1, 1), (3, 3, 2), (6, 6, 0)]
    assert check("isolated_cell", new) == [] and new.sum() == 16


@pytest.mark.parametrize("rule", RULES)
def test_mutate_returns_a_new_grid(rule: str) -> None:
    g = TINY[rule]
    before = g.copy()
    v = check(rule, g)[0]
    new, m = mutate(g, v, 1)
    assert np.array_equal(g, before) and new is not g
    assert m is not None and m.rule == rule and not np.array_equal(new, g)


def test_targets_needing_no_growth_come_back_unchanged() -> None:
    for g in [*buildable(), SHAPES["gen-pocket"].grid()]:
        for result in (repair_until_ok(g), repair_progressive(g)):
            assert np.array_equal(result.grid, g) and result.grid is not g
            assert result.mutations == () and result.stop == "ok" and result.remaining == ()
            assert len(result.added) == 0 and len(result.removed) == 0


def test_pocket_is_the_void_the_validators_miss() -> None:
    g = SHAPES["gen-pocket"].grid()
    assert not g[2:4, 2:4, 1].any() and g[:6, :6, 0].all() and g[:6, :6, 2:6].all()
    assert all(collect_violations(g, d) == [] for d in REPAIR_DEPTHS)


@pytest.mark.parametrize("name", ORDINARY)
def test_ordinary_shapes_repair_to_ok_quickly(name: str) -> None:
    g = SHAPES[name].grid()
    t0 = time.perf_counter()
    result = repair_progressive(g)
    elapsed = time.perf_counter() - t0
    assert result.stop == "ok" and result.remaining == ()
    assert result.mutations and len(result.added) > 0
    assert collect_violations(result.grid, max(REPAIR_DEPTHS)) == []
    assert elapsed < 1.0
    again = repair_progressive(g)
    assert np.array_equal(again.grid, result.grid)
    assert [m.reason for m in again.mutations] == [m.reason for m in result.mutations]


def test_tower_grows_to_six_by_eight() -> None:
    result = repair_progressive(SHAPES["gen-tower"].grid())
    assert result.stop == "ok" and int(result.grid.sum()) == 480
    assert result.grid[:6, :8, :10].all()
    assert all(m.rule == "odd_solid_layer" for m in result.mutations)


def test_odd_deck_comes_out_even_in_both_spans() -> None:
    result = repair_until_ok(SHAPES["gen-odd-deck-5x7"].grid())
    xs, ys, zs = np.nonzero(result.grid)
    assert (np.ptp(xs) + 1) % 2 == 0 and (np.ptp(ys) + 1) % 2 == 0
    assert result.grid[:6, :8, 0].all() and int(result.grid.sum()) == 48 and set(zs) == {0}
    (m,) = result.mutations
    assert m.reason == "layer 0: 5x7 solid layer padded +x, +y to 6x8"


def test_odd_bounding_box_copies_the_edge_row() -> None:
    g = SHAPES["gen-odd-u"].grid()
    result = repair_until_ok(g)
    assert result.stop == "ok"
    assert np.array_equal(result.grid[5, :, :], g[4, :, :])
    assert not result.grid[2, 2:4, :].any()  # the notch stays open: nothing filled in


def test_floating_portal_leg_reaches_the_ground() -> None:
    g = SHAPES["gen-portal-short-leg"].grid()
    result = repair_progressive(g)
    assert result.mutations[0].rule == "floating_base"
    assert result.grid[8:10, 0:4, 0:6].all()
    assert check("floating_base", result.grid) == []


@pytest.mark.parametrize("k", [1, 2, 3])
def test_one_course_cantilever_gets_support_under_its_deck(k: int) -> None:
    g = SHAPES[f"gen-cantilever-{k}"].grid()
    deck = np.argwhere(g[:, :, 4])
    first = repair_until_ok(g, depth=1)
    assert first.grid[deck[:, 0], deck[:, 1], 3].all()
    result = repair_progressive(g)
    assert result.stop == "ok"
    for x, y in deck:
        assert result.grid[x, y, :4].all()  # supported all the way down to the ground


def test_ribbon_widens_inward_at_the_grid_edge() -> None:
    g = np.zeros((4, 4, 1), dtype=np.bool_)
    g[3, :, 0] = True  # a one-wide run along y on the last x column
    g[2, 0, 0] = True  # not a rectangle, so the ribbon rule is the one that fires
    (v,) = check("thin_ribbon", g)
    new, m = mutate(g, v)
    assert m is not None and new[2:4, :, 0].all() and len(m.removed) == 0


def test_no_room_to_grow_reports_stuck() -> None:
    g = np.ones((5, 5, 1), dtype=np.bool_)
    (v,) = collect_violations(g)
    assert v.rule == "odd_solid_layer"
    new, m = mutate(g, v)
    assert m is None and np.array_equal(new, g)
    for result in (repair_until_ok(g), repair_progressive(g)):
        assert result.stop == "stuck" and result.mutations == ()
        assert [r.rule for r in result.remaining] == ["odd_solid_layer"]
        assert np.array_equal(result.grid, g)


def test_budget_stops_the_loop() -> None:
    g = SHAPES["gen-tower"].grid()
    result = repair_until_ok(g, max_steps=3)
    assert result.stop == "budget" and len(result.mutations) == 3 and result.remaining
    assert repair_until_ok(g, max_steps=0).stop == "budget"
    assert repair_until_ok(SHAPES["gen-odd-deck-5x7"].grid(), max_steps=1).stop == "ok"


def test_large_grid_repairs_in_bounded_time() -> None:
    big = np.zeros((48, 48, 32), dtype=np.bool_)
    for i, name in enumerate(ORDINARY[:9]):
        c = SHAPES[name].cells + np.array([16 * (i % 3), 16 * (i // 3), 0])
        big[c[:, 0], c[:, 1], c[:, 2]] = True
    result = repair_progressive(big)
    assert result.stop == "ok" and result.steps <= len(REPAIR_DEPTHS) * (MAX_REPAIR_STEPS + 1)
    assert not (big & ~result.grid).any()


def test_shapes_fit_the_workspace_with_room_to_grow() -> None:
    assert len(SHAPES) >= 13 and "gen-control" in SHAPES
    for name, shape in SHAPES.items():
        assert shape.name == name and shape.description
        c = shape.cells
        assert c.dtype == np.int64 and c.shape[1] == 3 and (c >= 0).all()
        assert len(np.unique(c, axis=0)) == len(c)
        assert (c[:, 0] < WORKSPACE[0] - GROWTH_MARGIN).all()
        assert (c[:, 1] < WORKSPACE[1] - GROWTH_MARGIN).all() and (c[:, 2] < WORKSPACE[2]).all()
    assert len(SHAPES["gen-tower"].cells) == 350
    assert 220 <= len(SHAPES["gen-bridge"].cells) <= 260


def test_bad_arguments_are_refused() -> None:
    g = TINY["overhang"]
    v = Violation("overhang", np.zeros((0, 3), dtype=np.int64), 2)
    assert mutate(g, v)[1] is None
    with pytest.raises(ValueError):
        collect_violations(g, 0)
    with pytest.raises(ValueError):
        collect_violations(g[:, :, 0])
    with pytest.raises(ValueError):
        repair_until_ok(g, max_steps=-1)
    with pytest.raises(ValueError):
        repair_progressive(g, depths=())
    with pytest.raises(ValueError):
        mutate(g, Violation("nope", v.cells, None))
    assert MAX_PAD_ITERATIONS == 32
