"""Fleet benchmark (§5.1.2-5.1.3, §6.4 Fig. 6.8): structures and villages built by their fleets.

Each structure is planned by the search planner (certified, as the ``plan`` job does; a
target the mask cannot build as it is, the voxel cart, is evolved first, as the ``evolve``
job does, and built with its supports), then built by the fleet simulation
(``services.fleet.simulate``) with every cycle planned by the twin's ``cycle`` handler in this
process (the service's code path without the bus). Per row:
placements, climb plates, moves, moves per cell, simulated build time in Fig. 6.8's three modes
(sequential ideal, sequential with step-on, the fleet in parallel: §6.4's sequential build over
the fleet size, and beside it the parallel build simulated), the step-on overhead on the
sequential builds (the thesis: 26-37 % at two robots, 10 % at four on the voxel cart),
conflicts deferred, and the wall seconds the simulation took, and under it the step-on moves,
the climb columns' material (Fig. 5.3d's pre-placed pedestals, the climb plates and their
cells, the blocks a dragged column made support). The village row lays several structures
out side by side and compares its parallel time with the slowest of them built alone.
``--drag`` adds, under each row, the same structure with robot 0's column dragged into it by
its own depth (§5.1.2's supports inside structures).

    .venv/bin/python bench/fleet.py                              # the default rows
    .venv/bin/python bench/fleet.py --rows simple-bench:2 voxel-cart:4
    .venv/bin/python bench/fleet.py --village cantilever-half:2 simple-bench:2 --copies 2
    .venv/bin/python bench/fleet.py --cube-village 20   # a cube village, placements per wall s
    .venv/bin/python bench/fleet.py --rows --village --cube-village 625  # only the cube village
    .venv/bin/python bench/fleet.py --check-stances     # every stance checked, as the service does
    .venv/bin/python bench/fleet.py --column plates     # the twin's 2x2 pad instead of Fig. 5.3d's
    .venv/bin/python bench/fleet.py --drag              # and robot 0's column dragged inside

The thesis's target: a 10,000-placement village simulates in under 5 minutes of wall clock.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.evolver import evolve_in_process
from bench.planner import cells_of, judge, oracle
from deploy.plots import throughput_plot
from proto.fleet import ClimbColumnKind, ColumnPlacement, Pose, SceneStructure, VillageScene
from proto.messages import BlockPlacement
from proto.stability import SolveSettings
from services.fleet import cost
from services.fleet.column import column_width
from services.fleet.partition import PAD_CELLS, stock_stripes
from services.fleet.scene import Layout, block_cells, merge_scene
from services.fleet.simulate import FleetResult, StanceJudge, simulate
from services.fleet.stances import stability_service_judge
from services.planner.executors import LocalExecutor
from services.planner.plan import PlanSettings, plan_target
from services.planner.registry import ModelRegistry
from services.stability.handlers import handle_analyse, handle_load_map
from services.twin.handlers import handle_cycle


def thesis_step_on(name: str, robots: int) -> str:
    """The thesis's step-on overhead for this structure and fleet, or "-" where it reports none
    (§6.4: "26-37 % at two robots and 10 % at four robots on the voxel cart"; the voxel cart is
    its only four-robot build, Table D.3, and it reports no two-robot cart)."""
    if name == "voxel-cart":
        return "10 %" if robots == 4 else "-"
    return "26-37 %" if robots == 2 else "-"


GAP_CELLS = 6

MAX_POSES = 64
"""Copies one scene structure may hold (``proto.fleet.SceneStructure.poses``)."""


def planned_blocks(name: str) -> tuple[list[BlockPlacement], float, str]:
    """The structure planned by the search planner, every prefix certified (as ``plan``); a
    target the plan does not cover is evolved (as ``evolve``: grown with supports until it
    builds) and its evolved plan used. The blocks, the coverage of the target, and how."""
    cells = cells_of(name)
    with LocalExecutor(1) as executor:
        out = plan_target(cells, PlanSettings(strategy="search"), executor, oracle, judge=judge)
        if out.coverage >= 1.0:
            steps = [(s.block_name, s.yaw, s.anchor) for s in out.steps]
            return _placements(steps), out.coverage, "planned"
        with (
            tempfile.TemporaryDirectory(prefix="lt-bench-models-") as models,
            ModelRegistry(Path(models)) as registry,
        ):
            grown = evolve_in_process(cells, "search", 0, executor, registry)
    blocks = list(grown.plan.structure.blocks)
    how = (
        f"planned to {out.coverage:.1%}, so evolved: {len(grown.original)} voxels grown to "
        f"{len(grown.required) + len(grown.scaffold)}, {grown.used} used"
    )
    return blocks, grown.coverage, how


def _placements(steps: Sequence[tuple[str, int, Sequence[int]]]) -> list[BlockPlacement]:
    return [
        BlockPlacement(block=name, yaw_quarter_turns=yaw,
                       anchor=(int(anchor[0]), int(anchor[1]), int(anchor[2])))
        for name, yaw, anchor in steps
    ]  # fmt: skip


def dragged_column(
    blocks: Sequence[BlockPlacement], robots: int, kind: ClimbColumnKind
) -> ColumnPlacement:
    """Robot 0's column moved from its stock stripe into the structure by its own depth."""
    s = stock_stripes(blocks, robots, width=column_width(kind))[0]
    step = {
        "-x": (PAD_CELLS, 0),
        "+x": (-PAD_CELLS, 0),
        "-y": (0, PAD_CELLS),
        "+y": (0, -PAD_CELLS),
    }
    di, dj = step[s.face]
    return ColumnPlacement(robot=0, origin_cells=(s.pad_i + di, s.pad_j + dj), face=s.face)


