"""The learned planner (§3.3.3): tiny training budgets, full-coverage builds replayed under the
mask, the warm start of §3.4.2 and the stop reasons of the outer loop."""

from __future__ import annotations

import dataclasses
import io
import math
from typing import Final

import numpy as np
import pytest
import torch
from numpy.typing import NDArray
from sb3_contrib import MaskablePPO

from services.planner.env import size_factor
from services.planner.learn import (
    TrainResult,
    TrainSettings,
    _Anneal,
    _TrainCallback,
    load_resume,
    load_warm_start,
    make_model,
    train_patch,
)
from services.planner.state import BuildState, Workspace, workspace
from services.planner.tasks import PatchTask, solve_patch

W: Final[int] = 16

TINY: Final[TrainSettings] = TrainSettings(
    n_envs=2, n_steps=32, batch_size=32, eval_every_steps=64, max_total_steps=64,
    keep_sampled=False,
)  # fmt: skip
"""One 64-step rollout, one evaluation: the smoke budget."""


def grid() -> NDArray[np.bool_]:
    return np.zeros((W, W, W), dtype=bool)


def small_box() -> Workspace:
    req = grid()
    req[0:4, 0:4, 0:2] = True
    return workspace(req)


def cantilever() -> Workspace:
    """The thesis's hardware build: a 2x4 column of 6 courses under a 6x4 deck of 2 courses
    that overhangs it by 4 cells (the search planner builds it in 15 nodes)."""
    req = grid()
    req[0:2, 0:4, 0:6] = True
    req[0:6, 0:4, 6:8] = True
    return workspace(req)


def replay(ws: Workspace, rows: list[int]) -> tuple[BuildState, list[int]]:
    """Replay rows in a fresh state, asserting each is legal; returns the state and the legal
    counts along the way (the initial state included)."""
    state = BuildState(ws)
    counts = [int(state.legal().sum())]
    for row in rows:
        assert state.legal()[row], f"row {row} is illegal at step {len(state.placed)}"
        state.place(row)
        counts.append(int(state.legal().sum()))
    return state, counts


def test_settings_default_to_table_b1() -> None:
    s = TrainSettings()
    assert (s.n_envs, s.n_steps, s.batch_size, s.n_epochs) == (4, 128, 64, 3)
    assert (s.gamma, s.gae_lambda, s.clip_range, s.vf_coef) == (0.95, 0.95, 0.2, 1.0)
    assert (s.learning_rate, s.learning_rate_end, s.ent_coef, s.ent_coef_end) == (
        2e-4,
        5e-5,
        0.35,
        0.08,
    )
    assert (s.num_iters, s.max_outer_iters, s.outer_patience) == (20_000, 60, 2)
    assert s.steps_per_outer(256) == 20_000
    assert s.steps_per_outer(1024) == 20_000 * size_factor(1024) == 40_000
    assert s.planned_steps(256) == 20_000 * 60


def test_anneal_is_linear_and_clamped() -> None:
    a = _Anneal(0.35, 0.08)
    assert a(1.0) == pytest.approx(0.35)
    a.progress = 0.5
    assert a(0.3) == pytest.approx(0.215)
    a.progress = 2.0
    assert a.value() == pytest.approx(0.08)


