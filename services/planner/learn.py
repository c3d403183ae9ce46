"""The learned planner of §3.3.3: MaskablePPO on one workspace, inside an outer retrain loop.

``train_patch`` trains a fresh policy (optionally warm-started, §3.4.2) on one ``Workspace``
and returns the best build that a deterministic masked rollout of it produced::

    for outer in 1 .. max_outer_iters:                  # Table B.1, outer retrain loops
        repeat until num_iters x size_factor steps are spent in this outer iteration:
            PPO-learn eval_every_steps more steps       # every rollout for the first 4,096
                a training episode builds the target -> stop "sampled" (keep_sampled)
                should_stop() at any step -> stop "cancelled" (a spare no longer needed)
            evaluate: one deterministic masked rollout on a fresh env, keep the best
            full coverage -> stop "complete"; wall-clock / step cap -> stop "time" / "steps"
        no better coverage than before this outer iteration -> patience += 1
        patience == outer_patience -> stop "patience"
    -> stop "max_outer"
    short of full coverage: the policy orders a bounded search on the same mask -> "guided";
        failing that, the search planner's own order -> "search" (both reported per patch)

The evaluation is what ends most runs: §6.2.1 reports a median patch cost of 1,024 environment
steps and half the patches solved "at the first evaluation", so training stops as soon as a
rollout reaches full coverage rather than spending the rest of the budget.

Legality is guaranteed twice: the policy's distribution is masked (``predict`` gets
``action_masks=``; without it SB3 samples illegal actions, sb3-contrib issues #178 and #212),
and ``AssemblyEnv.step`` raises ``IllegalActionError`` on any action the mask forbids.

CPU facts behind the defaults (field notes, planner-anchors §3.1): one torch thread (two
threads run 10-15x slower whenever anything else uses the second core) and a ``DummyVecEnv`` of
four envs (faster than ``SubprocVecEnv`` at this env cost on two cores).
"""

from __future__ import annotations

import io
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import torch
from numpy.typing import NDArray
from sb3_contrib import MaskablePPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from services.planner.env import AssemblyEnv, observe, size_factor
from services.planner.policy import policy_kwargs
from services.planner.search import (
    SearchSettings,
    constrained_order,
    preference,
    search_plan,
)
from services.planner.state import BuildState, Workspace

Stop = Literal[
    "complete",
    "sampled",
    "guided",
    "search",
    "patience",
    "max_outer",
    "time",
    "steps",
    "dead_start",
    "cancelled",
]


