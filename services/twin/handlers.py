"""The twin's procedures as plain functions; ``service.py`` wires them to the bus."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from proto.catalog import BlockNameError, placement_cells
from proto.catalog import block as catalog_block
from proto.errors import ServiceError
from proto.lattice import PITCH_M
from proto.messages import BlockPlacement, Empty
from proto.skins import volume_cells
from proto.twin import (
    ActionInfo,
    BuildReply,
    BuildRequest,
    CatalogReply,
    ClipValidation,
    CycleReply,
    CycleRequest,
    CycleStep,
    FkReply,
    FkRequest,
    FootState,
    IkReply,
    IkRequest,
    MacroMissing,
    MacroPoses,
    MacrosReply,
    MacrosRequest,
    PathReply,
    PathRequest,
    PathStep,
    PlacementFamilyInfo,
    PlaceReply,
    PlaceRequest,
    RobotEvent,
    StanceState,
)
from services.twin.build import BuildSettings, body_slabs, build_structure, plan_cycle
from services.twin.clip_validation import ValidationReport
from services.twin.clips import ClipLibrary
from services.twin.families import FAMILIES
from services.twin.kinematics import fk, flat_pose, ik
from services.twin.locomotion import ACTIONS, BY_NAME, FAMILY_COUNTS
from services.twin.placement import choose_placement
from services.twin.robot import default_robot, model_hash
from services.twin.stagger import cells_of, solid_cube_blocks
from services.twin.stance import CarriedBlock, Goal, plan
from services.twin.world import Foot, Stance, World

ProgressFn = Callable[[str, float, str], None]

MAX_WORLD_CELLS = 200_000
"""Largest world ``path`` takes, occupied cells (a 16^3 patch is 4,096; a village a few 10k)."""


ROBOT_LOCK = threading.Lock()
"""The shared pinocchio model holds mutable data: one solve at a time across handler threads."""


class BadTwinRequestError(ServiceError):
    code = "bad_request"


def handle_fk(request: FkRequest) -> FkReply:
    with ROBOT_LOCK:
        pose = fk(np.asarray(request.joint_angles_rad, dtype=np.float64), default_robot())
    fv, gv = pose.foot_b_voxel, pose.gripper_voxel
    return FkReply(
        base_T_foot_b=pose.base_T_foot_b,
        base_T_gripper=pose.base_T_gripper,
        foot_b_voxel=(float(fv[0]), float(fv[1]), float(fv[2])),
        gripper_voxel=(float(gv[0]), float(gv[1]), float(gv[2])),
    )


def handle_ik(request: IkRequest) -> IkReply:
    if (request.base_T_foot_b is None) == (request.target_voxel is None):
        raise BadTwinRequestError("give one target: base_T_foot_b or target_voxel", "target_voxel")
    if request.base_T_foot_b is not None:
        target = np.asarray(request.base_T_foot_b, dtype=np.float64)
        if target.shape != (4, 4):
            raise BadTwinRequestError("base_T_foot_b must be 4x4", "base_T_foot_b")
    else:
        assert request.target_voxel is not None
        target = flat_pose(np.asarray(request.target_voxel) * PITCH_M, request.heading_rad)
    previous = None if request.previous_rad is None else np.asarray(request.previous_rad)
    t0 = time.perf_counter()
    try:
        with ROBOT_LOCK:
            result = ik(target, q_prev=previous, robot=default_robot())
    except ValueError as exc:
        raise BadTwinRequestError(str(exc), "base_T_foot_b") from exc
    return IkReply(
        joint_angles_rad=[float(v) for v in result.q_rad],
        success=result.success,
        error_m=result.error_m,
        error_rad=result.error_rad,
        iterations=result.iterations,
        seeds_tried=result.seeds_tried,
        reason=result.reason,
        solve_s=time.perf_counter() - t0,
    )


def handle_catalog(_request: Empty, library: ClipLibrary, report: ValidationReport) -> CatalogReply:
    """The catalog, the families, and the compiled library with its validation."""
    return CatalogReply(
        actions=[
            ActionInfo(
                name=a.name,
                family=a.family,
                forward_cells=a.forward_cells,
                lateral_cells=a.lateral_cells,
                rise_half_voxels=a.rise_half,
                turn_quarters=a.turn_quarters,
                cost=a.cost,
                duration_s=a.duration_s,
            )
            for a in ACTIONS
        ],
        family_counts={str(k): v for k, v in FAMILY_COUNTS.items()},
        placement_families=[
            PlacementFamilyInfo(
                name=f.name,
                style=f.style,
                swing_deg=f.swing_deg,
                delta_quarter_turns=f.delta_q,
                rank=f.rank,
                drop_heights_voxels=list(f.drop_heights),
            )
            for f in FAMILIES
        ],
        model_hash=model_hash(),
        clips=len(library.clips),
        clips_failed=len(library.failed),
        failed_clips=[f"{c.action} ({c.payload}, {c.parity}): {c.reason}" for c in library.failed],
        keyframes=library.n_keyframes,
        compile_s=library.compile_s,
        from_cache=library.from_cache,
        validation=ClipValidation(
            runs=report.runs,
            runs_passed=report.runs_passed,
            actions=report.actions,
            clips=report.clips,
            keyframes_checked=report.keyframes_checked,
            worst_error_mm=report.worst_error_mm,
            branch_jumps=report.branch_jumps,
            failures=[str(f) for f in report.failures[:20]],
        ),
    )


def _foot(f: FootState) -> Foot:
    return Foot(f.i, f.j, f.h_half_voxels, f.yaw_quarter_turns)


def _state(s: Stance) -> StanceState:
    return StanceState(
        feet=[
            FootState(i=f.i, j=f.j, h_half_voxels=f.h, yaw_quarter_turns=f.yaw % 4) for f in s.feet
        ],
        heading_quarter_turns=s.heading % 4,
        moving=s.moving,
    )


def _world(cells_wire: np.ndarray) -> World:
    cells = np.asarray(cells_wire, dtype=np.int64).reshape(-1, 3)
    if len(cells) > MAX_WORLD_CELLS:
        raise BadTwinRequestError(
            f"the world has {len(cells)} cells; the twin takes at most {MAX_WORLD_CELLS}", "cells"
        )
    if len(cells) and cells[:, 2].min() < 0:
        raise BadTwinRequestError("cells must have k >= 0 (k = 0 the ground layer)", "cells")
    return World.from_cells((int(i), int(j), int(k)) for i, j, k in cells)


def _stance(s: StanceState) -> Stance:
    return Stance((_foot(s.feet[0]), _foot(s.feet[1])), s.heading_quarter_turns, s.moving)


def handle_place(request: PlaceRequest) -> PlaceReply:
    """Walk and gesture for one block: the first family that validates (§4.5, §4.6)."""
    world = _world(request.cells)
    b = request.block
    try:
        cells = placement_cells(b.block, b.yaw_quarter_turns, b.anchor)
    except BlockNameError as exc:
        raise BadTwinRequestError(str(exc), "block.block") from exc
    with ROBOT_LOCK:
        choice = choose_placement(
            world,
            _stance(request.start),
            cells,
            b.yaw_quarter_turns,
            request.carried_quarter_turns,
            block_name=b.block,
            robot=default_robot(),
        )
    return PlaceReply(
        status=choice.status,
        reason=choice.reason,
        family=None if choice.family is None else choice.family.name,
        stance=None if choice.stance is None else _state(choice.stance),
        drop_height_voxels=choice.drop_height,
        walk=[s.action.name for s in choice.walk],
        n_turns=choice.n_turns,
        placed_quarter_turns=choice.placed_orientation,
        landing_cells=np.asarray(choice.landing_cells, dtype=np.int32).reshape(-1, 3),
        rejected=[
            f"{a.family} drop {a.drop_height} heading {a.heading}: {a.reason}"
            for a in choice.attempts
        ],
        walks_planned=choice.walks_planned,
        seconds=choice.elapsed_s,
    )


def handle_cycle(request: CycleRequest) -> CycleReply:
    """One robot's pickup-walk-place-return cycle (``services.twin.build.plan_cycle``)."""
    t0 = time.perf_counter()
    b = request.block
    try:
        spec = catalog_block(b.block)
        cells = placement_cells(b.block, b.yaw_quarter_turns, b.anchor)
    except BlockNameError as exc:
        raise BadTwinRequestError(str(exc), "block.block") from exc
    if spec.members:
        raise BadTwinRequestError(
            f"{b.block} is a chain: plan one cycle per member "
            f"({', '.join(n for n, _ in spec.members)})",
            "block.block",
        )
    world = _world(request.cells)
    others: set[tuple[int, int, int]] = set()
    for r in request.robots:
        others |= body_slabs(_stance(r))
    if others:
        world = world.with_slabs(blocked=others)
    start = _stance(request.start)
    home = start if request.home is None else _stance(request.home)
    with ROBOT_LOCK:
        planned = plan_cycle(
            world, start, home, b.block, [(int(i), int(j), int(k)) for i, j, k in cells],
            b.yaw_quarter_turns, support=request.support, real_mode=request.real_mode,
        )  # fmt: skip
    empty = np.zeros((0, 3), dtype=np.int32)
    if isinstance(planned, str):
        return CycleReply(
            status="infeasible", reason=planned, family=None, steps=[], landed_cells=empty,
            duration_s=0.0, moves=0, walk_moves=0, stepped_on=False,
            seconds=time.perf_counter() - t0,
        )  # fmt: skip
    return CycleReply(
        status="planned",
        reason="",
        family=planned.family,
        steps=[
            CycleStep(
                kind=st.kind, action=st.action, duration_s=st.duration_s, stance=_state(st.stance)
            )
            for st in planned.steps
        ],
        landed_cells=np.asarray(planned.landed, dtype=np.int32).reshape(-1, 3),
        duration_s=planned.duration_s,
        moves=planned.moves,
        walk_moves=planned.walk_moves,
        stepped_on=planned.stepped_on,
        seconds=time.perf_counter() - t0,
    )


