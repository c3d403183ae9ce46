"""The sequence-planning MDP of §3.3.3 as a Gymnasium environment (Appendix B).

State: the build state of one W^3 workspace (``BuildState``). Action: a row of the workspace's
placement table (``Discrete(n_placements)``), legal only where ``action_masks()`` is True (the
six predicates of B.4). Observation: seven channels over the workspace (B.2), float32
``(W, W, W, 7)`` indexed ``[x, y, z, channel]`` (channels last: the extractor's permute to
``[channel, x, y, z]`` is then already the channels-last 3-D layout its convolutions run
fastest in, with no copy):

0. current occupancy;
1. target occupancy (the required cells);
2. each column's filled height, normalised by W, broadcast over z;
3. each layer's completion fraction (filled required / required), broadcast over the layer;
4. the previous layer's projection: the occupancy of layer z - 1 shown at layer z (what a cell
   would stand on; the floor at z = 0);
5. the remaining region: unfilled required cells, weighted by their layer's remaining fraction;
6. the active-layer hint: 1 over the lowest layer that still has unfilled required cells.

Reward (Table B.2): the fill fraction of each step on the required cells (x1.0); minus 1.5 x
the cells placed outside them (scaffold) as a fraction of the target; +2.0 the first time a
layer is complete; +0.018 / +0.05 / +0.09 for a single / chained / triple stagger, scaled by
min(1, 256 / n_required) so they stay proportionate on large targets; potential shaping
0.05 log(1 + #legal) in the sense of Ng et al. (gamma Phi(s') - Phi(s)); on full coverage +5.0
and +0.5 x the unused fraction of the horizon; on truncation at the horizon -10 x the coverage
shortfall; on a dead end (no legal action left) -6.0 x (0.25 + 0.75 f) at fill fraction f.

Lookahead (beyond the thesis, ``lookahead``): the policy's mask also drops the legal
placements that would leave some required cell of the layers they touch with no cover that
could ever be placed (``search.lookahead``, the search planner's own pruning): B.4's residual
guard, which refuses one-wide slits, carried to every cell one placement ahead. It is sound
(a doomed state has no completion), so it loses no build. ``step`` still accepts any legal
placement, and ``info["legal"]`` counts them all (the funnel of Fig. 6.3 is B.4's).

Horizon (Table B.1): 60 steps for a target of at most 256 voxels, else 180, scaled by
sqrt(n_voxels / 256) off the 256-voxel reference and floored at the base value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import gymnasium as gym
import numba
import numpy as np
from numpy.typing import NDArray

from services.planner.placements import STAGGER_ROLE
from services.planner.search import covers, lookahead
from services.planner.state import BuildState, Workspace

N_CHANNELS: Final[int] = 7
REFERENCE_VOXELS: Final[int] = 256
DEFAULT_MAX_STEPS: Final[int] = 180
MAX_STEPS_SMALL_TARGET: Final[int] = 60


@dataclass(frozen=True)
class RewardWeights:
    """Table B.2's weights."""

    fill: float = 1.0
    outside: float = 1.5
    layer_complete: float = 2.0
    stagger_single: float = 0.018
    stagger_chained: float = 0.05
    stagger_triple: float = 0.09
    shaping: float = 0.05
    success: float = 5.0
    time_bonus: float = 0.5
    truncation: float = 10.0
    dead_end: float = 6.0
    gamma: float = 0.95
    """The shaping potential's discount, PPO's gamma (Table B.1)."""


def size_factor(n_voxels: int) -> float:
    """sqrt(n / 256), floored at 1: Table B.1's scaling of horizon and budget."""
    return max(1.0, math.sqrt(max(n_voxels, 1) / REFERENCE_VOXELS))


def horizon(n_voxels: int) -> int:
    """Episode horizon for a target of ``n_voxels`` required cells (Table B.1)."""
    base = MAX_STEPS_SMALL_TARGET if n_voxels <= REFERENCE_VOXELS else DEFAULT_MAX_STEPS
    return math.ceil(base * size_factor(n_voxels))


class IllegalActionError(ValueError):
    """``step`` was given a placement the mask forbids."""


class MaskedDiscrete(gym.spaces.Discrete):
    """A ``Discrete`` whose ``sample()`` draws among the currently legal actions.

    The environment refreshes ``legal`` after every reset and step, so generic tools that
    sample the action space (Gymnasium's and SB3's ``check_env``) exercise legal placements;
    ``step`` still rejects any other action."""

    def __init__(self, n: int) -> None:
        super().__init__(n)
        self.legal: NDArray[np.bool_] | None = None

    def sample(self, mask: Any = None, probability: Any = None) -> np.int64:
        if mask is None and probability is None and self.legal is not None and self.legal.any():
            mask = self.legal.astype(np.int8)
        return super().sample(mask=mask, probability=probability)


