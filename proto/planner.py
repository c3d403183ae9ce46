"""Calls of the planner service: block patterns (§3.2.2)."""

from __future__ import annotations

from typing import Final, Literal

from pydantic import Field

from proto.messages import Array, Message, Structure, VoxelGrid
from proto.procedures import Procedure

PatternStrategy = Literal["greedy", "ilp"]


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
    untileable: Array
    strategy: PatternStrategy
    status: str
    solve_s: float
    mip_gap: float | None
    aligned_joints: int


SERVICE: Final[str] = "planner"

PATTERN: Final = Procedure(SERVICE, "pattern", PatternRequest, PatternReply)