def handle_path(request: PathRequest) -> PathReply:
    world = _world(request.cells)
    start = _stance(request.start)
    goal = Goal(_foot(request.goal), heading=request.goal_heading_quarter_turns)
    result = plan(world, start, goal, carried=CarriedBlock() if request.carrying else None)
    return PathReply(
        status=result.status,
        steps=[PathStep(action=s.action.name, stance=_state(s.stance)) for s in result.path],
        cost=result.cost,
        expanded=result.expanded,
        seconds=result.elapsed_s,
        reason=result.reason,
    )


def build_blocks(request: BuildRequest) -> list[BlockPlacement]:
    """The request's sequence, or its solid cube of 2x2 blocks."""
    if request.cube_edge is not None:
        if request.blocks:
            raise BadTwinRequestError("give blocks or cube_edge, not both", "cube_edge")
        if request.cube_edge % 2:
            raise BadTwinRequestError("a cube of 2x2 blocks needs an even edge", "cube_edge")
        return solid_cube_blocks(request.cube_edge)
    if not request.blocks:
        raise BadTwinRequestError("nothing to build: give blocks or cube_edge", "blocks")
    for k, b in enumerate(request.blocks):
        try:
            placement_cells(b.block, b.yaw_quarter_turns, b.anchor)
        except BlockNameError as exc:
            raise BadTwinRequestError(str(exc), f"blocks.{k}.block") from exc
    return list(request.blocks)