class AssemblyEnv(gym.Env[NDArray[np.float32], np.int64]):
    """One workspace's build as an episodic MDP with an action mask."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012

    def __init__(
        self, ws: Workspace, weights: RewardWeights | None = None, max_steps: int | None = None,
        lookahead: bool = False,
    ) -> None:  # fmt: skip
        super().__init__()
        self.ws = ws
        self._covers = covers(ws) if lookahead else None
        self.weights = weights or RewardWeights()
        W = ws.size
        self.n_required = max(ws.n_required, 1)
        self.max_steps = max_steps or horizon(ws.n_required)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (W, W, W, N_CHANNELS), np.float32)
        self.action_space: MaskedDiscrete = MaskedDiscrete(max(len(ws.table), 1))
        self._stagger_scale = min(1.0, REFERENCE_VOXELS / self.n_required)
        self._role = [STAGGER_ROLE[ws.table.block_name(i)] for i in range(len(ws.table))]
        self._required_layer = ws.required.sum(axis=(0, 1)).astype(np.float64)
        self._req_flat = ws.required.reshape(-1)
        self.state = BuildState(ws)
        self._legal = self.state.legal()
        self._steps = 0
        self._layers_done = np.zeros(W, dtype=bool)

    # ---- Gymnasium API -------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        self.state = BuildState(self.ws)
        self._legal = self.state.legal()
        self.action_space.legal = self._legal
        self._steps = 0
        self._layers_done = (self.state.layer_left == 0) & (self._required_layer > 0)
        return self._observe(), self._info()

    def action_masks(self) -> NDArray[np.bool_]:
        """(n_placements,) bool: the legal placements of the current state (B.4), with
        ``lookahead`` those that leave the state completable (module docstring)."""
        if len(self.ws.table) == 0:
            return np.ones(1, dtype=bool)  # a table without rows still needs one action
        if self._covers is not None:
            return lookahead(self.state, self._covers, self._legal)
        return self._legal.copy()

    def step(
        self, action: np.int64 | int
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        a = int(action)
        if not (0 <= a < len(self._legal)) or not self._legal[a]:
            raise IllegalActionError(
                f"placement {a} is not legal in this state ({int(self._legal.sum())} are)"
            )
        w = self.weights
        phi_before = w.shaping * math.log1p(int(self._legal.sum()))
        cells = self.state.cells_of(a)
        gained = self.state.place(a)
        outside = len(cells) - gained
        self._steps += 1
        self._legal = self.state.legal()
        self.action_space.legal = self._legal
        n_legal = int(self._legal.sum())
        reward = w.fill * gained / self.n_required - w.outside * outside / self.n_required
        done_now = (self.state.layer_left == 0) & (self._required_layer > 0) & ~self._layers_done
        reward += w.layer_complete * int(done_now.sum())
        self._layers_done |= done_now
        role = self._role[a]
        if role != "flat":
            bonus = {
                "single": w.stagger_single,
                "chained": w.stagger_chained,
                "triple": w.stagger_triple,
            }[role]
            reward += bonus * self._stagger_scale
        f = self.state.coverage
        terminated = truncated = False
        if self.state.complete:
            terminated = True
            reward += w.success + w.time_bonus * (1.0 - self._steps / self.max_steps)
            phi_after = 0.0
        elif n_legal == 0:
            terminated = True
            reward -= w.dead_end * (0.25 + 0.75 * f)
            phi_after = 0.0
        else:
            phi_after = w.shaping * math.log1p(n_legal)
            if self._steps >= self.max_steps:
                truncated = True
                reward -= w.truncation * (1.0 - f)
        reward += w.gamma * phi_after - phi_before
        info = self._info()
        info["dead_end"] = terminated and not self.state.complete
        return self._observe(), float(reward), terminated, truncated, info

    # ---- helpers ---------------------------------------------------------------------------

    def _info(self) -> dict[str, Any]:
        return {
            "coverage": self.state.coverage,
            "complete": self.state.complete,
            "legal": int(self._legal.sum()),
            "steps": self._steps,
        }

    def _observe(self) -> NDArray[np.float32]:
        return observe(self.state)


def observe(state: BuildState) -> NDArray[np.float32]:
    """The seven channels of B.2 for a build state (module docstring), float32 (W, W, W, 7)."""
    ws = state.ws
    W = ws.size
    obs = np.empty((W, W, W, N_CHANNELS), dtype=np.float32)
    _observe_kernel(
        W, state.occ, ws.required.reshape(-1), ws.floor.reshape(-1), state.top,
        state.layer_left, ws.required_per_layer, obs,
    )  # fmt: skip
    return obs


@numba.njit(cache=True)
def _observe_kernel(
    W: int, occ: NDArray[np.bool_], req: NDArray[np.bool_], floor: NDArray[np.bool_],
    top: NDArray[np.int64], layer_left: NDArray[np.int64], required_layer: NDArray[np.int64],
    obs: NDArray[np.float32],
) -> None:  # fmt: skip
    """One pass over the workspace writing every channel ([x, y, z, channel])."""
    completion = np.empty(W, dtype=np.float64)
    remaining = np.empty(W, dtype=np.float64)
    active = -1
    for z in range(W):
        total = max(required_layer[z], 1)
        completion[z] = 1.0 - layer_left[z] / total if required_layer[z] > 0 else 1.0
        remaining[z] = layer_left[z] / total
        if active < 0 and layer_left[z] > 0:
            active = z
    for x in range(W):
        for y in range(W):
            col = x * W + y
            height = (top[col] + 1) / W
            for z in range(W):
                c = col * W + z
                o = obs[x, y, z]
                o[0] = occ[c]
                o[1] = req[c]
                o[2] = height
                o[3] = completion[z]
                o[4] = floor[col] if z == 0 else occ[c - 1]
                o[5] = remaining[z] if req[c] and not occ[c] else 0.0
                o[6] = 1.0 if z == active else 0.0
