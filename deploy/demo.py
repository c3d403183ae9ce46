"""The main job (`make demo`): a local site on loopback, the pipeline on a default structure,
a report with pictures, and a clean stop.

Each stage is a client of the bus and adds one section to ``report.html``:

1. voxelise (§2.1.1): the default benchmark structure and a real mesh from the shared test
   data, then the whole Table D.3 suite against the table's voxel counts;
2. stability (§3.1): the six-block staircase of Figures 3.6 and 3.7 swept over T_snap, bare
   and with a robot on its top step, its FE cross-check beside the force balance (§3.1.1,
   Figure 3.2), and StableLego's nine labelled structures in the LEGO model;
3. patterns (§3.2.2): the default structure covered greedily and by the staggered MIP, each
   layout analysed by the stability service; then supports (§3.2.1) under the greedy layout;
4. sequences (§3.3): the hardware cantilever of §5.3.3 and the default structure planned as
   jobs by the masked MaskablePPO policy and by the search on the same mask, every prefix
   certified by the stability service with the robot's weight where it stands to place;
5. target evolution (§3.4): a one-course cantilever and a portal with a short leg detected,
   probed, grown and built by the ``evolve`` job, coverage graded on the original;
6. the twin (Chapter 4): the locomotion catalog, its compiled clip library and validation, and
   a stance path up a staircase planned in one search, and the build job on a 4³ cube;
7. the fleet (§5.1): a village of the planned cantilever, copied and turned, each copy built
   by its own two robots on one clock, and the same village one robot at a time;
8. the hardware link (§5.3.2, §5.3.3): the emulated robot linked to the bridge, the planned
   cantilever built by the twin and every move relayed as a macro over a real WebSocket,
   through a pause and a resume;
9. the studio (§1.4, Chapter 8): the browser page in headless Chromium, clicked through as a
   user does: a structure loaded, analysed (the verdict ramp), supported, planned, its build
   played by the twin's robots, and a village of two copies built by the fleet; a screenshot
   of each stage;
10. skins (§5.2.3, Figure 5.10): the tiny house planned, clad in 2x2 and 2x1 panels laid for
    its build order by the planner's ``skin`` procedure, and analysed bare and clad, the
    panels' weight on the blocks that carry them; the simple bench built by the twin bare and
    clad, its robot walking around every panel (beside the bench's legs) once it is up.

Later stages join here as they land, so the demo always shows the whole system as it is.
"""

from __future__ import annotations

import argparse
import html
import itertools
import json
import secrets
import shutil
import statistics
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any, Final

import numpy as np
import zenoh
from prometheus_client.parser import text_string_to_metric_families
from tqdm import tqdm

from deploy.browser import Browser, find_chromium, non_local_requests, page_screenshot
from deploy.cli_evolver import evolve_summary, save_evolve_picture
from deploy.cli_planner import plan_summary, save_plan_picture
from deploy.cli_stability import analyse_structure, fe_cells, unstable_voxels, verdict_cells
from deploy.cli_twin import save_build_picture, save_path_picture
from deploy.cli_voxel import voxelise_summary, write_voxel_outputs
from deploy.pictures import clad_colours, contact_sheet
from deploy.plots import throughput_plot
from deploy.site import Site, free_loopback_port
from proto import codec, keys
from proto.bridge import (
    EVENT_TOPIC,
    LINK,
    RESUME_ROBOT,
    SEND,
    STATUS,
    BridgeEvent,
    LinkRequest,
    RobotRequest,
    SendRequest,
)
from proto.client import Client, connect
from proto.evolver import EVOLVE, SUPPORTS, EvolveRequest, SupportsRequest
from proto.fleet import BUILD as FLEET_BUILD
from proto.fleet import FleetBuildRequest, Pose, SceneStructure, VillageScene
from proto.lattice import CELL_MASS_KG, HALF_VOXELS_PER_VOXEL, SNAP_FIT_FRESH_N
from proto.messages import Empty
from proto.planner import PATTERN, PLAN, SKIN, PatternRequest, PlanRequest, SkinRequest
from proto.procedures import info
from proto.skins import volume_cells
from proto.stability import (
    ANALYSE,
    FE,
    AnalyseReply,
    AnalyseRequest,
    BlockCells,
    FeRequest,
    Robot,
    SolveSettings,
    StructureInput,
)
from proto.twin import (
    BUILD,
    CATALOG,
    MACROS,
    PATH,
    BuildRequest,
    FootState,
    MacrosRequest,
    PathRequest,
    RobotEvent,
    StanceState,
)
from proto.voxeliser import STRUCTURES, VOXELISE, VoxeliseReply, VoxeliseRequest
from services.bridge.emulator import Emulator
from services.bridge.macros import MacroTable
from services.fleet import cost
from services.stability.examples import STAIR_BLOCK, STAIR_STEPS, staircase, staircase_robot
from services.twin.world import STANCE_HEADROOM_HALF_VOXELS

DEFAULT_STRUCTURE: Final[str] = "simple-bench"
"""The default benchmark structure: the smallest full benchmark of Table D.3."""

DEMO_MESH: Final[str] = "gz_pier.stl"
DEMO_MESH_SCALE: Final[float] = 0.23
"""The shared mesh the demo voxelises, at the scale its manifest gives (about 2,000 cells)."""

PATTERN_TIME_LIMIT_S: Final[float] = 10.0
"""Time limit of the demo's pattern MIP (the default structure solves to optimality in <1 s)."""

STAIRCASE_SWEEP_N: Final[tuple[float, ...]] = (4.0, 20.0, 40.0, 400.0)
"""The snap-fit capacities of Figures 3.6 and 3.7."""

STAIRCASE_TEXT: Final[str] = (
    f"{STAIR_STEPS} {STAIR_BLOCK} blocks, each one layer up and one cell out diagonally, so "
    "every step hangs off one corner of the step below; the robot stands on the top step."
)

REPO_ROOT: Final[Path] = Path(__file__).resolve().parents[1]
SHARED: Final[Path] = REPO_ROOT.parent / "shared"


def _scrape_requests(port: int) -> float:
    body = urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5).read().decode()
    return sum(
        sample.value
        for family in text_string_to_metric_families(body)
        for sample in family.samples
        if sample.name == "lt_rpc_requests_total"
    )


# -- stage 1: voxelise --------------------------------------------------------------------


def voxelise_stage(client: Client, out: Path) -> dict[str, Any]:
    """The default structure and one shared mesh, then the Table D.3 suite."""
    jobs: list[tuple[str, VoxeliseRequest, str]] = [
        (DEFAULT_STRUCTURE, VoxeliseRequest(structure=DEFAULT_STRUCTURE), "Table D.3 structure")
    ]
    mesh_path = SHARED / "meshes" / DEMO_MESH
    if mesh_path.is_file():
        request = VoxeliseRequest(
            mesh=mesh_path.read_bytes(), file_type="stl", scale=DEMO_MESH_SCALE
        )
        jobs.append((mesh_path.stem, request, f"shared mesh at scale {DEMO_MESH_SCALE}"))
    runs: list[dict[str, Any]] = []
    for stem, request, what in jobs:
        t0 = time.perf_counter()
        reply: VoxeliseReply = client.call(VOXELISE, request)
        round_trip_s = time.perf_counter() - t0
        files = write_voxel_outputs(reply, out, stem)
        print(voxelise_summary(stem, reply), file=sys.stderr)
        runs.append(
            {
                "name": stem,
                "what": what,
                "n_cells": reply.n_cells,
                "shape": list(reply.grid.shape),
                "n_triangles": reply.n_triangles,
                "voxelise_s": reply.voxelise_s,
                "round_trip_s": round_trip_s,
                "warnings": reply.warnings,
                "picture": Path(files["picture"]).name,
            }
        )
    listing = [s for s in client.call(STRUCTURES, Empty()).structures if s.collection == "table-d3"]
    suite = [(s, client.call(VOXELISE, VoxeliseRequest(structure=s.name))) for s in listing]
    contact_sheet(
        [(r.grid.cells, f"{s.name}: {r.n_cells} (table {s.voxels_table})") for s, r in suite]
    ).save(out / "structures.png", format="PNG", optimize=True)
    return {
        "runs": runs,
        "structures": [
            {
                "name": s.name,
                "title": s.title,
                "voxels_table": s.voxels_table,
                "voxels": r.n_cells,
                "error": r.n_cells / s.voxels_table - 1.0,
                "description": s.description,
            }
            for s, r in suite
        ],
    }


