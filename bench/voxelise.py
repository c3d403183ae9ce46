"""Benchmark the voxeliser on the shared real meshes and the Table D.3 structures.

Run ``.venv/bin/python bench/voxelise.py`` from the repository root (``--json`` for machine-
readable output, ``--runs N`` for the number of timed runs). For each mesh in
``<repo>/../shared/meshes`` at its MANIFEST.md scale, and each benchmark structure when
``services.voxeliser.structures`` is importable, it prints the triangle count, the occupied
cells, the load time (one run), prepare and voxelise times (median of the timed runs, after
loading) and the share of cells on which the three axes disagree. A synthetic sphere of about
10,000 cells stands in for the largest structures. The target is voxelise < 0.1 s for each.
"""

from __future__ import annotations

import argparse
import importlib
import json
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from proto.lattice import PITCH_M
from services.voxeliser.mesh import TriangleMesh
from services.voxeliser.meshio import load_mesh, prepare
from services.voxeliser.voxelise import voxelise

REPO_ROOT = Path(__file__).resolve().parents[1]
MESHES_DIR = REPO_ROOT.parent / "shared" / "meshes"
TARGET_S = 0.1
SPHERE_CELLS = 10_000


@dataclass
class Row:
    """One benchmarked mesh; times in seconds."""

    name: str
    kind: str
    triangles: int
    grid: str
    cells: int
    expected_cells: int | None
    load_s: float | None
    prepare_s: float
    voxelise_s: float
    disagreement: float
    per_axis: tuple[int, int, int]


def manifest_scales(meshes_dir: Path) -> dict[str, float]:
    """File name -> scale, from the ``scale`` column of MANIFEST.md's table."""
    rows = [
        [cell.strip() for cell in line.strip().strip("|").split("|")]
        for line in (meshes_dir / "MANIFEST.md").read_text(encoding="utf-8").splitlines()
        if line.startswith("|")
    ]
    header = next(row for row in rows if row[0] == "file")
    file_col, scale_col = header.index("file"), header.index("scale")
    return {
        row[file_col].strip("`"): float(row[scale_col]) for row in rows if row[0].startswith("`")
    }


def median_time(call: Callable[[], object], runs: int) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def bench(
    name: str,
    kind: str,
    load: Callable[[], TriangleMesh],
    runs: int,
    expected: int | None = None,
    time_load: bool = True,
) -> Row:
    start = time.perf_counter()
    mesh = load()
    load_s = time.perf_counter() - start if time_load else None
    prepared = prepare(mesh)
    prepare_s = median_time(lambda: prepare(mesh), runs)
    result = voxelise(prepared.mesh)
    voxelise_s = median_time(lambda: voxelise(prepared.mesh), runs)
    nx, ny, nz = result.shape
    return Row(
        name=name,
        kind=kind,
        triangles=mesh.n_triangles,
        grid=f"{nx}x{ny}x{nz}",
        cells=result.n_cells,
        expected_cells=expected,
        load_s=load_s,
        prepare_s=prepare_s,
        voxelise_s=voxelise_s,
        disagreement=result.disagreement_fraction,
        per_axis=result.per_axis_counts,
    )


def sphere_mesh() -> TriangleMesh:
    """An icosphere with the volume of SPHERE_CELLS cells."""
    radius = (SPHERE_CELLS * PITCH_M**3 * 3.0 / (4.0 * np.pi)) ** (1.0 / 3.0)
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    return TriangleMesh(
        vertices_m=np.asarray(sphere.vertices, dtype=np.float64),
        faces=np.asarray(sphere.faces, dtype=np.int64),
    )


def collect(runs: int) -> tuple[list[Row], list[str]]:
    rows: list[Row] = []
    notes: list[str] = []
    if (MESHES_DIR / "MANIFEST.md").is_file():
        for file_name, scale in manifest_scales(MESHES_DIR).items():
            path = MESHES_DIR / file_name
            rows.append(bench(path.stem, "mesh", partial(load_mesh, path, scale=scale), runs))
    else:
        notes.append(f"shared meshes not found at {MESHES_DIR}: skipped")
    try:
        structures: Any = importlib.import_module("services.voxeliser.structures")
    except ModuleNotFoundError as exc:
        if exc.name != "services.voxeliser.structures":
            raise
        notes.append("services.voxeliser.structures does not exist yet: structures skipped")
    else:
        for spec in structures.STRUCTURES:
            rows.append(
                bench(
                    spec.name,
                    "structure",
                    partial(structures.structure_mesh, spec.name),
                    runs,
                    expected=int(spec.voxels_table),
                    time_load=False,
                )
            )
    rows.append(bench("sphere_10k", "synthetic", sphere_mesh, runs, time_load=False))
    return rows, notes


def print_table(rows: list[Row], notes: list[str], runs: int) -> None:
    def ms(seconds: float | None) -> str:
        return "-" if seconds is None else f"{seconds * 1e3:.1f}"

    header = (
        f"{'name':24} {'kind':9} {'tris':>6} {'grid':>10} {'cells':>6} {'table':>6} "
        f"{'load ms':>8} {'prep ms':>8} {'vox ms':>7} {'disagree':>8}  per-axis x/y/z"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        table = "-" if r.expected_cells is None else str(r.expected_cells)
        axes = "/".join(str(n) for n in r.per_axis)
        print(
            f"{r.name:24} {r.kind:9} {r.triangles:>6} {r.grid:>10} {r.cells:>6} {table:>6} "
            f"{ms(r.load_s):>8} {ms(r.prepare_s):>8} {ms(r.voxelise_s):>7} "
            f"{r.disagreement:>8.1%}  {axes}"
        )
    for note in notes:
        print(f"note: {note}")
    worst = max(rows, key=lambda r: r.voxelise_s)
    worst_both = max(rows, key=lambda r: r.prepare_s + r.voxelise_s)
    verdict = "holds" if worst.voxelise_s < TARGET_S else "MISSED"
    print(
        f"max voxelise {worst.voxelise_s * 1e3:.1f} ms ({worst.name}); "
        f"max prepare + voxelise {(worst_both.prepare_s + worst_both.voxelise_s) * 1e3:.1f} ms "
        f"({worst_both.name}); median of {runs} runs; target < {TARGET_S * 1e3:.0f} ms: {verdict}"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--runs", type=int, default=5, help="timed runs per mesh (median)")
    args = parser.parse_args(argv)
    rows, notes = collect(args.runs)
    worst = max(r.voxelise_s for r in rows)
    if args.json:
        payload = {
            "pitch_m": PITCH_M,
            "runs": args.runs,
            "target_s": TARGET_S,
            "max_voxelise_s": worst,
            "target_holds": worst < TARGET_S,
            "notes": notes,
            "rows": [asdict(r) for r in rows],
        }
        json.dump(payload, sys.stdout, indent=2)
        print()
    else:
        print_table(rows, notes, args.runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
