"""Where to cut a target into patches: mirror planes and the cost of a cut (Appendix C.4).

The cost model and the dynamic programme behind ``patches.decompose``; see its module docstring
for why a cut in the wrong place makes a patch unbuildable.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from services.planner.mask import RECTANGLES, TILE_CHECK_MAX_CELLS, TILE_CHECK_NODE_BUDGET, tileable
from services.planner.placements import WORKSPACE_CELLS

PATCH_CELLS: Final[int] = WORKSPACE_CELLS

SLIVER_PENALTY: Final[float] = 10_000.0
"""Cost of one patch-layer component no block course can tile (odd, or a cell outside every
2x2 window): far above any cut's material, so a cut never makes one if any cut avoids it."""

STRANDED_PENALTY: Final[float] = 100.0
"""Cost per cell of a patch-layer component with no support inside its patch. Above the
material of a typical cut (a 2-4 cell thick wall crossing 16 layers is 32-64 pairs), below a
sliver: a stranded cell may still be carried by a block seated elsewhere in its component."""

SYMMETRY_SLACK_CELLS: Final[float] = 32.0
"""How much more (in cut cost) a split along a mirror plane may cost than the best free split
and still be taken: a symmetric split halves the patches to train (Appendix C.4)."""

Axis = Literal["x", "y"]
_AXES: Final[dict[str, int]] = {"x": 0, "y": 1}
_WINDOW: Final = np.ones((2, 2), dtype=bool)


@dataclass(frozen=True)
class SymmetryPlane:
    """A mirror plane of the whole target, normal to ``axis``, at ``position_cells`` (a cell
    boundary when integer, a cell's centre when half-integer): cell index i maps to
    ``2 * position_cells - 1 - i``."""

    axis: Axis
    position_cells: float


def symmetry_planes(
    required: NDArray[np.bool_], allowed: NDArray[np.bool_]
) -> tuple[SymmetryPlane, ...]:
    """The mirror planes normal to x and to y of the target (required and allowed together)."""
    planes: list[SymmetryPlane] = []
    if not required.any():
        return ()
    for name, axis in _AXES.items():
        occupied = np.flatnonzero(allowed.any(axis=tuple(a for a in range(3) if a != axis)))
        lo, hi = int(occupied[0]), int(occupied[-1]) + 1
        sl = [slice(None)] * 3
        sl[axis] = slice(lo, hi)
        r, a = required[tuple(sl)], allowed[tuple(sl)]
        if np.array_equal(r, np.flip(r, axis)) and np.array_equal(a, np.flip(a, axis)):
            planes.append(SymmetryPlane(name, (lo + hi) / 2))  # type: ignore[arg-type]
    return tuple(planes)


# --- cut costs --------------------------------------------------------------------------------


