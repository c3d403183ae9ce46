"""Calls of the twin service: the MILAbot v2 model (§4.1-4.2), its locomotion catalog (§4.3)
and its stance planner (§4.4).

Frames: ``base`` is the planted foot's sole centre (foot_a), Z up, x along the robot's heading;
``base_T_foot_b`` is the free foot's pose in it (metres). Voxel indices are lattice pitches
from the base foot's cell. Lattice positions of feet are cells (i, j) and sole heights in
half-voxels (the lattice is built from full and half voxels, §4.3).
"""

from __future__ import annotations

from typing import Final, Literal

from pydantic import Field

from proto.lattice import HALF_VOXELS_PER_VOXEL
from proto.messages import Array, BlockPlacement, Cells, Empty, Message, Vec3
from proto.procedures import JobProcedure, Procedure
from proto.skins import SkinLayout


class FkRequest(Message):
    """Forward kinematics of five joint angles (θ0 yaw, θ1-θ3 pitch, θ4 roll, radians)."""

    joint_angles_rad: list[float] = Field(min_length=5, max_length=5)


class FkReply(Message):
    """The free foot and the payload gripper in the base frame, metres and voxel indices."""

    base_T_foot_b: Array
    base_T_gripper: Array
    foot_b_voxel: Vec3
    gripper_voxel: Vec3


class IkRequest(Message):
    """Inverse kinematics for a free-foot target: a full pose ``base_T_foot_b`` (4x4 metres),
    or a flat-foot target given as a position in voxel indices and a heading."""

    base_T_foot_b: Array | None = None
    target_voxel: Vec3 | None = None
    heading_rad: float = 0.0
    previous_rad: list[float] | None = Field(default=None, min_length=5, max_length=5)


class IkReply(Message):
    """The solution (or the best attempt), its residual and why it failed, if it did."""

    joint_angles_rad: list[float]
    success: bool
    error_m: float
    error_rad: float
    iterations: int
    seeds_tried: int
    reason: str | None
    solve_s: float


class ActionInfo(Message):
    """One catalog action (Table 4.1): what its moving foot does, in the robot's frame."""

    name: str
    family: str
    forward_cells: int
    lateral_cells: int
    rise_half_voxels: int
    turn_quarters: int
    cost: float
    duration_s: float


class PlacementFamilyInfo(Message):
    """One placement family of §4.5: its style, swing, Δ of eq. 4.1, preference rank."""

    name: str
    style: str
    swing_deg: float
    delta_quarter_turns: int
    rank: int
    drop_heights_voxels: list[int]


class ClipValidation(Message):
    """The world-frame check of the core clips (§4.3): both parities, four facings, random map
    offsets; every keyframe within 5 mm of its lattice target and no elbow-branch jump."""

    runs: int
    runs_passed: int
    actions: int
    clips: int
    keyframes_checked: int
    worst_error_mm: float
    branch_jumps: int
    failures: list[str]


class CatalogReply(Message):
    """The locomotion catalog, its compiled clip library and the placement families.

    clips: compiled clips (action x entry stance x payload x parity), clips_failed: those whose
    IK missed (each named in ``failed_clips`` with its reason), keyframes: in all clips;
    compile_s: the library's compile time (from_cache: loaded from the data folder's cache,
    keyed by the model's hash)."""

    actions: list[ActionInfo]
    family_counts: dict[str, int]
    placement_families: list[PlacementFamilyInfo]
    model_hash: str
    clips: int
    clips_failed: int
    failed_clips: list[str]
    keyframes: int
    compile_s: float
    from_cache: bool
    validation: ClipValidation


LEFT_OF_HEADING: Final[tuple[tuple[int, int], ...]] = ((0, 1), (-1, 0), (0, -1), (1, 0))
"""Unit left vector (di, dj) of each heading, in quarter turns counter-clockwise from +x."""