@dataclass(frozen=True)
class TrainSettings:
    """One run's settings; the defaults are Table B.1 (the interface's *Train* button)."""

    n_envs: int = 4
    """Parallel environments in one ``DummyVecEnv`` (Table B.1)."""
    n_steps: int = 128
    """Rollout length per environment (Table B.1); a rollout is n_envs x n_steps steps."""
    batch_size: int = 64
    """PPO minibatch size (Table B.1)."""
    n_epochs: int = 3
    """PPO epochs per rollout (Table B.1)."""
    gamma: float = 0.95
    """Discount (Table B.1); also the reward's shaping discount (``RewardWeights.gamma``)."""
    gae_lambda: float = 0.95
    """GAE lambda (Table B.1)."""
    clip_range: float = 0.2
    """PPO clip range (Table B.1)."""
    vf_coef: float = 1.0
    """Value-loss weight (Table B.1)."""
    learning_rate: float = 2e-4
    """Initial learning rate, annealed linearly to ``learning_rate_end`` (Table B.1)."""
    learning_rate_end: float = 5e-5
    """Final learning rate (Table B.1)."""
    ent_coef: float = 0.35
    """Initial entropy weight, high early exploration (Table B.1)."""
    ent_coef_end: float = 0.08
    """Final entropy weight (Table B.1). Both anneals are linear, over each outer iteration
    (``anneal_each_outer``) or over the run's planned step budget (``planned_steps``)."""
    anneal_each_outer: bool = False
    """Anneal the learning rate and entropy weight over each outer iteration's
    ``steps_per_outer`` steps and start again with the next, as SB3's own schedules do inside
    each ``learn(num_iters)`` call of an outer retrain loop. Off by default, one anneal over
    the whole planned budget (60 iterations): measured with seed 0, per-run annealing built
    covered-shelter in 77,824 and 91,136 steps against 149,504, and tiny-house-v1 (whole) in
    188,928 and 204,288 against 175,616; per outer iteration won on two hard repeat bands of
    tiny-house-v1 alone (52,224 against 62,976 steps, 84,480 against 112,640)."""
    lookahead: bool = True
    """Drop from the policy's mask the placements that doom the state (``env`` module
    docstring; beyond the thesis, off for Table B.1's MDP as it stands). Measured from
    scratch with seed 0 (no warm start, no patch bands): the covered shelter's 768-voxel
    patch complete in 13,312 env steps with it against 40,960 without (76 s against 141 s,
    both runs side by side); training throughput on the 10x10x5 box 412 and 437 env steps/s
    with it, 455 and 441 without."""
    num_iters: int = 20_000
    """Timesteps per outer iteration for a 256-voxel target, scaled by
    ``env.size_factor(n_required)`` (Table B.1)."""
    max_outer_iters: int = 60
    """Outer retrain loops at most (Table B.1; the interface imposes no cap)."""
    outer_patience: int = 2
    """Outer loops without a better best coverage before giving up (Table B.1)."""
    min_improvement: float = 0.01
    """Gain in best coverage an outer loop must make to count as an improvement: without it a
    patch whose rollouts creep up by a block per loop trains for all 60 loops."""
    guided_fallback: bool = True
    """When training ends short of full coverage, let the trained policy order a bounded
    depth-first search on the same table and mask (the policy proposes, backtracking
    completes; stop "guided"), and if that fails too, the search planner's own order (stop
    "search"): the per-patch stop says which of the three produced the sequence."""
    guided_node_budget: int = 20_000
    """Placements the guided search may try (the search planner's own budget)."""
    guided_time_limit_s: float = 60.0
    """Wall-clock limit of the guided search, seconds."""
    eval_every_steps: int = 1024
    """Environment steps between deterministic evaluations once ``dense_eval_steps`` are spent
    (§6.2.1: the median patch costs 1,024 steps and half the patches are solved at the first
    evaluation). SB3 collects whole rollouts, so an interval is rounded up to n_envs x n_steps
    (512 by default)."""
    dense_eval_every_steps: int = 512
    """The interval before that: an evaluation after every rollout. A warm-started policy often
    builds the target after its first rollout and loses it again by the next evaluation (the
    two-pier bridge of §6.3, seeds 0 and 1: complete at 512 steps when evaluated there, at 5,120
    and 3,072 steps when first evaluated at 1,024)."""
    dense_eval_steps: int = 4096
    """Environment steps of a run evaluated at ``dense_eval_every_steps``; an evaluation costs
    one deterministic episode, so later training is evaluated at the sparser interval."""
    keep_sampled: bool = True
    """Keep the first training episode that builds the whole target (the policy's own masked
    sample, every placement legal) and stop there, as well as the deterministic evaluations
    (stop "sampled"; beyond Table B.1, where only evaluations count). Measured with seed 0 on
    the covered shelter's 408-voxel patch in three physics-repair rounds: a training episode
    first built it at 1,972, 2,476 and 4,304 env steps, a deterministic evaluation at 29,696
    and 20,480, and not at all in 76,800 (ended by the guided search)."""
    time_limit_s: float | None = None
    """Wall-clock cap on training, seconds; None for none (the thesis runs uncapped)."""
    max_total_steps: int | None = None
    """Cap on the environment steps of the whole run; None for none. Like the evaluation
    interval it is met in whole rollouts, so a run may pass it by less than one rollout."""

    def steps_per_outer(self, n_required: int) -> int:
        """Timesteps of one outer iteration for a target of ``n_required`` voxels."""
        return math.ceil(self.num_iters * size_factor(n_required))

    def planned_steps(self, n_required: int) -> int:
        """The whole run's step budget, over which the learning rate and entropy anneal."""
        planned = self.steps_per_outer(n_required) * self.max_outer_iters
        return planned if self.max_total_steps is None else min(planned, self.max_total_steps)


@dataclass
class TrainResult:
    """The best build the trained policy produced, and what the training cost.

    placements: rows of ``ws.table`` in build order. legal_counts: legal placements at each
    step of that sequence, the initial state included (len(placements) + 1 entries). env_steps:
    PPO environment steps. train_s: wall-clock seconds of the whole call; steps_per_s: env
    steps per second inside ``learn`` (evaluations excluded). checkpoint: the final policy as
    the bytes of an SB3 zip (None when nothing was trained). history: (env_steps, coverage) of
    every evaluation.
    """

    placements: list[int]
    coverage: float
    complete: bool
    stop: Stop
    legal_counts: list[int]
    env_steps: int
    train_s: float
    outer_iters: int
    checkpoint: bytes | None
    steps_per_s: float = 0.0
    history: list[tuple[int, float]] = field(default_factory=list)


