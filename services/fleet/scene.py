"""Handoffs decoded on the shared grid (§5.1.1) and village scenes merged into one layout (§5.1.3).

``decode_handoff`` checks that a handoff is the structure the analyzer certified: the lattice
size is ours, every block comes from the catalog the payload names and from ours, and the
blocks fill exactly the payload's cells, no cell twice; the order is kept as it came.

``merge_scene`` places every copy of every structure of a ``VillageScene`` on the lattice: each
pose turns the structure's blocks about +z around its footprint's minimum corner (a block's yaw
advances by the pose's quarter turns, its anchor is the turned cells' minimum corner) and moves
that corner onto the pose's offset. Copies are named ``id`` (one pose) or ``id-1``, ``id-2``...
and their robots ``copy:robot`` (§5.1.3's namespacing). A climb column given by hand turns and
moves with its structure (its footprint as the blocks' cells, its face by the same quarter
turns). Two copies that share a cell, or whose footprints come closer than the stock stripes
and walking lanes between them need, are an error naming both.

Pure module: no zenoh, no I/O.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from proto.catalog import BlockNameError, placement_cells
from proto.catalog import block as catalog_block
from proto.errors import ServiceError
from proto.fleet import (
    ClimbColumnKind,
    ColumnPlacement,
    FaceName,
    Handoff,
    Pose,
    SceneStructure,
    VillageScene,
    robot_id,
)
from proto.lattice import PITCH_M
from proto.messages import BlockPlacement
from services.fleet.partition import COLUMN_WIDTH_CELLS, PAD_CELLS, Stripe

PITCH_TOLERANCE_M: Final[float] = 1e-9
"""How far a handoff's lattice size may be from ours (a float that crossed the wire)."""

SITE_GAP_CELLS: Final[int] = 4
"""Clear cells between two structures' footprints: a climb column against each face (§5.1.2's
stock stripes, Fig. 5.3d's column) is two cells deep on either side."""

TURNED_FACE: Final[dict[FaceName, FaceName]] = {"-x": "-y", "-y": "+x", "+x": "+y", "+y": "-x"}
"""A face after one quarter turn about +z ((x, y) -> (-y, x))."""

MAX_SCENE_CELLS: Final[int] = 2_000_000
"""Cells a merged scene may hold (a 10,000-placement village of 2x4 blocks is 80,000)."""


class SceneError(ServiceError):
    """A handoff or a scene that does not describe one buildable layout."""

    code = "bad_scene"


Cell = tuple[int, int, int]


def block_cells(b: BlockPlacement) -> NDArray[np.int64]:
    """(n, 3) int64 cells of one placement; SceneError for a name the catalog does not read."""
    try:
        return placement_cells(b.block, b.yaw_quarter_turns, b.anchor)
    except BlockNameError as exc:
        raise SceneError(str(exc), "blocks") from exc


@dataclass(frozen=True)
class DecodedHandoff:
    """A handoff checked on the shared grid: the blocks in the certified order, the supports,
    and the target's cells as a set."""

    name: str
    blocks: tuple[BlockPlacement, ...]
    supports: tuple[BlockPlacement, ...]
    cells: frozenset[Cell]
    robots: int
    certified: bool


def decode_handoff(h: Handoff) -> DecodedHandoff:
    """The handoff, checked (module docstring); raises SceneError with the offending field."""
    if abs(h.pitch_m - PITCH_M) > PITCH_TOLERANCE_M:
        raise SceneError(f"the handoff's lattice is {h.pitch_m} m, ours is {PITCH_M} m", "pitch_m")
    allowed = set(h.catalog)
    for field, blocks in (("blocks", h.blocks), ("supports", h.supports)):
        for n, b in enumerate(blocks):
            if b.block not in allowed:
                raise SceneError(
                    f"{field}[{n}] is a {b.block}, not in the handoff's catalog", field
                )
    cells = np.asarray(h.cells, dtype=np.int64)
    if cells.ndim != 2 or cells.shape[1] != 3:
        raise SceneError(f"cells must be (n, 3), not {list(cells.shape)}", "cells")
    target = {(int(i), int(j), int(k)) for i, j, k in cells}
    filled: set[Cell] = set()
    for n, b in enumerate(h.blocks):
        for i, j, k in block_cells(b).tolist():
            if (i, j, k) in filled:
                raise SceneError(f"blocks[{n}] ({b.block}) fills {(i, j, k)} twice", "blocks")
            filled.add((i, j, k))
    if filled != target:
        extra, missing = len(filled - target), len(target - filled)
        raise SceneError(
            f"the blocks fill {extra} cells outside the target and leave {missing} unfilled",
            "blocks",
        )
    for n, s in enumerate(h.supports):
        if any(tuple(c) in target for c in block_cells(s).tolist()):
            raise SceneError(f"supports[{n}] overlaps the target", "supports")
    return DecodedHandoff(
        h.name, tuple(h.blocks), tuple(h.supports), frozenset(target), h.robots, h.certified
    )