class FootState(Message):
    """A latched foot: its index cell, sole height in half-voxels, and the heading (quarter
    turns from +x) it latched with; its stripe is that cell and the one to its left."""

    i: int
    j: int
    h_half_voxels: int = Field(ge=0)
    yaw_quarter_turns: int = Field(ge=0, le=3)

    def stripe_cells(self) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
        """The two cells (i, j, k) the sole rests in: k the layer at the sole's height."""
        lx, ly = LEFT_OF_HEADING[self.yaw_quarter_turns]
        k = self.h_half_voxels // HALF_VOXELS_PER_VOXEL
        return ((self.i, self.j, k), (self.i + lx, self.j + ly, k))


class StanceState(Message):
    """Both feet, the heading (quarter turns from +x), and which gripper moves next."""

    feet: list[FootState] = Field(min_length=2, max_length=2)
    heading_quarter_turns: int = Field(ge=0, le=3)
    moving: int = Field(ge=0, le=1)


class PathRequest(Message):
    """Walk from ``start`` to a foot stripe (``goal``), on a world of occupied cells (n, 3)
    (i, j, k; k = 0 the ground layer), optionally carrying a block (budget 50,000 nodes)."""

    cells: Cells
    start: StanceState
    goal: FootState
    goal_heading_quarter_turns: int | None = Field(default=None, ge=0, le=3)
    carrying: bool = False


class PathStep(Message):
    action: str
    stance: StanceState


class PathReply(Message):
    """A path, or a proof that there is none in the region (``exhausted``, ``unreachable``),
    or ``budget_spent`` (no proof)."""

    status: Literal["found", "unreachable", "exhausted", "budget_spent"]
    steps: list[PathStep]
    cost: float
    expanded: int
    seconds: float
    reason: str


class PlaceRequest(Message):
    """Place one block (§4.5): walk from ``start`` carrying it, at world yaw
    ``carried_quarter_turns``, and drop it onto its seat, on a world of occupied cells."""

    cells: Cells
    start: StanceState
    block: BlockPlacement
    carried_quarter_turns: int = Field(default=0, ge=0, le=3)


class PlaceReply(Message):
    """The first family, in preference order, that validates; or why none does (every
    rejected candidate's reason, in try order)."""

    status: Literal["placed", "infeasible"]
    reason: str
    family: str | None
    stance: StanceState | None
    drop_height_voxels: int | None
    walk: list[str]
    n_turns: int
    placed_quarter_turns: int | None
    landing_cells: Cells
    rejected: list[str]
    walks_planned: int
    seconds: float


class CycleRequest(Message):
    """Plan one robot's cycle for one block (§4.6, §5.1.2): pickup at ``start`` (on its stock
    pad), the carried walk, the first family that validates, the step-on in real mode, and the
    walk to ``home`` (default ``start``). cells: (n, 3) the built world; robots: every other
    robot's stance, an obstacle up to the stance headroom; support: a climb plate, dropped only
    from the pad's level or a voxel above. ``block`` is a Table D.1 block (a chain's members
    one request each)."""

    cells: Cells
    robots: list[StanceState] = Field(default_factory=list, max_length=256)
    start: StanceState
    home: StanceState | None = None
    block: BlockPlacement
    support: bool = False
    real_mode: bool = False


class CycleStep(Message):
    """One move of a cycle: kind ("pickup", "walk", "place", "support", "step_on",
    "return"), the action or gesture, its duration and the stance it leaves."""

    kind: str
    action: str
    duration_s: float
    stance: StanceState


class CycleReply(Message):
    """The cycle, or why there is none; landed_cells: the cells the block fills."""

    status: Literal["planned", "infeasible"]
    reason: str
    family: str | None
    steps: list[CycleStep]
    landed_cells: Cells
    duration_s: float
    moves: int
    walk_moves: int
    stepped_on: bool
    seconds: float


