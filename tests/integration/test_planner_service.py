"""voxeliser -> planner -> stability -> evolver as real processes: `pattern`, `supports`,
`plan`, `patches` and `evolve`."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from deploy.cli import main as cli_main
from deploy.site import Site
from proto import codec
from proto.client import connect
from proto.errors import RemoteError
from proto.evolver import EVOLVE, EvolveRequest
from proto.messages import VoxelGrid
from proto.planner import (
    PATCHES,
    PATTERN,
    PLAN,
    SKIN,
    PatchesRequest,
    PatternRequest,
    PlanRequest,
    SkinRequest,
)
from proto.skins import panel_weight_n
from proto.stability import ANALYSE, AnalyseRequest, StructureInput
from proto.voxeliser import VOXELISE, VoxeliseRequest
from tests.support import free_port

pytestmark = pytest.mark.integration

SITE = "plan"


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Site]:
    logs = tmp_path_factory.mktemp("logs")
    listen = (f"tcp/127.0.0.1:{free_port()}",)
    services = ["voxeliser", "planner", "stability", "evolver"]
    with Site(
        name=SITE,
        listen=listen,
        services=services,
        log_dir=logs,
        data_dir=tmp_path_factory.mktemp("data"),
    ) as running:
        yield running


def test_pattern_then_verdict(
    site: Site, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--site", SITE, "--connect", site.endpoint, "--json"]
    assert cli_main(["pattern", "simple-bench", "--strategy", "greedy", *common]) == 0
    greedy = json.loads(capsys.readouterr().out)
    assert (
        cli_main(["pattern", "simple-bench", "--strategy", "ilp", "--out", str(tmp_path), *common])
        == 0
    )
    ilp = json.loads(capsys.readouterr().out)
    assert greedy["n_cells"] == ilp["n_cells"] == 192
    assert greedy["untileable"] == ilp["untileable"] == 0
    assert greedy["unstable_voxels"] > 0 and ilp["unstable_voxels"] == 0
    assert ilp["aligned_joints"] < greedy["aligned_joints"]
    assert Path(ilp["files"]["picture"]).stat().st_size > 1000
    layout = json.loads(Path(ilp["files"]["structure"]).read_text())
    assert len(layout["blocks"]) == ilp["blocks"]


def test_untileable_cells_are_reported(site: Site) -> None:
    ribbon = np.array([[i, 0, 0] for i in range(5)], dtype=np.int32)
    grid = VoxelGrid(origin_m=(0, 0, 0), pitch_m=0.075, shape=(5, 1, 1), cells=ribbon)
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        reply = client.call(PATTERN, PatternRequest(target=grid, strategy="greedy"))
    assert reply.untileable.shape == (5, 3)
    assert not reply.structure.blocks


def test_supports_make_the_greedy_bench_stand(
    site: Site, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--site", SITE, "--connect", site.endpoint, "--json"]
    for mode in ("columns", "tree"):
        assert (
            cli_main(["supports", "simple-bench", "--mode", mode, "--out", str(tmp_path), *common])
            == 0
        )
        result = json.loads(capsys.readouterr().out)
        assert result["failing_before"] > 0
        assert result["stable"] and result["failing_after"] == 0, result
        assert result["support_voxels"] == 4 * result["support_blocks"] > 0
        assert Path(result["files"]["after"]).stat().st_size > 1000


def test_plan_job_search_then_from_store(
    site: Site, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`plan` is a job: a job id at once, progress, a stored result, every prefix certified."""
    common = ["--site", SITE, "--connect", site.endpoint, "--json"]
    argv = ["plan", "cantilever-half", "--strategy", "search", "--out", str(tmp_path), *common]
    assert cli_main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["coverage"] == 1.0
    assert result["unstable_voxels"] == 0
    assert result["buildable"], result
    assert result["patches"] == 1 and result["blocks"] >= 10
    assert Path(result["files"]["picture"]).stat().st_size > 1000
    layout = json.loads(Path(result["files"]["sequence"]).read_text())
    assert len(layout["blocks"]) == result["blocks"]
    # the same request again is answered from the job store
    grid = VoxelGrid(
        origin_m=(0, 0, 0),
        pitch_m=0.075,
        shape=(4, 4, 2),
        cells=np.array([[x, y, z] for x in range(4) for y in range(4) for z in range(2)], np.int32),
    )
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        request = PlanRequest(target=grid, name="box", strategy="search")
        first = client.submit(PLAN, request)
        reply = client.wait(PLAN, first.job_id, timeout_s=120)
        again = client.submit(PLAN, request)
    assert again.job_id == first.job_id and again.from_store
    assert reply.coverage == 1.0 and reply.buildable


def test_plan_job_rl_registers_its_policy(site: Site) -> None:
    grid = VoxelGrid(
        origin_m=(0, 0, 0),
        pitch_m=0.075,
        shape=(4, 4, 2),
        cells=np.array([[x, y, z] for x in range(4) for y in range(4) for z in range(2)], np.int32),
    )
    seen: list[str] = []
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        reply = client.run_job(
            PLAN,
            PlanRequest(target=grid, name="box-rl", strategy="rl", warm_start=False),
            timeout_s=300,
            on_progress=lambda p: seen.append(p.stage),
        )
    assert reply.coverage == 1.0 and reply.buildable
    assert reply.env_steps > 0 and reply.models
    assert "solve" in seen


