"""Target-evolution benchmark (§6.3, Table 6.1, Figure 6.7): detect, probe, grow, build.

For each generalisation shape of §6.3 (the ``gen-*`` structures) and each patch of the arche
(the planner's 16^3 patches of Table D.3's arche, each evolved on its own on the ground) it
prints, like Table 6.1: voxels raw -> grown -> used, coverage of the original, blocks, the
rules that fired, detect-and-grow seconds, probe seconds, planning seconds and the whole row.
The planner runs in this process on the code path the ``evolve`` job runs (``handle_plan``,
every prefix certified by the force balance under the robot's weight), warm-started from the
cantilever policy, which is trained once first (its time is printed on its own).

    .venv/bin/python bench/evolver.py                      # rl, every shape and arche patch
    .venv/bin/python bench/evolver.py --strategy search
    .venv/bin/python bench/evolver.py --shapes gen-cantilever-3 gen-tower --no-arche

Table 6.1 (thesis, CPU): 3-overhang cantilever 42 -> 52, 5 s; deck 52 -> 68, 4 s; bridge
240 -> 264, 9 s; tower 5x7x10 350 -> 480, 17 s; detect-and-grow "single-digit to low
double-digit seconds"; 13 of 13 shapes and 7 of 7 arche patches at 100 % coverage.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from proto.lattice import PITCH_M
from proto.messages import VoxelGrid
from proto.planner import PatchesRequest, PlanReply, PlanRequest
from proto.voxeliser import VoxeliseRequest
from services.evolver.evolve import EvolveOutcome, ProbeRole, evolve_target
from services.planner.executors import LocalExecutor
from services.planner.handlers import handle_patches, handle_plan, warm_start_checkpoint
from services.planner.learn import TrainSettings
from services.planner.registry import ModelRegistry
from services.voxeliser.generalisation import SHAPES
from services.voxeliser.handlers import handle_voxelise

sys.path.insert(0, str(Path(__file__).parent))
from planner import judge, oracle


def grid_of(cells: NDArray[np.int64]) -> VoxelGrid:
    order = np.lexsort((cells[:, 2], cells[:, 1], cells[:, 0]))
    return VoxelGrid(
        origin_m=(0.0, 0.0, 0.0),
        pitch_m=PITCH_M,
        shape=tuple(int(v) + 1 for v in cells.max(axis=0)),
        cells=cells[order].astype(np.int32),
    )


def cells_of(name: str) -> NDArray[np.int64]:
    return np.asarray(handle_voxelise(VoxeliseRequest(structure=name)).grid.cells, dtype=np.int64)


def arche_patches() -> list[tuple[str, NDArray[np.int64]]]:
    """The arche's planner patches, each moved to the origin (its own target on the ground)."""
    cells = cells_of("arche")
    out = []
    for box in handle_patches(PatchesRequest(target=grid_of(cells))).patches:
        lo = np.array(box.offset)
        inside = np.all((cells >= lo) & (cells < lo + np.array(box.extent)), axis=1)
        out.append((f"arche-patch-{box.patch_id}", cells[inside] - lo))
    return out


