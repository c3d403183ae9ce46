"""Planner commands: ``pattern`` (voxelise, cover with blocks, and the stability verdict)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from deploy.cli_common import add_command, add_common, emit, site_client
from deploy.cli_stability import analyse_structure, save_verdict_picture, unstable_voxels
from deploy.cli_voxel import voxelise_request
from proto import codec
from proto.lattice import SNAP_FIT_FRESH_N
from proto.planner import PATTERN, PatternRequest
from proto.voxeliser import VOXELISE


def cmd_pattern(args: argparse.Namespace) -> None:
    stem = Path(args.target).stem
    with site_client(args) as client:
        voxels = client.call(VOXELISE, voxelise_request(args.target, None, None, None))
        pattern = client.call(
            PATTERN,
            PatternRequest(
                target=voxels.grid, name=stem, strategy=args.strategy, time_limit_s=args.time_limit
            ),
        )
        verdict = analyse_structure(client, pattern.structure, args.snap)
    unstable, placed = unstable_voxels(verdict)
    result: dict[str, Any] = {
        "n_cells": voxels.n_cells,
        "strategy": pattern.strategy,
        "status": pattern.status,
        "blocks": len(pattern.structure.blocks),
        "untileable": int(pattern.untileable.shape[0]),
        "aligned_joints": pattern.aligned_joints,
        "mip_gap": pattern.mip_gap,
        "pattern_s": pattern.solve_s,
        "t_snap_n": args.snap,
        "stable": verdict.stable,
        "unstable_voxels": unstable,
        "pass_rate": 1.0 - unstable / placed if placed else 1.0,
        "failing": [
            {"block_id": v.block_id, "status": v.status}
            for v in verdict.blocks
            if v.status != "stable"
        ],
    }
    human = (
        f"{stem}: {result['blocks']} blocks ({args.strategy}, {pattern.status}), "
        f"{result['untileable']} untileable cells, {pattern.aligned_joints} aligned joints; "
        f"{unstable} of {placed} voxels unstable at T_snap {args.snap:g} N"
    )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        layout = args.out / f"{stem}.{args.strategy}.structure.json"
        layout.write_text(codec.encode(pattern.structure, codec.JSON).decode())
        picture = save_verdict_picture(
            verdict,
            args.out / f"{stem}.{args.strategy}.png",
            f"{stem} ({args.strategy})",
            f"T_snap {args.snap:g} N",
        )
        result["files"] = {"structure": str(layout), "picture": str(picture)}
        human += f"\n  wrote {layout}\n  wrote {picture}"
    emit(args, result, human)


def add_commands(subs: Any) -> None:
    p = add_command(
        subs,
        "pattern",
        "cover a target with catalog blocks and give the stability verdict (§3.2.2)",
        "latticetwin pattern simple-bench --strategy ilp --out out/",
        cmd_pattern,
    )
    add_common(p)
    p.add_argument("target", help="a mesh file or a benchmark structure name")
    p.add_argument("--strategy", choices=["greedy", "ilp"], default="ilp")
    p.add_argument("--time-limit", type=float, default=20.0, help="the MIP's time limit, s")
    p.add_argument("--snap", type=float, default=SNAP_FIT_FRESH_N, help="T_snap for the verdict, N")
    p.add_argument("--out", type=Path, default=None, help="write the layout JSON and a picture")