@dataclass
class Rollout:
    """One deterministic masked episode: its rows, legal counts and coverage."""

    placements: list[int]
    legal_counts: list[int]
    coverage: float
    complete: bool


class _Anneal:
    """A linear anneal from ``start`` to ``end`` over ``progress`` in [0, 1], read by SB3 as
    the learning-rate schedule (SB3's own ``progress_remaining`` restarts with every ``learn``
    call, so the progress is set here by ``_TrainCallback``)."""

    def __init__(self, start: float, end: float) -> None:
        self.start, self.end, self.progress = start, end, 0.0

    def value(self) -> float:
        return self.start + (self.end - self.start) * min(max(self.progress, 0.0), 1.0)

    def __call__(self, _progress_remaining: float) -> float:
        return self.value()


class _TrainCallback(BaseCallback):
    """Sets the annealed entropy weight and learning rate before every rollout, stops
    ``learn`` once the wall-clock deadline has passed, and (``keep_sampled``) keeps the first
    training episode that completes the target, stopping ``learn`` there."""

    def __init__(
        self,
        settings: TrainSettings,
        lr: _Anneal,
        planned: int,
        deadline: float | None,
        should_stop: Callable[[], bool] | None = None,
    ) -> None:
        super().__init__(verbose=0)
        self.should_stop = should_stop
        self.cancelled = False
        self.ent = _Anneal(settings.ent_coef, settings.ent_coef_end)
        self.lr = lr
        self.planned = max(planned, 1)
        self.deadline = deadline
        self.timed_out = False
        self.start = 0
        """The step the anneal runs from (each outer iteration's first, or 0)."""
        self.keep_sampled = settings.keep_sampled
        self.episodes: list[list[int]] = [[] for _ in range(settings.n_envs)]
        """The actions of each training env's episode so far."""
        self.sampled: list[int] | None = None
        """The first training episode that completed the target, its actions in order."""

    def _on_rollout_start(self) -> None:
        progress = (self.model.num_timesteps - self.start) / self.planned
        self.ent.progress = self.lr.progress = progress
        model = self.model
        assert isinstance(model, MaskablePPO)
        model.ent_coef = self.ent.value()

    def _on_step(self) -> bool:
        if self.should_stop is not None and self.should_stop():
            self.cancelled = True
            return False
        if self.keep_sampled:
            actions = self.locals["actions"]
            dones = self.locals["dones"]
            infos = self.locals["infos"]
            for k, episode in enumerate(self.episodes):
                episode.append(int(actions[k]))
                if dones[k]:
                    if self.sampled is None and infos[k].get("complete", False):
                        self.sampled = list(episode)
                    episode.clear()
            if self.sampled is not None:
                return False
        if self.deadline is not None and time.perf_counter() > self.deadline:
            self.timed_out = True
            return False
        return True


def replay(env: AssemblyEnv, rows: list[int]) -> Rollout:
    """A recorded episode stepped again from ``env``'s initial state (``step`` raises on any
    placement the mask forbids), with its legal counts."""
    _, info = env.reset()
    counts = [int(info["legal"])]
    for a in rows:
        _, _, terminated, truncated, info = env.step(a)
        counts.append(int(info["legal"]))
        if terminated or truncated:
            break
    return Rollout(list(rows[: len(counts) - 1]), counts, env.state.coverage, env.state.complete)


def evaluate(model: MaskablePPO, env: AssemblyEnv) -> Rollout:
    """One deterministic masked rollout from the initial state of ``env``'s workspace."""
    obs, info = env.reset()
    rows: list[int] = []
    counts = [int(info["legal"])]
    done = False
    while not done:
        mask = env.action_masks()
        action, _ = model.predict(obs, action_masks=mask, deterministic=True)
        a = int(action)
        assert mask[a], f"masked predict chose illegal placement {a}"
        obs, _, terminated, truncated, info = env.step(a)  # raises on an illegal action
        rows.append(a)
        counts.append(int(info["legal"]))
        done = terminated or truncated
    return Rollout(rows, counts, env.state.coverage, env.state.complete)


