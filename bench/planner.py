"""Sequence-planner benchmark (§6.2, Figs. 6.3-6.6): the eight-structure suite, rl and search.

For each structure of the suite of §6.2.1 it prints the patches (total, unique), the action
funnel of Fig. 6.3 (conceivable, in bounds, on target, legal per step: median and p90), env
steps, training seconds, coverage, unstable voxels, blocks and stagger fraction, for ``rl``
(several seeds) and ``search``, then the suite totals, the mask's cost per step and the
training throughput. Every build order is replayed by the buildability checker with every
prefix certified by the force balance under the robot's weight. ``rl`` patches warm-start from
the cantilever policy, trained once first (its time printed on its own), as the ``plan`` job
does (§3.3.4's warm-start curriculum); ``--no-warm-start`` trains every patch from scratch.

    .venv/bin/python bench/planner.py                 # both strategies, seeds 0 1 2
    .venv/bin/python bench/planner.py --strategy search
    .venv/bin/python bench/planner.py --structures cantilever-half simple-bench --seeds 0
    .venv/bin/python bench/planner.py --throughput-only    # env steps/s in training, per seed
    .venv/bin/python bench/planner.py --strategy rl --concurrent  # the suite's plans at once

By default the structures are planned one after another, each plan's patches spread over the
workers; ``--concurrent`` plans all of a seed's structures at once on the same workers (as a
planner service does when eight plan jobs arrive together), so no worker waits behind
another structure's largest patch. Patches of a plan are queued largest first.

The thesis's figures (Apple M2, 8 cores): suite 12.8 min over 32 patches, cantilever 3.7 s,
median patch 1,024 steps / 5.2 s, median 5 legal placements per step, p90 <= 18.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from proto.planner import PLAN_SUITE
from proto.voxeliser import VoxeliseRequest
from services.planner.buildability import CertifyOutcome, Stance
from services.planner.executors import LocalExecutor
from services.planner.handlers import warm_start_checkpoint
from services.planner.learn import TrainSettings, train_patch
from services.planner.patches import decompose
from services.planner.plan import PlanOutcome, PlanSettings, plan_target
from services.planner.registry import ModelRegistry
from services.planner.search import search_plan
from services.planner.state import BuildState, workspace
from services.stability.certify import certify
from services.stability.equilibrium import analyse
from services.stability.types import Block, RobotStance
from services.voxeliser.handlers import handle_voxelise

SUITE = PLAN_SUITE
"""The eight structures of §6.2.1, Table D.3's names."""


def cells_of(name: str) -> NDArray[np.int64]:
    reply = handle_voxelise(VoxeliseRequest(structure=name))
    return np.asarray(reply.grid.cells, dtype=np.int64)


def oracle(
    blocks: Sequence[tuple[str, NDArray[np.int64]]], stances: Sequence[Sequence[Stance]]
) -> CertifyOutcome:
    """The force balance of §3.1 on every prefix, in this process."""
    report = certify(
        [Block(b, c) for b, c in blocks],
        [[RobotStance(feet_cells=s.feet_cells, mass_kg=s.mass_kg) for s in st] for st in stances],
    )
    return CertifyOutcome(
        report.all_stand,
        report.first_failing_step,
        tuple(v.block_id for v in report.first_failing),
        report.total_s,
        tuple(v.step for v in report.steps if not v.stable),
    )


def judge(
    blocks: Sequence[tuple[str, NDArray[np.int64]]], stances: Sequence[Stance]
) -> tuple[bool, tuple[str, ...]]:
    """One state's force balance, in this process."""
    report = analyse(
        [Block(b, c) for b, c in blocks],
        [RobotStance(feet_cells=s.feet_cells, mass_kg=s.mass_kg) for s in stances],
    )
    return report.stable, tuple(v.block_id for v in report.blocks if v.status != "stable")


_FORCE_BALANCE = threading.Lock()
"""One force balance at a time in this process: concurrent plans certify in turn."""

