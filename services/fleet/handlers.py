"""The fleet's procedures as plain functions; ``service.py`` wires them to the bus."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from proto.fleet import (
    MAX_REPLY_EVENTS,
    FleetBuildReply,
    FleetBuildRequest,
    PlacedSummary,
    SceneReply,
    SceneRequest,
    SceneStructure,
    StructureBuild,
    VillageScene,
)
from proto.twin import RobotEvent
from services.fleet.scene import Layout, SceneError, decode_handoff, merge_scene
from services.fleet.simulate import CyclePlanner, FleetResult, OnPlaced, StanceJudge, simulate

ProgressFn = Callable[[str, float, str], None]

MAX_SCENE_PLACEMENTS = 20_000
"""Blocks a build takes at most (the §6.5 target is a 10,000-placement village)."""


def layout_of(request: SceneRequest) -> Layout:
    """The request's scene merged, or its handoff as a one-structure scene; SceneError if it
    gives neither or both, or if either does not check."""
    if (request.scene is None) == (request.handoff is None):
        raise SceneError("give a scene or a handoff, not both or neither", "scene")
    if request.scene is not None:
        scene = request.scene
    else:
        assert request.handoff is not None
        h = decode_handoff(request.handoff)
        entry = SceneStructure(
            id="s0", name=h.name, blocks=list(h.supports) + list(h.blocks), robots=h.robots
        )
        scene = VillageScene(name=h.name, structures=[entry])
    layout = merge_scene(scene)
    if layout.n_placements > MAX_SCENE_PLACEMENTS:
        raise SceneError(
            f"the scene has {layout.n_placements} blocks; a build takes at most "
            f"{MAX_SCENE_PLACEMENTS}",
            "scene",
        )
    return layout


def handle_scene(request: SceneRequest) -> SceneReply:
    layout = layout_of(request)
    return SceneReply(
        name=layout.name,
        structures=[
            PlacedSummary(
                copy_id=s.copy_id,
                structure_id=s.structure_id,
                name=s.name,
                footprint=s.footprint,
                blocks=len(s.blocks),
                cells=len(s.cells),
                robots=list(s.robots),
            )
            for s in layout.structures
        ],
        placements=layout.n_placements,
        robots=list(layout.robots),
    )


def reply_of(layout: Layout, result: FleetResult) -> FleetBuildReply:
    """The wire form of a simulation; robot ids in events index ``robots``."""
    robots = list(layout.robots)
    index = {name: i for i, name in enumerate(robots)}
    events = [
        RobotEvent(
            time_s=e.time_s,
            duration_s=e.duration_s,
            robot=index[e.robot],
            kind=e.kind,
            action=e.action,
            stance=e.stance,
            block=e.block,
            cells=np.asarray(e.cells, dtype=np.int32).reshape(-1, 3),
        )
        for e in result.events[:MAX_REPLY_EVENTS]
    ]
    return FleetBuildReply(
        name=layout.name,
        robots=robots,
        structures=[
            StructureBuild(
                copy_id=s.copy_id,
                placements_planned=s.placements_planned,
                placed=s.placed,
                supports=s.supports,
                moves=s.moves,
                step_on_moves=s.step_on_moves,
                finish_s=s.finish_s,
                elevator_half_steps=s.elevator_half_steps,
                elevator_wait_s=s.elevator_wait_s,
                preplaced=list(s.preplaced),
                reclassified=sorted(s.reclassified),
                handed_on=s.handed_on,
                column_stops=[f"{r} at course {k}: {why}" for r, k, why in s.column_stops],
                failed=[
                    f"{'climb plate' if b is None else f'block {b}'} ({r}): {why}"
                    for b, r, why in s.failed
                ],
            )
            for s in result.structures
        ],
        placements=result.placements,
        moves=sum(s.moves for s in result.structures),
        conflicts=result.conflicts,
        feed_waits=result.feed_waits,
        stance_rejections=result.stance_rejections,
        reassigned=result.reassigned,
        sim_time_s=result.sim_time_s,
        wall_s=result.wall_s,
        cycles_planned=result.cycles_planned,
        events=events,
        events_omitted=max(0, len(result.events) - MAX_REPLY_EVENTS),
    )


def handle_build(
    request: FleetBuildRequest,
    planner: CyclePlanner,
    progress: ProgressFn,
    on_placed: OnPlaced | None = None,
    judge: StanceJudge | None = None,
) -> FleetBuildReply:
    """Lay the scene out and simulate its build, each cycle planned by ``planner`` and, when
    the request asks, each stance checked by ``judge``."""
    layout = layout_of(request)
    for field, names in (("drop_out_s", request.drop_out_s), ("stall_s", request.stall_s)):
        for name in names:
            if name not in layout.robots:
                raise SceneError(f"no robot {name!r} in the scene", field)
    total = max(1, layout.n_placements)
    done = [0]

    def placed(copy_id: str, n: int, planned: int) -> None:
        done[0] += 1
        if done[0] % 10 == 0 or done[0] == total:
            progress("build", done[0] / total, f"{copy_id}: {n} of {planned}")
        if on_placed is not None:
            on_placed(copy_id, n, planned)

    progress("layout", 0.0, f"{len(layout.structures)} structures, {len(layout.robots)} robots")
    result = simulate(
        layout,
        planner,
        drop_s=request.drop_out_s,
        stall_s=request.stall_s,
        real_mode=request.real_mode,
        on_placed=placed,
        sequential=request.sequential,
        judge=judge if request.check_stances else None,
    )
    return reply_of(layout, result)
