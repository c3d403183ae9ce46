"""Inputs and answers of the stability oracle (§3.1, Algorithm 2): plain dataclasses, no solver.

An assembly is a list of blocks, each a set of lattice cells; robots stand on top cells with
their two 2x1 feet (§3.1.5). ``analyse`` answers one state, ``certify`` every prefix of a build,
``load_map`` the largest point load each walkable top cell admits.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray

from proto.lattice import (
    CRUSHING_LOAD_MIN_N,
    OBJECTIVE_ALPHA,
    OBJECTIVE_BETA,
    ROBOT_MASS_KG,
    SNAP_FIT_FRESH_N,
)

ConnectionModelName = Literal["milabot", "lego"]
BlockStatus = Literal["stable", "residual", "snap_over_capacity", "crushing"]
"""Why a block is or is not held: ``residual`` means no force assignment balances it at all."""

RESIDUAL_TOL_N: Final[float] = 1e-6
"""A block whose equilibrium residual (newtons, moment rows scaled by the pitch to newtons)
exceeds this is unbalanced. Far below one cell's weight (0.566 N), far above solver noise
(dual simplex returns vertex solutions with exact zeros; barrier leaves ~1e-12)."""

UTILISATION_TOL: Final[float] = 1e-6
"""A connection used above 1 + this of its capacity is over capacity."""


@dataclass(frozen=True)
class Block:
    """One placed block.

    block_id: a name unique within the assembly (a catalog placement's index, a LEGO brick key).
    cells: (n_cells, 3) int64 lattice indices (i, j, k), k = 0 the ground layer.
    mass_kg: the block's mass; ``None`` takes the connection model's mass per cell.
    """

    block_id: str
    cells: NDArray[np.int64]
    mass_kg: float | None = None


@dataclass(frozen=True)
class RobotStance:
    """A robot standing on the structure (§3.1.5, eq. 3.7).

    feet_cells: two (2, 3) int64 arrays, each the top-layer cells under one 2x1 foot; the load
    enters the blocks owning those cells, on their top faces.
    com_m: the robot's centre of mass in lattice metres (cell (0,0,0)'s min corner at the
    origin), or ``None`` for a 50/50 split.
    """

    feet_cells: tuple[NDArray[np.int64], NDArray[np.int64]]
    com_m: tuple[float, float, float] | None = None
    mass_kg: float = ROBOT_MASS_KG


@dataclass(frozen=True)
class PointLoad:
    """An external downward load on the top face of one occupied cell, newtons."""

    cell: tuple[int, int, int]
    force_n: float


@dataclass(frozen=True)
class StabilitySettings:
    """Parameters of one solve; defaults are Appendix A's."""

    t_snap_n: float = SNAP_FIT_FRESH_N
    """Snap-fit capacity T_snap^max per clip pair and axis (eq. 3.6); 8 N for worn parts."""
    c_max_n: float = CRUSHING_LOAD_MIN_N
    """Crushing load through a block (Table A.1, design value)."""
    alpha: float = OBJECTIVE_ALPHA
    """Weight on each block's largest pulling force (Algorithm 2, line 17)."""
    beta: float = OBJECTIVE_BETA
    """Weight on the sum of pulling forces; > 0 is what makes press/pull complementary."""
    model: ConnectionModelName = "milabot"
    """The connection model: the MILAbot voxel (default) or StableLego's LEGO knobs."""


@dataclass(frozen=True)
class BlockVerdict:
    """One block's answer. score in [0, 1]: 1 = fails (Algorithm 2's clamp), else stress."""

    block_id: str
    status: BlockStatus
    score: float
    residual_n: float
    max_tension_n: float
    compression_n: float


@dataclass(frozen=True)
class ConnectionUse:
    """How much of one connection's capacity the solution uses.

    kind: "snap" (clip pair on one axis), "ground", "vertical", "lateral". other: the block on the
    other side, or ``None`` for the ground. used_n / capacity_n = utilisation.
    """

    block_id: str
    other: str | None
    kind: str
    axis: str
    used_n: float
    capacity_n: float

    @property
    def utilisation(self) -> float:
        return self.used_n / self.capacity_n if self.capacity_n > 0 else 0.0


@dataclass(frozen=True)
class LpSize:
    rows: int
    cols: int
    nonzeros: int


@dataclass(frozen=True)
class StabilityReport:
    """The verdict on one assembly state."""

    stable: bool
    blocks: tuple[BlockVerdict, ...]
    connections: tuple[ConnectionUse, ...]
    objective: float
    solve_s: float
    build_s: float
    lp: LpSize
    iterations: int
    solver_status: str

    @property
    def failing(self) -> tuple[BlockVerdict, ...]:
        return tuple(b for b in self.blocks if b.status != "stable")


@dataclass(frozen=True)
class StepVerdict:
    """One prefix of a build: blocks 0..step placed. solve_s: the HiGHS run; update_s: adding
    the block's rows and columns and changing the stance's row bounds; warm: the run started
    from the previous step's basis and succeeded (no cold fallback); iterations: simplex
    iterations of the run that gave the verdict; objective: its LP objective (equal to a cold
    solve's of the same prefix)."""

    step: int
    block_id: str
    stable: bool
    failing: tuple[BlockVerdict, ...]
    solve_s: float
    warm: bool
    update_s: float = 0.0
    iterations: int = 0
    objective: float = 0.0


@dataclass(frozen=True)
class CertifyReport:
    """Every prefix of a build: all stand, or the first failing step, block and cause."""

    all_stand: bool
    first_failing_step: int | None
    first_failing: tuple[BlockVerdict, ...]
    steps: tuple[StepVerdict, ...]
    total_s: float
    cold_fallbacks: int = 0


@dataclass(frozen=True)
class LoadMap:
    """Largest admissible point load per walkable top cell, for one state (§7.2).

    cells: (n, 3) int64 top cells (occupied, nothing above). max_load_n: (n,) float64 newtons.
    """

    cells: NDArray[np.int64]
    max_load_n: NDArray[np.float64]
    solve_s: float
    extra: dict[str, float] = field(default_factory=dict)
