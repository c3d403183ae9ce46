"""The stability service as a real process: analyse, certify, load_map and fe through Zenoh."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from deploy.cli import main as cli_main
from deploy.site import Site
from proto import codec
from proto.client import Client, connect
from proto.errors import RemoteError
from proto.messages import BlockPlacement, Structure, VoxelGrid
from proto.stability import (
    ANALYSE,
    CERTIFY,
    FE,
    LOAD_MAP,
    AnalyseRequest,
    BlockCells,
    CertifyRequest,
    FeRequest,
    Load,
    LoadMapRequest,
    Robot,
    SolveSettings,
    StructureInput,
)
from tests.support import free_port

pytestmark = pytest.mark.integration

SITE = "stab"


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Site]:
    logs = tmp_path_factory.mktemp("logs")
    listen = (f"tcp/127.0.0.1:{free_port()}",)
    with Site(
        name=SITE,
        listen=listen,
        services=["stability"],
        log_dir=logs,
        data_dir=tmp_path_factory.mktemp("data"),
    ) as running:
        yield running


@pytest.fixture(scope="module")
def client(site: Site) -> Iterator[Client]:
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=120) as c:
        yield c


def _column(height: int) -> list[BlockCells]:
    """2x2 blocks stacked straight up."""
    base = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    return [BlockCells(block_id=f"c{k}", cells=base + [0, 0, k]) for k in range(height)]


def test_stablelego_structures_get_their_labels(client: Client, shared_dir: Path) -> None:
    peers = shared_dir / "peers" / "stablelego"
    labels = json.loads((peers / "labels.json").read_text())
    for name, entry in labels.items():
        reply = client.call(
            ANALYSE,
            AnalyseRequest(
                structure=StructureInput(document=(peers / name).read_text(), format="stablelego"),
                settings=SolveSettings(model="lego"),
            ),
        )
        assert reply.stable == entry["label"].startswith("stable"), name


def test_lattice_document_and_robot_load(client: Client) -> None:
    structure = Structure(
        name="column",
        grid=VoxelGrid(
            origin_m=(0, 0, 0),
            pitch_m=0.075,
            shape=(2, 4, 3),
            cells=np.zeros((0, 3), dtype=np.int32),
        ),
        blocks=[
            BlockPlacement(block="2x4", yaw_quarter_turns=0, anchor=(0, 0, k)) for k in range(3)
        ],
    )
    document = codec.encode(structure, codec.JSON).decode()
    reply = client.call(
        ANALYSE, AnalyseRequest(structure=StructureInput(document=document, format="lattice"))
    )
    assert reply.stable and len(reply.blocks) == 3 and reply.rows > 0
    loaded = client.call(
        ANALYSE,
        AnalyseRequest(
            structure=StructureInput(document=document, format="lattice"),
            loads=[Load(cell=(0, 0, 2), force_n=44.1)],
        ),
    )
    assert loaded.stable  # straight down a column: pure compression


def test_certify_and_load_map(client: Client) -> None:
    blocks = _column(4)
    certified = client.call(CERTIFY, CertifyRequest(structure=StructureInput(blocks=blocks)))
    assert certified.all_stand and len(certified.steps) == 4
    floating = [*blocks, BlockCells(block_id="float", cells=np.array([[5, 5, 3], [6, 5, 3]]))]
    failed = client.call(CERTIFY, CertifyRequest(structure=StructureInput(blocks=floating)))
    assert not failed.all_stand and failed.first_failing_step == 4
    assert failed.first_failing[0].block_id == "float"
    loads = client.call(LOAD_MAP, LoadMapRequest(structure=StructureInput(blocks=blocks)))
    assert loads.cells.shape[0] == loads.max_load_n.shape[0] == 4
    assert np.all(loads.max_load_n > 0)


def test_fe_cross_check_beside_the_force_balance(client: Client) -> None:
    blocks = _column(3)
    bare = client.call(FE, FeRequest(structure=StructureInput(blocks=blocks)))
    feet = (np.array([[0, 0, 2], [1, 0, 2]]), np.array([[0, 1, 2], [1, 1, 2]]))
    loaded = client.call(
        FE, FeRequest(structure=StructureInput(blocks=blocks), robots=[Robot(feet=feet)])
    )
    # 3 x 4 cells under their own weight and a 44.1 N robot: a column in compression
    assert loaded.applied_load_n == pytest.approx(bare.applied_load_n + 4.5 * 9.8)
    assert 0 < bare.max_displacement_m < loaded.max_displacement_m < 1e-4
    assert loaded.within_bearing and loaded.peak_von_mises_pa < loaded.bearing_strength_pa
    assert [b.block_id for b in loaded.blocks] == ["c0", "c1", "c2"]
    assert loaded.nodes_m.shape == loaded.displacement_m.shape == (4 * 9, 3)
    assert loaded.max_displacement_at_m[2] == pytest.approx(3 * 0.075)  # the column's top
    floating = [*blocks, BlockCells(block_id="float", cells=np.array([[5, 5, 3], [6, 5, 3]]))]
    with pytest.raises(RemoteError) as bad:
        client.call(FE, FeRequest(structure=StructureInput(blocks=floating)))
    assert bad.value.error.code


def test_bad_input_names_the_offending_item(client: Client) -> None:
    overlap = [*_column(2), BlockCells(block_id="dup", cells=np.array([[0, 0, 1]]))]
    with pytest.raises(RemoteError) as bad:
        client.call(ANALYSE, AnalyseRequest(structure=StructureInput(blocks=overlap)))
    assert "dup" in bad.value.error.message
    below = [BlockCells(block_id="deep", cells=np.array([[0, 0, -1]]))]
    with pytest.raises(RemoteError) as outside:
        client.call(ANALYSE, AnalyseRequest(structure=StructureInput(blocks=below)))
    assert "deep" in outside.value.error.message
    with pytest.raises(RemoteError) as unknown:
        client.call(
            ANALYSE,
            AnalyseRequest(
                structure=StructureInput(document="9x9 (0,0,0)\n", format="brickgpt"),
                settings=SolveSettings(model="lego"),
            ),
        )
    assert unknown.value.error.code
    assert client.call(
        ANALYSE, AnalyseRequest(structure=StructureInput(blocks=_column(1)))
    ).stable  # still serving


def test_cli_analyse_reads_stablelego_and_brickgpt(
    site: Site, shared_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--site", SITE, "--connect", site.endpoint, "--json"]
    stair = shared_dir / "peers" / "stablelego" / "stair_20.json"
    assert (
        cli_main(["analyse", str(stair), "--model", "lego", "--out", str(tmp_path), *common]) == 0
    )
    result = json.loads(capsys.readouterr().out)
    assert result["stable"] is False
    assert result["failing"][0]["status"] in ("residual", "snap_over_capacity")
    assert {"block_id", "status", "score"} <= set(result["blocks"][0])
    assert Path(result["files"]["picture"]).stat().st_size > 1000
    bricks = tmp_path / "tower.txt"
    bricks.write_text("2x4 (0,0,0)\n2x4 (0,0,1)\n2x4 (0,0,2)\n")
    assert cli_main(["analyse", str(bricks), "--model", "lego", *common]) == 0
    assert json.loads(capsys.readouterr().out)["stable"] is True
    assert cli_main(["analyse", str(bricks), "--robot", "0,0,2:0,2,2", *common]) == 0
    assert len(json.loads(capsys.readouterr().out)["blocks"]) == 3
