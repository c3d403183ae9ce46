"""Executors: a spawned local pool and a private loopback Ray give the same plans, in task
order, with on_done per result and a raising task reported after one retry."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from services.planner.executors import (
    LocalExecutor,
    PatchFailure,
    PatchResult,
    RayExecutor,
    Spare,
)
from services.planner.tasks import PatchPlan, PatchTask

W = 16


def small_tasks() -> list[PatchTask]:
    """Two small patches: a 4x4x4 block and an L-shaped wall."""
    a = np.zeros((W, W, W), dtype=bool)
    a[0:4, 0:4, 0:4] = True
    b = np.zeros((W, W, W), dtype=bool)
    b[0:2, 0:8, 0:4] = True
    b[0:8, 0:2, 0:4] = True
    floor = np.ones((W, W), dtype=bool)
    return [PatchTask(7, a, a, floor), PatchTask(9, b, b, floor)]


def broken_task() -> PatchTask:
    """A task whose workspace is not a cube: ``solve_patch`` raises on every attempt."""
    bad = np.zeros((W, W, 4), dtype=bool)
    return PatchTask(3, bad, bad, np.ones((W, W), dtype=bool))


def same_plans(left: list[PatchResult], right: list[PatchResult]) -> None:
    assert len(left) == len(right)
    for x, y in zip(left, right, strict=True):
        assert isinstance(x, PatchPlan) and isinstance(y, PatchPlan)
        assert x.patch_id == y.patch_id
        np.testing.assert_array_equal(x.block_ids, y.block_ids)
        np.testing.assert_array_equal(x.yaws, y.yaws)
        np.testing.assert_array_equal(x.anchors, y.anchors)
        assert (x.coverage, x.complete) == (y.coverage, y.complete)


@pytest.fixture(scope="module")
def local_results() -> list[PatchResult]:
    seen: list[PatchResult] = []
    with LocalExecutor(max_workers=2) as ex:
        out = ex.map(small_tasks(), on_done=seen.append)
    assert sorted(r.patch_id for r in seen) == [7, 9]
    return out


def test_local_executor_solves_in_task_order(local_results: list[PatchResult]) -> None:
    assert [r.patch_id for r in local_results] == [7, 9]
    assert all(isinstance(r, PatchPlan) and r.complete for r in local_results)


def test_local_executor_reports_a_failing_task_after_one_retry() -> None:
    with LocalExecutor(max_workers=1) as ex:
        out = ex.map([broken_task(), small_tasks()[0]])
    failure, plan = out
    assert isinstance(failure, PatchFailure)
    assert failure.attempts == 2 and "ValueError" in failure.error
    assert not failure.complete and failure.stop == "failed"
    assert isinstance(plan, PatchPlan) and plan.complete


@pytest.fixture(scope="module")
def ray_executor(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RayExecutor]:
    """A private Ray on this machine only: usage stats off, a HOME whose bootstrap config
    stops the cloud-metadata probe, no dashboard, a small object store, 2 CPUs."""
    pytest.importorskip("ray")
    home = tmp_path_factory.mktemp("ray-home")
    (home / "ray_bootstrap_config.yaml").write_text("{}\n")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(home))
        mp.setenv("RAY_USAGE_STATS_ENABLED", "0")
        mp.setenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # bind to 127.0.0.1, not the LAN IP
        mp.setenv("RAY_memory_monitor_refresh_ms", "0")
        # a private loopback Ray needs no token; with auth on, a second Ray in this process
        # looks for the token the first one wrote under the other test HOME and aborts
        mp.setenv("RAY_AUTH_MODE", "disabled")
        ex = RayExecutor("local", num_cpus=2)
        try:
            yield ex
        finally:
            ex.close()
    assert Path(os.environ.get("HOME", "")) != home


def test_ray_and_local_give_identical_plans(
    ray_executor: RayExecutor, local_results: list[PatchResult]
) -> None:
    seen: list[int] = []
    out = ray_executor.map(small_tasks(), on_done=lambda r: seen.append(r.patch_id))
    assert sorted(seen) == [7, 9]
    same_plans(out, local_results)


def test_ray_reports_a_failing_task_after_one_retry(ray_executor: RayExecutor) -> None:
    (failure,) = ray_executor.map([broken_task()])
    assert isinstance(failure, PatchFailure) and failure.attempts == 2
    assert "cube" in failure.error


def test_private_ray_stays_on_loopback(ray_executor: RayExecutor) -> None:
    import ray

    nodes = ray.nodes()
    assert len(nodes) == 1
    assert nodes[0]["NodeManagerAddress"] == "127.0.0.1"
    assert ray.cluster_resources().get("CPU") == 2


def long_training() -> PatchTask:
    """A 10x10x5 box to train on for up to two minutes: a spare nobody should wait for."""
    from services.planner.learn import TrainSettings

    box = np.zeros((W, W, W), dtype=bool)
    box[0:10, 0:10, 0:5] = True
    train = TrainSettings(time_limit_s=120.0, guided_fallback=False, keep_sampled=False)
    return PatchTask(5, box, box, np.ones((W, W), dtype=bool), strategy="rl", train=train)


def test_local_executor_stops_a_spare_once_its_tasks_complete() -> None:
    spare = Spare(long_training(), watch=frozenset({7}))
    with LocalExecutor(max_workers=2) as ex:
        (plan,) = ex.map(small_tasks()[:1], spares=[spare])
        assert plan.complete
        assert spare.stopped
        assert isinstance(spare.result, PatchPlan) and spare.result.stop == "cancelled"
        assert spare.result.env_steps < 4096  # it ended at the flag, not at its time limit
        (again,) = ex.map(small_tasks()[1:])  # the worker it ran on is still in the pool
        assert again.complete


def test_a_spare_whose_task_fails_runs_to_the_end() -> None:
    with LocalExecutor(max_workers=1) as ex:
        spare = Spare(small_tasks()[0], watch=frozenset({3}))
        (failure,) = ex.map([broken_task()], spares=[spare])
    assert isinstance(failure, PatchFailure)
    assert not spare.stopped
    assert isinstance(spare.result, PatchPlan) and spare.result.complete


def test_ray_runs_a_spare_its_failed_task_needs(ray_executor: RayExecutor) -> None:
    spare = Spare(small_tasks()[0], watch=frozenset({3}))
    (failure,) = ray_executor.map([broken_task()], spares=[spare])
    assert isinstance(failure, PatchFailure)
    assert isinstance(spare.result, PatchPlan) and spare.result.complete


def test_ray_kills_a_spare_once_its_tasks_complete(ray_executor: RayExecutor) -> None:
    spare = Spare(long_training(), watch=frozenset({7}))
    (plan,) = ray_executor.map(small_tasks()[:1], spares=[spare])
    assert plan.complete and spare.stopped and spare.result is None
