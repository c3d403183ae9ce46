"""Tables behind the stance planner's successor generation (§4.4), so that an expansion is
lookups rather than geometry.

``services.twin.stance.successor`` states §4.4's legality of one move; the search asks it about
~30 actions per stance, millions of times per build. Everything it checks splits into two parts:

* **Geometry**, which depends only on the stance *relative to the planted foot*: where the
  moving foot lands (``services.twin.locomotion.landing_foot``), whether it matches the action's
  entry, stays within reach and split and shares no column with the planted stripe, and the
  boxes the swing and a carried block sweep. ``relative_moves`` works this out once per relative
  geometry with the catalog's own functions, translated so the planted foot's key sits at the
  origin (every rule is invariant under whole-cell and whole-slab translation), and caches it.
* **The world**: the landing stripe is legal and inside the region, and those boxes are clear.
  ``LegalityGrid`` states these for a whole search region at once: dense boolean arrays over
  (column i, column j, height h), built with numpy, flattened to ``bytes``, so that each check is
  one index ``planted + offset`` into the flat grid. A margin of ``PAD_CELLS`` columns and
  ``PAD_HALF`` heights around the region keeps every landing's index inside the grid (landings
  outside the region read False there); boxes always lie over stripes already in the region.
  The search's compiled kernel (``services.twin.stance_kernel``) reads the same entries at the
  same flat indices, computed on the spot from the grid's column sums (``column_sums``) rather
  than materialised; the pre-check (``services.twin.reachability``) uses the tables themselves.

Feet are named in the grid by integer codes: ``K = 2 * flat(i, j, h) + yaw`` for the stripe's
unique key (``Foot.key``, yaw 0 or 1), and ``E = 4 K + spelling`` for the foot as written,
spelling 0 for the key's own spelling, 1 for the other end's (yaw + 2), and 2 or 3 for the start
stance's two ``Foot`` objects kept as given (``LegalityGrid.foot``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Final

import numpy as np
from numpy.typing import NDArray

from services.twin.locomotion import (
    ACTIONS,
    MAX_FOOT_SPAN_CELLS,
    MAX_SPLIT_HALF_VOXELS,
    SWING_CLEARANCE_HALF_VOXELS,
    Action,
    landing_foot,
    seat_index,
)
from services.twin.world import (
    LEFT,
    N_HEADINGS,
    STANCE_HEADROOM_HALF_VOXELS,
    Foot,
    Region,
    Stance,
    World,
)

PAD_CELLS: Final[int] = MAX_FOOT_SPAN_CELLS + 3
"""Columns of grid margin around the region: a legal landing's stripe centre lies within
2 MAX_FOOT_SPAN_CELLS + 1 half-cells of the planted one's, so its index cell and the cell left of
it lie within MAX_FOOT_SPAN_CELLS + 2 columns of the planted key's index (asserted per table)."""

PAD_HALF: Final[int] = MAX_SPLIT_HALF_VOXELS
"""Heights of grid margin below and above the region: a legal landing is within the split of the
planted sole, which is in the region."""

SPELLING_START: Final[int] = 2
"""Spelling code of the start stance's first foot (the second is 3): kept as the given object."""


def stripe_bounds(feet: tuple[Foot, ...]) -> tuple[int, int, int, int]:
    """(i0, i1, j0, j1): the rectangle of columns the feet's stripes span."""
    i_s: list[int] = []
    j_s: list[int] = []
    for f in feet:
        lx, ly = LEFT[f.yaw % N_HEADINGS]
        i_s += (f.i, f.i + lx)
        j_s += (f.j, f.j + ly)
    return min(i_s), max(i_s), min(j_s), max(j_s)


@dataclass(frozen=True, slots=True)
class RelativeMove:
    """One action that is geometrically legal from a relative stance, everything relative to the
    planted foot's key (its index cell and sole at the origin)."""

    action: Action
    landed: tuple[int, int, int, int]
    """The landing foot as ``landing_foot`` spells it, (i, j, h, yaw)."""
    landed_key: tuple[int, int, int, int]
    """Its ``Foot.key``."""
    landed_centre2: tuple[int, int]
    """Its stripe centre in half cells (``Foot.centre2``), for the heuristic."""
    swing: tuple[int, int, int, int, int]
    """The swing box (i0, j0, floor, n_i, n_j): columns i0.., j0.. and heights floor up to
    floor + SWING_CLEARANCE_HALF_VOXELS must be clear."""
    sweep: tuple[int, int, int, int, int, int]
    """A carried block's sweep before its lift, (i0, j0, n_i, n_j, lo, hi): the higher sole
    before (lo) and after (hi) the move, of the body's columns (``stance.successor``)."""


