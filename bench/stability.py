"""Stability oracle bench: cold solves, growth by one block, and certifying every prefix.

Structures are running-bond walls (two cells thick, 2x4 blocks) and slabs (2x4x2 blocks) of
100 to 10,000 voxels built from ``proto.catalog`` (``services.stability.examples``), each
listed course by course, which is also its build order. For each: the cold ``analyse`` (model
build and HiGHS dual simplex, seconds) and LP size; up to ``--certify-max`` voxels, ``certify``
of every prefix, with the median and p95 milliseconds to add one block (rows, columns, stance
bounds, warm solve) and the total. Then the targets of the brief (note §9), held or not.

Run: ``.venv/bin/python bench/stability.py [--max-voxels N] [--certify-max N]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import numpy as np

from services.planner.patterns import blocks_of as pattern_blocks
from services.planner.patterns import greedy_layers
from services.stability.certify import certify
from services.stability.equilibrium import analyse
from services.stability.examples import running_bond, voxels
from services.stability.types import Block
from services.voxeliser.structures import STRUCTURES as STRUCTURE_SPECS
from services.voxeliser.structures import structure_mesh
from services.voxeliser.voxelise import voxelise

STRUCTURES: Final[tuple[tuple[str, Callable[[], list[Block]]], ...]] = (
    ("wall 2x4", lambda: running_bond(12, 2, 4)),
    ("slab 2x4x2", lambda: running_bond(10, 10, 1, "2x4x2")),
    ("wall 2x4", lambda: running_bond(40, 2, 4)),
    ("slab 2x4x2", lambda: running_bond(20, 10, 2, "2x4x2")),
    ("wall 2x4", lambda: running_bond(50, 2, 10)),
    ("slab 2x4", lambda: running_bond(20, 10, 5)),
    ("slab 2x4x2", lambda: running_bond(30, 10, 5, "2x4x2")),
    ("slab 2x4", lambda: running_bond(30, 10, 10)),
    ("slab 2x4x2", lambda: running_bond(50, 20, 5, "2x4x2")),
    ("slab 2x4", lambda: running_bond(50, 20, 10)),
)
"""Bench structures, about 100, 200, 400, 1,000, 3,000 and 10,000 voxels."""


@dataclass(frozen=True)
class Target:
    """One budget of the brief: ``what`` at about ``voxels`` voxels must be <= ``limit``."""

    what: str
    voxels: int
    limit: float
    unit: str


TARGETS: Final[tuple[Target, ...]] = (
    Target("cold solve", 1_000, 0.3, "s"),
    Target("cold solve", 3_000, 1.5, "s"),
    Target("cold solve", 10_000, 15.0, "s"),
    Target("add one block, median", 1_000, 5.0, "ms"),
    Target("certify every prefix", 3_000, 10.0, "s"),
)


@dataclass
class Row:
    name: str
    voxels: int
    blocks: int
    rows: int
    cols: int
    nonzeros: int
    build_s: float
    solve_s: float
    cold_s: float
    iterations: int
    add_median_ms: float | None = None
    add_p95_ms: float | None = None
    certify_s: float | None = None
    fallbacks: int | None = None


def bench_one(name: str, blocks: list[Block], certify_max: int) -> Row:
    t0 = time.perf_counter()
    report = analyse(blocks)
    cold_s = time.perf_counter() - t0
    row = Row(
        name,
        voxels(blocks),
        len(blocks),
        report.lp.rows,
        report.lp.cols,
        report.lp.nonzeros,
        report.build_s,
        report.solve_s,
        cold_s,
        report.iterations,
    )
    if row.voxels <= certify_max:
        t0 = time.perf_counter()
        cert = certify(blocks)
        row.certify_s = time.perf_counter() - t0
        add_ms = np.array([(s.update_s + s.solve_s) * 1e3 for s in cert.steps[1:]])
        row.add_median_ms = float(np.median(add_ms))
        row.add_p95_ms = float(np.percentile(add_ms, 95))
        row.fallbacks = cert.cold_fallbacks
        if cert.all_stand != report.stable:
            raise RuntimeError(f"{name}: certify and analyse disagree on the final state")
    return row


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def print_table(rows: list[Row]) -> None:
    print(
        f"{'structure':<12} {'voxels':>6} {'blocks':>6} {'rows':>7} {'cols':>7} {'nnz':>8} "
        f"{'build s':>8} {'solve s':>8} {'cold s':>8} {'iters':>6} "
        f"{'add med ms':>10} {'add p95 ms':>10} {'certify s':>9} {'fallbk':>6}"
    )
    for r in rows:
        print(
            f"{r.name:<12} {r.voxels:>6} {r.blocks:>6} {r.rows:>7} {r.cols:>7} {r.nonzeros:>8} "
            f"{r.build_s:>8.3f} {r.solve_s:>8.3f} {r.cold_s:>8.3f} {r.iterations:>6} "
            f"{_fmt(r.add_median_ms, '10.2f')} {_fmt(r.add_p95_ms, '10.2f')} "
            f"{_fmt(r.certify_s, '9.2f')} {_fmt(r.fallbacks and float(r.fallbacks), '6.0f')}"
        )


def _measure(target: Target, rows: list[Row]) -> tuple[Row, float] | None:
    """The worst value among the largest bench structures near the target's size."""
    near = [r for r in rows if r.voxels <= 1.1 * target.voxels]
    if target.what == "cold solve":
        pick = [(r, r.cold_s) for r in near]
    elif target.what.startswith("add one block"):
        pick = [(r, r.add_median_ms) for r in near if r.add_median_ms is not None]
    else:
        pick = [(r, r.certify_s) for r in near if r.certify_s is not None]
    pick = [(r, v) for r, v in pick if v is not None and r.voxels >= 0.8 * target.voxels]
    if not pick:
        return None
    size = max(r.voxels for r, _ in pick)
    row, value = max((p for p in pick if p[0].voxels == size), key=lambda p: p[1])
    return row, float(value)


