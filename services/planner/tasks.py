"""One unit of planning work: a 16^3 patch in, a placement sequence out.

``PatchTask`` and ``PatchPlan`` are plain picklable data, so a task can run in this process, in
a spawned pool worker or as a Ray task with the same ``solve_patch``. Both strategies of the
``plan`` procedure (``rl`` and ``search``) solve a task on the identical placement table and
mask; only the chooser differs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from proto.catalog import PLANNER_BLOCK_NAMES, placement_cells
from services.planner.placements import Funnel, placement_table
from services.planner.search import SearchSettings, search_plan
from services.planner.state import Workspace, table_without, workspace

if TYPE_CHECKING:
    from services.planner.learn import TrainSettings

Strategy = Literal["rl", "search"]


@dataclass(frozen=True)
class PatchTask:
    """A patch to plan. Arrays are local to the patch, indexed [x, y, z].

    required, allowed: (W, W, W) bool. floor: (W, W) bool, what the patch's z = 0 stands on.
    warm_start: a policy checkpoint (bytes of an SB3 zip) whose feature extractor seeds the
    learner (§3.4.2); None trains from scratch. banned: (k, 3) local cells of placements the
    planner may not use (ruled out by the buildability checker in an earlier round).
    resume: this patch's own policy from the round before (bytes of an SB3 zip), trained with
    ``resume_banned`` banned; a repair round continues it rather than starting again.
    """

    patch_id: int
    required: NDArray[np.bool_]
    allowed: NDArray[np.bool_]
    floor: NDArray[np.bool_]
    strategy: Strategy = "search"
    seed: int = 0
    search: SearchSettings = field(default_factory=SearchSettings)
    train: TrainSettings | None = None
    warm_start: bytes | None = None
    banned: tuple[NDArray[np.int64], ...] = ()
    resume: bytes | None = None
    resume_banned: tuple[NDArray[np.int64], ...] = ()

    def workspace(self) -> Workspace:
        return workspace(self.required, self.allowed, self.floor, self.banned)

    def resumed(self, ws: Workspace) -> tuple[bytes, NDArray[np.int64]] | None:
        """``resume`` and, for each row of ``ws.table`` (this task's workspace), its row in
        the table ``resume`` was trained on (``ws``'s placements less ``resume_banned``, which
        holds every row of ``ws.table``); None when there is nothing to resume or a row is
        missing there."""
        if self.resume is None:
            return None
        before = table_without(placement_table(ws.allowed), self.resume_banned)
        rows = [before.index_of(ws.table.cells_xyz(i)) for i in range(len(ws.table))]
        if any(r is None for r in rows):
            return None
        return self.resume, np.asarray(rows, dtype=np.int64)


@dataclass(frozen=True)
class PatchPlan:
    """A patch's build: its placements in order, local to the patch, and what it cost.

    block_ids, yaws: (k,) int64; anchors: (k, 3) int64 local minimum corners. legal_counts:
    legal placements at each step of the sequence (Fig. 6.3b). env_steps, train_s: the
    learner's cost (0 for search); nodes: the search's placements tried (0 for rl).
    checkpoint: the trained policy (bytes of an SB3 zip) for the model registry, or None.
    """

    patch_id: int
    strategy: Strategy
    block_ids: NDArray[np.int64]
    yaws: NDArray[np.int64]
    anchors: NDArray[np.int64]
    coverage: float
    complete: bool
    stop: str
    legal_counts: list[int]
    funnel: Funnel
    solve_s: float
    env_steps: int = 0
    train_s: float = 0.0
    nodes: int = 0
    outer_iters: int = 0
    checkpoint: bytes | None = None

    def cells(self) -> list[NDArray[np.int64]]:
        """(n, 3) int64 local cells of each placement, in build order."""
        return [
            placement_cells(PLANNER_BLOCK_NAMES[int(b)], int(q), (int(a[0]), int(a[1]), int(a[2])))
            for b, q, a in zip(self.block_ids, self.yaws, self.anchors, strict=True)
        ]


def plan_from_rows(
    task: PatchTask,
    ws: Workspace,
    rows: list[int],
    coverage: float,
    complete: bool,
    stop: str,
    legal_counts: list[int],
    solve_s: float,
    **cost: object,
) -> PatchPlan:
    """A ``PatchPlan`` from rows of the workspace's placement table."""
    idx = np.asarray(rows, dtype=np.int64)
    t = ws.table
    return PatchPlan(
        patch_id=task.patch_id,
        strategy=task.strategy,
        block_ids=t.block_ids[idx].copy() if len(idx) else np.zeros(0, dtype=np.int64),
        yaws=t.yaws[idx].copy() if len(idx) else np.zeros(0, dtype=np.int64),
        anchors=t.anchors[idx].copy() if len(idx) else np.zeros((0, 3), dtype=np.int64),
        coverage=coverage,
        complete=complete,
        stop=stop,
        legal_counts=legal_counts,
        funnel=t.funnel,
        solve_s=solve_s,
        **cost,  # type: ignore[arg-type]
    )


def solve_patch(task: PatchTask, should_stop: Callable[[], bool] | None = None) -> PatchPlan:
    """Plan one patch with the task's strategy (runs in any process).

    should_stop: polled at every training step of the ``rl`` strategy; once it answers True the
    training ends with stop "cancelled" (an executor stopping a spare it no longer needs)."""
    t0 = time.perf_counter()
    ws = task.workspace()
    if task.strategy == "search":
        r = search_plan(ws, task.search)
        return plan_from_rows(
            task, ws, r.placements, r.coverage, r.complete, r.stop, r.legal_counts,
            time.perf_counter() - t0, nodes=r.nodes,
        )  # fmt: skip
    from services.planner.learn import TrainSettings, train_patch

    result = train_patch(
        ws, task.train or TrainSettings(), task.seed, task.warm_start, task.resumed(ws),
        should_stop,
    )  # fmt: skip
    return plan_from_rows(
        task, ws, result.placements, result.coverage, result.complete, result.stop,
        result.legal_counts, time.perf_counter() - t0, env_steps=result.env_steps,
        train_s=result.train_s, outer_iters=result.outer_iters, checkpoint=result.checkpoint,
    )  # fmt: skip
