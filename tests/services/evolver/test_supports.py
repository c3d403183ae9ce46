"""Support strategies of §3.2.1 on real HiGHS solves: the stability service's ``analyse`` is
injected as the oracle through the adapter below (what the service will do over the bus)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Final

import numpy as np
import pytest
from numpy.typing import NDArray

from proto.catalog import block
from services.evolver.supports import (
    SUPPORT_PREFIX,
    BlockCells,
    Oracle,
    SupportResult,
    simple_columns,
    tree_supports,
)
from services.stability.equilibrium import analyse
from services.stability.examples import cantilever, place, running_bond, staircase
from services.stability.types import Block, StabilitySettings

Strategy = Callable[[Sequence[BlockCells], Oracle, int], SupportResult]
STRATEGIES: Final[dict[str, Strategy]] = {"columns": simple_columns, "tree": tree_supports}

TWIN_OVERHANG_CELLS: Final[int] = 24
"""Overhang of each beam of ``twin_cantilevers``: past the k = 22 at which one fails at 40 N."""


def real_oracle(settings: StabilitySettings = StabilitySettings()) -> Oracle:  # noqa: B008
    """The stability service's ``analyse`` as an ``Oracle``: (id, cells) pairs to ``Block``s,
    the report's failing blocks back to ids."""

    def oracle(blocks: Sequence[BlockCells]) -> tuple[str, ...]:
        report = analyse(
            [Block(bid, np.asarray(cells)) for bid, cells in blocks], settings=settings
        )
        return tuple(v.block_id for v in report.failing)

    return oracle


def pairs(blocks: Sequence[Block]) -> list[BlockCells]:
    return [(b.block_id, b.cells) for b in blocks]


def twin_cantilevers(gap: int = 2, columns: int = 3) -> list[Block]:
    """Two cantilevers side by side along y, ``gap`` cells apart, each a stack of ``columns``
    2x2x2 blocks carrying a beam that overhangs by TWIN_OVERHANG_CELLS along +x: two flagged
    blocks high above the ground, where a shared trunk beats two columns."""
    out: list[Block] = []
    for y in (0, 2 + gap):
        out += [place("2x2x2", (0, y, 2 * i), f"col{y}.{i}") for i in range(columns)]
        out.append(place(f"{TWIN_OVERHANG_CELLS + 2}x2", (0, y, 2 * columns), f"beam{y}"))
    return out


def shelter() -> list[Block]:
    """A roof of 2x4 blocks in running bond, 12 x 12 cells, on four corner posts of three 2x2x2
    blocks each: the roof's middle hangs six layers above the ground (a small covered shelter,
    Figure 3.9 (b))."""
    posts = [(0, 0), (10, 0), (0, 10), (10, 10)]
    out = [place("2x2x2", (x, y, 2 * i), f"post{x}.{y}.{i}") for x, y in posts for i in range(3)]
    lift = np.array([0, 0, 6], dtype=np.int64)
    out += [Block(f"roof.{b.block_id}", b.cells + lift) for b in running_bond(12, 12, 1)]
    return out


STRUCTURES: Final[dict[str, tuple[list[Block], StabilitySettings]]] = {
    "cantilever 24": (cantilever(24), StabilitySettings()),
    "twin cantilevers": (twin_cantilevers(), StabilitySettings()),
    "staircase 20 N": (staircase(), StabilitySettings(t_snap_n=20.0)),
    "shelter": (shelter(), StabilitySettings()),
}


def _cells(blocks: Sequence[BlockCells]) -> list[tuple[int, int, int]]:
    return [(int(c[0]), int(c[1]), int(c[2])) for _, cells in blocks for c in cells]


