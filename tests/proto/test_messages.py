"""Every message type round-trips through msgpack and JSON, and bad payloads are refused."""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest

import proto.bridge
import proto.evolver
import proto.fleet
import proto.planner
import proto.site
import proto.stability
import proto.voxeliser
from proto import codec
from proto.bridge import (
    BridgeEvent,
    BridgeStatus,
    DryRunRequest,
    LinkRequest,
    LinkStatus,
    MacroCommand,
    MacroTableInfo,
    RobotRequest,
    SendReply,
    SendRequest,
)
from proto.errors import DecodeError
from proto.evolver import (
    EvolveReply,
    EvolveRequest,
    GrowthStep,
    PatchGrowth,
    ProbeSummary,
    SupportsReply,
    SupportsRequest,
)
from proto.fleet import (
    ColumnPlacement,
    Feed,
    FleetBuildReply,
    FleetBuildRequest,
    Handoff,
    PlacedSummary,
    Pose,
    SceneReply,
    SceneRequest,
    SceneStructure,
    StructureBuild,
    VillageScene,
)
from proto.messages import (
    BlockPlacement,
    Empty,
    ErrorReply,
    JobQuery,
    JobResult,
    JobStatus,
    JobSubmitted,
    Message,
    Progress,
    ServiceInfo,
    Structure,
    VoxelGrid,
)
from proto.planner import (
    PatchBox,
    PatchesReply,
    PatchesRequest,
    PatchSummary,
    PatternReply,
    PatternRequest,
    PlanReply,
    PlanRequest,
    SkinReply,
    SkinRequest,
    SkinStep,
)
from proto.site import LiveService, SiteStatus
from proto.skins import Panel, SkinLayout
from proto.stability import (
    AnalyseReply,
    AnalyseRequest,
    BlockCells,
    BlockVerdict,
    CertifyReply,
    CertifyRequest,
    ConnectionUse,
    FeBlock,
    FeReply,
    FeRequest,
    Load,
    LoadMapReply,
    LoadMapRequest,
    Robot,
    SolveSettings,
    StepVerdict,
    StructureInput,
)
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
from proto.voxeliser import (
    StructureInfo,
    StructureList,
    StructureMeshReply,
    StructureMeshRequest,
    VoxeliseReply,
    VoxeliseRequest,
)

GRID = VoxelGrid(
    origin_m=(0.1, -0.2, 0.0),
    pitch_m=0.075,
    shape=(4, 3, 2),
    cells=np.array([[0, 0, 0], [3, 2, 1]], dtype=np.int32),
)

CELLS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=np.int64)
FOOT = np.array([[0, 0, 1], [1, 0, 1]], dtype=np.int64)
BLOCKS = StructureInput(blocks=[BlockCells(block_id="b0", cells=CELLS)])
ROBOT = Robot(feet=(FOOT, FOOT + np.array([0, 1, 0])), com_m=(0.075, 0.075, 0.3))
VERDICT = BlockVerdict(
    block_id="b0",
    status="residual",
    score=1.0,
    residual_n=0.2,
    max_tension_n=40.0,
    compression_n=3.0,
    cells=CELLS,
)

PLACED = Structure(
    name="bench",
    grid=GRID,
    blocks=[BlockPlacement(block="2x4", yaw_quarter_turns=1, anchor=(0, 0, 0))],
)

PATCH = PatchSummary(
    patch_id=0,
    offset=(0, 0, 0),
    representative=0,
    mirror="",
    voxels=8,
    coverage=1.0,
    complete=True,
    stop="complete",
    blocks=1,
    env_steps=1024,
    train_s=2.5,
    nodes=0,
    solve_s=2.6,
    conceivable=90_112,
    in_bounds=49_860,
    on_target=12,
    legal_median=3.0,
    legal_p90=5.0,
)

