"""The thesis's Chapter 6 numbers that ``latticetwin evaluate`` sets its own beside, each quoted
from ``thesis.txt`` with the section, figure or table it comes from, and the rule that calls
ours better, level or worse.

Pure data and one comparison rule; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final, Literal

THESIS_MACHINE: Final[str] = "Apple M2, 4 P + 4 E cores, 8 GB, CPU only (§6.2.1)"
"""Where the thesis's training costs were measured; its build times are simulated (§6)."""


@dataclass(frozen=True)
class PatternVerdict:
    """Fig. 3.8 / Fig. 6.1: unstable voxels of a target's greedy and MIP layouts."""

    voxels: int
    greedy_unstable: int
    ilp_unstable: int
    source: str


FIG_6_1: Final[dict[str, PatternVerdict]] = {
    "simple-bench": PatternVerdict(192, 16, 0, "Fig. 3.8(a); §6.1 (the MIP clears three)"),
    "enclosed-bench": PatternVerdict(2992, 272, 40, "Fig. 3.8(b); §6.1: 40 of 2992 (1.3 %)"),
    "archway": PatternVerdict(1728, 112, 0, "Fig. 3.8(c); §6.1 (the MIP clears three)"),
    "covered-shelter": PatternVerdict(1568, 336, 0, "§6.1: 336 of 1568 (21.4 %), worst case"),
    "voxel-cart": PatternVerdict(808, 0, 32, "Fig. 3.8(e); §6.2: the MIP loses 32 voxels"),
}
"""The thesis's unstable voxels per pattern strategy; the policy leaves none on any (§6.2)."""

SUPPORT_FRACTION: Final[dict[str, tuple[float, float]]] = {
    "columns": (0.33, 4.32),
    "tree": (0.02, 0.61),
}
"""§6.1, Fig. 6.2: support voxels over structure voxels on the four targets that need them."""

FUNNEL_ENCLOSED_BENCH: Final[tuple[int, int, int, float]] = (90_112, 49_860, 3_641, 12.0)
"""§6.2, Fig. 6.3(a): conceivable, in bounds, on target, median legal per step."""

LEGAL_MEDIAN: Final[float] = 5.0
LEGAL_P90_MAX: Final[float] = 18.0
"""§6.2, Fig. 6.3(b): median 5 legal placements per step across the suite, 90 % <= 18."""

TRAIN_S: Final[dict[str, float]] = {
    "cantilever-half": 3.7,
    "archway": 22.0,
    "c-pod": 94.0,
    "covered-shelter": 278.0,
}
"""§6.2.1, Fig. 6.4(a): training wall seconds the text names."""

TRAIN_STEPS: Final[dict[str, float]] = {
    "archway": 3_100,
    "c-pod": 10_800,
    "covered-shelter": 17_400,
}
"""§6.2.1, Fig. 6.4(b): PPO environment steps the text names."""

SUITE_MIN: Final[float] = 12.8
SUITE_PATCHES: Final[int] = 32
"""§6.2.1: the whole suite trains in 12.8 min across 32 trained 16^3 patches."""

FIT_TIME: Final[tuple[float, float]] = (1.08, 0.86)
FIT_STEPS: Final[tuple[float, float]] = (0.84, 0.89)
"""§6.2.1, Fig. 6.5: log-log least-squares slope and r, time and env steps against voxels."""

PATCH_MEDIAN: Final[tuple[float, float]] = (1_024, 5.2)
PATCH_WORST: Final[tuple[float, float]] = (16_384, 270.0)
"""§6.2.1, Fig. 6.6: median patch (steps, s); slowest single patch (steps, s)."""


@dataclass(frozen=True)
class EvolveRow:
    """One row of Table 6.1 (CPU): voxels raw -> grown, coverage, bricks, time."""

    label: str
    raw: int
    grown: int
    bricks: int
    time_s: float