def guided_search(model: MaskablePPO, ws: Workspace, settings: TrainSettings) -> Rollout:
    """A depth-first search on the workspace's table and mask whose every node tries the
    placements covering the most constrained cell first and the reward's preferred blocks
    first (as the search planner does), with the trained policy's probabilities breaking the
    ties, most likely first."""
    policy = model.policy
    preferred = preference(ws).astype(np.float64)

    def order(state: BuildState, legal: NDArray[np.bool_]) -> list[int]:
        idx = np.flatnonzero(legal)
        obs_tensor, _ = policy.obs_to_tensor(observe(state))
        with torch.no_grad():
            dist = policy.get_distribution(obs_tensor, action_masks=legal[None, :])
            categorical = dist.distribution
            assert isinstance(categorical, torch.distributions.Categorical)
            probs = categorical.probs[0].cpu().numpy()
        score = preferred.copy()
        score[idx] += probs[idx]  # probabilities lie in [0, 1): a tie-break inside one rank
        return constrained_order(state, legal, score)

    result = search_plan(
        ws, SearchSettings(settings.guided_node_budget, settings.guided_time_limit_s), order
    )
    return Rollout(result.placements, result.legal_counts, result.coverage, result.complete)


def make_model(ws: Workspace, settings: TrainSettings, seed: int, lr: _Anneal) -> MaskablePPO:
    """MaskablePPO on a ``DummyVecEnv`` of ``settings.n_envs`` envs of ``ws`` (Table B.1)."""
    vec = DummyVecEnv(
        [lambda: AssemblyEnv(ws, lookahead=settings.lookahead) for _ in range(settings.n_envs)]
    )
    return MaskablePPO(
        "MlpPolicy",
        vec,
        learning_rate=lr,
        n_steps=settings.n_steps,
        batch_size=settings.batch_size,
        n_epochs=settings.n_epochs,
        gamma=settings.gamma,
        gae_lambda=settings.gae_lambda,
        clip_range=settings.clip_range,
        ent_coef=settings.ent_coef,
        vf_coef=settings.vf_coef,
        policy_kwargs=policy_kwargs(),
        seed=seed,
        device="cpu",
        verbose=0,
    )


def load_warm_start(model: MaskablePPO, checkpoint: bytes) -> None:
    """Copy a checkpoint's feature extractor and actor/critic MLP into ``model`` (§3.4.2).

    The action and value heads stay fresh: the action space is the target's placement table,
    so it differs per target. The copy is in place, so the optimizer keeps its parameters.
    """
    source = MaskablePPO.load(
        io.BytesIO(checkpoint),
        device="cpu",
        custom_objects={"learning_rate": 0.0, "lr_schedule": lambda _: 0.0},
    )
    model.policy.features_extractor.load_state_dict(source.policy.features_extractor.state_dict())
    model.policy.mlp_extractor.load_state_dict(source.policy.mlp_extractor.state_dict())


def load_resume(model: MaskablePPO, checkpoint: bytes, rows: NDArray[np.int64]) -> None:
    """Continue this patch's own earlier policy in ``model``: everything is copied, and the
    action head keeps its outputs for the placements still in the table.

    rows: for each row of the model's placement table, its row in the checkpoint's table (the
    table a repair round trains on is the earlier one less the placements the checker ruled
    out, ``PlacementTable.without``, so every row is found)."""
    source = MaskablePPO.load(
        io.BytesIO(checkpoint),
        device="cpu",
        custom_objects={"learning_rate": 0.0, "lr_schedule": lambda _: 0.0},
    )
    dst, src = model.policy, source.policy
    dst.features_extractor.load_state_dict(src.features_extractor.state_dict())
    dst.mlp_extractor.load_state_dict(src.mlp_extractor.state_dict())
    dst.value_net.load_state_dict(src.value_net.state_dict())
    index = torch.as_tensor(np.asarray(rows, dtype=np.int64))
    head, donor = dst.action_net, src.action_net
    assert isinstance(head, torch.nn.Linear) and isinstance(donor, torch.nn.Linear)
    with torch.no_grad():
        head.weight.copy_(donor.weight[index])
        head.bias.copy_(donor.bias[index])


def save_checkpoint(model: MaskablePPO) -> bytes:
    """The model as the bytes of an SB3 zip."""
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()


