"""The ``plan`` pipeline: target cells in, a build order and the checker's verdict out.

decompose into 16^3 patches (Algorithm 4) -> solve each unique patch with the chosen strategy
on an executor (local process pool or Ray) -> reconstruct mirrored and repeated patches ->
stitch one global order, course by course -> replay it in the buildability checker (§3.3.1),
with every prefix certified by the stability oracle under the robot's weight. The mask is
geometric (§3.3.3: the full optimisation is reserved for the checker), so when a prefix does
not stand the placement that broke it is banned from its patch's table and that patch is
planned again, up to ``repair_rounds`` times: the checker's verdict feeds back into the mask.

A window cut into repeat bands whose band does not plan is planned whole in a second pass. With
the ``rl`` strategy that whole window is also a spare (``executors.Spare``): a worker the bands
leave idle starts training it while the last band still trains, and stops once every band of
the window is complete, so a band that fails costs max(band, window), not band + window. A pass
in which a band failed is neither certified nor repaired; the pass after it certifies the whole.

Nothing here touches the bus: the oracle, the executor and the progress sink are given.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from services.planner.buildability import (
    BuildabilityReport,
    CertifyOracle,
    RobotSetup,
    StateOracle,
    check_buildability,
)
from services.planner.executors import Executor, PatchResult, Spare
from services.planner.patches import (
    Decomposition,
    GlobalStep,
    Patch,
    decompose,
    mirror_cells,
    patch_plans,
    stitch,
)
from services.planner.placements import STAGGER_ROLE, WORKSPACE_CELLS
from services.planner.search import SearchSettings
from services.planner.tasks import PatchPlan, PatchTask, Strategy

if TYPE_CHECKING:  # keeps torch out of search-only imports
    from services.planner.learn import TrainSettings

REPAIR_ROUNDS = 8
"""Default rounds of physics feedback: each bans one placement the checker found unstable."""

ProgressFn = Callable[[str, float, str], None]
"""(stage, fraction done 0..1, message)."""


def pretrain_target() -> NDArray[np.bool_]:
    """The canonical warm-start structure (§3.4.2): the hardware cantilever of §5.3.3, a 2x4
    column six courses tall under a two-course 6x4 deck overhanging four cells, (16,)*3."""
    W = WORKSPACE_CELLS
    req = np.zeros((W, W, W), dtype=bool)
    req[0:2, 0:4, 0:6] = True
    req[0:6, 0:4, 6:8] = True
    return req


@dataclass(frozen=True)
class PlanSettings:
    strategy: Strategy = "search"
    seed: int = 0
    search: SearchSettings = field(default_factory=SearchSettings)
    train: TrainSettings | None = None
    warm_start: bytes | None = None
    robots: RobotSetup = field(default_factory=RobotSetup)
    certify: bool = True
    repair_rounds: int = REPAIR_ROUNDS
    """Times a patch may be planned again without a placement whose prefix did not stand."""
    resume_repairs: bool = True
    """A repair round continues the patch's own policy (``learn.load_resume``) rather than
    training from the warm start again; False starts again."""
    repeats: bool = True
    """Cut each patch's vertical repeats into bands planned once and stacked (Appendix C.4;
    ``patches.repeat_bands``); False plans the 16^3 windows whole."""
    spares: bool = True
    """``rl`` only: while a window's bands train, an idle worker starts that window whole as a
    spare (``executors.Spare``), stopped once every band is complete; when a band does not
    plan, the next pass finds the window's plan made or under way, not yet to start."""