TABLE_6_1: Final[dict[str, EvolveRow]] = {
    "gen-cantilever-3": EvolveRow("Cantilever, 3-overhang", 42, 52, 10, 5.0),
    "gen-deck": EvolveRow("Cantilever, deck", 52, 68, 12, 4.0),
    "gen-bridge": EvolveRow("Bridge", 240, 264, 43, 9.0),
    "gen-tower": EvolveRow("Tower (5 x 7 x 10)", 350, 480, 73, 17.0),
}
"""Table 6.1: deterministic growth, then a warm-started build; coverage 100 % on every row."""

ARCHE_GROWTH: Final[float] = 0.15
"""§6.3: the arche grows by about 15 %; all seven of its patches reach 100 % coverage."""

STEP_ON_OVERHEAD: Final[dict[int, tuple[float, float]]] = {2: (0.26, 0.37), 4: (0.10, 0.10)}
"""§6.4, Fig. 6.8: the step-on overhead by fleet size (26-37 % at two robots, 10 % at four)."""

VOXEL_CART_MIN: Final[tuple[float, float]] = (71.0, 17.75)
"""§6.4: the four-robot voxel cart, 1 h 11 min sequential, 17 min 45 s in parallel."""


@dataclass(frozen=True)
class Cube:
    """§6.5, Fig. 6.9(a): one robot's solid cube of 2x2 blocks."""

    sim_s: float
    moves: int
    predicted: int
    s_per_placement: float


CUBES: Final[dict[int, Cube]] = {
    4: Cube(2 * 60 + 22, 18, 16, 7.9),
    8: Cube(19 * 60, 134, 128, 8.5),
    16: Cube(4 * 3600 + 9 * 60, 1_038, 1_024, 14.4),
}
"""§6.5: 2 min 22 s, 19 min, 4 h 09 min; 18, 134 and 1 038 moves against n^3/4."""

PROJECTION: Final[dict[int, int]] = {32: 8, 128: 512}
"""§6.5, Fig. 6.9(b): robots for an n^3 cube at one robot per 16^3 patch."""

MATCHES: Final[dict[str, tuple[int, float]]] = {
    "MaxiPrinter": (3, 78.0),
    "COBOD gantry": (34, 15.0),
    "Hadrian X": (81, 43.0),
}
"""§6.5.2, Fig. 6.10: MILAbots to match each system and how many times less they cost."""

SOLVE_S: Final[dict[str, tuple[int, float]]] = {
    "voxel-cart": (808, 1.2),
    "covered-shelter": (1568, 2.7),
    "archway": (1728, 2.7),
    "enclosed-bench": (2992, 4.6),
}
"""Fig. 3.8: the force balance's solve (Gurobi) on layer-by-layer layouts, (voxels, s); §3.1.6:
"every structure solves in one to five seconds"."""

LOAD_MAP_THESIS: Final[str] = (
    "none: no per-stance check; a solve is 'far too slow to run at every step of every walk' (§7.2)"
)

Better = Literal["lower", "higher"]
TOLERANCE: Final[float] = 0.1
"""Within 10 % of the thesis's value counts as level with it."""


def verdict(ours: float | None, thesis: float | None, better: Better | None) -> str:
    """ "better", "level" or "worse than the thesis" (plainly), or "" where the numbers are
    context rather than a contest or one of them is missing."""
    if better is None or ours is None or thesis is None or not math.isfinite(ours):
        return ""
    if thesis == 0.0:
        if ours == 0.0:
            return "level with the thesis"
        return "worse than the thesis" if better == "lower" else "better than the thesis"
    ratio = ours / thesis
    if abs(ratio - 1.0) <= TOLERANCE:
        return "level with the thesis"
    if (ratio < 1.0) == (better == "lower"):
        return "better than the thesis"
    return "worse than the thesis"


def in_range(ours: float, low: float, high: float, better: Better) -> str:
    """The verdict against a range the thesis gives: inside is level, beyond it either way."""
    if low <= ours <= high:
        return "level with the thesis (inside its range)"
    return verdict(ours, high if ours > high else low, better)