print_lock = threading.Lock()


def locked_oracle(
    blocks: Sequence[tuple[str, NDArray[np.int64]]], stances: Sequence[Sequence[Stance]]
) -> CertifyOutcome:
    with _FORCE_BALANCE:
        return oracle(blocks, stances)


def locked_judge(
    blocks: Sequence[tuple[str, NDArray[np.int64]]], stances: Sequence[Stance]
) -> tuple[bool, tuple[str, ...]]:
    with _FORCE_BALANCE:
        return judge(blocks, stances)


def mask_cost_us(name: str, cells: NDArray[np.int64]) -> list[float]:
    """Microseconds of one full mask evaluation at every step of each patch's search build."""
    out: list[float] = []
    for p in decompose(cells).patches:
        if not p.unique:
            continue
        ws = workspace(p.required, p.allowed, p.floor)
        rows = search_plan(ws).placements
        state = BuildState(ws)
        state.legal()  # compiled already; warm the caches
        for r in rows:
            t0 = time.perf_counter()
            state.legal()
            out.append((time.perf_counter() - t0) * 1e6)
            state.place(r)
    return out


def row(
    name: str, strategy: str, seed: int | None, out: PlanOutcome, wall_s: float
) -> dict[str, Any]:
    dec = out.decomposition
    unique = [out.plans[u] for u in dec.unique_ids if u in out.plans]
    counts = out.legal_counts()
    funnel = [p.funnel for p in unique]
    report = out.report
    return {
        "structure": name,
        "strategy": strategy,
        "seed": seed,
        "voxels": out.voxels_required,
        "patches": len(dec.patches),
        "unique": len(dec.unique_ids),
        "conceivable": sum(f.conceivable for f in funnel),
        "in_bounds": sum(f.in_bounds for f in funnel),
        "on_target": sum(f.on_target for f in funnel),
        "legal_median": float(np.median(counts)) if counts else 0.0,
        "legal_p90": float(np.percentile(counts, 90)) if counts else 0.0,
        "windows": len({p.window for p in dec.patches}),
        "solves": len(out.solves),
        "env_steps": sum(p.env_steps for p in out.solves),
        "train_s": sum(p.train_s for p in out.solves),
        "nodes": sum(p.nodes for p in out.solves),
        "plan_s": out.plan_s,
        "certify_s": out.certify_s,
        "wall_s": wall_s,
        "coverage": out.coverage,
        "buildable": bool(report is not None and report.buildable and out.coverage >= 1.0),
        "cause": None if report is None else report.cause,
        "unstable_voxels": out.unstable_voxels,
        "blocks": len(out.steps),
        "stagger_fraction": out.stagger_fraction,
        "patch_steps": [p.env_steps for p in out.solves],
        "patch_stops": [p.stop for p in unique],
        "patch_s": [p.solve_s for p in out.solves],
        "spare_steps": sum(p.env_steps for p in out.speculative),
        "spare_s": sum(p.solve_s for p in out.speculative),
    }


def print_table(rows: list[dict[str, Any]]) -> None:
    head = (
        f"{'structure':16} {'strat':6} {'seed':>4} {'vox':>5} {'win':>3} {'patch':>5} {'uniq':>4} "
        f"{'conceiv':>7} {'in_bnd':>7} {'on_tgt':>6} {'leg50':>5} {'leg90':>5} {'steps':>6} "
        f"{'train_s':>7} {'wall_s':>7} "
        f"{'cover':>6} {'unst':>4} {'ok':>3} {'blocks':>6} {'stag':>5}"
    )
    print(head)
    for r in rows:
        print(
            f"{r['structure']:16} {r['strategy']:6} {'' if r['seed'] is None else r['seed']:>4} "
            f"{r['voxels']:>5} {r['windows']:>3} {r['patches']:>5} {r['unique']:>4} "
            f"{r['conceivable']:>7} {r['in_bounds']:>7} {r['on_target']:>6} "
            f"{r['legal_median']:>5.0f} {r['legal_p90']:>5.0f} {r['env_steps']:>6} "
            f"{r['train_s']:>7.1f} {r['wall_s']:>7.1f} {r['coverage']:>6.3f} "
            f"{r['unstable_voxels']:>4} {'yes' if r['buildable'] else 'NO':>3} {r['blocks']:>6} "
            f"{r['stagger_fraction']:>5.2f}"
        )


