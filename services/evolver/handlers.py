"""The evolver's procedures as plain functions; the stability oracle is passed in.

``service.py`` builds the oracle from a client on the service's own session, so every verdict
the supports loop acts on comes from the stability service over the bus.
"""

from __future__ import annotations

import time
from typing import Final

import numpy as np

from proto.catalog import BlockNameError, placement_cells, placement_id
from proto.errors import ServiceError, target_cells
from proto.evolver import (
    EvolveReply,
    EvolveRequest,
    GrowthStep,
    PatchGrowth,
    ProbeSummary,
    SupportsReply,
    SupportsRequest,
)
from proto.messages import BlockPlacement, Structure, VoxelGrid
from services.evolver.evolve import EvolveOutcome, PatchesFn, PlanFn, ProgressFn, evolve_target
from services.evolver.supports import (
    SUPPORT_BLOCK,
    BlockCells,
    Oracle,
    simple_columns,
    tree_supports,
)


class BadStructureError(ServiceError):
    code = "bad_structure"


MAX_EVOLVE_VOXELS: Final[int] = 100_000
"""Largest target ``evolve`` takes, voxels: the planner's own limit."""


def structure_blocks(request: SupportsRequest) -> list[BlockCells]:
    """The structure's placements as (block id, cells)."""
    if not request.structure.blocks:
        raise BadStructureError(
            "the structure has no block placements: pattern it first", field="structure.blocks"
        )
    blocks: list[BlockCells] = []
    for i, p in enumerate(request.structure.blocks):
        try:
            cells = placement_cells(p.block, p.yaw_quarter_turns, p.anchor)
        except BlockNameError as exc:
            raise BadStructureError(str(exc), field=f"structure.blocks.{i}.block") from exc
        blocks.append((placement_id(i, p.block), cells))
    return blocks


def handle_supports(request: SupportsRequest, oracle: Oracle) -> SupportsReply:
    """Simple columns or tree supports under the structure, until the verdict clears."""
    strategy = simple_columns if request.mode == "columns" else tree_supports
    try:
        result = strategy(structure_blocks(request), oracle, max_iterations=request.max_iterations)
    except ValueError as exc:
        raise BadStructureError(str(exc), field="structure") from exc
    # every support is a SUPPORT_BLOCK placed unturned: its anchor is its min corner
    supports = [
        BlockPlacement(
            block=SUPPORT_BLOCK,
            yaw_quarter_turns=0,
            anchor=(int(c[:, 0].min()), int(c[:, 1].min()), int(c[:, 2].min())),
        )
        for _id, c in result.supports
    ]
    return SupportsReply(
        supports=supports,
        support_voxels=result.support_voxels,
        structure_voxels=result.structure_voxels,
        fraction=result.fraction,
        iterations=result.iterations,
        stable=result.stable,
        failing=list(result.failing),
        reason=result.reason,
        seconds=result.seconds,
    )


def grid_of(template: VoxelGrid, cells: np.ndarray) -> VoxelGrid:
    """``cells`` on ``template``'s lattice (same origin and pitch), its shape grown to fit."""
    if not len(cells):
        return template.model_copy(update={"cells": np.zeros((0, 3), dtype=np.int32)})
    nx, ny, nz = (int(v) for v in np.maximum(np.asarray(template.shape), cells.max(axis=0) + 1))
    order = np.lexsort((cells[:, 2], cells[:, 1], cells[:, 0]))
    return VoxelGrid(
        origin_m=template.origin_m,
        pitch_m=template.pitch_m,
        shape=(nx, ny, nz),
        cells=cells[order].astype(np.int32),
    )


def handle_evolve(
    request: EvolveRequest, plan: PlanFn, patches: PatchesFn, progress: ProgressFn
) -> EvolveReply:
    """Detect, probe, grow and build the request's target (``services.evolver.evolve``)."""
    t0 = time.perf_counter()
    out = evolve_target(
        target_cells(request.target.cells, MAX_EVOLVE_VOXELS, "evolve"),
        plan,
        patches,
        grow_rounds=request.grow_rounds,
        reuse_probe=request.strategy == "search",
        progress=progress,
    )
    return evolve_reply(request, out, time.perf_counter() - t0)


def evolve_reply(request: EvolveRequest, out: EvolveOutcome, total_s: float) -> EvolveReply:
    """The bus reply of one finished evolution."""
    grown = len(out.required) + len(out.scaffold)
    return EvolveReply(
        structure=Structure(
            name=request.name, grid=request.target, blocks=list(out.plan.structure.blocks)
        ),
        coverage=out.coverage,
        buildable=out.plan.buildable and out.coverage >= 1.0,
        unstable_voxels=out.plan.unstable_voxels,
        voxels_raw=len(out.original),
        voxels_grown=grown,
        voxels_used=out.used,
        scaffold_used=out.used - out.covered,
        blocks=out.plan.blocks,
        scaffold=out.scaffold.astype(np.int32),
        violations=list(out.violations),
        growth=[
            GrowthStep(
                rule=g.rule,
                patch_id=g.patch_id,
                added=g.added.astype(np.int32),
                removed=g.removed.astype(np.int32),
                reason=g.reason,
            )
            for g in out.growth
        ],
        patches=[
            PatchGrowth(patch_id=pid, offset=offset, voxels=voxels, added_voxels=added)
            for pid, offset, voxels, added in out.patch_growth
        ],
        probes=[
            ProbeSummary(
                round=p.round,
                buildable=p.builds,
                coverage=p.reply.coverage,
                cause=p.reply.cause,
                offered_voxels=p.offered_voxels,
                seconds=p.seconds,
            )
            for p in out.probes
        ],
        outcome=out.outcome,
        detect_grow_s=out.detect_grow_s,
        probe_s=out.probe_s,
        plan_s=out.plan_s,
        total_s=total_s,
        plan=out.plan,
    )