def print_targets(rows: list[Row]) -> None:
    print()
    for target in TARGETS:
        found = _measure(target, rows)
        label = f"{target.what} at {target.voxels:,} voxels <= {target.limit:g} {target.unit}"
        if found is None:
            print(f"  {label}: not measured")
            continue
        row, value = found
        verdict = "holds" if value <= target.limit else "MISSED"
        print(f"  {label}: {value:.3f} {target.unit} ({row.name}, {row.voxels} voxels) {verdict}")


def patterned_structures(certify_max: int) -> None:
    """Table D.3's structures tiled by the planner's greedy layer-by-layer pattern: the block
    layouts the oracle meets in practice (about 8 voxels a block). Cold analyse for all;
    certify every prefix up to ``certify_max`` voxels, with the add-a-block median and p95."""
    print("Table D.3 structures, greedy layer-by-layer blocks (cold analyse; certify):")
    print(
        f"{'structure':<16}{'voxels':>7}{'blocks':>7}{'rows':>7}{'cols':>8}{'cold s':>8}"
        f"{'failing':>8}{'certify s':>10}{'add med ms':>11}{'add p95 ms':>11}"
    )
    for spec in STRUCTURE_SPECS:
        cells = voxelise(structure_mesh(spec.name)).cells.astype(np.int64)
        layout = greedy_layers(cells)
        blocks = [Block(f"{i}:{name}", c) for i, (name, c) in enumerate(pattern_blocks(layout))]
        t0 = time.perf_counter()
        report = analyse(blocks)
        cold_s = time.perf_counter() - t0
        certify_s, med, p95 = "-", "-", "-"
        if len(cells) <= certify_max:
            t0 = time.perf_counter()
            steps = certify(blocks).steps
            certify_s = f"{time.perf_counter() - t0:.2f}"
            adds = np.array([step.solve_s for step in steps]) * 1e3
            med, p95 = f"{np.median(adds):.1f}", f"{np.percentile(adds, 95):.1f}"
        print(
            f"{spec.name:<16}{len(cells):>7}{len(blocks):>7}{report.lp.rows:>7}"
            f"{report.lp.cols:>8}{cold_s:>8.2f}{len(report.failing):>8}{certify_s:>10}"
            f"{med:>11}{p95:>11}",
            flush=True,
        )


def benchmark_structures(max_voxels: int, agreement_max: int) -> None:
    """Table D.3's structures with every voxel its own one-cell block, layer by layer.

    Until block patterns exist (the patterns issue) this is how a benchmark structure reaches
    the oracle: the worst case for the LP (one block per voxel, no lateral ties, so spans and
    overhangs fail and the solve has to localise the residual). Up to ``agreement_max`` voxels,
    certify every prefix and check each against a cold solve.
    """
    print("Table D.3 structures as one-cell blocks (cold analyse; certify every prefix):")
    print(
        f"{'structure':<16}{'voxels':>7}{'rows':>8}{'cols':>8}{'nnz':>9}{'cold s':>8}"
        f"{'failing':>8}{'certify s':>10}{'prefixes agree':>16}"
    )
    for spec in STRUCTURE_SPECS:
        cells = voxelise(structure_mesh(spec.name)).cells.astype(np.int64)
        if len(cells) > max_voxels:
            print(f"{spec.name:<16}{len(cells):>7}  skipped (over --structures-max)")
            continue
        order = np.lexsort((cells[:, 1], cells[:, 0], cells[:, 2]))
        blocks = [Block(f"v{i}", cells[i : i + 1]) for i in order]
        t0 = time.perf_counter()
        report = analyse(blocks)
        cold_s = time.perf_counter() - t0
        certify_s, agree = "-", "-"
        if len(cells) <= agreement_max:
            t0 = time.perf_counter()
            steps = certify(blocks).steps
            certify_s = f"{time.perf_counter() - t0:.2f}"
            same = sum(
                step.stable == analyse(blocks[: i + 1]).stable for i, step in enumerate(steps)
            )
            agree = f"{same}/{len(steps)}"
        lp = report.lp
        print(
            f"{spec.name:<16}{len(cells):>7}{lp.rows:>8}{lp.cols:>8}{lp.nonzeros:>9}"
            f"{cold_s:>8.2f}{len(report.failing):>8}{certify_s:>10}{agree:>16}",
            flush=True,
        )


def main(max_voxels: int, certify_max: int) -> None:
    rows = []
    for name, build in STRUCTURES:
        blocks = build()
        if voxels(blocks) > max_voxels:
            continue
        rows.append(bench_one(name, blocks, certify_max))
        print(f"  measured {name}, {rows[-1].voxels} voxels", flush=True)
    print()
    print_table(rows)
    print_targets(rows)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-voxels", type=int, default=10_000)
    parser.add_argument("--certify-max", type=int, default=3_200)
    parser.add_argument(
        "--structures-max",
        type=int,
        default=3_000,
        help="largest Table D.3 structure to run (10,000 runs all; minutes)",
    )
    parser.add_argument(
        "--agreement-max",
        type=int,
        default=900,
        help="largest structure whose every prefix is checked cold",
    )
    args = parser.parse_args()
    main(args.max_voxels, args.certify_max)
    print()
    patterned_structures(args.certify_max)
    print()
    benchmark_structures(args.structures_max, args.agreement_max)