def scene_of(
    entries: Sequence[tuple[str, list[BlockPlacement], int]],
    copies: int | Sequence[int],
    kind: ClimbColumnKind = "pedestal",
    drag: bool = False,
) -> Layout:
    """Structures side by side along +x (each ``copies`` times, or entry n ``copies[n]``
    times), GAP_CELLS apart, their columns of ``kind``, robot 0's dragged inside if ``drag``."""
    structures: list[SceneStructure] = []
    x = 0
    counts = [copies] * len(entries) if isinstance(copies, int) else list(copies)
    for (name, blocks, robots), n_copies in zip(entries, counts, strict=True):
        every = np.concatenate([block_cells(b) for b in blocks])
        width = int(every[:, 0].max() - every[:, 0].min()) + 1
        poses = []
        for _ in range(n_copies):
            poses.append(Pose(offset_cells=(x, 0)))
            x += width + GAP_CELLS
        columns = [dragged_column(blocks, robots, kind)] if drag else []
        entry = SceneStructure(
            id=name[:32], name=name, blocks=blocks, robots=robots, poses=poses,
            climb_column=kind, columns=columns,
        )  # fmt: skip
        structures.append(entry)
    return merge_scene(VillageScene(name="bench", structures=structures))


def stability_in_process() -> StanceJudge:
    """The fleet service's stance check over the stability service's handlers, in-process."""
    return stability_service_judge(handle_load_map, handle_analyse, SolveSettings())


def run(
    layout: Layout, real: bool, sequential: bool, judge: StanceJudge | None = None
) -> FleetResult:
    return simulate(layout, handle_cycle, real_mode=real, sequential=sequential, judge=judge)


def hms(s: float) -> str:
    h, rem = divmod(round(s), 3600)
    m, sec = divmod(rem, 60)
    return f"{h} h {m:02d} min" if h else f"{m} min {sec:02d} s"


