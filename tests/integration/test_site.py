"""The site as real processes on loopback: launcher, voxeliser, metrics, bad input, clean stop."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from prometheus_client.parser import text_string_to_metric_families

from deploy.cli import main as cli_main
from deploy.site import Site, SiteError
from proto import codec, keys
from proto.client import Client, connect
from proto.errors import RemoteError
from proto.messages import Empty, ErrorReply
from proto.procedures import info
from proto.voxeliser import STRUCTURES, VOXELISE, VoxeliseReply, VoxeliseRequest
from tests.support import REPO_ROOT, free_port

pytestmark = pytest.mark.integration

SITE = "it"


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Site]:
    logs = tmp_path_factory.mktemp("logs")
    with Site(
        name=SITE,
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        log_dir=logs,
        data_dir=tmp_path_factory.mktemp("data"),
    ) as running:
        yield running
    for log in logs.iterdir():
        for line in log.read_text().splitlines():
            json.loads(line)  # every log line is one JSON event


@pytest.fixture
def client(site: Site) -> Iterator[Client]:
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as c:
        yield c


def _metric(port: int, name: str, labels: dict[str, str]) -> float:
    body = urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5).read().decode()
    for family in text_string_to_metric_families(body):
        for sample in family.samples:
            if sample.name == name and all(sample.labels.get(k) == v for k, v in labels.items()):
                return float(sample.value)
    return 0.0


def test_voxelise_over_the_bus_and_counted_in_metrics(client: Client, shared_dir: Path) -> None:
    reply = client.call(VOXELISE, VoxeliseRequest(structure="simple-bench"))
    table = {s.name: s.voxels_table for s in client.call(STRUCTURES, Empty()).structures}
    assert abs(reply.n_cells - table["simple-bench"]) <= 0.1 * table["simple-bench"]
    stairs = (shared_dir / "meshes" / "gz_nist_stairs.stl").read_bytes()
    mesh_reply = client.call(VOXELISE, VoxeliseRequest(mesh=stairs, file_type="stl", scale=2.6))
    assert mesh_reply.n_cells == mesh_reply.grid.cells.shape[0] > 1000
    about = client.call(info("voxeliser"), Empty())
    assert about.metrics_port is not None
    ok = {"service": "voxeliser", "procedure": "voxelise", "outcome": "ok"}
    assert _metric(about.metrics_port, "lt_rpc_requests_total", ok) >= 2
    assert _metric(about.metrics_port, "lt_voxeliser_triangles_total", {}) >= 60


def test_malformed_mesh_gets_structured_error_and_service_stays_up(client: Client) -> None:
    with pytest.raises(RemoteError) as bad:
        client.call(VOXELISE, VoxeliseRequest(mesh=b"solid nonsense\x00\x01", file_type="stl"))
    assert bad.value.error.code == "bad_mesh"
    assert bad.value.error.service == "voxeliser"
    with pytest.raises(RemoteError) as unknown:
        client.call(VOXELISE, VoxeliseRequest(structure="no-such-thing"))
    assert unknown.value.error.code == "unknown_structure"
    key = keys.rpc(SITE, "voxeliser", "voxelise")
    replies = list(client.session.get(key, payload=b"\xc1\xc1", timeout=10))
    assert replies and replies[0].err is not None
    assert codec.decode(replies[0].err.payload.to_bytes(), ErrorReply).code == "bad_request"
    assert client.call(VOXELISE, VoxeliseRequest(structure="cantilever-half")).n_cells > 0


def test_json_query_from_another_tool(client: Client) -> None:
    key = keys.rpc(SITE, "voxeliser", "voxelise")
    replies = list(
        client.session.get(
            key,
            payload=b'{"structure": "simple-bench"}',
            encoding=zenoh.Encoding("application/json"),
            timeout=30,
        )
    )
    assert replies and replies[0].ok is not None
    body = json.loads(replies[0].ok.payload.to_bytes())
    assert (
        body["n_cells"]
        == VoxeliseReply.model_validate_json(replies[0].ok.payload.to_bytes()).grid.cells.shape[0]
    )


def test_cli_status_and_voxelise(
    site: Site, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--site", SITE, "--connect", site.endpoint, "--json"]
    assert cli_main(["status", *common]) == 0
    status = json.loads(capsys.readouterr().out)
    assert {s["service"] for s in status["services"]} == set(status["expected"]) >= {"voxeliser"}
    assert cli_main(["voxelise", "simple-bench", *common, "--out", str(tmp_path)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["n_cells"] == len(result["cells"]) > 0
    assert set(result) >= {"n_cells", "origin_m", "shape"}
    assert Path(result["files"]["picture"]).stat().st_size > 1000
    assert cli_main(["voxelise", "missing.stl", *common]) == 1
    assert "no such file" in capsys.readouterr().err


def _cli(*args: str, timeout_s: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "deploy.cli", *args],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


def test_up_detach_then_down_leaves_nothing_behind(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    site = ["--site", "detached"]
    up = _cli(
        "up",
        "--detach",
        *site,
        "--listen",
        endpoint,
        "--logs",
        str(tmp_path),
        "--data-dir",
        str(tmp_path / "data"),
        "--json",
        timeout_s=120,
    )
    assert up.returncode == 0, up.stderr
    launcher = json.loads(up.stdout)["pid"]
    try:
        pids = [launcher, *_service_pids(endpoint)]
        down = _cli("down", *site, "--connect", endpoint)
        assert down.returncode == 0, down.stderr
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and any(_alive(p) for p in pids):
            time.sleep(0.2)
        assert not any(_alive(p) for p in pids), "a process outlived `latticetwin down`"
    finally:
        if _alive(launcher):
            os.killpg(launcher, signal.SIGKILL)
    status = _cli("status", *site, "--connect", endpoint)
    assert status.returncode == 1
    assert status.stderr.startswith("latticetwin: error:")
    assert len(status.stderr.strip().splitlines()) == 1


def _service_pids(endpoint: str) -> list[int]:
    with connect(site="detached", endpoint=endpoint, timeout_s=10) as client:
        return [client.call(info("voxeliser"), Empty()).pid]


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_example_runs_against_the_site(site: Site) -> None:
    example = REPO_ROOT / "examples" / "01_voxelise_over_bus.py"
    run = subprocess.run(
        [sys.executable, str(example), "archway", "--site", SITE, "--connect", site.endpoint],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    assert "archway:" in run.stdout and "stand on the ground" in run.stdout


def test_port_in_use_and_dead_service_are_clear_errors(site: Site, tmp_path: Path) -> None:
    with pytest.raises(SiteError, match="cannot open the router"):
        Site(name="clash", listen=(site.endpoint,)).start()
    broken = Site(
        name="broken",
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        services=["no_such_service"],
        log_dir=tmp_path,
    )
    with pytest.raises(SiteError, match="no_such_service exited"):
        broken.start()
    assert not broken.processes, "a failed start must stop what it started"


def test_api_reference_python_example_runs_against_the_site(site: Site) -> None:
    """The zenoh-python snippet of docs/API.md, pointed at this site, prints the cell count."""
    text = (REPO_ROOT / "docs" / "API.md").read_text()
    snippet = text.split("```python\n", 1)[1].split("```", 1)[0]
    snippet = snippet.replace("tcp/127.0.0.1:7447", site.endpoint).replace(
        "lt/local/", f"lt/{SITE}/"
    )
    run = subprocess.run(
        [sys.executable, "-c", snippet], capture_output=True, text=True, timeout=60, cwd=REPO_ROOT
    )
    assert run.returncode == 0, run.stderr
    assert int(run.stdout.strip()) > 0
