"""The stance planner's A* loop as a compiled kernel (§4.4), over ``stance_tables``' codes.

``services.twin.stance.plan`` searches through this module. The loop is the one of
``services.twin.stance_reference.plan_reference``, step for step, with its per-expansion Python
overhead (tuples, dicts, heap entries, the per-geometry legality filter) moved into one numba
``@njit(cache=True)`` function, ``_astar``:

* **States** are ``stance_tables``' integer codes: each foot's E code (``4 K + spelling``), the
  heading as written and the parity; a state's key packs both K codes, the heading mod 4 and
  the parity into one int64.
* **Moves** come from ``stance_tables.relative_moves``, worked out once per *relative
  geometry* (heading mod 4, the planted key's yaw, the moving key relative to the planted key)
  with the catalog's own functions and kept process-wide in ``_Registry`` as one int table
  (``_COLUMNS``), rows in ``ACTIONS`` order per geometry, switchLeg left out. Before a search the
  registry is closed under the moves from the start's two geometries (both parities), so every
  stance the search can reach has its geometry there; the kernel looks a geometry up by binary
  search in the sorted packed keys.
* **Legality** is ``LegalityGrid``'s byte tables read at the same flat indices, evaluated on
  the fly from the grid's column prefix sums (``LegalityGrid.column_sums``) instead of materialised:
  a foot (``foot_ok``: both cells inside the region, clear with a stance's headroom, one
  supported), the swing box and a carried block's sweep (``box_clear``), with the tables' own
  flat-index semantics (a cell past the table's end reads False).
* **The heap** orders entries by (f, push count), as ``heapq`` does on the reference's
  tuples: the keys are unique, so any binary heap pops them in the same order. Entries carry
  their own g, codes, heading, parity and h; the closed flag, best g and parent link live per
  state, in growable arrays indexed by a state number that an open-addressing hash table
  (``_slot``) finds from the key.
* **Arithmetic** is the reference's, operation for operation in float64 (no fast-math), so
  every f, g and h is the same to the bit and ties break alike.

The kernel answers a status code, the expansions, the path's cost and its moves as rows
(action index, both E codes, heading, parity); ``search`` turns those into
``stance.Step`` objects. ``tests/services/twin/test_stance_equivalence.py`` holds every
answer to the reference.
"""

from __future__ import annotations

import threading
from typing import Final

import numba
import numpy as np
from numpy.typing import NDArray

from services.twin.locomotion import ACTIONS, SWING_CLEARANCE_HALF_VOXELS, SWITCH_LEG, Action
from services.twin.stance_tables import SPELLING_START, LegalityGrid, relative_moves
from services.twin.world import LEFT, N_HEADINGS, STANCE_HEADROOM_HALF_VOXELS, Foot, Stance

FOUND: Final[int] = 0
BUDGET_SPENT: Final[int] = 1
EXHAUSTED: Final[int] = 2
MISSING_GEOMETRY: Final[int] = 3
"""Kernel status codes; the last asks ``search`` to register a geometry and search again (the
registry's closure makes it unreachable in practice)."""

GEOMETRY_SPAN: Final[int] = 1 << 16
"""Packing radix of a relative key's i, j and h (offset by half of it) in a geometry key."""

_ACTION_INDEX: Final[dict[str, int]] = {a.name: n for n, a in enumerate(ACTIONS)}
_SWITCH_INDEX: Final[int] = _ACTION_INDEX[SWITCH_LEG.name]

# Columns of a move row (``_Registry``), all relative to the planted foot's key.
(
    _ACT,  # index into ACTIONS
    _LI, _LJ, _LH, _LYAW,  # landing foot as spelt; its yaw is also the new heading
    _SI, _SJ, _FLOOR, _SNI, _SNJ,  # swing box: low corner and columns
    _CI, _CJ, _CNI, _CNJ, _LO, _HI,  # carried block's sweep: columns and soles before lift
    _KI, _KJ, _KYAW, _SPELL,  # landing key (its h is _LH) and spelling (0 key's, 1 other end)
    _CX, _CY,  # landing stripe centre, half cells
    _FLIPS,  # the parity flips
    _COLUMNS,
) = range(24)  # fmt: skip

