"""The planner's policy network: the feature extractor of Appendix B.2 and its MaskablePPO kwargs.

The extractor reads the seven-channel observation of ``services.planner.env`` (float32
``(batch, 7, W, W, W)`` indexed ``[channel, x, y, z]``) along two branches::

    obs ─┬─ Conv3d(7,16,k3,s2,p1) ─ GELU ─ Conv3d(16,32,k3,s2,p1) ─ GELU
         │    ─ AdaptiveAvgPool3d(1) ─ Flatten ─────────────────────► (batch, 32) ─┐
         └─ per-layer channel means (batch, W, 7) ─ Linear(7,64)                   ├ concat
              ─ MultiheadAttention(64, 4 heads, self) ─ LayerNorm(64)              │
              ─ Linear(64,64) ─ mean over layers ───────────────────► (batch, 64) ─┘
    concat (batch, 96) ─ Linear(96,96) ─ GELU ─► features (batch, 96)

The convolutions take the 16^3 grid to 8^3 and 4^3 before global pooling (B.2, "the two
convolutions take the 16^3 grid to 8^3 and then 4^3"); the parallel branch is the z-attention
of §3.3.3's observability improvements ("an active construction layer hint with z-attention"):
one token per z-layer, the layer's seven channel means, so the policy can relate a course to
the ones below and above it. The actor and critic heads on top are (128, 64) Tanh MLPs
(Table B.1, ``mlp_arch``).
"""

from __future__ import annotations

from typing import Any, Final

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

FEATURES_DIM: Final[int] = 96
"""Feature-extractor output width (Table B.1, ``features_dim``)."""

CONV_CHANNELS: Final[tuple[int, int]] = (16, 32)
"""Output channels of the two Conv3d layers (B.2)."""

LAYER_EMBED_DIM: Final[int] = 64
"""Width of the per-layer tokens of the attention branch (B.2, Linear(7, 64))."""

ATTENTION_HEADS: Final[int] = 4
"""Heads of the per-layer self-attention (B.2, MultiheadAttention(64, 4 heads))."""

MLP_ARCH: Final[tuple[int, ...]] = (128, 64)
"""Hidden widths of the actor and of the critic head (Table B.1, ``mlp_arch``, Tanh)."""


class LayerAttentionExtractor(BaseFeaturesExtractor):
    """Appendix B.2's 3D-CNN with a per-layer attention branch, ``features_dim`` = 96.

    Input (batch, W, W, W, C) float32 ``[x, y, z, channel]`` (the environment's channels-last
    observation); output (batch, 96) float32.
    """

    def __init__(self, observation_space: gym.spaces.Box, features_dim: int = FEATURES_DIM):
        super().__init__(observation_space, features_dim)
        n_channels = int(observation_space.shape[-1])
        c1, c2 = CONV_CHANNELS
        # B.2 lines 1-3: the convolutional branch, 16^3 -> 8^3 -> 4^3 -> global mean.
        self.cnn = nn.Sequential(
            nn.Conv3d(n_channels, c1, kernel_size=3, stride=2, padding=1),
            nn.GELU(),
            nn.Conv3d(c1, c2, kernel_size=3, stride=2, padding=1),
            nn.GELU(),
            nn.AdaptiveAvgPool3d(1),
            nn.Flatten(),
        )
        # channels-last 3-D tensors run the two convolutions about a third faster on a CPU
        # (oneDNN), forward and backward, at batch 64 on 7 x 16^3 inputs (30.6 -> 19.6 ms)
        self.cnn.to(memory_format=torch.channels_last_3d)  # type: ignore[call-overload]
        # B.2 line 4: the per-layer branch, one token per z-layer (its channel means).
        self.layer_embed = nn.Linear(n_channels, LAYER_EMBED_DIM)
        self.layer_attention = nn.MultiheadAttention(
            LAYER_EMBED_DIM, ATTENTION_HEADS, batch_first=True
        )
        self.layer_norm = nn.LayerNorm(LAYER_EMBED_DIM)
        self.layer_out = nn.Linear(LAYER_EMBED_DIM, LAYER_EMBED_DIM)
        # B.2 last line: concat(32, 64) -> Linear(96, 96) -> GELU.
        self.head = nn.Sequential(nn.Linear(c2 + LAYER_EMBED_DIM, features_dim), nn.GELU())

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        # (batch, x, y, z, C) -> (batch, C, x, y, z): a view, already channels-last in memory
        grid = observations.permute(0, 4, 1, 2, 3)
        conv = self.cnn(grid.contiguous(memory_format=torch.channels_last_3d))  # (batch, 32)
        layers = grid.mean(dim=(2, 3)).transpose(1, 2)  # (batch, W layers, C)
        tokens = self.layer_embed(layers)  # (batch, W, 64)
        attended, _ = self.layer_attention(tokens, tokens, tokens, need_weights=False)
        per_layer = self.layer_out(self.layer_norm(attended)).mean(dim=1)  # (batch, 64)
        features: torch.Tensor = self.head(torch.cat([conv, per_layer], dim=1))
        return features


def policy_kwargs() -> dict[str, Any]:
    """``policy_kwargs`` for MaskablePPO's ``"MlpPolicy"`` (``MaskableActorCriticPolicy``):
    the B.2 extractor under separate (128, 64) Tanh actor and critic heads (Table B.1)."""
    return {
        "features_extractor_class": LayerAttentionExtractor,
        "features_extractor_kwargs": {"features_dim": FEATURES_DIM},
        "net_arch": {"pi": list(MLP_ARCH), "vf": list(MLP_ARCH)},
        "activation_fn": nn.Tanh,
    }