def _turned(cells: NDArray[np.int64], quarter_turns: int) -> NDArray[np.int64]:
    """Cells turned about +z by quarter turns, (x, y) -> (-y, x) each (as the catalog turns)."""
    out = cells
    for _ in range(quarter_turns % 4):
        out = np.stack([-out[:, 1], out[:, 0], out[:, 2]], axis=1)
    return out


def _shift(per_block: Sequence[NDArray[np.int64]], pose: Pose) -> NDArray[np.int64]:
    """What moves the turned blocks' footprint minimum corner onto the pose's offset."""
    low = _turned(np.concatenate(per_block), pose.yaw_quarter_turns).min(axis=0)
    return np.array([pose.offset_cells[0] - low[0], pose.offset_cells[1] - low[1], 0])


def pose_column(
    blocks: Sequence[BlockPlacement], column: ColumnPlacement, kind: ClimbColumnKind, pose: Pose
) -> Stripe:
    """A hand-placed column turned and moved with its structure's ``blocks`` by ``pose``."""
    face = column.face
    width = COLUMN_WIDTH_CELLS[kind]
    di, dj = (PAD_CELLS, width) if face in ("-x", "+x") else (width, PAD_CELLS)
    i0, j0 = column.origin_cells
    cells = np.array([(i0 + a, j0 + b, 0) for a in range(di) for b in range(dj)], dtype=np.int64)
    moved = _turned(cells, pose.yaw_quarter_turns) + _shift([block_cells(b) for b in blocks], pose)
    for _ in range(pose.yaw_quarter_turns % 4):
        face = TURNED_FACE[face]
    return Stripe(column.robot, face, int(moved[:, 0].min()), int(moved[:, 1].min()), width)


def pose_blocks(blocks: Sequence[BlockPlacement], pose: Pose) -> list[BlockPlacement]:
    """``blocks`` turned and moved by ``pose`` (module docstring), in the same order."""
    if not blocks:
        return []
    per_block = [block_cells(b) for b in blocks]
    shift = _shift(per_block, pose)
    out: list[BlockPlacement] = []
    for b, cells in zip(blocks, per_block, strict=True):
        moved = _turned(cells, pose.yaw_quarter_turns) + shift
        yaw = (b.yaw_quarter_turns + pose.yaw_quarter_turns) % 4
        anchor = (int(moved[:, 0].min()), int(moved[:, 1].min()), int(moved[:, 2].min()))
        placed = BlockPlacement(block=b.block, yaw_quarter_turns=yaw, anchor=anchor)
        if {tuple(c) for c in block_cells(placed).tolist()} != {tuple(c) for c in moved.tolist()}:
            raise SceneError(
                f"a {b.block} does not turn onto the lattice", "poses"
            )  # pragma: no cover
        out.append(placed)
    return out


@dataclass(frozen=True)
class PlacedStructure:
    """One copy of a scene structure on the site."""

    copy_id: str
    structure_id: str
    name: str
    blocks: tuple[BlockPlacement, ...]
    """In the structure's build order, posed."""
    cells: frozenset[Cell]
    robots: tuple[str, ...]
    """``copy:robot`` names."""
    real_mode: bool
    feeds: tuple[tuple[tuple[int, ...], int], ...] = ()
    """Shared feed points: (robot indices, capacity)."""
    climb_column: ClimbColumnKind = "pedestal"
    columns: tuple[Stripe, ...] = ()
    """The columns given by hand, posed (their robots' stripes)."""

    @property
    def footprint(self) -> tuple[int, int, int, int]:
        """(i0, j0, i1, j1), inclusive."""
        i = [c[0] for c in self.cells]
        j = [c[1] for c in self.cells]
        return min(i), min(j), max(i), max(j)