def evolve_in_process(
    cells: NDArray[np.int64], strategy: str, seed: int, executor: LocalExecutor,
    registry: ModelRegistry,
) -> EvolveOutcome:  # fmt: skip
    """Evolve ``cells`` on the code path the ``evolve`` job runs, in this process: the probe
    and the build are ``handle_plan`` (every prefix certified by the force balance under the
    robot's weight), the probe by the search with a 5,000-node budget."""

    def plan(
        required: NDArray[np.int64], scaffold: NDArray[np.int64], role: ProbeRole
    ) -> PlanReply:
        probe = role == "probe"
        request = PlanRequest(
            target=grid_of(required),
            strategy="search" if probe else strategy,  # type: ignore[arg-type]
            scaffold=scaffold.astype(np.int32) if len(scaffold) else None,
            seed=seed,
            **({"node_budget": 5_000} if probe else {}),
        )
        return handle_plan(request, lambda *_a: None, oracle, executor, registry, judge)

    def patches(cells: NDArray[np.int64]) -> list[Any]:
        return list(handle_patches(PatchesRequest(target=grid_of(cells))).patches)

    return evolve_target(cells, plan, patches, reuse_probe=strategy == "search")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--shapes", nargs="*", default=list(SHAPES))
    parser.add_argument("--no-arche", action="store_true", help="skip the arche's patches")
    parser.add_argument(
        "--arche-patches", type=int, nargs="*", default=None, help="only these arche patches"
    )
    parser.add_argument("--strategy", choices=["rl", "search"], default="rl")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2, help="patch processes")
    parser.add_argument("--json", type=Path, default=None, help="also write every row here")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    targets = [(n, cells_of(n)) for n in args.shapes]
    if not args.no_arche:
        targets += [
            (n, c)
            for k, (n, c) in enumerate(arche_patches())
            if args.arche_patches is None or k in args.arche_patches
        ]
    rows: list[dict[str, Any]] = []
    with (
        LocalExecutor(args.workers) as executor,
        tempfile.TemporaryDirectory(prefix="lt-bench-models-") as models,
        ModelRegistry(Path(models)) as registry,
    ):
        if args.strategy == "rl":
            t0 = time.perf_counter()
            warm_start_checkpoint(registry, TrainSettings(), executor)
            print(f"warm-start cantilever policy trained in {time.perf_counter() - t0:.1f} s")

        header = (
            f"{'target':22s} {'raw':>5s} {'grown':>5s} {'used':>5s} {'cover':>6s} {'blocks':>6s} "
            f"{'outcome':>7s} {'grow_s':>7s} {'probe_s':>7s} {'plan_s':>7s} {'row_s':>7s}  rules"
        )
        print(header + "  [what produced the sequence]")
        for name, cells in targets:
            t0 = time.perf_counter()
            out = evolve_in_process(cells, args.strategy, args.seed, executor, registry)
            rows.append(row(name, out, time.perf_counter() - t0))
            print_row(rows[-1])
            sys.stdout.flush()
    summary(rows, args.strategy)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


def row(name: str, out: EvolveOutcome, row_s: float) -> dict[str, Any]:
    return {
        "target": name,
        "raw": len(out.original),
        "grown": len(out.required) + len(out.scaffold),
        "used": out.used,
        "coverage": out.coverage,
        "buildable": out.plan.buildable and out.coverage >= 1.0,
        "unstable_voxels": out.plan.unstable_voxels,
        "blocks": out.plan.blocks,
        "outcome": out.outcome,
        "rules": list(out.violations),
        "growth_rules": sorted({g.rule for g in out.growth}),
        "detect_grow_s": out.detect_grow_s,
        "probe_s": out.probe_s,
        "plan_s": out.plan_s,
        "row_s": row_s,
        "env_steps": out.plan.env_steps,
        "stops": sorted({p.stop for p in out.plan.patches}),
    }


def print_row(r: dict[str, Any]) -> None:
    print(
        f"{r['target']:22s} {r['raw']:5d} {r['grown']:5d} {r['used']:5d} "
        f"{r['coverage']:6.3f} {r['blocks']:6d} {r['outcome']:>7s} {r['detect_grow_s']:7.3f} "
        f"{r['probe_s']:7.1f} {r['plan_s']:7.1f} {r['row_s']:7.1f}  "
        f"{','.join(r['growth_rules']) or '-'}  [{','.join(r['stops'])}]"
    )


def summary(rows: list[dict[str, Any]], strategy: str) -> None:
    shapes = [r for r in rows if not r["target"].startswith("arche-patch")]
    arche = [r for r in rows if r["target"].startswith("arche-patch")]
    for label, group in (("shapes", shapes), ("arche patches", arche)):
        if not group:
            continue
        full = sum(r["buildable"] for r in group)
        as_is = sum(r["outcome"] == "as_is" for r in group)
        print(
            f"{label} ({strategy}): {full} of {len(group)} at 100 % coverage of the original, "
            f"buildable, no unstable voxel; {as_is} built as they are; detect+grow median "
            f"{statistics.median(r['detect_grow_s'] for r in group):.3f} s, max "
            f"{max(r['detect_grow_s'] for r in group):.3f} s; row median "
            f"{statistics.median(r['row_s'] for r in group):.1f} s, max "
            f"{max(r['row_s'] for r in group):.1f} s"
        )


if __name__ == "__main__":
    raise SystemExit(main())