def row(
    label: str, layout: Layout, robots: int, judge: StanceJudge | None, thesis: str = "-"
) -> tuple[int, int]:
    """One row of the table; returns (moves, cells placed) of its parallel build (moves per
    cell over the structure cells placed, not the target's: a partial build is not cheap).
    The step-on overhead is §6.4's: the sequential build with step-on over the sequential
    ideal one, minus one ("both overheads are measured for sequential execution, with one
    robot moving at a time"). Two parallel figures: Fig. 6.8's (§6.4: "it divides the
    sequential build by the fleet size and carries none of the coordination overhead"), and
    the fleet simulated working simultaneously, every coordination wait paid."""
    t0 = time.perf_counter()
    ideal = run(layout, False, True, judge)
    step_on = run(layout, True, True, judge)
    parallel = run(layout, False, False, judge)
    wall = time.perf_counter() - t0
    placed = parallel.placements
    planned = sum(s.placements_planned for s in parallel.structures)
    plates = sum(s.supports for s in parallel.structures)
    moves = sum(s.moves for s in parallel.structures)
    cells = max(sum(len(e.cells) for e in parallel.events if e.kind != "support"), 1)
    overhead = 100.0 * (step_on.sim_time_s / ideal.sim_time_s - 1.0) if ideal.sim_time_s else 0.0
    divided = hms(ideal.sim_time_s / robots) if robots else "-"
    print(
        f"{label:<28} {placed:>5}/{planned:<5} {plates:>4} {moves:>6} {moves / cells:>6.2f} "
        f"{hms(ideal.sim_time_s):>12} {hms(step_on.sim_time_s):>12} {divided:>12} "
        f"{hms(parallel.sim_time_s):>12} {overhead:>6.1f} % [{thesis:>8}] "
        f"{parallel.conflicts:>5} {wall:>8.1f}",
        flush=True,
    )
    steps = sum(s.step_on_moves for s in step_on.structures)
    print(
        f"{'':<28} step-on: {steps} step-on moves, {step_on.placements} placed with it on "
        f"against {ideal.placements} off"
    )
    rides = sum(s.elevator_half_steps for s in parallel.structures)
    waits = sum(s.elevator_wait_s for s in parallel.structures)
    print(f"{'':<28} elevators: {rides} half-voxel steps, {waits:.0f} s of cycles waiting")
    preplaced = [b for s in parallel.structures for b in s.preplaced]
    plate_cells = sum(len(e.cells) for e in parallel.events if e.kind == "support")
    reclassified = sum(len(s.reclassified) for s in parallel.structures)
    print(
        f"{'':<28} columns: {len(preplaced)} pedestals pre-placed "
        f"({sum(len(block_cells(b)) for b in preplaced)} cells), {plates} climb plates "
        f"({plate_cells} cells), {reclassified} blocks reclassified as support"
    )
    handed = sum(s.handed_on for s in parallel.structures)
    stops = [c for s in parallel.structures for c in s.column_stops]
    print(f"{'':<28} {handed} blocks handed on to another robot, {len(stops)} climb columns "
          "stopped rising")  # fmt: skip
    failed = [f for s in parallel.structures for f in s.failed]
    if failed:
        reasons = Counter(f[2] for f in failed)
        why = "; ".join(f"{n} {r} (e.g. block {next(f[0] for f in failed if f[2] == r)})"
                        for r, n in reasons.most_common())  # fmt: skip
        print(f"{'':<28} {len(failed)} unplaced: {why}")
    return moves, cells


def cost_model(moves: int, cells: int, out: Path) -> None:
    """Eqs. 6.1-6.6 with our moves per cell beside the thesis's, and Figure 6.10 redrawn."""
    mu = moves / cells
    mine = cost.ours(mu)
    v2 = cost.MILABOT_V2
    print(
        f"\n== throughput and cost (eqs. 6.1-6.6): our moves per cell {mu:.2f} over {cells} "
        f"cells [thesis {cost.MOVES_PER_CELL_V2}], at {cost.MOVE_S_V2} s a move"
    )
    print(
        f"  Q_v2 ours {mine.rate_mm3_per_min:.3g} mm^3/min [thesis {v2.rate_mm3_per_min:.3g}]; "
        f"Q_v1 {cost.MILABOT_V1.rate_mm3_per_min:.3g}"
    )
    for system in cost.SYSTEMS:
        n_t, r_t = cost.cost_ratio(system, v2.rate_mm3_per_min, cost.UNIT_COST_V2_USD)
        n_o, r_o = cost.cost_ratio(system, mine.rate_mm3_per_min, cost.UNIT_COST_V2_USD)
        print(
            f"  {system.name:<14} {system.rate_mm3_per_min:.3g} mm^3/min, "
            f"{system.price_usd:,.0f} USD: ours N = {n_o} at {r_o:.1f}x less "
            f"[thesis N = {n_t} at {r_t:.0f}x less]"
        )
    picture = throughput_plot(out / "fleet-throughput.png", mine)
    print(f"  wrote {picture}")


def header() -> None:
    print(
        f"{'structure (robots)':<28} {'placed':>11} {'plat':>4} {'moves':>6} {'mv/cell':>6} "
        f"{'sequential':>12} {'seq+step-on':>12} {'seq/robots':>12} {'simulated':>12} "
        f"{'step-on':>8} "
        f"{'[thesis]':>10} {'confl':>5} {'wall s':>8}"
    )


