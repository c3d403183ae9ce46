"""Planner commands: ``pattern`` (voxelise, cover with blocks, and the stability verdict) and
``plan`` (a build order every prefix of which stands, §3.3)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from deploy.cli_common import add_command, add_common, emit, run_job_with_bar, site_client
from deploy.cli_stability import analyse_structure, save_verdict_picture, unstable_voxels
from deploy.cli_voxel import voxelise_request
from deploy.pictures import contact_sheet
from proto import codec
from proto.catalog import placement_cells
from proto.lattice import SNAP_FIT_FRESH_N
from proto.planner import PATTERN, PLAN, PatternRequest, PlanReply, PlanRequest
from proto.voxeliser import VOXELISE

PLAN_STAGES: tuple[float, ...] = (0.125, 0.25, 0.5, 0.75, 1.0)
"""Fractions of the build order drawn in a plan's picture (like Fig. 3.14a)."""

_NEW_BLOCK_RGB = np.array([230.0, 90.0, 40.0])
_BUILT_RGB = np.array([196.0, 164.0, 120.0])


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


def plan_summary(reply: PlanReply) -> dict[str, Any]:
    """The ``--json`` result of ``plan``: the verdict, the cost and every patch."""
    return {
        "name": reply.structure.name,
        "strategy": reply.strategy,
        "coverage": reply.coverage,
        "unstable_voxels": reply.unstable_voxels,
        "buildable": reply.buildable,
        "first_failing_step": reply.first_failing_step,
        "cause": reply.cause,
        "failing": reply.failing,
        "voxels_required": reply.voxels_required,
        "voxels_used": reply.voxels_used,
        "blocks": reply.blocks,
        "stagger_fraction": reply.stagger_fraction,
        "patches": len(reply.patches),
        "unique_patches": reply.unique_patches,
        "symmetry": reply.symmetry,
        "env_steps": reply.env_steps,
        "train_s": reply.train_s,
        "plan_s": reply.plan_s,
        "certify_s": reply.certify_s,
        "legal_median": reply.legal_median,
        "legal_p90": reply.legal_p90,
        "models": reply.models,
        "per_patch": [p.model_dump(exclude={"schema_version"}) for p in reply.patches],
    }


def save_plan_picture(reply: PlanReply, path: Path) -> Path:
    """The build at a few stages of its order, the newest block of each stage highlighted."""
    blocks = reply.structure.blocks
    cells = [placement_cells(b.block, b.yaw_quarter_turns, b.anchor) for b in blocks]
    items: list[tuple[Any, str, Any]] = []
    n = len(cells)
    for fraction in PLAN_STAGES:
        k = max(1, round(fraction * n)) if n else 0
        if k == 0:
            continue
        built = np.concatenate(cells[:k])
        colours = np.tile(_BUILT_RGB, (len(built), 1))
        colours[-len(cells[k - 1]) :] = _NEW_BLOCK_RGB
        items.append((built, f"step {k} of {n}", colours))
    path.parent.mkdir(parents=True, exist_ok=True)
    contact_sheet(items, columns=len(items) or 1).save(path, format="PNG", optimize=True)
    return path


def cmd_plan(args: argparse.Namespace) -> None:
    stem = Path(args.target).stem
    desc = f"plan {stem} ({args.strategy})"
    with site_client(args) as client:
        voxels = client.call(VOXELISE, voxelise_request(args.target, None, None, None))
        request = PlanRequest(
            target=voxels.grid,
            name=stem,
            strategy=args.strategy,
            seed=args.seed,
            max_env_steps=args.max_env_steps,
            t_snap_n=args.snap,
            robots=not args.no_robots,
            warm_start=not args.no_warm_start,
        )
        reply = run_job_with_bar(client, PLAN, request, desc, args)
    result = plan_summary(reply)
    verdict = (
        "buildable: every prefix stands"
        if reply.buildable
        else f"not buildable: step {reply.first_failing_step} fails ({reply.cause})"
    )
    human = (
        f"{stem}: {reply.blocks} blocks in order ({args.strategy}), coverage "
        f"{100 * reply.coverage:.1f} %, {reply.unstable_voxels} unstable voxels; {verdict}\n"
        f"  {len(reply.patches)} patches ({reply.unique_patches} unique), "
        f"{reply.env_steps} env steps, {reply.train_s:.1f} s training, "
        f"{reply.plan_s:.1f} s planning, {reply.certify_s:.1f} s certifying; "
        f"legal placements per step: median {reply.legal_median:g}, p90 {reply.legal_p90:g}"
    )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        sequence = args.out / f"{stem}.{args.strategy}.plan.json"
        sequence.write_text(codec.encode(reply.structure, codec.JSON).decode())
        picture = save_plan_picture(reply, args.out / f"{stem}.{args.strategy}.plan.png")
        result["files"] = {"sequence": str(sequence), "picture": str(picture)}
        human += f"\n  wrote {sequence}\n  wrote {picture}"
    emit(args, result, human)


def add_plan_flags(p: argparse.ArgumentParser, default_strategy: str) -> None:
    """The flags of a command that ends in a plan job: strategy, the learner's seed, cap and
    warm start, T_snap, and how long to wait."""
    p.add_argument("--strategy", choices=["rl", "search"], default=default_strategy)
    p.add_argument("--seed", type=int, default=0, help="the learner's seed (rl)")
    p.add_argument(
        "--max-env-steps", type=int, default=None, help="cap on one patch's training steps (rl)"
    )
    p.add_argument("--snap", type=float, default=SNAP_FIT_FRESH_N, help="T_snap, N")
    p.add_argument(
        "--no-warm-start", action="store_true", help="train from scratch, not the cantilever"
    )
    p.add_argument(
        "--job-timeout", type=float, default=3600.0, help="how long to wait for the job, s"
    )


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

    p = add_command(
        subs,
        "plan",
        "a build order in which every prefix stands and every block comes down from above "
        "(§3.3): the masked MaskablePPO policy (rl) or the search on the same mask",
        "latticetwin plan cantilever-half --strategy rl --out out/",
        cmd_plan,
    )
    add_common(p)
    p.add_argument("target", help="a mesh file or a benchmark structure name")
    add_plan_flags(p, default_strategy="search")
    p.add_argument(
        "--no-robots", action="store_true", help="certify prefixes without the robot's weight"
    )
    p.add_argument("--out", type=Path, default=None, help="write the sequence and pictures")
