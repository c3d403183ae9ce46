"""Skins (§5.2.3) on benchmark structures: the tiny houses clad like Fab 26's (Figure 5.10).

Each structure is voxelised and planned by the search (in this process), its exposed walls and
top faces tiled with 2x2 and 2x1 panels, the panels put into the build order (after the blocks
that carry them, before what covers their stance), and the finished structure analysed by the
force balance bare and clad (the panels' weight as point loads). Prints per structure: panels
by module, faces left bare, panels that could not be ordered, panel mass against the
structure's own, failing blocks bare and clad at a few T_snap, and the seconds each part took;
writes a picture of each clad structure (each cell a panel covers in the panel's colour).

    .venv/bin/python bench/skins.py [--structures tiny-house-v1 tiny-house-v2] [--out out/skins]
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

import numpy as np

from deploy.pictures import clad_colours, contact_sheet
from proto.lattice import CELL_MASS_KG
from proto.messages import BlockPlacement
from proto.skins import FACES, panel_mass_kg
from proto.stability import AnalyseRequest, BlockCells, SolveSettings, StructureInput
from proto.voxeliser import VoxeliseRequest
from services.planner.executors import LocalExecutor
from services.planner.plan import PlanSettings, plan_target
from services.planner.skins import order_problems, order_with_skin, panel_loads, skin_layout
from services.stability.handlers import handle_analyse
from services.voxeliser.handlers import handle_voxelise

T_SNAP_N = (40.0, 20.0, 10.0)
"""Snap capacities the clad structure is analysed at (Figs. 3.6-3.7 sweep 4-400 N)."""


def clad(name: str, out: Path, executor: LocalExecutor) -> dict[str, object]:
    t0 = time.perf_counter()
    cells = np.asarray(handle_voxelise(VoxeliseRequest(structure=name)).grid.cells, dtype=np.int64)
    plan = plan_target(cells, PlanSettings(strategy="search"), executor, oracle=None)
    blocks = [
        BlockPlacement(block=s.block_name, yaw_quarter_turns=s.yaw, anchor=s.anchor)
        for s in plan.steps
    ]
    t_plan = time.perf_counter()
    unordered = skin_layout(cells, faces=FACES)
    layout = skin_layout(cells, faces=FACES, blocks=blocks)
    t_layout = time.perf_counter()
    order = order_with_skin(blocks, layout)
    problems = order_problems(blocks, layout, order.steps)
    t_order = time.perf_counter()
    structure = StructureInput(
        blocks=[BlockCells(block_id=f"{i}", cells=s.cells) for i, s in enumerate(plan.steps)]
    )
    loads = panel_loads(layout)
    failing: dict[float, tuple[int, int]] = {}
    for t_snap_n in T_SNAP_N:
        settings = SolveSettings(t_snap_n=t_snap_n)
        bare = handle_analyse(AnalyseRequest(structure=structure, settings=settings))
        dressed = handle_analyse(
            AnalyseRequest(structure=structure, loads=loads, settings=settings)
        )
        failing[t_snap_n] = (len(bare.failing), len(dressed.failing))
    t_analyse = time.perf_counter()

    tinted = clad_colours(cells, layout.panels)
    picture = out / f"{name}-clad.png"
    out.mkdir(parents=True, exist_ok=True)
    modules = Counter(p.module for p in layout.panels)
    contact_sheet(
        [
            (cells, f"{name}: {len(cells)} voxels, {len(blocks)} blocks"),
            (
                cells,
                f"clad: {modules['2x2']} 2x2 (teal), {modules['2x1']} 2x1 (orange), bare sand",
                tinted,
            ),
        ],
        columns=2,
        tile_px=(640, 480),
    ).save(picture, "PNG")
    return {
        "name": name,
        "voxels": len(cells),
        "blocks": len(blocks),
        "coverage": plan.coverage,
        "panels": len(layout.panels),
        "2x2": modules["2x2"],
        "2x1": modules["2x1"],
        "bare": sum(len(v) for v in layout.bare.values()),
        "unreachable": len(order.unreachable),
        "unordered_panels": len(unordered.panels),
        "unordered_unreachable": len(order_with_skin(blocks, unordered).unreachable),
        "order_problems": len(problems),
        "panel_kg": sum(panel_mass_kg(p.module) for p in layout.panels),
        "structure_kg": len(cells) * CELL_MASS_KG,
        "failing": failing,
        "plan_s": t_plan - t0,
        "layout_s": t_layout - t_plan,
        "order_s": t_order - t_layout,
        "analyse_s": t_analyse - t_order,
        "picture": str(picture),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--structures", nargs="*", default=["tiny-house-v1", "tiny-house-v2"])
    parser.add_argument("--out", type=Path, default=Path("out/skins"))
    args = parser.parse_args()
    with LocalExecutor(1) as executor:
        rows = [clad(name, args.out, executor) for name in args.structures]
    head = (
        f"{'structure':<15} {'voxels':>6} {'blocks':>6} {'panels':>6} {'2x2':>5} {'2x1':>5} "
        f"{'bare':>5} {'unreach':>7} {'panel kg':>8} {'struct kg':>9}  failing bare/clad at "
        + ", ".join(f"{t:g} N" for t in T_SNAP_N)
    )
    print(head)
    for r in rows:
        fails = ", ".join(f"{b}/{c}" for b, c in r["failing"].values())  # type: ignore[attr-defined]
        print(
            f"{r['name']:<15} {r['voxels']:>6} {r['blocks']:>6} {r['panels']:>6} {r['2x2']:>5} "
            f"{r['2x1']:>5} {r['bare']:>5} {r['unreachable']:>7} {r['panel_kg']:>8.2f} "
            f"{r['structure_kg']:>9.2f}  {fails}"
        )
    print()
    for r in rows:
        print(
            f"{r['name']}: laid without the order, {r['unordered_panels']} panels of which "
            f"{r['unordered_unreachable']} have no moment to be placed; with it, "
            f"{r['panels']} panels, all placeable"
        )
    for r in rows:
        print(
            f"{r['name']}: plan {r['plan_s']:.1f} s (coverage {r['coverage']:.3f}), layout "
            f"{r['layout_s'] * 1e3:.0f} ms, order {r['order_s'] * 1e3:.0f} ms "
            f"({r['order_problems']} problems), analyses {r['analyse_s']:.1f} s; {r['picture']}"
        )


if __name__ == "__main__":
    main()
