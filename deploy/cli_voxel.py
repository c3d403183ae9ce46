"""Voxeliser commands: ``voxelise`` and ``structures list|export``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from deploy.cli_common import CliError, add_command, add_common, emit, site_client
from deploy.pictures import save_cells_picture
from proto import codec
from proto.messages import Empty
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
    with site_client(args) as client:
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
    emit(args, result, human)


def cmd_structures_list(args: argparse.Namespace) -> None:
    with site_client(args) as client:
        listing = client.call(STRUCTURES, Empty())
    lines: list[str] = []
    for collection, title in (
        ("table-d3", "benchmark structures (Table D.3)"),
        ("generalisation", "generalisation shapes (§6.3, for evolve)"),
    ):
        lines += [f"{title}:", "  name                  voxels  shape"]
        lines += [
            f"  {s.name:<21} {s.voxels_table:>6}  {s.description}"
            for s in listing.structures
            if s.collection == collection
        ]
    emit(args, codec.to_jsonable(listing), "\n".join(lines))


def cmd_structures_export(args: argparse.Namespace) -> None:
    if args.out is None:
        raise CliError("export writes a file: give --out DIR")
    with site_client(args) as client:
        reply = client.call(
            STRUCTURE_MESH, StructureMeshRequest(name=args.name, file_type=args.format)
        )
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"{reply.name}.{reply.file_type}"
    path.write_bytes(reply.mesh)
    emit(
        args,
        {"name": reply.name, "path": str(path), "n_triangles": reply.n_triangles},
        f"wrote {path} ({reply.n_triangles} triangles)",
    )


def add_commands(subs: Any) -> None:
    p = add_command(
        subs,
        "voxelise",
        "voxelise a mesh file or a benchmark structure at 75 mm",
        "latticetwin voxelise chair.stl --unit mm --out out/",
        cmd_voxelise,
    )
    add_common(p)
    p.add_argument("target", help="a mesh file (STL, OBJ, PLY, OFF, GLB) or a structure name")
    p.add_argument(
        "--unit", choices=list(UNIT_TO_M), default=None, help="unit of the mesh file's coordinates"
    )
    p.add_argument("--scale", type=float, default=None, help="factor from file units to metres")
    p.add_argument("--max-cells", type=int, default=None, help="cap on the grid's cell count")
    p.add_argument("--out", type=Path, default=None, help="write cells (JSON, NPZ) and a PNG here")

    p = add_command(
        subs,
        "structures",
        "the benchmark structures of Table D.3",
        "latticetwin structures list",
        lambda a: None,
    )
    ssubs = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    q = add_command(
        ssubs,
        "list",
        "list the benchmark structures",
        "latticetwin structures list",
        cmd_structures_list,
    )
    add_common(q)
    q = add_command(
        ssubs,
        "export",
        "write a structure's mesh to a file",
        "latticetwin structures export simple-bench --out out/",
        cmd_structures_export,
    )
    add_common(q)
    q.add_argument("name", help="structure name, e.g. simple-bench")
    q.add_argument("--format", choices=list(MESH_FILE_TYPES), default="stl")
    q.add_argument("--out", type=Path, default=None, help="folder to write the mesh into")
