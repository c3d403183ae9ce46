"""Evolver commands: ``supports`` (pattern a target, then add support material until it stands)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from deploy.cli_common import add_command, add_common, emit, run_job_with_bar, site_client
from deploy.cli_planner import add_plan_flags
from deploy.cli_stability import analyse_structure, save_verdict_picture
from deploy.cli_voxel import voxelise_request
from deploy.pictures import contact_sheet
from proto import codec
from proto.catalog import placement_cells
from proto.evolver import EVOLVE, SUPPORTS, EvolveReply, EvolveRequest, SupportsRequest
from proto.lattice import SNAP_FIT_FRESH_N
from proto.planner import PATTERN, PatternRequest
from proto.voxeliser import VOXELISE

ORIGINAL_RGB = np.array([70.0, 130.0, 200.0])
"""The original target (blue, as Figure 3.17's voxelisation)."""
OFFERED_RGB = np.array([240.0, 150.0, 40.0])
"""Growth offered to the planner (orange, Figures 3.16-3.17)."""
USED_RGB = np.array([40.0, 160.0, 150.0])
"""Growth the build actually uses (teal)."""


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


def evolve_summary(reply: EvolveReply) -> dict[str, Any]:
    """The ``--json`` result of ``latticetwin evolve``."""
    return {
        "coverage": reply.coverage,
        "buildable": reply.buildable,
        "unstable_voxels": reply.unstable_voxels,
        "outcome": reply.outcome,
        "voxels_raw": reply.voxels_raw,
        "voxels_grown": reply.voxels_grown,
        "voxels_used": reply.voxels_used,
        "scaffold_used": reply.scaffold_used,
        "blocks": reply.blocks,
        "violations": reply.violations,
        "growth": [
            {"rule": g.rule, "patch": g.patch_id, "added": len(g.added), "reason": g.reason}
            for g in reply.growth
        ],
        "patches": [p.model_dump() for p in reply.patches],
        "probes": [p.model_dump() for p in reply.probes],
        "strategy": reply.plan.strategy,
        "detect_grow_s": reply.detect_grow_s,
        "probe_s": reply.probe_s,
        "plan_s": reply.plan_s,
        "total_s": reply.total_s,
    }


def save_evolve_picture(reply: EvolveReply, path: Path) -> Path:
    """Original, offered growth and built structure side by side (Figures 3.16-3.17)."""
    original = np.asarray(reply.structure.grid.cells, dtype=np.int64).reshape(-1, 3)
    scaffold = np.asarray(reply.scaffold, dtype=np.int64).reshape(-1, 3)
    built = [
        placement_cells(b.block, b.yaw_quarter_turns, b.anchor) for b in reply.structure.blocks
    ]
    built_cells = np.concatenate(built) if built else np.zeros((0, 3), dtype=np.int64)
    offered = np.concatenate([original, scaffold])
    colours = np.concatenate(
        [np.tile(ORIGINAL_RGB, (len(original), 1)), np.tile(OFFERED_RGB, (len(scaffold), 1))]
    )
    in_original = {tuple(c) for c in original.tolist()}
    built_colours = np.array(
        [ORIGINAL_RGB if tuple(c) in in_original else USED_RGB for c in built_cells.tolist()]
    ).reshape(-1, 3)
    items: list[tuple[Any, str, Any]] = [
        (
            original,
            f"original: {reply.voxels_raw} voxels",
            np.tile(ORIGINAL_RGB, (len(original), 1)),
        ),
        (offered, f"offered: +{len(scaffold)} (orange)", colours),
        (
            built_cells,
            f"built: {100 * reply.coverage:.0f} % covered, +{reply.scaffold_used} used (teal)",
            built_colours,
        ),
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    contact_sheet(items, columns=3).save(path, format="PNG", optimize=True)
    return path


def cmd_evolve(args: argparse.Namespace) -> None:
    stem = Path(args.target).stem
    desc = f"evolve {stem} ({args.strategy})"
    with site_client(args) as client:
        voxels = client.call(VOXELISE, voxelise_request(args.target, None, None, None))
        request = EvolveRequest(
            target=voxels.grid,
            name=stem,
            strategy=args.strategy,
            seed=args.seed,
            max_env_steps=args.max_env_steps,
            t_snap_n=args.snap,
            warm_start=not args.no_warm_start,
        )
        reply = run_job_with_bar(client, EVOLVE, request, desc, args)
    result = evolve_summary(reply)
    rules = ", ".join(reply.violations) or "none"
    human = (
        f"{stem}: {reply.outcome}; voxels {reply.voxels_raw} raw -> {reply.voxels_grown} grown "
        f"-> {reply.voxels_used} used; coverage of the original {100 * reply.coverage:.1f} %, "
        f"{reply.blocks} blocks ({reply.plan.strategy}), {reply.unstable_voxels} unstable voxels\n"
        f"  violations: {rules}; {len(reply.growth)} growth steps, {len(reply.probes)} probes; "
        f"detect+grow {reply.detect_grow_s:.2f} s, probes {reply.probe_s:.1f} s, "
        f"plan {reply.plan_s:.1f} s, total {reply.total_s:.1f} s"
    )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        sequence = args.out / f"{stem}.evolved.plan.json"
        sequence.write_text(codec.encode(reply.structure, codec.JSON).decode())
        picture = save_evolve_picture(reply, args.out / f"{stem}.evolve.png")
        result["files"] = {"sequence": str(sequence), "picture": str(picture)}
        human += f"\n  wrote {sequence}\n  wrote {picture}"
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

    p = add_command(
        subs,
        "evolve",
        "detect, probe, grow and build: an unbuildable target grown into a buildable superset "
        "and built, coverage graded on the original (§3.4)",
        "latticetwin evolve gen-cantilever-3 --out out/",
        cmd_evolve,
    )
    add_common(p)
    p.add_argument(
        "target", help="a mesh file, a benchmark structure or a gen-* shape (structures list)"
    )
    add_plan_flags(p, default_strategy="rl")
    p.add_argument("--out", type=Path, default=None, help="write the sequence and the pictures")