def cube_village(copies: int, edge: int = 4) -> None:
    """``copies`` solid cubes of 2x2 blocks, one robot each: placements simulated per wall
    second, and the 10,000-placement projection."""
    blocks = [
        BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(i, j, k))
        for k in range(edge)
        for i in range(0, edge, 2)
        for j in range(0, edge, 2)
    ]
    # A scene structure holds at most MAX_POSES copies: more cubes take several structures.
    groups = [min(MAX_POSES, copies - n) for n in range(0, copies, MAX_POSES)]
    names = [f"cube{edge}"] if len(groups) == 1 else [f"cube{edge}-{n}" for n in range(len(groups))]
    layout = scene_of([(name, blocks, 1) for name in names], groups)
    t0 = time.perf_counter()
    result = simulate(layout, handle_cycle)
    wall = time.perf_counter() - t0
    rate = result.placements / wall
    print(
        f"cube village: {copies} x {edge}^3 cubes, {result.placements} placements, "
        f"{result.cycles_planned} cycles in {wall:.1f} s wall ({rate:.1f} placements/s); "
        f"simulated {hms(result.sim_time_s)}; a 10,000-placement village at this rate: "
        f"{10_000 / rate / 60.0:.1f} min (target < 5 min)"
    )


def parse(specs: Sequence[str]) -> list[tuple[str, int]]:
    out = []
    for spec in specs:
        name, _, n = spec.partition(":")
        out.append((name, int(n or 2)))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--rows", nargs="*", default=["simple-bench:2", "voxel-cart:4"])
    ap.add_argument(
        "--village", nargs="*", default=["cantilever-half:2", "simple-bench:2"],
        help="structures of the village row (NAME:ROBOTS)",
    )  # fmt: skip
    ap.add_argument("--copies", type=int, default=2, help="copies of each village structure")
    ap.add_argument("--cube-village", type=int, default=10, help="cubes in the rate row (0: off)")
    ap.add_argument(
        "--check-stances", action="store_true",
        help="check every stance with the stability handlers, as the fleet service does",
    )  # fmt: skip
    ap.add_argument(
        "--column", choices=["pedestal", "plates"], default="pedestal",
        help="climb columns: Fig. 5.3d's pedestal and 2x4x1 plates, or the twin's 2x2 pad",
    )  # fmt: skip
    ap.add_argument(
        "--drag", action="store_true",
        help="add, under each row, the structure with robot 0's column dragged inside it",
    )  # fmt: skip
    ap.add_argument("--out", type=Path, default=Path("out/fleet"), help="figure folder")
    args = ap.parse_args()
    kind: ClimbColumnKind = args.column
    judge = stability_in_process() if args.check_stances else None
    totals = [0, 0]
    cache: dict[str, list[BlockPlacement]] = {}

    def blocks(name: str) -> list[BlockPlacement]:
        if name not in cache:
            t0 = time.perf_counter()
            cache[name], coverage, how = planned_blocks(name)
            print(
                f"  {name}: {len(cache[name])} blocks, coverage {coverage:.1%} ({how}), in "
                f"{time.perf_counter() - t0:.1f} s"
            )
        return cache[name]

    print(
        "== fleet builds (Fig. 6.8's three modes; simulated time, 9.0 s per move; parallel "
        "as Fig. 6.8's sequential / robots, and simulated)"
    )
    header()
    for name, robots in parse(args.rows):
        entry = (name, blocks(name), robots)
        thesis = thesis_step_on(name, robots)
        moves, cells = row(f"{name} ({robots})", scene_of([entry], 1, kind), robots, judge, thesis)
        totals[0] += moves
        totals[1] += cells
        if args.drag:
            layout = scene_of([entry], 1, kind, True)
            row(f"{name} ({robots}) dragged", layout, robots, judge, thesis)
    if args.village:
        entries = [(n, blocks(n), r) for n, r in parse(args.village)]
        layout = scene_of(entries, args.copies, kind)
        label = f"village ({len(layout.structures)} structures)"
        row(label, layout, 0, judge)
        alone = [run(scene_of([e], 1, kind), False, False, judge).sim_time_s for e in entries]
        one_by_one = sum(
            args.copies * run(scene_of([e], 1, kind), False, True, judge).sim_time_s
            for e in entries
        )
        village = run(layout, False, False, judge)
        print(
            f"  village in parallel {hms(village.sim_time_s)} against the slowest structure "
            f"alone {hms(max(alone))}; per structure: "
            + ", ".join(f"{s.copy_id} {hms(s.finish_s)}" for s in village.structures)
        )
        print(
            "  (the row's sequential columns keep the structures side by side, one robot of "
            f"each at a time; every structure one after another, one robot at a time: "
            f"{hms(one_by_one)})"
        )
    if totals[1]:
        cost_model(totals[0], totals[1], args.out)
    if args.cube_village:
        cube_village(args.cube_village)
    return 0


if __name__ == "__main__":
    sys.exit(main())
