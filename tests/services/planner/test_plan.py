"""The plan pipeline: patches, solve, stitch, check, and the checker's feedback into the mask."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from services.planner.buildability import CertifyOutcome, RobotSetup, Stance
from services.planner.executors import OnDone, PatchResult, Spare
from services.planner.learn import TrainSettings
from services.planner.patches import PATCH_CELLS
from services.planner.plan import PlanSettings, plan_target
from services.planner.search import SearchSettings
from services.planner.tasks import PatchTask, solve_patch
from services.stability.certify import certify
from services.stability.types import Block, RobotStance


class InlineExecutor:
    """Solves tasks in this process, in order (the executors' contract without processes)."""

    def __init__(self) -> None:
        self.tasks: list[PatchTask] = []

    def map(
        self,
        tasks: Sequence[PatchTask],
        on_done: OnDone | None = None,
        spares: Sequence[Spare] = (),
    ) -> list[PatchResult]:
        out: list[PatchResult] = []
        for t in tasks:
            self.tasks.append(t)
            r = solve_patch(t)
            out.append(r)
            if on_done is not None:
                on_done(r)
        return out

    def close(self) -> None:
        pass


def physics(blocks: Sequence[tuple[str, np.ndarray]], stances: Sequence[Sequence[Stance]]):
    report = certify(
        [Block(b, c) for b, c in blocks],
        [[RobotStance(feet_cells=s.feet_cells, mass_kg=s.mass_kg) for s in st] for st in stances],
    )
    return CertifyOutcome(
        report.all_stand,
        report.first_failing_step,
        tuple(v.block_id for v in report.first_failing),
        report.total_s,
        tuple(v.step for v in report.steps if not v.stable),
    )


def _cells(occ: np.ndarray) -> np.ndarray:
    return np.argwhere(occ).astype(np.int64)


def test_symmetric_wall_is_planned_once_and_mirrored() -> None:
    occ = np.zeros((28, 2, 4), dtype=bool)
    occ[:, :, :] = True
    occ[12:16, :, 0:2] = False  # a doorway in the middle: symmetric about x = 14
    out = plan_target(_cells(occ), PlanSettings(), InlineExecutor(), physics)
    assert out.coverage == 1.0
    assert out.report is not None and out.report.buildable
    assert len(out.decomposition.patches) == 2 and len(out.decomposition.unique_ids) == 1
    placed = np.concatenate([s.cells for s in out.steps])
    assert len(placed) == occ.sum() == len({tuple(c) for c in placed.tolist()})


def test_an_unstable_placement_is_banned_and_its_patch_planned_again() -> None:
    occ = np.zeros((8, 4, 2), dtype=bool)
    occ[:] = True
    first = plan_target(_cells(occ), PlanSettings(certify=False), InlineExecutor(), None)
    k0 = next(k for k, s in enumerate(first.steps) if s.anchor[2] == 1)
    refused = f"{k0}:{first.steps[k0].block_name}"
    refused_cells = {tuple(c) for c in first.steps[k0].cells.tolist()}
    calls: list[int] = []

    def picky(blocks, _stances):  # a physics that will not carry that one placement
        calls.append(len(blocks))
        for k, (block_id, cells) in enumerate(blocks):
            if block_id == refused and {tuple(c) for c in cells.tolist()} == refused_cells:
                return CertifyOutcome(False, k, (block_id,), 0.0, (k,))
        return CertifyOutcome(True, None, (), 0.0, ())

    executor = InlineExecutor()
    out = plan_target(_cells(occ), PlanSettings(robots=RobotSetup(mode="none")), executor, picky)
    assert len(executor.tasks) == 2 and len(executor.tasks[1].banned) == 1
    assert out.coverage == 1.0
    assert out.report is not None and out.report.buildable
    for s in out.steps:  # the refused placement is not used again
        assert {tuple(c) for c in s.cells.tolist()} != refused_cells
    assert len(calls) == 2


def test_a_repair_round_continues_the_patch_policy() -> None:
    """rl: the round after a refused placement trains on from the patch's own checkpoint (the
    one that chose it), naming the bans that checkpoint was trained with."""
    occ = np.zeros((8, 4, 2), dtype=bool)
    occ[:] = True
    refused: list[set[tuple[int, ...]]] = []

    def picky(blocks, _stances):  # refuses the first upper-course placement it is shown
        for k, (block_id, cells) in enumerate(blocks):
            here = {tuple(c) for c in cells.tolist()}
            if min(c[2] for c in here) == 1 and (not refused or here in refused):
                refused[:] = [here]
                return CertifyOutcome(False, k, (block_id,), 0.0, (k,))
        return CertifyOutcome(True, None, (), 0.0, ())

    train = TrainSettings(n_envs=2, n_steps=32, batch_size=32, max_total_steps=2048)
    settings = PlanSettings(
        strategy="rl", train=train, robots=RobotSetup(mode="none"), repair_rounds=1
    )
    executor = InlineExecutor()
    out = plan_target(_cells(occ), settings, executor, picky)
    first, retry = executor.tasks[0], executor.tasks[1]
    assert first.resume is None and len(retry.banned) == 1 and retry.resume_banned == ()
    assert retry.resume is not None and retry.resume[:2] == b"PK"
    assert out.solves[0].checkpoint == retry.resume
    assert out.coverage == 1.0


def test_checker_verdicts_come_back_with_the_plan() -> None:
    occ = np.zeros((4, 4, 2), dtype=bool)
    occ[:] = True
    out = plan_target(_cells(occ), PlanSettings(), InlineExecutor(), physics)
    assert out.report is not None and out.report.buildable
    assert out.voxels_required == out.voxels_used == 32
    assert out.unstable_voxels == 0


class BandStarvingExecutor(InlineExecutor):
    """Gives every band (a task shorter than its window) no search budget, so none plans."""

    def map(
        self,
        tasks: Sequence[PatchTask],
        on_done: OnDone | None = None,
        spares: Sequence[Spare] = (),
    ) -> list[PatchResult]:
        starved = [
            dataclasses.replace(t, search=SearchSettings(node_budget=1))
            if int(np.argwhere(t.required)[:, 2].max()) + 1 < PATCH_CELLS
            else t
            for t in tasks
        ]
        return super().map(starved, on_done, spares)


def test_a_tall_wall_plans_in_repeat_bands() -> None:
    occ = np.ones((4, 16, PATCH_CELLS), dtype=bool)
    executor = InlineExecutor()
    out = plan_target(_cells(occ), PlanSettings(certify=False), executor, None)
    assert out.complete and out.coverage == 1.0
    assert len(out.decomposition.patches) == 8 and len(executor.tasks) == 2
    whole = plan_target(
        _cells(occ), PlanSettings(certify=False, repeats=False), InlineExecutor(), None
    )
    assert whole.complete and len(whole.decomposition.patches) == 1


def test_a_window_whose_bands_do_not_plan_is_planned_whole() -> None:
    occ = np.ones((4, 16, PATCH_CELLS), dtype=bool)
    executor = BandStarvingExecutor()
    stages: list[str] = []
    out = plan_target(
        _cells(occ),
        PlanSettings(certify=False),
        executor,
        None,
        progress=lambda stage, _f, _m: stages.append(stage),
    )
    assert "merge" in stages
    assert out.complete and out.coverage == 1.0
    assert len(out.decomposition.patches) == 1  # the window, uncut
    assert len(executor.tasks) == 3  # two bands tried, then the whole window


class SpareRunningExecutor(InlineExecutor):
    """Solves every task with the search strategy (bands starved when ``starve``), then each
    spare still needed, as a pool's idle worker would: the plan logic of spares, untrained."""

    def __init__(self, starve: bool) -> None:
        super().__init__()
        self.starve = starve
        self.spares: list[Spare] = []

    def map(
        self,
        tasks: Sequence[PatchTask],
        on_done: OnDone | None = None,
        spares: Sequence[Spare] = (),
    ) -> list[PatchResult]:
        searched = [dataclasses.replace(t, strategy="search") for t in tasks]
        solver = BandStarvingExecutor() if self.starve else InlineExecutor()
        out = solver.map(searched, on_done)
        self.tasks += solver.tasks
        by_patch = {r.patch_id: r for r in out}
        for s in spares:
            self.spares.append(s)
            if s.needed(by_patch):
                s.result = solve_patch(dataclasses.replace(s.task, strategy="search"))
        return out


def test_a_window_whose_bands_do_not_plan_comes_whole_from_its_spare() -> None:
    occ = np.ones((4, 16, PATCH_CELLS), dtype=bool)
    executor = SpareRunningExecutor(starve=True)
    certified: list[int] = []

    def counting(
        blocks: Sequence[tuple[str, np.ndarray]], stances: Sequence[Sequence[Stance]]
    ) -> CertifyOutcome:
        certified.append(len(blocks))
        return physics(blocks, stances)

    settings = PlanSettings(strategy="rl", robots=RobotSetup(mode="none"))
    out = plan_target(_cells(occ), settings, executor, counting)
    assert out.complete and out.coverage == 1.0
    assert len(out.decomposition.patches) == 1  # the window, uncut
    assert len(executor.tasks) == 2  # the two bands; the whole window was the spare's
    (spare,) = executor.spares
    assert spare.watch == {t.patch_id for t in executor.tasks}
    assert int(spare.task.required.sum()) == int(occ.sum())
    assert len(out.solves) == 3 and out.solves[-1] is spare.result
    assert out.speculative == []
    assert certified == [len(out.steps)]  # the pass whose bands failed was not certified


def test_a_spare_its_bands_do_not_need_is_not_used() -> None:
    occ = np.ones((4, 16, PATCH_CELLS), dtype=bool)
    executor = SpareRunningExecutor(starve=False)
    settings = PlanSettings(strategy="rl", certify=False)
    out = plan_target(_cells(occ), settings, executor, None)
    assert out.complete and len(out.decomposition.patches) == 8
    (spare,) = executor.spares
    assert spare.result is None and out.speculative == []
    assert len(out.solves) == 2
    searching = SpareRunningExecutor(starve=False)
    assert plan_target(_cells(occ), PlanSettings(certify=False), searching, None).complete
    assert searching.spares == []  # the search strategy is offered no spares
