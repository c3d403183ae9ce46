"""``latticetwin fleet``: village scenes and fleet builds (§5.1), a client of the fleet service."""

from __future__ import annotations

import argparse
import json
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
from deploy.cli_twin import emit_build
from deploy.cli_voxel import voxelise_request
from proto.fleet import (
    BUILD,
    SCENE,
    ColumnPlacement,
    FleetBuildRequest,
    Pose,
    SceneRequest,
    SceneStructure,
    VillageScene,
)
from proto.planner import PLAN, PlanRequest
from proto.voxeliser import VOXELISE

COPY_GAP_CELLS = 6
"""Clear cells between the copies ``--copies`` lays out (the stock stripes need four)."""


def read_scene(path: Path) -> VillageScene:
    """A village scene from a JSON file (the import schema v2 of §5.1.3)."""
    try:
        return VillageScene.model_validate_json(path.read_bytes())
    except ValueError as exc:
        raise CliError(f"{path} is not a village scene: {exc}".splitlines()[0]) from exc


FACES = ("-x", "+x", "-y", "+y")


def _columns(values: list[str]) -> list[ColumnPlacement]:
    """``--column-at ROBOT=I,J[,FACE]``: a robot's climb column placed by hand (it may stand in
    the structure: the blocks it overlaps become its support, §5.1.2)."""
    out: list[ColumnPlacement] = []
    for v in values:
        robot, _, where = v.partition("=")
        parts = where.split(",")
        try:
            face = parts[2] if len(parts) > 2 else "-x"
            if len(parts) not in (2, 3) or face not in FACES:
                raise ValueError(v)
            out.append(
                ColumnPlacement(
                    robot=int(robot), origin_cells=(int(parts[0]), int(parts[1])), face=face
                )
            )
        except ValueError as exc:
            raise CliError(f"--column-at wants ROBOT=I,J[,FACE] (FACE one of "
                           f"{', '.join(FACES)}), not {v!r}") from exc  # fmt: skip
    return out


def planned_scene(client: Any, args: argparse.Namespace) -> VillageScene:
    """TARGET voxelised and planned (the search), then laid out ``--copies`` times in a row,
    its climb columns of ``--column``'s kind, placed by ``--column-at`` where it says."""
    voxels = client.call(VOXELISE, voxelise_request(args.target, None, None, None))
    name = Path(args.target).stem
    plan = client.run_job(
        PLAN, PlanRequest(target=voxels.grid, name=name, strategy="search"), args.job_timeout
    )
    width = int(np.asarray(voxels.grid.cells)[:, 0].max()) + 1
    poses = [Pose(offset_cells=(k * (width + COPY_GAP_CELLS), 0)) for k in range(args.copies)]
    entry = SceneStructure(
        id=name.replace("_", "-")[:32],
        name=name,
        blocks=list(plan.structure.blocks),
        robots=args.robots,
        real_mode=args.real_mode,
        poses=poses,
        climb_column=args.column,
        columns=_columns(args.column_at),
    )
    return VillageScene(name=name, structures=[entry])


def cmd_scene(args: argparse.Namespace) -> None:
    with site_client(args) as client:
        reply = client.call(SCENE, SceneRequest(scene=read_scene(args.file)))
    human = f"{reply.name}: {len(reply.structures)} structures, {reply.placements} blocks, "
    human += f"{len(reply.robots)} robots"
    for s in reply.structures:
        human += (
            f"\n  {s.copy_id}: {s.blocks} blocks at {s.footprint}, robots {', '.join(s.robots)}"
        )
    emit(args, json.loads(reply.model_dump_json()), human)


def _drops(values: list[str], flag: str = "--drop") -> dict[str, float]:
    out: dict[str, float] = {}
    for v in values:
        name, _, seconds = v.partition("=")
        try:
            out[name] = float(seconds)
        except ValueError as exc:
            raise CliError(f"{flag} wants ROBOT=SECONDS, not {v!r}") from exc
    return out


