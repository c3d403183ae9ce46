"""The buildability checker of §3.3.1: replay a build and answer YES or the first failing step.

A structure is buildable under a robot setup if some placement sequence has (i) every prefix
statically stable and (ii) every placement reachable from a valid stance, which on this system
means the block can be brought down onto its seat from above. Given a sequence, the checker
replays it and tests, at each step:

* geometry: the block overlaps nothing placed (``overlap``); nothing placed lies above any of
  its cells in its columns, so it can come straight down (``blocked_from_above``); at least one
  of its cells rests on the ground (z = 0) or on a placed cell below that is not its own
  (``unseated``);
* physics: every prefix stands with the robots where they stand to place (``unstable``, with
  the failing block ids). The stability verdicts come from an injected oracle that certifies
  every prefix at once: in the planner service the stability service's ``certify`` over the
  bus, in tests the stability package's pure ``certify`` (services never import each other).

The robot setup says where the robot's weight goes. By default one robot stands on the
structure's top surface next to the block it places: its two 2x1 feet side by side on the 2x2
window of top cells of the prefix nearest the block (within ``reach_cells``, never under the
block itself); on the ground, with no load on the structure, when the block is on the first
layer or no window is near.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import distance_transform_edt

from proto.lattice import ROBOT_MASS_KG

REACH_CELLS: Final[int] = 6
"""Largest horizontal distance, in cells, from the centre of the robot's 2x2 stance to the
nearest cell of the block it places. A placing arm reaches about two foot lengths beyond its
stance (§4.5's placement families place beside or one block ahead of the feet); 6 cells
(450 mm) is generous, so the checker errs toward loading the structure."""

Cause = Literal["overlap", "blocked_from_above", "unseated", "unstable"]


@dataclass(frozen=True)
class Stance:
    """A robot standing on the structure: the top cells under each 2x1 foot, (2, 3) int64 each
    (the stability service's ``Robot``), and its mass in kilograms."""

    feet_cells: tuple[NDArray[np.int64], NDArray[np.int64]]
    mass_kg: float = ROBOT_MASS_KG


@dataclass(frozen=True)
class CertifyOutcome:
    """What the oracle says of every prefix: all stand, or the first failing step (0-based)
    with its failing block ids; solve_s the oracle's own time."""

    all_stand: bool
    first_failing_step: int | None
    failing_block_ids: tuple[str, ...]
    solve_s: float
    failing_steps: tuple[int, ...] = ()
    """Every step whose prefix fails (each prefix is judged with its own stance), when the
    oracle reports them all; empty means only the first is known."""


CertifyOracle = Callable[
    [Sequence[tuple[str, NDArray[np.int64]]], Sequence[Sequence[Stance]]], CertifyOutcome
]
"""Certify every prefix: (block id, (k, 3) cells) in build order, and the robots standing after
each placement (one list per block, possibly empty)."""

StateOracle = Callable[
    [Sequence[tuple[str, NDArray[np.int64]]], Sequence[Stance]], tuple[bool, tuple[str, ...]]
]
"""Judge one state: its blocks and the robots on it; (stands, failing block ids)."""

STANCE_CANDIDATES: Final[int] = 8
"""Stances tried per step, best ranked first, before a prefix is declared unstable."""


@dataclass(frozen=True)
class RobotSetup:
    """Where robots stand while the build goes up.

    mode: "grounded_top" (the default: one robot on the top surface within reach of the block
    it places, on the window whose cells are most directly carried by full columns down to the
    ground, else the one closest to such a column, nearest the block among equals: where a
    robot that plans its stance would stand),
    "nearest_top" (on the window nearest the block, however it is carried: the worst case a
    careless stance choice makes) or "none" (a bare build: no robot load at all).
    """

    mode: Literal["grounded_top", "nearest_top", "none"] = "grounded_top"
    mass_kg: float = ROBOT_MASS_KG
    """The robot's mass (Appendix A)."""
    reach_cells: int = REACH_CELLS
    """How far from its stance the robot places, cells (see REACH_CELLS)."""


@dataclass(frozen=True)
class BuildabilityReport:
    """YES (``buildable``), or the first failing step, its cause and the blocks that fail.

    steps_checked: placements replayed (up to and including the failing one). solve_s: the
    oracle's time; total_s: the whole check.
    """

    buildable: bool
    first_failing_step: int | None
    cause: Cause | None
    failing_block_ids: tuple[str, ...]
    steps_checked: int
    solve_s: float
    total_s: float
    stances: tuple[tuple[Stance, ...], ...] = ()


def _geometry_failure(
    cells_per_step: Sequence[NDArray[np.int64]],
) -> tuple[int, Cause] | None:
    """The first step that overlaps, is blocked from above or is unseated, or None."""
    if not cells_per_step:
        return None
    every = np.concatenate(cells_per_step)
    if every.min() < 0:
        raise ValueError("cells must be non-negative lattice indices (z = 0 the ground)")
    shape = tuple(int(v) + 2 for v in every.max(axis=0))
    filled = np.zeros(shape, dtype=bool)
    top = np.full(shape[:2], -1, dtype=np.int64)  # highest filled z per column
    for s, cells in enumerate(cells_per_step):
        x, y, z = cells[:, 0], cells[:, 1], cells[:, 2]
        if filled[x, y, z].any() or len(np.unique(cells, axis=0)) != len(cells):
            return s, "overlap"
        # lowest cell of the block in each of its columns; anything filled above it blocks
        cols = x * shape[1] + y
        order = np.lexsort((z, cols))
        first = np.ones(len(cols), dtype=bool)
        first[1:] = cols[order][1:] != cols[order][:-1]
        low = order[first]
        if (top[x[low], y[low]] > z[low]).any():
            return s, "blocked_from_above"
        own = {(int(a), int(b), int(c)) for a, b, c in cells}
        seated = bool((z == 0).any()) or any(
            c > 0 and filled[a, b, c - 1] and (a, b, c - 1) not in own for a, b, c in own
        )
        if not seated:
            return s, "unseated"
        filled[x, y, z] = True
        np.maximum.at(top, (x, y), z)
    return None


def robot_stances(
    cells_per_step: Sequence[NDArray[np.int64]], setup: RobotSetup
) -> list[list[Stance]]:
    """The robot standing after each placement under ``setup`` (one list per step): the best
    ranked of ``stance_candidates``, a level 2x2 window of top cells of the prefix before the
    block (none under its columns) within ``reach_cells``; its feet are the two 2x1 halves."""
    return [ranked[:1] for ranked in stance_candidates(cells_per_step, setup, 1)]


def _ranked_windows(
    top: NDArray[np.int64],
    cells: NDArray[np.int64],
    setup: RobotSetup,
    grounded: NDArray[np.bool_] | None,
    limit: int,
) -> list[Stance]:
    """The stance on the nearest level 2x2 window of top cells not under ``cells``; with
    ``grounded`` ((nx, ny) bool: the column under the top cell is filled down to the ground),
    the window within reach with the most grounded cells first, then the one nearest a
    grounded column (a robot on an overhang stands as far back as it can), then the nearest."""
    if top.shape[0] < 2 or top.shape[1] < 2:
        return []
    free = top.copy()
    free[cells[:, 0], cells[:, 1]] = -1  # the block comes down there: no foot under it
    a, b = free[:-1, :-1], free[1:, :-1]
    c, d = free[:-1, 1:], free[1:, 1:]
    level = (a >= 0) & (a == b) & (a == c) & (a == d)
    wx, wy = np.nonzero(level)
    if not len(wx):
        return []
    centre = np.stack([wx + 1.0, wy + 1.0], axis=1)  # window centre, cell units (corner grid)
    block_xy = cells[:, :2].astype(np.float64) + 0.5
    dist = np.sqrt(((centre[:, None, :] - block_xy[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
    if grounded is not None:
        g = grounded & (top >= 0)
        count = (g[:-1, :-1].astype(np.int64) + g[1:, :-1] + g[:-1, 1:] + g[1:, 1:])[wx, wy]
        if g.any():  # how far each window's nearest cell is from a grounded column, cells
            far = distance_transform_edt(~g)
            away = np.minimum.reduce([far[:-1, :-1], far[1:, :-1], far[:-1, 1:], far[1:, 1:]])[
                wx, wy
            ]
        else:
            away = np.zeros(len(wx))
        order = np.lexsort((dist, away, -count))
    else:
        order = np.argsort(dist, kind="stable")
    out: list[Stance] = []
    for k in order[:limit]:
        if dist[k] > setup.reach_cells:
            continue
        x, y = int(wx[k]), int(wy[k])
        z = int(a[x, y])
        foot_a = np.array([[x, y, z], [x + 1, y, z]], dtype=np.int64)
        foot_b = np.array([[x, y + 1, z], [x + 1, y + 1, z]], dtype=np.int64)
        out.append(Stance((foot_a, foot_b), setup.mass_kg))
    return out


def stance_candidates(
    cells_per_step: Sequence[NDArray[np.int64]], setup: RobotSetup, limit: int
) -> list[list[Stance]]:
    """Up to ``limit`` stances per step, best first (the first is ``robot_stances``'s)."""
    if setup.mode == "none" or not cells_per_step:
        return [[] for _ in cells_per_step]
    every = np.concatenate(cells_per_step)
    nx, ny = (int(v) + 1 for v in every[:, :2].max(axis=0))
    top = np.full((nx, ny), -1, dtype=np.int64)
    filled = np.zeros((nx, ny), dtype=np.int64)
    out: list[list[Stance]] = []
    for cells in cells_per_step:
        ranked: list[Stance] = []
        if int(cells[:, 2].min()) > 0:
            grounded = filled == top + 1 if setup.mode == "grounded_top" else None
            ranked = _ranked_windows(top, cells, setup, grounded, limit)
        np.maximum.at(top, (cells[:, 0], cells[:, 1]), cells[:, 2])
        np.add.at(filled, (cells[:, 0], cells[:, 1]), 1)
        out.append(ranked)
    return out


def check_buildability(
    cells_per_step: Sequence[NDArray[np.int64]],
    oracle: CertifyOracle,
    robots: RobotSetup | None = None,
    block_ids: Sequence[str] | None = None,
    judge: StateOracle | None = None,
) -> BuildabilityReport:
    """Replay a build (each step's (k, 3) int cells, in order) and report YES or the first
    failing step with its cause. block_ids name the blocks for the oracle (default "0", "1",
    ...). The geometric checks run first; the oracle certifies the prefixes before the first
    geometric failure (all of them if none), and whichever fails first is reported.

    With ``judge`` (one state's verdict) the checker looks for a valid stance (§3.3.1: every
    placement reachable from a valid stance): a prefix that fails with the robot on its best
    ranked window is judged again with the next candidates, up to STANCE_CANDIDATES, and fails
    only when none of them holds."""
    t0 = time.perf_counter()
    robots = robots or RobotSetup()
    steps = [np.asarray(c, dtype=np.int64).reshape(-1, 3) for c in cells_per_step]
    ids = list(block_ids) if block_ids is not None else [str(i) for i in range(len(steps))]
    if len(ids) != len(steps):
        raise ValueError(f"{len(ids)} block ids for {len(steps)} steps")
    geometric = _geometry_failure(steps)
    n_certify = geometric[0] if geometric is not None else len(steps)
    candidates = stance_candidates(steps[:n_certify], robots, STANCE_CANDIDATES)
    stances = [c[:1] for c in candidates]
    solve_s = 0.0
    if n_certify:
        blocks = list(zip(ids[:n_certify], steps[:n_certify], strict=True))
        outcome = oracle(blocks, stances)
        solve_s = outcome.solve_s
        if not outcome.all_stand and outcome.first_failing_step is not None:
            failing_steps = outcome.failing_steps or (outcome.first_failing_step,)
            first: tuple[int, tuple[str, ...]] | None = None
            for s in sorted(failing_steps):
                held = False
                if judge is not None:
                    for stance in candidates[s][1:]:
                        t1 = time.perf_counter()
                        stands, _ids = judge(blocks[: s + 1], [stance])
                        solve_s += time.perf_counter() - t1
                        if stands:
                            stances[s] = [stance]
                            held = True
                            break
                if not held:
                    why = outcome.failing_block_ids if s == outcome.first_failing_step else ()
                    if not why and judge is not None:
                        why = judge(blocks[: s + 1], stances[s])[1]
                    first = (s, why)
                    break
            if first is not None:
                s, why = first
                return BuildabilityReport(
                    False, s, "unstable", why, s + 1, solve_s,
                    time.perf_counter() - t0, tuple(tuple(x) for x in stances),
                )  # fmt: skip
    frozen = tuple(tuple(x) for x in stances)
    if geometric is not None:
        s, cause = geometric
        return BuildabilityReport(
            False, s, cause, (ids[s],), s + 1, solve_s, time.perf_counter() - t0, frozen
        )
    return BuildabilityReport(
        True, None, None, (), len(steps), solve_s, time.perf_counter() - t0, frozen
    )
