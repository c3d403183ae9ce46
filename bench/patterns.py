"""Pattern bench (§3.2.2, §6.1): greedy layer cover against the staggered MIP, with verdicts.

For each benchmark structure and strategy: blocks placed, untileable cells, aligned vertical
joints (``services.planner.patterns``), the pattern's wall time (seconds) and MIP gap, and the
stability verdict of the finished structure (``services.stability.equilibrium.analyse`` at
T_snap = 40 N): unstable voxels (the cells of failing blocks) and pass rate
(1 - unstable / placed voxels). Rows print as they finish.

Run: ``.venv/bin/python bench/patterns.py [--time-limit S] [--structures a,b,...]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from typing import Final

import numpy as np
from numpy.typing import NDArray

from proto.lattice import SNAP_FIT_FRESH_N
from services.evolver.supports import simple_columns, tree_supports
from services.planner.patterns import PatternResult, blocks_of, greedy_layers, staggered_ilp
from services.stability.equilibrium import analyse
from services.stability.types import Block, StabilitySettings
from services.voxeliser.structures import structure_mesh
from services.voxeliser.voxelise import voxelise

STRUCTURES: Final[tuple[str, ...]] = (
    "simple-bench",
    "voxel-cart",
    "covered-shelter",
    "archway",
    "enclosed-bench",
    "single-layer",
)
"""The benchmark structures of Figure 3.8 and the single layer."""

ILP_TIME_LIMIT_S: Final[float] = 20.0
"""Default time limit of one MIP, seconds."""

T_SNAP_N: Final[float] = SNAP_FIT_FRESH_N
"""Snap-fit capacity of the verdict: 40 N, fresh parts (Table A.1)."""

HEADER: Final[str] = (
    f"{'structure':<16} {'voxels':>6} {'strategy':<7} {'blocks':>6} {'untile':>6} "
    f"{'aligned':>7} {'time_s':>7} {'gap':>7} {'status':<19} {'unstable':>8} {'pass':>6}"
)


def stability_blocks(result: PatternResult) -> list[Block]:
    """The placements as stability ``Block``s, block_id ``f"{i}:{name}"``."""
    return [Block(f"{i}:{name}", cells) for i, (name, cells) in enumerate(blocks_of(result))]


def row(name: str, n_voxels: int, result: PatternResult) -> str:
    """One table row: pattern figures, then the verdict's unstable voxels and pass rate."""
    blocks = stability_blocks(result)
    report = analyse(blocks, settings=StabilitySettings(t_snap_n=T_SNAP_N))
    size = {b.block_id: int(b.cells.shape[0]) for b in blocks}
    unstable = sum(size[v.block_id] for v in report.failing)
    placed = sum(size.values())
    pass_rate = 1.0 - unstable / placed if placed else 1.0
    gap = "-" if result.mip_gap is None else f"{result.mip_gap:.3f}"
    return (
        f"{name:<16} {n_voxels:>6} {result.strategy:<7} {len(result.placements):>6} "
        f"{result.untileable.shape[0]:>6} {result.aligned_joints:>7} {result.solve_s:>7.2f} "
        f"{gap:>7} {result.status:<19} {unstable:>8} {pass_rate:>6.3f}"
    )


def oracle(blocks: Sequence[tuple[str, NDArray[np.int64]]]) -> tuple[str, ...]:
    """The supports' oracle: the real stability LP, in process (the service asks over the bus)."""
    report = analyse(
        [Block(block_id, cells) for block_id, cells in blocks],
        settings=StabilitySettings(t_snap_n=T_SNAP_N),
    )
    return tuple(v.block_id for v in report.failing)


SUPPORT_HEADER: Final[str] = (
    f"{'structure':<16} {'voxels':>6} {'supports':<8} {'support':>8} {'% of struct':>11} "
    f"{'iters':>5} {'time_s':>7} {'stable':>6}  reason"
)


def support_rows(name: str, layout: PatternResult) -> list[str]:
    """Both support strategies on the greedy layout (the one that needs them)."""
    blocks = [(b.block_id, b.cells) for b in stability_blocks(layout)]
    rows = []
    for mode, strategy in (("columns", simple_columns), ("tree", tree_supports)):
        result = strategy(blocks, oracle)
        rows.append(
            f"{name:<16} {result.structure_voxels:>6} {mode:<8} {result.support_voxels:>8} "
            f"{result.fraction:>11.1%} {result.iterations:>5} {result.seconds:>7.2f} "
            f"{'yes' if result.stable else 'no':>6}  {result.reason}"
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0] if __doc__ else None)
    parser.add_argument("--time-limit", type=float, default=ILP_TIME_LIMIT_S)
    parser.add_argument("--structures", default=",".join(STRUCTURES))
    args = parser.parse_args()
    limit = float(args.time_limit)
    strategies: tuple[tuple[str, Callable[[NDArray[np.int64]], PatternResult]], ...] = (
        ("greedy", greedy_layers),
        ("ilp", lambda cells: staggered_ilp(cells, time_limit_s=limit)),
    )
    t0 = time.perf_counter()
    print(f"T_snap {T_SNAP_N:.0f} N, ILP time limit {limit:.0f} s", flush=True)
    print(HEADER, flush=True)
    names = str(args.structures).split(",")
    for name in names:
        cells = voxelise(structure_mesh(name)).cells.astype(np.int64)
        for _, pattern in strategies:
            print(row(name, int(cells.shape[0]), pattern(cells)), flush=True)
    print()
    print("supports on the greedy layout (§3.2.1), same verdict:", flush=True)
    print(SUPPORT_HEADER, flush=True)
    for name in names:
        layout = greedy_layers(voxelise(structure_mesh(name)).cells.astype(np.int64))
        for line in support_rows(name, layout):
            print(line, flush=True)
    print(f"total {time.perf_counter() - t0:.1f} s", flush=True)


if __name__ == "__main__":
    main()