def _check_skin(request: BuildRequest, blocks: list[BlockPlacement]) -> None:
    """Every panel covers cells the structure fills, and no plate lies inside it."""
    if request.skin is None:
        return
    filled = {c for b in blocks for c in cells_of(b)}
    for p, panel in enumerate(request.skin.panels):
        missing = [tuple(c) for c in panel.cells if tuple(c) not in filled]
        if missing:
            raise BadTwinRequestError(
                f"panel {p} covers cells no block fills: {missing}", f"skin.panels.{p}.cells"
            )
        inside = [c for c in volume_cells(panel).tolist() if tuple(c) in filled]
        if inside:
            raise BadTwinRequestError(
                f"panel {p}'s plate lies inside the structure at {inside[0]}: its face is not "
                "exposed",
                f"skin.panels.{p}.face",
            )


def handle_build(request: BuildRequest, progress: ProgressFn) -> BuildReply:
    """Plan and simulate the build (``services.twin.build``); one solve at a time."""
    blocks = build_blocks(request)
    _check_skin(request, blocks)
    progress("build", 0.05, f"{len(blocks)} blocks, {request.robots} robot(s)")
    with ROBOT_LOCK:
        result = build_structure(
            blocks,
            robots=request.robots,
            settings=BuildSettings(order=request.order, real_mode=request.real_mode),
            skin=request.skin,
        )
    progress("build", 0.95, f"{result.placements_done} of {result.placements_planned} placed")
    per_block = [p.moves for p in result.placements if p.block is not None]
    set_s = [-1.0] * (len(request.skin.panels) if request.skin else 0)
    for p, t in result.panels_set:
        set_s[p] = t
    return BuildReply(
        name=request.name,
        blocks=len(blocks),
        placements_planned=result.placements_planned,
        placements_done=result.placements_done,
        supports_placed=result.supports_placed,
        failed=[f"block {f.block} ({f.name}), robot {f.robot}: {f.reason}" for f in result.failed],
        total_moves=result.total_moves,
        moves_per_placement=result.moves_per_placement,
        sim_time_s=result.sim_time_s,
        sim_s_per_placement=result.sim_s_per_placement,
        planning_wall_s=result.planning_wall_s,
        moves_per_block=per_block,
        events=[
            RobotEvent(
                time_s=e.time_s,
                duration_s=e.duration_s,
                robot=e.robot,
                kind=e.kind,
                action=e.action,
                stance=_state(e.stance),
                block=e.block,
                cells=np.asarray(e.cells, dtype=np.int32).reshape(-1, 3),
            )
            for e in result.events
        ],
        panels_set_s=set_s,
        panels_late=[f"panel {p}: {why}" for p, why in result.panels_late],
    )


