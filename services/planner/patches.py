"""Patch decomposition and symmetry reuse (§3.3.4, Appendix C.4, Algorithm 4).

A target larger than one 16^3 workspace is split into bottom-aligned patches: z is cut every
``PATCH_CELLS`` layers from the ground, and x and y where the cut does least harm. A cut in the
wrong place makes a patch unbuildable (measured with the search planner on the same mask):

* a 2-wide wall pier cut 1 + 1 leaves one-cell-wide strips no block tiles (tiny house v2, a cut
  at y = 16 through the pier at y = 15..16);
* an arch whose halves corbel toward the crown, cut off-centre, strands cells whose support lies
  across the cut (archway, symmetric about x = 12: a cut at x = 16 leaves the right half's
  crown cells x = 14..15 in the left patch with nothing under them).

So each axis's cuts are chosen by dynamic programming over cut positions (patch width at most
``PATCH_CELLS``) minimising

    cost = sum over cuts of the cell pairs the cut separates (material crossing it)
         + SLIVER_PENALTY   x  patch layers' components that are odd or hold a cell in no 2x2
                               window of the component (a layer no block course can tile)
         + STRANDED_PENALTY x  cells of a patch layer's component with nothing under any of its
                               cells inside the patch (its support lies across a cut),

and a mirror plane of the whole target is taken as a cut whenever the symmetric split costs at
most ``SYMMETRY_SLACK_CELLS`` more than the best free one (the half is solved and its cuts
mirrored, so the two halves' patches are mirror images and one is reconstructed from the other).
x is split first into slabs, then each slab in y, so patches need not form a regular grid.

Inside a patch, a vertical repeat (Appendix C.4: "a vertical repeat period, requiring at least
two repeats, so that a column can be trained once and stacked") is cut out too when ``plan``
asks (``decompose(..., repeats=True)``) and the patch holds more than ``REPEAT_MIN_VOXELS``: a
run of at least ``2 x REPEAT_PERIOD`` identical layers is cut every ``REPEAT_PERIOD`` layers
into bands, each a workspace whose floor is the finished layer below, and never under a layer
that overhangs the one below it. The bands of one run after its first are byte-identical, so
one is planned and the rest are reconstructed from it. A band keeps every block that fits
inside its own layers (a two-course stagger does, with the period of two); a block that would
straddle a cut is given up, and where a band cannot be planned without one, ``plan`` plans
that band's window whole (``whole``). The stitched whole is re-checked by the buildability
checker like any other order.

Patches whose local target (required + allowed + floor) is byte-identical collapse to one
representative; one whose arrays mirrored in x and/or y (within its own extent) equal a
representative's is reconstructed from it by ``reconstruct``. Mirroring is an isometry of the
lattice that keeps z, so every predicate of the mask (Appendix B.4) holds for the mirrored
sequence exactly when it held for the original; the catalog of Table D.2 is mirror-closed (a
mirrored stagger is the same block in another yaw), so every mirrored placement is a row of the
target patch's own placement table. ``stitch`` merges the patch sequences into one global build
order, course by course.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from proto.catalog import PLANNER_BLOCK_NAMES, placement_cells
from services.planner.cuts import ChunkTarget, SymmetryPlane, split_axis, symmetry_planes
from services.planner.placements import WORKSPACE_CELLS, placement_table
from services.planner.tasks import PatchPlan

PATCH_CELLS: Final[int] = WORKSPACE_CELLS
"""Cells along each side of a patch: the planner's 16^3 workspace (§3.3.4)."""

REPEAT_MIN_VOXELS: Final[int] = 512
"""A patch with at most this many required cells, twice Table B.1's 256-voxel reference, is
planned as one window (§6.2.1: "the smallest targets are done as a single window"); only a
larger one is cut into repeat bands."""

REPEAT_PERIOD: Final[int] = 2
"""Layers of one vertical repeat band: the two courses of a staggered bond, so a band holds
the two-course blocks of Table D.2 whole."""


@dataclass(frozen=True)
class Patch:
    """One patch. Arrays are local, indexed [x, y, z], and (PATCH_CELLS,)*3 / *2 in shape.

    offset: the global cell of local (0, 0, 0). extent: (nx, ny, nz) the patch's own size in
    cells (at most PATCH_CELLS each); cells outside it are empty. floor: what each column's
    z = 0 rests on: all True for a ground patch; for a patch above, True inside the extent where
    the target cell at global z - 1 is required. representative: the id of the patch whose plan
    this one reuses (itself if it is trained); mirror: (in x, in y) the mirrors that map the
    representative's local arrays onto this patch's (within this patch's extent).
    """

    patch_id: int
    offset: tuple[int, int, int]
    extent: tuple[int, int, int]
    required: NDArray[np.bool_]
    allowed: NDArray[np.bool_]
    floor: NDArray[np.bool_]
    representative: int
    mirror: tuple[bool, bool]
    window: int

    @property
    def n_required(self) -> int:
        return int(self.required.sum())

    @property
    def unique(self) -> bool:
        return self.representative == self.patch_id