def test_plan_of_an_untileable_target_is_a_reported_dead_end(site: Site) -> None:
    odd = np.array([[x, y, 0] for x in range(3) for y in range(3)], dtype=np.int32)
    grid = VoxelGrid(origin_m=(0, 0, 0), pitch_m=0.075, shape=(3, 3, 1), cells=odd)
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        reply = client.run_job(PLAN, PlanRequest(target=grid, name="odd"), timeout_s=120)
    assert reply.coverage < 1.0
    assert not reply.buildable and reply.cause == "incomplete"
    assert reply.patches[0].stop == "dead_end"


def _grid(cells: np.ndarray) -> VoxelGrid:
    cells = np.asarray(cells, dtype=np.int32)
    shape = tuple(int(v) + 1 for v in cells.max(axis=0)) if len(cells) else (1, 1, 1)
    return VoxelGrid(origin_m=(0, 0, 0), pitch_m=0.075, shape=shape, cells=cells)


def test_patches_are_the_planners_grid(site: Site) -> None:
    slab = np.array([[x, y, z] for x in range(24) for y in range(4) for z in range(2)])
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        reply = client.call(PATCHES, PatchesRequest(target=_grid(slab)))
    assert len(reply.patches) == 2
    assert sum(p.voxels for p in reply.patches) == len(slab)
    assert all(max(p.extent) <= 16 for p in reply.patches)


def test_skin_of_a_planned_structure_over_the_bus(site: Site) -> None:
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=120) as client:
        voxels = client.call(VOXELISE, VoxeliseRequest(structure="cantilever-half"))
        plan = client.run_job(
            PLAN,
            PlanRequest(target=voxels.grid, name="cantilever-half", strategy="search"),
            timeout_s=300,
        )
        skin = client.call(
            SKIN, SkinRequest(structure=plan.structure, faces=["+x", "-x", "+y", "-y", "+z"])
        )
        n_blocks = len(plan.structure.blocks)
        assert [s.index for s in skin.steps if s.kind == "block"] == list(range(n_blocks))
        panels = [s.index for s in skin.steps if s.kind == "panel"]
        assert sorted(panels) == list(range(len(skin.layout.panels))) and panels
        weight_n = sum(panel_weight_n(p.module) for p in skin.layout.panels)
        assert sum(x.force_n for x in skin.loads) == pytest.approx(weight_n)
        document = codec.encode(plan.structure, codec.JSON).decode()
        structure = StructureInput(document=document, format="lattice")
        bare = client.call(ANALYSE, AnalyseRequest(structure=structure))
        clad = client.call(ANALYSE, AnalyseRequest(structure=structure, loads=skin.loads))
        load_n = sum(v.compression_n for v in clad.blocks) - sum(
            v.compression_n for v in bare.blocks
        )
        assert load_n > 0
        with pytest.raises(RemoteError) as refused:
            client.call(
                SKIN, SkinRequest(structure=plan.structure.model_copy(update={"blocks": []}))
            )
        assert refused.value.error.code == "bad_target"


def test_evolve_grows_a_one_course_cantilever_and_builds_it(
    site: Site, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--site", SITE, "--connect", site.endpoint, "--json"]
    argv = ["evolve", "gen-cantilever-3", "--strategy", "search", "--out", str(tmp_path), *common]
    assert cli_main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["outcome"] == "grown", result
    assert result["coverage"] == 1.0 and result["buildable"] and result["unstable_voxels"] == 0
    assert "overhang" in result["violations"]
    assert result["voxels_raw"] < result["voxels_used"] <= result["voxels_grown"]
    assert not result["probes"][0]["buildable"] and result["probes"][-1]["buildable"]
    assert Path(result["files"]["picture"]).stat().st_size > 1000


def test_evolve_sends_a_buildable_target_on_unchanged(site: Site) -> None:
    box = np.array([[x, y, z] for x in range(4) for y in range(4) for z in range(2)])
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        reply = client.run_job(
            EVOLVE, EvolveRequest(target=_grid(box), name="box", strategy="search"), timeout_s=300
        )
    assert reply.outcome == "as_is" and len(reply.probes) == 1
    assert reply.voxels_raw == reply.voxels_grown == reply.voxels_used == 32
    assert len(reply.scaffold) == 0 and not reply.growth
    assert reply.coverage == 1.0 and reply.buildable


def test_evolve_of_an_empty_target_is_a_structured_error(site: Site) -> None:
    empty = EvolveRequest(target=_grid(np.zeros((0, 3))), name="empty")
    with (
        connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client,
        pytest.raises(RemoteError) as err,
    ):
        client.run_job(EVOLVE, empty, timeout_s=60)
    assert err.value.error.code == "bad_target"