PLAN_REPLY = PlanReply(
    structure=PLACED,
    strategy="rl",
    coverage=1.0,
    unstable_voxels=0,
    buildable=True,
    first_failing_step=None,
    cause=None,
    failing=[],
    voxels_required=8,
    voxels_used=8,
    blocks=1,
    stagger_fraction=0.0,
    patches=[PATCH],
    unique_patches=1,
    symmetry=["x=2"],
    env_steps=1024,
    train_s=2.5,
    plan_s=3.0,
    certify_s=0.1,
    legal_median=3.0,
    legal_p90=5.0,
    models=["bench-abc"],
)
GROWTH = GrowthStep(
    rule="overhang",
    patch_id=0,
    added=np.array([[4, 0, 0]], dtype=np.int32),
    removed=np.zeros((0, 3), dtype=np.int32),
    reason="layer 1: footprint extruded down 1",
)
PROBE = ProbeSummary(
    round=0, buildable=False, coverage=0.75, cause="incomplete", offered_voxels=0, seconds=0.2
)

FOOT = FootState(i=1, j=0, h_half_voxels=0, yaw_quarter_turns=0)
STANCE = StanceState(
    feet=[FOOT, FOOT.model_copy(update={"i": 2})], heading_quarter_turns=0, moving=0
)
ACTION = ActionInfo(
    name="goForward",
    family="walk",
    forward_cells=2,
    lateral_cells=0,
    rise_half_voxels=0,
    turn_quarters=0,
    cost=1.0,
    duration_s=9.0,
)
FAMILY = PlacementFamilyInfo(
    name="side_left", style="side_left", swing_deg=-90.0, delta_quarter_turns=3, rank=0,
    drop_heights_voxels=[0, 1, 2],
)  # fmt: skip
CYCLE_STEP = CycleStep(kind="pickup", action="pickup", duration_s=9.0, stance=STANCE)
ROBOT_EVENT = RobotEvent(
    time_s=9.0, duration_s=9.0, robot=0, kind="place", action="side_left", stance=STANCE,
    block=0, cells=np.array([[0, 0, 0], [1, 0, 0]], dtype=np.int32),
)  # fmt: skip
VALIDATION = ClipValidation(
    runs=8, runs_passed=8, actions=1, clips=2, keyframes_checked=176, worst_error_mm=0.001,
    branch_jumps=0, failures=[],
)  # fmt: skip

MACRO_POSES = MacroPoses(
    action="goForward", payload="empty", parity="a", entry_split_half=0, duration_s=9.0,
    joint_angles_rad=np.zeros((22, 5)),
)  # fmt: skip
MACRO_MISSING = MacroMissing(
    action="turnLeft", payload="carrying", parity="b", entry_split_half=0, reason="ik"
)
MACRO_COMMAND = MacroCommand(action="goForward", payload="carrying", parity="b")
LINK_STATUS = LinkStatus(
    robot="milabot-1", twin_robot=0, url="ws://127.0.0.1:8765", hardware=True, dry_run=False,
    connected=True, paused=False, queue_depth=2, in_flight=1, last_seq=9, last_acked_seq=7,
    counts={"sent": 9, "acked": 7}, no_macro={"pickup": 1}, reconnects=0, last_error="",
    robot_table_tag="cdcdcdcdcdcdcdcd",
)  # fmt: skip
MACRO_TABLE_INFO = MacroTableInfo(
    loaded=True, model_hash="ab" * 32, library_key="cd" * 32, macros=264, actions=62, missing=[],
    from_cache=False,
)  # fmt: skip

