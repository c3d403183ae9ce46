"""``latticetwin``: the command line. Every command is a client of the bus, like any other tool.

Each command prints a human summary by default and its full result as JSON on stdout with
``--json``, writes files only under ``--out``, and exits non-zero with a one-line reason.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from pydantic import ValidationError
from tqdm import tqdm

from deploy.pictures import save_cells_picture
from deploy.site import Site, SiteError
from proto import codec
from proto.bus import DEFAULT_ROUTER_ENDPOINT
from proto.client import connect
from proto.errors import LatticeTwinError
from proto.messages import Empty
from proto.site import DOWN, STATUS, SiteStatus
from proto.voxeliser import (
    MESH_FILE_TYPES,
    STRUCTURE_MESH,
    STRUCTURES,
    UNIT_TO_M,
    VOXELISE,
    StructureMeshRequest,
    VoxeliseReply,
    VoxeliseRequest,
)


class CliError(Exception):
    """A one-line reason to exit non-zero."""


def _emit(args: argparse.Namespace, result: Any, human: str) -> None:
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(human)


def _client(args: argparse.Namespace) -> Any:
    return connect(site=args.site, endpoint=args.connect, timeout_s=args.timeout)


# -- site ---------------------------------------------------------------------------------


def cmd_up(args: argparse.Namespace) -> None:
    if args.detach:
        argv = [
            sys.executable,
            "-m",
            "deploy.cli",
            "up",
            "--site",
            args.site,
            "--listen",
            args.listen,
        ]
        if args.logs:
            argv += ["--logs", str(args.logs)]
        # the detached site must not hold our stdout/stderr open: its own output goes to its log
        log: Any = subprocess.DEVNULL
        if args.logs:
            args.logs.mkdir(parents=True, exist_ok=True)
            log = (args.logs / "site.log").open("ab")
        proc = subprocess.Popen(
            argv, stdin=subprocess.DEVNULL, stdout=log, stderr=log, start_new_session=True
        )
        status = _wait_for_site(args.site, args.listen, proc)
        result = {"pid": proc.pid, "status": codec.to_jsonable(status)}
        _emit(args, result, f"site {args.site} up on {args.listen} (pid {proc.pid})")
        return
    site = Site(name=args.site, listen=(args.listen,), log_dir=args.logs)
    bar = tqdm(total=len(site.expected), desc="starting services", unit="svc", file=sys.stderr)
    try:
        site.start(on_ready=lambda _s: _tick(bar))
    finally:
        bar.close()
    try:
        status = site.status()
        names = ", ".join(s.service for s in status.services) or "none"
        print(
            f"site {args.site} up on {args.listen}: {names}. "
            "Ctrl-C or `latticetwin down` stops it.",
            file=sys.stderr,
        )
        site.wait()
    finally:
        site.stop()
        print(f"site {args.site} stopped", file=sys.stderr)


def _tick(bar: tqdm[Any]) -> None:
    bar.update(1)


def _wait_for_site(site: str, endpoint: str, proc: subprocess.Popen[bytes]) -> SiteStatus:
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise CliError(f"the site process exited with code {proc.returncode}")
        try:
            with connect(site=site, endpoint=endpoint, timeout_s=2) as client:
                status = client.call(STATUS, Empty())
                if {s.service for s in status.services} >= set(status.expected):
                    return status
        except (LatticeTwinError, zenoh.ZError):
            pass
        time.sleep(0.5)
    raise CliError("the site did not come up within 90 s")


def cmd_down(args: argparse.Namespace) -> None:
    with _client(args) as client:
        status = client.call(DOWN, Empty())
    _emit(args, codec.to_jsonable(status), f"site {args.site} stopping")


def cmd_status(args: argparse.Namespace) -> None:
    with _client(args) as client:
        status = client.call(STATUS, Empty())
    lines = [f"site {status.site} on {', '.join(status.router)}"]
    live = {s.service: s.instance for s in status.services}
    for name in status.expected:
        lines.append(f"  {name:<10} {'up   ' + live[name] if name in live else 'DOWN'}")
    _emit(args, codec.to_jsonable(status), "\n".join(lines))


# -- voxeliser ----------------------------------------------------------------------------


def voxelise_request(
    target: str, unit: str | None, scale: float | None, max_cells: int | None
) -> VoxeliseRequest:
    """A file path becomes a mesh request; anything else is taken as a structure name."""
    try:
        return _voxelise_request(target, unit, scale, max_cells)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "request"
        raise CliError(f"{where}: {first['msg']}") from exc


def _voxelise_request(
    target: str, unit: str | None, scale: float | None, max_cells: int | None
) -> VoxeliseRequest:
    path = Path(target)
    if path.is_file():
        suffix = path.suffix.lower().lstrip(".")
        if suffix not in MESH_FILE_TYPES:
            raise CliError(f"{target}: unknown mesh type {suffix!r}; use one of {MESH_FILE_TYPES}")
        return VoxeliseRequest(
            mesh=path.read_bytes(),
            file_type=suffix,
            unit=unit,
            scale=scale,
            max_cells=max_cells,
        )
    if path.suffix.lower().lstrip(".") in MESH_FILE_TYPES:
        raise CliError(f"{target}: no such file")
    return VoxeliseRequest(
        structure=target,
        unit=unit,
        scale=scale,
        max_cells=max_cells,
    )


def write_voxel_outputs(reply: VoxeliseReply, out: Path, stem: str) -> dict[str, str]:
    """cells as JSON and NPZ, and a picture; returns the written paths by kind."""
    out.mkdir(parents=True, exist_ok=True)
    grid = reply.grid
    cells_json = out / f"{stem}.cells.json"
    cells_json.write_text(
        json.dumps(
            {
                "origin_m": list(grid.origin_m),
                "pitch_m": grid.pitch_m,
                "shape": list(grid.shape),
                "cells": grid.cells.tolist(),
            }
        )
    )
    npz = out / f"{stem}.cells.npz"
    np.savez_compressed(
        npz,
        cells=grid.cells,
        origin_m=np.array(grid.origin_m),
        pitch_m=grid.pitch_m,
        shape=np.array(grid.shape),
    )
    png = save_cells_picture(
        out / f"{stem}.png",
        grid.cells,
        f"{stem}: {reply.n_cells} cells at {grid.pitch_m * 1000:g} mm",
    )
    return {"cells_json": str(cells_json), "cells_npz": str(npz), "picture": str(png)}


def voxelise_summary(stem: str, reply: VoxeliseReply) -> str:
    nx, ny, nz = reply.grid.shape
    bodies = f"{reply.n_bodies} bod{'y' if reply.n_bodies == 1 else 'ies'}"
    text = (
        f"{stem}: {reply.n_cells} cells on a {nx}x{ny}x{nz} grid, {reply.n_triangles} "
        f"triangles, {bodies}; load {reply.load_s * 1e3:.1f} ms, "
        f"voxelise {reply.voxelise_s * 1e3:.1f} ms; axes disagree on "
        f"{reply.disagreement_fraction:.1%} of cells"
    )
    return "\n".join([text, *(f"  warning: {w}" for w in reply.warnings)])


def cmd_voxelise(args: argparse.Namespace) -> None:
    request = voxelise_request(args.target, args.unit, args.scale, args.max_cells)
    with _client(args) as client:
        reply = client.call(VOXELISE, request)
    stem = Path(args.target).stem
    result: dict[str, Any] = {
        "n_cells": reply.n_cells,
        "origin_m": list(reply.grid.origin_m),
        "shape": list(reply.grid.shape),
        "pitch_m": reply.grid.pitch_m,
        "n_triangles": reply.n_triangles,
        "n_bodies": reply.n_bodies,
        "per_axis_counts": list(reply.per_axis_counts),
        "disagreement_fraction": reply.disagreement_fraction,
        "warnings": reply.warnings,
        "load_s": reply.load_s,
        "voxelise_s": reply.voxelise_s,
        "cells": reply.grid.cells.tolist(),
    }
    human = voxelise_summary(stem, reply)
    if args.out is not None:
        written = write_voxel_outputs(reply, args.out, stem)
        result["files"] = written
        human += "\n" + "\n".join(f"  wrote {p}" for p in written.values())
    _emit(args, result, human)


def cmd_structures_list(args: argparse.Namespace) -> None:
    with _client(args) as client:
        listing = client.call(STRUCTURES, Empty())
    lines = [f"{s.name:<16} {s.voxels_table:>6}  {s.description}" for s in listing.structures]
    _emit(args, codec.to_jsonable(listing), "\n".join(["name              voxels  shape", *lines]))


def cmd_structures_export(args: argparse.Namespace) -> None:
    if args.out is None:
        raise CliError("export writes a file: give --out DIR")
    with _client(args) as client:
        reply = client.call(
            STRUCTURE_MESH, StructureMeshRequest(name=args.name, file_type=args.format)
        )
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"{reply.name}.{reply.file_type}"
    path.write_bytes(reply.mesh)
    _emit(
        args,
        {"name": reply.name, "path": str(path), "n_triangles": reply.n_triangles},
        f"wrote {path} ({reply.n_triangles} triangles)",
    )


def cmd_demo(args: argparse.Namespace) -> None:
    from deploy.demo import run_demo, summary_text

    summary = run_demo(args.out, progress=not args.json)
    _emit(args, summary, summary_text(summary))


# -- parser -------------------------------------------------------------------------------


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--site", default="local", help="site name (default: local)")
    p.add_argument(
        "--connect",
        default=DEFAULT_ROUTER_ENDPOINT,
        help=f"the site router's endpoint (default: {DEFAULT_ROUTER_ENDPOINT})",
    )
    p.add_argument("--timeout", type=float, default=60.0, help="per-call timeout, seconds")
    p.add_argument("--json", action="store_true", help="print the full result as JSON on stdout")


def _sub(
    subs: Any, name: str, help_: str, example: str, func: Callable[[argparse.Namespace], None]
) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = subs.add_parser(
        name,
        help=help_,
        description=help_,
        epilog=f"example:\n  {example}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.set_defaults(func=func)
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="latticetwin",
        description="LatticeTwin: a physics-aware digital twin for robotic lattice assembly.",
        epilog=(
            "example:\n  latticetwin up --detach\n"
            "  latticetwin voxelise simple-bench --out out/\n  latticetwin down"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    subs = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = _sub(subs, "up", "start a local site: router plus every service", "latticetwin up", cmd_up)
    p.add_argument("--site", default="local", help="site name (default: local)")
    p.add_argument("--json", action="store_true", help="print the site's status as JSON")
    p.add_argument("--listen", default=DEFAULT_ROUTER_ENDPOINT, help="router endpoint to listen on")
    p.add_argument("--logs", type=Path, default=None, help="write service logs to this folder")
    p.add_argument("--detach", action="store_true", help="return once the site is up")

    p = _sub(subs, "down", "stop a running site", "latticetwin down", cmd_down)
    _common(p)
    p = _sub(
        subs, "status", "list the site's live services", "latticetwin status --json", cmd_status
    )
    _common(p)

    p = _sub(
        subs,
        "voxelise",
        "voxelise a mesh file or a benchmark structure at 75 mm",
        "latticetwin voxelise chair.stl --unit mm --out out/",
        cmd_voxelise,
    )
    _common(p)
    p.add_argument("target", help="a mesh file (STL, OBJ, PLY, OFF, GLB) or a structure name")
    p.add_argument(
        "--unit", choices=list(UNIT_TO_M), default=None, help="unit of the mesh file's coordinates"
    )
    p.add_argument("--scale", type=float, default=None, help="factor from file units to metres")
    p.add_argument("--max-cells", type=int, default=None, help="cap on the grid's cell count")
    p.add_argument("--out", type=Path, default=None, help="write cells (JSON, NPZ) and a PNG here")

    p = _sub(
        subs,
        "structures",
        "the benchmark structures of Table D.3",
        "latticetwin structures list",
        lambda a: None,
    )
    ssubs = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    q = _sub(
        ssubs,
        "list",
        "list the benchmark structures",
        "latticetwin structures list",
        cmd_structures_list,
    )
    _common(q)
    q = _sub(
        ssubs,
        "export",
        "write a structure's mesh to a file",
        "latticetwin structures export simple-bench --out out/",
        cmd_structures_export,
    )
    _common(q)
    q.add_argument("name", help="structure name, e.g. simple-bench")
    q.add_argument("--format", choices=list(MESH_FILE_TYPES), default="stl")
    q.add_argument("--out", type=Path, default=None, help="folder to write the mesh into")

    p = _sub(
        subs,
        "demo",
        "run the whole pipeline on a local site and write a report",
        "latticetwin demo --out out/demo",
        cmd_demo,
    )
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="report folder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (CliError, LatticeTwinError, SiteError, OSError, ValueError) as exc:
        print(f"latticetwin: error: {exc}", file=sys.stderr)
        return 1
    except zenoh.ZError:
        print(
            f"latticetwin: error: no site router answers at {getattr(args, 'connect', '')} "
            "(start a site with `latticetwin up`, or pass --connect)",
            file=sys.stderr,
        )
        return 1
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
