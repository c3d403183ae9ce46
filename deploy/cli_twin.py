"""``latticetwin twin fk|ik|catalog|path``: the robot model, its catalog and its stance planner."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from deploy.cli_common import (
    CliError,
    add_command,
    add_common,
    emit,
    run_job_with_bar,
    site_client,
)
from deploy.cli_voxel import voxelise_request
from deploy.pictures import contact_sheet
from proto import codec
from proto.fleet import FleetBuildReply
from proto.messages import Empty
from proto.planner import PLAN, PlanRequest
from proto.twin import (
    BUILD,
    CATALOG,
    FK,
    IK,
    PATH,
    BuildReply,
    BuildRequest,
    FkRequest,
    FootState,
    IkRequest,
    PathReply,
    PathRequest,
    StanceState,
)
from proto.voxeliser import VOXELISE

WORLD_RGB = np.array([196.0, 164.0, 120.0])
"""Built cells (timber)."""
FOOT_RGB = np.array([40.0, 160.0, 150.0])
"""Foot stripes along the path (teal), the goal's last."""


def cmd_fk(args: argparse.Namespace) -> None:
    q = [math.radians(v) for v in args.joints] if args.deg else list(args.joints)
    with site_client(args) as client:
        reply = client.call(FK, FkRequest(joint_angles_rad=q))
    human = (
        f"foot_b at voxel ({', '.join(f'{v:.3f}' for v in reply.foot_b_voxel)}), gripper at "
        f"voxel ({', '.join(f'{v:.3f}' for v in reply.gripper_voxel)})"
    )
    emit(args, codec.to_jsonable(reply), human)


def cmd_ik(args: argparse.Namespace) -> None:
    with site_client(args) as client:
        reply = client.call(
            IK,
            IkRequest(
                target_voxel=(args.x, args.y, args.z), heading_rad=math.radians(args.heading_deg)
            ),
        )
    angles = ", ".join(f"{math.degrees(v):.2f}" for v in reply.joint_angles_rad)
    human = (
        f"{'solved' if reply.success else 'NOT solved (' + str(reply.reason) + ')'}: "
        f"joints [{angles}] deg, error {reply.error_m * 1e3:.4f} mm / {reply.error_rad:.2e} rad, "
        f"{reply.iterations} iterations, {reply.solve_s * 1e3:.2f} ms"
    )
    emit(args, codec.to_jsonable(reply), human)


def cmd_catalog(args: argparse.Namespace) -> None:
    with site_client(args) as client:
        reply = client.call(CATALOG, Empty())
    v = reply.validation
    families = ", ".join(f"{k} {n}" for k, n in reply.family_counts.items())
    human = (
        f"{len(reply.actions)} actions ({families}); {len(reply.placement_families)} placement "
        f"families\n{reply.clips} clips ({reply.clips_failed} failed), {reply.keyframes} "
        f"keyframes, compiled in {reply.compile_s:.1f} s"
        f"{' (from the cache)' if reply.from_cache else ''}; model {reply.model_hash[:12]}\n"
        f"validation: {v.runs_passed} of {v.runs} runs ({v.actions} core actions, {v.clips} "
        f"clips, both parities, four facings, random offsets), {v.keyframes_checked} keyframes, "
        f"worst {v.worst_error_mm:.4f} mm, {v.branch_jumps} branch jumps"
    )
    result = codec.to_jsonable(reply)
    emit(args, result, human)


def _cell(text: str) -> tuple[int, int]:
    try:
        i, j = (int(v) for v in text.split(","))
    except ValueError:
        raise CliError(f"{text!r}: give a cell as I,J") from None
    return i, j


def _height_half(cells: np.ndarray, i: int, j: int) -> int:
    column = cells[(cells[:, 0] == i) & (cells[:, 1] == j)]
    return 0 if not len(column) else 2 * (int(column[:, 2].max()) + 1)


def _foot_cells(stances: Iterable[StanceState]) -> np.ndarray:
    """(m, 3) the cells under every foot of ``stances``, each once."""
    cells = {c for st in stances for f in st.feet for c in f.stripe_cells()}
    return np.array(sorted(cells), dtype=np.int64).reshape(-1, 3)


