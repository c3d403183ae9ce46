"""One workspace's build state: what is filled, what is left, and which placements are legal.

``BuildState`` is shared by the RL environment and the search planner, so both choose among the
identical placement table under the identical mask (``mask.legal_fast``). It keeps the filled
cells, the highest filled cell per column and the unfilled required cells per layer, updated
incrementally by ``place`` and ``undo``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from services.planner.mask import MaskTables, legal_fast, mask_tables
from services.planner.placements import PlacementTable, placement_table


@dataclass(frozen=True)
class Workspace:
    """A planning problem on one W^3 workspace: its cells, placements and mask data.

    required: (W, W, W) bool cells the build must cover (the target, graded).
    allowed: (W, W, W) bool cells a block may occupy (required plus optional scaffold).
    floor: (W, W) bool columns whose z = 0 cell rests on something (the ground, or the finished
    patch below); a workspace on the ground has it all True.
    """

    required: NDArray[np.bool_]
    allowed: NDArray[np.bool_]
    floor: NDArray[np.bool_]
    table: PlacementTable
    tables: MaskTables
    parity_layer: NDArray[np.bool_] = field(repr=False)

    @property
    def size(self) -> int:
        return self.table.size

    @property
    def n_required(self) -> int:
        return int(self.required.sum())

    @cached_property
    def required_per_layer(self) -> NDArray[np.int64]:
        """(W,) required cells in each layer z."""
        counts: NDArray[np.int64] = self.required.sum(axis=(0, 1)).astype(np.int64)
        return counts


def table_without(table: PlacementTable, banned: Sequence[NDArray[np.int64]]) -> PlacementTable:
    """``table`` less the placements whose cells are ``banned`` ((k, 3) local cells each; a
    ban the table does not hold is ignored)."""
    rows = [r for r in (table.index_of(c) for c in banned) if r is not None]
    return table.without(np.asarray(rows, dtype=np.int64)) if rows else table


def workspace(
    required: NDArray[np.bool_],
    allowed: NDArray[np.bool_] | None = None,
    floor: NDArray[np.bool_] | None = None,
    banned: Sequence[NDArray[np.int64]] = (),
) -> Workspace:
    """Build the placement table and mask data for a target (and optional scaffold).

    banned: (k, 3) local cells of placements to leave out of the table, the ones whose prefix
    the buildability checker found unstable in an earlier plan (see ``plan.plan_target``)."""
    required = np.asarray(required, dtype=bool)
    allowed = required.copy() if allowed is None else np.asarray(allowed, dtype=bool) | required
    W = required.shape[0]
    floor = np.ones((W, W), dtype=bool) if floor is None else np.asarray(floor, dtype=bool)
    table = table_without(placement_table(allowed), banned)
    parity = ~np.any(allowed & ~required, axis=(0, 1))
    return Workspace(required, allowed, floor, table, mask_tables(table), parity)


class BuildState:
    """The filled cells of one workspace and the placements made so far."""

    def __init__(self, ws: Workspace, guard: bool = True) -> None:
        self.ws = ws
        self.guard = guard
        W = ws.size
        self._required = ws.required.reshape(-1)
        self._allowed = ws.allowed.reshape(-1)
        self._floor = ws.floor.reshape(-1)
        self.occ = np.zeros(W**3, dtype=bool)
        self.top = np.full(W * W, -1, dtype=np.int64)
        self.layer_left = ws.required.sum(axis=(0, 1)).astype(np.int64)
        self.placed: list[int] = []
        self.covered = 0

    def copy(self) -> BuildState:
        other = BuildState.__new__(BuildState)
        other.__dict__.update(self.__dict__)
        other.occ = self.occ.copy()
        other.top = self.top.copy()
        other.layer_left = self.layer_left.copy()
        other.placed = list(self.placed)
        return other

    @property
    def coverage(self) -> float:
        """Fraction of the required cells filled, 0..1 (1 for an empty target)."""
        n = self.ws.n_required
        return 1.0 if n == 0 else self.covered / n

    @property
    def complete(self) -> bool:
        return self.covered == self.ws.n_required

    def legal(self) -> NDArray[np.bool_]:
        """(n_placements,) bool: the mask of Appendix B.4 in this state."""
        return legal_fast(
            self.ws.table,
            self.ws.tables,
            self.occ,
            self.top,
            self.layer_left,
            self._required,
            self._allowed,
            self._floor,
            self.ws.parity_layer,
            self.guard,
        )

    def cells_of(self, i: int) -> NDArray[np.int64]:
        t = self.ws.table
        return t.cells[i, : t.n_cells[i]]

    def place(self, i: int) -> int:
        """Fill placement ``i``'s cells (the caller has checked legality); returns the number
        of required cells it newly covers."""
        W = self.ws.size
        cells = self.cells_of(i)
        if self.occ[cells].any():
            raise ValueError(f"placement {i} overlaps filled cells")
        self.occ[cells] = True
        req = self._required[cells]
        z = cells % W
        np.subtract.at(self.layer_left, z[req], 1)
        xy = cells // W
        np.maximum.at(self.top, xy, z)
        self.placed.append(i)
        gained = int(req.sum())
        self.covered += gained
        return gained

    def undo(self) -> int:
        """Remove the last placement; returns its index."""
        W = self.ws.size
        i = self.placed.pop()
        cells = self.cells_of(i)
        self.occ[cells] = False
        req = self._required[cells]
        np.add.at(self.layer_left, (cells % W)[req], 1)
        self.covered -= int(req.sum())
        for xy in np.unique(cells // W):
            column = self.occ[xy * W : (xy + 1) * W]
            filled = np.flatnonzero(column)
            self.top[xy] = int(filled[-1]) if len(filled) else -1
        return i

    def occupancy(self) -> NDArray[np.bool_]:
        """(W, W, W) bool filled cells."""
        W = self.ws.size
        return self.occ.reshape(W, W, W)