SCENE_STRUCTURE = SceneStructure(
    id="bench",
    name="simple bench",
    blocks=[BlockPlacement(block="2x4", yaw_quarter_turns=0, anchor=(0, 0, 0))],
    robots=2,
    feeds=[Feed(robots=[0, 1], capacity=1)],
    poses=[Pose(), Pose(offset_cells=(20, 0), yaw_quarter_turns=2)],
    climb_column="pedestal",
    columns=[ColumnPlacement(robot=1, origin_cells=(0, 0), face="-x")],
)
PLACED_SUMMARY = PlacedSummary(
    copy_id="bench-1",
    structure_id="bench",
    name="simple bench",
    footprint=(0, 0, 1, 3),
    blocks=1,
    cells=8,
    robots=["bench-1:0"],
)
STRUCTURE_BUILD = StructureBuild(
    copy_id="bench-1",
    placements_planned=1,
    placed=1,
    supports=1,
    moves=20,
    step_on_moves=0,
    finish_s=180.0,
    failed=["block 3 (bench-1:0): no family validates from a reachable stance"],
    preplaced=[BlockPlacement(block="2x4x2", yaw_quarter_turns=0, anchor=(-2, 0, 0))],
    reclassified=[0],
    handed_on=2,
    column_stops=["bench-1:1 at course 2: no stance drops its climb plate"],
)
EXAMPLES: dict[type[Message], Message] = {
    PlanRequest: PlanRequest(
        target=GRID,
        name="bench",
        strategy="rl",
        scaffold=np.zeros((0, 3), dtype=np.int32),
        seed=1,
        max_env_steps=2048,
        executor="local",
    ),
    PatchSummary: PATCH,
    PatchesRequest: PatchesRequest(target=GRID, scaffold=np.zeros((0, 3), dtype=np.int32)),
    PatchBox: PatchBox(
        patch_id=0, offset=(0, 0, 0), extent=(4, 2, 1), voxels=8, representative=0, mirror=""
    ),
    PatchesReply: PatchesReply(
        patches=[
            PatchBox(
                patch_id=0,
                offset=(0, 0, 0),
                extent=(4, 2, 1),
                voxels=8,
                representative=0,
                mirror="",
            )
        ],
        unique_patches=1,
        symmetry=["x=2"],
    ),
    PlanReply: PLAN_REPLY,
    FkRequest: FkRequest(joint_angles_rad=[0.0, 0.5, 1.0, 1.6, 0.0]),
    FkReply: FkReply(
        base_T_foot_b=np.eye(4),
        base_T_gripper=np.eye(4),
        foot_b_voxel=(2.0, 0.0, 0.0),
        gripper_voxel=(0.5, 0.0, 0.0),
    ),
    IkRequest: IkRequest(target_voxel=(2.0, 0.0, 0.0), heading_rad=0.0),
    IkReply: IkReply(
        joint_angles_rad=[0.0, 0.5, 1.0, 1.6, 0.0],
        success=True,
        error_m=1e-7,
        error_rad=1e-6,
        iterations=3,
        seeds_tried=1,
        reason=None,
        solve_s=0.0002,
    ),
    ActionInfo: ACTION,
    PlacementFamilyInfo: FAMILY,
    ClipValidation: VALIDATION,
    CatalogReply: CatalogReply(
        actions=[ACTION],
        family_counts={"walk": 4},
        placement_families=[FAMILY],
        model_hash="ab" * 32,
        clips=4,
        clips_failed=0,
        failed_clips=[],
        keyframes=88,
        compile_s=0.5,
        from_cache=False,
        validation=VALIDATION,
    ),
    CycleRequest: CycleRequest(
        cells=np.array([[0, 0, 0]], dtype=np.int32),
        robots=[STANCE],
        start=STANCE,
        block=BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(4, 0, 0)),
        support=False,
        real_mode=True,
    ),
    CycleStep: CYCLE_STEP,
    CycleReply: CycleReply(
        status="planned",
        reason="",
        family="side_left",
        steps=[CYCLE_STEP],
        landed_cells=np.array([[4, 0, 0], [5, 0, 0], [4, 1, 0], [5, 1, 0]], dtype=np.int32),
        duration_s=9.0,
        moves=1,
        walk_moves=0,
        stepped_on=False,
        seconds=0.05,
    ),
    PlaceRequest: PlaceRequest(
        cells=np.zeros((0, 3), dtype=np.int32),
        start=STANCE,
        block=BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(4, 0, 0)),
    ),
    PlaceReply: PlaceReply(
        status="placed",
        reason="side_left validated",
        family="side_left",
        stance=STANCE,
        drop_height_voxels=0,
        walk=["goForward"],
        n_turns=0,
        placed_quarter_turns=0,
        landing_cells=np.array([[4, 0, 0]], dtype=np.int32),
        rejected=[],
        walks_planned=1,
        seconds=0.01,
    ),
    BuildRequest: BuildRequest(
        name="cube",
        cube_edge=4,
        robots=2,
        real_mode=True,
        skin=SkinLayout(
            panels=[
                Panel(module="2x2", face="-y", cells=[(0, 0, 0), (1, 0, 0), (0, 0, 1), (1, 0, 1)])
            ]
        ),
    ),
    RobotEvent: ROBOT_EVENT,
    BuildReply: BuildReply(
        name="cube",
        blocks=16,
        placements_planned=16,
        placements_done=16,
        supports_placed=3,
        failed=[],
        total_moves=364,
        moves_per_placement=22.8,
        sim_time_s=3276.0,
        sim_s_per_placement=204.8,
        planning_wall_s=1.6,
        moves_per_block=[20] * 16,
        events=[ROBOT_EVENT],
        panels_set_s=[540.0],
        panels_late=[],
    ),
    FootState: FOOT,
    StanceState: STANCE,
    PathRequest: PathRequest(
        cells=np.array([[0, 0, 0]], dtype=np.int32), start=STANCE, goal=FOOT, carrying=True
    ),
    PathStep: PathStep(action="goForward", stance=STANCE),
    PathReply: PathReply(
        status="found",
        steps=[PathStep(action="goForward", stance=STANCE)],
        cost=1.0,
        expanded=3,
        seconds=0.001,
        reason="goal reached",
    ),
    EvolveRequest: EvolveRequest(target=GRID, name="deck", strategy="search", seed=2),
    GrowthStep: GROWTH,
    PatchGrowth: PatchGrowth(patch_id=0, offset=(0, 0, 0), voxels=8, added_voxels=4),
    ProbeSummary: PROBE,
    EvolveReply: EvolveReply(
        structure=PLACED,
        coverage=1.0,
        buildable=True,
        unstable_voxels=0,
        voxels_raw=8,
        voxels_grown=12,
        voxels_used=8,
        scaffold_used=0,
        blocks=1,
        scaffold=np.array([[4, 0, 0]], dtype=np.int32),
        violations=["overhang"],
        growth=[GROWTH],
        patches=[PatchGrowth(patch_id=0, offset=(0, 0, 0), voxels=8, added_voxels=4)],
        probes=[PROBE],
        outcome="grown",
        detect_grow_s=0.01,
        probe_s=0.2,
        plan_s=0.3,
        total_s=0.6,
        plan=PLAN_REPLY,
    ),
    SupportsRequest: SupportsRequest(structure=PLACED, mode="columns", t_snap_n=8.0),
    SupportsReply: SupportsReply(
        supports=[BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(4, 0, 0))],
        support_voxels=4,
        structure_voxels=8,
        fraction=0.5,
        iterations=1,
        stable=True,
        failing=[],
        reason="stable",
        seconds=0.1,
    ),
    PatternRequest: PatternRequest(target=GRID, name="bench", strategy="greedy", time_limit_s=5.0),
    PatternReply: PatternReply(
        structure=Structure(
            name="bench",
            grid=GRID,
            blocks=[BlockPlacement(block="2x4", yaw_quarter_turns=1, anchor=(0, 0, 0))],
        ),
        untileable=np.zeros((0, 3), dtype=np.int32),
        strategy="ilp",
        status="Optimal",
        solve_s=0.2,
        mip_gap=0.0,
        aligned_joints=3,
    ),
    BlockCells: BlockCells(block_id="b0", cells=CELLS, mass_kg=0.23),
    Robot: ROBOT,
    Load: Load(cell=(0, 0, 0), force_n=44.1),
    SolveSettings: SolveSettings(t_snap_n=8.0, model="lego"),
    StructureInput: StructureInput(document="2x4 (0,0,0)", format="brickgpt"),
    AnalyseRequest: AnalyseRequest(
        structure=BLOCKS, robots=[ROBOT], loads=[Load(cell=(1, 1, 0), force_n=1.0)]
    ),
    BlockVerdict: VERDICT,
    ConnectionUse: ConnectionUse(
        block_id="b0",
        other=None,
        kind="ground",
        axis="z",
        used_n=2.0,
        capacity_n=40.0,
        utilisation=0.05,
    ),
    AnalyseReply: AnalyseReply(
        stable=False,
        failing=["b0"],
        blocks=[VERDICT],
        connections=[],
        objective=0.2,
        solve_s=0.01,
        build_s=0.001,
        rows=10,
        cols=20,
        nonzeros=50,
        iterations=7,
        solver_status="Optimal",
    ),
    CertifyRequest: CertifyRequest(structure=BLOCKS, stances=[[ROBOT]]),
    StepVerdict: StepVerdict(
        step=0, block_id="b0", stable=True, failing=[], solve_s=0.002, warm=True
    ),
    CertifyReply: CertifyReply(
        all_stand=False,
        first_failing_step=3,
        first_failing=[VERDICT],
        steps=[],
        total_s=0.5,
        cold_fallbacks=0,
    ),
    LoadMapRequest: LoadMapRequest(
        structure=BLOCKS, cells=np.array([[0, 0, 0], [1, 0, 0]], dtype=np.int32)
    ),
    LoadMapReply: LoadMapReply(
        cells=CELLS, max_load_n=np.array([1.0, 2.0, 3.0, np.inf]), solve_s=0.1
    ),
    FeRequest: FeRequest(structure=BLOCKS, robots=[ROBOT], refine=2),
    FeBlock: FeBlock(block_id="b0", max_displacement_m=4.1e-4),
    FeReply: FeReply(
        max_displacement_m=4.1e-4,
        max_displacement_at_m=(0.6, 0.0375, 0.3),
        peak_von_mises_pa=9.4e3,
        peak_von_mises_at_m=(0.0, 0.0, 0.0),
        bearing_strength_pa=4.9e6,
        within_bearing=True,
        blocks=[FeBlock(block_id="b0", max_displacement_m=4.1e-4)],
        nodes_m=np.zeros((8, 3)),
        displacement_m=np.full((8, 3), 1e-5),
        applied_load_n=12.5,
        n_elements=1,
        n_dofs=24,
        solve_s=0.01,
    ),
    SkinRequest: SkinRequest(structure=PLACED, faces=["+x", "+z"], openings=[((0, 0, 0), "-y")]),
    SkinStep: SkinStep(kind="panel", index=0),
    SkinReply: SkinReply(
        layout=SkinLayout(panels=[Panel(module="2x1", face="-y", cells=[(0, 0, 0), (1, 0, 0)])]),
        steps=[SkinStep(kind="block", index=0), SkinStep(kind="panel", index=0)],
        loads=[Load(cell=(0, 0, 0), force_n=0.1)],
        panel_mass_kg=0.04,
    ),
    Panel: Panel(module="2x2", face="+x", cells=[(3, 0, 2), (3, 1, 2), (3, 0, 3), (3, 1, 3)]),
    SkinLayout: SkinLayout(
        panels=[Panel(module="2x1", face="-y", cells=[(0, 0, 0), (1, 0, 0)])],
        bare={"+x": [(2, 0, 0)]},
        openings=1,
    ),
    Empty: Empty(),
    ErrorReply: ErrorReply(code="bad_mesh", message="no faces", field="mesh", service="voxeliser"),
    ServiceInfo: ServiceInfo(
        service="voxeliser",
        instance="h-1",
        pid=7,
        version="0.1.0",
        procedures=["info"],
        metrics_port=None,
        started_unix_s=1.5,
    ),
    JobStatus: JobStatus(
        job_id="j1",
        service="planner",
        state="running",
        fraction_done=0.25,
        created_unix_s=1.0,
        updated_unix_s=2.0,
    ),
    Progress: Progress(job_id="j1", stage="train", fraction_done=1.0, message="done"),
    JobSubmitted: JobSubmitted(job_id="planner-0123456789abcdef", state="queued", from_store=False),
    JobQuery: JobQuery(job_id="planner-0123456789abcdef"),
    JobResult: JobResult(
        status=JobStatus(
            job_id="planner-0123456789abcdef",
            service="planner",
            state="failed",
            fraction_done=0.5,
            message="no faces",
            created_unix_s=1.0,
            updated_unix_s=2.0,
            procedure="train",
            stage="rollout",
            error=ErrorReply(code="bad_mesh", message="no faces", service="planner"),
        ),
        result=b"\x81\xa1a\x01",
        error=ErrorReply(code="bad_mesh", message="no faces", service="planner"),
    ),
    VoxelGrid: GRID,
    BlockPlacement: BlockPlacement(block="2x4x2-o2-y", yaw_quarter_turns=3, anchor=(1, 2, 0)),
    Structure: Structure(
        name="s",
        grid=GRID,
        blocks=[BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(0, 0, 0))],
    ),
    VoxeliseRequest: VoxeliseRequest(mesh=b"\x00\x01\xff", file_type="stl", unit="mm", scale=2.0),
    VoxeliseReply: VoxeliseReply(
        source="mesh",
        grid=GRID,
        n_cells=2,
        n_triangles=12,
        n_bodies=1,
        per_axis_counts=(2, 2, 3),
        disagreement_fraction=0.1,
        warnings=["w"],
        load_s=0.01,
        voxelise_s=0.002,
    ),
    StructureInfo: StructureInfo(
        name="simple-bench", title="Simple bench", voxels_table=192, role="r", description="d"
    ),
    StructureList: StructureList(structures=[]),
    StructureMeshRequest: StructureMeshRequest(name="arche", file_type="obj"),
    StructureMeshReply: StructureMeshReply(
        name="arche", file_type="stl", mesh=b"\x00" * 84, n_triangles=0
    ),
    MacrosRequest: MacrosRequest(known_library_key="cd" * 32),
    MacroPoses: MACRO_POSES,
    MacroMissing: MACRO_MISSING,
    MacrosReply: MacrosReply(
        model_hash="ab" * 32,
        library_key="cd" * 32,
        unchanged=False,
        actions=["goForward"],
        macros=[MACRO_POSES],
        missing=[MACRO_MISSING],
    ),
    MacroCommand: MACRO_COMMAND,
    LinkRequest: LinkRequest(
        robot="milabot-1",
        url="ws://127.0.0.1:8765",
        token="t",
        hardware=True,
        twin_robot=0,
        calibration_zero_rad=[0.0, 0.1, 0.0, 0.0, 0.0],
    ),
    RobotRequest: RobotRequest(robot="milabot-1"),
    DryRunRequest: DryRunRequest(robot="milabot-1", on=False),
    SendRequest: SendRequest(robot="milabot-1", macro=MACRO_COMMAND),
    SendReply: SendReply(robot="milabot-1", seq=3, outcome="sent", reason="queued"),
    LinkStatus: LINK_STATUS,
    MacroTableInfo: MACRO_TABLE_INFO,
    BridgeStatus: BridgeStatus(robots=[LINK_STATUS], macro_table=MACRO_TABLE_INFO),
    BridgeEvent: BridgeEvent(
        robot="milabot-1",
        kind="acked",
        seq=3,
        action="goForward",
        detail="done",
        latency_s=0.01,
        source_time_s=18.0,
        time_unix_s=1.8e9,
    ),
    Handoff: Handoff(
        name="wall",
        catalog=["2x4"],
        pitch_m=0.075,
        cells=np.array([[i, j, 0] for i in range(4) for j in range(2)], dtype=np.int32),
        blocks=[BlockPlacement(block="2x4", yaw_quarter_turns=1, anchor=(0, 0, 0))],
        robots=2,
        certified=True,
    ),
    Pose: Pose(offset_cells=(10, 0), yaw_quarter_turns=1),
    Feed: Feed(robots=[0, 1], capacity=1),
    SceneStructure: SCENE_STRUCTURE,
    ColumnPlacement: ColumnPlacement(robot=0, origin_cells=(4, -2), face="+y"),
    VillageScene: VillageScene(name="village", structures=[SCENE_STRUCTURE]),
    SceneRequest: SceneRequest(scene=VillageScene(name="village", structures=[SCENE_STRUCTURE])),
    PlacedSummary: PLACED_SUMMARY,
    SceneReply: SceneReply(
        name="village", structures=[PLACED_SUMMARY], placements=1, robots=["bench-1:0"]
    ),
    FleetBuildRequest: FleetBuildRequest(
        scene=VillageScene(name="village", structures=[SCENE_STRUCTURE]),
        real_mode=True,
        drop_out_s={"bench-1:1": 600.0},
        play=False,
    ),
    StructureBuild: STRUCTURE_BUILD,
    FleetBuildReply: FleetBuildReply(
        name="village",
        robots=["bench-1:0", "bench-1:1"],
        structures=[STRUCTURE_BUILD],
        placements=1,
        moves=20,
        conflicts=2,
        feed_waits=1,
        stance_rejections=1,
        reassigned=0,
        sim_time_s=180.0,
        wall_s=0.5,
        cycles_planned=2,
        events=[ROBOT_EVENT],
        events_omitted=0,
    ),
    LiveService: LiveService(service="voxeliser", instance="h-1"),
    SiteStatus: SiteStatus(
        site="local",
        router=["tcp/127.0.0.1:7447"],
        services=[LiveService(service="voxeliser", instance="h-1")],
        expected=["voxeliser"],
    ),
}


