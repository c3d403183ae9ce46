"""The fleet's contract: the analysis-to-simulation handoff (§5.1.1) and village scenes (§5.1.3).

A **handoff** is the one payload the analyzer's *Launch Simulation* sends the simulator: the
block catalog the blocks come from, the voxel cells, the lattice size, the robot count, the
support mode, and the blocks in the certified order, passed through unchanged. The simulator
decodes it on the shared grid (``services.fleet.scene.decode_handoff``), so the structure the
analyzer certified is by construction the structure the robots build.

A **village scene** is the v2 import schema of §5.1.3: a ``structures`` list, each entry with
its blocks, name and fleet, placed on the lattice by one or more poses (a translation on the
ground plane and a yaw in quarter turns; two poses duplicate the structure). Robots are
namespaced ``structureId:robot``. Each structure's robots climb a column of Figure 5.3d's kind
(a pre-placed 2x4x2 pedestal raised by 2x4x1 climb plates) or the twin's own 2x2 pad; a robot's
column may be placed anywhere, into the structure too (§5.1.2, ``services.fleet.column``).
"""

from __future__ import annotations

from typing import Final, Literal

from pydantic import Field

from proto.lattice import PITCH_M, SNAP_FIT_FRESH_N
from proto.messages import BlockPlacement, Cells, Message
from proto.planner import PlanReply
from proto.procedures import JobProcedure, Procedure
from proto.twin import RobotEvent

SCENE_SCHEMA: Final[int] = 2
"""The village import schema's version (§5.1.3: "The import schema (v2)")."""

SupportMode = Literal["none", "columns", "tree"]
"""The supports the analyzer added (§3.2.1): none, simple columns or a tree."""

ClimbColumnKind = Literal["pedestal", "plates"]
"""A structure's climb columns: "pedestal", Figure 5.3d's (a pre-placed 2x4x2 pedestal flush
against the face, 2x4x1 climb plates); "plates", the twin's own (a 2x2 pad from the ground,
2x2 climb plates)."""

FaceName = Literal["-x", "+x", "-y", "+y"]
"""A face of a structure's footprint."""


class Handoff(Message):
    """§5.1.1's payload. cells: (n, 3) int32 target cells; blocks: the certified order, whose
    cells are exactly ``cells``; supports: the support blocks the support mode added (built
    first where they carry a block, removable after); catalog: the block names the blocks and
    supports may use; pitch_m: the lattice size the analyzer used."""

    name: str = Field(min_length=1, max_length=64)
    catalog: list[str] = Field(min_length=1)
    pitch_m: float = Field(gt=0.0)
    cells: Cells
    blocks: list[BlockPlacement]
    robots: int = Field(default=1, ge=1, le=64)
    support_mode: SupportMode = "none"
    supports: list[BlockPlacement] = Field(default_factory=list)
    certified: bool = False
    """Whether the order came from the buildability checker's YES (§3.3.1)."""


class Pose(Message):
    """Where one copy of a structure stands: turned ``yaw_quarter_turns`` about +z around its
    footprint's minimum corner, then moved so that corner lands on ``offset_cells`` (i, j)."""

    offset_cells: tuple[int, int] = (0, 0)
    yaw_quarter_turns: int = Field(default=0, ge=0, le=3)


class Feed(Message):
    """A feed point shared by some of a structure's robots (§7.2-7.3: finite feeds instead of
    one per robot): the robots (indices in the structure's fleet) that pick up from it and how
    many it serves at once. A robot in no feed has a feed of its own."""

    robots: list[int] = Field(min_length=1, max_length=16)
    capacity: int = Field(default=1, ge=1, le=16)


class ColumnPlacement(Message):
    """Where one robot's climb column stands, in the structure's own frame (the blocks'
    frame, before the poses turn and move it): the minimum corner (i, j) of its footprint and
    the face it stands against, which way the robot faces (towards the structure: from the -x
    face towards +x). The footprint is two cells deep from that face and as wide along it as
    the column kind makes it (4 for the pedestal, 2 for the pad). It may overlap the
    structure: the blocks it overlaps are reclassified as support (§5.1.2)."""

    robot: int = Field(ge=0, le=15)
    origin_cells: tuple[int, int]
    face: FaceName = "-x"


class SceneStructure(Message):
    """One entry of a scene's ``structures``: its blocks (in build order, anchored at the
    ground, k = 0), name, fleet size, shared feed points, poses (one per copy), the kind of
    its climb columns and the columns given by hand (the others stand at their stock
    stripes)."""

    id: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$")
    name: str = Field(min_length=1, max_length=64)
    blocks: list[BlockPlacement] = Field(min_length=1)
    robots: int = Field(default=1, ge=1, le=16)
    real_mode: bool = False
    feeds: list[Feed] = Field(default_factory=list, max_length=16)
    poses: list[Pose] = Field(default_factory=lambda: [Pose()], min_length=1, max_length=64)
    climb_column: ClimbColumnKind = "pedestal"
    columns: list[ColumnPlacement] = Field(default_factory=list, max_length=16)


class VillageScene(Message):
    """§5.1.3's import schema (v2): every structure of a site, merged into one layout."""

    scene_schema: Literal[2] = 2
    name: str = Field(min_length=1, max_length=64)
    structures: list[SceneStructure] = Field(min_length=1, max_length=256)


