"""What the studio draws, as arrays: box geometry, cell centres, per-cell colours and scales,
and the inspector's text. Pure: no viser, no Zenoh; every number here came from a service.

Frames and units: lattice metres, z up, cell (0, 0, 0)'s minimum corner at the grid's
``origin_m`` (proto/lattice.py). Colours are (n, 3) uint8 RGB.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from deploy.pictures import score_colours
from proto.catalog import placement_cells, placement_id
from proto.lattice import HALF_VOXELS_PER_VOXEL
from proto.messages import Structure, Vec3
from proto.stability import AnalyseReply, BlockVerdict, ConnectionUse
from proto.twin import StanceState

BOX_FILL: Final[float] = 0.94
"""Edge of a drawn box over the lattice pitch: the gap shows the seams between cells."""

LOADED_RGB: Final[tuple[int, int, int]] = (150, 170, 190)
"""Colour of cells before any verdict: a neutral blue-grey, off the verdict ramp."""

BLOCK_SHADES: Final[tuple[float, ...]] = (1.0, 0.88, 0.76)
"""Brightness factors cycled over block indices (``index % 3``), so neighbouring blocks of
one verdict colour stay apart; the hue, which carries the verdict, is unchanged."""

SELECTED_RGB: Final[tuple[int, int, int]] = (40, 110, 230)
"""Colour of the block the inspector shows (blue, off the green-to-magenta ramp)."""

_BOX_CORNERS: Final = np.array(
    [[x, y, z] for z in (-0.5, 0.5) for y in (-0.5, 0.5) for x in (-0.5, 0.5)], dtype=np.float32
)
# two outward-facing triangles per face of the unit cube (corner index = x + 2y + 4z)
_BOX_FACES: Final = np.array(
    [
        [0, 2, 1], [1, 2, 3],  # -z
        [4, 5, 6], [5, 7, 6],  # +z
        [0, 1, 4], [1, 5, 4],  # -y
        [2, 6, 3], [3, 6, 7],  # +y
        [0, 4, 2], [2, 4, 6],  # -x
        [1, 3, 5], [3, 7, 5],  # +x
    ],
    dtype=np.uint32,
)  # fmt: skip


def box_mesh(pitch_m: float) -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
    """One box centred on the origin, ``BOX_FILL * pitch_m`` on a side: vertices (8, 3)
    float32 metres and faces (12, 3) uint32, wound outwards."""
    return (_BOX_CORNERS * np.float32(BOX_FILL * pitch_m)).astype(np.float32), _BOX_FACES.copy()


def cell_centres_m(
    cells: NDArray[np.integer], origin_m: Vec3, pitch_m: float
) -> NDArray[np.float32]:
    """World positions of cell centres, (n, 3) float32 metres, for (n, 3) cell indices."""
    idx = np.asarray(cells, dtype=np.float64).reshape(-1, 3)
    centres = np.asarray(origin_m, dtype=np.float64) + (idx + 0.5) * pitch_m
    return centres.astype(np.float32)


@dataclass(frozen=True)
class BlockCells:
    """Cells drawn block by block: ``cells`` (n, 3) int64 and ``block_of_cell`` (n,) int64,
    the index of each cell's block in ``block_ids`` (build order when it is a plan)."""

    block_ids: tuple[str, ...]
    cells: NDArray[np.int64]
    block_of_cell: NDArray[np.int64]

    @property
    def n_blocks(self) -> int:
        return len(self.block_ids)


def _stack(ids: Sequence[str], per_block: Sequence[NDArray[np.integer]]) -> BlockCells:
    sizes = [len(c) for c in per_block]
    cells = (
        np.concatenate([np.asarray(c, dtype=np.int64).reshape(-1, 3) for c in per_block])
        if per_block
        else np.zeros((0, 3), dtype=np.int64)
    )
    owner = np.repeat(np.arange(len(sizes), dtype=np.int64), sizes)
    return BlockCells(tuple(ids), cells, owner)


def verdict_blocks(reply: AnalyseReply) -> BlockCells:
    """The cells of every block of a verdict, in the verdict's block order."""
    return _stack([v.block_id for v in reply.blocks], [v.cells for v in reply.blocks])


def structure_blocks(structure: Structure) -> BlockCells:
    """The cells of a structure's catalog placements in their order (a plan: build order);
    ids as the stability service names them (``placement_id``)."""
    ids = [placement_id(i, b.block) for i, b in enumerate(structure.blocks)]
    per_block = [placement_cells(b.block, b.yaw_quarter_turns, b.anchor) for b in structure.blocks]
    return _stack(ids, per_block)