def handle_macros(
    request: MacrosRequest, library_key: str, library: Callable[[], ClipLibrary]
) -> MacrosReply:
    """The macro table of §5.3.2 from the validated clip library: one macro per passing clip
    (its keyframe poses and its action's move time), every failed clip named with its reason.
    ``library`` compiles (or loads) the library; it is not called when the caller's table is
    still the library's (``known_library_key``)."""
    actions = [a.name for a in ACTIONS]
    if request.known_library_key == library_key:
        return MacrosReply(
            model_hash=model_hash(), library_key=library_key, unchanged=True, actions=actions,
            macros=[], missing=[],
        )  # fmt: skip
    lib = library()
    return MacrosReply(
        model_hash=model_hash(),
        library_key=lib.key,
        unchanged=False,
        actions=actions,
        macros=[
            MacroPoses(
                action=c.action,
                payload=c.payload,
                parity=c.parity,
                entry_split_half=c.entry_split_half,
                duration_s=BY_NAME[c.action].duration_s,
                joint_angles_rad=np.asarray(c.q_rad, dtype=np.float64),
            )
            for c in lib.clips
            if c.ok
        ],
        missing=[
            MacroMissing(
                action=c.action,
                payload=c.payload,
                parity=c.parity,
                entry_split_half=c.entry_split_half,
                reason=c.reason or "failed validation",
            )
            for c in lib.failed
        ],
    )