@dataclass
class PlanOutcome:
    """Everything the reply and the bench report: the order, the patches, the verdict."""

    steps: list[GlobalStep]
    decomposition: Decomposition
    results: dict[int, PatchResult]
    plans: dict[int, PatchPlan]
    report: BuildabilityReport | None
    coverage: float
    voxels_required: int
    voxels_used: int
    unstable_voxels: int
    """Voxels of the blocks that fail in the first prefix that does not stand (0 when every
    prefix stands or the first failure is geometric)."""
    plan_s: float
    certify_s: float
    solves: list[PatchPlan] = field(default_factory=list)
    """Every patch plan the executor returned, in order: each pass's and each repair round's,
    so a plan's cost (env steps, training seconds) counts the work it threw away too."""
    speculative: list[PatchPlan] = field(default_factory=list)
    """Spares' work the plan did not use: stopped once their bands were complete, or finished
    and not needed. Spent on workers the tasks left idle, it is not in ``solves``."""

    @property
    def complete(self) -> bool:
        """Full coverage, and every prefix stands where it was certified."""
        return self.coverage >= 1.0 and (self.report is None or self.report.buildable)

    @property
    def stagger_fraction(self) -> float:
        if not self.steps:
            return 0.0
        staggers = sum(1 for s in self.steps if STAGGER_ROLE[s.block_name] != "flat")
        return staggers / len(self.steps)

    def legal_counts(self) -> list[int]:
        """Legal placements per step over every solved patch's sequence (Fig. 6.3b)."""
        out: list[int] = []
        for plan in self.plans.values():
            out.extend(plan.legal_counts[:-1] if len(plan.legal_counts) > 1 else [])
        return out


def _task(p: Patch, settings: PlanSettings) -> PatchTask:
    return PatchTask(
        patch_id=p.patch_id,
        required=p.required,
        allowed=p.allowed,
        floor=p.floor,
        strategy=settings.strategy,
        seed=settings.seed,
        search=settings.search,
        train=settings.train,
        warm_start=settings.warm_start,
    )


def _tasks(dec: Decomposition, settings: PlanSettings) -> list[PatchTask]:
    tasks = [_task(dec.patch(pid), settings) for pid in dec.unique_ids]
    # Longest first (by voxels to place, the cost's proxy, Fig. 6.4): a pool then ends on
    # the small patches rather than leaving its other workers idle behind one large one.
    tasks.sort(key=lambda t: -int(np.count_nonzero(t.required)))
    return tasks


def plan_target(
    cells: NDArray[np.int64],
    settings: PlanSettings,
    executor: Executor,
    oracle: CertifyOracle | None,
    scaffold: NDArray[np.int64] | None = None,
    progress: ProgressFn | None = None,
    judge: StateOracle | None = None,
) -> PlanOutcome:
    """Plan a build order for ``cells`` ((n, 3) global cells, z = 0 the ground).

    oracle certifies every prefix (None: no physics check); judge, one state's verdict, lets
    the checker try other stances where the robot's first choice does not hold."""
    t0 = time.perf_counter()

    def say(stage: str, fraction: float, message: str) -> None:
        if progress is not None:
            progress(stage, fraction, message)

    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
    memo = _Memo()
    whole: frozenset[int] = frozenset()
    while True:
        outcome, stuck = _plan_pass(
            cells, scaffold, settings, executor, oracle, judge, say, whole, memo, t0
        )
        if not settings.repeats or outcome.complete or stuck <= whole:
            break
        whole |= stuck
        say("merge", 0.05, f"windows {sorted(stuck)} planned whole: a band of each did not plan")
    outcome.speculative = memo.speculative + list(memo.ahead.values())
    say("done", 1.0, f"coverage {outcome.coverage:.3f}")
    return outcome


def _content(p: Patch) -> bytes:
    return p.required.tobytes() + p.allowed.tobytes() + p.floor.tobytes()