@dataclass(frozen=True)
class ChunkCuts:
    """The cuts of one z chunk (layers z0 .. z0 + PATCH_CELLS - 1): x, then y per x slab.
    Each list runs from the low boundary to the high one, so (0, 12, 24) is two slabs."""

    z0: int
    x: tuple[int, ...]
    y: tuple[tuple[int, ...], ...]


@dataclass(frozen=True)
class Decomposition:
    """A target split into patches (Algorithm 4's Q, U, G, P).

    patches: every non-empty patch, ordered by z chunk, then x, then y, ids 0..n-1.
    unique_ids: the representatives to plan. planes: the mirror planes of the whole target.
    cuts: per z chunk, its x cuts and per x slab its y cuts (each chosen for that chunk's own
    layers). cost: the split's total cost.
    """

    patches: tuple[Patch, ...]
    unique_ids: tuple[int, ...]
    planes: tuple[SymmetryPlane, ...]
    cuts: tuple[ChunkCuts, ...]
    cost: float

    def patch(self, patch_id: int) -> Patch:
        return self.patches[patch_id]


@dataclass(frozen=True)
class GlobalStep:
    """One placement of the stitched build: block, yaw, global anchor and cells ((k, 3))."""

    block_name: str
    yaw: int
    anchor: tuple[int, int, int]
    cells: NDArray[np.int64]
    patch_id: int
    patch_step: int


class ReconstructError(ValueError):
    """A mirrored placement has no row in the target patch's placement table."""


# --- grids ------------------------------------------------------------------------------------


def _grid(cells: NDArray[np.int64], shape: tuple[int, int, int]) -> NDArray[np.bool_]:
    g = np.zeros(shape, dtype=bool)
    c = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
    if len(c):
        g[c[:, 0], c[:, 1], c[:, 2]] = True
    return g


def _check_cells(cells: NDArray[np.int64], what: str) -> NDArray[np.int64]:
    c = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
    if len(c) and c.min() < 0:
        raise ValueError(f"{what}: cells must be non-negative global indices")
    return c


# --- decomposition ----------------------------------------------------------------------------


def _mirror_local(
    arr: NDArray[np.bool_], extent: tuple[int, int], mirror: tuple[bool, bool]
) -> NDArray[np.bool_]:
    """Mirror a local (W, W[, W]) array in x and/or y within the patch's extent."""
    out = arr.copy()
    nx, ny = extent
    if mirror[0]:
        out[:nx] = out[:nx][::-1]
    if mirror[1]:
        out[:, :ny] = out[:, :ny][:, ::-1]
    return out


def _key(
    required: NDArray[np.bool_], allowed: NDArray[np.bool_], floor: NDArray[np.bool_]
) -> bytes:
    return required.tobytes() + allowed.tobytes() + floor.tobytes()


_MIRRORS: Final[tuple[tuple[bool, bool], ...]] = (
    (False, False),
    (True, False),
    (False, True),
    (True, True),
)


