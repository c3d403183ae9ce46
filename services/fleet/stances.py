"""Stance checks through the stability service (§7.2-7.3): does the structure carry the robot?

A stance on the structure puts the robot's weight on the top faces of the cells under its feet
(half of ``ROBOT_MASS_KG`` per foot, a quarter per cell of a 2x1 foot; a foot on the ground puts
its share on the ground). The climb columns are blocks of the state like the structure's own:
a pre-placed pedestal and every climb plate carry the robot standing on the column top, so a
stance there is checked, with the column standing on the ground beside or inside the structure
(``services.fleet.column``). The stability service's load map gives each
walkable top cell's largest admissible point load P_k, and by its convexity rule a load F with
sum F_k / P_k <= 1 is admissible (``services/stability/loadmap.py``): the stance stands. Where
the rule does not decide (the sum above 1), the exact force balance with those loads answers.
The map is asked only on the cells the checks load (one limit-load solve per cell; a large
state's whole top is hundreds) and kept, growing, while the state lasts. Every other robot
standing on the structure while the stance is held adds its own feet's loads to the same check
(the convexity rule holds for any set of loads, and the exact solve takes them all).

Pure module: the service passes the two queries in (``stability_service_judge``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from proto.lattice import GRAVITY_M_PER_S2, ROBOT_MASS_KG
from proto.stability import (
    AnalyseReply,
    AnalyseRequest,
    BlockCells,
    Load,
    LoadMapReply,
    LoadMapRequest,
    SolveSettings,
    StructureInput,
)
from proto.twin import StanceState
from services.fleet.simulate import Cell, StanceJudge

LoadMapFn = Callable[
    [Sequence[tuple[str, tuple[Cell, ...]]], Sequence[Cell]],
    tuple[NDArray[np.int64], NDArray[np.float64]],
]
"""The load map of a state on the given cells: (cells (n, 3), max_load_n (n,)), the walkable
top cells among them (a cell with a block on it admits no point load of its own)."""

StandsFn = Callable[[Sequence[tuple[str, tuple[Cell, ...]]], Sequence[tuple[Cell, float]]], bool]
"""The exact check: does the state stand with these point loads (cell, newtons)?"""

CELLS_PER_FOOT = 2


def foot_loads(stance: StanceState, built: set[Cell]) -> list[tuple[Cell, float]]:
    """The point loads a stance puts on built cells: a quarter of the robot's weight on each
    cell right under a foot's stripe that the structure holds."""
    share_n = ROBOT_MASS_KG * GRAVITY_M_PER_S2 / (2 * CELLS_PER_FOOT)
    loads: list[tuple[Cell, float]] = []
    for foot in stance.feet:
        for i, j, k in foot.stripe_cells():
            under = (i, j, k - 1)
            if under in built:
                loads.append((under, share_n))
    return loads


def stability_judge(load_map: LoadMapFn, stands: StandsFn) -> tuple[StanceJudge, dict[str, int]]:
    """A ``StanceJudge`` over the two queries, and its counters (``by_map``: decided by the
    load map; ``exact``: exact solves; ``rejected``: stances that do not stand;
    ``mapped_cells``: cells the load map was asked for). The judge takes the state's blocks,
    the stances to check and, per stance, the other robots' stances held on the structure at
    the same time."""
    counts = {"by_map": 0, "exact": 0, "rejected": 0, "mapped_cells": 0}
    state: list[tuple[int, tuple[Cell, ...]]] = []
    limit: dict[Cell, float] = {}
    asked: set[Cell] = set()

    def judge(
        blocks: Sequence[tuple[str, tuple[Cell, ...]]],
        stances: Sequence[StanceState],
        others: Sequence[Sequence[StanceState]] = (),
    ) -> int | None:
        key = (len(blocks), blocks[-1][1])
        if state != [key]:  # one state at a time: the next query is the next state
            state[:] = [key]
            limit.clear()
            asked.clear()
        built = {c for _, cs in blocks for c in cs}
        per_stance: list[list[tuple[Cell, float]]] = []
        for n, stance in enumerate(stances):
            loads = foot_loads(stance, built)
            if loads:
                for other in others[n] if n < len(others) else ():
                    loads += foot_loads(other, built)
            per_stance.append(loads)
        # the map on the cells these checks load, those not asked before in this state
        asked_now = {c for loads in per_stance for c, _ in loads} - asked
        if asked_now:
            cells, max_load = load_map(blocks, sorted(asked_now))
            asked.update(asked_now)
            counts["mapped_cells"] += len(asked_now)
            limit.update(
                ((int(c[0]), int(c[1]), int(c[2])), float(p))
                for c, p in zip(cells, max_load, strict=True)
            )
        for n, loads in enumerate(per_stance):
            if not loads:
                continue
            if (
                all(c in limit for c, _ in loads)
                and sum(f / max(limit[c], 1e-9) for c, f in loads) <= 1.0
            ):
                counts["by_map"] += 1
                continue
            counts["exact"] += 1
            if not stands(blocks, loads):
                counts["rejected"] += 1
                return n
        return None

    return judge, counts


def structure_input(blocks: Sequence[tuple[str, tuple[Cell, ...]]]) -> StructureInput:
    """A structure as the stability service takes it: one ``BlockCells`` per block."""
    return StructureInput(
        blocks=[
            BlockCells(block_id=b, cells=np.asarray(c, dtype=np.int32).reshape(-1, 3))
            for b, c in blocks
        ]
    )


def stability_service_judge(
    load_map: Callable[[LoadMapRequest], LoadMapReply],
    analyse: Callable[[AnalyseRequest], AnalyseReply],
    settings: SolveSettings,
) -> StanceJudge:
    """``stability_judge`` over the stability service's ``load_map`` and ``analyse`` (over the
    bus in the service, its handlers in-process in the bench)."""

    def mapped(
        blocks: Sequence[tuple[str, tuple[Cell, ...]]], cells: Sequence[Cell]
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        wanted = np.asarray(cells, dtype=np.int32).reshape(-1, 3)
        request = LoadMapRequest(structure=structure_input(blocks), settings=settings, cells=wanted)
        reply = load_map(request)
        return np.asarray(reply.cells, dtype=np.int64), np.asarray(
            reply.max_load_n, dtype=np.float64
        )

    def stands(
        blocks: Sequence[tuple[str, tuple[Cell, ...]]], loads: Sequence[tuple[Cell, float]]
    ) -> bool:
        request = AnalyseRequest(
            structure=structure_input(blocks),
            loads=[Load(cell=c, force_n=f) for c, f in loads],
            settings=settings,
        )
        return bool(analyse(request).stable)

    judge, _ = stability_judge(mapped, stands)
    return judge
