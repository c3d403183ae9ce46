"""The fleet as a real process on loopback: `scene` and the `build` job, through the twin."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from deploy.cli import main as cli_main
from deploy.site import Site
from proto import codec, keys
from proto.client import connect
from proto.errors import RemoteError
from proto.fleet import (
    BUILD,
    ROBOT_TOPIC,
    SCENE,
    FleetBuildRequest,
    Pose,
    SceneRequest,
    SceneStructure,
    VillageScene,
)
from proto.lattice import GRAVITY_M_PER_S2, ROBOT_MASS_KG
from proto.messages import BlockPlacement
from proto.planner import PLAN, PlanRequest
from proto.stability import (
    ANALYSE,
    AnalyseRequest,
    BlockCells,
    Load,
    SolveSettings,
    StructureInput,
)
from proto.twin import RobotEvent
from proto.voxeliser import VOXELISE, VoxeliseRequest
from tests.support import free_port

pytestmark = pytest.mark.integration

SITE = "fleet"

WALL = [  # the search planner's 8x2x2 wall
    BlockPlacement(block="2x4", yaw_quarter_turns=1, anchor=(0, 0, 0)),
    BlockPlacement(block="2x4x2-o2-y", yaw_quarter_turns=1, anchor=(2, 0, 0)),
    BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(0, 0, 1)),
    BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(6, 0, 1)),
]


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Site]:
    with Site(
        name=SITE,
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        services=["voxeliser", "stability", "planner", "twin", "fleet"],
        log_dir=tmp_path_factory.mktemp("logs"),
        data_dir=tmp_path_factory.mktemp("data"),
    ) as running:
        yield running


def village() -> VillageScene:
    wall = SceneStructure(
        id="wall", name="wall", blocks=WALL, robots=2,
        poses=[Pose(), Pose(offset_cells=(0, 8), yaw_quarter_turns=2)],
    )  # fmt: skip
    return VillageScene(name="two-walls", structures=[wall])


def test_scene_lays_out_and_refuses_a_crowded_one(site: Site) -> None:
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        reply = client.call(SCENE, SceneRequest(scene=village()))
        crowded = village().model_copy(
            update={"structures": [SceneStructure(id="w", name="w", blocks=WALL,
                                                  poses=[Pose(), Pose(offset_cells=(0, 3))])]}
        )  # fmt: skip
        with pytest.raises(RemoteError, match="bad_scene"):
            client.call(SCENE, SceneRequest(scene=crowded))
        again = client.call(SCENE, SceneRequest(scene=village()))  # still up
    assert [s.copy_id for s in reply.structures] == ["wall-1", "wall-2"]
    assert reply.robots == ["wall-1:0", "wall-1:1", "wall-2:0", "wall-2:1"] and again == reply


def test_build_job_builds_both_copies_and_plays_the_timeline(site: Site) -> None:
    seen: list[RobotEvent] = []
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        sub = client.session.declare_subscriber(
            keys.evt_any(SITE, "fleet", ROBOT_TOPIC),
            lambda s: seen.append(codec.decode(s.payload.to_bytes(), RobotEvent)),
        )
        try:
            reply = client.run_job(BUILD, FleetBuildRequest(scene=village()), timeout_s=300)
            deadline = time.monotonic() + 10
            while len(seen) < len(reply.events) and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            sub.undeclare()
    assert [(s.copy_id, s.placed, s.failed) for s in reply.structures] == [
        ("wall-1", 4, []), ("wall-2", 4, [])
    ]  # fmt: skip
    assert reply.placements == 8 and reply.sim_time_s > 0 and not reply.events_omitted
    assert len(seen) == len(reply.events) and {e.robot for e in seen} == {0, 1, 2, 3}
    placed = [tuple(c) for e in reply.events if e.kind == "place" for c in e.cells.tolist()]
    assert len(placed) == len(set(placed)) == 64


def test_fleet_build_from_the_command_line_plans_a_structure_and_draws_it(
    site: Site, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--site", SITE, "--connect", site.endpoint, "--json"]
    argv = ["fleet", "build", "--structure", "cantilever-half", "--robots", "2", "--out",
            str(tmp_path), *common]  # fmt: skip
    assert cli_main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    (s,) = result["structures"]
    assert s["placed"] >= 1 and s["placed"] + len(s["failed"]) >= s["placements_planned"]
    assert result["robots"] == ["cantilever-half:0", "cantilever-half:1"]
    assert Path(result["files"]["picture"]).stat().st_size > 1000
    assert cli_main(["fleet", "build", *common]) == 1  # neither a scene nor a structure


def test_stances_the_stability_service_rejects_are_planned_around(site: Site) -> None:
    """With a weak snap-fit (T_snap 2 N) some stance on the cantilever's arm would not stand:
    the fleet rejects it and plans again. Every stance of the played timeline stands, by an
    exact solve of the structure as built at that moment with the robot's feet as loads."""
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=120) as client:
        voxels = client.call(VOXELISE, VoxeliseRequest(structure="cantilever-half"))
        plan = client.run_job(
            PLAN,
            PlanRequest(target=voxels.grid, name="cantilever-half", strategy="search"),
            timeout_s=300,
        )
        entry = SceneStructure(id="c", name="cantilever", blocks=plan.structure.blocks, robots=2)
        scene = VillageScene(name="weak", structures=[entry])
        weak = FleetBuildRequest(scene=scene, t_snap_n=2.0, play=False)
        reply = client.run_job(BUILD, weak, timeout_s=300)
        unchecked = client.run_job(
            BUILD, weak.model_copy(update={"check_stances": False}), timeout_s=300
        )
        assert reply.stance_rejections >= 1 and unchecked.stance_rejections == 0
        settings = SolveSettings(t_snap_n=2.0)
        blocks: list[BlockCells] = []
        checked = 0
        for e in sorted(reply.events, key=lambda e: e.time_s):
            if e.kind == "place":
                blocks.append(BlockCells(block_id=str(len(blocks)), cells=e.cells))
            built = {tuple(c) for b in blocks for c in b.cells.tolist()}
            loads = [
                Load(cell=(i, j, k - 1), force_n=ROBOT_MASS_KG * GRAVITY_M_PER_S2 / 4)
                for f in e.stance.feet
                for i, j, k in f.stripe_cells()
                if (i, j, k - 1) in built
            ]
            if not loads:
                continue
            request = AnalyseRequest(
                structure=StructureInput(blocks=blocks), loads=loads, settings=settings
            )
            assert client.call(ANALYSE, request).stable, f"{e.robot} at {e.time_s} s"
            checked += 1
    assert checked > 10
