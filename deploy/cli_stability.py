"""Stability commands: ``analyse``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deploy.cli_common import CliError, add_command, add_common, emit, site_client
from deploy.pictures import render_cells, score_colours
from proto import codec
from proto.lattice import PITCH_M, SNAP_FIT_FRESH_N
from proto.messages import Structure
from proto.stability import (
    ANALYSE,
    STRUCTURE_FORMATS,
    AnalyseReply,
    AnalyseRequest,
    FeReply,
    Robot,
    SolveSettings,
    StructureInput,
)


def structure_input(target: str, fmt: str | None) -> StructureInput:
    """A structure file as the stability service reads it; the format from --format or the
    content: our own Structure JSON (``lattice``), StableLego's brick JSON, BrickGPT's text."""
    path = Path(target)
    if not path.is_file():
        raise CliError(f"{target}: no such structure file")
    text = path.read_text()
    if fmt is None:
        fmt = _sniff_format(text)
    return StructureInput(document=text, format=fmt)


def _sniff_format(text: str) -> str:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError:
        return "brickgpt"
    if isinstance(doc, dict) and "grid" in doc:
        return "lattice"
    if isinstance(doc, dict) and all(isinstance(v, dict) and "brick_id" in v for v in doc.values()):
        return "stablelego"
    raise CliError("a JSON structure file is neither a lattice Structure nor StableLego bricks")


def parse_robot(spec: str) -> Robot:
    """``I,J,K:I,J,K[:x|y]``: the first cell of each 2x1 foot (the top cells it stands on), the
    feet running along x (default) or y."""
    parts = spec.split(":")
    axis = parts.pop() if parts and parts[-1] in ("x", "y") else "x"
    if len(parts) != 2:
        raise CliError(f"--robot {spec!r}: expected I,J,K:I,J,K[:x|y]")
    step = np.array([1, 0, 0] if axis == "x" else [0, 1, 0])
    feet = []
    for part in parts:
        try:
            first = np.array([int(v) for v in part.split(",")])
        except ValueError as exc:
            raise CliError(f"--robot {spec!r}: {part!r} is not I,J,K") from exc
        if first.shape != (3,):
            raise CliError(f"--robot {spec!r}: {part!r} is not I,J,K")
        feet.append(np.stack([first, first + step]))
    return Robot(feet=(feet[0], feet[1]))


def cmd_analyse(args: argparse.Namespace) -> None:
    request = AnalyseRequest(
        structure=structure_input(args.target, args.format),
        robots=[parse_robot(r) for r in args.robot],
        settings=SolveSettings(t_snap_n=args.snap, model=args.model),
    )
    with site_client(args) as client:
        reply = client.call(ANALYSE, request)
    result = codec.to_jsonable(reply)
    assert isinstance(result, dict)
    for verdict in result["blocks"]:
        verdict.pop("cells")  # the picture has them; the JSON stays readable
    result["failing"] = [
        {"block_id": v["block_id"], "status": v["status"], "residual_n": v["residual_n"]}
        for v in result["blocks"]
        if v["status"] != "stable"
    ]
    stem = Path(args.target).stem
    failing = ", ".join(f"{v.block_id} ({v.status})" for v in reply.blocks if v.status != "stable")
    human = (
        f"{stem}: {'STABLE' if reply.stable else 'UNSTABLE'} "
        f"({_capacity(args.model, args.snap)}), "
        f"{len(reply.blocks)} blocks, {len(reply.failing)} failing"
        + (f": {failing}" if failing else "")
        + f"; LP {reply.rows} rows x {reply.cols} cols, solved in {reply.solve_s * 1e3:.1f} ms"
    )
    if args.out is not None:
        picture = save_verdict_picture(
            reply, args.out / f"{stem}.stability.png", stem, _capacity(args.model, args.snap)
        )
        result["files"] = {"picture": str(picture)}
        human += f"\n  wrote {picture}"
    emit(args, result, human)


def _capacity(model: str, t_snap_n: float) -> str:
    """The capacity a verdict was reached at, as a reader would quote it."""
    if model == "lego":
        return "LEGO knobs, StableLego's 100 gf per contact"
    return f"T_snap {t_snap_n:g} N"


def analyse_structure(client: Any, structure: Structure, t_snap_n: float) -> AnalyseReply:
    """The stability verdict on one of our own structures (catalog placements)."""
    document = codec.encode(structure, codec.JSON).decode()
    reply: AnalyseReply = client.call(
        ANALYSE,
        AnalyseRequest(
            structure=StructureInput(document=document, format="lattice"),
            settings=SolveSettings(t_snap_n=t_snap_n),
        ),
    )
    return reply


def unstable_voxels(reply: AnalyseReply) -> tuple[int, int]:
    """(voxels of failing blocks, voxels of all blocks) of a verdict."""
    sizes = {v.block_id: len(v.cells) for v in reply.blocks}
    return sum(sizes[b] for b in reply.failing), sum(sizes.values())


def verdict_cells(reply: AnalyseReply) -> tuple[NDArray[np.int32], NDArray[np.float64]]:
    """Every block's cells, (n, 3), and their score colours, (n, 3): the verdict as a picture."""
    sizes = [len(v.cells) for v in reply.blocks]
    cells = np.concatenate([v.cells for v in reply.blocks] or [np.zeros((0, 3), np.int32)])
    scores = np.repeat(np.array([v.score for v in reply.blocks], dtype=np.float64), sizes)
    failing = np.repeat(np.array([v.status != "stable" for v in reply.blocks], dtype=bool), sizes)
    return cells, score_colours(scores, failing)


