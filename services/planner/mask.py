"""The action mask of Appendix B.4: which placements of a table are legal in a build state.

A placement is legal only if it passes all six predicates:

1. **No overlap**: no cell of it is already filled.
2. **Column clear**: in every column of its footprint nothing is filled above its own top cell
   in that column, so the arm can bring it straight down.
3. **Layer order**: the layer just below its lowest cell holds no unfilled required cell.
4. **Stagger safety**: no cell of an upper course that its own lower course does not cover
   sits over an unfilled required cell, which it would seal off.
5. **Support**: at least one of its cells rests on the floor (where the workspace's floor
   carries it) or on a filled cell directly below that is not its own.
6. **Residual guard**: it leaves no unfillable residue in the layers it touches. Every block
   course is a union of 2-wide rectangles with an even number of cells, half on each colour
   of the layer's checkerboard, so after the placement every unfilled required cell next to
   it must lie in a 2x2 window of free allowed cells (no one-cell-wide slit), and, in a layer
   without optional scaffold, each 4-connected region of unfilled required cells it borders
   must hold an even number of cells, as many on each colour. These are necessary conditions
   for the layer to be finished, checked only on the regions the placement changes.

``required`` are the cells the build must cover (the target); ``allowed`` the cells a block may
occupy (the target, plus any scaffold a grown target offers, §3.4). ``legal_fast`` is a numba
kernel over precomputed per-placement tables; ``legal_reference`` states each predicate in
plain Python on cell sets, and the tests check that the two agree on random states.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from services.planner.placements import PlacementTable, unravel


@dataclass(frozen=True)
class MaskTables:
    """Per-placement data the kernel reads, all int64, padded with a large negative value.

    cols, col_tops: (n, k) the footprint columns (x * W + y) and the placement's top z in each.
    seats: (n, k) for every cell whose cell below is not its own: that cell's linear index, or
    -1 - (x * W + y) when it sits on the floor. seals: (n, k) the cells below upper-course
    cells not over its own lower course. z_lo, z_hi: (n,) its lowest and highest layer.
    """

    cols: NDArray[np.int64]
    col_tops: NDArray[np.int64]
    n_cols: NDArray[np.int64]
    seats: NDArray[np.int64]
    n_seats: NDArray[np.int64]
    seals: NDArray[np.int64]
    n_seals: NDArray[np.int64]
    z_lo: NDArray[np.int64]
    z_hi: NDArray[np.int64]


_PAD = np.iinfo(np.int64).min

TILE_CHECK_MAX_CELLS = 256
"""Largest free region (cells of one layer) the residual guard tiles exactly; larger regions
get only the necessary parity, colour and slit tests."""

TILE_CHECK_NODE_BUDGET = 4000
"""Rectangles the exact tiling of one region may try before the guard gives it the benefit of
the doubt (counts as tileable)."""

RECTANGLES = np.array([[2, 2], [2, 3], [3, 2], [2, 4], [4, 2]], dtype=np.int64)
"""(dx, dy) sizes of the rectangles every block course is a union of: a 2x8 or 2x12 chain
course is 2x4s end to end, the cross stagger's course a 3x2."""


