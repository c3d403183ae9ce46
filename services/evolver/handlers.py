"""The evolver's procedures as plain functions; the stability oracle is passed in.

``service.py`` builds the oracle from a client on the service's own session, so every verdict
the supports loop acts on comes from the stability service over the bus.
"""

from __future__ import annotations

from proto.catalog import BlockNameError, placement_cells, placement_id
from proto.errors import ServiceError
from proto.evolver import SupportsReply, SupportsRequest
from proto.messages import BlockPlacement
from services.evolver.supports import (
    SUPPORT_BLOCK,
    BlockCells,
    Oracle,
    simple_columns,
    tree_supports,
)


class BadStructureError(ServiceError):
    code = "bad_structure"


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
