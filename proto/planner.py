"""Calls of the planner service: block patterns (§3.2.2), build sequences (§3.3) and skins in
the build order (§5.2.3)."""

from __future__ import annotations

from typing import Final, Literal

from pydantic import Field

from proto.lattice import SNAP_FIT_FRESH_N
from proto.messages import Cells, Index3, Message, Structure, VoxelGrid
from proto.procedures import JobProcedure, Procedure
from proto.skins import WALL_FACES, Face, SkinLayout
from proto.stability import Load

PatternStrategy = Literal["greedy", "ilp"]
PlanStrategy = Literal["rl", "search"]
ExecutorName = Literal["local", "ray"]


PLAN_SUITE: Final[tuple[str, ...]] = (
    "cantilever-half",
    "simple-bench",
    "archway",
    "c-pod",
    "covered-shelter",
    "tiny-house-v1",
    "tiny-house-v2",
    "enclosed-bench",
)
"""The eight-structure suite of §6.2.1 (Table D.3's names, the voxeliser's ``structures``)."""


class PatternRequest(Message):
    """Cover a target's cells exactly with catalog blocks."""

    target: VoxelGrid
    name: str = "target"
    strategy: PatternStrategy = "ilp"
    time_limit_s: float = Field(default=20.0, gt=0.0, description="the MIP's time limit")


class PatternReply(Message):
    """The block layout (as a ``Structure`` with placements) and what could not be covered.

    untileable: (m, 3) cells no placement covers (an odd layer, a one-cell ribbon).
    mip_gap: the MIP's relative gap at its end (None for greedy; inf when no bound was found).
    """

    structure: Structure
    untileable: Cells
    strategy: PatternStrategy
    status: str
    solve_s: float
    mip_gap: float | None
    aligned_joints: int


class PlanRequest(Message):
    """Plan a build order for a target: every prefix stands and every block comes down from
    above (§3.3.1). A job: the reply to the submit is a job id; the result is a ``PlanReply``.

    scaffold: (m, 3) optional cells a grown target offers (§3.4): blocks may use them, the
    coverage is graded on ``target`` alone. seed: the learner's seed (rl). max_env_steps:
    a cap on one patch's training steps (None: Table B.1's budget with patience). robots: put
    the robot's weight where it stands to place on every prefix the checker certifies.
    warm_start: start each patch's learner from the registry's cantilever policy (§3.4.2).
    executor: where unique patches are solved; None: the site's (Ray when it names a cluster).
    """

    target: VoxelGrid
    name: str = "target"
    strategy: PlanStrategy = "search"
    scaffold: Cells | None = None
    seed: int = Field(default=0, ge=0)
    max_env_steps: int | None = Field(default=None, ge=64)
    node_budget: int = Field(default=20_000, ge=1, le=10_000_000)
    patch_time_limit_s: float = Field(default=30.0, gt=0.0, le=86_400.0)
    t_snap_n: float = Field(default=SNAP_FIT_FRESH_N, gt=0.0)
    robots: bool = True
    certify: bool = True
    warm_start: bool = True
    executor: ExecutorName | None = None


class PatchSummary(Message):
    """One 16^3 patch of a plan (Algorithm 4) and what planning it cost.

    representative: the unique patch it was solved as (itself when unique); mirror: "", "x",
    "y" or "xy", how the representative's plan was mirrored onto it. conceivable, in_bounds,
    on_target: its action funnel (Fig. 6.3a); legal_median, legal_p90: legal placements per
    step of its sequence (Fig. 6.3b).
    """

    patch_id: int
    offset: Index3
    representative: int
    mirror: str
    voxels: int
    coverage: float
    complete: bool
    stop: str
    blocks: int
    env_steps: int
    train_s: float
    nodes: int
    solve_s: float
    conceivable: int
    in_bounds: int
    on_target: int
    legal_median: float
    legal_p90: float


class PlanReply(Message):
    """A build order and the buildability checker's verdict on it.

    structure: the target with its blocks in build order. coverage: filled target cells over
    target cells, 0..1. unstable_voxels: voxels of blocks that fail in the first prefix that
    does not stand (0 when every prefix stands). buildable: the checker's YES. cause: why the
    first failing step fails ("unstable", "blocked_from_above", "unseated", "overlap"), or
    "incomplete" when the order does not cover the target. stagger_fraction: blocks that are
    staggers (single, chained or triple) over all blocks.
    """

    structure: Structure
    strategy: PlanStrategy
    coverage: float
    unstable_voxels: int
    buildable: bool
    first_failing_step: int | None
    cause: str | None
    failing: list[str]
    voxels_required: int
    voxels_used: int
    blocks: int
    stagger_fraction: float
    patches: list[PatchSummary]
    unique_patches: int
    symmetry: list[str]
    env_steps: int
    train_s: float
    plan_s: float
    certify_s: float
    legal_median: float
    legal_p90: float
    models: list[str]


class PatchesRequest(Message):
    """Split a target into the planner's bottom-aligned 16^3 patches (Algorithm 4) without
    planning them: the grid other services work on patch by patch (the evolver, §3.4.2)."""

    target: VoxelGrid
    scaffold: Cells | None = None


class PatchBox(Message):
    """One patch of a decomposition: the global cell of its local origin, its own size in cells
    (at most 16 each), its target voxels, and the unique patch it is solved as."""

    patch_id: int
    offset: Index3
    extent: Index3
    voxels: int
    representative: int
    mirror: str


class PatchesReply(Message):
    """The planner's patches of a target, its mirror planes and the count it would train."""

    patches: list[PatchBox]
    unique_patches: int
    symmetry: list[str]


class SkinRequest(Message):
    """Clad a planned structure (§5.2.3): its blocks in build order, the faces to clad (the
    four walls by default; "+z" adds top skins) and the (cell, face) pairs the target leaves
    open."""

    structure: Structure
    faces: list[Face] = Field(default_factory=lambda: list(WALL_FACES), min_length=1)
    openings: list[tuple[Index3, Face]] = Field(default_factory=list, max_length=100_000)


class SkinStep(Message):
    """One entry of the clad build order: a block of the structure (its index) or a panel
    (its index in ``panels``)."""

    kind: Literal["block", "panel"]
    index: int


class SkinReply(Message):
    """The skin: the layout (only panels with a moment to be placed in the given order), the
    build order with the panels in it, and the panels' weight as the stability service's
    point loads on the cells that carry them."""

    layout: SkinLayout
    steps: list[SkinStep]
    loads: list[Load]
    panel_mass_kg: float


SERVICE: Final[str] = "planner"

PATTERN: Final = Procedure(SERVICE, "pattern", PatternRequest, PatternReply)

PATCHES: Final = Procedure(SERVICE, "patches", PatchesRequest, PatchesReply)
SKIN: Final = Procedure(SERVICE, "skin", SkinRequest, SkinReply)
PLAN: Final = JobProcedure(SERVICE, "plan", PlanRequest, PlanReply)
"""A job: answers ``JobSubmitted`` at once, publishes progress, stores the ``PlanReply``."""