@functools.lru_cache(maxsize=8192)
def relative_moves(
    heading: int, planted_yaw: int, moving: tuple[int, int, int, int]
) -> tuple[RelativeMove, ...]:
    """The catalog moves (in ``ACTIONS`` order, switchLeg left out) that §4.4's geometric rules
    allow from a stance facing ``heading`` whose planted foot's key is (0, 0, 0, planted_yaw) and
    whose moving foot's key is ``moving``; the world's part is ``LegalityGrid``'s.

    These are ``stance.successor``'s checks that do not read the world, made with the same
    functions, so the search's answers are the reference's.
    """
    planted = Foot(0, 0, 0, planted_yaw)
    start = Foot(*moving)
    stance = Stance((start, planted), heading, 0)
    seat = seat_index(start, heading, planted)
    px2, py2 = planted.centre2()
    planted_cells = set(planted.stripe())
    out: list[RelativeMove] = []
    for action in ACTIONS:
        if action.family == "switchLeg":
            continue
        landed = landing_foot(stance, action, seat)
        if landed is None:
            continue
        lx2, ly2 = landed.centre2()
        if max(abs(lx2 - px2), abs(ly2 - py2)) > 2 * MAX_FOOT_SPAN_CELLS + 1:
            continue
        if abs(landed.h) > MAX_SPLIT_HALF_VOXELS or set(landed.stripe()) & planted_cells:
            continue
        assert all(abs(c) < PAD_CELLS for cell in landed.stripe() for c in cell)
        i0, i1, j0, j1 = stripe_bounds((start, landed))
        floor = max(start.h, landed.h, 0)
        c0, c1, d0, d1 = stripe_bounds((start, planted, landed))
        out.append(
            RelativeMove(
                action,
                (landed.i, landed.j, landed.h, landed.yaw),
                landed.key,
                (lx2, ly2),
                (i0, j0, floor, i1 - i0 + 1, j1 - j0 + 1),
                (c0, d0, c1 - c0 + 1, d1 - d0 + 1, max(start.h, 0), max(landed.h, 0)),
            )
        )
    return tuple(out)