@dataclass
class _Memo:
    """What the passes of one plan share."""

    known: dict[bytes, PatchResult] = field(default_factory=dict)
    """Plans by patch content (required, allowed, floor): a pass that plans some windows whole
    keeps every band it already has."""
    ahead: dict[bytes, PatchPlan] = field(default_factory=dict)
    """Finished spares' plans by content, not yet used by any pass."""
    solves: list[PatchPlan] = field(default_factory=list)
    speculative: list[PatchPlan] = field(default_factory=list)
    """Stopped spares' partial work."""

    def lookup(self, key: bytes) -> PatchResult | None:
        """The plan of a patch of this content, if one was made; a spare's, once used, counts
        among the solves."""
        hit = self.known.get(key)
        if hit is None and key in self.ahead:
            hit = self.known[key] = self.ahead.pop(key)
            self.solves.append(hit)
        return hit


def _spares(
    cells: NDArray[np.int64],
    scaffold: NDArray[np.int64] | None,
    settings: PlanSettings,
    dec: Decomposition,
    band_windows: set[int],
    whole: frozenset[int],
    todo: list[PatchTask],
    memo: _Memo,
) -> list[tuple[Spare, bytes]]:
    """For each window cut into bands some of whose plans are still to make: the task of that
    window whole (as the next pass would build it, were a band not to plan) and its content."""
    if settings.strategy != "rl" or not settings.spares or not settings.repeats:
        return []
    training = {t.patch_id for t in todo}
    out = []
    for w in sorted(band_windows):
        watch = frozenset(p.representative for p in dec.patches if p.window == w) & training
        if not watch:
            continue
        merged = decompose(cells, scaffold, repeats=True, whole=whole | {w})
        for p in merged.patches:
            if p.window == w:
                rep = merged.patch(p.representative)
                key = _content(rep)
                if key not in memo.known and key not in memo.ahead:
                    out.append((Spare(_task(rep, settings), watch), key))
    return out


