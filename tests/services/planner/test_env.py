"""The planning MDP (Appendix B): observation channels, rewards of Table B.2, loud rejection."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env

from services.planner.env import AssemblyEnv, IllegalActionError, RewardWeights, horizon
from services.planner.placements import WORKSPACE_CELLS as W
from services.planner.search import search_plan
from services.planner.state import workspace


def _box_ws():
    req = np.zeros((W, W, W), dtype=bool)
    req[0:4, 0:4, 0:2] = True
    return workspace(req)


def test_passes_sb3_check_env() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # 4-D observations are "unconventional"
        check_env(AssemblyEnv(_box_ws()), warn=True)


def test_illegal_action_is_rejected_loudly() -> None:
    env = AssemblyEnv(_box_ws())
    env.reset(seed=0)
    illegal = int(np.flatnonzero(~env.action_masks())[0])
    with pytest.raises(IllegalActionError):
        env.step(illegal)


def test_observation_channels() -> None:
    env = AssemblyEnv(_box_ws())
    obs, _ = env.reset(seed=0)
    assert obs.shape == (W, W, W, 7) and obs.dtype == np.float32
    assert obs[..., 1].sum() == 32  # target
    assert obs[..., 0].sum() == 0  # nothing filled
    assert obs[:, :, 0, 6].all() and obs[:, :, 1:, 6].sum() == 0  # active layer 0
    assert obs[:, :, 0, 4].all()  # the floor under layer 0


def _channels_reference(state) -> np.ndarray:
    """B.2's seven channels written out with numpy, channel by channel."""
    ws = state.ws
    occ = state.occupancy()
    req = ws.required
    per_layer = req.sum(axis=(0, 1)).astype(np.float64)
    left = state.layer_left.astype(np.float64)
    total = np.maximum(per_layer, 1.0)
    ch = np.zeros((7, W, W, W), dtype=np.float32)
    ch[0] = occ
    ch[1] = req
    ch[2] = ((state.top.reshape(W, W) + 1) / W)[:, :, None]
    ch[3] = np.where(per_layer > 0, 1.0 - left / total, 1.0)[None, None, :]
    ch[4, :, :, 0] = ws.floor
    ch[4, :, :, 1:] = occ[:, :, :-1]
    ch[5] = (req & ~occ) * (left / total)[None, None, :]
    open_layers = np.flatnonzero(state.layer_left)
    if len(open_layers):
        ch[6, :, :, int(open_layers[0])] = 1.0
    return np.moveaxis(ch, 0, -1)


def test_observation_kernel_equals_the_numpy_reference_along_a_build() -> None:
    req = np.zeros((W, W, W), dtype=bool)
    req[1:7, 2:8, 0:3] = True
    floor = np.ones((W, W), dtype=bool)
    floor[0:3, :] = False
    ws = workspace(req, floor=floor)
    env = AssemblyEnv(ws)
    rng = np.random.default_rng(1)
    checked = 0
    for episode in range(5):  # random legal play, compared at every state it reaches
        obs, _ = env.reset(seed=episode)
        done = False
        while not done:
            np.testing.assert_array_equal(obs, _channels_reference(env.state))
            checked += 1
            legal = np.flatnonzero(env.action_masks())
            obs, _r, terminated, truncated, _i = env.step(int(rng.choice(legal)))
            done = terminated or truncated
        np.testing.assert_array_equal(obs, _channels_reference(env.state))
    assert checked >= 20