def _all_message_types() -> set[type[Message]]:
    found: set[type[Message]] = set()
    todo = list(Message.__subclasses__())
    while todo:
        cls = todo.pop()
        found.add(cls)
        todo.extend(cls.__subclasses__())
    return {c for c in found if c.__module__.startswith("proto.")}


def test_every_message_type_has_an_example() -> None:
    assert proto.site and proto.voxeliser and proto.planner and proto.evolver  # registered
    assert proto.bridge and proto.fleet
    assert _all_message_types() <= set(EXAMPLES), "add an example for each new message type"


@pytest.mark.parametrize("fmt", [codec.MSGPACK, codec.JSON])
@pytest.mark.parametrize(
    "cls", sorted(EXAMPLES, key=lambda c: c.__name__), ids=lambda c: c.__name__
)
def test_round_trip(cls: type[Message], fmt: codec.WireFormat) -> None:
    message = EXAMPLES[cls]
    data = codec.encode(message, fmt)
    back = codec.decode(data, cls, fmt)
    assert back == message
    assert back.schema_version == 1
    assert codec.encode(back, fmt) == data


def test_arrays_keep_dtype_and_shape() -> None:
    back = codec.decode(codec.encode(GRID), VoxelGrid)
    assert back.cells.dtype == np.int32
    assert back.cells.shape == (2, 3)