def _windowed(region: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """(a, b) bool: the cells of ``region`` inside some 2x2 window of region cells (a window
    lies within one 4-connected component)."""
    full = np.zeros_like(region)
    if region.shape[0] > 1 and region.shape[1] > 1:
        win = region[:-1, :-1] & region[1:, :-1] & region[:-1, 1:] & region[1:, 1:]
        full[:-1, :-1] |= win
        full[1:, :-1] |= win
        full[:-1, 1:] |= win
        full[1:, 1:] |= win
    return full


def _layer_cost(region: NDArray[np.bool_], below: NDArray[np.bool_] | None) -> float:
    """Sliver and stranded cost of one patch layer: region (a, b) bool cells, below (a, b) bool
    what directly supports each cell (None: the layer stands on the floor everywhere)."""
    labels, n = ndimage.label(region)
    if n == 0:
        return 0.0
    idx = np.arange(1, n + 1)
    sizes = ndimage.sum_labels(region, labels, idx)
    bad = sizes % 2 == 1
    full = _windowed(region)
    bad |= ndimage.sum_labels(region & ~full, labels, idx) > 0
    # the exact test the mask's residual guard makes: can the component be tiled at all by
    # the block courses' rectangles (a 3x3 corner left by a cut through a 3-wide band cannot)
    W = max(region.shape)
    for k in np.flatnonzero(~bad & (sizes <= TILE_CHECK_MAX_CELLS)):
        xy = np.argwhere(labels == k + 1)
        linear = (xy[:, 0] * W + xy[:, 1]).astype(np.int64)
        if not tileable(linear, len(linear), W, RECTANGLES, TILE_CHECK_NODE_BUDGET):
            bad[k] = True
    cost = SLIVER_PENALTY * float(bad.sum())
    if below is not None:
        held = ndimage.sum_labels(region & below, labels, idx) > 0
        cost += STRANDED_PENALTY * float(sizes[~held].sum())
    return cost


@dataclass
class ChunkTarget:
    """One z chunk's (X, Y, Z) bool cells, with the costs of the pieces and patch layers
    scored so far (the symmetric search re-solves overlapping ranges; layers repeat)."""

    required: NDArray[np.bool_]
    allowed: NDArray[np.bool_]
    pieces: dict[tuple[int, int, int, int, int], float] = field(default_factory=dict)
    layers: dict[tuple[bool, tuple[int, ...], bytes, bytes], float] = field(default_factory=dict)


def _slab_cost(t: ChunkTarget, sl: tuple[slice, slice]) -> float:
    """Layer costs of every patch layer of an (x, y) slab of the chunk."""
    r = t.required[sl[0], sl[1], :]
    a = t.allowed[sl[0], sl[1], :]
    cost = 0.0
    nz = a.shape[2]
    for z in range(nz):
        if not a[:, :, z].any():
            continue
        # a cell's support is directly below it, in the same column and so the same slab (at a
        # chunk's bottom that is the patch below, the patch's floor)
        below = None if z == 0 else a[:, :, z - 1]
        region = a[:, :, z]
        exact = bool(np.array_equal(region, r[:, :, z]))
        key = (exact, region.shape, region.tobytes(), b"" if below is None else below.tobytes())
        if key not in t.layers:
            # a layer with scaffold: parity does not bind (the mask's rule), windows and
            # support still do; score the allowed cells, forgiving odd sizes
            scorer = _layer_cost if exact else _layer_cost_scaffold
            t.layers[key] = scorer(region, below)
        cost += t.layers[key]
    return cost


def _layer_cost_scaffold(region: NDArray[np.bool_], below: NDArray[np.bool_] | None) -> float:
    labels, n = ndimage.label(region)
    idx = np.arange(1, n + 1)
    full = _windowed(region)
    cost = SLIVER_PENALTY * float((ndimage.sum_labels(region & ~full, labels, idx) > 0).sum())
    if below is not None:
        sizes = ndimage.sum_labels(region, labels, idx)
        held = ndimage.sum_labels(region & below, labels, idx) > 0
        cost += STRANDED_PENALTY * float(sizes[~held].sum())
    return cost


def _cut_material(allowed: NDArray[np.bool_], axis: int, lo: int, hi: int) -> NDArray[np.int64]:
    """(hi - lo + 1,) int64: cell pairs across a cut at each position lo..hi (0 at the ends)."""
    out = np.zeros(hi - lo + 1, dtype=np.int64)
    for c in range(lo + 1, hi):
        left = np.take(allowed, c - 1, axis=axis)
        right = np.take(allowed, c, axis=axis)
        out[c - lo] = int((left & right).sum())
    return out


def _best_cuts(
    t: ChunkTarget,
    axis: int,
    lo: int,
    hi: int,
    other: tuple[slice, slice],
) -> tuple[list[int], float]:
    """Cut positions lo = c0 < c1 < ... < ck = hi along ``axis`` (0 x, 1 y) with every piece at
    most PATCH_CELLS wide, minimising material + layer costs; ``other`` restricts the other
    axis (a slab). Dynamic programming over positions, O((hi - lo) * PATCH_CELLS) pieces."""
    material = _cut_material(t.allowed[other[0], other[1], :], axis, lo, hi)
    best = np.full(hi - lo + 1, np.inf)
    back = np.zeros(hi - lo + 1, dtype=np.int64)
    best[0] = 0.0
    for b in range(lo + 1, hi + 1):
        for a in range(max(lo, b - PATCH_CELLS), b):
            if not np.isfinite(best[a - lo]):
                continue
            piece = _piece_cost(t, axis, a, b, other)
            total = best[a - lo] + piece + float(material[b - lo])
            if total < best[b - lo]:
                best[b - lo], back[b - lo] = total, a
    cuts = [hi]
    while cuts[-1] != lo:
        cuts.append(int(back[cuts[-1] - lo]))
    return cuts[::-1], float(best[hi - lo])


def _piece_cost(
    t: ChunkTarget,
    axis: int,
    a: int,
    b: int,
    other: tuple[slice, slice],
) -> float:
    key = (axis, a, b, other[1 - axis].start, other[1 - axis].stop)
    if key not in t.pieces:
        sl = (slice(a, b), other[1]) if axis == 0 else (other[0], slice(a, b))
        t.pieces[key] = _slab_cost(t, sl)
    return t.pieces[key]


def split_axis(
    t: ChunkTarget,
    axis: int,
    other: tuple[slice, slice],
    planes: tuple[SymmetryPlane, ...],
) -> tuple[list[int], float]:
    """The cuts of one axis within a slab: the best free split, or a split along the target's
    mirror plane (the half solved, its cuts mirrored) when that costs at most
    SYMMETRY_SLACK_CELLS more."""
    sub = t.allowed[other[0], other[1], :]
    occupied = np.flatnonzero(sub.any(axis=tuple(a for a in range(3) if a != axis)))
    if not len(occupied):
        s = other[axis]
        return [int(s.start), int(s.stop)], 0.0
    lo, hi = int(occupied[0]), int(occupied[-1]) + 1
    cuts, cost = _best_cuts(t, axis, lo, hi, other)
    if hi - lo <= PATCH_CELLS:
        return cuts, cost  # one piece: no cut to place, symmetric or not
    name = "x" if axis == 0 else "y"
    for plane in planes:
        if plane.axis != name or not lo < plane.position_cells < hi:
            continue
        sym = _best_symmetric_cuts(t, axis, lo, hi, other)
        if sym is not None and sym[1] <= cost + SYMMETRY_SLACK_CELLS:
            return sym
    return cuts, cost


def _best_symmetric_cuts(
    t: ChunkTarget,
    axis: int,
    lo: int,
    hi: int,
    other: tuple[slice, slice],
) -> tuple[list[int], float] | None:
    """The best cut set mirror-symmetric about the middle of [lo, hi): a cut on the plane itself
    (when it is a cell boundary), or a middle piece straddling it; the low side solved by the
    dynamic programme and mirrored. None if no symmetric set has pieces of at most
    PATCH_CELLS."""
    best: tuple[list[int], float] | None = None
    mid2 = lo + hi  # twice the plane's position
    for c in range(lo + 1, (mid2 + 1) // 2 + 1):
        width = mid2 - 2 * c
        if width < 0 or width > PATCH_CELLS:
            continue
        half, _ = _best_cuts(t, axis, lo, c, other)
        mirrored = [mid2 - v for v in reversed(half)]
        cuts = half + mirrored[1:] if width == 0 else half + mirrored
        cost = _cuts_cost(t, axis, cuts, other)
        if best is None or cost < best[1]:
            best = (cuts, cost)
    return best


def _cuts_cost(
    t: ChunkTarget,
    axis: int,
    cuts: list[int],
    other: tuple[slice, slice],
) -> float:
    material = _cut_material(t.allowed[other[0], other[1], :], axis, cuts[0], cuts[-1])
    cost = float(sum(material[c - cuts[0]] for c in cuts[1:-1]))
    for a, b in itertools.pairwise(cuts):
        cost += _piece_cost(t, axis, a, b, other)
    return cost