def train_patch(
    ws: Workspace,
    settings: TrainSettings,
    seed: int,
    warm_start: bytes | None = None,
    resume: tuple[bytes, NDArray[np.int64]] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> TrainResult:
    """Train a masked policy on ``ws`` and return its best deterministic build (module doc).

    warm_start: another structure's policy, whose extractor and MLP seed this one (§3.4.2).
    resume: (checkpoint, rows) of this patch's own earlier policy, continued whole (a repair
    round, ``load_resume``); it takes the place of ``warm_start``. should_stop: polled at every
    environment step; True ends the run at once with stop "cancelled" (no fallback search),
    the best build so far and the steps spent."""
    t0 = time.perf_counter()
    torch.set_num_threads(1)
    initial = BuildState(ws)
    if ws.n_required == 0 or not initial.legal().any():
        stop: Stop = "complete" if ws.n_required == 0 else "dead_start"
        return TrainResult(
            placements=[],
            coverage=initial.coverage,
            complete=ws.n_required == 0,
            stop=stop,
            legal_counts=[int(initial.legal().sum())],
            env_steps=0,
            train_s=time.perf_counter() - t0,
            outer_iters=0,
            checkpoint=None,
        )
    lr = _Anneal(settings.learning_rate, settings.learning_rate_end)
    model = make_model(ws, settings, seed, lr)
    if resume is not None:
        load_resume(model, *resume)
    elif warm_start is not None:
        load_warm_start(model, warm_start)
    deadline = None if settings.time_limit_s is None else t0 + settings.time_limit_s
    per_outer = settings.steps_per_outer(ws.n_required)
    span = per_outer if settings.anneal_each_outer else settings.planned_steps(ws.n_required)
    callback = _TrainCallback(settings, lr, span, deadline, should_stop)
    eval_env = AssemblyEnv(ws, lookahead=settings.lookahead)

    def chunk() -> int:
        every = settings.eval_every_steps
        if model.num_timesteps < settings.dense_eval_steps:
            every = min(every, settings.dense_eval_every_steps)
        return max(every, 1)

    best = Rollout([], [int(initial.legal().sum())], initial.coverage, False)
    history: list[tuple[int, float]] = []
    learn_s = 0.0
    stale = outer = 0
    stop = "max_outer"
    while outer < settings.max_outer_iters:
        outer += 1
        before = best.coverage
        outer_start = model.num_timesteps
        if settings.anneal_each_outer:
            callback.start = outer_start
        halted: Stop | None = None
        while model.num_timesteps - outer_start < per_outer:
            steps = min(chunk(), per_outer - (model.num_timesteps - outer_start))
            if settings.max_total_steps is not None:
                steps = min(steps, settings.max_total_steps - model.num_timesteps)
            if steps <= 0:
                halted = "steps"
                break
            t_learn = time.perf_counter()
            model.learn(steps, callback=callback, reset_num_timesteps=False)
            learn_s += time.perf_counter() - t_learn
            if callback.cancelled:
                halted = "cancelled"
                break
            if callback.sampled is not None:
                sampled = replay(eval_env, callback.sampled)
                assert sampled.complete, "a training episode that completed replays incomplete"
                history.append((int(model.num_timesteps), sampled.coverage))
                best, halted = sampled, "sampled"
                break
            rollout = evaluate(model, eval_env)
            history.append((int(model.num_timesteps), rollout.coverage))
            if rollout.coverage > best.coverage:
                best = rollout
            if rollout.complete:
                halted = "complete"
            elif callback.timed_out:
                halted = "time"
            elif (
                settings.max_total_steps is not None
                and model.num_timesteps >= settings.max_total_steps
            ):
                halted = "steps"
            if halted is not None:
                break
        if halted is not None:
            stop = halted
            break
        stale = 0 if best.coverage >= before + settings.min_improvement else stale + 1
        if stale >= settings.outer_patience:
            stop = "patience"
            break
    env_steps = int(model.num_timesteps)
    if not best.complete and settings.guided_fallback and stop != "cancelled":
        guided = guided_search(model, ws, settings)
        if guided.coverage > best.coverage:
            best = guided
        if guided.complete:
            stop = "guided"
        else:  # the search planner's own order, reported as such
            plain = search_plan(
                ws, SearchSettings(settings.guided_node_budget, settings.guided_time_limit_s)
            )
            if plain.coverage > best.coverage:
                best = Rollout(plain.placements, plain.legal_counts, plain.coverage, plain.complete)
            if plain.complete:
                stop = "search"
    return TrainResult(
        placements=best.placements,
        coverage=best.coverage,
        complete=best.complete,
        stop=stop,
        legal_counts=best.legal_counts,
        env_steps=env_steps,
        train_s=time.perf_counter() - t0,
        outer_iters=outer,
        checkpoint=save_checkpoint(model),
        steps_per_s=env_steps / learn_s if learn_s > 0 else 0.0,
        history=history,
    )


def describe(settings: TrainSettings) -> dict[str, Any]:
    """The settings as a plain dict (the hyperparameter table logged with every run)."""
    return asdict(settings)


__all__ = [
    "Rollout",
    "Stop",
    "TrainResult",
    "TrainSettings",
    "describe",
    "evaluate",
    "load_resume",
    "load_warm_start",
    "make_model",
    "save_checkpoint",
    "train_patch",
]