def verdict_colours(blocks: BlockCells, reply: AnalyseReply) -> NDArray[np.uint8]:
    """Per-cell colours (n, 3) uint8 of ``blocks`` on the verdict ramp of
    ``deploy.pictures.score_colours``: green (score 0) to red (near 1), magenta where a block
    fails, each block a shade of ``BLOCK_SHADES``. A cell whose block the verdict does not name
    is drawn in ``LOADED_RGB`` (shaded likewise)."""
    by_id = {v.block_id: v for v in reply.blocks}
    known = np.array([bid in by_id for bid in blocks.block_ids], dtype=bool)
    scores = np.array([by_id[b].score if b in by_id else 0.0 for b in blocks.block_ids])
    failing = np.array([b in by_id and by_id[b].status != "stable" for b in blocks.block_ids])
    per_block = score_colours(scores, failing) if blocks.n_blocks else np.zeros((0, 3))
    per_block[~known] = LOADED_RGB
    shades = np.asarray(BLOCK_SHADES)[np.arange(blocks.n_blocks) % len(BLOCK_SHADES)]
    shaded: NDArray[np.float64] = per_block * shades[:, None]
    colours: NDArray[np.uint8] = np.rint(shaded[blocks.block_of_cell]).clip(0, 255).astype(np.uint8)
    return colours


def block_order_steps(blocks: BlockCells) -> NDArray[np.int64]:
    """Timeline steps (n_blocks,) when blocks appear one per step in their order: 1, 2, ..."""
    return np.arange(1, blocks.n_blocks + 1, dtype=np.int64)


def event_steps(blocks: BlockCells, placed: Sequence[NDArray[np.integer]]) -> NDArray[np.int64]:
    """Timeline steps (n_blocks,) of a robot build: ``placed[e]`` (m_e, 3) are the cells event
    ``e`` placed; a block appears after the event that placed the last of its cells (step
    ``e + 1``), and never (``len(placed) + 1``) when some cell of it was not placed."""
    never = len(placed) + 1
    first: dict[tuple[int, int, int], int] = {}
    for e, cells in enumerate(placed):
        for c in np.asarray(cells, dtype=np.int64).reshape(-1, 3).tolist():
            first.setdefault((c[0], c[1], c[2]), e + 1)
    steps = np.zeros(blocks.n_blocks, dtype=np.int64)
    for (i, j, k), b in zip(blocks.cells.tolist(), blocks.block_of_cell.tolist(), strict=True):
        steps[b] = max(steps[b], first.get((i, j, k), never))
    return steps


def with_placed_extras(
    blocks: BlockCells, placed: Sequence[NDArray[np.integer]], prefix: str = "plate"
) -> BlockCells:
    """``blocks`` and, after them, one block per event that placed cells none of them holds
    (a robot build's climb plates), named ``"{prefix}:{event}"``; ``placed[e]`` (m_e, 3)."""
    known = {(c[0], c[1], c[2]) for c in blocks.cells.tolist()}
    ids = list(blocks.block_ids)
    per_block = [blocks.cells[blocks.block_of_cell == b] for b in range(blocks.n_blocks)]
    for e, cells in enumerate(placed):
        extra = [c for c in np.asarray(cells).reshape(-1, 3).tolist() if tuple(c) not in known]
        if extra:
            ids.append(f"{prefix}:{e}")
            per_block.append(np.asarray(extra, dtype=np.int64))
            known.update((c[0], c[1], c[2]) for c in extra)
    return _stack(ids, per_block)


def placed_scales(
    blocks: BlockCells, block_steps: NDArray[np.integer], step: int
) -> NDArray[np.float32]:
    """Per-cell scale (n,) float32 at timeline ``step``: 1 for cells of blocks whose step
    (``block_steps``, (n_blocks,)) has come, 0 for the rest (scale 0 rather than opacity: no
    transparency sorting)."""
    if blocks.n_blocks == 0:
        return np.zeros(0, dtype=np.float32)
    return (np.asarray(block_steps)[blocks.block_of_cell] <= step).astype(np.float32)


ROBOT_FOOT_RGB: Final[tuple[int, int, int]] = (245, 150, 30)
ROBOT_BODY_RGB: Final[tuple[int, int, int]] = (60, 60, 70)
FOOT_PAD_HEIGHT: Final[float] = 0.25
"""Height of a drawn foot pad over the box edge: a flat pad on the cell it stands on."""
BODY_SIZE: Final[tuple[float, float, float]] = (0.8, 0.8, 0.6)
"""The drawn body over the box edge per axis, centred between the feet a cell up: the
studio's simplified robot (the twin's full kinematics come later)."""
BOXES_PER_ROBOT: Final[int] = 5
"""Two foot stripes of two cells each, and the body."""