class BuildRequest(Message):
    """Build one structure with robots taking turns (§4.6): ``blocks`` in build order (the
    planner's sequence, executed unchanged but for the stagger pass), or a solid cube of 2x2
    blocks of edge ``cube_edge`` (Fig. 6.9). real_mode: step back onto each placed block
    (§5.1.2). skin: panels (the planner's ``skin`` layout) set in the world as the build
    reaches them, obstacles from then on (§5.2.3). A job; its robot states are published on
    ``lt/{site}/@v1/twin/evt/robots/{i}``."""

    name: str = "structure"
    blocks: list[BlockPlacement] = Field(default_factory=list)
    cube_edge: int | None = Field(default=None, ge=2, le=16)
    robots: int = Field(default=1, ge=1, le=4)
    real_mode: bool = False
    order: Literal["given", "auto"] = "given"
    skin: SkinLayout | None = None


class RobotEvent(Message):
    """One entry of a build's timeline: what a robot did, when (simulated seconds from the
    build's start), and the stance it was left in; block: the index in the sequence (None for
    a climb plate); cells: the cells it placed, if it placed."""

    time_s: float
    duration_s: float
    robot: int
    kind: str
    action: str
    stance: StanceState
    block: int | None
    cells: Cells


class BuildReply(Message):
    """What the build did: blocks placed and failed (each with its reason), moves, the
    simulated clock, planning time, and the timeline. blocks: the sequence's entries;
    placements_planned: the placements they take (a chain is placed as its 2x4x2 members, one
    placement each); placements_done: those made."""

    name: str
    blocks: int
    placements_planned: int
    placements_done: int
    supports_placed: int
    failed: list[str]
    total_moves: int
    moves_per_placement: float
    sim_time_s: float
    sim_s_per_placement: float
    planning_wall_s: float
    moves_per_block: list[int]
    events: list[RobotEvent]
    panels_set_s: list[float] = Field(default_factory=list)
    """Per panel of the request's skin: the simulated time it was set (-1: never)."""
    panels_late: list[str] = Field(default_factory=list)
    """Wall panels the build never reached, each with why (walled in, volume taken)."""


SERVICE: Final[str] = "twin"
FK: Final = Procedure(SERVICE, "fk", FkRequest, FkReply)
IK: Final = Procedure(SERVICE, "ik", IkRequest, IkReply)
CATALOG: Final = Procedure(SERVICE, "catalog", Empty, CatalogReply)
PATH: Final = Procedure(SERVICE, "path", PathRequest, PathReply)
PLACE: Final = Procedure(SERVICE, "place", PlaceRequest, PlaceReply)
CYCLE: Final = Procedure(SERVICE, "cycle", CycleRequest, CycleReply)
BUILD: Final = JobProcedure(SERVICE, "build", BuildRequest, BuildReply)
"""A job: answers ``JobSubmitted`` at once, publishes progress and robot states, stores the
``BuildReply``."""
ROBOT_TOPIC: Final[str] = "robots"
"""Event topic of the build's robot states: ``evt(site, "twin", "robots", robot)``."""


class MacrosRequest(Message):
    """The macro table (§5.3.2's ``gen_macros.py``); ``known_library_key``: the key of a table
    the caller holds, answered ``unchanged`` (without macros, and without compiling) if it is
    still the library's."""

    known_library_key: str | None = None


class MacroPoses(Message):
    """One macro: a compiled clip's keyframe poses, (22, 5) float64 twin-frame radians θ0-θ4,
    played over ``duration_s`` (the action's move time, 9.0 s, §6.5.1)."""

    action: str
    payload: Literal["empty", "carrying"]
    parity: Literal["a", "b"]
    entry_split_half: int
    duration_s: float
    joint_angles_rad: Array


class MacroMissing(Message):
    """A clip variant with no macro: its IK failed validation (the reason), never dropped."""

    action: str
    payload: Literal["empty", "carrying"]
    parity: Literal["a", "b"]
    entry_split_half: int
    reason: str


class MacrosReply(Message):
    """Every validated clip as a macro, and every variant that has none, with why."""

    model_hash: str
    library_key: str
    unchanged: bool
    actions: list[str]
    macros: list[MacroPoses]
    missing: list[MacroMissing]


MACROS: Final = Procedure(SERVICE, "macros", MacrosRequest, MacrosReply)
"""The macro table generated from the validated clip library (never hand-kept)."""
