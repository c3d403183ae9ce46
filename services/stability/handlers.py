"""The stability service's procedures as plain functions: request message in, reply out.

Translates between the contract (``proto.stability``) and the oracle's own types
(``services.stability.types``); no Zenoh here, ``service.py`` wires these to the bus.
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import NDArray

from proto import codec
from proto.catalog import BlockNameError, placement_cells, placement_id
from proto.errors import DecodeError
from proto.messages import Structure
from proto.stability import (
    AnalyseReply,
    AnalyseRequest,
    BlockVerdict,
    CertifyReply,
    CertifyRequest,
    ConnectionUse,
    FeBlock,
    FeReply,
    FeRequest,
    LoadMapReply,
    LoadMapRequest,
    Robot,
    SolveSettings,
    StepVerdict,
    StructureInput,
)
from services.stability import types as t
from services.stability.certify import certify
from services.stability.equilibrium import analyse
from services.stability.errors import (
    StructureError,
    StructureTooLargeError,
    UnknownBlockTypeError,
)
from services.stability.fe import fe_analyse
from services.stability.formats import read_brickgpt, read_stablelego
from services.stability.loadmap import load_map


def blocks_from_structure(structure: Structure) -> list[t.Block]:
    """Our own structure document: each catalog placement becomes a block of cells."""
    if not structure.blocks:
        raise StructureError(
            f"structure {structure.name!r} has cells but no block placements: pattern it first",
            field="structure.document",
        )
    blocks: list[t.Block] = []
    for i, placement in enumerate(structure.blocks):
        try:
            cells = placement_cells(placement.block, placement.yaw_quarter_turns, placement.anchor)
        except BlockNameError as exc:
            raise UnknownBlockTypeError(
                f"placement {i}: {exc}", field=f"structure.document.blocks.{i}.block"
            ) from exc
        blocks.append(t.Block(block_id=placement_id(i, placement.block), cells=cells))
    return blocks


MAX_LP_BLOCKS: Final[int] = 25_000
"""Blocks one request may hold: its LP has ROWS_PER_BLOCK rows a block and a few columns a
contact, and HiGHS runs without an iteration limit, so the cap bounds a call's time and
memory. A 100,000-voxel target (the planner's cap) in 2x4 blocks is 12,500; past it the
request is refused before any LP is built."""


def blocks_of(structure: StructureInput) -> list[t.Block]:
    """The blocks a request names, read from whichever form it came in; at most
    MAX_LP_BLOCKS of them (StructureTooLargeError, field "structure")."""
    blocks = _read_blocks(structure)
    if len(blocks) > MAX_LP_BLOCKS:
        raise StructureTooLargeError(
            f"{len(blocks):,} blocks, over the cap of {MAX_LP_BLOCKS:,} one analysis takes: "
            "analyse the structure in parts",
            field="structure",
        )
    return blocks


def _read_blocks(structure: StructureInput) -> list[t.Block]:
    if structure.blocks is not None:
        return [
            t.Block(b.block_id, np.asarray(b.cells, dtype=np.int64).reshape(-1, 3), b.mass_kg)
            for b in structure.blocks
        ]
    assert structure.document is not None  # the message's validator guarantees a source
    if structure.format == "stablelego":
        return read_stablelego(structure.document)
    if structure.format == "brickgpt":
        return read_brickgpt(structure.document)
    try:
        doc = codec.decode(structure.document.encode(), Structure, codec.JSON)
    except DecodeError as exc:
        raise StructureError(
            f"not a lattice structure document: {exc.error.message}", field="structure.document"
        ) from exc
    return blocks_from_structure(doc)


def _robots(robots: list[Robot]) -> tuple[t.RobotStance, ...]:
    return tuple(
        t.RobotStance(
            feet_cells=(
                np.asarray(r.feet[0], dtype=np.int64).reshape(-1, 3),
                np.asarray(r.feet[1], dtype=np.int64).reshape(-1, 3),
            ),
            com_m=r.com_m,
            mass_kg=r.mass_kg,
        )
        for r in robots
    )


def _settings(s: SolveSettings) -> t.StabilitySettings:
    return t.StabilitySettings(t_snap_n=s.t_snap_n, c_max_n=s.c_max_n, model=s.model)


def _verdict(v: t.BlockVerdict, cells: dict[str, np.ndarray]) -> BlockVerdict:
    return BlockVerdict(
        block_id=v.block_id,
        status=v.status,
        score=v.score,
        residual_n=v.residual_n,
        max_tension_n=v.max_tension_n,
        compression_n=v.compression_n,
        cells=cells[v.block_id].astype(np.int32),
    )


def handle_analyse(request: AnalyseRequest) -> AnalyseReply:
    """One assembly state: verdict per block and per connection."""
    blocks = blocks_of(request.structure)
    loads = tuple(t.PointLoad(cell=ld.cell, force_n=ld.force_n) for ld in request.loads)
    report = analyse(blocks, _robots(request.robots), loads, _settings(request.settings))
    cells = {b.block_id: b.cells for b in blocks}
    return AnalyseReply(
        stable=report.stable,
        failing=[v.block_id for v in report.failing],
        blocks=[_verdict(v, cells) for v in report.blocks],
        connections=[
            ConnectionUse(
                block_id=c.block_id,
                other=c.other,
                kind=c.kind,
                axis=c.axis,
                used_n=c.used_n,
                capacity_n=c.capacity_n,
                utilisation=c.utilisation,
            )
            for c in report.connections
        ],
        objective=report.objective,
        solve_s=report.solve_s,
        build_s=report.build_s,
        rows=report.lp.rows,
        cols=report.lp.cols,
        nonzeros=report.lp.nonzeros,
        iterations=report.iterations,
        solver_status=report.solver_status,
    )


def handle_certify(request: CertifyRequest) -> CertifyReply:
    """Every prefix of the build placing the blocks in the given order."""
    blocks = blocks_of(request.structure)
    if request.stances and len(request.stances) != len(blocks):
        raise StructureError(
            f"stances name {len(request.stances)} steps for {len(blocks)} blocks",
            field="stances",
        )
    stances = [_robots(step) for step in request.stances] or [() for _ in blocks]
    report = certify(blocks, stances, _settings(request.settings))
    cells = {b.block_id: b.cells for b in blocks}
    return CertifyReply(
        all_stand=report.all_stand,
        first_failing_step=report.first_failing_step,
        first_failing=[_verdict(v, cells) for v in report.first_failing],
        steps=[
            StepVerdict(
                step=s.step,
                block_id=s.block_id,
                stable=s.stable,
                failing=[v.block_id for v in s.failing],
                solve_s=s.solve_s,
                warm=s.warm,
            )
            for s in report.steps
        ],
        total_s=report.total_s,
        cold_fallbacks=report.cold_fallbacks,
    )


def handle_load_map(request: LoadMapRequest) -> LoadMapReply:
    """The largest point load each walkable top cell (of ``request.cells``, if given) admits."""
    wanted = None if request.cells is None else np.asarray(request.cells, dtype=np.int64)
    result = load_map(blocks_of(request.structure), _settings(request.settings), wanted)
    return LoadMapReply(
        cells=result.cells.astype(np.int32),
        max_load_n=result.max_load_n.astype(np.float64),
        solve_s=result.solve_s,
    )


def handle_fe(request: FeRequest) -> FeReply:
    """The FE cross-check of one assembly state (§3.1.1): a field, never a verdict."""
    report = fe_analyse(blocks_of(request.structure), _robots(request.robots), request.refine)

    def vec(a: NDArray[np.float64]) -> tuple[float, float, float]:
        return (float(a[0]), float(a[1]), float(a[2]))

    return FeReply(
        max_displacement_m=report.max_displacement_m,
        max_displacement_at_m=vec(report.max_displacement_at_m),
        peak_von_mises_pa=report.peak_von_mises_pa,
        peak_von_mises_at_m=vec(report.peak_von_mises_at_m),
        bearing_strength_pa=report.bearing_strength_pa,
        within_bearing=report.within_bearing,
        blocks=[
            FeBlock(block_id=b, max_displacement_m=float(d))
            for b, d in zip(report.block_ids, report.block_max_displacement_m, strict=True)
        ],
        nodes_m=report.nodes_m,
        displacement_m=report.displacement_m,
        applied_load_n=report.applied_load_n,
        n_elements=report.n_elements,
        n_dofs=report.n_dofs,
        solve_s=report.assemble_s + report.solve_s,
    )