def robot_boxes(
    stances: Sequence[StanceState], origin_m: Vec3, pitch_m: float
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.uint8]]:
    """Boxes of the simplified robots standing in ``stances``: positions (5r, 3) metres,
    per-axis scales (5r, 3) of the unit box, colours (5r, 3) uint8. Each foot is a pad on the
    two cells of its stripe at its sole height (half-voxels); the body sits between them."""
    origin = np.asarray(origin_m, dtype=np.float64)
    positions: list[NDArray[np.float64]] = []
    scales: list[tuple[float, float, float]] = []
    colours: list[tuple[int, int, int]] = []
    for stance in stances:
        pads = []
        for foot in stance.feet:
            sole_z = foot.h_half_voxels * pitch_m / HALF_VOXELS_PER_VOXEL
            for i, j, _k in foot.stripe_cells():
                centre = origin + (np.array([i, j, 0.0]) + 0.5) * pitch_m
                centre[2] = origin[2] + sole_z + FOOT_PAD_HEIGHT * pitch_m / 2
                pads.append(centre)
                scales.append((1.0, 1.0, FOOT_PAD_HEIGHT))
                colours.append(ROBOT_FOOT_RGB)
        body = np.mean(pads, axis=0) + np.array([0.0, 0.0, pitch_m])
        positions += [*pads, body]
        scales.append(BODY_SIZE)
        colours.append(ROBOT_BODY_RGB)
    if not positions:
        empty = np.zeros((0, 3), dtype=np.float32)
        return empty, empty, np.zeros((0, 3), dtype=np.uint8)
    return (
        np.asarray(positions, dtype=np.float32),
        np.asarray(scales, dtype=np.float32),
        np.asarray(colours, dtype=np.uint8),
    )


def stances_at(
    stances: Sequence[StanceState], robots: Sequence[int], n_robots: int, step: int
) -> list[StanceState]:
    """Each robot's stance after ``step`` events of a build whose event ``e`` left robot
    ``robots[e]`` in ``stances[e]``; before its first event a robot stands as that event
    leaves it (its start, as far as the timeline knows)."""
    now: list[StanceState | None] = [None] * n_robots
    for e, (stance, robot) in enumerate(zip(stances, robots, strict=True)):
        if e < step or now[robot] is None:
            now[robot] = stance
    return [s for s in now if s is not None]


def most_used_connection(reply: AnalyseReply, block_id: str) -> ConnectionUse | None:
    """The connection of ``block_id`` (on either side) with the highest utilisation."""
    mine = [c for c in reply.connections if block_id in (c.block_id, c.other)]
    return max(mine, key=lambda c: c.utilisation) if mine else None


def focus_block(reply: AnalyseReply) -> BlockVerdict | None:
    """The block the inspector opens on: the first failing one, else the highest score."""
    if not reply.blocks:
        return None
    failing = [v for v in reply.blocks if v.status != "stable"]
    return failing[0] if failing else max(reply.blocks, key=lambda v: v.score)


def inspector_markdown(reply: AnalyseReply, verdict: BlockVerdict, t_snap_n: float) -> str:
    """The per-block inspector: score, status, forces in newtons and the most-used connection
    with its margin (capacity minus use, newtons)."""
    lines = [
        f"**Block `{verdict.block_id}`**: {verdict.status}, score {verdict.score:.2f}",
        "",
        f"residual {verdict.residual_n:.2f} N, largest tension {verdict.max_tension_n:.2f} N, "
        f"compression {verdict.compression_n:.2f} N (T_snap {t_snap_n:g} N)",
    ]
    use = most_used_connection(reply, verdict.block_id)
    if use is None:
        lines += ["", "no connection carries load"]
    else:
        other = use.other if use.block_id == verdict.block_id else use.block_id
        lines += [
            "",
            f"most-used connection: {use.kind} ({use.axis}) to `{other or 'ground'}`, "
            f"{use.used_n:.2f} of {use.capacity_n:.2f} N ({use.utilisation:.0%}), "
            f"margin {use.capacity_n - use.used_n:.2f} N",
        ]
    return "\n".join(lines)


def verdict_summary(reply: AnalyseReply, t_snap_n: float) -> str:
    """One line: how many blocks fail at this T_snap (newtons)."""
    if reply.stable:
        return f"stable at T_snap {t_snap_n:g} N: all {len(reply.blocks)} blocks stand"
    return f"{len(reply.failing)} of {len(reply.blocks)} blocks fail at T_snap {t_snap_n:g} N"