@dataclass
class LegalityGrid:
    """The world's side of §4.4's legality over one search region, as flat byte tables.

    Flat index of (i, j, h): ``(i - i0) * stride_i + (j - j0) * stride_j + (h - h0)``. Tables are
    built on first use and kept for the search (the world never changes during it).
    """

    world: World
    region: Region
    lift_half: int | None = None
    """A carried block's lift (``stance.CarriedBlock``), None when not carrying."""
    height_half: int = 0
    """A carried block's height."""
    i0: int = field(init=False)
    j0: int = field(init=False)
    h0: int = field(init=False)
    stride_i: int = field(init=False)
    stride_j: int = field(init=False)
    size: int = field(init=False)
    """Cells in the grid; K codes lie below 2 size."""
    _cum: NDArray[np.int32] = field(init=False, repr=False)
    """(n_i, n_j, n_slabs + 1) slabs filled below each height of each column, the grid's
    columns, heights from 0 (solid and blocked slabs alike: both obstruct)."""
    _solid: NDArray[np.bool_] = field(init=False, repr=False)
    """(n_i, n_j, n_slabs) the solid slabs, which carry a sole (``solid_slabs``)."""
    _standing: tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.bool_]] | None = field(
        init=False, repr=False
    )
    _clears: dict[int, NDArray[np.bool_]] = field(init=False, repr=False)
    _tables: dict[tuple[object, ...], bytes] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        r = self.region
        lift = self.lift_half
        lo = -PAD_HALF if lift is None else min(-PAD_HALF, lift)
        hi = r.h_max + PAD_HALF
        if lift is not None:
            hi = max(hi, r.h_max + lift + MAX_SPLIT_HALF_VOXELS)
        self.i0, self.j0, self.h0 = r.i_min - PAD_CELLS, r.j_min - PAD_CELLS, lo
        n_i = r.i_max - r.i_min + 1 + 2 * PAD_CELLS
        n_j = r.j_max - r.j_min + 1 + 2 * PAD_CELLS
        n_h = hi - lo + 1
        self.stride_j, self.stride_i, self.size = n_h, n_j * n_h, n_i * n_j * n_h
        tallest = max(
            STANCE_HEADROOM_HALF_VOXELS,
            SWING_CLEARANCE_HALF_VOXELS,
            MAX_SPLIT_HALF_VOXELS + self.height_half,
        )
        occ = self.world.occupancy(self.i0, self.j0, n_i, n_j, max(hi, 0) + tallest + 1)
        cum = np.zeros((n_i, n_j, occ.shape[2] + 1), np.int32)
        np.cumsum(occ, axis=2, out=cum[:, :, 1:])
        self._cum = cum
        self._solid = (
            self.world.occupancy(self.i0, self.j0, n_i, n_j, occ.shape[2], solid_only=True)
            if self.world.blocked
            else occ
        )
        self._standing = None
        self._clears = {}
        self._tables = {}

    @property
    def column_sums(self) -> NDArray[np.int32]:
        """(n_i, n_j, n_slabs + 1): slabs filled below each height of each grid column, heights
        from 0; every table here derives from it (``services.twin.stance_kernel`` reads it
        directly)."""
        return self._cum

    @property
    def solid_slabs(self) -> NDArray[np.bool_]:
        """(n_i, n_j, n_slabs): each grid column's solid slabs, the ones that carry a sole
        (``World.is_filled``); ``column_sums`` counts blocked slabs too."""
        return self._solid

    def shape(self) -> tuple[int, int, int]:
        """(n_i, n_j, n_h) of the grid."""
        return (self.size // self.stride_i, self.stride_i // self.stride_j, self.stride_j)

    def flat(self, i: int, j: int, h: int) -> int:
        """Flat index of column (i, j) at height h."""
        return (i - self.i0) * self.stride_i + (j - self.j0) * self.stride_j + (h - self.h0)

    def key_code(self, foot: Foot) -> int:
        """K: the code of a foot's stripe (its ``key``)."""
        i, j, h, yaw = foot.key
        return 2 * self.flat(i, j, h) + yaw

    def decode(self, k: int) -> tuple[int, int, int, int]:
        """The ``Foot.key`` (i, j, h, yaw) of a K code."""
        f, yaw = divmod(k, 2)
        di, rest = divmod(f, self.stride_i)
        dj, dh = divmod(rest, self.stride_j)
        return (di + self.i0, dj + self.j0, dh + self.h0, yaw)

    def foot(self, e: int, start: Stance) -> Foot:
        """The foot an E code spells (``start``: the search's start stance)."""
        spelling = e & 3
        if spelling >= SPELLING_START:
            return start.feet[spelling - SPELLING_START]
        i, j, h, yaw = self.decode(e >> 2)
        if spelling == 0:
            return Foot(i, j, h, yaw)
        lx, ly = LEFT[yaw + 2]
        return Foot(i - lx, j - ly, h, yaw + 2)

    def _clear(self, n_half: int) -> NDArray[np.bool_]:
        """(n_i, n_j, n_h): each column clear from h up to h + n_half (never below ground)."""
        known = self._clears.get(n_half)
        if known is not None:
            return known
        n_i, n_j, n_h = self.shape()
        hs = np.arange(self.h0, self.h0 + n_h)
        out = np.zeros((n_i, n_j, n_h), bool)
        ok = hs >= 0
        if n_half <= 0:
            out[:, :, ok] = True
        else:
            h = hs[ok]
            out[:, :, ok] = self._cum[:, :, h + n_half] == self._cum[:, :, h]
        self._clears[n_half] = out
        return out

    def _standable(self) -> tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.bool_]]:
        """(clear, support, inside), each flat over the grid: the column clear with a stance's
        headroom, a sole there supported (``World.is_supported``; the ground at h = 0), and
        the column and height inside the region."""
        if self._standing is None:
            n_h = self.stride_j
            hs = np.arange(self.h0, self.h0 + n_h)
            clear = self._clear(STANCE_HEADROOM_HALF_VOXELS)
            filled = self._solid
            support = np.zeros_like(clear)
            support[:, :, hs == 0] = True
            above = (hs > 0) & (hs - 1 < filled.shape[2])
            support[:, :, above] = filled[:, :, hs[above] - 1]
            r = self.region
            inside = np.zeros_like(clear)
            inside[
                r.i_min - self.i0 : r.i_max - self.i0 + 1,
                r.j_min - self.j0 : r.j_max - self.j0 + 1,
                (hs >= 0) & (hs <= r.h_max),
            ] = True
            self._standing = (clear.reshape(-1), support.reshape(-1), inside.reshape(-1))
        return self._standing

    def foot_ok(self, yaw: int) -> bytes:
        """Per flat index: a foot of this yaw there has its stripe in the region and legal
        (``World.stripe_legal``: both cells clear with headroom, one supported)."""
        key = ("foot", yaw)
        table = self._tables.get(key)
        if table is None:
            clear, support, inside = self._standable()
            lx, ly = LEFT[yaw % N_HEADINGS]
            left = lx * self.stride_i + ly * self.stride_j
            free = inside & clear
            ok = free & _ahead(free, left) & (support | _ahead(support, left))
            table = self._tables[key] = ok.tobytes()
        return table

    def index_ok(self) -> bytes:
        """Per flat index: the column, in the region, can be the index cell of a legal stripe
        at that height, with any neighbour as the stripe's other cell, which may lie outside
        the region (``services.twin.reachability``'s foot positions)."""
        key = ("index",)
        table = self._tables.get(key)
        if table is None:
            clear, support, inside = self._standable()
            held = clear & support
            beside = support.copy()
            for d in (self.stride_i, -self.stride_i, self.stride_j, -self.stride_j):
                beside |= _ahead(held, d)
            ok = inside & clear & beside
            table = self._tables[key] = ok.tobytes()
        return table

    def blocked_sums(self, n_half: int) -> memoryview:
        """Summed-area table of columns *not* clear from h up to h + n_half: entry
        ``(i + 1) * (n_j + 1) * n_h + (j + 1) * n_h + h`` (grid-relative i, j, h) counts the
        blocked columns i' <= i, j' <= j at height h, so any rectangle's count is four reads.
        One table serves every rectangle, for the pre-check's many
        (``services.twin.reachability.reachable_in``)."""
        n_i, n_j, n_h = self.shape()
        sums = np.zeros((n_i + 1, n_j + 1, n_h), np.int32)
        blocked = ~self._clear(n_half)
        np.cumsum(np.cumsum(blocked, axis=0, dtype=np.int32), axis=1, out=sums[1:, 1:])
        return sums.reshape(-1).data

    def box_clear(self, n_i: int, n_j: int, n_half: int) -> bytes:
        """Per flat index of a box's low corner (i0, j0, h0): columns i0 .. i0 + n_i - 1 by
        j0 .. j0 + n_j - 1 all clear from h0 up to h0 + n_half (``World.box_clear``), for boxes
        within the grid (a box running off its far side in j reads the next row of columns;
        the search's boxes lie over stripes in the region)."""
        key = ("box", n_i, n_j, n_half)
        table = self._tables.get(key)
        if table is None:
            clear = self._clear(n_half).reshape(-1)
            rows = clear.copy()
            for a in range(1, n_i):
                _and_ahead(rows, clear, a * self.stride_i)
            box = rows.copy()
            for b in range(1, n_j):
                _and_ahead(box, rows, b * self.stride_j)
            table = self._tables[key] = box.tobytes()
        return table


def _ahead(a: NDArray[np.bool_], d: int) -> NDArray[np.bool_]:
    """``out[k] = a[k + d]`` over a flat grid table, False where k + d lies off it."""
    out = np.zeros_like(a)
    if d >= 0:
        out[: a.size - d] = a[d:]
    else:
        out[-d:] = a[: a.size + d]
    return out


def _and_ahead(out: NDArray[np.bool_], a: NDArray[np.bool_], d: int) -> None:
    """``out[k] &= a[k + d]`` in place for d > 0, False where k + d lies off the table."""
    d = min(d, a.size)
    out[: a.size - d] &= a[d:]
    out[a.size - d :] = False
