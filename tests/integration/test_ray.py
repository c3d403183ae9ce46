"""Patch training on a real (private, loopback) Ray: a target split into patches, one task per
unique patch, plans stitched back into one build. Ray here sends nothing off this machine:
usage stats off, a HOME whose ``ray_bootstrap_config.yaml`` stops the cloud-metadata probe,
no dashboard, true loopback binding, and it is shut down at the end."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from numpy.typing import NDArray

from services.planner.executors import PatchResult, RayExecutor
from services.planner.patches import Decomposition, decompose, stitch
from services.planner.tasks import PatchPlan, PatchTask

pytestmark = pytest.mark.integration


def two_patch_wall() -> NDArray[np.int64]:
    """A wall 2 thick, 24 long and 6 high with a window: two patches along y."""
    g = np.ones((2, 24, 6), dtype=bool)
    g[:, 6:10, 2:4] = False
    return np.argwhere(g).astype(np.int64)


def tasks_for(d: Decomposition, **kw: object) -> list[PatchTask]:
    return [
        PatchTask(pid, d.patch(pid).required, d.patch(pid).allowed, d.patch(pid).floor, **kw)  # type: ignore[arg-type]
        for pid in d.unique_ids
    ]


@pytest.fixture(scope="module")
def ray_executor(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RayExecutor]:
    pytest.importorskip("ray")
    home = tmp_path_factory.mktemp("ray-home")
    (home / "ray_bootstrap_config.yaml").write_text("{}\n")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(home))
        mp.setenv("RAY_USAGE_STATS_ENABLED", "0")
        mp.setenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
        mp.setenv("RAY_memory_monitor_refresh_ms", "0")
        # a private loopback Ray needs no token; with auth on, a second Ray in this process
        # looks for the token the first one wrote under the other test HOME and aborts
        mp.setenv("RAY_AUTH_MODE", "disabled")
        ex = RayExecutor("local", num_cpus=2)
        try:
            yield ex
        finally:
            ex.close()


@pytest.mark.timeout(120)
def test_two_patches_planned_on_ray_with_search(ray_executor: RayExecutor) -> None:
    import ray

    assert [n["NodeManagerAddress"] for n in ray.nodes()] == ["127.0.0.1"]
    target = two_patch_wall()
    d = decompose(target)
    assert len(d.unique_ids) == 2
    done: list[PatchResult] = []
    plans = ray_executor.map(tasks_for(d, strategy="search"), on_done=done.append)
    assert len(done) == 2
    assert all(isinstance(p, PatchPlan) and p.complete for p in plans), plans
    steps = stitch(d, {p.patch_id: p for p in plans if isinstance(p, PatchPlan)})
    built = np.concatenate([s.cells for s in steps])
    assert len(np.unique(built, axis=0)) == len(built) == len(target)


@pytest.mark.timeout(300)
def test_two_patches_trained_on_ray_with_rl(ray_executor: RayExecutor) -> None:
    learn = pytest.importorskip("services.planner.learn")
    tiny = learn.TrainSettings(
        n_envs=2, n_steps=32, batch_size=32, eval_every_steps=64, max_total_steps=64
    )
    d = decompose(two_patch_wall())
    plans = ray_executor.map(tasks_for(d, strategy="rl", train=tiny, seed=0))
    assert [p.patch_id for p in plans] == list(d.unique_ids)
    for p in plans:
        assert isinstance(p, PatchPlan), getattr(p, "error", p)
        assert p.strategy == "rl" and p.env_steps > 0
        assert 0.0 <= p.coverage <= 1.0
