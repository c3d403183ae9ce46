"""Calls of the stability service (§3.1, Algorithm 2): analyse, certify, load_map, and the
finite-element cross-check ``fe`` (§3.1.1, Figure 3.2), which reports beside the force balance
and never decides.

A structure reaches the service either as blocks of cells, or as a document the service reads:
``lattice`` (our own ``Structure`` JSON: cells and catalog block placements), ``stablelego``
(StableLego's brick JSON) or ``brickgpt`` (BrickGPT's text, one brick a line ``hxw (x,y,z)``).
"""

from __future__ import annotations

from typing import Final, Literal, Self

from pydantic import Field, model_validator

from proto.lattice import CRUSHING_LOAD_MIN_N, ROBOT_MASS_KG, SNAP_FIT_FRESH_N
from proto.messages import Array, Cells, Index3, Message, Vec3
from proto.procedures import Procedure

StructureFormat = Literal["lattice", "stablelego", "brickgpt"]
STRUCTURE_FORMATS: Final[tuple[str, ...]] = ("lattice", "stablelego", "brickgpt")
ConnectionModel = Literal["milabot", "lego"]
BlockStatus = Literal["stable", "residual", "snap_over_capacity", "crushing"]


class BlockCells(Message):
    """One block: its id and its cells, (n, 3) integer lattice indices."""

    block_id: str
    cells: Cells
    mass_kg: float | None = Field(default=None, gt=0.0)


class Robot(Message):
    """A robot on the structure: the top cells under each 2x1 foot, (2, 3) each (§3.1.5)."""

    feet: tuple[Cells, Cells]
    com_m: Vec3 | None = Field(default=None, description="centre of mass; None splits 50/50")
    mass_kg: float = Field(default=ROBOT_MASS_KG, gt=0.0)


class Load(Message):
    """A downward point load on the top face of one occupied cell."""

    cell: Index3
    force_n: float = Field(ge=0.0, allow_inf_nan=False)


class SolveSettings(Message):
    t_snap_n: float = Field(default=SNAP_FIT_FRESH_N, gt=0.0, description="T_snap^max (eq. 3.6)")
    c_max_n: float = Field(default=CRUSHING_LOAD_MIN_N, gt=0.0, description="crushing load")
    model: ConnectionModel = "milabot"


class StructureInput(Message):
    """Blocks given directly, or a document in one of the known formats."""

    blocks: list[BlockCells] | None = None
    document: str | None = None
    format: StructureFormat | None = None

    @model_validator(mode="after")
    def _one_source(self) -> Self:
        if (self.blocks is None) == (self.document is None):
            raise ValueError("give exactly one of blocks or document (with its format)")
        if self.document is not None and self.format is None:
            raise ValueError("a document needs its format: lattice, stablelego or brickgpt")
        return self


class AnalyseRequest(Message):
    structure: StructureInput
    robots: list[Robot] = Field(default_factory=list)
    loads: list[Load] = Field(default_factory=list)
    settings: SolveSettings = Field(default_factory=SolveSettings)


class BlockVerdict(Message):
    """One block's verdict; score in [0, 1] (1: fails), the thesis's per-block colour."""

    block_id: str
    status: BlockStatus
    score: float
    residual_n: float
    max_tension_n: float
    compression_n: float
    cells: Cells


class ConnectionUse(Message):
    block_id: str
    other: str | None
    kind: str
    axis: str
    used_n: float
    capacity_n: float
    utilisation: float


class AnalyseReply(Message):
    stable: bool
    failing: list[str]
    blocks: list[BlockVerdict]
    connections: list[ConnectionUse]
    objective: float
    solve_s: float
    build_s: float
    rows: int
    cols: int
    nonzeros: int
    iterations: int
    solver_status: str


class CertifyRequest(Message):
    """Certify every prefix of the build that places the blocks in their given order.

    stances: the robots standing at each step (one list per block, or none at all).
    """

    structure: StructureInput
    stances: list[list[Robot]] = Field(default_factory=list)
    settings: SolveSettings = Field(default_factory=SolveSettings)


class StepVerdict(Message):
    step: int
    block_id: str
    stable: bool
    failing: list[str]
    solve_s: float
    warm: bool


class CertifyReply(Message):
    all_stand: bool
    first_failing_step: int | None
    first_failing: list[BlockVerdict]
    steps: list[StepVerdict]
    total_s: float
    cold_fallbacks: int


class LoadMapRequest(Message):
    """A state's robot-load map; with ``cells``, only those of its walkable top cells (a stance
    check needs the cells under the feet it checks, not the whole top)."""

    structure: StructureInput
    settings: SolveSettings = Field(default_factory=SolveSettings)
    cells: Cells | None = None


class LoadMapReply(Message):
    """Largest admissible point load per walkable top cell: cells (n, 3), max_load_n (n,)."""

    cells: Cells
    max_load_n: Array
    solve_s: float


class FeRequest(Message):
    """One assembly state for the FE cross-check (§3.1.1): the structure as one bonded solid
    under self-weight and the robots' feet, meshed ``refine``^3 hexahedra a cell."""

    structure: StructureInput
    robots: list[Robot] = Field(default_factory=list)
    refine: int = Field(default=1, ge=1, le=4, description="hexahedra per cell edge")


class FeBlock(Message):
    """One block's largest displacement magnitude, metres."""

    block_id: str
    max_displacement_m: float


class FeReply(Message):
    """The displacement field and the peak stress against the bearing strength (Table A.1).

    nodes_m, displacement_m: (n, 3) node positions and displacements, lattice metres (cell
    (0, 0, 0)'s min corner at the origin, z up). No verdict per block: the force balance
    (``analyse``) is the oracle; ``within_bearing`` is the continuum's own criterion."""

    max_displacement_m: float
    max_displacement_at_m: Vec3
    peak_von_mises_pa: float
    peak_von_mises_at_m: Vec3
    bearing_strength_pa: float
    within_bearing: bool
    blocks: list[FeBlock]
    nodes_m: Array
    displacement_m: Array
    applied_load_n: float
    n_elements: int
    n_dofs: int
    solve_s: float


SERVICE: Final[str] = "stability"

ANALYSE: Final = Procedure(SERVICE, "analyse", AnalyseRequest, AnalyseReply)
CERTIFY: Final = Procedure(SERVICE, "certify", CertifyRequest, CertifyReply)
LOAD_MAP: Final = Procedure(SERVICE, "load_map", LoadMapRequest, LoadMapReply)
FE: Final = Procedure(SERVICE, "fe", FeRequest, FeReply)
