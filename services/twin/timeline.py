"""The build's record (§4.6, §6.5): the timeline of events on one simulated clock, each placement
with what its cycle cost, the blocks that failed, and the figures of Fig. 6.9.

A *move* is one event: a pickup, a locomotion action (switchLeg included: it is a catalog
action with its own 9.0 s), a placement gesture, a step-on action or a return action.

Pure module: no zenoh, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from services.twin.stagger import Cell
from services.twin.world import Stance

EventKind = Literal["pickup", "walk", "place", "support", "step_on", "return"]
"""What an event is: the pickup, a carried walk action, the placement gesture (of a structure
block or a climb plate), a step-on action, or a return action."""


@dataclass(frozen=True)
class Event:
    """One entry of the timeline."""

    time_s: float
    """Simulated start, seconds from the start of the build."""
    duration_s: float
    robot: int
    kind: EventKind
    action: str
    """The catalog action (walk, step_on, return), else the gesture's or family's name."""
    stance: Stance
    """The robot's stance after the event."""
    block: int | None
    """Index into the supplied sequence; None for a climb plate."""
    cells: tuple[Cell, ...] = ()
    """Cells the event fills (place and support only)."""


@dataclass(frozen=True)
class Placement:
    """One block or climb plate placed, with what its cycle cost."""

    block: int | None
    """Index into the supplied sequence; None for a climb plate."""
    name: str
    robot: int
    family: str
    cells: tuple[Cell, ...]
    moves: int
    """Every move of the cycle: pickup, walk, place, step-on and return."""
    walk_moves: int
    return_moves: int
    """Moves after the gesture: the step-on and the walk home."""
    stepped_on: bool
    start_s: float
    end_s: float


@dataclass(frozen=True)
class FailedBlock:
    """A block the executor could not place, and why."""

    block: int | None
    """Index into the supplied sequence; None for a climb plate."""
    name: str
    robot: int
    reason: str


@dataclass(frozen=True)
class BuildResult:
    """The answer of ``build_structure``."""

    events: tuple[Event, ...]
    placements: tuple[Placement, ...]
    """Structure blocks and climb plates, in the order placed."""
    failed: tuple[FailedBlock, ...]
    order: tuple[int, ...]
    """The sequence's indices in the order executed (after the stagger pass); a chain's index
    once per member."""
    start_stances: tuple[Stance, ...]
    """Each robot's stance at time 0 (on its stock pad)."""
    total_moves: int
    placements_done: int
    """Structure placements made (a chain's members one each; climb plates not counted)."""
    supports_placed: int
    sim_time_s: float
    planning_wall_s: float
    """Wall-clock seconds the whole build took to plan."""
    moves_per_placement: float = field(default=0.0)
    sim_s_per_placement: float = field(default=0.0)
    placements_planned: int = field(default=0)
    """Structure placements the sequence asks for: its blocks, a chain counting its members."""
    panels_set: tuple[tuple[int, float], ...] = field(default=())
    """Skin panels set in the world (index in the layout, simulated time), in the order set."""
    panels_late: tuple[tuple[int, str], ...] = field(default=())
    """Wall panels the build never reached (index, why): walled in, or their volume taken."""