def plan_one(
    name: str,
    *,
    cells: dict[str, NDArray[np.int64]],
    strategy: str,
    seed: int | None,
    settings: PlanSettings,
    executor: LocalExecutor,
) -> dict[str, Any]:
    """Plan one structure of the suite and print its row as soon as it is done."""
    t0 = time.perf_counter()
    out = plan_target(cells[name], settings, executor, locked_oracle, judge=locked_judge)
    r = row(name, strategy, seed, out, time.perf_counter() - t0)
    with print_lock:
        print_table([r])
        sys.stdout.flush()
    return r


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--structures", nargs="*", default=list(SUITE))
    parser.add_argument("--strategy", choices=["rl", "search", "both"], default="both")
    parser.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    parser.add_argument("--workers", type=int, default=2, help="patch processes")
    parser.add_argument("--json", type=Path, default=None, help="also write every row here")
    parser.add_argument(
        "--patch-time-limit",
        type=float,
        default=None,
        help="cap on one patch's training, s (default: none, as the thesis; a capped patch "
        "hands over to the policy-guided search)",
    )
    parser.add_argument(
        "--no-warm-start",
        action="store_true",
        help="train every patch from scratch (default: warm-start from the cantilever policy, "
        "as the plan job does, §3.3.4 and §3.4.2)",
    )
    parser.add_argument(
        "--no-spares",
        action="store_true",
        help="rl: no spares (default: while a window's bands train, an idle worker trains the "
        "window whole, used only if a band does not plan)",
    )
    parser.add_argument(
        "--concurrent",
        action="store_true",
        help="plan every structure of a seed at once on the shared workers (the suite's wall "
        "is then the time until the last one is planned)",
    )
    parser.add_argument(
        "--throughput-only",
        action="store_true",
        help="print only the training throughput on the field notes' box (one run per seed)",
    )
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if args.throughput_only:
        throughput(args.seeds)
        return 0
    cells = {n: cells_of(n) for n in args.structures}
    rows: list[dict[str, Any]] = []
    strategies = ["search", "rl"] if args.strategy == "both" else [args.strategy]
    with (
        LocalExecutor(args.workers) as executor,
        tempfile.TemporaryDirectory(prefix="lt-bench-models-") as models,
        ModelRegistry(Path(models)) as registry,
    ):
        warm: bytes | None = None
        if "rl" in strategies and not args.no_warm_start:
            t0 = time.perf_counter()
            warm = warm_start_checkpoint(registry, TrainSettings(), executor)
            print(f"warm-start cantilever policy trained in {time.perf_counter() - t0:.1f} s")
        for strategy in strategies:
            seeds: list[int | None] = list(args.seeds) if strategy == "rl" else [None]
            for seed in seeds:
                t_suite = time.perf_counter()
                settings = PlanSettings(
                    strategy=strategy,  # type: ignore[arg-type]
                    seed=seed or 0,
                    train=TrainSettings(time_limit_s=args.patch_time_limit),
                    warm_start=warm if strategy == "rl" else None,
                    spares=not args.no_spares,
                )

                run = functools.partial(
                    plan_one, cells=cells, strategy=strategy, seed=seed, settings=settings,
                    executor=executor,
                )  # fmt: skip
                if args.concurrent:
                    with ThreadPoolExecutor(len(args.structures)) as plans:
                        rows += list(plans.map(run, args.structures))
                else:
                    rows += [run(name) for name in args.structures]
                suite_s = time.perf_counter() - t_suite
                rows.append(
                    {
                        "structure": "SUITE",
                        "strategy": strategy,
                        "seed": seed,
                        "suite_s": suite_s,
                        "concurrent": args.concurrent,
                    }
                )
                how = "structures at once" if args.concurrent else "one structure after another"
                print(f"-- suite total, {strategy}, seed {seed}: {suite_s:.1f} s wall ({how})\n")
    body = [r for r in rows if r["structure"] != "SUITE"]
    print("\n== all runs")
    print_table(body)
    for strategy in strategies:
        totals = [
            r["suite_s"] for r in rows if r["structure"] == "SUITE" and r["strategy"] == strategy
        ]
        ok = [r for r in body if r["strategy"] == strategy]
        print(
            f"{strategy}: suite wall s per run {', '.join(f'{t:.1f}' for t in totals)} "
            f"(median {statistics.median(totals):.1f}); "
            f"{sum(r['buildable'] for r in ok)} of {len(ok)} structure runs buildable at 100 % "
            f"coverage with no unstable voxel"
        )
    rl = [r for r in body if r["strategy"] == "rl"]
    if rl:
        steps = [s for r in rl for s in r["patch_steps"]]
        secs = [s for r in rl for s in r["patch_s"]]
        sps = sum(r["env_steps"] for r in rl) / max(sum(r["train_s"] for r in rl), 1e-9)
        print(
            f"rl per patch: median {statistics.median(steps):.0f} env steps, "
            f"{statistics.median(secs):.1f} s; worst {max(steps)} steps, {max(secs):.1f} s; "
            f"{sps:.0f} env steps/s in training (evaluations included)"
        )
        print(
            "rl spares (a banded window trained whole on an idle worker, then not needed): "
            f"{sum(r['spare_steps'] for r in rl)} env steps, "
            f"{sum(r['spare_s'] for r in rl):.1f} worker s, not counted above"
        )
        stops: dict[str, int] = {}
        for r in rl:
            for stop in r["patch_stops"]:
                stops[stop] = stops.get(stop, 0) + 1
        print(
            "rl unique patches by what produced their sequence (complete: the policy's own "
            "deterministic rollout; sampled: a training episode; guided: policy-ordered "
            f"search; search: the search's order): {stops}"
        )
    counts = [r["legal_median"] for r in body]
    print(f"legal placements per step, median over structures: {statistics.median(counts):.0f}")
    mask = [t for n in args.structures for t in mask_cost_us(n, cells[n])]
    print(
        f"mask cost per step over every search build: median {np.median(mask):.0f} us, "
        f"p90 {np.percentile(mask, 90):.0f} us, mean {np.mean(mask):.0f} us ({len(mask)} steps)"
    )
    if args.strategy != "search":
        throughput(args.seeds)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


def throughput(seeds: Sequence[int], steps: int = 8192) -> None:
    """Env steps per second inside PPO's learn (evaluations excluded), Table B.1's settings,
    one torch thread, on the field notes' 10x10x5 box, with the suite's patch workers idle."""
    req = np.zeros((16, 16, 16), dtype=bool)
    req[2:12, 3:13, 0:5] = True
    ws = workspace(req)
    rates = []
    for seed in seeds:
        settings = TrainSettings(
            max_total_steps=steps,
            guided_fallback=False,
            eval_every_steps=steps,
            dense_eval_steps=0,
            keep_sampled=False,  # the box's first complete episode would end the run
        )
        result = train_patch(ws, settings, seed)
        rates.append(result.steps_per_s)
    print(
        f"training throughput, 10x10x5 box ({len(ws.table)} placements), {steps} steps per seed: "
        + ", ".join(f"{r:.0f}" for r in rates)
        + f" env steps/s (median {statistics.median(rates):.0f})"
    )


if __name__ == "__main__":
    raise SystemExit(main())
