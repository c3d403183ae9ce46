"""From a solved LP to per-block verdicts and per-connection utilisation (Algorithm 2, 19-28).

For block b: residual = sum of |Fx|, |Fy|, |Fz|, |tau_x|/s, |tau_y|/s (newtons); max tension =
the largest tension group it owns (a clip pair on one axis, or one knob contact, on its bottom
interfaces); margin m = T - max tension; compression = the larger of the presses summed over its
bottom and over its top interfaces.

Status, first match wins:

* m <= STRICT_CAPACITY_EPS_N: ``snap_over_capacity`` (Alg. 2's m <= 0 with the strict capacity
  f <= T - eps of Appendix A.2). For a balanced block: it stands only with a group at capacity
  (or, with StableLego's post-hoc check, over it). For an unbalanced one (residual >
  RESIDUAL_TOL_N): the clips it hangs from give all they can and it still does not balance;
* unbalanced with compression >= C_max - STRICT_CAPACITY_EPS_N (models that check crushing):
  ``crushing``. The crushing capacity is a row of the LP, so a block that needs more is
  unbalanced with its presses at C_max. A balanced block at C_max is not flagged: unlike
  tension, compression carries no cost, so a vertex solution can sit at C_max while another
  optimum stays below it, and the existence of a balanced state within C_max is the verdict;
* unbalanced otherwise: ``residual`` (nothing it could pull or press harder on: no load path,
  or the shortfall sits in a neighbour's connection);
* else ``stable``.

Score: 1 for a failing block, else clamp(max(max tension / T, compression / C_max), 0, 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from proto.lattice import STRICT_CAPACITY_EPS_N
from services.stability.assemble import LpModel
from services.stability.model import ConnectionModel
from services.stability.structure import GROUND, IndexedStructure, Topology
from services.stability.types import (
    RESIDUAL_TOL_N,
    BlockStatus,
    BlockVerdict,
    ConnectionUse,
    StabilitySettings,
)

_STATUS: tuple[BlockStatus, ...] = ("stable", "residual", "snap_over_capacity", "crushing")


@dataclass(frozen=True)
class BlockForces:
    """Per-block quantities of one solution, all (B,) float64 newtons, status (B,) int64 codes
    into ("stable", "residual", "snap_over_capacity", "crushing")."""

    residual_n: NDArray[np.float64]
    max_tension_n: NDArray[np.float64]
    compression_n: NDArray[np.float64]
    status: NDArray[np.int64]
    score: NDArray[np.float64]

    @property
    def failing(self) -> NDArray[np.int64]:
        """(n_fail,) int64 indices of blocks that do not stand."""
        return np.flatnonzero(self.status != 0).astype(np.int64)


def group_tension_n(lp: LpModel, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n_groups,) float64: the tension each group carries in solution ``x``."""
    used = np.bincount(
        lp.group_member, weights=x[lp.group_member_col], minlength=lp.group_iface.size
    )
    return used.astype(np.float64)


def block_forces(
    lp: LpModel,
    topo: Topology,
    model: ConnectionModel,
    settings: StabilitySettings,
    x: NDArray[np.float64],
    upto_step: int | None = None,
) -> BlockForces:
    """Verdict arrays of solution ``x``: of every block, or, with ``upto_step``, of the blocks
    placed at steps 0..upto_step when ``x`` solves that prefix (the LP's leading columns; the
    structure indexed in build order, so block index = step)."""
    x = _padded(x, lp.n_col)
    n_blocks = lp.residual_cols.shape[0] if upto_step is None else upto_step + 1
    live = np.ones(lp.iface_step.size, bool) if upto_step is None else lp.iface_step <= upto_step
    residual = x[lp.residual_cols[:n_blocks]].sum(axis=1)
    groups = live[lp.group_iface]
    owner = topo.iface_upper[lp.group_iface[groups]]
    tension = group_tension_n(lp, x)[groups]
    max_tension = np.zeros(n_blocks)
    np.maximum.at(max_tension, owner, tension)
    per_iface = np.bincount(lp.press_iface, weights=x[lp.press_col], minlength=live.size)
    upper, lower = topo.iface_upper[live], topo.iface_lower[live]
    per_iface = per_iface[live]
    bottom = np.bincount(upper, weights=per_iface, minlength=n_blocks)
    has_lower = lower != GROUND
    top = np.bincount(lower[has_lower], weights=per_iface[has_lower], minlength=n_blocks)
    compression = np.maximum(bottom, top)

    capacity = lp.tension_capacity_n
    at_capacity = max_tension >= capacity - STRICT_CAPACITY_EPS_N
    unbalanced = residual > RESIDUAL_TOL_N
    crushing = np.zeros(n_blocks, bool)
    if model.crushing:
        crushing = compression >= settings.c_max_n - STRICT_CAPACITY_EPS_N
    status = np.zeros(n_blocks, dtype=np.int64)
    status[unbalanced] = np.where(crushing[unbalanced], 3, 1)
    status[at_capacity] = 2
    stress = max_tension / capacity
    if model.crushing:
        stress = np.maximum(stress, compression / settings.c_max_n)
    score = np.where(status != 0, 1.0, np.clip(stress, 0.0, 1.0))
    return BlockForces(residual, max_tension, compression, status, score)


def _padded(x: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """``x`` extended with zeros to ``n`` columns (a prefix solution read against the full LP)."""
    if x.size >= n:
        return x
    return np.concatenate([x, np.zeros(n - x.size)])


def verdicts(
    block_ids: tuple[str, ...], forces: BlockForces, only: NDArray[np.int64] | None = None
) -> tuple[BlockVerdict, ...]:
    """One ``BlockVerdict`` per block in block order, or per block of ``only``."""
    chosen = range(forces.status.size) if only is None else (int(i) for i in only)
    return tuple(
        BlockVerdict(
            block_id=block_ids[i],
            status=_STATUS[int(forces.status[i])],
            score=float(forces.score[i]),
            residual_n=float(forces.residual_n[i]),
            max_tension_n=float(forces.max_tension_n[i]),
            compression_n=float(forces.compression_n[i]),
        )
        for i in chosen
    )


def connection_uses(
    structure: IndexedStructure,
    topo: Topology,
    lp: LpModel,
    model: ConnectionModel,
    x: NDArray[np.float64],
) -> tuple[ConnectionUse, ...]:
    """Utilisation of every tension-carrying connection: per interface and axis the largest
    group tension (a clip pair, or the most loaded knob contact) against its capacity."""
    tension = group_tension_n(lp, x)
    if tension.size == 0:
        return ()
    key = lp.group_iface * 3 + lp.group_axis
    order = np.lexsort((tension, key))
    last = np.flatnonzero(np.r_[key[order][1:] != key[order][:-1], True])
    chosen = order[last]
    ids = structure.block_ids
    axis_name = ("x", "y", "z")
    out: list[ConnectionUse] = []
    for g in chosen:
        iface = int(lp.group_iface[g])
        lower = int(topo.iface_lower[iface])
        kind = "ground" if lower == GROUND else ("snap" if model.clips else "vertical")
        out.append(
            ConnectionUse(
                block_id=ids[int(topo.iface_upper[iface])],
                other=None if lower == GROUND else ids[lower],
                kind=kind,
                axis=axis_name[int(lp.group_axis[g])],
                used_n=float(tension[g]),
                capacity_n=lp.tension_capacity_n,
            )
        )
    return tuple(out)