# -- stage 2: stability -------------------------------------------------------------------


def _tile(reply: AnalyseReply, title: str) -> tuple[Any, str, Any]:
    cells, colours = verdict_cells(reply)
    return cells, title, colours


def stability_stage(client: Client, out: Path) -> dict[str, Any]:
    """Figures 3.6 and 3.7 re-run, and StableLego's labelled structures."""
    blocks = [BlockCells(block_id=b.block_id, cells=b.cells) for b in staircase()]
    stance = staircase_robot()
    robot = Robot(feet=stance.feet_cells, com_m=stance.com_m)
    sweep: list[dict[str, Any]] = []
    tiles = []
    for loaded in (False, True):
        for t_snap_n in STAIRCASE_SWEEP_N:
            reply = client.call(
                ANALYSE,
                AnalyseRequest(
                    structure=StructureInput(blocks=blocks),
                    robots=[robot] if loaded else [],
                    settings=SolveSettings(t_snap_n=t_snap_n),
                ),
            )
            what = "robot on top step" if loaded else "bare"
            sweep.append(
                {
                    "t_snap_n": t_snap_n,
                    "loaded": loaded,
                    "failing": len(reply.failing),
                    "blocks": len(reply.blocks),
                    "solve_ms": reply.solve_s * 1e3,
                }
            )
            tiles.append(_tile(reply, f"{what}, {t_snap_n:g} N: {len(reply.failing)} of 6 fail"))
    contact_sheet(tiles).save(out / "staircase.png", format="PNG", optimize=True)
    fe = fe_stage(client, out, blocks, robot)
    peers = SHARED / "peers" / "stablelego"
    lego: list[dict[str, Any]] = []
    if (peers / "labels.json").is_file():
        for name, entry in json.loads((peers / "labels.json").read_text()).items():
            reply = client.call(
                ANALYSE,
                AnalyseRequest(
                    structure=StructureInput(
                        document=(peers / name).read_text(), format="stablelego"
                    ),
                    settings=SolveSettings(model="lego"),
                ),
            )
            label = entry["label"].split()[0]
            lego.append(
                {
                    "name": name,
                    "label": label,
                    "ours": "stable" if reply.stable else "unstable",
                    "agrees": reply.stable == (label == "stable"),
                }
            )
    return {"staircase": sweep, "fe": fe, "stablelego": lego}


def fe_stage(
    client: Client, out: Path, blocks: list[BlockCells], robot: Robot
) -> list[dict[str, Any]]:
    """Figure 3.2: the FE cross-check of the staircase, bare and with the robot on its top
    step, beside the force balance's verdict of the same state at the fresh snap fit."""
    rows: list[dict[str, Any]] = []
    replies = []
    for loaded in (False, True):
        robots = [robot] if loaded else []
        field = client.call(FE, FeRequest(structure=StructureInput(blocks=blocks), robots=robots))
        balance = client.call(
            ANALYSE, AnalyseRequest(structure=StructureInput(blocks=blocks), robots=robots)
        )
        replies.append(field)
        rows.append(
            {
                "loaded": loaded,
                "max_displacement_mm": field.max_displacement_m * 1e3,
                "peak_von_mises_mpa": field.peak_von_mises_pa / 1e6,
                "bearing_mpa": field.bearing_strength_pa / 1e6,
                "within_bearing": field.within_bearing,
                "balance_failing": len(balance.failing),
                "blocks": len(balance.blocks),
                "solve_ms": field.solve_s * 1e3,
            }
        )
    scale_m = max(r.max_displacement_m for r in replies)  # one fixed scale, as Figure 3.2
    cells = np.concatenate([b.cells for b in blocks])
    tiles = [
        (
            cells,
            f"FE, {'robot on top step' if r['loaded'] else 'bare'}: "
            f"{r['max_displacement_mm']:.2f} mm",
            fe_cells(reply, cells, scale_m),
        )
        for r, reply in zip(rows, replies, strict=True)
    ]
    contact_sheet(tiles, columns=2).save(out / "staircase-fe.png", format="PNG", optimize=True)
    return rows


# -- stage 3: patterns --------------------------------------------------------------------


def pattern_stage(client: Client, out: Path) -> dict[str, Any]:
    """The default structure covered greedily and by the staggered MIP, each analysed (§3.2.2);
    then support material under the greedy layout, by simple columns and by tree (§3.2.1)."""
    voxels = client.call(VOXELISE, VoxeliseRequest(structure=DEFAULT_STRUCTURE))
    rows: list[dict[str, Any]] = []
    tiles = []
    layouts = {}
    for strategy in ("greedy", "ilp"):
        pattern = client.call(
            PATTERN,
            PatternRequest(
                target=voxels.grid,
                name=DEFAULT_STRUCTURE,
                strategy=strategy,
                time_limit_s=PATTERN_TIME_LIMIT_S,
            ),
        )
        layouts[strategy] = pattern.structure
        verdict = analyse_structure(client, pattern.structure, SNAP_FIT_FRESH_N)
        unstable, _placed = unstable_voxels(verdict)
        rows.append(
            {
                "strategy": strategy,
                "blocks": len(pattern.structure.blocks),
                "untileable": int(pattern.untileable.shape[0]),
                "aligned_joints": pattern.aligned_joints,
                "pattern_s": pattern.solve_s,
                "unstable_voxels": unstable,
                "voxels": voxels.n_cells,
            }
        )
        tiles.append(_tile(verdict, f"{strategy}: {unstable} of {voxels.n_cells} voxels unstable"))
    supports: list[dict[str, Any]] = []
    for mode in ("columns", "tree"):
        reply = client.call(SUPPORTS, SupportsRequest(structure=layouts["greedy"], mode=mode))
        supported = layouts["greedy"].model_copy(
            update={"blocks": [*layouts["greedy"].blocks, *reply.supports]}
        )
        verdict = analyse_structure(client, supported, SNAP_FIT_FRESH_N)
        supports.append(
            {
                "mode": mode,
                "support_voxels": reply.support_voxels,
                "fraction": reply.fraction,
                "iterations": reply.iterations,
                "stable": reply.stable,
                "unstable_voxels": unstable_voxels(verdict)[0],
            }
        )
        tiles.append(
            _tile(
                verdict,
                f"greedy + {mode}: {reply.support_voxels} support voxels ({reply.fraction:.0%})",
            )
        )
    contact_sheet(tiles, columns=2).save(out / "patterns.png", format="PNG", optimize=True)
    return {"patterns": rows, "supports": supports}


# -- stage 4: sequences -------------------------------------------------------------------

PLAN_STRUCTURES: Final[tuple[str, ...]] = ("cantilever-half", DEFAULT_STRUCTURE)
"""The structures the demo plans: the hardware cantilever (§5.3.3) and the default one."""

PLAN_JOB_TIMEOUT_S: Final[float] = 900.0


def plan_stage(client: Client, out: Path) -> dict[str, Any]:
    """Each plan structure planned by rl and by search, as jobs; pictures of the orders."""
    rows: list[dict[str, Any]] = []
    for name in PLAN_STRUCTURES:
        voxels = client.call(VOXELISE, VoxeliseRequest(structure=name))
        for strategy in ("rl", "search"):
            t0 = time.perf_counter()
            reply = client.run_job(
                PLAN,
                PlanRequest(target=voxels.grid, name=name, strategy=strategy),
                timeout_s=PLAN_JOB_TIMEOUT_S,
            )
            picture = save_plan_picture(reply, out / f"plan-{name}-{strategy}.png")
            rows.append(
                {
                    **plan_summary(reply),
                    "wall_s": time.perf_counter() - t0,
                    "picture": picture.name,
                }
            )
    return {"plans": rows}


# -- stage 5: target evolution -------------------------------------------------------------

EVOLVE_STRUCTURES: Final[tuple[str, ...]] = ("gen-cantilever-3", "gen-portal-short-leg")
"""Unbuildable targets the demo grows and builds (§3.4, Figure 3.16): a one-course cantilever
deck and a portal whose leg stops short of the ground."""


