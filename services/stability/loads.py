"""External loads: robots through their feet (§3.1.5, eq. 3.7) and plain point loads.

Each robot's weight W = m g is split between its two feet by projecting its centre of mass c
onto the segment joining the foot centroids l1, l2::

    t = clamp(((c - l1) . (l2 - l1)) / |l2 - l1|^2, 0, 1),   F(l2) = W t,   F(l1) = W (1 - t)

(50/50 when c is unknown or the feet coincide); each foot's share is spread evenly over its
cells and enters the blocks below as a downward load on those cells' top faces. Foot centroids
are the centroids of the foot cells' top-face centres, in lattice metres (cell (0,0,0)'s min
corner at the origin, as ``RobotStance.com_m``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from proto.lattice import GRAVITY_M_PER_S2
from services.stability.errors import BadLoadError
from services.stability.model import ConnectionModel
from services.stability.structure import IndexedStructure
from services.stability.types import PointLoad, RobotStance


@dataclass(frozen=True)
class CellLoads:
    """Downward loads on cell top faces: cell (n,) int64 indices into the structure's cells,
    force_n (n,) float64 newtons (a cell may appear more than once)."""

    cell: NDArray[np.int64]
    force_n: NDArray[np.float64]

    @staticmethod
    def none() -> CellLoads:
        return CellLoads(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.float64))

    def total_n(self) -> float:
        return float(self.force_n.sum())


def foot_split(
    foot_centroids_m: tuple[NDArray[np.float64], NDArray[np.float64]],
    com_m: NDArray[np.float64] | None,
) -> float:
    """t of eq. 3.7: the share of the weight on the second foot, in [0, 1]."""
    if com_m is None:
        return 0.5
    l1, l2 = foot_centroids_m
    seg = l2 - l1
    length2 = float(seg @ seg)
    if length2 == 0.0:
        return 0.5
    return float(np.clip(float((com_m - l1) @ seg) / length2, 0.0, 1.0))


def _present(
    structure: IndexedStructure, index: NDArray[np.int64], upto: int | None
) -> NDArray[np.bool_]:
    """(n,) bool: the looked-up cells exist, in a block placed at step <= ``upto`` if given."""
    found = index >= 0
    if upto is None:
        return found
    return found & (structure.owner[np.maximum(index, 0)] <= upto)


def _foot_cells(
    structure: IndexedStructure, feet: NDArray[np.int64], field: str, upto: int | None
) -> NDArray[np.int64]:
    raw = np.asarray(feet)
    if raw.ndim != 2 or raw.shape[1] != 3 or raw.shape[0] == 0:
        raise BadLoadError(f"a foot has cells of shape {raw.shape}; expected (n, 3)", field)
    if not np.issubdtype(raw.dtype, np.integer):
        raise BadLoadError(f"foot cells are {raw.dtype}; lattice indices are integers", field)
    cells = raw.astype(np.int64)
    index = structure.lookup(cells)
    present = _present(structure, index, upto)
    if not present.all():
        bad = tuple(int(v) for v in cells[int(np.argmin(present))])
        raise BadLoadError(f"foot cell {bad} is not occupied", field)
    above = _present(structure, structure.lookup(cells + np.array([0, 0, 1])), upto)
    if above.any():
        bad = tuple(int(v) for v in cells[int(np.argmax(above))])
        raise BadLoadError(f"foot cell {bad} is not a top cell: a block sits on it", field)
    return index


def robot_loads(
    structure: IndexedStructure,
    model: ConnectionModel,
    robots: Sequence[RobotStance],
    field: str = "robots",
    upto_block: int | None = None,
) -> CellLoads:
    """The foot loads of ``robots`` (eq. 3.7) as cell loads; with ``upto_block`` only blocks
    0..upto_block count as placed (a prefix of a build)."""
    cells: list[NDArray[np.int64]] = []
    forces: list[NDArray[np.float64]] = []
    scale = np.array([model.pitch_m, model.pitch_m, model.layer_height_m])
    for r, robot in enumerate(robots):
        where = f"{field}[{r}]"
        mass = float(robot.mass_kg)
        if not np.isfinite(mass) or mass <= 0.0:
            raise BadLoadError(f"robot {r} has mass {mass} kg", f"{where}.mass_kg")
        if len(robot.feet_cells) != 2:
            raise BadLoadError(f"robot {r} has {len(robot.feet_cells)} feet, not 2", where)
        feet = [
            _foot_cells(structure, f, f"{where}.feet_cells[{i}]", upto_block)
            for i, f in enumerate(robot.feet_cells)
        ]
        centroids = tuple(
            ((structure.cells[f].astype(np.float64) + [0.5, 0.5, 1.0]) * scale).mean(axis=0)
            for f in feet
        )
        com = None
        if robot.com_m is not None:
            com = np.asarray(robot.com_m, dtype=np.float64)
            if com.shape != (3,) or not np.isfinite(com).all():
                raise BadLoadError(f"robot {r} has centre of mass {robot.com_m}", f"{where}.com_m")
        t = foot_split((centroids[0], centroids[1]), com)
        weight_n = mass * GRAVITY_M_PER_S2
        for foot, share in zip(feet, (1.0 - t, t), strict=True):
            cells.append(foot)
            forces.append(np.full(foot.size, weight_n * share / foot.size))
    if not cells:
        return CellLoads.none()
    return CellLoads(np.concatenate(cells), np.concatenate(forces))


def point_loads(
    structure: IndexedStructure, loads: Sequence[PointLoad], field: str = "loads"
) -> CellLoads:
    """Plain downward point loads as cell loads; each must be finite, >= 0, on an occupied cell."""
    if not loads:
        return CellLoads.none()
    cells = np.zeros((len(loads), 3), dtype=np.int64)
    forces = np.zeros(len(loads))
    for i, load in enumerate(loads):
        force = float(load.force_n)
        if not np.isfinite(force) or force < 0.0:
            raise BadLoadError(
                f"load {i} on cell {tuple(load.cell)} has force {force} N; a downward load is a "
                "finite number >= 0",
                f"{field}[{i}].force_n",
            )
        if len(load.cell) != 3:
            raise BadLoadError(f"load {i} cell {load.cell} is not (i, j, k)", f"{field}[{i}].cell")
        cells[i] = [int(v) for v in load.cell]
        forces[i] = force
    index = structure.lookup(cells)
    if (index < 0).any():
        i = int(np.argmax(index < 0))
        raise BadLoadError(
            f"load {i} is on cell {tuple(int(v) for v in cells[i])}, which no block occupies",
            f"{field}[{i}].cell",
        )
    return CellLoads(index, forces)


def combine(*parts: CellLoads) -> CellLoads:
    """All loads of ``parts`` together."""
    return CellLoads(
        np.concatenate([p.cell for p in parts]) if parts else np.zeros(0, dtype=np.int64),
        np.concatenate([p.force_n for p in parts]) if parts else np.zeros(0),
    )