def cmd_build(args: argparse.Namespace) -> None:
    if (args.file is None) == (args.target is None):
        raise CliError("give a scene FILE or --structure TARGET")
    if args.file is not None and (args.column_at or args.column != "pedestal"):
        raise CliError("a scene FILE sets its columns itself (climb_column, columns)")
    with site_client(args) as client:
        scene = read_scene(args.file) if args.file is not None else planned_scene(client, args)
        request = FleetBuildRequest(
            scene=scene,
            real_mode=args.real_mode or None,
            drop_out_s=_drops(args.drop),
            stall_s=_drops(args.stall, "--stall"),
        )
        reply = run_job_with_bar(client, BUILD, request, f"fleet {scene.name}", args)
    human = (
        f"{reply.name}: {reply.placements} placements by {len(reply.robots)} robots, "
        f"{reply.moves} moves, simulated {reply.sim_time_s / 60.0:.1f} min, {reply.conflicts} "
        f"conflicts deferred, {reply.reassigned} blocks reassigned; {reply.cycles_planned} "
        f"cycles planned in {reply.wall_s:.1f} s"
    )
    for s in reply.structures:
        human += (
            f"\n  {s.copy_id}: {s.placed} of {s.placements_planned} placed, {s.supports} climb "
            f"plates, {len(s.preplaced)} pre-placed pedestals, {len(s.reclassified)} blocks "
            f"made support, {s.moves} moves, done at {s.finish_s / 60.0:.1f} min"
        )
        human += "".join(f"\n    failed: {f}" for f in s.failed[:5])
    emit_build(args, reply, human, "fleet")


def add_commands(subs: Any) -> None:
    p = add_command(
        subs,
        "fleet",
        "village scenes and fleet builds: many robots, many structures, one clock (§5.1)",
        "latticetwin fleet build --structure simple-bench --robots 2 --copies 2",
        lambda a: None,
    )
    fsubs = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    q = add_command(
        fsubs,
        "scene",
        "lay a village scene (JSON, schema v2) out on the lattice and list it",
        "latticetwin fleet scene village.json",
        cmd_scene,
    )
    add_common(q)
    q.add_argument("file", type=Path, help="the scene, JSON")
    q = add_command(
        fsubs,
        "build",
        "build a scene (or a planned structure, copied) with its fleets on one clock",
        "latticetwin fleet build --structure simple-bench --robots 2 --out out/",
        cmd_build,
    )
    add_common(q)
    q.add_argument("file", type=Path, nargs="?", default=None, help="the scene, JSON")
    q.add_argument("--structure", dest="target", default=None, help="plan this target instead")
    q.add_argument("--robots", type=int, default=2, help="robots per structure (--structure)")
    q.add_argument("--copies", type=int, default=1, help="copies in a row (--structure)")
    q.add_argument("--real-mode", action="store_true", help="step back onto each placed block")
    q.add_argument(
        "--column", choices=["pedestal", "plates"], default="pedestal",
        help="climb columns (--structure): Fig. 5.3d's pre-placed 2x4x2 pedestal and 2x4x1 "
        "plates, or the twin's 2x2 pad",
    )  # fmt: skip
    q.add_argument(
        "--column-at", action="append", default=[], metavar="ROBOT=I,J[,FACE]",
        help="place a robot's column by hand (--structure; its footprint's minimum corner in "
        "the structure's cells, the face it stands against); inside the structure, the blocks "
        "it overlaps become its support",
    )  # fmt: skip
    q.add_argument("--drop", action="append", default=[], help="ROBOT=SECONDS: a drop-out")
    q.add_argument(
        "--stall", action="append", default=[],
        help="ROBOT=SECONDS: a stall (stops dead mid-cycle; found by its missing heartbeat)",
    )  # fmt: skip
    q.add_argument("--job-timeout", type=float, default=3600.0, help="how long to wait, s")
    q.add_argument("--out", type=Path, default=None, help="write a picture of the build")