def evolve_stage(client: Client, out: Path) -> dict[str, Any]:
    """Each evolve structure detected, probed, grown and built (rl, warm-started) as a job."""
    rows: list[dict[str, Any]] = []
    for name in EVOLVE_STRUCTURES:
        voxels = client.call(VOXELISE, VoxeliseRequest(structure=name))
        t0 = time.perf_counter()
        reply = client.run_job(
            EVOLVE,
            EvolveRequest(target=voxels.grid, name=name, strategy="rl"),
            timeout_s=PLAN_JOB_TIMEOUT_S,
        )
        picture = save_evolve_picture(reply, out / f"evolve-{name}.png")
        rows.append(
            {
                "name": name,
                **evolve_summary(reply),
                "wall_s": time.perf_counter() - t0,
                "picture": picture.name,
            }
        )
    return {"evolutions": rows}


# -- stage 6: the twin -----------------------------------------------------------------------

TWIN_CUBE_EDGE: Final[int] = 4
"""Edge of the solid cube of 2x2 blocks the demo's robot builds (Fig. 6.9's smallest)."""

TWIN_STAIR_COURSES: Final[int] = 6
"""Courses of the staircase the demo's robot climbs (Figure 4.4 climbs twelve)."""


def twin_stage(client: Client, out: Path) -> dict[str, Any]:
    """The catalog with its compiled clips and their validation, and a stance path up a
    staircase of one-voxel steps with two-cell treads, planned in one search (Figure 4.4)."""
    catalog = client.call(CATALOG, Empty(), timeout_s=600.0)
    cells = np.array(
        [
            (i, j, k)
            for step in range(TWIN_STAIR_COURSES)
            for i in range(4 + 2 * step, 4 + 2 * TWIN_STAIR_COURSES)
            for j in range(0, 4)
            for k in (step,)
        ],
        dtype=np.int64,
    )
    start = StanceState(
        feet=[
            FootState(i=0, j=1, h_half_voxels=0, yaw_quarter_turns=0),
            FootState(i=1, j=1, h_half_voxels=0, yaw_quarter_turns=0),
        ],
        heading_quarter_turns=0,
        moving=0,
    )
    top = 4 + 2 * (TWIN_STAIR_COURSES - 1)
    goal = FootState(i=top, j=1, h_half_voxels=2 * TWIN_STAIR_COURSES, yaw_quarter_turns=0)
    path = client.call(PATH, PathRequest(cells=cells.astype(np.int32), start=start, goal=goal))
    picture = save_path_picture(cells, path, out / "twin-path.png")
    build = client.run_job(
        BUILD, BuildRequest(name="cube-4", cube_edge=TWIN_CUBE_EDGE), timeout_s=PLAN_JOB_TIMEOUT_S
    )
    build_picture = save_build_picture(build, out / "twin-build.png")
    v = catalog.validation
    return {
        "twin": {
            "actions": len(catalog.actions),
            "placement_families": len(catalog.placement_families),
            "clips": catalog.clips,
            "clips_failed": catalog.clips_failed,
            "keyframes": catalog.keyframes,
            "compile_s": catalog.compile_s,
            "runs": v.runs,
            "runs_passed": v.runs_passed,
            "worst_error_mm": v.worst_error_mm,
            "branch_jumps": v.branch_jumps,
            "path_status": path.status,
            "path_moves": len(path.steps),
            "path_expanded": path.expanded,
            "path_ms": path.seconds * 1e3,
            "courses": TWIN_STAIR_COURSES,
            "picture": picture.name,
            "cube": TWIN_CUBE_EDGE,
            "cube_placed": build.placements_done,
            "cube_blocks": build.blocks,
            "cube_failed": len(build.failed),
            "cube_moves": build.total_moves,
            "cube_sim_min": build.sim_time_s / 60.0,
            "cube_plan_s": build.planning_wall_s,
            "cube_events": len(build.events),
            "build_picture": build_picture.name,
        }
    }


# -- stage 7: the fleet ----------------------------------------------------------------------

FLEET_COPIES: Final[int] = 2
"""Copies of the planned cantilever in the demo's village, side by side."""

FLEET_ROBOTS: Final[int] = 2
"""Robots per copy."""


def fleet_stage(client: Client, out: Path) -> dict[str, Any]:
    """A village of the planned cantilever, copied and turned, each copy built by its own two
    robots, all on one clock; and the same village with one robot at a time per structure."""
    voxels = client.call(VOXELISE, VoxeliseRequest(structure=PLAN_STRUCTURES[0]))
    plan = client.run_job(  # the sequences stage's plan, answered from the store
        PLAN,
        PlanRequest(target=voxels.grid, name=PLAN_STRUCTURES[0], strategy="search"),
        timeout_s=PLAN_JOB_TIMEOUT_S,
    )
    width = int(np.asarray(voxels.grid.cells)[:, 0].max()) + 1
    entry = SceneStructure(
        id="cantilever",
        name=PLAN_STRUCTURES[0],
        blocks=list(plan.structure.blocks),
        robots=FLEET_ROBOTS,
        poses=[
            Pose(offset_cells=(k * (width + 8), 0), yaw_quarter_turns=2 * k)
            for k in range(FLEET_COPIES)
        ],
    )
    scene = VillageScene(name="demo-village", structures=[entry])
    parallel = client.run_job(FLEET_BUILD, FleetBuildRequest(scene=scene), PLAN_JOB_TIMEOUT_S)
    sequential = client.run_job(
        FLEET_BUILD, FleetBuildRequest(scene=scene, sequential=True, play=False),
        PLAN_JOB_TIMEOUT_S,
    )  # fmt: skip
    picture = save_build_picture(parallel, out / "fleet-village.png")
    cells = len(voxels.grid.cells) * FLEET_COPIES
    mine = cost.ours(parallel.moves / cells)
    throughput = throughput_plot(out / "fleet-throughput.png", mine)
    return {
        "fleet": {
            "structure": PLAN_STRUCTURES[0],
            "moves_per_cell": parallel.moves / cells,
            "rate_mm3_per_min": mine.rate_mm3_per_min,
            "rate_thesis_mm3_per_min": cost.MILABOT_V2.rate_mm3_per_min,
            "matches": [
                [
                    s.name,
                    *cost.cost_ratio(s, mine.rate_mm3_per_min, cost.UNIT_COST_V2_USD),
                    *cost.cost_ratio(s, cost.MILABOT_V2.rate_mm3_per_min, cost.UNIT_COST_V2_USD),
                ]
                for s in cost.SYSTEMS
            ],
            "throughput_picture": throughput.name,
            "copies": [
                {
                    "copy": s.copy_id,
                    "placed": s.placed,
                    "planned": s.placements_planned,
                    "plates": s.supports,
                    "moves": s.moves,
                    "finish_min": s.finish_s / 60.0,
                    "failed": len(s.failed),
                }
                for s in parallel.structures
            ],
            "robots": len(parallel.robots),
            "parallel_min": parallel.sim_time_s / 60.0,
            "sequential_min": sequential.sim_time_s / 60.0,
            "conflicts": parallel.conflicts,
            "cycles": parallel.cycles_planned,
            "wall_s": parallel.wall_s,
            "events": len(parallel.events),
            "picture": picture.name,
        }
    }


# -- stage 8: the hardware link ----------------------------------------------------------------

BRIDGE_ROBOT: Final[str] = "milabot-1"
BRIDGE_TIME_SCALE: Final[float] = 0.0015
"""The emulator's clock: a 9 s move (§6.5.1) in 13.5 ms, the cantilever's 220 moves in ~3 s."""
BRIDGE_PINGS: Final[int] = 20
"""Debug commands sent one at a time after the build, for the link's own round trip."""


