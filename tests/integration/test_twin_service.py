"""The twin as a real process on loopback: `fk`, `ik`, `catalog` and `path` over Zenoh."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from deploy.cli import main as cli_main
from deploy.site import Site
from proto import codec, keys
from proto.client import connect
from proto.errors import RemoteError
from proto.messages import BlockPlacement
from proto.twin import (
    CYCLE,
    FK,
    IK,
    PLACE,
    ROBOT_TOPIC,
    CycleRequest,
    FkRequest,
    FootState,
    IkRequest,
    PlaceRequest,
    RobotEvent,
    StanceState,
)
from tests.support import free_port

pytestmark = pytest.mark.integration

SITE = "twin"


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Site]:
    with Site(
        name=SITE,
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        services=["voxeliser", "twin"],
        log_dir=tmp_path_factory.mktemp("logs"),
        data_dir=tmp_path_factory.mktemp("data"),
    ) as running:
        yield running


def test_ik_of_a_lattice_target_then_fk_returns_it(site: Site) -> None:
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        solved = client.call(IK, IkRequest(target_voxel=(2.0, 0.0, 1.0), heading_rad=0.0))
        assert solved.success and solved.error_m < 1e-4
        pose = client.call(FK, FkRequest(joint_angles_rad=solved.joint_angles_rad))
    assert np.allclose(pose.foot_b_voxel, (2.0, 0.0, 1.0), atol=1e-3)


def test_a_bad_ik_request_is_a_structured_error_and_the_service_stays_up(site: Site) -> None:
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        with pytest.raises(RemoteError) as both:
            client.call(IK, IkRequest(target_voxel=(1.0, 0, 0), base_T_foot_b=np.eye(4)))
        assert both.value.error.code == "bad_request"
        far = client.call(IK, IkRequest(target_voxel=(20.0, 0.0, 0.0)))
        assert not far.success and far.reason
        assert client.call(FK, FkRequest(joint_angles_rad=[0.0] * 5)).foot_b_voxel is not None


def test_catalog_compiles_validates_and_caches_its_clips(
    site: Site, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--site", SITE, "--connect", site.endpoint, "--json"]
    assert cli_main(["twin", "catalog", *common]) == 0
    first = json.loads(capsys.readouterr().out)
    assert len(first["actions"]) == 62 and first["family_counts"]["walk"] == 4
    assert len(first["placement_families"]) == 21
    assert first["clips"] > 0 and first["clips_failed"] == 0
    v = first["validation"]
    assert v["runs"] > 0 and v["runs_passed"] == v["runs"]
    assert v["worst_error_mm"] <= 5.0 and v["branch_jumps"] == 0


def test_path_on_the_floor_and_a_picture(
    site: Site, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--site", SITE, "--connect", site.endpoint, "--json"]
    argv = ["twin", "path", "--start", "2,2", "--goal", "10,2", "--out", str(tmp_path), *common]
    assert cli_main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["status"] == "found" and len(result["steps"]) >= 4
    assert Path(result["files"]["picture"]).stat().st_size > 1000


def test_build_job_places_a_cube_and_publishes_robot_states(
    site: Site, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`build` is a job: the 4^3 cube of Fig. 6.9 by one robot, its timeline played on the
    robots' event key while another tool listens."""
    seen: list[RobotEvent] = []
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        key = keys.evt_any(SITE, "twin", ROBOT_TOPIC)
        sub = client.session.declare_subscriber(
            key, lambda s: seen.append(codec.decode(s.payload.to_bytes(), RobotEvent))
        )
        try:
            common = ["--site", SITE, "--connect", site.endpoint, "--json"]
            argv = ["twin", "build", "--cube", "4", "--out", str(tmp_path), *common]
            assert cli_main(argv) == 0
            result = json.loads(capsys.readouterr().out)
            deadline = time.monotonic() + 10
            while len(seen) < result["events"] and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            sub.undeclare()
    assert result["placements_done"] == result["blocks"] == 16 and not result["failed"]
    assert result["sim_time_s"] > 0 and result["total_moves"] >= 16
    assert len(seen) == result["events"]
    assert [e.time_s for e in seen] == sorted(e.time_s for e in seen)
    assert Path(result["files"]["picture"]).stat().st_size > 1000


