"""load_map: limit loads per walkable top cell, and the convexity rule for stances."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from proto.lattice import SNAP_FIT_WORN_N
from services.stability.equilibrium import analyse
from services.stability.examples import cantilever, running_bond, staircase
from services.stability.loadmap import LOAD_MAP_CAP_N, load_map, stance_is_safe, top_cells
from services.stability.types import Block, PointLoad, RobotStance, StabilitySettings

STATES = {
    "cantilever": (cantilever(6), StabilitySettings()),
    "staircase": (staircase(), StabilitySettings()),
    "worn wall": (running_bond(12, 2, 3), StabilitySettings(t_snap_n=SNAP_FIT_WORN_N)),
}


def _cell(c: np.ndarray) -> tuple[int, int, int]:
    return (int(c[0]), int(c[1]), int(c[2]))


@pytest.mark.parametrize("name", sorted(STATES))
def test_each_limit_load_is_where_analyse_turns_unstable(name: str) -> None:
    blocks, settings = STATES[name]
    result = load_map(blocks, settings)
    assert result.extra["state_stands"] == 1.0
    assert result.cells.tolist() == top_cells(blocks).tolist()
    assert np.all(result.max_load_n > 0.0)
    for cell, limit in zip(result.cells, result.max_load_n, strict=True):
        assert limit < LOAD_MAP_CAP_N  # crushing bounds every cell in the MILAbot model
        below = analyse(blocks, loads=[PointLoad(_cell(cell), 0.999 * limit)], settings=settings)
        above = analyse(blocks, loads=[PointLoad(_cell(cell), 1.01 * limit)], settings=settings)
        assert below.stable and not above.stable, (_cell(cell), limit)


def test_combinations_inside_the_rule_stand() -> None:
    """Convexity (note §7.7): sum F_k / P_k <= 1 is admissible, checked on pairs of cells."""
    blocks, settings = STATES["cantilever"]
    result = load_map(blocks, settings)
    for i, j in itertools.combinations(range(0, len(result.cells), 3), 2):
        for share in (0.25, 0.5, 0.75):
            loads = [
                PointLoad(_cell(result.cells[i]), share * result.max_load_n[i]),
                PointLoad(_cell(result.cells[j]), (1 - share) * result.max_load_n[j]),
            ]
            assert analyse(blocks, loads=loads, settings=settings).stable


def _stances(blocks: list[Block], limit: int = 80) -> list[RobotStance]:
    """Stances of two non-overlapping 2x1 feet (along x or y) on top cells, any layers."""
    top = {_cell(c) for c in top_cells(blocks)}
    feet = [
        ((x, y, z), (x + dx, y + dy, z))
        for x, y, z in sorted(top)
        for dx, dy in ((1, 0), (0, 1))
        if (x + dx, y + dy, z) in top
    ]
    out = []
    for a, b in itertools.combinations(feet, 2):
        if set(a) & set(b):
            continue
        out.append(RobotStance((np.array(a), np.array(b)), mass_kg=0.5))
    return out[:: max(1, len(out) // limit)]


@pytest.mark.parametrize("name", sorted(STATES))
def test_stance_lookup_is_sound(name: str) -> None:
    blocks, settings = STATES[name]
    result = load_map(blocks, settings)
    decided = 0
    for stance in _stances(blocks):
        verdict = stance_is_safe(result, stance)
        if verdict is None:
            continue
        decided += 1
        assert analyse(blocks, [stance], settings=settings).stable == verdict
    assert decided > 0


def test_a_foot_off_the_map_is_inconclusive() -> None:
    blocks, settings = STATES["staircase"]
    result = load_map(blocks, settings)
    off = RobotStance((np.array([[0, 0, 0], [1, 0, 0]]), np.array([[5, 5, 5], [6, 5, 5]])))
    assert stance_is_safe(result, off) is None


def test_an_unstable_state_admits_nothing() -> None:
    result = load_map(cantilever(12), StabilitySettings(t_snap_n=SNAP_FIT_WORN_N))
    assert result.extra["state_stands"] == 0.0
    assert np.all(result.max_load_n == 0.0)


@pytest.mark.parametrize("name", sorted(STATES))
def test_a_map_on_some_cells_is_the_whole_map_there(name: str) -> None:
    """Asked on a few cells (some under blocks, one off the structure), the map answers for the
    walkable top cells among them with the whole map's limits (the same LP per cell)."""
    blocks, settings = STATES[name]
    whole = load_map(blocks, settings)
    picked = whole.cells[::3]
    covered = np.array([[int(picked[0][0]), int(picked[0][1]), int(picked[0][2]) - 1]])
    asked = np.concatenate([picked, covered, [[99, 99, 99]]])
    part = load_map(blocks, settings, asked)
    assert part.cells.tolist() == picked.tolist()
    np.testing.assert_allclose(part.max_load_n, whole.max_load_n[::3], rtol=1e-6, atol=1e-6)