def test_rewards_of_a_complete_build_sum_as_table_b2_says() -> None:
    ws = _box_ws()
    rows = search_plan(ws).placements
    env = AssemblyEnv(ws)
    env.reset(seed=0)
    w = RewardWeights()
    total = 0.0
    shaping = 0.0
    for k, r in enumerate(rows):
        before = env.action_masks().sum()
        _obs, reward, terminated, truncated, info = env.step(r)
        after = 0 if terminated else info["legal"]
        shaping += w.gamma * w.shaping * math.log1p(after) - w.shaping * math.log1p(before)
        total += reward
        assert not truncated
        assert terminated == (k == len(rows) - 1)
    stagger = sum(
        {"single": w.stagger_single, "chained": w.stagger_chained, "triple": w.stagger_triple}.get(
            {"2x4x2-o2-y": "single", "3x2x2-o2-x": "single"}.get(ws.table.block_name(r), ""), 0.0
        )
        for r in rows
    )
    expected = (
        w.fill * 1.0
        + 2 * w.layer_complete
        + stagger
        + w.success
        + w.time_bonus * (1 - len(rows) / env.max_steps)
        + shaping
    )
    assert total == pytest.approx(expected, abs=1e-9)
    assert info["coverage"] == 1.0


def test_dead_end_penalty_grows_with_coverage() -> None:
    req = np.zeros((W, W, W), dtype=bool)
    req[0:2, 0:4, 0:6] = True
    req[0:6, 0:4, 6:8] = True  # the cantilever: a flat 2x4 along x on the deck dead-ends
    ws = workspace(req)
    env = AssemblyEnv(ws)
    env.reset(seed=0)
    from proto.catalog import placement_cells

    for z in range(6):
        env.step(ws.table.index_of(placement_cells("2x4", 0, (0, 0, z))))
    row = ws.table.index_of(placement_cells("2x4", 1, (0, 0, 6)))
    assert env.action_masks()[row]
    _obs, _r, _te, _tr, info = env.step(row)
    row2 = ws.table.index_of(placement_cells("2x4", 1, (0, 2, 6)))
    assert env.action_masks()[row2]
    before = env.action_masks().sum()
    _obs, reward, terminated, _tr, info = env.step(row2)
    assert terminated and info["dead_end"]
    w = RewardWeights()
    f = info["coverage"]
    assert f == pytest.approx(64 / 96)
    expected = w.fill * 8 / 96 - w.dead_end * (0.25 + 0.75 * f) - w.shaping * math.log1p(before)
    assert reward == pytest.approx(expected)


def test_horizon_scaling() -> None:
    assert horizon(96) == 60
    assert horizon(256) == 60
    assert horizon(1024) == 360  # 180 x sqrt(1024 / 256)


def test_lookahead_drops_exactly_the_placements_that_doom_the_state() -> None:
    """The compiled lookahead equals placing each legal placement, asking ``doomed`` over the
    layers it starts in and the next, and taking it back; the physics mask rules ``step``."""
    from services.planner.search import covers, doomed

    rng = np.random.default_rng(5)
    req = np.zeros((W, W, W), dtype=bool)
    req[0:6, 0:4, 0:3] = True
    req[6:8, 0:2, 2] = True  # an eave over nothing: placements that fill its anchors wrongly
    ws = workspace(req)
    cov = covers(ws)
    env = AssemblyEnv(ws, lookahead=True)
    dropped = 0
    for episode in range(6):
        env.reset(seed=episode)
        done = False
        while not done:
            legal, mask = env._legal.copy(), env.action_masks()
            want = np.zeros_like(legal)
            for i in np.flatnonzero(legal):
                env.state.place(int(i))
                z = int(ws.tables.z_lo[i])
                want[i] = not doomed(env.state, cov, z, z + 1)
                env.state.undo()
            assert np.array_equal(mask, want if want.any() else legal)
            dropped += int(legal.sum() - mask.sum())
            choice = rng.choice(np.flatnonzero(legal))  # any legal placement is accepted
            _, _, terminated, truncated, info = env.step(int(choice))
            assert info["legal"] == int(env._legal.sum())
            done = terminated or truncated
    assert dropped > 0
    plain = AssemblyEnv(ws)
    plain.reset(seed=0)
    assert np.array_equal(plain.action_masks(), plain._legal)  # off: the physics mask as is