def test_place_one_block_on_the_floor_and_refuse_an_occupied_seat(site: Site) -> None:
    start = StanceState(
        feet=[
            FootState(i=0, j=2, h_half_voxels=0, yaw_quarter_turns=0),
            FootState(i=1, j=2, h_half_voxels=0, yaw_quarter_turns=0),
        ],
        heading_quarter_turns=0,
        moving=0,
    )
    block = BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(6, 2, 0))
    empty = np.zeros((0, 3), dtype=np.int32)
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        placed = client.call(PLACE, PlaceRequest(cells=empty, start=start, block=block))
        taken = np.array([[6, 2, 0], [7, 2, 0], [6, 3, 0], [7, 3, 0]], dtype=np.int32)
        refused = client.call(PLACE, PlaceRequest(cells=taken, start=start, block=block))
    assert placed.status == "placed" and placed.family is not None
    assert {tuple(c) for c in placed.landing_cells.tolist()} == {tuple(c) for c in taken.tolist()}
    assert refused.status == "infeasible" and "occupied" in refused.reason


def test_a_cycle_walks_out_places_and_comes_home_around_another_robot(site: Site) -> None:
    """``cycle``: pickup, the carried walk, the gesture and the walk home to the start, with a
    second robot standing in the way as an obstacle; a chain is refused with its members."""
    start = StanceState(
        feet=[
            FootState(i=0, j=2, h_half_voxels=0, yaw_quarter_turns=0),
            FootState(i=1, j=2, h_half_voxels=0, yaw_quarter_turns=0),
        ],
        heading_quarter_turns=0,
        moving=0,
    )
    other = StanceState(
        feet=[
            FootState(i=3, j=2, h_half_voxels=0, yaw_quarter_turns=0),
            FootState(i=4, j=2, h_half_voxels=0, yaw_quarter_turns=0),
        ],
        heading_quarter_turns=0,
        moving=0,
    )
    block = BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(6, 2, 0))
    empty = np.zeros((0, 3), dtype=np.int32)
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        free = client.call(CYCLE, CycleRequest(cells=empty, start=start, block=block))
        blocked = client.call(
            CYCLE, CycleRequest(cells=empty, robots=[other], start=start, block=block)
        )
        with pytest.raises(RemoteError, match="chain"):
            chain = BlockPlacement(block="2x8x2-o2-y-chain", yaw_quarter_turns=0, anchor=(6, 2, 0))
            client.call(CYCLE, CycleRequest(cells=empty, start=start, block=chain))
    for reply in (free, blocked):
        assert reply.status == "planned", reply.reason
        kinds = [st.kind for st in reply.steps]
        assert kinds[0] == "pickup" and "place" in kinds and kinds.count("place") == 1
        assert reply.steps[-1].stance.feet[0].i in (0, 1)  # home on the start's stripes
        assert {tuple(c) for c in reply.landed_cells.tolist()} == {
            (6, 2, 0), (7, 2, 0), (6, 3, 0), (7, 3, 0)
        }  # fmt: skip
        assert reply.moves == len(reply.steps)
        assert reply.duration_s == pytest.approx(sum(st.duration_s for st in reply.steps))
    taken = {(3, 2), (4, 2), (3, 3), (4, 3)}  # the other robot's stripes
    crossed = [
        {(c[0], c[1]) for f in st.stance.feet for c in f.stripe_cells()} for st in free.steps
    ]
    assert any(cells & taken for cells in crossed)  # alone, it walks where the other stands
    for st in blocked.steps:  # with the other there, it never steps on its stripes
        assert not {(c[0], c[1]) for f in st.stance.feet for c in f.stripe_cells()} & taken
