"""The planner's procedures as plain functions; ``service.py`` wires them to the bus."""

from __future__ import annotations

import numpy as np

from proto.messages import Structure
from proto.planner import PatternReply, PatternRequest
from services.planner.patterns import greedy_layers, staggered_ilp


def handle_pattern(request: PatternRequest) -> PatternReply:
    """Greedy layer-by-layer or staggered MIP cover of the target's cells."""
    cells = np.asarray(request.target.cells, dtype=np.int64).reshape(-1, 3)
    if request.strategy == "greedy":
        result = greedy_layers(cells)
    else:
        result = staggered_ilp(cells, time_limit_s=request.time_limit_s)
    return PatternReply(
        structure=Structure(name=request.name, grid=request.target, blocks=list(result.placements)),
        untileable=result.untileable.astype(np.int32),
        strategy=request.strategy,
        status=result.status,
        solve_s=result.solve_s,
        mip_gap=result.mip_gap,
        aligned_joints=result.aligned_joints,
    )
