"""Incremental certification against cold solves on Table D.3 benchmark structures.

Until block patterns exist (the patterns issue), a benchmark structure enters the oracle with
every voxel its own one-cell block, placed layer by layer: a valid, if pessimistic, assembly
(one-cell blocks have no lateral ties, so overhangs fail), and the hardest case for the
incremental path because every step adds a block.
"""

from __future__ import annotations

import numpy as np
import pytest

from services.stability.certify import certify
from services.stability.equilibrium import analyse
from services.stability.types import Block, StabilitySettings
from services.voxeliser.structures import structure_mesh
from services.voxeliser.voxelise import voxelise


def cells_as_blocks(name: str) -> list[Block]:
    """The structure's voxels as one-cell blocks in build order (layer, then x, then y)."""
    cells = voxelise(structure_mesh(name)).cells.astype(np.int64)
    order = np.lexsort((cells[:, 1], cells[:, 0], cells[:, 2]))
    return [Block(f"v{i}", cells[i : i + 1]) for i in order]


@pytest.mark.parametrize("name", ["cantilever-half", "cantilever-deck", "simple-bench"])
def test_every_prefix_agrees_with_a_cold_solve(name: str) -> None:
    blocks = cells_as_blocks(name)
    settings = StabilitySettings()
    report = certify(blocks, settings=settings)
    assert len(report.steps) == len(blocks)
    for s, step in enumerate(report.steps):
        cold = analyse(blocks[: s + 1], settings=settings)
        assert step.stable == cold.stable, (name, s)
    first_cold = next((s for s, st in enumerate(report.steps) if not st.stable), None)
    assert report.first_failing_step == first_cold
    # one-cell blocks cannot carry an overhang: the cantilevers' decks must fail
    if name.startswith("cantilever"):
        assert not report.all_stand