@pytest.mark.parametrize("each_outer", [True, False])
def test_entropy_anneals_over_each_outer_iteration_or_the_run(each_outer: bool) -> None:
    ws = small_box()
    settings = TrainSettings(anneal_each_outer=each_outer)
    lr = _Anneal(settings.learning_rate, settings.learning_rate_end)
    model = make_model(ws, TINY, 0, lr)
    per_outer = settings.steps_per_outer(ws.n_required)
    span = per_outer if each_outer else settings.planned_steps(ws.n_required)
    cb = _TrainCallback(settings, lr, span, None)
    cb.init_callback(model)
    # the first rollout of the second outer iteration, three quarters through the first
    for done, start in ((3 * per_outer // 4, 0), (per_outer, per_outer)):
        model.num_timesteps = done
        if each_outer:
            cb.start = start
        cb.on_rollout_start()
        progress = (done - start) / per_outer if each_outer else done / span
        assert model.ent_coef == pytest.approx(0.35 + (0.08 - 0.35) * progress)
        assert lr(1.0) == pytest.approx(2e-4 + (5e-5 - 2e-4) * progress)
    if each_outer:
        assert model.ent_coef == pytest.approx(0.35)  # explores afresh
    else:
        assert model.ent_coef > 0.34  # one sixtieth of the run: barely annealed


def test_smoke_64_steps_returns_a_train_result() -> None:
    ws = small_box()
    r = train_patch(ws, TINY, seed=0, warm_start=None)
    assert isinstance(r, TrainResult)
    assert r.env_steps >= 64
    assert r.stop in {"complete", "steps"}
    assert r.outer_iters == 1 and r.history and r.history[0][0] == r.env_steps
    assert r.checkpoint is not None and r.checkpoint[:2] == b"PK"  # an SB3 zip
    state, counts = replay(ws, r.placements)
    assert state.coverage == pytest.approx(r.coverage)
    assert counts == r.legal_counts
    assert r.steps_per_s > 0 and r.train_s > 0


def test_rl_learns_the_cantilever_to_full_coverage() -> None:
    """An untrained policy dead-ends on the cantilever (62-77 % over five seeds), the trained
    one builds it all; the sequence is legal step by step under the mask."""
    ws = cantilever()
    settings = TrainSettings(max_total_steps=4096, keep_sampled=False)
    r = train_patch(ws, settings, seed=0, warm_start=None)
    assert r.stop == "complete" and r.complete and r.coverage == 1.0
    assert r.env_steps <= 4096
    state, counts = replay(ws, r.placements)
    assert state.complete and state.coverage == 1.0
    assert counts == r.legal_counts and counts[-1] == 0


def test_warm_start_copies_the_extractor_and_keeps_the_head_fresh() -> None:
    source = train_patch(small_box(), TINY, seed=1, warm_start=None)
    assert source.checkpoint is not None
    target = cantilever()
    fresh = make_model(target, TINY, 7, _Anneal(2e-4, 5e-5))
    warm = make_model(target, TINY, 7, _Anneal(2e-4, 5e-5))
    load_warm_start(warm, source.checkpoint)
    donor = MaskablePPO.load(io.BytesIO(source.checkpoint), device="cpu")
    for module in ("features_extractor", "mlp_extractor"):
        got = getattr(warm.policy, module).state_dict()
        want = getattr(donor.policy, module).state_dict()
        init = getattr(fresh.policy, module).state_dict()
        assert got.keys() == want.keys()
        assert all(torch.equal(got[k], want[k]) for k in got), module
        assert not all(torch.equal(got[k], init[k]) for k in got), module
    for head in ("action_net", "value_net"):
        got = getattr(warm.policy, head).state_dict()
        init = getattr(fresh.policy, head).state_dict()
        assert all(torch.equal(got[k], init[k]) for k in got), head
    assert warm.policy.action_net.out_features == len(target.table)
    r = train_patch(target, TINY, seed=0, warm_start=source.checkpoint)
    assert r.env_steps >= 64


def test_a_training_episode_that_builds_the_target_is_kept() -> None:
    """keep_sampled: the first training episode that completes the box ends the run before
    the first evaluation (64 steps), and its sequence replays legal and complete."""
    ws = small_box()
    settings = TrainSettings(
        n_envs=2, n_steps=32, batch_size=32, eval_every_steps=64, max_total_steps=4096
    )
    r = train_patch(ws, settings, seed=0, warm_start=None)
    assert r.stop == "sampled" and r.complete and r.coverage == 1.0
    assert 0 < r.env_steps <= 64 and r.history == [(r.env_steps, 1.0)]
    state, counts = replay(ws, r.placements)
    assert state.complete and counts == r.legal_counts
    kept = train_patch(ws, dataclasses.replace(settings, keep_sampled=False), 0, None)
    assert kept.stop != "sampled" and kept.env_steps >= 64


def test_resume_continues_the_patch_policy_less_the_banned_rows() -> None:
    """A repair round's task continues the patch's own policy: the extractor, MLP and value
    head whole, and the action head's rows of the placements still in the table."""
    ws = small_box()
    source = train_patch(ws, TINY, seed=3, warm_start=None)
    assert source.checkpoint is not None
    gone = 5
    banned = (ws.table.cells_xyz(gone),)
    task = PatchTask(
        patch_id=0, required=ws.required, allowed=ws.allowed, floor=ws.floor, strategy="rl",
        train=TINY, banned=banned, resume=source.checkpoint,
    )  # fmt: skip
    after = task.workspace()
    resumed = task.resumed(after)
    assert resumed is not None and resumed[0] == source.checkpoint
    rows = resumed[1]
    assert len(after.table) == len(ws.table) - 1
    assert rows.tolist() == [i for i in range(len(ws.table)) if i != gone]
    model = make_model(after, TINY, 0, _Anneal(2e-4, 5e-5))
    load_resume(model, source.checkpoint, rows)
    donor = MaskablePPO.load(io.BytesIO(source.checkpoint), device="cpu")
    for module in ("features_extractor", "mlp_extractor", "value_net"):
        got = getattr(model.policy, module).state_dict()
        want = getattr(donor.policy, module).state_dict()
        assert all(torch.equal(got[k], want[k]) for k in got), module
    assert torch.equal(model.policy.action_net.weight, donor.policy.action_net.weight[rows])
    assert torch.equal(model.policy.action_net.bias, donor.policy.action_net.bias[rows])
    # a second ban: the task names the first as the checkpoint's own
    second = dataclasses.replace(
        task, banned=(*banned, ws.table.cells_xyz(9)), resume_banned=banned
    )
    resumed2 = second.resumed(second.workspace())
    assert resumed2 is not None
    assert resumed2[1].tolist() == [i for i in range(len(ws.table) - 1) if i != 8]
    plan = solve_patch(second)
    assert plan.checkpoint is not None and plan.env_steps >= 64


def test_solve_patch_runs_the_rl_strategy_through_this_module() -> None:
    """The contract of ``tasks.solve_patch``: it imports ``TrainSettings`` and ``train_patch``
    from here and reads the result's fields into a ``PatchPlan``."""
    ws = cantilever()
    task = PatchTask(
        patch_id=7,
        required=ws.required,
        allowed=ws.allowed,
        floor=ws.floor,
        strategy="rl",
        seed=0,
        train=TrainSettings(max_total_steps=2048, keep_sampled=False),
    )
    plan = solve_patch(task)
    assert plan.strategy == "rl" and plan.complete and plan.coverage == 1.0
    assert plan.env_steps >= 512 and plan.outer_iters == 1 and plan.checkpoint is not None
    assert len(plan.legal_counts) == len(plan.block_ids) + 1
    cells = np.concatenate(plan.cells())
    assert len(np.unique(cells, axis=0)) == len(cells) == ws.n_required


def test_untileable_start_returns_at_once() -> None:
    req = grid()
    req[3, 3, 0] = True  # a 1x1 island: no block fits
    r = train_patch(workspace(req), TrainSettings(), seed=0, warm_start=None)
    assert r.stop == "dead_start" and r.coverage == 0.0 and not r.complete
    assert r.env_steps == 0 and r.placements == [] and r.checkpoint is None


def test_time_limit_stops_training() -> None:
    settings = TrainSettings(time_limit_s=0.0, guided_fallback=False)
    r = train_patch(cantilever(), settings, seed=0, warm_start=None)
    assert r.stop in {"time", "complete"}
    assert r.env_steps < 4 * 128 + 1


def test_should_stop_cancels_training_at_the_next_step() -> None:
    polls: list[int] = []

    def stop() -> bool:  # answers True from the tenth poll on
        polls.append(1)
        return len(polls) >= 10

    r = train_patch(cantilever(), TrainSettings(), seed=0, warm_start=None, should_stop=stop)
    assert r.stop == "cancelled" and not r.complete
    assert 0 < r.env_steps <= 10 * TrainSettings().n_envs  # one poll per vectorised step
    assert len(polls) == 10  # no fallback search after a cancel


def test_an_unfinished_policy_hands_over_to_the_guided_search() -> None:
    r = train_patch(cantilever(), TrainSettings(time_limit_s=0.0), seed=0, warm_start=None)
    assert r.stop in {"guided", "search", "complete"}
    assert r.complete and r.coverage == 1.0
    ws = cantilever()
    s = BuildState(ws)
    for row in r.placements:
        assert s.legal()[row]
        s.place(row)
    assert s.complete


def test_outer_loop_gives_up_on_a_target_it_cannot_finish() -> None:
    """A 4x4 first layer under an 18-cell second layer (4x5 less two corners on one side):
    even and colour-balanced, with no one-cell slit, but no union of block courses covers it,
    so every episode dead-ends once layer 0 is done; the loop stops by patience or its cap.
    (The field notes' 12x12 slab with a 2x3 hole is buildable with Table D.2's 3x2 courses.)"""
    req = grid()
    req[0:4, 0:4, 0] = True
    req[0:4, 0:5, 1] = True
    req[0, 4, 1] = req[3, 4, 1] = False
    ws = workspace(req)
    settings = TrainSettings(
        n_envs=2,
        n_steps=32,
        batch_size=32,
        eval_every_steps=64,
        num_iters=64,
        max_outer_iters=4,
        guided_fallback=False,
    )
    r = train_patch(ws, settings, seed=0, warm_start=None)
    assert not r.complete and r.coverage < 1.0
    assert r.stop in {"patience", "max_outer", "dead_start"}
    if r.stop != "dead_start":
        rollout = settings.n_envs * settings.n_steps
        per_outer = math.ceil(settings.steps_per_outer(ws.n_required) / rollout) * rollout
        assert r.outer_iters <= 4 and r.env_steps <= 4 * per_outer
        replay(ws, r.placements)