def save_path_picture(cells: np.ndarray, reply: PathReply, path: Path) -> Path:
    """The world and every stance's foot stripes, drawn as thin cells on the surface."""
    feet = _foot_cells(s.stance for s in reply.steps)
    shown = np.concatenate([cells, feet]) if len(cells) else feet
    colours = np.concatenate(
        [np.tile(WORLD_RGB, (len(cells), 1)), np.tile(FOOT_RGB, (len(feet), 1))]
    )
    title = f"{reply.status}: {len(reply.steps)} moves, {reply.expanded} nodes"
    path.parent.mkdir(parents=True, exist_ok=True)
    contact_sheet([(shown, title, colours)], columns=1, tile_px=(800, 600)).save(path, "PNG")
    return path


def cmd_path(args: argparse.Namespace) -> None:
    (si, sj), (gi, gj) = _cell(args.start), _cell(args.goal)
    with site_client(args) as client:
        if args.world:
            voxels = client.call(VOXELISE, voxelise_request(args.world, None, None, None))
            cells = np.asarray(voxels.grid.cells, dtype=np.int64).reshape(-1, 3)
        else:
            cells = np.zeros((0, 3), dtype=np.int64)
        h = _height_half(cells, si, sj)
        start = StanceState(  # resting stance: the moving foot one cell behind, facing +x
            feet=[
                FootState(
                    i=si - 1,
                    j=sj,
                    h_half_voxels=_height_half(cells, si - 1, sj),
                    yaw_quarter_turns=0,
                ),
                FootState(i=si, j=sj, h_half_voxels=h, yaw_quarter_turns=0),
            ],
            heading_quarter_turns=0,
            moving=0,
        )
        goal = FootState(i=gi, j=gj, h_half_voxels=_height_half(cells, gi, gj), yaw_quarter_turns=0)
        reply = client.call(
            PATH,
            PathRequest(
                cells=cells.astype(np.int32), start=start, goal=goal, carrying=args.carrying
            ),
        )
    moves = ", ".join(s.action for s in reply.steps[:12]) + (
        " ..." if len(reply.steps) > 12 else ""
    )
    human = (
        f"{reply.status}: {len(reply.steps)} moves, cost {reply.cost:.1f}, {reply.expanded} "
        f"nodes, {reply.seconds * 1e3:.1f} ms ({reply.reason})" + (f"\n  {moves}" if moves else "")
    )
    result: dict[str, Any] = json.loads(reply.model_dump_json())
    if args.out is not None:
        picture = save_path_picture(cells, reply, args.out / "path.png")
        result["files"] = {"picture": str(picture)}
        human += f"\n  wrote {picture}"
    emit(args, result, human)


BUILD_STAGES: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)
"""Fractions of the simulated build time the build picture shows."""


def save_build_picture(reply: BuildReply | FleetBuildReply, path: Path) -> Path:
    """The structure at a few points of the simulated clock, with each robot's feet (teal): a
    twin build or a fleet's village."""
    items: list[tuple[Any, str, Any]] = []
    end = max(reply.sim_time_s, 1e-9)
    for fraction in BUILD_STAGES:
        t = fraction * end
        placed = [e.cells for e in reply.events if e.time_s <= t and len(e.cells)]
        built = np.concatenate(placed) if placed else np.zeros((0, 3), dtype=np.int32)
        last = {e.robot: e.stance for e in reply.events if e.time_s <= t}
        foot_cells = _foot_cells(last.values())
        shown = np.concatenate([built.astype(np.int64), foot_cells])
        colours = np.concatenate(
            [np.tile(WORLD_RGB, (len(built), 1)), np.tile(FOOT_RGB, (len(foot_cells), 1))]
        )
        minutes = t / 60.0
        items.append((shown, f"{minutes:.0f} min: {len(built)} cells", colours))
    path.parent.mkdir(parents=True, exist_ok=True)
    contact_sheet(items, columns=len(items)).save(path, "PNG")
    return path