@dataclass(frozen=True)
class Layout:
    """A scene merged: every copy, with its cells disjoint from every other's."""

    name: str
    structures: tuple[PlacedStructure, ...]

    @property
    def n_placements(self) -> int:
        return sum(len(s.blocks) for s in self.structures)

    @property
    def robots(self) -> tuple[str, ...]:
        return tuple(r for s in self.structures for r in s.robots)


def _place(entry: SceneStructure, k: int, pose: Pose) -> PlacedStructure:
    copy_id = entry.id if len(entry.poses) == 1 else f"{entry.id}-{k + 1}"
    blocks = pose_blocks(entry.blocks, pose)
    cells: set[Cell] = set()
    for n, b in enumerate(blocks):
        mine = {(int(i), int(j), int(kk)) for i, j, kk in block_cells(b).tolist()}
        if mine & cells:
            raise SceneError(f"{entry.id}: blocks[{n}] overlaps an earlier block", "blocks")
        if min(c[2] for c in mine) < 0:
            raise SceneError(f"{entry.id}: blocks[{n}] is below the ground", "blocks")
        cells |= mine
    robots = tuple(robot_id(copy_id, r) for r in range(entry.robots))
    fed: set[int] = set()
    for n, feed in enumerate(entry.feeds):
        for r in feed.robots:
            if not 0 <= r < entry.robots:
                raise SceneError(
                    f"{entry.id}: feeds[{n}] names robot {r} of {entry.robots}", "feeds"
                )
            if r in fed:
                raise SceneError(f"{entry.id}: robot {r} draws from two feeds", "feeds")
            fed.add(r)
    feeds = tuple((tuple(f.robots), f.capacity) for f in entry.feeds)
    placed_columns: list[Stripe] = []
    for n, column in enumerate(entry.columns):
        if column.robot >= entry.robots:
            raise SceneError(
                f"{entry.id}: columns[{n}] names robot {column.robot} of {entry.robots}", "columns"
            )
        if any(c.robot == column.robot for c in placed_columns):
            raise SceneError(f"{entry.id}: robot {column.robot} has two columns", "columns")
        placed_columns.append(pose_column(entry.blocks, column, entry.climb_column, pose))
    return PlacedStructure(
        copy_id, entry.id, entry.name, tuple(blocks), frozenset(cells), robots, entry.real_mode,
        feeds, entry.climb_column, tuple(placed_columns),
    )  # fmt: skip


def _gap(a: PlacedStructure, b: PlacedStructure) -> int:
    """Clear cells between two footprints along the axis that separates them most (negative:
    the footprints overlap)."""
    ai0, aj0, ai1, aj1 = a.footprint
    bi0, bj0, bi1, bj1 = b.footprint
    return max(bi0 - ai1 - 1, ai0 - bi1 - 1, bj0 - aj1 - 1, aj0 - bj1 - 1)


def merge_scene(scene: VillageScene, gap_cells: int = SITE_GAP_CELLS) -> Layout:
    """Every copy of every structure placed (module docstring); SceneError if two share a cell
    or stand closer than ``gap_cells``, if an id repeats, or if the scene is too large."""
    ids = [s.id for s in scene.structures]
    if len(set(ids)) != len(ids):
        raise SceneError("structure ids must be unique", "structures")
    placed: list[PlacedStructure] = []
    total = 0
    for entry in scene.structures:
        for k, pose in enumerate(entry.poses):
            copy = _place(entry, k, pose)
            total += len(copy.cells)
            if total > MAX_SCENE_CELLS:
                raise SceneError(f"the scene holds more than {MAX_SCENE_CELLS} cells", "structures")
            for other in placed:
                if copy.cells & other.cells:
                    raise SceneError(f"{copy.copy_id} overlaps {other.copy_id}", "structures")
                if _gap(copy, other) < gap_cells:
                    raise SceneError(
                        f"{copy.copy_id} stands {max(_gap(copy, other), 0)} cells from "
                        f"{other.copy_id}; the stock stripes between them need {gap_cells}",
                        "structures",
                    )
            placed.append(copy)
    return Layout(scene.name, tuple(placed))


def catalog_names(blocks: Sequence[BlockPlacement]) -> list[str]:
    """The distinct block names of ``blocks`` (a handoff's catalog), checked against ours."""
    names = sorted({b.block for b in blocks})
    for n in names:
        catalog_block(n)
    return names