Geometry = tuple[int, int, int, int, int, int]
"""A relative geometry: (heading mod 4, planted key's yaw, moving key's di, dj, dh, yaw)."""


def geometry_key(heading4: int, p_yaw: int, di: int, dj: int, dh: int, m_yaw: int) -> int:
    """The packed int64 naming a relative geometry (the kernel's ``_pack`` in Python)."""
    half = GEOMETRY_SPAN // 2
    span = GEOMETRY_SPAN
    return (
        (((heading4 * 2 + p_yaw) * span + di + half) * span + dj + half) * span + dh + half
    ) * 2 + m_yaw


_pack = numba.njit(cache=True)(geometry_key)


class _Registry:
    """Every relative geometry met so far and its geometrically legal moves, process-wide, as
    the kernel's sorted key array, row ranges, move rows and costs."""

    def __init__(self) -> None:
        self._rows: dict[int, list[list[int]]] = {}
        self._costs: dict[int, list[float]] = {}
        self._lock = threading.Lock()
        empty = np.zeros(0, np.int64)
        self.tables: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64],
                           NDArray[np.int64], NDArray[np.float64]] = (
            empty, empty, empty, np.zeros((0, _COLUMNS), np.int64), np.zeros(0, np.float64)
        )  # fmt: skip
        """(sorted geometry keys, row starts, row ends, move rows, move costs), replaced whole
        so that a search always reads one consistent set."""
        self._published: frozenset[int] = frozenset()
        """The geometry keys ``tables`` holds (replaced right after it)."""

    def ensure(self, seeds: list[Geometry]) -> None:
        """Register the seeds and every geometry reachable from them by the catalog's moves
        and switchLeg (the search's states stay in this closure), then rebuild the arrays if
        anything was new."""
        if all(geometry_key(*g) in self._published for g in seeds):
            return
        with self._lock:
            self._close(list(seeds))

    def _close(self, todo: list[Geometry]) -> None:
        """``ensure``'s work, under the lock."""
        grew = False
        while todo:
            g = todo.pop()
            key = geometry_key(*g)
            if key in self._rows:
                continue
            grew = True
            heading4, p_yaw, di, dj, dh, m_yaw = g
            assert all(abs(c) < GEOMETRY_SPAN // 2 for c in (di, dj, dh))
            rows: list[list[int]] = []
            costs: list[float] = []
            for m in relative_moves(heading4, p_yaw, (di, dj, dh, m_yaw)):
                li, lj, lh, lyaw = m.landed
                ki, kj, _, kyaw = m.landed_key
                rows.append([
                    _ACTION_INDEX[m.action.name], li, lj, lh, lyaw, *m.swing, *m.sweep,
                    ki, kj, kyaw, 0 if lyaw < 2 else 1, *m.landed_centre2,
                    int(m.action.flips_parity),
                ])  # fmt: skip
                costs.append(m.action.cost)
                nh = lyaw % N_HEADINGS
                if m.action.flips_parity:  # the old planted foot swings next
                    todo.append((nh, kyaw, -ki, -kj, -lh, p_yaw))
                else:
                    todo.append((nh, p_yaw, ki, kj, lh, kyaw))
            todo.append((heading4, m_yaw, -di, -dj, -dh, p_yaw))  # switchLeg
            self._rows[key] = rows
            self._costs[key] = costs
        if not grew:
            return
        order = sorted(self._rows)
        lengths = np.array([len(self._rows[k]) for k in order], np.int64)
        ends = np.cumsum(lengths)
        every = [r for k in order for r in self._rows[k]]
        self.tables = (
            np.array(order, np.int64),
            ends - lengths,
            ends,
            np.array(every, np.int64).reshape(-1, _COLUMNS),
            np.array([c for k in order for c in self._costs[k]], np.float64),
        )
        self._published = frozenset(order)


_REGISTRY: Final[_Registry] = _Registry()

_LEFT: Final[NDArray[np.int64]] = np.array([LEFT[y] for y in range(N_HEADINGS)], np.int64)


@numba.njit(cache=True)
def _clear(cum: NDArray[np.int32], q: int, s_i: int, s_j: int, h0: int, n_half: int) -> bool:
    """``LegalityGrid._clear(n_half)`` at flat index q (within the grid): the column clear
    from h up to h + n_half, never below ground."""
    a = q // s_i
    rest = q - a * s_i
    b = rest // s_j
    h = rest - b * s_j + h0
    if h < 0:
        return False
    if n_half <= 0:
        return True
    return bool(cum[a, b, h + n_half] == cum[a, b, h])


@numba.njit(cache=True)
def _box_clear(
    cum: NDArray[np.int32], p: int, n_i: int, n_j: int, n_half: int,
    s_i: int, s_j: int, h0: int, size: int,
) -> bool:  # fmt: skip
    """``LegalityGrid.box_clear(n_i, n_j, n_half)[p]``: every column of the box clear from
    h up to h + n_half (``_clear``), with the table's flat-index semantics: column j + b past
    the grid's last carries into the next i, and a cell past the table's end reads False."""
    if n_i <= 0 or n_j <= 0:
        return True
    g_j, g_i = s_i // s_j, size // s_i
    a = p // s_i
    rest = p - a * s_i
    b = rest // s_j
    h = rest - b * s_j + h0
    if h < 0:
        return False
    for da in range(n_i):
        for db in range(n_j):
            ai, bj = a + da, b + db
            while bj >= g_j:
                bj -= g_j
                ai += 1
            if ai >= g_i:
                return False
            if n_half > 0 and cum[ai, bj, h + n_half] != cum[ai, bj, h]:
                return False
    return True


@numba.njit(cache=True)
def _cell(
    cum: NDArray[np.int32], solid: NDArray[np.bool_], q: int, s_i: int, s_j: int, h0: int,
    i0: int, j0: int, region: NDArray[np.int64],
) -> tuple[bool, bool]:  # fmt: skip
    """(free, support) of ``LegalityGrid._standable`` at flat index q: inside the region and
    clear with a stance's headroom; a sole there supported by a solid slab (the ground at
    h = 0)."""
    a = q // s_i
    rest = q - a * s_i
    b = rest // s_j
    h = rest - b * s_j + h0
    i, j = a + i0, b + j0
    if h == 0:
        support = True
    elif h > 0 and h - 1 < solid.shape[2]:
        support = solid[a, b, h - 1]
    else:
        support = False
    inside = region[0] <= i <= region[1] and region[2] <= j <= region[3] and 0 <= h <= region[4]
    free = inside and _clear(cum, q, s_i, s_j, h0, STANCE_HEADROOM_HALF_VOXELS)
    return free, support


@numba.njit(cache=True)
def _foot_ok(
    cum: NDArray[np.int32], solid: NDArray[np.bool_], p: int, yaw: int,
    left: NDArray[np.int64], s_i: int, s_j: int, h0: int, i0: int, j0: int, size: int,
    region: NDArray[np.int64],
) -> bool:  # fmt: skip
    """``LegalityGrid.foot_ok(yaw)[p]``: the stripe with index cell p in the region and legal
    (both cells free, one supported)."""
    free, support = _cell(cum, solid, p, s_i, s_j, h0, i0, j0, region)
    if not free:
        return False
    y = yaw % 4
    q = p + left[y, 0] * s_i + left[y, 1] * s_j
    if q < 0 or q >= size:
        return False
    free2, support2 = _cell(cum, solid, q, s_i, s_j, h0, i0, j0, region)
    return free2 and (support or support2)


@numba.njit(cache=True)
def _slot(table: NDArray[np.int64], skey: NDArray[np.int64], key: int) -> int:
    """The slot of ``key`` in an open-addressing table of state indices (-1: empty), linear
    probing from a multiplicative hash: the key's own slot, or the empty one it would take."""
    mask = table.size - 1
    slot = ((key ^ (key >> 31)) * 0x5851F42D4C957F2D >> 17) & mask
    while True:
        s = table[slot]
        if s < 0 or skey[s] == key:
            return int(slot)
        slot = (slot + 1) & mask


@numba.njit(cache=True)
def _rehashed(skey: NDArray[np.int64], n: int, size: int) -> NDArray[np.int64]:
    """A table of ``size`` slots (a power of two) holding states 0 .. n - 1."""
    table = np.full(size, -1, np.int64)
    for s in range(n):
        table[_slot(table, skey, skey[s])] = s
    return table


@numba.njit(cache=True)
def _less(ef: NDArray[np.float64], x: int, y: int) -> bool:
    """Heap order: f, then push count (the entry index)."""
    return ef[x] < ef[y] or (ef[x] == ef[y] and x < y)


@numba.njit(cache=True)
def _sift_up(heap: NDArray[np.int64], pos: int, ef: NDArray[np.float64]) -> None:
    item = heap[pos]
    while pos > 0:
        up = (pos - 1) >> 1
        if _less(ef, item, heap[up]):
            heap[pos] = heap[up]
            pos = up
        else:
            break
    heap[pos] = item


@numba.njit(cache=True)
def _sift_down(heap: NDArray[np.int64], n: int, ef: NDArray[np.float64]) -> None:
    pos = 0
    item = heap[0]
    while True:
        child = 2 * pos + 1
        if child >= n:
            break
        if child + 1 < n and _less(ef, heap[child + 1], heap[child]):
            child += 1
        if _less(ef, heap[child], item):
            heap[pos] = heap[child]
            pos = child
        else:
            break
    heap[pos] = item


@numba.njit(cache=True)
def _grown_f(a: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.empty(2 * a.size, a.dtype)
    out[: a.size] = a
    return out


@numba.njit(cache=True)
def _grown_i(a: NDArray[np.int64]) -> NDArray[np.int64]:
    out = np.empty(2 * a.size, a.dtype)
    out[: a.size] = a
    return out


@numba.njit(cache=True)
def _astar(
    cum: NDArray[np.int32],
    solid: NDArray[np.bool_],
    grid: NDArray[np.int64],
    region: NDArray[np.int64],
    geo_keys: NDArray[np.int64],
    geo_starts: NDArray[np.int64],
    geo_ends: NDArray[np.int64],
    moves: NDArray[np.int64],
    costs: NDArray[np.float64],
    left: NDArray[np.int64],
    goal: NDArray[np.int64],
    start: NDArray[np.int64],
    h_start: float,
    weight: float,
    wrong_facing: float,
    switch_cost: float,
    switch_action: int,
    carry: NDArray[np.int64],
    budget: int,
) -> tuple[int, int, float, NDArray[np.int64]]:
    """§4.4's weighted A* (the module docstring). grid: (i0, j0, h0, stride_i, stride_j,
    size); region: (i_min, i_max, j_min, j_max, h_max); goal: (goal K code, centre2 x, y, sole
    h, heading or -1, parity or -1); start: (K codes of both feet, heading, parity); carry:
    (carrying 0/1, lift, height). Returns (status, expanded, cost, path rows (action, E codes
    of both feet, heading, parity)), or on MISSING_GEOMETRY the geometry in the path's first
    row."""
    i0, j0, h0, s_i, s_j, size = grid[0], grid[1], grid[2], grid[3], grid[4], grid[5]
    k_goal, gx, gy, gh = goal[0], goal[1], goal[2], goal[3]
    goal_heading, goal_moving = goal[4], goal[5]
    carrying, lift, height = carry[0] != 0, carry[1], carry[2]
    n_k = 2 * size
    # Per state: key, closed, best g, parent state and the link's (action, E codes, heading,
    # parity); ``table`` finds a key's state (``_slot``), at most half full.
    cap_s = 1024
    table = np.full(2 * cap_s, -1, np.int64)
    skey = np.empty(cap_s, np.int64)
    closed = np.zeros(cap_s, np.int64)
    best = np.empty(cap_s, np.float64)
    link = np.empty((cap_s, 6), np.int64)
    # Per heap entry (its index is its push count): f, g, h, and state, E codes, heading, parity.
    cap_e = 4096
    ef = np.empty(cap_e, np.float64)
    eg = np.empty(cap_e, np.float64)
    eh = np.empty(cap_e, np.float64)
    ei = np.empty((cap_e, 5), np.int64)
    heap = np.empty(cap_e, np.int64)
    n_heap = 0
    n_states = 0
    n_entries = 0

    k0, k1, heading0, moving0 = start[0], start[1], start[2], start[3]
    key = ((k0 * n_k + k1) * 4 + heading0 % 4) * 2 + moving0
    table[_slot(table, skey, key)] = 0
    skey[0] = key
    closed[0] = 0
    best[0] = 0.0
    link[0, 0] = -1
    n_states = 1
    ef[0], eg[0], eh[0] = weight * h_start, 0.0, h_start
    ei[0, 0], ei[0, 1], ei[0, 2] = 0, 4 * k0 + SPELLING_START, 4 * k1 + SPELLING_START + 1
    ei[0, 3], ei[0, 4] = heading0, moving0
    heap[0] = 0
    n_heap, n_entries = 1, 1
    expanded = 0
    while n_heap > 0 and expanded < budget:
        x = heap[0]
        n_heap -= 1
        if n_heap > 0:
            heap[0] = heap[n_heap]
            _sift_down(heap, n_heap, ef)
        state = ei[x, 0]
        key = skey[state]
        if closed[state]:
            continue
        closed[state] = 1
        g, h = eg[x], eh[x]
        e0, e1, heading, moving = ei[x, 1], ei[x, 2], ei[x, 3], ei[x, 4]
        heading4 = heading % 4
        k0, k1 = e0 >> 2, e1 >> 2
        if (
            (goal_heading < 0 or heading4 == goal_heading)
            and (goal_moving < 0 or moving == goal_moving)
            and (k0 == k_goal or k1 == k_goal)
        ):
            n = 0
            s = state
            while link[s, 0] >= 0:
                n += 1
                s = link[s, 0]
            path = np.empty((n, 5), np.int64)
            s = state
            for r in range(n - 1, -1, -1):
                path[r, :] = link[s, 1:]
                s = link[s, 0]
            return FOUND, expanded, g, path
        expanded += 1
        if moving:
            k_moving, k_planted, e_planted = k1, k0, e0
        else:
            k_moving, k_planted, e_planted = k0, k1, e1
        pf = k_planted >> 1
        p_yaw = k_planted & 1
        pa = pf // s_i
        pb = (pf - pa * s_i) // s_j
        ph = pf - pa * s_i - pb * s_j + h0
        pi, pj = pa + i0, pb + j0
        mf = k_moving >> 1
        ma = mf // s_i
        mb = (mf - ma * s_i) // s_j
        mh = mf - ma * s_i - mb * s_j + h0
        m_yaw = k_moving & 1
        gkey = _pack(heading4, p_yaw, ma - pa, mb - pb, mh - ph, m_yaw)
        gid = np.searchsorted(geo_keys, gkey)
        if gid >= geo_keys.size or geo_keys[gid] != gkey:
            miss = np.empty((1, 5), np.int64)
            miss[0, 0], miss[0, 1], miss[0, 2] = heading4, p_yaw, ma - pa
            miss[0, 3], miss[0, 4] = mb - pb, (mh - ph) * 2 + m_yaw
            return MISSING_GEOMETRY, expanded, 0.0, miss
        lx, ly = left[p_yaw, 0], left[p_yaw, 1]
        h_planted = 0.25 * (abs(2 * pi + lx - gx) + abs(2 * pj + ly - gy)) + 0.25 * abs(ph - gh)
        for m in range(geo_starts[gid], geo_ends[gid]):
            p = pf + moves[m, _LI] * s_i + moves[m, _LJ] * s_j + moves[m, _LH]
            yaw = moves[m, _LYAW]
            if not _foot_ok(cum, solid, p, yaw, left, s_i, s_j, h0, i0, j0, size, region):
                continue
            p = pf + moves[m, _SI] * s_i + moves[m, _SJ] * s_j + moves[m, _FLOOR]
            if not _box_clear(cum, p, moves[m, _SNI], moves[m, _SNJ], SWING_CLEARANCE_HALF_VOXELS,
                              s_i, s_j, h0, size):  # fmt: skip
                continue
            if carrying:
                lo, hi = moves[m, _LO] + lift, moves[m, _HI] + lift
                low, top = min(lo, hi), max(lo, hi)
                p = pf + moves[m, _CI] * s_i + moves[m, _CJ] * s_j + low
                if not _box_clear(cum, p, moves[m, _CNI], moves[m, _CNJ], top + height - low,
                                  s_i, s_j, h0, size):  # fmt: skip
                    continue
            off = moves[m, _KI] * s_i + moves[m, _KJ] * s_j + moves[m, _LH]
            e_landed = 8 * pf + 4 * (2 * off + moves[m, _KYAW]) + moves[m, _SPELL]
            k_landed = e_landed >> 2
            new_heading = moves[m, _LYAW]
            h_landed = 0.25 * (
                abs(2 * pi + moves[m, _CX] - gx) + abs(2 * pj + moves[m, _CY] - gy)
            ) + (0.25 * abs(ph + moves[m, _LH] - gh))
            g2 = g + costs[m]
            mv2 = 1 - moving if moves[m, _FLIPS] else moving
            if moving:
                a, b, key2 = e_planted, e_landed, (k_planted * n_k + k_landed) * 4
            else:
                a, b, key2 = e_landed, e_planted, (k_landed * n_k + k_planted) * 4
            key2 = (key2 + new_heading) * 2 + mv2
            slot = _slot(table, skey, key2)
            s2 = table[slot]
            if s2 >= 0:
                if closed[s2] or g2 >= best[s2]:
                    continue
            else:
                if n_states == closed.size:
                    closed, best, skey = _grown_i(closed), _grown_f(best), _grown_i(skey)
                    bigger = np.empty((2 * link.shape[0], 6), np.int64)
                    bigger[: link.shape[0]] = link
                    link = bigger
                s2 = n_states
                n_states += 1
                skey[s2] = key2
                closed[s2] = 0
                table[slot] = s2
                if 2 * n_states > table.size:
                    table = _rehashed(skey, n_states, 2 * table.size)
            best[s2] = g2
            link[s2, 0], link[s2, 1], link[s2, 2], link[s2, 3] = state, moves[m, _ACT], a, b
            link[s2, 4], link[s2, 5] = new_heading, mv2
            h2 = min(h_landed, h_planted)
            if goal_heading >= 0 and new_heading != goal_heading:
                h2 += wrong_facing
            if n_entries == ef.size:
                ef, eg, eh, heap = _grown_f(ef), _grown_f(eg), _grown_f(eh), _grown_i(heap)
                bigger = np.empty((2 * ei.shape[0], 5), np.int64)
                bigger[: ei.shape[0]] = ei
                ei = bigger
            x2 = n_entries
            n_entries += 1
            ef[x2], eg[x2], eh[x2] = g2 + weight * h2, g2, h2
            ei[x2, 0], ei[x2, 1], ei[x2, 2], ei[x2, 3], ei[x2, 4] = s2, a, b, new_heading, mv2
            heap[n_heap] = x2
            n_heap += 1
            _sift_up(heap, n_heap - 1, ef)
        g2 = g + switch_cost  # switchLeg: the same feet and heading, so the same h
        key2 = key ^ 1
        slot = _slot(table, skey, key2)
        s2 = table[slot]
        if s2 >= 0 and (closed[s2] or g2 >= best[s2]):
            continue
        if s2 < 0:
            if n_states == closed.size:
                closed, best, skey = _grown_i(closed), _grown_f(best), _grown_i(skey)
                bigger = np.empty((2 * link.shape[0], 6), np.int64)
                bigger[: link.shape[0]] = link
                link = bigger
            s2 = n_states
            n_states += 1
            skey[s2] = key2
            closed[s2] = 0
            table[slot] = s2
            if 2 * n_states > table.size:
                table = _rehashed(skey, n_states, 2 * table.size)
        best[s2] = g2
        link[s2, 0], link[s2, 1], link[s2, 2], link[s2, 3] = state, switch_action, e0, e1
        link[s2, 4], link[s2, 5] = heading, 1 - moving
        if n_entries == ef.size:
            ef, eg, eh, heap = _grown_f(ef), _grown_f(eg), _grown_f(eh), _grown_i(heap)
            bigger = np.empty((2 * ei.shape[0], 5), np.int64)
            bigger[: ei.shape[0]] = ei
            ei = bigger
        x2 = n_entries
        n_entries += 1
        ef[x2], eg[x2], eh[x2] = g2 + weight * h, g2, h
        ei[x2, 0], ei[x2, 1], ei[x2, 2], ei[x2, 3], ei[x2, 4] = s2, e0, e1, heading, 1 - moving
        heap[n_heap] = x2
        n_heap += 1
        _sift_up(heap, n_heap - 1, ef)
    while n_heap > 0 and closed[ei[heap[0], 0]]:  # stale duplicates are not open
        n_heap -= 1
        if n_heap > 0:
            heap[0] = heap[n_heap]
            _sift_down(heap, n_heap, ef)
    return (BUDGET_SPENT if n_heap > 0 else EXHAUSTED), expanded, 0.0, np.empty((0, 5), np.int64)


def _geometries(start: Stance) -> list[Geometry]:
    """The relative geometries of the start stance in both parities."""
    out: list[Geometry] = []
    heading4 = start.heading % N_HEADINGS
    for moving in (0, 1):
        mi, mj, mh, m_yaw = start.feet[moving].key
        pi, pj, ph, p_yaw = start.feet[1 - moving].key
        out.append((heading4, p_yaw, mi - pi, mj - pj, mh - ph, m_yaw))
    return out


def search(
    grid: LegalityGrid, start: Stance, goal: Foot, goal_heading: int | None,
    goal_moving: int | None, h_start: float, weight: float, budget: int, wrong_facing: float,
) -> tuple[int, int, float, list[tuple[Action, int, int, int, int]]]:  # fmt: skip
    """Run ``_astar`` over ``grid`` from ``start`` (legal, in the region) to a foot on ``goal``
    with the heading mod 4 and parity asked (None: any); ``h_start`` is the start's heuristic.
    Returns (status code, expanded, cost, path as (action, E codes of both feet, heading,
    parity) per move)."""
    _REGISTRY.ensure(_geometries(start))
    g = np.array([grid.i0, grid.j0, grid.h0, grid.stride_i, grid.stride_j, grid.size], np.int64)
    r = grid.region
    region = np.array([r.i_min, r.i_max, r.j_min, r.j_max, r.h_max], np.int64)
    gx, gy = goal.centre2()
    goal_row = np.array(
        [grid.key_code(goal), gx, gy, goal.h,
         -1 if goal_heading is None else goal_heading, -1 if goal_moving is None else goal_moving],
        np.int64,
    )  # fmt: skip
    k0, k1 = grid.key_code(start.feet[0]), grid.key_code(start.feet[1])
    start_row = np.array([k0, k1, start.heading, start.moving], np.int64)
    carrying = grid.lift_half is not None
    carry = np.array([int(carrying), grid.lift_half or 0, grid.height_half], np.int64)
    cum = np.ascontiguousarray(grid.column_sums)
    solid = np.ascontiguousarray(grid.solid_slabs)
    while True:
        keys, starts, ends, moves, costs = _REGISTRY.tables
        status, expanded, cost, rows = _astar(
            cum, solid, g, region, keys, starts, ends, moves, costs, _LEFT,
            goal_row, start_row, h_start, weight, wrong_facing, SWITCH_LEG.cost, _SWITCH_INDEX,
            carry, budget,
        )  # fmt: skip
        if status != MISSING_GEOMETRY:
            break
        hd, py, di, dj, rest = (int(v) for v in rows[0])
        _REGISTRY.ensure([(hd, py, di, dj, rest >> 1, rest & 1)])
    path = [(ACTIONS[int(a)], int(e0), int(e1), int(hd), int(mv)) for a, e0, e1, hd, mv in rows]
    return int(status), int(expanded), float(cost), path