def cmd_build(args: argparse.Namespace) -> None:
    with site_client(args) as client:
        if args.cube is not None:
            request = BuildRequest(
                name=f"cube-{args.cube}", cube_edge=args.cube, robots=args.robots,
                real_mode=args.real_mode,
            )  # fmt: skip
        else:
            if args.target is None:
                raise CliError("give a TARGET (planned first with the search) or --cube N")
            voxels = client.call(VOXELISE, voxelise_request(args.target, None, None, None))
            plan = client.run_job(
                PLAN,
                PlanRequest(target=voxels.grid, name=Path(args.target).stem, strategy="search"),
                timeout_s=args.job_timeout,
            )
            request = BuildRequest(
                name=Path(args.target).stem, blocks=plan.structure.blocks, robots=args.robots,
                real_mode=args.real_mode,
            )  # fmt: skip

        reply = run_job_with_bar(client, BUILD, request, f"build {request.name}", args)
    minutes = reply.sim_time_s / 60.0
    human = (
        f"{reply.name}: {reply.placements_done} of {reply.placements_planned} placements made "
        f"({reply.blocks} blocks in the sequence, a chain placed as its members; "
        f"{len(reply.failed)} failed, {reply.supports_placed} climb plates) by {args.robots} "
        f"robot(s); {reply.total_moves} moves, {reply.moves_per_placement:.1f} per placement, "
        f"simulated {minutes:.1f} min ({reply.sim_s_per_placement:.1f} s per placement); "
        f"planned in {reply.planning_wall_s:.1f} s"
    )
    human += "".join(f"\n  failed: {f}" for f in reply.failed[:10])
    emit_build(args, reply, human, "build")


def emit_build(
    args: argparse.Namespace, reply: BuildReply | FleetBuildReply, human: str, kind: str
) -> None:
    """A build's result without its timeline (its length instead), and with ``--out`` its
    picture, ``{name}.{kind}.png``."""
    result: dict[str, Any] = json.loads(reply.model_dump_json(exclude={"events"}))
    result["events"] = len(reply.events)
    if args.out is not None:
        picture = save_build_picture(reply, args.out / f"{reply.name}.{kind}.png")
        result["files"] = {"picture": str(picture)}
        human += f"\n  wrote {picture}"
    emit(args, result, human)


def add_commands(subs: Any) -> None:
    p = add_command(
        subs,
        "twin",
        "the MILAbot v2 twin: kinematics, the locomotion catalog, stance paths (Chapter 4)",
        "latticetwin twin catalog",
        lambda a: None,
    )
    tsubs = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    q = add_command(
        tsubs,
        "fk",
        "forward kinematics of five joint angles",
        "latticetwin twin fk 0 30 60 90 0 --deg",
        cmd_fk,
    )
    add_common(q)
    q.add_argument("joints", type=float, nargs=5, help="θ0 yaw, θ1-θ3 pitch, θ4 roll")
    q.add_argument("--deg", action="store_true", help="angles in degrees (default radians)")
    q = add_command(
        tsubs,
        "ik",
        "inverse kinematics: a flat free foot at a voxel position",
        "latticetwin twin ik 2 0 0 --heading-deg 0",
        cmd_ik,
    )
    add_common(q)
    for axis in ("x", "y", "z"):
        q.add_argument(axis, type=float, help=f"{axis} of the free foot, voxels from the base foot")
    q.add_argument("--heading-deg", type=float, default=0.0, help="the free foot's heading")
    q = add_command(
        tsubs,
        "catalog",
        "the locomotion catalog, placement families, compiled clips and their validation",
        "latticetwin twin catalog --json",
        cmd_catalog,
    )
    add_common(q)
    q.set_defaults(timeout=600.0)
    q = add_command(
        tsubs,
        "path",
        "a stance path (A*, §4.4) from a cell to a goal cell on the floor or on a structure",
        "latticetwin twin path --start 0,0 --goal 8,0 --out out/",
        cmd_path,
    )
    add_common(q)
    q.add_argument("--world", default=None, help="a structure name or mesh to walk on")
    q.add_argument("--start", required=True, help="I,J of the planted foot's cell (facing +x)")
    q.add_argument("--goal", required=True, help="I,J of the goal stripe's cell")
    q.add_argument("--carrying", action="store_true", help="carry a block (50,000-node budget)")
    q.add_argument("--out", type=Path, default=None, help="write a picture of the path")
    q = add_command(
        tsubs,
        "build",
        "one structure's build by robots taking turns (§4.6), on a simulated clock: a planned "
        "target or a solid cube of 2x2 blocks (Fig. 6.9)",
        "latticetwin twin build --cube 4 --out out/",
        cmd_build,
    )
    add_common(q)
    q.add_argument("target", nargs="?", default=None, help="a structure name or mesh to plan")
    q.add_argument("--cube", type=int, default=None, help="build a solid cube of this edge")
    q.add_argument("--robots", type=int, default=1, help="robots taking turns (1-4)")
    q.add_argument("--real-mode", action="store_true", help="step back onto each placed block")
    q.add_argument("--job-timeout", type=float, default=3600.0, help="how long to wait, s")
    q.add_argument("--out", type=Path, default=None, help="write a picture of the build")
