"""Calls of the evolver service: support material (§3.2.1) and target evolution (§3.4)."""

from __future__ import annotations

from typing import Final, Literal

from pydantic import Field

from proto.lattice import SNAP_FIT_FRESH_N
from proto.messages import BlockPlacement, Cells, Index3, Message, Structure, VoxelGrid
from proto.planner import ExecutorName, PlanReply, PlanStrategy
from proto.procedures import JobProcedure, Procedure

SupportMode = Literal["columns", "tree"]


class SupportsRequest(Message):
    """Add support blocks under a patterned structure until the stability verdict clears."""

    structure: Structure
    mode: SupportMode = "tree"
    t_snap_n: float = Field(default=SNAP_FIT_FRESH_N, gt=0.0)
    max_iterations: int = Field(default=20, ge=1, le=200)


class SupportsReply(Message):
    """The support blocks (separate from the structure) and what they cost."""

    supports: list[BlockPlacement]
    support_voxels: int
    structure_voxels: int
    fraction: float
    iterations: int
    stable: bool
    failing: list[str]
    reason: str
    seconds: float


class EvolveRequest(Message):
    """Detect, probe, grow and build a target (§3.4.2): a job whose result is an
    ``EvolveReply``. The probe is a capped ``search`` plan of the target as it is
    (``probe_node_budget`` nodes per patch); a target that builds goes to the planner
    unchanged, any other is grown (Algorithm 1, patch by patch on the planner's grid) and the
    growth offered to the planner as scaffold. ``strategy``, ``seed``, ``warm_start`` (from the
    cantilever policy), ``max_env_steps``, ``patch_time_limit_s`` and ``executor`` are the
    final plan's, as in ``PlanRequest``."""

    target: VoxelGrid
    name: str = "target"
    strategy: PlanStrategy = "rl"
    seed: int = Field(default=0, ge=0)
    warm_start: bool = True
    max_env_steps: int | None = Field(default=None, ge=64)
    patch_time_limit_s: float = Field(default=30.0, gt=0.0, le=86_400.0)
    probe_node_budget: int = Field(default=5_000, ge=1, le=1_000_000)
    grow_rounds: int = Field(default=3, ge=1, le=10)
    t_snap_n: float = Field(default=SNAP_FIT_FRESH_N, gt=0.0)
    robots: bool = True
    certify: bool = True
    executor: ExecutorName | None = None


class GrowthStep(Message):
    """One mutation of the repair loop (C.1): which rule, on which patch, the cells it added
    (and, for the isolated-cell rule only, removed), and why, in words."""

    rule: str
    patch_id: int
    added: Cells
    removed: Cells
    reason: str


class PatchGrowth(Message):
    """One planner patch of the original target and the support grown in it (Fig. 6.7)."""

    patch_id: int
    offset: Index3
    voxels: int
    added_voxels: int


class ProbeSummary(Message):
    """One capped probe build: did the target (with the growth so far) build, how far."""

    round: int
    buildable: bool
    coverage: float
    cause: str | None
    offered_voxels: int
    seconds: float


class EvolveReply(Message):
    """What evolution did and the build it ended in.

    structure: the built blocks in build order on the original target's grid. coverage: of the
    ORIGINAL target, 0..1. voxels_raw / grown / used: the original target, the original plus
    the offered growth, and the cells the build's blocks fill (original and scaffold alike),
    so raw <= used <= grown when coverage is 1. scaffold: (m, 3) the growth offered to the
    planner. violations: the rules that fired on the original target, in C.1's order.
    outcome: "as_is" (the first probe built it, nothing grown), "grown" (grown, and the final
    build covers the original with every prefix standing, even where the capped probes did
    not), or "stuck" (it does not; the plan is the best attempt).
    """

    structure: Structure
    coverage: float
    buildable: bool
    unstable_voxels: int
    voxels_raw: int
    voxels_grown: int
    voxels_used: int
    scaffold_used: int
    blocks: int
    scaffold: Cells
    violations: list[str]
    growth: list[GrowthStep]
    patches: list[PatchGrowth]
    probes: list[ProbeSummary]
    outcome: Literal["as_is", "grown", "stuck"]
    detect_grow_s: float
    probe_s: float
    plan_s: float
    total_s: float
    plan: PlanReply


SERVICE: Final[str] = "evolver"

SUPPORTS: Final = Procedure(SERVICE, "supports", SupportsRequest, SupportsReply)
EVOLVE: Final = JobProcedure(SERVICE, "evolve", EvolveRequest, EvolveReply)
"""A job: answers ``JobSubmitted`` at once, publishes progress, stores the ``EvolveReply``."""