def repeat_bands(required: NDArray[np.bool_], allowed: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """The layer bands [z0, z1) of one patch's (nx, ny, nz) arrays (module doc).

    A run of at least two repeats of REPEAT_PERIOD identical layers (required and allowed) is
    cut every REPEAT_PERIOD layers inside it, and at its start where its layer stands wholly on
    the layer below. A cut is never made under a layer that overhangs the one below it (a roof
    on its posts, a lintel over an opening): the blocks that tie an overhang to the courses
    under it must stay in one band. The bands cover 0..nz."""
    nz = required.shape[2]
    layers = [(required[:, :, z], allowed[:, :, z]) for z in range(nz)]
    keys = [r.tobytes() + a.tobytes() for r, a in layers]
    cuts = {0, nz}
    start = 0
    for z in range(1, nz + 1):
        if z < nz and keys[z] == keys[start]:
            continue
        length = z - start
        if length >= 2 * REPEAT_PERIOD:
            cuts.update(range(start + REPEAT_PERIOD, z, REPEAT_PERIOD))
            if start > 0:
                (r, a), (r_below, a_below) = layers[start], layers[start - 1]
                if not (r & ~r_below).any() and not (a & ~a_below).any():
                    cuts.add(start)
        start = z
    return list(itertools.pairwise(sorted(cuts)))


def decompose(
    cells: NDArray[np.int64],
    scaffold: NDArray[np.int64] | None = None,
    repeats: bool = False,
    whole: frozenset[int] = frozenset(),
) -> Decomposition:
    """Split a target into bottom-aligned patches of at most PATCH_CELLS^3 (Algorithm 4).

    cells: (n, 3) int global required cells, non-negative, z = 0 the ground. scaffold: (m, 3)
    optional cells a block may also occupy (§3.4). repeats: also cut each patch's vertical
    repeats into bands (``repeat_bands``), as ``plan`` does; False gives the 16^3 windows alone.
    whole: windows to leave uncut even so (``plan`` plans a window whole where a band of it
    could not be planned).
    """
    req_cells = _check_cells(cells, "cells")
    none = np.zeros((0, 3), dtype=np.int64)
    scaf_cells = _check_cells(scaffold if scaffold is not None else none, "scaffold")
    every = np.concatenate([req_cells, scaf_cells]) if len(scaf_cells) else req_cells
    if not len(every):
        return Decomposition((), (), (), (), 0.0)
    shape = tuple(int(v) + 1 for v in every.max(axis=0))
    required = _grid(req_cells, shape)  # type: ignore[arg-type]
    allowed = required | _grid(scaf_cells, shape)  # type: ignore[arg-type]
    planes = symmetry_planes(required, allowed)
    nx, ny, nz = shape
    patches: list[Patch] = []
    keys_of: dict[bytes, int] = {}
    chunks: list[ChunkCuts] = []
    cost = 0.0
    W = PATCH_CELLS
    window = -1
    for z0 in range(0, nz, W):
        z1 = min(z0 + W, nz)
        # each chunk's cuts fit its own layers (the walls below a roof need not be cut where
        # the roof is); the chunk is symmetric wherever the whole target is
        t = ChunkTarget(required[:, :, z0:z1], allowed[:, :, z0:z1])
        cuts_x, c = split_axis(t, 0, (slice(0, nx), slice(0, ny)), planes)
        cost += c
        cuts_y: list[list[int]] = []
        for x0, x1 in itertools.pairwise(cuts_x):
            cy, c = split_axis(t, 1, (slice(x0, x1), slice(0, ny)), planes)
            cuts_y.append(cy)
            cost += c
        chunks.append(ChunkCuts(z0, tuple(cuts_x), tuple(tuple(v) for v in cuts_y)))
        for (x0, x1), cy in zip(itertools.pairwise(cuts_x), cuts_y, strict=True):
            for y0, y1 in itertools.pairwise(cy):
                a_sub = allowed[x0:x1, y0:y1, z0:z1]
                if not a_sub.any():
                    continue
                window += 1
                r_sub = required[x0:x1, y0:y1, z0:z1]
                uncut = not repeats or window in whole or int(r_sub.sum()) <= REPEAT_MIN_VOXELS
                bands = [(0, z1 - z0)] if uncut else repeat_bands(r_sub, a_sub)
                for b0, b1 in bands:
                    if not a_sub[:, :, b0:b1].any():
                        continue
                    patches.append(
                        _patch(
                            len(patches),
                            (x0, y0, z0 + b0),
                            r_sub[:, :, b0:b1],
                            a_sub[:, :, b0:b1],
                            required[x0:x1, y0:y1, z0 + b0 - 1] if z0 + b0 > 0 else None,
                            keys_of,
                            window,
                        )
                    )
    unique = tuple(p.patch_id for p in patches if p.unique)
    return Decomposition(tuple(patches), unique, planes, tuple(chunks), cost)


def _patch(
    pid: int,
    offset: tuple[int, int, int],
    req_sub: NDArray[np.bool_],
    alw_sub: NDArray[np.bool_],
    below: NDArray[np.bool_] | None,
    keys_of: dict[bytes, int],
    window: int,
) -> Patch:
    """One patch from its (nx, ny, nz) arrays and the required layer under it (None: the
    ground), made the mirror image of an earlier byte-identical one where there is one."""
    W = PATCH_CELLS
    nx, ny, nz = req_sub.shape
    req = np.zeros((W, W, W), dtype=bool)
    alw = np.zeros((W, W, W), dtype=bool)
    req[:nx, :ny, :nz] = req_sub
    alw[:nx, :ny, :nz] = alw_sub
    if below is None:
        floor = np.ones((W, W), dtype=bool)
    else:
        floor = np.zeros((W, W), dtype=bool)
        floor[:nx, :ny] = below
    ext = (nx, ny)
    rep, mirror = pid, (False, False)
    for m in _MIRRORS:
        mirrored = (_mirror_local(a, ext, m) for a in (req, alw, floor))
        k = _key(*mirrored)
        if k in keys_of:
            rep, mirror = keys_of[k], m
            break
    if rep == pid:
        keys_of[_key(req, alw, floor)] = pid
    return Patch(pid, offset, (nx, ny, nz), req, alw, floor, rep, mirror, window)


# --- reuse and stitching ----------------------------------------------------------------------


def mirror_cells(
    cells: NDArray[np.int64], extent: tuple[int, int], mirror: tuple[bool, bool]
) -> NDArray[np.int64]:
    """(k, 3) local cells mirrored in x and/or y within a patch's (nx, ny) extent."""
    out = np.asarray(cells, dtype=np.int64).reshape(-1, 3).copy()
    if mirror[0]:
        out[:, 0] = extent[0] - 1 - out[:, 0]
    if mirror[1]:
        out[:, 1] = extent[1] - 1 - out[:, 1]
    return out


def plan_cells(plan: PatchPlan) -> list[NDArray[np.int64]]:
    """(k, 3) local cells of each placement of a plan, in order."""
    return [
        placement_cells(PLANNER_BLOCK_NAMES[int(b)], int(q), (int(a[0]), int(a[1]), int(a[2])))
        for b, q, a in zip(plan.block_ids, plan.yaws, plan.anchors, strict=True)
    ]


def reconstruct(
    plan: PatchPlan, source_patch: Patch, target_patch: Patch, mirror: tuple[bool, bool]
) -> PatchPlan:
    """The plan of ``target_patch`` from its representative's: each placement's cells mirrored
    (within the target's extent), then found as a row of the target's own placement table.

    ``decompose`` records ``mirror`` as the mirrors that, applied within the target's extent,
    map the target's local arrays onto the source's; the same map takes the source's cells to
    the target's. Raises ReconstructError when a mirrored placement has no row (the catalog
    is not mirror-closed for it, or the patches are not mirror images)."""
    table = placement_table(target_patch.allowed)
    rows: list[int] = []
    for i, cells in enumerate(plan_cells(plan)):
        row = table.index_of(mirror_cells(cells, target_patch.extent[:2], mirror))
        if row is None:
            raise ReconstructError(
                f"placement {i} ({PLANNER_BLOCK_NAMES[int(plan.block_ids[i])]}, yaw "
                f"{int(plan.yaws[i])}) mirrored by {mirror} has no row in patch "
                f"{target_patch.patch_id}'s placement table (source patch "
                f"{source_patch.patch_id})"
            )
        rows.append(row)
    idx = np.asarray(rows, dtype=np.int64)
    return dataclasses.replace(
        plan,
        patch_id=target_patch.patch_id,
        block_ids=table.block_ids[idx].copy(),
        yaws=table.yaws[idx].copy(),
        anchors=table.anchors[idx].reshape(-1, 3).copy(),
        funnel=table.funnel,
        checkpoint=None,
    )


def patch_plans(
    decomposition: Decomposition, plans: Mapping[int, PatchPlan]
) -> dict[int, PatchPlan]:
    """A plan for every patch: those given, and the rest reconstructed from their
    representatives' (``plans`` must hold every representative's)."""
    out: dict[int, PatchPlan] = {}
    for p in decomposition.patches:
        if p.patch_id in plans:
            out[p.patch_id] = plans[p.patch_id]
        else:
            rep = decomposition.patch(p.representative)
            out[p.patch_id] = reconstruct(plans[rep.patch_id], rep, p, p.mirror)
    return out


def stitch(decomposition: Decomposition, plans: Mapping[int, PatchPlan]) -> list[GlobalStep]:
    """One global build order from the patch plans (missing ones reconstructed).

    Lower z chunks first; within a chunk the patches' placements (a patch's repeat bands
    included) are interleaved by the placement's lowest global layer (its running maximum
    along the patch's own sequence, so each patch's order is kept exactly), ties by patch
    order, so the build rises course by course across the whole chunk.
    """
    full = patch_plans(decomposition, plans)
    items: list[tuple[int, int, int, int, GlobalStep]] = []
    for p in decomposition.patches:
        plan = full[p.patch_id]
        off = np.asarray(p.offset, dtype=np.int64)
        running = -1
        for k, (cells, b, q, a) in enumerate(
            zip(plan_cells(plan), plan.block_ids, plan.yaws, plan.anchors, strict=True)
        ):
            g = cells + off
            running = max(running, int(g[:, 2].min()))
            ga = np.asarray(a) + off
            anchor = (int(ga[0]), int(ga[1]), int(ga[2]))
            step = GlobalStep(PLANNER_BLOCK_NAMES[int(b)], int(q), anchor, g, p.patch_id, k)
            items.append((p.offset[2] // PATCH_CELLS, running, p.patch_id, k, step))
    items.sort(key=lambda t: t[:4])
    return [t[4] for t in items]


def global_cells(decomposition: Decomposition) -> NDArray[np.int64]:
    """(n, 3) int64 the required cells of every patch, in global indices (a test aid)."""
    out: list[NDArray[np.int64]] = []
    for p in decomposition.patches:
        out.append(np.argwhere(p.required).astype(np.int64) + np.asarray(p.offset))
    return np.concatenate(out) if out else np.zeros((0, 3), dtype=np.int64)
