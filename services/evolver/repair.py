"""Deterministic target repair (thesis §3.4.2, Appendix C.1, Algorithm 1): grow a target the
planner cannot build into a buildable superset, one local, explained mutation at a time.

Each validator rule of ``services.evolver.validators`` has one mutation (C.1's list):

1. floating base: the column is filled straight down to z = 0;
2. odd solid layer: the rectangle is padded along one full edge, +x, -x, +y, -y tried in turn
   (only the axes whose span is odd), until both spans are even;
3. odd bounding box: the same, but the new row copies the occupancy of the edge row next to it,
   so nothing protrudes beyond the outline;
4. overhang (depth d): the flagged layer's own component is copied down into the d layers below
   it wherever they are empty (a shape copy, so the new course tiles like the one above);
5. thin ribbon: every one-voxel-wide cell is widened by one cell perpendicular to the missing
   axis (+1, or -1 at the grid's edge);
6. isolated cell: every 1x1 island of the grid is removed in one pass.

Every mutation but the last only adds cells (C.1: purely additive, so the grown shape contains
the original and a full build covers it). None writes outside the grid array: the grid is the
workspace the caller lets growth use, and a target that fills it cannot grow ("stuck").

``repair_until_ok`` is C.1's REPAIRUNTILOK and ``repair_progressive`` its REPAIRPROGRESSIVE:
mutate the highest-priority violation until none is left, nothing changes, or the step budget is
spent, then again with deeper overhang support. Note that a 1x1 island is also a 1x1 solid
rectangle, so inside the loop rule 2 pads it before rule 6 could remove it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from services.evolver.validators import (
    Grid,
    Violation,
    as_grid,
    collect_violations,
    first_violation,
    isolated_mask,
    layer_components,
    same_layer_neighbours,
)

MAX_REPAIR_STEPS: Final[int] = 256
"""C.1, Algorithm 1: mutations one REPAIRUNTILOK pass may apply before it stops ("budget")."""

REPAIR_DEPTHS: Final[tuple[int, ...]] = (1, 2, 3)
"""C.1, Algorithm 1: overhang support depths of REPAIRPROGRESSIVE's passes, in order."""

MAX_PAD_ITERATIONS: Final[int] = 32
"""C.1: edge pads one odd-span mutation may apply (each evens one span; 2 normally suffice)."""

_PAD_DIRECTIONS: Final[tuple[tuple[int, int, str], ...]] = (
    (0, 1, "+x"),
    (0, -1, "-x"),
    (1, 1, "+y"),
    (1, -1, "-y"),
)


@dataclass(frozen=True, eq=False)
class Mutation:
    """One applied repair step (``eq=False``: the cells are arrays)."""

    rule: str
    """The rule of the violation it fixed (one of ``validators.RULES``)."""
    added: NDArray[np.int64]
    """(k, 3) int64 cells ``[x, y, z]`` it set, in (x, y, z) order."""
    removed: NDArray[np.int64]
    """(k, 3) int64 cells it cleared; empty unless rule == "isolated_cell"."""
    reason: str
    """One human sentence, e.g. "layer 3: 5x7 solid layer padded +x, +y to 6x8"."""


@dataclass(frozen=True, eq=False)
class RepairResult:
    """Where a repair ended."""

    grid: Grid
    """The repaired (nx, ny, nz) grid, a new array."""
    mutations: tuple[Mutation, ...]
    """The mutations applied, in order (all passes, for ``repair_progressive``)."""
    stop: str
    """ "ok" (no violation left), "stuck" (the first violation could not be changed) or
    "budget" (``max_steps`` mutations applied and violations remain)."""
    remaining: tuple[Violation, ...]
    """The violations left at the stop (empty for "ok")."""
    steps: int
    """COLLECTVIOLATIONS rounds run, over all passes (final checks included)."""
    original: Grid
    """A copy of the input grid, for ``added`` / ``removed``."""

    @property
    def added(self) -> NDArray[np.int64]:
        """(k, 3) cells in ``grid`` but not in the input."""
        return np.argwhere(self.grid & ~self.original).astype(np.int64)

    @property
    def removed(self) -> NDArray[np.int64]:
        """(k, 3) cells in the input but not in ``grid``."""
        return np.argwhere(self.original & ~self.grid).astype(np.int64)


def _diff(new: Grid, old: Grid) -> NDArray[np.int64]:
    return np.argwhere(new & ~old).astype(np.int64)


