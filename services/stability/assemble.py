"""Structure + connection model -> the LP of ``equilibrium.analyse``, vectorised, as one CSC.

Columns (all >= 0 unless said): per vertical interface and contact point a press P (cost 0) and,
where the model lets contacts pull, a pull U (cost beta); per interface a free lateral blocking
pair Kx, Ky; per interface with clips four clip tensions T(x+), T(x-), T(y+), T(y-) (cost beta);
per side contact one neighbour press H; per block ten residual parts r+ / r- (cost 1) and the
block's largest tension m_b (cost alpha; upper bound T_snap when the capacity is in the LP).
Every force is one column acting on both blocks it joins (P_i = S_j merged, eq. 3.4).

Rows: per block five balance rows Fx, Fy, Fz, tau_x / s, tau_y / s (s = ``moment_scale_m``;
yaw is not balanced, as in Algorithm 2 and StableLego), equal to minus the external wrench
(gravity at the centre of mass, loads), plus r+ - r-; per tension group (a clip pair on one
axis, or one pulling contact) a row sum(group) - m_owner <= 0, owner the interface's upper block;
where the model checks crushing, per block two rows: its presses summed over its bottom and over
its top interfaces <= C_max (the crushing capacity inside the LP, as the tension one).

Points are in moment units (metres / ``moment_scale_m``; cells for the MILAbot voxel), so the
moment rows' coefficients are levers in those units and their residuals are newtons.

Each column and row carries the build step at which it appears (the later of its blocks), and
the arrays are sorted by it, so the LP of the first n blocks of a build is the leading block of
this one (``certify`` grows one HiGHS model along it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from proto.lattice import GRAVITY_M_PER_S2
from services.stability.model import CLIP_AXIS_OF_EDGE, CLIP_EDGES_CELLS, ConnectionModel
from services.stability.structure import GROUND, IndexedStructure, Topology
from services.stability.types import StabilitySettings

ROWS_PER_BLOCK: Final[int] = 5
"""Balance rows per block: Fx, Fy, Fz, tau_x, tau_y."""

RESIDUALS_PER_BLOCK: Final[int] = 2 * ROWS_PER_BLOCK
"""Residual columns per block: r+ and r- of each balance row."""

COEFF_ZERO: Final[float] = 1e-12
"""Matrix entries below this (levers of exact zero up to rounding, in cells) are dropped."""

INF: Final[float] = float("inf")
_EMPTY_I: Final[NDArray[np.int64]] = np.zeros(0, dtype=np.int64)


@dataclass(frozen=True)
class LpModel:
    """One assembled LP, columns and rows sorted by the build step at which they appear.

    matrix: (n_row, n_col) CSC. col_cost / col_lower / col_upper: (n_col,) float64;
    row_lower / row_upper: (n_row,) float64, the balance rows' right-hand side for gravity alone
    (add ``load_rhs`` for loads). col_step / row_step: (n_col,) / (n_row,) int64 step of
    appearance. balance_rows: (5B,) int64 row of block b's r-th balance row at 5 b + r.
    residual_cols: (B, 10) int64, r+ at even and r- at odd positions. max_tension_col: (B,)
    int64. crush_rows: (2B,) int64 rows of the bottom (first B) and top compression sums, empty
    if not modelled. press_col / press_iface: (n_p,) int64 every press column and its interface;
    pull_col: (n_p,) int64 the pull at the same contact point (empty where contacts only press).
    group_member_col / group_member: the columns of each tension group and their group;
    group_iface / group_axis: (n_g,) int64 each group's interface and axis (0 x, 1 y, 2 a
    contact). side_col: (n_h,) int64 neighbour presses. iface_step: (n_v,) int64.
    """

    matrix: sp.csc_matrix
    col_cost: NDArray[np.float64]
    col_lower: NDArray[np.float64]
    col_upper: NDArray[np.float64]
    row_lower: NDArray[np.float64]
    row_upper: NDArray[np.float64]
    col_step: NDArray[np.int64]
    row_step: NDArray[np.int64]
    balance_rows: NDArray[np.int64]
    residual_cols: NDArray[np.int64]
    max_tension_col: NDArray[np.int64]
    crush_rows: NDArray[np.int64]
    press_col: NDArray[np.int64]
    press_iface: NDArray[np.int64]
    pull_col: NDArray[np.int64]
    group_member_col: NDArray[np.int64]
    group_member: NDArray[np.int64]
    group_iface: NDArray[np.int64]
    group_axis: NDArray[np.int64]
    side_col: NDArray[np.int64]
    iface_step: NDArray[np.int64]
    tension_capacity_n: float

    @property
    def n_col(self) -> int:
        return int(self.matrix.shape[1])

    @property
    def n_row(self) -> int:
        return int(self.matrix.shape[0])


class _Builder:
    """Accumulates columns, rows and triplets in creation order; ``pack`` sorts them by step."""

    def __init__(self, com: NDArray[np.float64]) -> None:
        self.com = com
        self.n_col = 0
        self.n_row = 0
        self.col_parts: list[tuple[NDArray[np.float64], ...]] = []
        self.col_steps: list[NDArray[np.int64]] = []
        self.row_parts: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
        self.row_steps: list[NDArray[np.int64]] = []
        self.triplets: list[tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]] = []

    def columns(
        self, n: int, cost: float, lower: float, upper: float, step: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        idx = np.arange(self.n_col, self.n_col + n, dtype=np.int64)
        self.n_col += n
        self.col_parts.append((np.full(n, cost), np.full(n, lower), np.full(n, upper)))
        self.col_steps.append(np.broadcast_to(step, (n,)).astype(np.int64))
        return idx

    def rows(
        self, lower: NDArray[np.float64], upper: NDArray[np.float64], step: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        idx = np.arange(self.n_row, self.n_row + lower.size, dtype=np.int64)
        self.n_row += lower.size
        self.row_parts.append((lower, upper))
        self.row_steps.append(step.astype(np.int64))
        return idx

    def entries(
        self, rows: NDArray[np.int64], cols: NDArray[np.int64], vals: NDArray[np.float64]
    ) -> None:
        self.triplets.append((rows, cols, vals))

    def wrench(
        self,
        cols: NDArray[np.int64],
        blocks: NDArray[np.int64],
        points: NDArray[np.float64],
        dirs: NDArray[np.float64],
    ) -> None:
        """Balance-row entries of unit forces ``dirs`` (n, 3) at ``points`` (n, 3) on ``blocks``
        (n,) (the ground, -1, is skipped): Fx, Fy, Fz and the moment (p - c_b) x F."""
        keep = blocks >= 0
        cols, blocks, points, dirs = cols[keep], blocks[keep], points[keep], dirs[keep]
        lever = points - self.com[blocks]
        vals = np.stack(
            [
                dirs[:, 0],
                dirs[:, 1],
                dirs[:, 2],
                lever[:, 1] * dirs[:, 2] - lever[:, 2] * dirs[:, 1],
                lever[:, 2] * dirs[:, 0] - lever[:, 0] * dirs[:, 2],
            ],
            axis=1,
        )
        rows = ROWS_PER_BLOCK * blocks[:, None] + np.arange(ROWS_PER_BLOCK, dtype=np.int64)
        mask = np.abs(vals) > COEFF_ZERO
        self.entries(rows[mask], np.broadcast_to(cols[:, None], vals.shape)[mask], vals[mask])

    def pack(
        self,
    ) -> tuple[
        sp.csc_matrix,
        NDArray[np.int64],
        NDArray[np.int64],
        dict[str, NDArray[np.float64]],
        NDArray[np.int64],
        NDArray[np.int64],
    ]:
        """Sort columns and rows by step (stable) and build the CSC; returns the matrix, the new
        index of every old column and row, the sorted bound arrays and the sorted steps."""
        col_step = np.concatenate(self.col_steps)
        row_step = np.concatenate(self.row_steps)
        col_order = np.argsort(col_step, kind="stable")
        row_order = np.argsort(row_step, kind="stable")
        col_new = np.empty_like(col_order)
        col_new[col_order] = np.arange(col_order.size)
        row_new = np.empty_like(row_order)
        row_new[row_order] = np.arange(row_order.size)
        rows = np.concatenate([t[0] for t in self.triplets])
        cols = np.concatenate([t[1] for t in self.triplets])
        vals = np.concatenate([t[2] for t in self.triplets])
        matrix = sp.csc_matrix(
            (vals, (row_new[rows], col_new[cols])), shape=(row_step.size, col_step.size)
        )
        matrix.sum_duplicates()
        matrix.sort_indices()
        bounds = {
            "cost": np.concatenate([p[0] for p in self.col_parts])[col_order],
            "col_lower": np.concatenate([p[1] for p in self.col_parts])[col_order],
            "col_upper": np.concatenate([p[2] for p in self.col_parts])[col_order],
            "row_lower": np.concatenate([p[0] for p in self.row_parts])[row_order],
            "row_upper": np.concatenate([p[1] for p in self.row_parts])[row_order],
        }
        return matrix, col_new, row_new, bounds, col_step[col_order], row_step[row_order]


def _scales(model: ConnectionModel) -> NDArray[np.float64]:
    """(3,) lengths of one cell along x, y, z in moment units (metres / moment_scale_m)."""
    sizes = np.array([model.pitch_m, model.pitch_m, model.layer_height_m], dtype=np.float64)
    return sizes / model.moment_scale_m


def assemble(
    structure: IndexedStructure,
    topo: Topology,
    model: ConnectionModel,
    settings: StabilitySettings,
    block_step: NDArray[np.int64] | None = None,
) -> LpModel:
    """Build the LP; ``block_step`` (B,) gives each block's build step (default: its index)."""
    n_blocks = structure.n_blocks
    step_of = np.arange(n_blocks, dtype=np.int64) if block_step is None else block_step
    scale = _scales(model)
    b = _Builder(topo.com_cells * scale)
    cells = structure.cells.astype(np.float64)

    up, low = topo.iface_upper, topo.iface_lower
    n_v = up.size
    all_iface = np.arange(n_v, dtype=np.int64)
    iface_step = np.maximum(step_of[up], np.where(low >= 0, step_of[np.maximum(low, 0)], -1))
    on_ground = low == GROUND
    centre = cells[topo.iface_cell] + 0.5
    plane_z = np.where(
        on_ground,
        centre[:, 2] * scale[2] - model.ground_plane_below_centre_m / model.moment_scale_m,
        cells[topo.iface_cell, 2] * scale[2],
    )
    up_dir = np.array([0.0, 0.0, 1.0])

    def at(iface: NDArray[np.int64], offset: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.column_stack([(centre[iface, :2] + offset) * scale[:2], plane_z[iface]])

    def on_both(
        cols: NDArray[np.int64],
        iface: NDArray[np.int64],
        points: NDArray[np.float64],
        on_upper: NDArray[np.float64],
    ) -> None:
        b.wrench(cols, up[iface], points, on_upper)
        b.wrench(cols, low[iface], points, -on_upper)

    group_cols: list[NDArray[np.int64]] = []
    group_ifaces: list[NDArray[np.int64]] = []
    group_axes: list[NDArray[np.int64]] = []

    # contact points: press P (and pull U), the layout chosen by the upper block's width
    press_cols, press_ifaces, pull_cols = [], [], []
    narrow = topo.narrow[up] if model.narrow_contacts_cells else np.zeros(n_v, dtype=bool)
    layouts = ((model.contacts_cells, ~narrow), (model.narrow_contacts_cells or (), narrow))
    for offsets, select in layouts:
        ifaces = np.flatnonzero(select)
        if not offsets or ifaces.size == 0:
            continue
        pts = np.asarray(offsets, dtype=np.float64)
        iface = np.repeat(ifaces, pts.shape[0])
        points = at(iface, np.tile(pts, (ifaces.size, 1)))
        dirs = np.broadcast_to(up_dir, points.shape)
        press = b.columns(iface.size, 0.0, 0.0, INF, iface_step[iface])
        on_both(press, iface, points, dirs)
        press_cols.append(press)
        press_ifaces.append(iface)
        if model.contact_pull:
            pull = b.columns(iface.size, settings.beta, 0.0, INF, iface_step[iface])
            on_both(pull, iface, points, -dirs)
            pull_cols.append(pull)
            group_cols.append(pull[:, None])
            group_ifaces.append(iface)
            group_axes.append(np.full(iface.size, 2, dtype=np.int64))

    # lateral blocking at the interlock: one free column per axis
    for axis in (0, 1):
        cols = b.columns(n_v, 0.0, -INF, INF, iface_step)
        dirs = np.zeros((n_v, 3))
        dirs[:, axis] = 1.0
        on_both(cols, all_iface, at(all_iface, np.zeros((n_v, 2))), dirs)

    # snap-fit clips on the lower cell's top-face edges, pulling the upper block down
    if model.clips:
        clip_iface = all_iface if model.ground_clips else np.flatnonzero(~on_ground)
        edges = []
        for offset in CLIP_EDGES_CELLS:
            cols = b.columns(clip_iface.size, settings.beta, 0.0, INF, iface_step[clip_iface])
            points = at(clip_iface, np.broadcast_to(np.asarray(offset), (clip_iface.size, 2)))
            on_both(cols, clip_iface, points, np.broadcast_to(-up_dir, points.shape))
            edges.append(cols)
        for axis in (0, 1):
            pair = [edges[e] for e, a in enumerate(CLIP_AXIS_OF_EDGE) if a == axis]
            group_cols.append(np.column_stack(pair))
            group_ifaces.append(clip_iface)
            group_axes.append(np.full(clip_iface.size, axis, dtype=np.int64))

    # neighbour presses between same-layer side contacts: push the high block along +axis
    n_h = topo.side_cell.size
    side_col = b.columns(
        n_h, 0.0, 0.0, INF, np.maximum(step_of[topo.side_lo], step_of[topo.side_hi])
    )
    face = cells[topo.side_cell] + 0.5
    face[np.arange(n_h), topo.side_axis] += 0.5
    face = face * scale
    face[:, 2] += model.side_press_dz_m / model.moment_scale_m
    dirs = np.zeros((n_h, 3))
    dirs[np.arange(n_h), topo.side_axis] = 1.0
    b.wrench(side_col, topo.side_hi, face, dirs)
    b.wrench(side_col, topo.side_lo, face, -dirs)

    # per block: residuals and largest tension
    residual = b.columns(
        RESIDUALS_PER_BLOCK * n_blocks, 1.0, 0.0, INF, np.repeat(step_of, RESIDUALS_PER_BLOCK)
    )
    residual = residual.reshape(n_blocks, RESIDUALS_PER_BLOCK)
    capacity = model.tension_capacity_n(settings)
    max_tension = b.columns(
        n_blocks, settings.alpha, 0.0, capacity if model.tension_in_lp else INF, step_of
    )

    # balance rows (gravity only): contact forces + r+ - r- = minus the weight's wrench
    rhs = np.zeros(ROWS_PER_BLOCK * n_blocks)
    rhs[2::ROWS_PER_BLOCK] = structure.mass_kg * GRAVITY_M_PER_S2
    balance = b.rows(rhs, rhs.copy(), np.repeat(step_of, ROWS_PER_BLOCK))
    b.entries(balance, residual[:, 0::2].ravel(), np.ones(balance.size))
    b.entries(balance, residual[:, 1::2].ravel(), -np.ones(balance.size))

    # tension group rows: sum(group) - m_owner <= 0
    g_iface = np.concatenate(group_ifaces) if group_ifaces else _EMPTY_I
    g_axis = np.concatenate(group_axes) if group_axes else _EMPTY_I
    g_rows = b.rows(np.full(g_iface.size, -INF), np.zeros(g_iface.size), iface_step[g_iface])
    member_col = np.concatenate([c.ravel() for c in group_cols]) if group_cols else _EMPTY_I
    sizes = [c.shape for c in group_cols]
    starts = np.cumsum([0] + [n for n, _ in sizes])
    member = (
        np.concatenate(
            [np.repeat(np.arange(s, s + n), w) for s, (n, w) in zip(starts, sizes, strict=False)]
        ).astype(np.int64)
        if group_cols
        else _EMPTY_I
    )
    b.entries(g_rows[member], member_col, np.ones(member.size))
    b.entries(g_rows, max_tension[up[g_iface]], -np.ones(g_iface.size))

    # crushing rows: presses through each block's bottom, and top, <= C_max
    press_col = np.concatenate(press_cols) if press_cols else _EMPTY_I
    press_iface = np.concatenate(press_ifaces) if press_ifaces else _EMPTY_I
    crush = _EMPTY_I
    if model.crushing:
        bound = np.full(2 * n_blocks, settings.c_max_n)
        crush = b.rows(np.full(2 * n_blocks, -INF), bound, np.tile(step_of, 2))
        p_up, p_low = up[press_iface], low[press_iface]
        below = p_low != GROUND
        b.entries(crush[p_up], press_col, np.ones(press_col.size))
        b.entries(crush[n_blocks + p_low[below]], press_col[below], np.ones(int(below.sum())))

    matrix, col_new, row_new, bounds, col_step, row_step = b.pack()
    return LpModel(
        matrix=matrix,
        col_cost=bounds["cost"],
        col_lower=bounds["col_lower"],
        col_upper=bounds["col_upper"],
        row_lower=bounds["row_lower"],
        row_upper=bounds["row_upper"],
        col_step=col_step,
        row_step=row_step,
        balance_rows=row_new[balance],
        residual_cols=col_new[residual],
        max_tension_col=col_new[max_tension],
        crush_rows=row_new[crush],
        press_col=col_new[press_col],
        press_iface=press_iface,
        pull_col=col_new[np.concatenate(pull_cols)] if pull_cols else _EMPTY_I,
        group_member_col=col_new[member_col],
        group_member=member,
        group_iface=g_iface,
        group_axis=g_axis,
        side_col=col_new[side_col],
        iface_step=iface_step,
        tension_capacity_n=capacity,
    )


def load_rhs(
    structure: IndexedStructure,
    topo: Topology,
    model: ConnectionModel,
    cell: NDArray[np.int64],
    force_n: NDArray[np.float64],
) -> NDArray[np.float64]:
    """(5B,) block-major right-hand side of downward loads ``force_n`` (n,) newtons on the top
    faces of cells ``cell`` (n,) (indices into ``structure.cells``); map to rows with
    ``LpModel.balance_rows``. The contacts must supply minus the loads' wrench."""
    n_blocks = structure.n_blocks
    out = np.zeros(ROWS_PER_BLOCK * n_blocks)
    if cell.size == 0:
        return out
    scale = _scales(model)
    blocks = structure.owner[cell]
    lever = (structure.cells[cell].astype(np.float64) + 0.5 - topo.com_cells[blocks]) * scale
    for row, vals in ((2, force_n), (3, lever[:, 1] * force_n), (4, -lever[:, 0] * force_n)):
        out[row::ROWS_PER_BLOCK] += np.bincount(blocks, weights=vals, minlength=n_blocks)
    return out