ROBOT_PALETTE: Final[tuple[tuple[int, int, int], ...]] = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
)  # fmt: skip
"""Robot assignment colours (Fig. 5.2): robot ``r`` of a build is ``ROBOT_PALETTE[r % 10]``."""

SUPPORT_COLOUR: Final[tuple[int, int, int]] = (240, 226, 150)
"""Climb-support material no robot placed (a pre-placed pedestal): Fig. 5.2's pale yellow."""


def placing_events(cells_per_event: Sequence[NDArray[np.integer]]) -> list[int]:
    """Indices of the events of a build's timeline that placed cells."""
    return [e for e, cells in enumerate(cells_per_event) if len(cells)]


def event_blocks(
    cells_per_event: Sequence[NDArray[np.integer]],
    standing: Sequence[NDArray[np.integer]] = (),
) -> tuple[BlockCells, NDArray[np.int64]]:
    """A timeline drawn from its events alone (a fleet's village, whose copies stand where
    the fleet put them): one block per placing event ``e``, named ``"e{e}"``, appearing at
    step ``e + 1``, then the ``standing`` blocks, there from step 0 (pre-placed pedestals,
    ``"p{k}"``). Returns the blocks and their steps (n_blocks,)."""
    placing = placing_events(cells_per_event)
    ids = [f"e{e}" for e in placing] + [f"p{k}" for k in range(len(standing))]
    blocks = _stack(ids, [*(cells_per_event[e] for e in placing), *standing])
    steps = [e + 1 for e in placing] + [0] * len(standing)
    return blocks, np.asarray(steps, dtype=np.int64)


def robot_colours(blocks: BlockCells, robot_of_block: Sequence[int]) -> NDArray[np.uint8]:
    """Per-cell colours (n, 3) uint8: each block in its robot's ``ROBOT_PALETTE`` colour
    (a negative robot: support no robot placed, ``SUPPORT_COLOUR``), shaded by
    ``BLOCK_SHADES`` like the verdict colours."""
    palette = np.asarray(ROBOT_PALETTE, dtype=np.float64)
    robots = np.asarray(robot_of_block, dtype=np.int64).reshape(-1)
    per_block = palette[robots % len(palette)]
    per_block[robots < 0] = SUPPORT_COLOUR
    shades = np.asarray(BLOCK_SHADES)[np.arange(blocks.n_blocks) % len(BLOCK_SHADES)]
    shaded: NDArray[np.float64] = per_block * shades[:, None]
    colours: NDArray[np.uint8] = np.rint(shaded[blocks.block_of_cell]).clip(0, 255).astype(np.uint8)
    return colours


def next_copy_offset(
    footprints: Sequence[tuple[int, int, int, int]], gap_cells: int
) -> tuple[int, int]:
    """Where a duplicated copy's footprint corner goes: ``gap_cells`` clear cells past the
    +i side of every copy laid out so far (footprints (i0, j0, i1, j1), inclusive, as the
    fleet's ``scene`` answers them), level with the first copy in j."""
    if not footprints:
        return (0, 0)
    i1 = max(f[2] for f in footprints)
    return (i1 + 1 + gap_cells, footprints[0][1])


PAD_RGB: Final[tuple[int, int, int]] = (215, 205, 180)
"""Colour of a village copy's footprint pad: a pale sand, off the robots' palette."""


def footprint_pads(
    footprints: Sequence[tuple[int, int, int, int]], origin_m: Vec3, pitch_m: float
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.uint8]]:
    """Flat pads on the ground under each copy's footprint (the village layout before it is
    built): positions (c, 3) metres, per-axis scales (c, 3) of the box, colours (c, 3)."""
    origin = np.asarray(origin_m, dtype=np.float64)
    positions, scales = [], []
    for i0, j0, i1, j1 in footprints:
        centre = origin + np.array([(i0 + i1 + 1) / 2, (j0 + j1 + 1) / 2, 0.0]) * pitch_m
        centre[2] = origin[2] + FOOT_PAD_HEIGHT * pitch_m / 2
        positions.append(centre)
        scales.append(((i1 - i0 + 1) / BOX_FILL, (j1 - j0 + 1) / BOX_FILL, FOOT_PAD_HEIGHT))
    colours = [PAD_RGB] * len(footprints)
    return (
        np.asarray(positions, dtype=np.float32).reshape(-1, 3),
        np.asarray(scales, dtype=np.float32).reshape(-1, 3),
        np.asarray(colours, dtype=np.uint8).reshape(-1, 3),
    )
