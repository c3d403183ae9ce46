"""The B.2 feature extractor and its policy kwargs, and the env under SB3's own checker."""

from __future__ import annotations

import warnings

import numpy as np
import torch
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from stable_baselines3.common.env_checker import check_env

from services.planner.env import N_CHANNELS, AssemblyEnv
from services.planner.policy import FEATURES_DIM, LayerAttentionExtractor, policy_kwargs
from services.planner.state import Workspace, workspace

W = 16


def small_box() -> Workspace:
    """A 4x4x2 box in the corner of a 16^3 workspace."""
    req = np.zeros((W, W, W), dtype=bool)
    req[0:4, 0:4, 0:2] = True
    return workspace(req)


def test_extractor_output_shape_and_gradients_reach_every_parameter() -> None:
    env = AssemblyEnv(small_box())
    extractor = LayerAttentionExtractor(env.observation_space)
    obs = torch.rand(3, W, W, W, N_CHANNELS)
    features = extractor(obs)
    assert features.shape == (3, FEATURES_DIM)
    features.pow(2).sum().backward()
    for name, p in extractor.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_attention_branch_sees_layer_order() -> None:
    """The per-layer branch reads z-layers as tokens: moving occupancy between layers changes
    the features even where the convolutional branch is blind to it (global mean)."""
    env = AssemblyEnv(small_box())
    torch.manual_seed(0)
    extractor = LayerAttentionExtractor(env.observation_space).eval()
    low = torch.zeros(1, W, W, W, N_CHANNELS)
    high = torch.zeros(1, W, W, W, N_CHANNELS)
    low[0, :, :, 0, 0] = 1.0
    high[0, :, :, 8, 0] = 1.0
    with torch.no_grad():
        layers_low = low.mean(dim=(1, 2))
        layers_high = high.mean(dim=(1, 2))
    assert layers_low.shape == (1, W, N_CHANNELS)
    assert not torch.equal(layers_low, layers_high)
    with torch.no_grad():
        assert not torch.allclose(extractor(low), extractor(high))


def test_policy_kwargs_build_the_table_b1_heads() -> None:
    env = AssemblyEnv(small_box())
    policy = MaskableActorCriticPolicy(
        env.observation_space, env.action_space, lambda _: 2e-4, **policy_kwargs()
    )
    assert isinstance(policy.features_extractor, LayerAttentionExtractor)
    widths = [m.out_features for m in policy.mlp_extractor.policy_net if hasattr(m, "out_features")]
    assert widths == [128, 64]
    widths = [m.out_features for m in policy.mlp_extractor.value_net if hasattr(m, "out_features")]
    assert widths == [128, 64]
    assert any(isinstance(m, torch.nn.Tanh) for m in policy.mlp_extractor.policy_net)
    assert policy.action_net.out_features == len(env.ws.table)


def test_assembly_env_passes_sb3_check_env() -> None:
    """Every check passes and every warning fails, except the one on the (W, W, W, 7) shape:
    SB3 recommends flattening it or "a custom policy", which ``LayerAttentionExtractor`` is."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*unconventional shape", category=UserWarning)
        check_env(AssemblyEnv(small_box()), warn=True)