def _wait(test: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not test():
        if time.monotonic() > deadline:
            raise TimeoutError(f"the bridge stage timed out waiting for {what}")
        time.sleep(0.02)


def bridge_stage(client: Client, out: Path) -> dict[str, Any]:
    """An emulated robot on a loopback WebSocket, linked to the bridge with its token; the
    cantilever (§5.3.3) planned, built by the twin, and every planned move relayed as a macro,
    paused a third of the way and resumed over the bus."""
    token = secrets.token_hex(16)
    macros = client.call(MACROS, MacrosRequest(), timeout_s=600.0)
    events: list[BridgeEvent] = []
    heard = threading.Condition()

    def on_event(sample: zenoh.Sample) -> None:
        with heard:
            events.append(codec.decode(sample.payload.to_bytes(), BridgeEvent))
            heard.notify_all()

    def robot() -> Any:
        return next(r for r in client.call(STATUS, Empty()).robots if r.robot == BRIDGE_ROBOT)

    with Emulator(token, table=MacroTable(macros), time_scale=BRIDGE_TIME_SCALE) as emulator:
        sub = client.session.declare_subscriber(
            keys.evt(client.site, "bridge", EVENT_TOPIC, BRIDGE_ROBOT), on_event
        )
        try:
            link = LinkRequest(
                robot=BRIDGE_ROBOT, url=emulator.url, token=token, hardware=True, twin_robot=0
            )
            client.call(LINK, link)
            _wait(lambda: client.call(STATUS, Empty()).macro_table.loaded and robot().connected,
                  60, "the link")  # fmt: skip
            voxels = client.call(VOXELISE, VoxeliseRequest(structure=PLAN_STRUCTURES[0]))
            plan = client.run_job(  # the sequences stage's plan, answered from the store
                PLAN,
                PlanRequest(target=voxels.grid, name=PLAN_STRUCTURES[0], strategy="search"),
                timeout_s=PLAN_JOB_TIMEOUT_S,
            )
            t0 = time.perf_counter()
            build = client.run_job(
                BUILD, BuildRequest(name="cantilever", blocks=plan.structure.blocks),
                timeout_s=PLAN_JOB_TIMEOUT_S,
            )  # fmt: skip
            moves = sum(e.kind in ("walk", "return", "step_on") for e in build.events)
            _wait(lambda: len(emulator.executed()) >= moves // 3, 60, "a third of the build")
            emulator.pause()
            _wait(lambda: any(e.kind == "paused" for e in events), 10, "PAUSED")
            client.call(RESUME_ROBOT, RobotRequest(robot=BRIDGE_ROBOT))
            _wait(lambda: robot().queue_depth == 0, 120, "the build's last macro")
            wall_s = time.perf_counter() - t0
            pings = []
            for _ in range(BRIDGE_PINGS):
                p0 = time.perf_counter()
                seq = client.call(SEND, SendRequest(robot=BRIDGE_ROBOT, cmd="ping")).seq

                def ping_acked(s: int | None = seq) -> bool:
                    return any(e.kind == "acked" and e.seq == s for e in events)

                with heard:
                    if not heard.wait_for(ping_acked, 10.0):
                        raise TimeoutError("the bridge stage timed out waiting for a ping's ack")
                pings.append(time.perf_counter() - p0)
            status = robot()
            client.call(LINK, LinkRequest(robot=BRIDGE_ROBOT, hardware=False))
        finally:
            sub.undeclare()
        ran = emulator.executed()
    acked = [e for e in events if e.kind == "acked" and e.latency_s is not None]
    latencies = sorted(e.latency_s for e in acked if e.latency_s is not None)
    planned = [e.action for e in build.events if e.kind in ("walk", "return", "step_on")]
    relayed = [e.packet.action for e in ran if hasattr(e.packet, "action")]
    return {
        "bridge": {
            "structure": PLAN_STRUCTURES[0],
            "blocks": build.blocks,
            "placed": build.placements_done,
            "events": len(build.events),
            "moves": moves,
            "macros_relayed": len(relayed),
            "macros_match_plan": relayed == planned,
            "acked": status.counts.get("acked", 0),
            "no_macro": status.no_macro,
            "paused": any(e.kind == "paused" for e in events),
            "resumed": any(e.kind == "resumed" for e in events),
            "wall_s": wall_s,
            "time_scale": BRIDGE_TIME_SCALE,
            "sim_min": build.sim_time_s / 60.0,
            "ack_median_s": statistics.median(latencies) if latencies else 0.0,
            "ack_p99_s": latencies[int(0.99 * (len(latencies) - 1))] if latencies else 0.0,
            "ping_median_ms": statistics.median(pings) * 1e3,
            "ping_p99_ms": sorted(pings)[int(0.99 * (len(pings) - 1))] * 1e3,
            "macro_table": len(macros.macros),
            "macros_missing": len(macros.missing),
        }
    }


# -- stage 10: skins ---------------------------------------------------------------------------

SKIN_STRUCTURE: Final[str] = "tiny-house-v1"
"""The structure clad like the Fab 26 tiny house (Figure 5.10)."""
SKIN_FACES: Final[tuple[str, ...]] = ("+x", "-x", "+y", "-y", "+z")
SKIN_T_SNAP_N: Final[tuple[float, ...]] = (40.0, 10.0)
CLAD_BUILD_STRUCTURE: Final[str] = "simple-bench"
"""The structure the twin builds bare and clad: one robot walks the ground beside its legs,
where the wall panels go."""


def skins_stage(client: Client, out: Path) -> dict[str, Any]:
    """The tiny house planned (search), clad by the planner's ``skin`` procedure for that
    order, and analysed bare and clad at a fresh and a worn T_snap."""
    t0 = time.perf_counter()
    voxels = client.call(VOXELISE, VoxeliseRequest(structure=SKIN_STRUCTURE))
    plan = client.run_job(
        PLAN,
        PlanRequest(target=voxels.grid, name=SKIN_STRUCTURE, strategy="search"),
        timeout_s=PLAN_JOB_TIMEOUT_S,
    )
    t_plan = time.perf_counter()
    skin = client.call(SKIN, SkinRequest(structure=plan.structure, faces=list(SKIN_FACES)))
    t_skin = time.perf_counter()
    document = codec.encode(plan.structure, codec.JSON).decode()
    structure = StructureInput(document=document, format="lattice")
    verdicts = []
    for t_snap_n in SKIN_T_SNAP_N:
        settings = SolveSettings(t_snap_n=t_snap_n)
        bare = client.call(ANALYSE, AnalyseRequest(structure=structure, settings=settings))
        clad = client.call(
            ANALYSE, AnalyseRequest(structure=structure, loads=skin.loads, settings=settings)
        )
        verdicts.append(
            {"t_snap_n": t_snap_n, "bare": len(bare.failing), "clad": len(clad.failing)}
        )
    cells = np.asarray(plan.structure.grid.cells, dtype=np.int64)
    modules = {m: sum(p.module == m for p in skin.layout.panels) for m in ("2x2", "2x1")}
    contact_sheet(
        [
            (cells, f"{SKIN_STRUCTURE}: {len(cells)} voxels"),
            (
                cells,
                f"clad: {modules['2x2']} 2x2 (teal), {modules['2x1']} 2x1 (orange)",
                clad_colours(cells, skin.layout.panels),
            ),
        ],
        columns=2,
        tile_px=(640, 480),
    ).save(out / "skins.png", "PNG")
    steps = [s.kind for s in skin.steps]
    twin = _clad_build(client)
    return {
        "skins": {
            "twin": twin,
            "structure": SKIN_STRUCTURE,
            "voxels": len(cells),
            "blocks": len(plan.structure.blocks),
            "panels": len(skin.layout.panels),
            "modules": modules,
            "bare": sum(len(v) for v in skin.layout.bare.values()),
            "panel_kg": skin.panel_mass_kg,
            "voxel_kg": len(cells) * CELL_MASS_KG,
            "interleaved": sum(
                1 for a, b in itertools.pairwise(steps) if a == "panel" and b == "block"
            ),
            "verdicts": verdicts,
            "plan_s": t_plan - t0,
            "skin_ms": (t_skin - t_plan) * 1e3,
        }
    }


def _clad_build(client: Client) -> dict[str, Any]:
    """``CLAD_BUILD_STRUCTURE`` built by the twin bare and with its skin: placements, moves,
    panels set and late, and the stances the bare build's robot took where a panel of the
    clad build stood by then."""
    name = CLAD_BUILD_STRUCTURE
    voxels = client.call(VOXELISE, VoxeliseRequest(structure=name))
    plan = client.run_job(
        PLAN, PlanRequest(target=voxels.grid, name=name, strategy="search"), PLAN_JOB_TIMEOUT_S
    )
    skin = client.call(SKIN, SkinRequest(structure=plan.structure, faces=list(SKIN_FACES)))
    blocks = plan.structure.blocks
    bare = client.run_job(BUILD, BuildRequest(name=name, blocks=blocks), PLAN_JOB_TIMEOUT_S)
    clad = client.run_job(
        BUILD, BuildRequest(name=name, blocks=blocks, skin=skin.layout), PLAN_JOB_TIMEOUT_S
    )
    up = [
        (t, {tuple(c) for c in volume_cells(p)})
        for p, t in zip(skin.layout.panels, clad.panels_set_s, strict=True)
        if t >= 0
    ]

    def in_panels(events: list[RobotEvent]) -> int:
        return sum(
            1
            for e in events
            if any(
                (i, j, s // HALF_VOXELS_PER_VOXEL) in cells
                for t, cells in up
                if t <= e.time_s
                for f in e.stance.feet
                for i, j, _ in f.stripe_cells()
                for s in range(f.h_half_voxels, f.h_half_voxels + STANCE_HEADROOM_HALF_VOXELS)
            )
        )

    late: dict[str, int] = {}
    for line in clad.panels_late:
        why = line.split(": ", 1)[1].split(":")[0]
        late[why] = late.get(why, 0) + 1
    return {
        "structure": name,
        "panels": len(skin.layout.panels),
        "set_in_build": sum(0 <= t < clad.sim_time_s for t in clad.panels_set_s),
        "set_after": sum(t >= clad.sim_time_s for t in clad.panels_set_s),
        "late": late,
        "placed": [bare.placements_done, clad.placements_done],
        "planned": clad.placements_planned,
        "moves": [bare.total_moves, clad.total_moves],
        "stances_in_panels": [in_panels(bare.events), in_panels(clad.events)],
    }


# -- stage 9: the studio page -----------------------------------------------------------------

STUDIO_STRUCTURE: Final[str] = "cantilever-half"
"""The structure the studio stage clicks through: its greedy layout fails blocks at 40 N and
the search plans it in seconds."""
STUDIO_PAGE_TIMEOUT_S: Final[float] = 60.0
STUDIO_ACTION_TIMEOUT_S: Final[float] = 120.0
STUDIO_PLAY_MOVES_PER_S: Final[float] = 120.0


def studio_stage(client: Client, out: Path) -> dict[str, Any]:
    """The studio page (``latticetwin studio``) in headless Chromium, its buttons clicked: one
    screenshot per stage. Without Chromium (and no root to apt-install it) the stage says so."""
    from services.studio import Studio, StudioState  # viser loads with the studio only

    binary = find_chromium()
    if binary is None:
        return {"studio": {"skipped": "no Chromium (apt-get install chromium, as root)"}}
    folder = out / "studio"
    folder.mkdir(parents=True, exist_ok=True)
    studio = Studio(client, structure=STUDIO_STRUCTURE, plan_timeout_s=PLAN_JOB_TIMEOUT_S)
    shots: list[dict[str, str]] = []
    t0 = time.perf_counter()

    def until(ready: Any, what: str, timeout_s: float = STUDIO_ACTION_TIMEOUT_S) -> StudioState:
        def done() -> bool:
            state = studio.state
            if state.error:
                raise RuntimeError(f"the studio stage failed at {what}: {state.error}")
            return bool(ready(state)) and not state.busy

        _wait(done, timeout_s, f"the studio: {what}")
        return studio.state

    try:
        with tempfile.TemporaryDirectory() as profile, Browser(binary, Path(profile)) as page:

            def shot(name: str, caption: str) -> None:
                page_screenshot(page, folder / name)
                shots.append({"picture": f"studio/{name}", "caption": caption})

            page.navigate(studio.url)
            page.wait_for(
                "[...document.querySelectorAll('button')]"
                ".some(b => b.textContent.trim() === 'Load')",
                STUDIO_PAGE_TIMEOUT_S,
            )
            page.click_button("Load")
            state = until(lambda s: s.stage == "loaded", "load")
            shot("1-loaded.png", f"{state.structure} voxelised: {state.n_cells} cells")
            page.click_button("Analyse")
            state = until(lambda s: s.stage == "analysed", "analyse")
            shot("2-verdict.png", f"greedy layout: {state.message.split(': ', 1)[-1]}")
            page.click_button("Add supports")
            state = until(lambda s: s.support_voxels > 0, "supports")
            shot(
                "3-supports.png",
                f"{state.support_voxels} support voxels by a tree: {state.failing} blocks fail",
            )
            page.click_button("Plan")
            state = until(lambda s: s.stage == "planned", "plan")
            planned = state.message
            studio.set_speed(STUDIO_PLAY_MOVES_PER_S)
            page.click_button("Play")
            steps = state.n_steps
            until(lambda s: s.step >= steps // 2, "half the build")
            page.click_button("Pause")
            state = until(lambda s: not s.playing, "pause")
            shot("4-building.png", f"paused at move {state.step} of {steps}: {state.placed} "
                 f"of {state.n_blocks} blocks")  # fmt: skip
            page.click_button("Play")
            state = until(lambda s: s.step == steps and not s.playing, "the build's end")
            shot("5-built.png", f"{planned.split('; press')[0]}: all {state.placed} placed")
            page.click_button("Duplicate")
            until(lambda s: s.copies == 2, "a second copy")
            page.click_button("Turn 90°")
            until(lambda _: studio.poses[1].yaw_quarter_turns == 1, "the copy's turn")
            page.click_button("Build village")
            state = until(lambda s: s.timeline == "fleet", "the village build")
            village = state.message
            studio.set_speed(4 * STUDIO_PLAY_MOVES_PER_S)
            page.click_button("Play")
            state = until(lambda s: s.step == s.n_steps and not s.playing, "the village's end")
            shot("6-village.png", village.split("; press")[0] + " (a colour per robot)")
            requests = list(page.requests)
    finally:
        studio.stop()
    return {
        "studio": {
            "structure": STUDIO_STRUCTURE,
            "shots": shots,
            "requests": len(requests),
            "non_local": non_local_requests(requests),
            "wall_s": time.perf_counter() - t0,
        }
    }


# -- the run ------------------------------------------------------------------------------


def run_demo(out: Path, progress: bool = True) -> dict[str, Any]:
    """Run the demo and write ``out/report.html``; returns the summary it also saves as JSON."""
    out.mkdir(parents=True, exist_ok=True)
    data = out / "data"  # the demo's own job stores and model registry, fresh every run
    shutil.rmtree(data, ignore_errors=True)
    site = Site(
        name="demo",
        listen=(f"tcp/127.0.0.1:{free_loopback_port()}",),
        log_dir=out / "logs",
        data_dir=data,
    )
    bar = tqdm(total=12, desc="demo", unit="stage", file=sys.stderr, disable=not progress)
    t_start = time.perf_counter()
    bar.set_postfix_str("starting the site")
    summary: dict[str, Any] = {"site": site.name, "report": str(out / "report.html")}
    with site:
        bar.update(1)
        with connect(site=site.name, endpoint=site.endpoint, timeout_s=120) as client:
            bar.set_postfix_str("voxelise")
            summary.update(voxelise_stage(client, out))
            bar.update(1)
            bar.set_postfix_str("stability")
            summary.update(stability_stage(client, out))
            bar.update(1)
            bar.set_postfix_str("patterns")
            summary.update(pattern_stage(client, out))
            bar.update(1)
            bar.set_postfix_str("sequences")
            summary.update(plan_stage(client, out))
            bar.update(1)
            bar.set_postfix_str("evolution")
            summary.update(evolve_stage(client, out))
            bar.update(1)
            bar.set_postfix_str("twin")
            summary.update(twin_stage(client, out))
            bar.update(1)
            bar.set_postfix_str("fleet")
            summary.update(fleet_stage(client, out))
            bar.update(1)
            bar.set_postfix_str("bridge")
            summary.update(bridge_stage(client, out))
            bar.update(1)
            bar.set_postfix_str("skins")
            summary.update(skins_stage(client, out))
            bar.update(1)
            bar.set_postfix_str("studio")
            summary.update(studio_stage(client, out))
            bar.update(1)
            requests = 0.0
            for service in (
                "voxeliser", "stability", "planner", "evolver", "twin", "fleet", "bridge"
            ):  # fmt: skip
                about = client.call(info(service), Empty())
                requests += _scrape_requests(about.metrics_port) if about.metrics_port else 0.0
            summary["requests_counted"] = requests
        bar.set_postfix_str("stopping the site")
    bar.update(1)
    bar.close()
    summary["seconds"] = time.perf_counter() - t_start
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    _write_report(out / "report.html", summary)
    return summary


def _table(header: list[str], rows: list[list[Any]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def _write_report(path: Path, summary: dict[str, Any]) -> None:
    runs = _table(
        ["input", "what", "cells", "grid", "triangles", "voxelise ms", "round trip ms"],
        [
            [
                r["name"],
                r["what"],
                r["n_cells"],
                "x".join(map(str, r["shape"])),
                r["n_triangles"],
                f"{r['voxelise_s'] * 1e3:.1f}",
                f"{r['round_trip_s'] * 1e3:.1f}",
            ]
            for r in summary["runs"]
        ],
    )
    figures = "".join(
        f"<figure><img src='{html.escape(r['picture'])}' width='640'>"
        f"<figcaption>{html.escape(r['name'])}: {r['n_cells']} cells"
        + "".join(f"<br>warning: {html.escape(w)}" for w in r["warnings"])
        + "</figcaption></figure>"
        for r in summary["runs"]
    )
    suite = _table(
        ["structure", "table", "ours", "error", "shape"],
        [
            [s["title"], s["voxels_table"], s["voxels"], f"{s['error']:+.1%}", s["description"]]
            for s in summary["structures"]
        ],
    )
    sweep = _table(
        ["T_snap (N)", "robot on top step", "failing blocks", "solve ms"],
        [
            [
                f"{r['t_snap_n']:g}",
                "yes" if r["loaded"] else "no",
                f"{r['failing']} of 6",
                f"{r['solve_ms']:.1f}",
            ]
            for r in summary["staircase"]
        ],
    )
    lego = _table(
        ["StableLego structure", "authors' label", "ours", "agrees"],
        [
            [r["name"], r["label"], r["ours"], "yes" if r["agrees"] else "NO"]
            for r in summary["stablelego"]
        ],
    )
    fe_table = _table(
        [
            "state",
            "FE max displacement (mm)",
            "peak von Mises (MPa)",
            "bearing (MPa)",
            "FE",
            "force balance",
        ],
        [
            [
                "robot on top step" if r["loaded"] else "bare",
                f"{r['max_displacement_mm']:.3f}",
                f"{r['peak_von_mises_mpa']:.4f}",
                f"{r['bearing_mpa']:.2f}",
                "within bearing" if r["within_bearing"] else "over bearing",
                f"{r['balance_failing']} of {r['blocks']} fail",
            ]
            for r in summary["fe"]
        ],
    )
    agree = sum(r["agrees"] for r in summary["stablelego"])
    support_table = _table(
        ["supports", "support voxels", "% of structure", "iterations", "unstable voxels after"],
        [
            [
                r["mode"],
                r["support_voxels"],
                f"{r['fraction']:.1%}",
                r["iterations"],
                r["unstable_voxels"],
            ]
            for r in summary["supports"]
        ],
    )
    patterns = _table(
        [
            "strategy",
            "blocks",
            "untileable cells",
            "aligned joints",
            "pattern s",
            "unstable voxels (40 N)",
        ],
        [
            [
                r["strategy"],
                r["blocks"],
                r["untileable"],
                r["aligned_joints"],
                f"{r['pattern_s']:.2f}",
                f"{r['unstable_voxels']} of {r['voxels']}",
            ]
            for r in summary["patterns"]
        ],
    )
    plans = _table(
        [
            "structure",
            "strategy",
            "coverage",
            "unstable voxels",
            "buildable",
            "blocks",
            "stagger",
            "patches",
            "env steps",
            "legal / step (median, p90)",
            "plan s",
            "certify s",
            "patch sequences from",
        ],
        [
            [
                r["name"],
                r["strategy"],
                f"{r['coverage']:.1%}",
                r["unstable_voxels"],
                "yes" if r["buildable"] else f"NO ({r['cause']})",
                r["blocks"],
                f"{r['stagger_fraction']:.0%}",
                f"{r['patches']} ({r['unique_patches']} unique)",
                r["env_steps"],
                f"{r['legal_median']:g}, {r['legal_p90']:g}",
                f"{r['plan_s']:.1f}",
                f"{r['certify_s']:.1f}",
                ", ".join(sorted({p["stop"] for p in r["per_patch"]})),
            ]
            for r in summary["plans"]
        ],
    )
    plan_figures = "".join(
        f"<figure><img src='{html.escape(r['picture'])}' width='960'><figcaption>"
        f"{html.escape(r['name'])}, {html.escape(r['strategy'])}</figcaption></figure>"
        for r in summary["plans"]
    )
    t = summary["twin"]
    f = summary["fleet"]
    fleet_table = _table(
        ["copy", "placed", "climb plates", "moves", "done at (sim min)", "failed"],
        [
            [c["copy"], f"{c['placed']} of {c['planned']}", c["plates"], c["moves"],
             f"{c['finish_min']:.0f}", c["failed"]]
            for c in f["copies"]
        ],
    )  # fmt: skip
    evolutions = _table(
        [
            "structure",
            "outcome",
            "violations",
            "voxels raw / grown / used",
            "coverage of the original",
            "unstable voxels",
            "blocks",
            "detect+grow s",
            "probes s",
            "plan s",
        ],
        [
            [
                r["name"],
                r["outcome"],
                ", ".join(r["violations"]) or "none",
                f"{r['voxels_raw']} / {r['voxels_grown']} / {r['voxels_used']}",
                f"{r['coverage']:.1%}",
                r["unstable_voxels"],
                r["blocks"],
                f"{r['detect_grow_s']:.2f}",
                f"{r['probe_s']:.1f}",
                f"{r['plan_s']:.1f}",
            ]
            for r in summary["evolutions"]
        ],
    )
    evolve_figures = "".join(
        f"<figure><img src='{html.escape(r['picture'])}' width='960'><figcaption>"
        f"{html.escape(r['name'])}</figcaption></figure>"
        for r in summary["evolutions"]
    )
    path.write_text(
        "<!doctype html><meta charset='utf-8'><title>LatticeTwin demo</title>"
        "<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto}"
        "td,th{padding:4px 10px;border-bottom:1px solid #ddd}</style>"
        "<h1>LatticeTwin demo</h1>"
        f"<p>A local site <code>{html.escape(summary['site'])}</code> on loopback; every "
        "result below came back over a Zenoh query. The services counted "
        f"{summary['requests_counted']:.0f} requests on their /metrics. "
        f"Whole run: {summary['seconds']:.1f} s.</p>"
        f"<h2>Voxelise (§2.1.1)</h2>{runs}{figures}"
        "<h2>Benchmark structures (Table D.3)</h2>"
        "<p>Generated meshes, voxelised through the bus, against the table's voxel counts.</p>"
        f"{suite}<img src='structures.png' width='960'>"
        "<h2>Stability (§3.1): the staircase of Figures 3.6 and 3.7</h2>"
        f"<p>{html.escape(STAIRCASE_TEXT)} Colour is the per-block score of Algorithm 2, green "
        "to red; magenta: no admissible force assignment. The thesis reports 5, 2, 0, 0 "
        "failing blocks bare and 4 with the robot at 40 N.</p>"
        f"{sweep}<img src='staircase.png' width='960'>"
        "<h2>The FE cross-check (§3.1.1, Figure 3.2)</h2>"
        "<p>The same staircase as one bonded solid (incompatible-mode hexahedra, E = 0.2 GPa, "
        "nu = 0.36, rho = 137 kg/m^3), each cell coloured by its largest displacement, green to "
        "red on one scale for both states, beside the force balance at 40 N. The continuum "
        "stays millimetres and far below the bearing strength where the force balance fails "
        "blocks: its joints never part. The thesis's Figure 3.2 scale tops at 0.413 mm.</p>"
        f"{fe_table}<img src='staircase-fe.png' width='960'>"
        f"<h2>StableLego's labelled structures, LEGO model: {agree} of "
        f"{len(summary['stablelego'])}</h2>{lego}"
        f"<h2>Patterns (§3.2.2): {html.escape(DEFAULT_STRUCTURE)}, greedy layer by layer against "
        f"the staggered MIP, and supports (§3.2.1) under the greedy layout</h2>{patterns}"
        f"{support_table}<img src='patterns.png' width='960'>"
        "<h2>Sequences (§3.3): build orders in which every prefix stands</h2>"
        "<p>Each order comes from the planner's <code>plan</code> job: the masked MaskablePPO "
        "policy (rl, Table B.1, warm-started from the cantilever) or the depth-first search on "
        "the same placement table and mask; the buildability checker then replays it and the "
        "stability service certifies every prefix with the robot standing where it places. "
        "Orange: the newest block of each stage. Where a patch's sequence came from: "
        "<i>complete</i>, the trained policy's own deterministic rollout (or the search's "
        "complete build); <i>sampled</i>, a training episode of the policy that built the "
        "whole patch (every placement drawn under the mask); <i>guided</i>, a search the "
        "policy ordered after training stopped short; <i>search</i>, the search's own order.</p>"
        f"{plans}{plan_figures}"
        "<h2>Target evolution (§3.4): detect, probe, grow, build</h2>"
        "<p>The <code>evolve</code> job runs the validators of §3.4.1, probes the target with "
        "a capped search plan, grows it by Algorithm 1 on the planner's patches when the probe "
        "fails, and offers the growth to the planner as scaffold; coverage is graded on the "
        "original. Blue: the original; orange: growth offered; teal: growth the build uses.</p>"
        f"{evolutions}{evolve_figures}"
        "<h2>The twin (Chapter 4): catalog, clips, a stance path</h2>"
        f"<p>{t['actions']} locomotion actions (Table 4.1's 61 and switchLeg) and "
        f"{t['placement_families']} placement families; {t['clips']} clips of 22 IK keyframes "
        f"({t['clips_failed']} failed), compiled in {t['compile_s']:.1f} s and cached by the "
        f"model's hash; validation {t['runs_passed']} of {t['runs']} runs (both parities, four "
        f"facings, random offsets), worst keyframe {t['worst_error_mm']:.4f} mm, "
        f"{t['branch_jumps']} elbow-branch jumps. Stance A* up {t['courses']} one-voxel "
        f"courses in one search: {html.escape(t['path_status'])}, {t['path_moves']} moves, "
        f"{t['path_expanded']} nodes, {t['path_ms']:.0f} ms. Teal: the foot stripes of every "
        "stance along the path.</p><img src='twin-path.png' width='800'>"
        f"<p>The build job: a {t['cube']}³ cube of 2x2 blocks by one robot from its stock pad "
        f"(climb plates raise the pad course by course): {t['cube_placed']} of "
        f"{t['cube_blocks']} blocks placed, {t['cube_failed']} failed, {t['cube_moves']} moves "
        f"at 9 s each, {t['cube_sim_min']:.0f} min simulated, planned in "
        f"{t['cube_plan_s']:.1f} s; {t['cube_events']} robot states played on the robots' "
        "event key. The thesis's 4³ cube: 18 placements, 2 min 22 s (its clock does not "
        "charge 9 s for every walking move).</p><img src='twin-build.png' width='960'>"
        f"<h2>The fleet (§5.1): a village of {len(f['copies'])} cantilevers, "
        f"{f['robots']} robots, one clock</h2>"
        "<p>The fleet's <code>build</code> job lays the scene out (each copy moved and turned "
        "on the lattice, robots named <code>structure:robot</code>), gives every block to the "
        "robot of the nearest stock stripe, releases the courses tier by tier, and has the "
        "twin plan each robot's cycle; touching blocks keep the certified order and no two "
        f"robots stand in one column at once ({f['conflicts']} cycles deferred). In parallel "
        f"the village takes {f['parallel_min']:.0f} simulated min, one robot at a time per "
        f"structure {f['sequential_min']:.0f} min; {f['cycles']} cycles planned in "
        f"{f['wall_s']:.1f} s.</p>{fleet_table}"
        "<img src='fleet-village.png' width='960'>"
        f"{_cost_html(f)}"
        "<h2>The hardware link (§5.3.2, §5.3.3): the cantilever through the bridge</h2>"
        f"<p>{_bridge_text(summary['bridge'])}</p>"
        "<h2>Skins (§5.2.3, Figure 5.10): the tiny house clad</h2>"
        f"{_skins_html(summary['skins'])}"
        "<h2>The studio (§1.4, Chapter 8): the page where the pipeline runs</h2>"
        f"{_studio_html(summary['studio'])}"
    )


def _skins_html(sk: dict[str, Any]) -> str:
    verdicts = ", ".join(
        f"at {v['t_snap_n']:g} N {v['bare']} bare / {v['clad']} clad" for v in sk["verdicts"]
    )
    return (
        f"<p>{html.escape(sk['structure'])} ({sk['voxels']} voxels, {sk['blocks']} blocks, "
        "planned by the search) clad by the planner's <code>skin</code> procedure on its walls "
        f"and tops: {sk['panels']} panels ({sk['modules']['2x2']} 2x2, "
        f"{sk['modules']['2x1']} 2x1), laid only where the build order leaves a moment to "
        f"place them, {sk['bare']} faces left bare, in {sk['skin_ms']:.0f} ms. Each panel goes "
        "in after the blocks that carry it and before a block covers the stance it is placed "
        f"from ({sk['interleaved']} runs of panels between blocks). The panels weigh "
        f"{sk['panel_kg']:.1f} kg on {sk['voxel_kg']:.1f} kg of voxels (12 mm plywood, cut to "
        "half its area: an assumed 3.6 kg/m^2); the force balance, their weight as point loads "
        f"on the cells that carry them, fails {verdicts} blocks.</p>"
        "<img src='skins.png' width='960'>" + _clad_build_html(sk["twin"])
    )


def _clad_build_html(tw: dict[str, Any]) -> str:
    late = ", ".join(f"{n} {html.escape(why)}" for why, n in tw["late"].items()) or "none"
    return (
        f"<p>The twin sees the panels: {html.escape(tw['structure'])} built by one robot "
        f"bare and clad ({tw['panels']} panels). A wall panel is set once its cells stand "
        "and its plate's cell is free, and from then on it is an obstacle nothing stands on "
        f"(the twin has no panel gesture, so panels cost no robot time): {tw['set_in_build']} "
        f"set during the build, {tw['set_after']} top skins after the last block; not reached: "
        f"{late}. Placed bare / clad: {tw['placed'][0]} / {tw['placed'][1]} of {tw['planned']}; "
        f"moves {tw['moves'][0]} / {tw['moves'][1]}. Stances taken inside a panel that stood "
        f"by then: {tw['stances_in_panels'][0]} bare (where the panels go), "
        f"{tw['stances_in_panels'][1]} clad.</p>"
    )


def _studio_html(st: dict[str, Any]) -> str:
    if "skipped" in st:
        return f"<p>Not shown: {html.escape(st['skipped'])}.</p>"
    where = (
        "all to 127.0.0.1"
        if not st["non_local"]
        else "NOT all local: " + html.escape(", ".join(st["non_local"][:5]))
    )
    figures = "".join(
        f"<figure><img src='{html.escape(s['picture'])}' width='640'>"
        f"<figcaption>{html.escape(s['caption'])}</figcaption></figure>"
        for s in st["shots"]
    )
    return (
        "<p><code>latticetwin studio</code> serves this page (viser, bound to 127.0.0.1); here "
        f"headless Chromium clicked through it on {html.escape(st['structure'])} in "
        f"{st['wall_s']:.0f} s: load, analyse (green to magenta, the inspector on the first "
        "failing block), supports, plan, the twin's build played with its robots, and a "
        f"village of two copies, one turned, built by the fleet. The page made "
        f"{st['requests']} requests, {where}.</p>{figures}"
    )


def _cost_html(f: dict[str, Any]) -> str:
    rows = _table(
        ["system", "ours: MILAbots to match", "ours: times cheaper", "thesis: MILAbots",
         "thesis: times cheaper"],
        [[name, n, f"{r:.1f}", n_t, f"{r_t:.0f}"] for name, n, r, n_t, r_t in f["matches"]],
    )  # fmt: skip
    return (
        "<h3>Throughput and cost (§6.5, eqs. 6.1-6.6, Figure 6.10)</h3>"
        f"<p>This village's own moves per cell placed: {f['moves_per_cell']:.2f}, against the "
        f"thesis's 0.525 (worse: our twin charges 9 s for every walking move, pickups and "
        f"returns included), so eq. 6.1 gives {f['rate_mm3_per_min']:.3g} mm³/min against "
        f"the thesis's {f['rate_thesis_mm3_per_min']:.3g}, and eq. 6.6 needs more units to "
        f"match each system, still at a fraction of its price.</p>{rows}"
        f"<img src='{html.escape(f['throughput_picture'])}' width='800'>"
    )


def _bridge_text(b: dict[str, Any]) -> str:
    gestures = ", ".join(f"{html.escape(a)} x{n}" for a, n in sorted(b["no_macro"].items()))
    return (
        f"The planned {html.escape(b['structure'])} ({b['placed']} of {b['blocks']} blocks), "
        f"built by the twin; its {b['moves']} moves relayed by the bridge as macros over a "
        f"WebSocket to the emulated robot, which played each macro's 22 poses at "
        f"{b['time_scale']:g} of the 9 s move time: {b['macros_relayed']} macros run, "
        f"{'exactly the planned sequence' if b['macros_match_plan'] else 'NOT the plan'}, "
        f"{b['acked']} acknowledged by DONE. Paused a third of the way (PAUSED "
        f"{'on the bus' if b['paused'] else 'NOT seen'}) and resumed over the bus (RESUMED "
        f"{'on the bus' if b['resumed'] else 'NOT seen'}). {sum(b['no_macro'].values())} "
        f"pickups and placement gestures reported per action without a macro ({gestures}). "
        f"Wall {b['wall_s']:.1f} s for {b['sim_min']:.0f} simulated minutes. Acknowledgement "
        f"latency from arrival at the bridge, queue included: median {b['ack_median_s']:.2f} s, "
        f"p99 {b['ack_p99_s']:.2f} s; one debug command at a time, the send call to its DONE "
        f"on the bus: median {b['ping_median_ms']:.1f} ms, p99 {b['ping_p99_ms']:.1f} ms. "
        f"The macro table: {b['macro_table']} macros generated from the validated clip library, "
        f"{b['macros_missing']} variants without one."
    )


def summary_text(summary: dict[str, Any]) -> str:
    """The demo's result as a few lines for the terminal."""
    lines = [f"{'input':<16} {'cells':>6} {'voxelise ms':>12} {'round trip ms':>14}"]
    lines += [
        f"{r['name']:<16} {r['n_cells']:>6} {r['voxelise_s'] * 1e3:>12.1f} "
        f"{r['round_trip_s'] * 1e3:>14.1f}"
        for r in summary["runs"]
    ]
    worst = max(summary["structures"], key=lambda s: abs(s["error"]))
    lines.append(
        f"{len(summary['structures'])} benchmark structures voxelised; largest deviation from "
        f"Table D.3: {worst['name']} {worst['error']:+.1%}"
    )
    bare = ", ".join(
        f"{r['t_snap_n']:g} N: {r['failing']}" for r in summary["staircase"] if not r["loaded"]
    )
    loaded = ", ".join(
        f"{r['t_snap_n']:g} N: {r['failing']}" for r in summary["staircase"] if r["loaded"]
    )
    lines.append(f"staircase failing blocks, bare: {bare}; robot on top: {loaded}")
    fe = ", ".join(
        f"{'robot' if r['loaded'] else 'bare'} {r['max_displacement_mm']:.2f} mm / "
        f"{r['peak_von_mises_mpa']:.3f} MPa (force balance: {r['balance_failing']} fail)"
        for r in summary["fe"]
    )
    lines.append(f"staircase FE cross-check: {fe}")
    agree = sum(r["agrees"] for r in summary["stablelego"])
    lines.append(f"StableLego labels matched: {agree} of {len(summary['stablelego'])}")
    lines.append(
        f"{DEFAULT_STRUCTURE} patterns, unstable voxels at 40 N: "
        + ", ".join(f"{r['strategy']} {r['unstable_voxels']}" for r in summary["patterns"])
        + "; supports under greedy: "
        + ", ".join(f"{r['mode']} {r['support_voxels']} voxels" for r in summary["supports"])
    )
    lines += [
        f"plan {r['name']} ({r['strategy']}): coverage {r['coverage']:.1%}, "
        f"{r['unstable_voxels']} unstable voxels, "
        f"{'buildable' if r['buildable'] else 'NOT buildable: ' + str(r['cause'])}, "
        f"{r['blocks']} blocks, {r['env_steps']} env steps, {r['wall_s']:.1f} s"
        for r in summary["plans"]
    ]
    lines += [
        f"evolve {r['name']}: {r['outcome']}, voxels {r['voxels_raw']} -> {r['voxels_grown']} "
        f"-> {r['voxels_used']}, coverage {r['coverage']:.1%}, {r['unstable_voxels']} unstable "
        f"voxels, {r['wall_s']:.1f} s"
        for r in summary["evolutions"]
    ]
    t = summary["twin"]
    lines.append(
        f"twin: {t['clips']} clips ({t['clips_failed']} failed), validation {t['runs_passed']} of "
        f"{t['runs']} runs, worst {t['worst_error_mm']:.4f} mm; staircase path {t['path_status']}, "
        f"{t['path_moves']} moves, {t['path_expanded']} nodes; {t['cube']}^3 cube "
        f"{t['cube_placed']} of {t['cube_blocks']} placed, {t['cube_moves']} moves"
    )
    f = summary["fleet"]
    lines.append(
        f"fleet: {len(f['copies'])} copies of {f['structure']} by {f['robots']} robots, "
        + ", ".join(f"{c['copy']} {c['placed']} of {c['planned']}" for c in f["copies"])
        + f"; {f['parallel_min']:.0f} min in parallel, {f['sequential_min']:.0f} min one at a "
        f"time, {f['conflicts']} deferred"
    )
    b = summary["bridge"]
    lines.append(
        f"bridge: {b['structure']} {b['macros_relayed']} of {b['moves']} moves relayed as macros "
        f"({'the planned sequence' if b['macros_match_plan'] else 'NOT the plan'}), {b['acked']} "
        f"acked, {sum(b['no_macro'].values())} gestures without a macro, paused/resumed "
        f"{b['paused']}/{b['resumed']}; ping median {b['ping_median_ms']:.1f} ms"
    )
    sk = summary["skins"]
    lines.append(
        f"skins: {sk['structure']} {sk['panels']} panels ({sk['modules']['2x2']} 2x2, "
        f"{sk['modules']['2x1']} 2x1), {sk['bare']} bare faces, {sk['panel_kg']:.1f} kg; "
        "failing bare/clad "
        + ", ".join(f"{v['t_snap_n']:g} N {v['bare']}/{v['clad']}" for v in sk["verdicts"])
        + f"; twin {sk['twin']['structure']} clad: {sk['twin']['set_in_build']} panels set in "
        f"the build, stances inside panels bare/clad {sk['twin']['stances_in_panels'][0]}/"
        f"{sk['twin']['stances_in_panels'][1]}"
    )
    st = summary["studio"]
    lines.append(
        f"studio: skipped ({st['skipped']})"
        if "skipped" in st
        else f"studio: {len(st['shots'])} screenshots in {st['wall_s']:.0f} s, "
        f"{st['requests']} page requests, {len(st['non_local'])} not to 127.0.0.1"
    )
    lines.append(f"whole run {summary['seconds']:.1f} s; report: {summary['report']}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m deploy.demo", description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="report folder")
    args = parser.parse_args()
    print(summary_text(run_demo(args.out)))


if __name__ == "__main__":
    main()