def _fill_floating(grid: Grid, v: Violation, depth: int) -> tuple[Grid, str]:
    out = grid.copy()
    for x, y, z in v.cells:
        out[x, y, :z] = True
    return out, f"{len(v.cells)} floating column(s) filled straight down to the ground"


def _span(mask: NDArray[np.bool_], axis: int) -> tuple[int, int]:
    idx = np.flatnonzero(mask.any(axis=1 - axis))
    return int(idx[0]), int(idx[-1])


def _pad(grid: Grid, v: Violation, copy_edge: bool) -> tuple[Grid, str]:
    """Rules 2 and 3: grow the component's 2-D mask one row at a time until both spans are even
    (or no odd axis can grow inside the grid), then OR it into its layer."""
    z = int(v.cells[0, 2]) if v.layer is None else v.layer
    n = grid.shape[:2]
    mask = np.zeros(n, dtype=np.bool_)
    mask[v.cells[:, 0], v.cells[:, 1]] = True
    spans0 = [_span(mask, a) for a in (0, 1)]
    moves: list[str] = []
    for _ in range(MAX_PAD_ITERATIONS):
        spans = [_span(mask, a) for a in (0, 1)]
        moved = False
        for axis, sign, name in _PAD_DIRECTIONS:
            lo, hi = spans[axis]
            if (hi - lo + 1) % 2 == 0:
                continue
            edge = hi if sign > 0 else lo
            new = edge + sign
            if not 0 <= new < n[axis]:
                continue
            row = np.take(mask, edge, axis=axis).copy()
            if not copy_edge:
                olo, ohi = spans[1 - axis]
                row[olo : ohi + 1] = True
            if axis == 0:
                mask[new, :] |= row
            else:
                mask[:, new] |= row
            moves.append(name)
            moved = True
            break
        if not moved:
            break
    out = grid.copy()
    out[:, :, z] |= mask
    w0, h0 = (hi - lo + 1 for lo, hi in spans0)
    w1, h1 = (hi - lo + 1 for lo, hi in (_span(mask, a) for a in (0, 1)))
    dirs = ", ".join(moves) or "nowhere"
    done = "" if (w1 % 2 == 0 and h1 % 2 == 0) else " (an odd span has no room left)"
    if copy_edge:
        text = f"component with a {w0}x{h0} bounding box extended {dirs} to {w1}x{h1}"
        text += " by copying its edge rows"
    else:
        text = f"{w0}x{h0} solid layer padded {dirs} to {w1}x{h1}"
    return out, f"layer {z}: {text}{done}"


def _pad_solid(grid: Grid, v: Violation, depth: int) -> tuple[Grid, str]:
    return _pad(grid, v, copy_edge=False)


def _pad_box(grid: Grid, v: Violation, depth: int) -> tuple[Grid, str]:
    return _pad(grid, v, copy_edge=True)


def _extrude(grid: Grid, v: Violation, depth: int) -> tuple[Grid, str]:
    """Rule 4: copy the flagged component of layer z into layers z-1 .. max(z-depth, 0)."""
    z = int(v.cells[0, 2])
    layer = layer_components(grid[:, :, z])
    labels = np.unique(layer.labels[v.cells[:, 0], v.cells[:, 1]])
    footprint = np.isin(layer.labels, labels[labels > 0])
    lo = max(z - depth, 0)
    out = grid.copy()
    out[:, :, lo:z] |= footprint[:, :, None]
    span = f"layer {lo}" if lo == z - 1 else f"layers {lo}..{z - 1}"
    return out, (
        f"layer {z}: {int(footprint.sum())}-cell footprint under {len(v.cells)} unsupported "
        f"cell(s) copied down into {span} (depth {depth})"
    )


def _widen(grid: Grid, v: Violation, depth: int) -> tuple[Grid, str]:
    """Rule 5: each one-wide cell gains a neighbour on its missing axis (+1, else -1)."""
    out = grid.copy()
    c = v.cells
    for axis, has in enumerate(same_layer_neighbours(grid)):
        bare = c[~has[c[:, 0], c[:, 1], c[:, 2]]].copy()
        step = np.where(bare[:, axis] + 1 < grid.shape[axis], 1, -1)
        bare[:, axis] += step
        bare = bare[bare[:, axis] >= 0]
        out[bare[:, 0], bare[:, 1], bare[:, 2]] = True
    return out, f"layer {v.layer}: {len(c)}-cell one-voxel ribbon widened to two"