def _pad(rows: list[list[int]]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    width = max([len(r) for r in rows] + [1])
    out = np.full((len(rows), width), _PAD, dtype=np.int64)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out, np.array([len(r) for r in rows], dtype=np.int64)


def mask_tables(table: PlacementTable) -> MaskTables:
    """Precompute the kernel's per-placement data for ``table``."""
    W = table.size
    cols: list[list[int]] = []
    tops: list[list[int]] = []
    seats: list[list[int]] = []
    seals: list[list[int]] = []
    z_lo = np.zeros(len(table), dtype=np.int64)
    z_hi = np.zeros(len(table), dtype=np.int64)
    for i in range(len(table)):
        cells = table.cells_xyz(i)
        own = {tuple(c) for c in cells.tolist()}
        column_top: dict[tuple[int, int], int] = {}
        lowest_in_column: dict[tuple[int, int], int] = {}
        for x, y, z in own:
            column_top[(x, y)] = max(column_top.get((x, y), -1), z)
            lowest_in_column[(x, y)] = min(lowest_in_column.get((x, y), W), z)
        z_min = int(cells[:, 2].min())
        cols.append([x * W + y for x, y in column_top])
        tops.append(list(column_top.values()))
        seat_row: list[int] = []
        seal_row: list[int] = []
        for x, y, z in sorted(own):
            if (x, y, z - 1) in own:
                continue
            seat_row.append(-1 - (x * W + y) if z == 0 else (x * W + y) * W + z - 1)
            if z > z_min:  # an upper-course cell with no cell of its own below
                seal_row.append((x * W + y) * W + z - 1)
        seats.append(seat_row)
        seals.append(seal_row)
        z_lo[i] = z_min
        z_hi[i] = int(cells[:, 2].max())
    cols_a, n_cols = _pad(cols)
    tops_a, _ = _pad(tops)
    seats_a, n_seats = _pad(seats)
    seals_a, n_seals = _pad(seals)
    return MaskTables(cols_a, tops_a, n_cols, seats_a, n_seats, seals_a, n_seals, z_lo, z_hi)


@numba.njit(cache=True)
def _tileable(
    region: NDArray[np.int64], n: int, W: int, rects: NDArray[np.int64], budget: int
) -> bool:
    """Exact cover of the region's cells (x * W + y, first n of ``region``) by ``rects``.

    Depth-first on bit rows (one int64 of y bits per x): the first uncovered cell in (x, y)
    order must be some rectangle's minimum corner."""
    rows = np.zeros(W, dtype=np.int64)
    for k in range(n):
        rows[region[k] // W] |= np.int64(1) << (region[k] % W)
    return _tileable_rows(rows, n, W, rects, budget)


@numba.njit(cache=True)
def _tileable_rows(
    region_rows: NDArray[np.int64], n: int, W: int, rects: NDArray[np.int64], budget: int
) -> bool:
    """``_tileable`` on a region given as bit rows (bit y of ``region_rows[x]``), n cells."""
    if n == 0:
        return True
    if n % 2:
        return False
    rows = region_rows.copy()
    max_depth = n // 4 + 1
    depth_x = np.empty(max_depth, dtype=np.int64)
    depth_y = np.empty(max_depth, dtype=np.int64)
    depth_rect = np.empty(max_depth, dtype=np.int64)
    x = 0
    while rows[x] == 0:
        x += 1
    y = 0
    while not (rows[x] >> y) & 1:
        y += 1
    depth = 0
    depth_x[0], depth_y[0], depth_rect[0] = x, y, -1
    nodes = 0
    while True:
        cx, cy, r = depth_x[depth], depth_y[depth], depth_rect[depth]
        if r >= 0:  # lift the rectangle tried last at this depth
            m = ((np.int64(1) << rects[r, 1]) - 1) << cy
            for ex in range(rects[r, 0]):
                rows[cx + ex] |= m
        r += 1
        while r < rects.shape[0]:
            sx, sy = rects[r, 0], rects[r, 1]
            if cx + sx <= W and cy + sy <= W:
                m = ((np.int64(1) << sy) - 1) << cy
                fits = True
                for ex in range(sx):
                    if rows[cx + ex] & m != m:
                        fits = False
                        break
                if fits:
                    break
            r += 1
        if r == rects.shape[0]:
            if depth == 0:
                return False
            depth -= 1
            continue
        depth_rect[depth] = r
        m = ((np.int64(1) << rects[r, 1]) - 1) << cy
        for ex in range(rects[r, 0]):
            rows[cx + ex] &= ~m
        nodes += 1
        if nodes > budget:
            return True
        if _stranded(rows, W, cx - 1, cx + rects[r, 0] + 1):
            continue  # a cell next to it lost its last 2x2 window: try the next rectangle
        x = cx
        while x < W and rows[x] == 0:
            x += 1
        if x == W:
            return True
        y = 0
        while not (rows[x] >> y) & 1:
            y += 1
        depth += 1
        depth_x[depth], depth_y[depth], depth_rect[depth] = x, y, -1


@numba.njit(cache=True)
def _stranded(rows: NDArray[np.int64], W: int, x_from: int, x_to: int) -> bool:
    """Whether some cell of rows x_from..x_to-1 lies in no 2x2 window of ``rows``' cells (no
    rectangle can cover it, so the region cannot be tiled)."""
    for x in range(max(x_from, 0), min(x_to, W)):
        if rows[x] == 0:
            continue
        cov = np.int64(0)
        if x > 0:
            w2 = rows[x - 1] & (rows[x - 1] >> 1) & rows[x] & (rows[x] >> 1)
            cov |= w2 | (w2 << 1)
        if x < W - 1:
            w2 = rows[x] & (rows[x] >> 1) & rows[x + 1] & (rows[x + 1] >> 1)
            cov |= w2 | (w2 << 1)
        if rows[x] & ~cov:
            return True
    return False


tileable = _tileable
"""The residual guard's exact tiling test, for other modules: ``tileable(region, n, W, rects,
budget)`` with region the first n cells (x * W + y) of one layer's region."""


@numba.njit(cache=True)
def _popcount(v: int) -> int:
    c = 0
    while v:
        v &= v - 1
        c += 1
    return c


@numba.njit(cache=True)
def _free_rows(
    W: int, occ: NDArray[np.bool_], cells_ok: NDArray[np.bool_], out: NDArray[np.int64]
) -> None:
    """out[z, x]: bit y set where cell (x, y, z) is in ``cells_ok`` and not filled."""
    out[:, :] = 0
    for x in range(W):
        for y in range(W):
            base = (x * W + y) * W
            bit = np.int64(1) << y
            for z in range(W):
                if cells_ok[base + z] and not occ[base + z]:
                    out[z, x] |= bit


@numba.njit(cache=True)
def _residual_ok(
    i: int, cells: NDArray[np.int64], n_cells: NDArray[np.int64],
    z_lo: NDArray[np.int64], z_hi: NDArray[np.int64], W: int,
    free_allowed: NDArray[np.int64], free_required: NDArray[np.int64],
    parity_layer: NDArray[np.bool_], rects: NDArray[np.int64], max_cells: int, budget: int,
    B: NDArray[np.int64], A: NDArray[np.int64], R: NDArray[np.int64], S: NDArray[np.int64],
    comp: NDArray[np.int64], cov: NDArray[np.int64],
) -> bool:  # fmt: skip
    """The residual guard on bit rows (one int64 of y bits per x) of each layer it touches:
    every region of unfilled required cells next to the placement lies in 2x2 windows of free
    allowed cells and, in a layer without scaffold, is even, colour-balanced and tileable."""
    full = (np.int64(1) << W) - 1
    even_bits = np.int64(0)
    for y in range(0, W, 2):
        even_bits |= np.int64(1) << y
    odd_bits = full & ~even_bits
    for z in range(z_lo[i], z_hi[i] + 1):
        B[:] = 0
        for k in range(n_cells[i]):
            c = cells[i, k]
            if c % W == z:
                B[c // (W * W)] |= np.int64(1) << ((c // W) % W)
        any_seed = False
        for x in range(W):
            A[x] = free_allowed[z, x] & ~B[x]
            R[x] = free_required[z, x] & ~B[x]
            grown = ((B[x] << 1) | (B[x] >> 1)) & full
            if x > 0:
                grown |= B[x - 1]
            if x < W - 1:
                grown |= B[x + 1]
            S[x] = grown & R[x]
            if S[x]:
                any_seed = True
        if not any_seed:
            continue
        for x in range(W):  # cells inside some 2x2 window of free allowed cells
            cov[x] = 0
        for x in range(W - 1):
            w2 = A[x] & (A[x] >> 1) & A[x + 1] & (A[x + 1] >> 1)
            cov[x] |= w2 | (w2 << 1)
            cov[x + 1] |= w2 | (w2 << 1)
        for x0 in range(W):
            while S[x0]:
                low = S[x0] & -S[x0]
                comp[:] = 0
                comp[x0] = low
                changed = True
                while changed:  # flood the region of unfilled required cells from the seed
                    changed = False
                    for x in range(W):
                        grown = comp[x] | ((comp[x] << 1) & full) | (comp[x] >> 1)
                        if x > 0:
                            grown |= comp[x - 1]
                        if x < W - 1:
                            grown |= comp[x + 1]
                        grown &= R[x]
                        if grown != comp[x]:
                            comp[x] = grown
                            changed = True
                count = 0
                black = 0
                for x in range(W):
                    if comp[x] & ~cov[x]:
                        return False  # a one-cell-wide slit
                    count += _popcount(comp[x])
                    black += _popcount(comp[x] & (even_bits if x % 2 == 0 else odd_bits))
                    S[x] &= ~comp[x]
                if parity_layer[z]:
                    if count % 2 or 2 * black != count:
                        return False
                    if count <= max_cells and not _tileable_rows(comp, count, W, rects, budget):
                        return False
    return True


@numba.njit(cache=True)
def _legal_kernel(
    cells: NDArray[np.int64], n_cells: NDArray[np.int64],
    cols: NDArray[np.int64], col_tops: NDArray[np.int64], n_cols: NDArray[np.int64],
    seats: NDArray[np.int64], n_seats: NDArray[np.int64],
    seals: NDArray[np.int64], n_seals: NDArray[np.int64],
    z_lo: NDArray[np.int64], z_hi: NDArray[np.int64], W: int,
    occ: NDArray[np.bool_], top: NDArray[np.int64], layer_left: NDArray[np.int64],
    required: NDArray[np.bool_], allowed: NDArray[np.bool_], floor: NDArray[np.bool_],
    parity_layer: NDArray[np.bool_], guard: bool, out: NDArray[np.bool_],
) -> int:  # fmt: skip
    free_allowed = np.zeros((W, W), dtype=np.int64)
    free_required = np.zeros((W, W), dtype=np.int64)
    if guard:
        _free_rows(W, occ, allowed, free_allowed)
        _free_rows(W, occ, required, free_required)
    B = np.zeros(W, dtype=np.int64)
    A = np.zeros(W, dtype=np.int64)
    R = np.zeros(W, dtype=np.int64)
    S = np.zeros(W, dtype=np.int64)
    comp = np.zeros(W, dtype=np.int64)
    cov = np.zeros(W, dtype=np.int64)
    n_legal = 0
    for i in range(cells.shape[0]):
        out[i] = False
        z0 = z_lo[i]
        if z0 > 0 and layer_left[z0 - 1] != 0:  # 3. layer order
            continue
        bad = False
        for k in range(n_cells[i]):  # 1. no overlap
            if occ[cells[i, k]]:
                bad = True
                break
        if bad:
            continue
        for k in range(n_cols[i]):  # 2. column clear
            if top[cols[i, k]] > col_tops[i, k]:
                bad = True
                break
        if bad:
            continue
        for k in range(n_seals[i]):  # 4. stagger safety
            s = seals[i, k]
            if required[s] and not occ[s]:
                bad = True
                break
        if bad:
            continue
        supported = False
        for k in range(n_seats[i]):  # 5. support
            s = seats[i, k]
            if (s < 0 and floor[-1 - s]) or (s >= 0 and occ[s]):
                supported = True
                break
        if not supported:
            continue
        if guard and not _residual_ok(  # 6. residual guard
            i, cells, n_cells, z_lo, z_hi, W, free_allowed, free_required, parity_layer,
            RECTANGLES, TILE_CHECK_MAX_CELLS, TILE_CHECK_NODE_BUDGET, B, A, R, S, comp, cov,
        ):  # fmt: skip
            continue
        out[i] = True
        n_legal += 1
    return n_legal


def legal_fast(
    table: PlacementTable,
    tables: MaskTables,
    occ: NDArray[np.bool_],
    top: NDArray[np.int64],
    layer_left: NDArray[np.int64],
    required: NDArray[np.bool_],
    allowed: NDArray[np.bool_],
    floor: NDArray[np.bool_],
    parity_layer: NDArray[np.bool_],
    guard: bool = True,
) -> NDArray[np.bool_]:
    """(n,) bool legality of every placement; arrays flat as ``BuildState`` keeps them."""
    out = np.zeros(len(table), dtype=bool)
    _legal_kernel(
        table.cells, table.n_cells, tables.cols, tables.col_tops, tables.n_cols,
        tables.seats, tables.n_seats, tables.seals, tables.n_seals, tables.z_lo, tables.z_hi,
        table.size, occ, top, layer_left, required, allowed, floor, parity_layer, guard, out,
    )  # fmt: skip
    return out


def legal_reference(
    table: PlacementTable,
    occ3: NDArray[np.bool_],
    required3: NDArray[np.bool_],
    allowed3: NDArray[np.bool_],
    floor2: NDArray[np.bool_],
    guard: bool = True,
) -> NDArray[np.bool_]:
    """The six predicates in plain Python on (W, W, W) / (W, W) arrays: the fast path's oracle."""
    W = table.size
    out = np.zeros(len(table), dtype=bool)
    filled: set[tuple[int, int, int]] = {(x, y, z) for x, y, z in np.argwhere(occ3).tolist()}
    need: set[tuple[int, int, int]] = {
        (x, y, z) for x, y, z in np.argwhere(required3 & ~occ3).tolist()
    }
    for i in range(len(table)):
        cells = [tuple(c) for c in unravel(table.cells[i, : table.n_cells[i]], W).tolist()]
        own = set(cells)
        z0 = min(c[2] for c in cells)
        if any(c[2] == z0 - 1 for c in need):
            continue
        if own & filled:
            continue
        if any(
            (x, y) == (fx, fy) and fz > max(c[2] for c in cells if c[:2] == (x, y))
            for x, y, _ in cells
            for fx, fy, fz in filled
        ):
            continue
        uppers = [(x, y, z) for x, y, z in cells if z > z0 and (x, y, z - 1) not in own]
        if any((x, y, z - 1) in need for x, y, z in uppers):
            continue
        seated = [(x, y, z) for x, y, z in cells if (x, y, z - 1) not in own]
        if not any(
            (z == 0 and floor2[x, y]) or (z > 0 and (x, y, z - 1) in filled) for x, y, z in seated
        ):
            continue
        if guard and not _reference_residual_ok(own, filled, need, required3, allowed3, W):
            continue
        out[i] = True
    return out


def _reference_residual_ok(
    own: set[tuple[int, int, int]],
    filled: set[tuple[int, int, int]],
    need: set[tuple[int, int, int]],
    required3: NDArray[np.bool_],
    allowed3: NDArray[np.bool_],
    W: int,
) -> bool:
    after_need = need - own
    after_filled = filled | own

    def free(x: int, y: int, z: int) -> bool:
        inside = 0 <= x < W and 0 <= y < W
        return inside and bool(allowed3[x, y, z]) and (x, y, z) not in after_filled

    for z in sorted({c[2] for c in own}):
        layer_has_scaffold = bool(np.any(allowed3[:, :, z] & ~required3[:, :, z]))
        seeds = {
            (x + dx, y + dy, z)
            for x, y, zz in own
            if zz == z
            for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))
        } & after_need
        seen: set[tuple[int, int, int]] = set()
        for seed in sorted(seeds):
            if seed in seen:
                continue
            region = {seed}
            frontier = [seed]
            while frontier:
                x, y, _ = frontier.pop()
                for n in ((x + 1, y, z), (x - 1, y, z), (x, y + 1, z), (x, y - 1, z)):
                    if n in after_need and n not in region:
                        region.add(n)
                        frontier.append(n)
            seen |= region
            for x, y, _ in region:
                windows = [
                    all(free(x0 + ex, y0 + ey, z) for ex in (0, 1) for ey in (0, 1))
                    for x0 in (x - 1, x)
                    for y0 in (y - 1, y)
                ]
                if not any(windows):
                    return False
            if not layer_has_scaffold:
                black = sum(1 for x, y, _ in region if (x + y) % 2 == 0)
                if len(region) % 2 or 2 * black != len(region):
                    return False
                if len(region) <= TILE_CHECK_MAX_CELLS and not _reference_tileable(
                    {(x, y) for x, y, _ in region}
                ):
                    return False
    return True


def _reference_tileable(region: set[tuple[int, int]]) -> bool:
    """Exact cover of ``region`` by RECTANGLES, recursive, with the kernel's node budget and its
    prune: a rectangle that leaves some cell in no 2x2 window of the rest is not pursued."""
    nodes = 0

    class _Budget(Exception):
        pass

    def cover(left: frozenset[tuple[int, int]]) -> bool:
        nonlocal nodes
        if not left:
            return True
        cx, cy = min(left)
        for sx, sy in RECTANGLES.tolist():
            rect = {(cx + ex, cy + ey) for ex in range(sx) for ey in range(sy)}
            if rect <= left:
                nodes += 1
                if nodes > TILE_CHECK_NODE_BUDGET:
                    raise _Budget
                rest = left - rect
                if not any(stranded(rest, c) for c in rest) and cover(rest):
                    return True
        return False

    def stranded(cells: frozenset[tuple[int, int]], c: tuple[int, int]) -> bool:
        x, y = c
        return not any(
            {(x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1)} <= cells
            for x0 in (x - 1, x)
            for y0 in (y - 1, y)
        )

    try:
        return cover(frozenset(region))
    except _Budget:
        return True