def fe_cells(
    reply: FeReply, cells: NDArray[np.integer], scale_m: float, refine: int = 1
) -> NDArray[np.float64]:
    """Colours, (n, 3), for the structure's ``cells`` (n, 3): each cell's largest displacement
    over its element nodes on the green-to-red ramp from 0 to ``scale_m`` (Figure 3.2's one
    fixed scale for both states), from an FE reply meshed ``refine``^3 hexahedra a cell."""
    fine = np.rint(np.asarray(reply.nodes_m) / (PITCH_M / refine)).astype(np.int64)
    size = np.linalg.norm(np.asarray(reply.displacement_m), axis=1)
    at = {tuple(n): float(u) for n, u in zip(fine.tolist(), size, strict=True)}
    span = range(refine + 1)
    worst = [
        max(
            at.get((i * refine + a, j * refine + b, k * refine + c), 0.0)
            for a in span
            for b in span
            for c in span
        )
        for i, j, k in np.asarray(cells, dtype=np.int64).tolist()
    ]
    scores = np.asarray(worst, dtype=np.float64) / max(scale_m, 1e-12)
    return score_colours(scores, np.zeros(len(worst), dtype=bool))


def save_verdict_picture(reply: AnalyseReply, path: Path, title: str, capacity: str) -> Path:
    """The structure coloured by per-block score, magenta where a block fails."""
    cells, colours = verdict_cells(reply)
    verdict = "stable" if reply.stable else f"{len(reply.failing)} of {len(reply.blocks)} fail"
    path.parent.mkdir(parents=True, exist_ok=True)
    render_cells(cells, f"{title}: {verdict} ({capacity})", cell_colours=colours).save(
        path, format="PNG", optimize=True
    )
    return path


def add_commands(subs: Any) -> None:
    p = add_command(
        subs,
        "analyse",
        "the force-balance verdict per block for one structure state (§3.1)",
        "latticetwin analyse stair.json --snap 8 --robot 6,0,5:8,0,5 --out out/",
        cmd_analyse,
    )
    add_common(p)
    p.add_argument("target", help="a structure file: lattice JSON, StableLego JSON, BrickGPT text")
    p.add_argument(
        "--format",
        choices=list(STRUCTURE_FORMATS),
        default=None,
        help="the file's format (default: from its content)",
    )
    p.add_argument(
        "--snap",
        type=float,
        default=SNAP_FIT_FRESH_N,
        help=f"snap-fit capacity T_snap in N (default {SNAP_FIT_FRESH_N:g}; worn: 8)",
    )
    p.add_argument(
        "--model",
        choices=["milabot", "lego"],
        default="milabot",
        help="connection model (lego: StableLego's knobs)",
    )
    p.add_argument(
        "--robot",
        action="append",
        default=[],
        metavar="I,J,K:I,J,K[:x|y]",
        help="a robot's two 2x1 feet by their first top cell (repeatable)",
    )
    p.add_argument("--out", type=Path, default=None, help="write a verdict picture here")