def _remove_isolated(grid: Grid, v: Violation, depth: int) -> tuple[Grid, str]:
    iso = isolated_mask(grid)  # v's cells and every other island of the grid
    layers = sorted({int(z) for z in np.flatnonzero(iso.any(axis=(0, 1)))})
    return grid & ~iso, f"{int(iso.sum())} isolated 1x1 cell(s) removed from layers {layers}"


Mutator = Callable[[Grid, Violation, int], tuple[Grid, str]]
"""A rule's mutation: (grid, violation, depth) in, (new grid, reason) out."""

MUTATORS: Final[dict[str, Mutator]] = {
    "floating_base": _fill_floating,
    "odd_solid_layer": _pad_solid,
    "odd_bounding_box": _pad_box,
    "overhang": _extrude,
    "thin_ribbon": _widen,
    "isolated_cell": _remove_isolated,
}
"""Each rule's mutation, keyed as in ``validators.RULES``."""


def mutate(grid: Grid, violation: Violation, depth: int = 1) -> tuple[Grid, Mutation | None]:
    """C.1's MUTATE: fix ``violation`` on a new grid (``grid`` is never changed). Returns the new
    grid and what changed, or an unchanged copy and None when nothing could change."""
    g = as_grid(grid)
    if depth < 1:
        raise ValueError("depth must be >= 1")
    if violation.rule not in MUTATORS:
        raise ValueError(f"unknown rule {violation.rule!r}")
    if len(violation.cells) == 0:
        return g.copy(), None
    new, reason = MUTATORS[violation.rule](g, violation, depth)
    added, removed = _diff(new, g), _diff(g, new)
    if len(added) == 0 and len(removed) == 0:
        return g.copy(), None
    return new, Mutation(violation.rule, added, removed, reason)


def _until_ok(grid: Grid, max_steps: int, depth: int) -> tuple[Grid, list[Mutation], str, int]:
    """Algorithm 1's loop on ``grid`` (owned by the caller): (grid, mutations, stop, rounds).
    Each round needs only the first violation, so it is computed lazily (``first_violation``
    equals ``collect_violations(...)[0]``)."""
    mutations: list[Mutation] = []
    for step in range(1, max_steps + 1):
        first = first_violation(grid, depth)
        if first is None:
            return grid, mutations, "ok", step
        new, m = mutate(grid, first, depth)
        if m is None or np.array_equal(new, grid):
            return grid, mutations, "stuck", step
        mutations.append(m)
        grid = new
    final = first_violation(grid, depth) is None
    return grid, mutations, "ok" if final else "budget", max_steps + 1


def _check(max_steps: int, depths: Sequence[int]) -> None:
    if max_steps < 0:
        raise ValueError("max_steps must be >= 0")
    if not depths or min(depths) < 1:
        raise ValueError("depths must be >= 1")


def repair_until_ok(grid: Grid, max_steps: int = MAX_REPAIR_STEPS, depth: int = 1) -> RepairResult:
    """C.1's REPAIRUNTILOK: mutate the first violation until none is left ("ok"), a mutation
    changes nothing ("stuck") or ``max_steps`` mutations are spent ("budget"; the grid is checked
    once more first, so a last mutation that clears everything still reads "ok")."""
    _check(max_steps, (depth,))
    g = as_grid(grid)
    out, mutations, stop, steps = _until_ok(g.copy(), max_steps, depth)
    remaining = tuple(collect_violations(out, depth))
    return RepairResult(out, tuple(mutations), stop, remaining, steps, g.copy())


def repair_progressive(
    grid: Grid, depths: Sequence[int] = REPAIR_DEPTHS, max_steps: int = MAX_REPAIR_STEPS
) -> RepairResult:
    """C.1's REPAIRPROGRESSIVE: one ``repair_until_ok`` pass per depth, each only deepening the
    support of what is still flagged. Mutations of all passes are concatenated; ``stop`` and
    ``remaining`` come from the last pass, ``steps`` is summed."""
    _check(max_steps, depths)
    g = as_grid(grid)
    out = g.copy()
    mutations: list[Mutation] = []
    stop, steps = "ok", 0
    for d in depths:
        out, ms, stop, n = _until_ok(out, max_steps, d)
        mutations += ms
        steps += n
    remaining = tuple(collect_violations(out, depths[-1]))
    return RepairResult(out, tuple(mutations), stop, remaining, steps, g.copy())
