"""Calls of the evolver service: support material (§3.2.1)."""

from __future__ import annotations

from typing import Final, Literal

from pydantic import Field

from proto.lattice import SNAP_FIT_FRESH_N
from proto.messages import BlockPlacement, Message, Structure
from proto.procedures import Procedure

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


SERVICE: Final[str] = "evolver"

SUPPORTS: Final = Procedure(SERVICE, "supports", SupportsRequest, SupportsReply)
