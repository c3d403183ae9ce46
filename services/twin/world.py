"""The lattice world the twin plans on: occupied half-voxel slabs, feet, stances (§4.3, §4.4).

The lattice is built from full and half voxels (§4.3), so the world stores occupancy in
*half-voxel slabs*: slab ``(i, j, s)`` spans ``z in [s, s + 1) * HALF_PITCH_M`` above the ground
plane over the footprint of column ``(i, j)``. A full voxel at cell ``(i, j, k)`` fills slabs
``2k`` and ``2k + 1``; a half block fills one slab. Heights are integers in half-voxels
(``proto.lattice``'s convention), so ``h = 3`` is 1.5 voxels. Everything below ``z = 0`` is the
ground, which is solid and walkable.

Feet and stances (the modelling decisions, §2.2 and §4.4):

* A foot stands on a **stripe of two cells across the robot's heading**: the v2 foot locomotes
  over a two-voxel-wide profile (§2.2). A foot is named by its *index cell* ``(i, j)``, sole
  height ``h`` (half-voxels) and yaw; its stripe is the index cell and the cell to its left,
  ``(i, j) + LEFT[yaw]``.
* A stripe is legal at height ``h`` when both cells are free from ``h`` up to
  ``h + STANCE_HEADROOM_HALF_VOXELS`` and at least one of them is supported (the slab under it
  is filled, or ``h = 0`` on the ground). The other cell may overhang.
* A foot keeps the yaw it landed with: every action lands the free foot across the heading,
  and a 90 degree turn leaves the planted foot lying along the new heading until it next moves.
* A stance is both feet, the heading (quarter turns, 0 = +x, 1 = +y, ...) and which gripper
  moves next (the parity).

Two kinds of occupancy: *solid* slabs (blocks, climb plates) obstruct and carry a sole;
*blocked* slabs obstruct but carry nothing: another robot's body, a stance barred by a search,
a skin panel's plate (§5.2.3: a panel occupies volume on the faces the robot walks and reaches
across; a foot cannot latch onto it).

Pure module: no zenoh, no I/O.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Final

import numpy as np
from numpy.typing import NDArray

from proto.lattice import HALF_VOXELS_PER_VOXEL
from proto.twin import LEFT_OF_HEADING

Slab = tuple[int, int, int]
"""An occupied half-voxel slab (i, j, s): column (i, j), slab s counted up from the ground."""

Column = tuple[int, int]
"""A lattice column (i, j)."""

FootKey = tuple[int, int, int, int]
"""A foot stripe named uniquely: (i, j, h, yaw) of its spelling with yaw 0 or 1."""

STANCE_HEADROOM_HALF_VOXELS: Final[int] = 4
"""Clear height above each stripe cell for a legal stance: two voxels (§4.4, "clear headroom");
the foot and its actuator module fill about one voxel envelope (§2.2), the lower leg another."""

FORWARD: Final[tuple[Column, ...]] = ((1, 0), (0, 1), (-1, 0), (0, -1))
"""Unit forward vector (di, dj) of each heading, in quarter turns counter-clockwise from +x."""

LEFT: Final[tuple[Column, ...]] = LEFT_OF_HEADING
"""Unit left vector (di, dj) of each heading (+90 degrees from FORWARD; the wire's convention
for a foot's stripe, ``proto.twin``)."""

N_HEADINGS: Final[int] = 4
"""The four facings on the lattice: 0, 90, 180 and 270 degrees."""


def to_world(heading: int, forward: int, lateral: int) -> Column:
    """A robot-frame offset (forward, lateral-left) in cells as a world (di, dj) for a heading."""
    fx, fy = FORWARD[heading % N_HEADINGS]
    lx, ly = LEFT[heading % N_HEADINGS]
    return (forward * fx + lateral * lx, forward * fy + lateral * ly)


def to_robot(heading: int, di: int, dj: int) -> Column:
    """A world offset (di, dj) in cells as (forward, lateral-left) in the frame of a heading."""
    fx, fy = FORWARD[heading % N_HEADINGS]
    lx, ly = LEFT[heading % N_HEADINGS]
    return (di * fx + dj * fy, di * lx + dj * ly)


@dataclass(frozen=True, slots=True)
class Foot:
    """One foot: index cell (i, j), sole height h (half-voxels) and the yaw it landed with.

    ``yaw`` is the robot heading (quarter turns) when the foot latched; its stripe lies across
    that heading and keeps it while latched, so right after a turn the planted foot lies along
    the new heading. The same stripe has two names, (index, yaw) and (index + LEFT, yaw + 2);
    ``key`` names it uniquely.
    """

    i: int
    j: int
    h: int
    yaw: int

    def stripe(self) -> tuple[Column, Column]:
        """The two columns the foot covers: the index cell and the cell left of it."""
        lx, ly = LEFT[self.yaw % N_HEADINGS]
        return ((self.i, self.j), (self.i + lx, self.j + ly))

    def centre2(self) -> Column:
        """Stripe centre in half-cell units, (2 i + lx, 2 j + ly): integer for any yaw."""
        lx, ly = LEFT[self.yaw % N_HEADINGS]
        return (2 * self.i + lx, 2 * self.j + ly)

    @property
    def key(self) -> FootKey:
        """A name of the stripe independent of which end is the index: (i, j, h, yaw) of the
        spelling with yaw 0 or 1."""
        yaw = self.yaw % N_HEADINGS
        if yaw < 2:
            return (self.i, self.j, self.h, yaw)
        lx, ly = LEFT[yaw]
        return (self.i + lx, self.j + ly, self.h, yaw - 2)


@dataclass(frozen=True, slots=True)
class Stance:
    """Both feet, the heading (quarter turns from +x) and the moving gripper (0 or 1).

    ``feet[moving]`` is the free foot the next action swings; ``feet[1 - moving]`` is planted.
    The parity of §4.3 is ``moving``: which physical gripper leads.
    """

    feet: tuple[Foot, Foot]
    heading: int
    moving: int

    @property
    def moving_foot(self) -> Foot:
        """The foot the next action swings."""
        return self.feet[self.moving]

    @property
    def planted_foot(self) -> Foot:
        """The foot that stays latched during the next action."""
        return self.feet[1 - self.moving]

    @property
    def key(self) -> tuple[FootKey, FootKey, int, int]:
        """A hashable name of the stance with each stripe named uniquely (for search)."""
        return (self.feet[0].key, self.feet[1].key, self.heading % N_HEADINGS, self.moving)

    @property
    def split(self) -> int:
        """Height of the moving foot above the planted one, half-voxels (0: flat, else stair)."""
        return self.moving_foot.h - self.planted_foot.h


@dataclass(frozen=True)
class World:
    """Occupied half-voxel slabs of the lattice, with the queries legality needs.

    ``slabs`` (solid: obstruct and carry a sole) and ``blocked`` (obstruct only, module
    docstring) are the whole truth; ``_columns`` (each column's occupied slabs, both kinds)
    and ``_solid`` (its solid ones) are derived once.
    """

    slabs: frozenset[Slab]
    blocked: frozenset[Slab] = frozenset()
    _columns: Mapping[Column, frozenset[int]] = field(init=False, repr=False, compare=False)
    _solid: Mapping[Column, frozenset[int]] = field(init=False, repr=False, compare=False)
    _memo: dict[tuple[int, ...], bool] = field(init=False, repr=False, compare=False)
    """Answers of stripe and box queries; the world never changes, so they stay true."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "_solid", _by_column(self.slabs))
        both = _by_column(self.blocked | self.slabs) if self.blocked else self._solid
        object.__setattr__(self, "_columns", both)
        object.__setattr__(self, "_memo", {})

    def with_slabs(self, solid: Iterable[Slab] = (), blocked: Iterable[Slab] = ()) -> World:
        """This world with more solid and blocked slabs."""
        return World(self.slabs | frozenset(solid), self.blocked | frozenset(blocked))

    @classmethod
    def from_cells(
        cls, cells: Iterable[tuple[int, int, int]], half_slabs: Iterable[Slab] = ()
    ) -> World:
        """A world of full voxels ``(i, j, k)`` (k = 0 the ground layer) plus half blocks given
        as slabs ``(i, j, s)``."""
        slabs = {(i, j, 2 * k + d) for i, j, k in cells for d in (0, 1)}
        slabs.update(half_slabs)
        return cls(frozenset(slabs))

    @classmethod
    def from_heights(cls, heights_half: Mapping[Column, int]) -> World:
        """Solid columns: column (i, j) filled from the ground up to ``heights_half[(i, j)]``."""
        return cls(frozenset((i, j, s) for (i, j), h in heights_half.items() for s in range(h)))

    def is_filled(self, i: int, j: int, s: int) -> bool:
        """Whether slab s of column (i, j) is solid (carries what rests on it); the ground
        (s < 0) always is."""
        return s < 0 or s in self._solid.get((i, j), ())

    def is_free(self, cell: tuple[int, int, int]) -> bool:
        """Whether the full-voxel cell (i, j, k) is empty (both its slabs free)."""
        i, j, k = cell
        return self.is_clear(i, j, HALF_VOXELS_PER_VOXEL * k, HALF_VOXELS_PER_VOXEL * (k + 1))

    def is_clear(self, i: int, j: int, h0: int, h1: int) -> bool:
        """Whether column (i, j) is empty from height h0 up to h1 (half-voxels, h1 exclusive)."""
        if h0 < 0:
            return False
        column = self._columns.get((i, j))
        if not column:
            return True
        return not any(s in column for s in range(h0, h1))

    def is_supported(self, i: int, j: int, h: int) -> bool:
        """Whether a sole at height h over column (i, j) rests on something (slab h-1 or ground)."""
        return self.is_filled(i, j, h - 1)

    def top_height_half(self, i: int, j: int) -> int:
        """Height of the top solid surface of column (i, j), half-voxels (0 on bare ground)."""
        column = self._solid.get((i, j))
        return max(column) + 1 if column else 0

    def top_height(self, i: int, j: int) -> float:
        """Height of the top surface of column (i, j) in voxels: the highest filled cell + 1,
        0 on bare ground; a half block on top adds 0.5."""
        return self.top_height_half(i, j) / HALF_VOXELS_PER_VOXEL

    def surfaces_half(self, i: int, j: int) -> tuple[int, ...]:
        """Every height a sole could rest on over column (i, j): the ground if free, and the
        top of each solid run not capped by a blocked slab (under an overhang too),
        ascending."""
        solid = self._solid.get((i, j), frozenset())
        column = self._columns.get((i, j), frozenset())
        tops = [s + 1 for s in solid if s + 1 not in column]
        if 0 not in column:
            tops.append(0)
        return tuple(sorted(tops))

    def stripe_legal(
        self, cells: Iterable[Column], h: int, headroom_half: int = STANCE_HEADROOM_HALF_VOXELS
    ) -> bool:
        """§4.4's stripe rule: every cell clear from h up to h + headroom, one cell supported."""
        cs = tuple(cells)
        key = (0, h, headroom_half, *(v for c in cs for v in c))
        known = self._memo.get(key)
        if known is not None:
            return known
        ok = all(self.is_clear(i, j, h, h + headroom_half) for i, j in cs) and any(
            self.is_supported(i, j, h) for i, j in cs
        )
        self._memo[key] = ok
        return ok

    def box_clear(self, i0: int, i1: int, j0: int, j1: int, h0: int, h1: int) -> bool:
        """Whether every column i0..i1 x j0..j1 (inclusive) is empty from h0 up to h1."""
        key = (1, i0, i1, j0, j1, h0, h1)
        known = self._memo.get(key)
        if known is None:
            known = all(
                self.is_clear(i, j, h0, h1) for i in range(i0, i1 + 1) for j in range(j0, j1 + 1)
            )
            self._memo[key] = known
        return known

    def occupancy(
        self, i0: int, j0: int, n_i: int, n_j: int, n_slabs: int, *, solid_only: bool = False
    ) -> NDArray[np.bool_]:
        """Dense occupancy of columns i0 .. i0 + n_i - 1 by j0 .. j0 + n_j - 1, slabs 0 ..
        n_slabs - 1: (n_i, n_j, n_slabs) bool, True where occupied, or where solid with
        ``solid_only`` (for whole-region tables)."""
        out = np.zeros((n_i, n_j, n_slabs), bool)
        for slabs in (self._slab_array,) if solid_only else (self._slab_array, self._blocked_array):
            if not len(slabs):
                continue
            i, j, s = slabs[:, 0] - i0, slabs[:, 1] - j0, slabs[:, 2]
            keep = (i >= 0) & (i < n_i) & (j >= 0) & (j < n_j) & (s < n_slabs)
            out[i[keep], j[keep], s[keep]] = True
        return out

    @functools.cached_property
    def _slab_array(self) -> NDArray[np.int64]:
        """``slabs`` as an (n, 3) int64 array of (i, j, s), built on first use."""
        return _as_array(self.slabs)

    @functools.cached_property
    def _blocked_array(self) -> NDArray[np.int64]:
        """``blocked`` as an (n, 3) int64 array of (i, j, s), built on first use."""
        return _as_array(self.blocked)

    def occupied_columns(self) -> frozenset[Column]:
        """The columns holding any slab, solid or blocked."""
        return frozenset(self._columns)

    def max_height_half(self) -> int:
        """The highest top surface anywhere, half-voxels (0 for an empty world)."""
        return max((max(c) + 1 for c in self._columns.values()), default=0)


def _by_column(slabs: Iterable[Slab]) -> dict[Column, frozenset[int]]:
    """Each column's slabs; a slab below the ground plane is an error."""
    columns: dict[Column, set[int]] = {}
    for i, j, s in slabs:
        if s < 0:
            raise ValueError(f"slab {(i, j, s)} lies below the ground plane")
        columns.setdefault((i, j), set()).add(s)
    return {c: frozenset(v) for c, v in columns.items()}


def _as_array(slabs: frozenset[Slab]) -> NDArray[np.int64]:
    """Slabs as an (n, 3) int64 array of (i, j, s)."""
    flat = itertools.chain.from_iterable(slabs)
    return np.fromiter(flat, np.int64, 3 * len(slabs)).reshape(-1, 3)


@dataclass(frozen=True, slots=True)
class Region:
    """A box of columns and heights that a search may use: i_min..i_max, j_min..j_max inclusive,
    soles at most ``h_max`` half-voxels high."""

    i_min: int
    i_max: int
    j_min: int
    j_max: int
    h_max: int

    def contains(self, cells: Iterable[Column], h: int) -> bool:
        """Whether every column lies in the box and h is within its height."""
        if not 0 <= h <= self.h_max:
            return False
        return all(
            self.i_min <= i <= self.i_max and self.j_min <= j <= self.j_max for i, j in cells
        )
