"""Target evolution as the pipeline runs it (§3.4.2, Figure 3.16): detect, probe, grow, build.

1. **Detect**: the validators of §3.4.1 on the whole target (what is wrong, in C.1's order).
2. **Probe**: a capped ``search`` plan of the target as it is. The strict validators are
   conservative and the planner sometimes builds what they reject, so the probe settles the
   question before anything is added: a target that builds goes to the planner unchanged.
3. **Grow**: Algorithm 1 (``repair_progressive``) on each of the planner's patches of the
   target (its bottom-aligned 16^3 grid), each patch growing inside its own 16^3 window; the
   union of the growth is offered to the planner as *scaffold*: cells it may use and is not
   graded on. When the grown target still does not build, the probe's dead end guides one more
   local step (the enclosed voids and residues the validators miss, §3.4.1): every target cell
   the probe left uncovered gets the empty cells under it down to support, and, when it sits in
   no 2x2 window of cells in its layer, the missing cells of its fullest window. These cells
   are offered as *required*, not scaffold: a column under a floating part must stand whole
   before anything rests on it, and the mask's layer order and stagger safety hold only for
   required cells (as scaffold, a half-built column under a stagger's overhang fails the force
   balance). Coverage is still graded on the original. Then the repair runs again on the
   grown shape and the probe is repeated, ``grow_rounds`` times at most, so a target that
   cannot be rescued ends as ``stuck`` instead of looping.
4. **Build**: the final plan of the original target with the growth as scaffold (``rl``
   warm-started from the cantilever policy, or ``search``); coverage is graded on the original.

The planner is injected (``PlanFn``, ``PatchesFn``): this module imports no service and no
transport; ``service.py`` wires them to the planner's ``plan`` job and ``patches`` procedure.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray

from proto.catalog import placement_cells
from proto.planner import PatchBox, PlanReply
from services.evolver.repair import Mutation, repair_progressive
from services.evolver.validators import collect_violations

WINDOW_CELLS: Final[int] = 16
"""Side of the window a patch may grow in: the planner's 16^3 workspace (§3.3.4)."""

ProbeRole = Literal["probe", "build"]
PlanFn = Callable[[NDArray[np.int64], NDArray[np.int64], ProbeRole], PlanReply]
"""plan(required (n, 3), scaffold (m, 3), role): a planner reply; "probe" is the capped search
attempt, "build" the final plan with the request's strategy."""
PatchesFn = Callable[[NDArray[np.int64]], Sequence[PatchBox]]
"""patches(cells (n, 3)): the planner's patches of a target."""
ProgressFn = Callable[[str, float, str], None]


@dataclass(frozen=True)
class Growth:
    """One growth step: a C.1 mutation on a patch, or a probe-guided step (``patch_id`` -1)."""

    rule: str
    patch_id: int
    added: NDArray[np.int64]
    removed: NDArray[np.int64]
    reason: str


@dataclass(frozen=True)
class Probe:
    """One capped probe build and what it offered the planner."""

    round: int
    reply: PlanReply
    offered_voxels: int
    seconds: float

    @property
    def builds(self) -> bool:
        return self.reply.buildable and self.reply.coverage >= 1.0


@dataclass(frozen=True)
class EvolveOutcome:
    """Everything the evolve job reports (``EvolveReply`` is its wire form).

    required: the cells the final plan had to cover (the original less any isolated cell the
    repair removed); scaffold: the growth offered. patch_growth: per patch of the original,
    (patch id, offset, original voxels, added voxels) (Figure 6.7).
    """

    original: NDArray[np.int64]
    required: NDArray[np.int64]
    scaffold: NDArray[np.int64]
    violations: tuple[str, ...]
    growth: tuple[Growth, ...]
    patch_growth: tuple[tuple[int, tuple[int, int, int], int, int], ...]
    probes: tuple[Probe, ...]
    plan: PlanReply
    outcome: Literal["as_is", "grown", "stuck"]
    detect_grow_s: float
    plan_s: float
    covered: int = field(default=0)
    used: int = field(default=0)

    @property
    def coverage(self) -> float:
        """Filled cells of the original target over its cells, 0..1."""
        return self.covered / len(self.original) if len(self.original) else 1.0

    @property
    def probe_s(self) -> float:
        return sum(p.seconds for p in self.probes)