def check_supports(structure: Sequence[BlockCells], result: SupportResult) -> None:
    """Supports are catalog 2x2 blocks with their own ids, overlap nothing, and each stands on
    the ground or on an occupied cell."""
    structure_ids = {bid for bid, _ in structure}
    support_ids = [bid for bid, _ in result.supports]
    assert len(set(support_ids)) == len(support_ids)
    assert all(bid.startswith(SUPPORT_PREFIX) for bid in support_ids)
    assert not structure_ids & set(support_ids)
    cells = _cells(structure) + _cells(result.supports)
    assert len(cells) == len(set(cells)), "a support overlaps the structure or another support"
    occupied = set(cells)
    offsets = block("2x2").rotated(0)
    for _, sup in result.supports:
        assert np.array_equal(np.sort(sup - sup.min(axis=0), axis=0), np.sort(offsets, axis=0))
        assert any(c[2] == 0 or (int(c[0]), int(c[1]), int(c[2]) - 1) in occupied for c in sup)
    assert result.support_voxels == 4 * len(result.supports)
    assert result.structure_voxels == len(_cells(structure))
    assert result.fraction == pytest.approx(result.support_voxels / result.structure_voxels)


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("name", STRUCTURES)
def test_unstable_structures_become_stable(name: str, strategy: str) -> None:
    blocks, settings = STRUCTURES[name]
    oracle = real_oracle(settings)
    structure = pairs(blocks)
    assert oracle(structure), f"{name} should fail bare"
    result = STRATEGIES[strategy](structure, oracle, 20)
    assert result.stable and result.reason == "stable" and result.failing == ()
    assert 1 <= result.iterations <= 20
    assert result.supports
    check_supports(structure, result)
    assert oracle(structure + list(result.supports)) == ()


@pytest.mark.parametrize("name", ["cantilever 24", "twin cantilevers", "shelter"])
def test_tree_uses_no_more_support_than_columns(name: str) -> None:
    blocks, settings = STRUCTURES[name]
    oracle = real_oracle(settings)
    columns = simple_columns(pairs(blocks), oracle)
    tree = tree_supports(pairs(blocks), oracle)
    assert columns.stable and tree.stable
    assert tree.support_voxels <= columns.support_voxels


def test_tree_merges_twin_branches_into_one_trunk() -> None:
    """Two columns of six layers cost 48 voxels; the tree's second branch lands on the first
    trunk after a few layers."""
    blocks, settings = STRUCTURES["twin cantilevers"]
    oracle = real_oracle(settings)
    columns = simple_columns(pairs(blocks), oracle)
    tree = tree_supports(pairs(blocks), oracle)
    assert columns.support_voxels == 2 * 4 * 6
    assert tree.support_voxels < columns.support_voxels
    grounded = [sup for _, sup in tree.supports if sup[:, 2].min() == 0]
    assert len(grounded) == 1, "one shared trunk reaches the ground"


def test_cantilever_column_goes_under_the_free_end() -> None:
    result = simple_columns(pairs(cantilever(24)), real_oracle())
    assert result.support_voxels == 8
    assert all(sup[:, 0].min() == 24 for _, sup in result.supports)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_stable_structure_needs_no_support(strategy: str) -> None:
    calls: list[int] = []
    oracle = real_oracle()

    def counting(blocks: Sequence[BlockCells]) -> tuple[str, ...]:
        calls.append(len(blocks))
        return oracle(blocks)

    result = STRATEGIES[strategy](pairs(cantilever(3)), counting, 20)
    assert result.stable and result.reason == "stable"
    assert result.supports == () and result.iterations == 0 and result.fraction == 0.0
    assert calls == [2]


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_an_oracle_that_always_fails_exhausts_the_budget(strategy: str) -> None:
    calls: list[int] = []

    def never(blocks: Sequence[BlockCells]) -> tuple[str, ...]:
        calls.append(len(blocks))
        return ("beam",)

    structure = pairs(cantilever(24))
    result = STRATEGIES[strategy](structure, never, 3)
    assert not result.stable and result.failing == ("beam",)
    assert result.reason == "budget exhausted"
    assert result.iterations == 3 and len(calls) == 4
    check_supports(structure, result)


@pytest.mark.parametrize(
    ("strategy", "reason"), [("columns", "nothing to add"), ("tree", "no path")]
)
def test_a_block_with_nothing_free_under_it_is_reported(strategy: str, reason: str) -> None:
    """The column stands on the ground: no support fits under it, so the run stops at once."""

    def column_fails(blocks: Sequence[BlockCells]) -> tuple[str, ...]:
        return ("column",)

    result = STRATEGIES[strategy](pairs(cantilever(24)), column_fails, 20)
    assert not result.stable and result.reason == reason
    assert result.iterations == 0 and result.supports == ()


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_structure_ids_may_not_look_like_supports(strategy: str) -> None:
    cells: NDArray[np.int64] = np.zeros((1, 3), dtype=np.int64)
    with pytest.raises(ValueError, match="support prefix"):
        STRATEGIES[strategy]([(f"{SUPPORT_PREFIX}7", cells)], real_oracle(), 20)
