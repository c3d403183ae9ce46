"""Throughput and cost (§6.5.1-6.5.2, eqs. 6.1-6.6, Figure 6.10).

Volume rates in cubic millimetres per minute, prices in US dollars. Eq. 6.1 is the MILAbot's
rate from the volume of one lattice cell, the moves spent per cell placed (``mu``) and the time
per move; eqs. 6.4 and 6.5 are the printers' and the brick layer's rates; eq. 6.6 is how many
MILAbots match a system's rate, and at what fraction of its price. The thesis's figures for
each system are kept here as data; ``ours`` evaluates eq. 6.1 with the moves per cell of our
own simulation, so the comparison of Figure 6.10 can be redrawn from a run.

Pure module: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from proto.lattice import PITCH_M

SECONDS_PER_MINUTE: Final[float] = 60.0

MOVE_S_V2: Final[float] = 9.0
"""Time per move of MILAbot v2, timed on the machine (§6.5.1)."""
MOVES_PER_CELL_V2: Final[float] = 0.525
"""The thesis's moves per cell for v2 (and v1's 8.4 moves per 16-cell block, §6.5.1)."""
UNIT_COST_V2_USD: Final[float] = 1700.0
"""One v2 unit: 1200 USD robot, 500 USD elevator and feed (§6.5.2)."""

CELL_MM_V1: Final[float] = 65.0
MOVE_S_V1: Final[float] = 9.5
UNIT_COST_V1_USD: Final[float] = 1250.0


def cell_rate_mm3_per_min(cell_mm: float, moves_per_cell: float, move_s: float) -> float:
    """Eq. 6.1: V_cell / (mu * t_move), per minute."""
    if cell_mm <= 0 or moves_per_cell <= 0 or move_s <= 0:
        raise ValueError("cell size, moves per cell and move time must be positive")
    return cell_mm**3 / (moves_per_cell * move_s) * SECONDS_PER_MINUTE


def printer_rate_mm3_per_min(nozzle_mm_s: float, width_mm: float, height_mm: float) -> float:
    """Eq. 6.4: nozzle speed times the layer's cross-section, per minute."""
    return nozzle_mm_s * width_mm * height_mm * SECONDS_PER_MINUTE


def brick_rate_mm3_per_min(bricks_per_min: float, brick_mm3: float) -> float:
    """Eq. 6.5: bricks per minute times a brick's volume."""
    return bricks_per_min * brick_mm3


@dataclass(frozen=True)
class System:
    """A construction system of Figure 6.10: its name, volume rate and price."""

    name: str
    rate_mm3_per_min: float
    price_usd: float


def units_to_match(system_rate: float, unit_rate: float) -> int:
    """Eq. 6.6: N = ceil(Q_sys / Q_unit)."""
    return max(1, math.ceil(system_rate / unit_rate - 1e-12))


def cost_ratio(system: System, unit_rate: float, unit_cost_usd: float) -> tuple[int, float]:
    """Eq. 6.6: (N, p_sys / (N c)): how many units match the system and how many times cheaper
    they are."""
    n = units_to_match(system.rate_mm3_per_min, unit_rate)
    return n, system.price_usd / (n * unit_cost_usd)


# The three systems of §6.5.2 by eqs. 6.4 and 6.5. Their prices are the thesis's own
# order-of-magnitude figures, recovered from the cost ratios it reports (N units at R times less:
# p = R * N * 1700 USD): 3 units 78x less, 34 units 15x less, 81 units 43x less.
MAXIPRINTER: Final = System(
    "MaxiPrinter", printer_rate_mm3_per_min(200.0, 30.0, 30.0), 78 * 3 * 1700
)
COBOD: Final = System("COBOD gantry", printer_rate_mm3_per_min(250.0, 40.0, 300.0), 15 * 34 * 1700)
HADRIAN_X: Final = System(
    "Hadrian X", brick_rate_mm3_per_min(6.0, 600.0 * 400.0 * 300.0), 43 * 81 * 1700
)
SYSTEMS: Final[tuple[System, ...]] = (MAXIPRINTER, COBOD, HADRIAN_X)

MILABOT_V1: Final = System(
    "MILAbot v1", cell_rate_mm3_per_min(CELL_MM_V1, MOVES_PER_CELL_V2, MOVE_S_V1), UNIT_COST_V1_USD
)
MILABOT_V2: Final = System(
    "MILAbot v2 (thesis)",
    cell_rate_mm3_per_min(PITCH_M * 1e3, MOVES_PER_CELL_V2, MOVE_S_V2),
    UNIT_COST_V2_USD,
)


def ours(moves_per_cell: float, move_s: float = MOVE_S_V2) -> System:
    """MILAbot v2 at the moves per cell our simulation spent (eq. 6.1, 75 mm cells)."""
    return System(
        "MILAbot v2 (our simulation)",
        cell_rate_mm3_per_min(PITCH_M * 1e3, moves_per_cell, move_s),
        UNIT_COST_V2_USD,
    )