@pytest.mark.parametrize(
    ("payload", "field"),
    [
        ({"schema_version": 2}, "schema_version"),
        ({"structure": "a", "mesh": b"x", "file_type": "stl"}, None),
        ({"structure": "a", "colour": "red"}, "colour"),
        ({"mesh": b"x"}, None),
        ({"structure": "a", "scale": -1.0}, "scale"),
    ],
)
def test_bad_requests_are_refused_with_the_field(
    payload: dict[str, object], field: str | None
) -> None:
    import msgpack

    with pytest.raises(DecodeError) as exc:
        codec.decode(msgpack.packb(payload), VoxeliseRequest)
    if field:
        assert exc.value.error.field == field
    if field == "schema_version":
        assert exc.value.error.code == "schema_version"


def test_structure_input_needs_one_source() -> None:
    import msgpack

    for payload in ({}, {"document": "x"}, {"document": "x", "format": "brickgpt", "blocks": []}):
        with pytest.raises(DecodeError):
            codec.decode(msgpack.packb(payload), StructureInput)
    with pytest.raises(DecodeError) as nan:
        codec.decode(msgpack.packb({"cell": [0, 0, 0], "force_n": float("nan")}), Load)
    assert nan.value.error.field == "force_n"


def test_corrupt_arrays_are_refused() -> None:
    raw = GRID.model_dump(mode="python")
    raw["cells"]["data"] = raw["cells"]["data"][:-1]
    import msgpack

    with pytest.raises(DecodeError):
        codec.decode(msgpack.packb(raw), VoxelGrid)
    with pytest.raises(DecodeError):
        codec.decode(b"\xc1", VoxelGrid)
    with pytest.raises(DecodeError):
        codec.decode(b"[1, 2]", VoxelGrid, codec.JSON)


def test_json_arrays_take_both_base64_alphabets() -> None:
    """pydantic writes URL-safe base64; tools such as z_get users often send the standard one."""
    eye = np.eye(4)
    raw = eye.astype("<f8").tobytes()
    for encode in (base64.urlsafe_b64encode, base64.b64encode):
        body = json.dumps(
            {
                "schema_version": 1,
                "base_T_foot_b": {
                    "dtype": "float64",
                    "shape": [4, 4],
                    "data": encode(raw).decode(),
                },
                "base_T_gripper": {
                    "dtype": "float64",
                    "shape": [4, 4],
                    "data": encode(raw).decode(),
                },
                "foot_b_voxel": [0, 0, 0],
                "gripper_voxel": [0, 0, 0],
            }
        ).encode()
        reply = codec.decode(body, FkReply, codec.JSON)
        assert np.array_equal(reply.base_T_foot_b, eye)