def _keys(cells: NDArray[np.int64]) -> set[tuple[int, int, int]]:
    return {(int(x), int(y), int(z)) for x, y, z in cells}


def _array(keys: set[tuple[int, int, int]]) -> NDArray[np.int64]:
    if not keys:
        return np.zeros((0, 3), dtype=np.int64)
    return np.array(sorted(keys), dtype=np.int64)


def built_cells(reply: PlanReply) -> set[tuple[int, int, int]]:
    """The cells the reply's blocks fill."""
    out: set[tuple[int, int, int]] = set()
    for b in reply.structure.blocks:
        out |= _keys(placement_cells(b.block, b.yaw_quarter_turns, b.anchor))
    return out


def grow_patches(
    cells: NDArray[np.int64], boxes: Sequence[PatchBox]
) -> tuple[list[Growth], list[tuple[int, tuple[int, int, int], int, int]]]:
    """Algorithm 1 on each patch of ``cells``, in a 16^3 window at the patch's offset; the
    growth in global cells (a cell two patches add is counted in the first)."""
    steps: list[Growth] = []
    per_patch: list[tuple[int, tuple[int, int, int], int, int]] = []
    seen: set[tuple[int, int, int]] = _keys(cells)
    for box in boxes:
        lo = np.array(box.offset, dtype=np.int64)
        hi = lo + np.array(box.extent, dtype=np.int64)
        inside = np.all((cells >= lo) & (cells < hi), axis=1)
        local = np.zeros((WINDOW_CELLS,) * 3, dtype=bool)
        lx, ly, lz = (cells[inside] - lo).T
        local[lx, ly, lz] = True
        result = repair_progressive(local)
        added_here = 0
        for m in result.mutations:
            g = _global(m, lo, box.patch_id)
            fresh = _keys(g.added) - seen
            seen |= fresh
            added_here += len(fresh)
            steps.append(g)
        per_patch.append((box.patch_id, box.offset, int(inside.sum()), added_here))
    return steps, per_patch


def _global(m: Mutation, offset: NDArray[np.int64], patch_id: int) -> Growth:
    return Growth(
        m.rule, patch_id, m.added.astype(np.int64) + offset, m.removed.astype(np.int64) + offset,
        m.reason,
    )  # fmt: skip


def guided_growth(
    uncovered: set[tuple[int, int, int]], shape: set[tuple[int, int, int]]
) -> tuple[set[tuple[int, int, int]], str]:
    """Cells to add under and around the cells a probe left uncovered (module docstring)."""
    add: set[tuple[int, int, int]] = set()
    for x, y, z in sorted(uncovered):
        window = max(
            (
                [(x0 + ex, y0 + ey, z) for ex in (0, 1) for ey in (0, 1)]
                for x0 in (x - 1, x)
                for y0 in (y - 1, y)
                if x0 >= 0 and y0 >= 0
            ),
            key=lambda w: sum(c in shape or c in add for c in w),
        )
        missing = [c for c in window if c not in shape and c not in add]
        if len(missing) < 4:  # never invent a free-standing 2x2
            add.update(missing)
    for x, y, z in sorted(uncovered | add):
        k = z - 1
        while k >= 0 and (x, y, k) not in shape and (x, y, k) not in add:
            add.add((x, y, k))
            k -= 1
    reason = (
        f"{len(uncovered)} cells the probe left uncovered: {len(add)} cells under and beside them"
    )
    return add, reason


