"""Evolver commands: ``supports`` (pattern a target, then add support material until it stands)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from deploy.cli_common import add_command, add_common, emit, site_client
from deploy.cli_stability import analyse_structure, save_verdict_picture
from deploy.cli_voxel import voxelise_request
from proto.evolver import SUPPORTS, SupportsRequest
from proto.lattice import SNAP_FIT_FRESH_N
from proto.planner import PATTERN, PatternRequest
from proto.voxeliser import VOXELISE


def cmd_supports(args: argparse.Namespace) -> None:
    stem = Path(args.target).stem
    with site_client(args) as client:
        voxels = client.call(VOXELISE, voxelise_request(args.target, None, None, None))
        pattern = client.call(
            PATTERN, PatternRequest(target=voxels.grid, name=stem, strategy=args.pattern)
        )
        before = analyse_structure(client, pattern.structure, args.snap)
        reply = client.call(
            SUPPORTS,
            SupportsRequest(structure=pattern.structure, mode=args.mode, t_snap_n=args.snap),
        )
        supported = pattern.structure.model_copy(
            update={"blocks": [*pattern.structure.blocks, *reply.supports]}
        )
        after = analyse_structure(client, supported, args.snap)
    result: dict[str, Any] = {
        "mode": args.mode,
        "pattern": args.pattern,
        "structure_voxels": reply.structure_voxels,
        "support_voxels": reply.support_voxels,
        "support_fraction": reply.fraction,
        "support_blocks": len(reply.supports),
        "iterations": reply.iterations,
        "stable": reply.stable,
        "reason": reply.reason,
        "seconds": reply.seconds,
        "failing_before": len(before.failing),
        "failing_after": len(after.failing),
    }
    human = (
        f"{stem}: {reply.support_voxels} support voxels ({reply.fraction:.1%} of "
        f"{reply.structure_voxels}) by {args.mode} in {reply.iterations} iterations; "
        f"failing blocks {len(before.failing)} -> {len(after.failing)} ({reply.reason})"
    )
    if args.out is not None:
        capacity = f"T_snap {args.snap:g} N"
        pictures = [
            save_verdict_picture(before, args.out / f"{stem}.before.png", f"{stem}", capacity),
            save_verdict_picture(
                after, args.out / f"{stem}.{args.mode}.png", f"{stem} + {args.mode}", capacity
            ),
        ]
        result["files"] = {"before": str(pictures[0]), "after": str(pictures[1])}
        human += "".join(f"\n  wrote {p}" for p in pictures)
    emit(args, result, human)


def add_commands(subs: Any) -> None:
    p = add_command(
        subs,
        "supports",
        "add support material under a patterned target until it stands (§3.2.1)",
        "latticetwin supports covered-shelter --mode tree --out out/",
        cmd_supports,
    )
    add_common(p)
    p.add_argument("target", help="a mesh file or a benchmark structure name")
    p.add_argument("--mode", choices=["columns", "tree"], default="tree")
    p.add_argument(
        "--pattern",
        choices=["greedy", "ilp"],
        default="greedy",
        help="how the target is covered with blocks first (default: greedy)",
    )
    p.add_argument("--snap", type=float, default=SNAP_FIT_FRESH_N, help="T_snap, N")
    p.add_argument("--out", type=Path, default=None, help="write before/after verdict pictures")
