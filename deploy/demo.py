"""The main job (`make demo`): a local site on loopback, the pipeline on a default structure,
a report with pictures, and a clean stop.

At this stage the pipeline is the voxeliser: the default benchmark structure and one real
mesh from the shared test data go through the bus, and the report shows their cells. Later
stages join here as they land, so the demo always shows the whole system as it is.
"""

from __future__ import annotations

import argparse
import html
import json
import socket
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any, Final

from prometheus_client.parser import text_string_to_metric_families
from tqdm import tqdm

from deploy.cli_voxel import voxelise_summary, write_voxel_outputs
from deploy.pictures import contact_sheet
from deploy.site import Site
from proto.client import connect
from proto.messages import Empty
from proto.procedures import info
from proto.voxeliser import STRUCTURES, VOXELISE, VoxeliseReply, VoxeliseRequest

DEFAULT_STRUCTURE: Final[str] = "simple-bench"
"""The default benchmark structure: the smallest full benchmark of Table D.3."""

DEMO_MESH: Final[str] = "gz_pier.stl"
DEMO_MESH_SCALE: Final[float] = 0.23
"""The shared mesh the demo voxelises, at the scale its manifest gives (about 2,000 cells)."""

REPO_ROOT: Final[Path] = Path(__file__).resolve().parents[1]
SHARED_MESHES: Final[Path] = REPO_ROOT.parent / "shared" / "meshes"


def _free_loopback_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _scrape_requests(port: int) -> float:
    body = urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5).read().decode()
    return sum(
        sample.value
        for family in text_string_to_metric_families(body)
        for sample in family.samples
        if sample.name == "lt_rpc_requests_total"
    )


def run_demo(out: Path, progress: bool = True) -> dict[str, Any]:
    """Run the demo and write ``out/report.html``; returns the summary it also saves as JSON."""
    out.mkdir(parents=True, exist_ok=True)
    site = Site(
        name="demo", listen=(f"tcp/127.0.0.1:{_free_loopback_port()}",), log_dir=out / "logs"
    )
    steps = tqdm(total=5, desc="demo", unit="step", file=sys.stderr, disable=not progress)
    runs: list[dict[str, Any]] = []
    t_start = time.perf_counter()
    steps.set_postfix_str("starting the site")
    with site:
        steps.update(1)
        with connect(site=site.name, endpoint=site.endpoint, timeout_s=120) as client:
            structures = client.call(STRUCTURES, Empty()).structures
            jobs: list[tuple[str, VoxeliseRequest, str]] = [
                (
                    DEFAULT_STRUCTURE,
                    VoxeliseRequest(structure=DEFAULT_STRUCTURE),
                    "benchmark structure (Table D.3)",
                )
            ]
            mesh_path = SHARED_MESHES / DEMO_MESH
            if mesh_path.is_file():
                jobs.append(
                    (
                        mesh_path.stem,
                        VoxeliseRequest(
                            mesh=mesh_path.read_bytes(), file_type="stl", scale=DEMO_MESH_SCALE
                        ),
                        f"shared mesh at scale {DEMO_MESH_SCALE}",
                    )
                )
            for stem, request, what in jobs:
                steps.set_postfix_str(f"voxelising {stem}")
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
                        "load_s": reply.load_s,
                        "round_trip_s": round_trip_s,
                        "warnings": reply.warnings,
                        "picture": Path(files["picture"]).name,
                    }
                )
                steps.update(1)
            steps.set_postfix_str("voxelising the benchmark suite")
            suite = [
                (s, client.call(VOXELISE, VoxeliseRequest(structure=s.name))) for s in structures
            ]
            contact_sheet(
                [
                    (r.grid.cells, f"{s.name}: {r.n_cells} (table {s.voxels_table})")
                    for s, r in suite
                ]
            ).save(out / "structures.png", format="PNG", optimize=True)
            about = client.call(info("voxeliser"), Empty())
            requests = _scrape_requests(about.metrics_port) if about.metrics_port else 0.0
            steps.update(1)
        steps.set_postfix_str("stopping the site")
    steps.update(1)
    steps.close()
    summary: dict[str, Any] = {
        "site": site.name,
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
        "voxeliser_requests_counted": requests,
        "seconds": time.perf_counter() - t_start,
        "report": str(out / "report.html"),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    _write_report(out / "report.html", summary)
    return summary


def _write_report(path: Path, summary: dict[str, Any]) -> None:
    rows = "".join(
        f"<tr><td>{html.escape(r['name'])}</td><td>{html.escape(r['what'])}</td>"
        f"<td>{r['n_cells']}</td><td>{'x'.join(map(str, r['shape']))}</td>"
        f"<td>{r['n_triangles']}</td><td>{r['voxelise_s'] * 1e3:.1f}</td>"
        f"<td>{r['round_trip_s'] * 1e3:.1f}</td></tr>"
        for r in summary["runs"]
    )
    suite_rows = "".join(
        f"<tr><td>{html.escape(s['title'])}</td><td>{s['voxels_table']}</td>"
        f"<td>{s['voxels']}</td><td>{s['error']:+.1%}</td>"
        f"<td>{html.escape(s['description'])}</td></tr>"
        for s in summary["structures"]
    )
    figures = "".join(
        f"<figure><img src='{html.escape(r['picture'])}' width='640'>"
        f"<figcaption>{html.escape(r['name'])}: {r['n_cells']} cells"
        + "".join(f"<br>warning: {html.escape(w)}" for w in r["warnings"])
        + "</figcaption></figure>"
        for r in summary["runs"]
    )
    path.write_text(
        "<!doctype html><meta charset='utf-8'><title>LatticeTwin demo</title>"
        "<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto}"
        "td,th{padding:4px 10px;border-bottom:1px solid #ddd}</style>"
        "<h1>LatticeTwin demo</h1>"
        f"<p>A local site <code>{html.escape(summary['site'])}</code> on loopback; every "
        "result below came back over a Zenoh query. The voxeliser counted "
        f"{summary['voxeliser_requests_counted']:.0f} requests on its /metrics. "
        f"Whole run: {summary['seconds']:.1f} s.</p>"
        "<h2>Voxelise (§2.1.1)</h2><table><tr><th>input</th><th>what</th><th>cells</th>"
        "<th>grid</th><th>triangles</th><th>voxelise ms</th><th>round trip ms</th></tr>"
        f"{rows}</table>{figures}"
        "<h2>Benchmark structures (Table D.3)</h2>"
        "<p>Generated meshes, voxelised through the bus, against the table's voxel counts.</p>"
        "<table><tr><th>structure</th><th>table</th><th>ours</th><th>error</th>"
        f"<th>shape</th></tr>{suite_rows}</table>"
        "<img src='structures.png' width='960'>"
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
    lines.append(f"whole run {summary['seconds']:.1f} s; report: {summary['report']}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m deploy.demo", description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="report folder")
    args = parser.parse_args()
    print(summary_text(run_demo(args.out)))


if __name__ == "__main__":
    main()