def evolve_target(
    cells: NDArray[np.int64],
    plan: PlanFn,
    patches: PatchesFn,
    grow_rounds: int = 3,
    reuse_probe: bool = False,
    progress: ProgressFn | None = None,
) -> EvolveOutcome:
    """Detect, probe, grow and build ``cells`` ((n, 3) int64, non-negative); see the module
    docstring. ``reuse_probe``: the final plan is the successful probe's (a ``search`` build)."""
    say = progress or (lambda _s, _f, _m: None)
    original = np.unique(np.asarray(cells, dtype=np.int64).reshape(-1, 3), axis=0)
    t0 = time.perf_counter()
    shape_grid = np.zeros(tuple(int(v) + 1 for v in original.max(axis=0)), dtype=bool)
    shape_grid[tuple(original.T)] = True
    violations = tuple(dict.fromkeys(v.rule for v in collect_violations(shape_grid)))
    detect_s = time.perf_counter() - t0
    say("detect", 0.05, ", ".join(violations) or "no violation")

    probes: list[Probe] = []

    def probe(required: NDArray[np.int64], scaffold: NDArray[np.int64]) -> Probe:
        say("probe", 0.1 + 0.1 * len(probes), f"round {len(probes)}: {len(scaffold)} offered")
        t = time.perf_counter()
        reply = plan(required, scaffold, "probe")
        p = Probe(len(probes), reply, len(scaffold), time.perf_counter() - t)
        probes.append(p)
        return p

    none = np.zeros((0, 3), dtype=np.int64)
    first = probe(original, none)
    growth: list[Growth] = []
    patch_growth: list[tuple[int, tuple[int, int, int], int, int]] = []
    required, scaffold = original, none
    outcome: Literal["as_is", "grown", "stuck"] = "as_is"
    last = first
    if not first.builds:
        t = time.perf_counter()
        say("grow", 0.2, "Algorithm 1 on each patch")
        steps, patch_growth = grow_patches(original, patches(original))
        growth.extend(steps)
        removed = set().union(*(_keys(g.removed) for g in steps)) if steps else set()
        keep = _keys(original) - removed
        added = set().union(*(_keys(g.added) for g in steps)) - keep if steps else set()
        detect_s += time.perf_counter() - t
        outcome = "stuck"
        support: set[tuple[int, int, int]] = set()  # probe-guided cells, offered as required
        for _round in range(grow_rounds):
            required, scaffold = _array(keep | support), _array(added - support)
            last = probe(required, scaffold)
            if last.builds:
                outcome = "grown"
                break
            t = time.perf_counter()
            shape = keep | added | support
            uncovered = (keep | support) - built_cells(last.reply)
            extra, reason = guided_growth(uncovered, shape)
            if extra:
                growth.append(Growth("probe_guided", -1, _array(extra), none, reason))
            grid = _grid(shape | extra)
            again = repair_progressive(grid)
            more = _keys(again.added) - shape - extra
            for m in again.mutations:
                growth.append(_global(m, np.zeros(3, dtype=np.int64), -1))
            detect_s += time.perf_counter() - t
            if not extra and not more:
                break  # nothing left to offer: stuck
            support |= extra
            added |= more
        else:
            required, scaffold = _array(keep | support), _array(added - support)
    say("build", 0.5, f"{len(required)} required, {len(scaffold)} scaffold")
    t = time.perf_counter()
    final = last.reply if reuse_probe and last.builds else plan(required, scaffold, "build")
    plan_s = time.perf_counter() - t if final is not last.reply else last.seconds
    filled = built_cells(final)
    covered = len(filled & _keys(original))
    if outcome != "as_is":  # the final build, not the capped probes, settles the outcome
        builds = final.buildable and covered == len(original)
        outcome = "grown" if builds else "stuck"
    return EvolveOutcome(
        original=original,
        required=required,
        scaffold=scaffold,
        violations=violations,
        growth=tuple(growth),
        patch_growth=tuple(patch_growth),
        probes=tuple(probes),
        plan=final,
        outcome=outcome,
        detect_grow_s=detect_s,
        plan_s=plan_s,
        covered=covered,
        used=len(filled),
    )


def _grid(keys: set[tuple[int, int, int]]) -> NDArray[np.bool_]:
    """A bool grid holding ``keys`` with one window of room on +x, +y and +z to grow into."""
    a = _array(keys)
    grid = np.zeros(tuple(int(v) + 1 + WINDOW_CELLS for v in a.max(axis=0)), dtype=bool)
    grid[tuple(a.T)] = True
    return grid