def robot_id(structure_id: str, robot: int) -> str:
    """A robot's scene-wide name, ``structureId:robot`` (§5.1.3)."""
    return f"{structure_id}:{robot}"


def handoff_from_plan(
    plan: PlanReply,
    robots: int = 1,
    support_mode: SupportMode = "none",
    supports: list[BlockPlacement] | None = None,
) -> Handoff:
    """*Launch Simulation* (§5.1.1): a planned structure packaged for the simulator, its order
    passed through unchanged and marked certified when the buildability checker said YES."""
    blocks = list(plan.structure.blocks)
    supports = list(supports or [])
    return Handoff(
        name=plan.structure.name,
        catalog=sorted({b.block for b in blocks + supports}),
        pitch_m=PITCH_M,
        cells=plan.structure.grid.cells,
        blocks=blocks,
        robots=robots,
        support_mode=support_mode,
        supports=supports,
        certified=plan.buildable,
    )


class SceneRequest(Message):
    """A scene or a handoff (exactly one) to lay out."""

    scene: VillageScene | None = None
    handoff: Handoff | None = None


class PlacedSummary(Message):
    """One copy of a structure on the site: its footprint (i0, j0, i1, j1), blocks, cells
    and robots."""

    copy_id: str
    structure_id: str
    name: str
    footprint: tuple[int, int, int, int]
    blocks: int
    cells: int
    robots: list[str]


class SceneReply(Message):
    """The merged layout."""

    name: str
    structures: list[PlacedSummary]
    placements: int
    robots: list[str]


class FleetBuildRequest(SceneRequest):
    """Build a scene or a handoff with its fleets on one clock (§5.1.2-5.1.3). real_mode:
    step-on for every robot (None: each structure's flag); drop_out_s: robot name -> the
    simulated second it drops out; play: publish every robot state on
    ``lt/{site}/@v1/fleet/evt/robots/{i}``, i the robot's index in the reply's ``robots``;
    sequential: one robot of a structure moves at a time (Fig. 6.8's sequential modes)."""

    real_mode: bool | None = None
    sequential: bool = False
    check_stances: bool = True
    """Check every stance on the structure with the stability service (its load map, an exact
    solve where the map does not decide) and plan a cycle again around one that fails."""
    t_snap_n: float = Field(default=SNAP_FIT_FRESH_N, gt=0.0)
    """T_snap^max of the stance checks (eq. 3.6)."""
    drop_out_s: dict[str, float] = Field(default_factory=dict)
    stall_s: dict[str, float] = Field(default_factory=dict)
    """Robot name -> the simulated second it stalls: it stops dead mid-cycle, its body left
    where it stood (an obstacle, a load on the structure), its work re-auctioned when its
    heartbeat has been missing long enough (``services.fleet.simulate``)."""
    play: bool = True


class StructureBuild(Message):
    """How one copy's build went; failed: "block i (robot): reason" per unplaced block."""

    copy_id: str
    placements_planned: int
    placed: int
    supports: int
    moves: int
    step_on_moves: int
    finish_s: float
    failed: list[str]
    elevator_half_steps: int = 0
    """Half-voxel steps its robots' elevators rode, up and down (Figure 5.4)."""
    elevator_wait_s: float = 0.0
    """Time its cycles waited for their block to come up the climb column."""
    preplaced: list[BlockPlacement] = Field(default_factory=list)
    """Support standing from t = 0, placed by no robot: each column's pedestal (Fig. 5.3d)."""
    reclassified: list[int] = Field(default_factory=list)
    """Blocks (indices into the structure's blocks) a climb column dragged into the structure
    made support: placed as climb steps, still counted once in ``placed``."""
    handed_on: int = 0
    """Blocks a robot could not place and handed on to another of the structure's robots."""
    column_stops: list[str] = Field(default_factory=list)
    """"robot at course k: reason" per climb column that stopped rising there (a climb plate
    no stance could drop; the robot's blocks above it were handed on)."""


class FleetBuildReply(Message):
    """The scene's build: per-structure outcomes, the coordination costs and the timeline
    (``events`` robot ids index ``robots``; at most MAX_REPLY_EVENTS of them, the rest counted
    in ``events_omitted``)."""

    name: str
    robots: list[str]
    structures: list[StructureBuild]
    placements: int
    moves: int
    conflicts: int
    feed_waits: int
    stance_rejections: int
    reassigned: int
    sim_time_s: float
    wall_s: float
    cycles_planned: int
    events: list[RobotEvent]
    events_omitted: int


MAX_REPLY_EVENTS: Final[int] = 50_000
"""Events a build reply carries at most (a 10,000-placement village has about 250,000)."""

SERVICE: Final[str] = "fleet"
SCENE: Final = Procedure(SERVICE, "scene", SceneRequest, SceneReply)
BUILD: Final = JobProcedure(SERVICE, "build", FleetBuildRequest, FleetBuildReply)
"""A job: answers ``JobSubmitted`` at once, publishes progress and robot states, stores the
``FleetBuildReply``."""
ROBOT_TOPIC: Final[str] = "robots"