def _plan_pass(
    cells: NDArray[np.int64],
    scaffold: NDArray[np.int64] | None,
    settings: PlanSettings,
    executor: Executor,
    oracle: CertifyOracle | None,
    judge: StateOracle | None,
    say: ProgressFn,
    whole: frozenset[int],
    memo: _Memo,
    t0: float,
) -> tuple[PlanOutcome, frozenset[int]]:
    """One decomposition planned, stitched and certified (module doc), and the windows whose
    bands did not all plan or whose physics repair ran out (to plan whole next). A pass in
    which a band did not plan is neither certified nor repaired: its windows are planned whole
    next, and the next pass certifies the whole."""
    say("decompose", 0.0, f"{len(cells)} voxels")
    dec = decompose(cells, scaffold, repeats=settings.repeats, whole=whole)
    tasks = _tasks(dec, settings)
    say("solve", 0.05, f"{len(dec.patches)} patches, {len(tasks)} unique")
    done: list[int] = []

    def on_done(result: PatchResult) -> None:
        done.append(result.patch_id)
        say(
            "solve",
            0.05 + 0.8 * len(done) / max(len(tasks), 1),
            f"patch {result.patch_id}: coverage {result.coverage:.2f} ({result.stop})",
        )

    results: dict[int, PatchResult] = {}
    todo = []
    for t in tasks:
        hit = memo.lookup(_content(dec.patch(t.patch_id)))
        if hit is None:
            todo.append(t)
        else:
            results[t.patch_id] = dataclasses.replace(hit, patch_id=t.patch_id)
    windows = [p.window for p in dec.patches]
    band_windows = {w for w in windows if windows.count(w) > 1}
    spares = _spares(cells, scaffold, settings, dec, band_windows, whole, todo, memo)
    for r in executor.map(todo, on_done, [s for s, _ in spares]):
        results[r.patch_id] = r
        memo.known[_content(dec.patch(r.patch_id))] = r
        if isinstance(r, PatchPlan):
            memo.solves.append(r)
    for s, key in spares:
        if isinstance(s.result, PatchPlan):  # a finished spare is the next pass's own solve
            if s.stopped:
                memo.speculative.append(s.result)
            else:
                memo.ahead[key] = s.result
    band_failed = any(
        dec.patch(pid).window in band_windows and not r.complete for pid, r in results.items()
    )
    required = {tuple(c) for c in cells.tolist()}
    plan_s = certify_s = 0.0
    banned: dict[int, list[NDArray[np.int64]]] = {}
    exhausted: set[int] = set()
    for round_ in range(settings.repair_rounds + 1):
        solved = {pid: r for pid, r in results.items() if isinstance(r, PatchPlan)}
        # a patch whose task failed outright leaves the patches that mirror it unplanned too
        planned = _only_solved(dec, solved)
        steps = stitch(planned, solved)
        plans = patch_plans(planned, solved)
        plan_s = time.perf_counter() - t0 - certify_s
        used_cells = (
            np.concatenate([s.cells for s in steps]) if steps else np.zeros((0, 3), np.int64)
        )
        covered = sum(1 for c in used_cells.tolist() if tuple(c) in required)
        coverage = covered / len(required) if required else 1.0
        report = None
        unstable = 0
        if not (settings.certify and oracle is not None and steps) or band_failed:
            break
        say("certify", 0.87, f"{len(steps)} prefixes (round {round_})")
        t1 = time.perf_counter()
        ids = [f"{k}:{s.block_name}" for k, s in enumerate(steps)]
        report = check_buildability([s.cells for s in steps], oracle, settings.robots, ids, judge)
        certify_s += time.perf_counter() - t1
        failing = set(report.failing_block_ids) if report.cause == "unstable" else set()
        unstable = sum(len(s.cells) for k, s in enumerate(steps) if ids[k] in failing)
        if report.buildable or report.cause != "unstable":
            break
        bad = steps[int(report.first_failing_step or 0)]
        patch = dec.patch(bad.patch_id)
        if round_ == settings.repair_rounds:
            exhausted.add(patch.window)
            break
        # physics in the loop: the placement whose prefix does not stand is taken out of its
        # patch's table, and that patch is planned again (mirrors follow their representative)
        rep = dec.patch(patch.representative)
        local = bad.cells - np.asarray(patch.offset, dtype=np.int64)
        banned.setdefault(rep.patch_id, []).append(
            mirror_cells(local, patch.extent[:2], patch.mirror)
        )
        say("repair", 0.87, f"round {round_ + 1}: patch {rep.patch_id} without {bad.block_name}")
        before = results.get(rep.patch_id)
        resume = (
            before.checkpoint if settings.resume_repairs and isinstance(before, PatchPlan) else None
        )
        retry = [
            dataclasses.replace(
                t,
                banned=tuple(banned[rep.patch_id]),
                resume=resume,
                resume_banned=tuple(banned[rep.patch_id][:-1]),
            )
            for t in tasks
            if t.patch_id == rep.patch_id
        ]
        for r in executor.map(retry):
            results[r.patch_id] = r
            if isinstance(r, PatchPlan):
                memo.solves.append(r)
    # a band that does not plan (or plans only into an order that does not stand) may plan
    # inside its whole window, where blocks may cross the band's cuts
    incomplete = {
        dec.patch(pid).window
        for pid, r in results.items()
        if not (isinstance(r, PatchPlan) and r.complete)
    }
    stuck = frozenset((incomplete | exhausted) & band_windows)
    outcome = PlanOutcome(
        steps=steps,
        decomposition=dec,
        results=results,
        plans=plans,
        report=report,
        coverage=coverage,
        voxels_required=len(required),
        voxels_used=len(used_cells),
        unstable_voxels=unstable,
        plan_s=plan_s,
        certify_s=certify_s,
        solves=memo.solves,
    )
    return outcome, stuck


def _only_solved(dec: Decomposition, solved: dict[int, PatchPlan]) -> Decomposition:
    """The decomposition without the patches whose representative has no plan."""
    return dataclasses.replace(
        dec,
        patches=tuple(p for p in dec.patches if p.representative in solved),
        unique_ids=tuple(u for u in dec.unique_ids if u in solved),
    )
