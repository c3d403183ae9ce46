"""A secured site on 127.0.0.1: TLS with certificates from `latticetwin certs`, user/password
authentication and the router's access control, checked against the real Zenoh router."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zenoh

from deploy.cli import main as cli_main
from deploy.site import Site
from deploy.sitefile import SiteFile, load_site
from proto import keys
from proto.bus import (
    CREDENTIALS_ENV,
    ROLE_ENV,
    TLS_CA_ENV,
    BusConfig,
    BusSecurity,
    ServiceRuntime,
    open_session,
    session_scope,
)
from proto.client import Client
from proto.jobs import ProgressSink
from proto.messages import Empty, Message
from proto.procedures import JobProcedure
from proto.stability import ANALYSE, AnalyseRequest, BlockCells, StructureInput
from proto.voxeliser import STRUCTURES, VOXELISE, VoxeliseRequest
from tests.support import REPO_ROOT, free_port

pytestmark = pytest.mark.integration

SITE = "secure"


def analyse_cells(cells: np.ndarray) -> AnalyseRequest:
    """Every cell as a one-voxel block."""
    blocks = [BlockCells(block_id=f"v{i}", cells=c[None, :]) for i, c in enumerate(cells)]
    return AnalyseRequest(structure=StructureInput(blocks=blocks))


@dataclass
class Secured:
    site: Site
    file: SiteFile
    path: Path
    certs: Path

    @property
    def endpoint(self) -> str:
        return self.site.endpoint

    def bus(self, role: str | None, password: str | None = None) -> BusConfig:
        ca = self.certs / "ca.pem"
        if role is None:
            security = BusSecurity(ca_certificate=ca)
        elif password is not None:
            security = BusSecurity(ca_certificate=ca, user=role, password=password)
        else:
            security = self.file.client_security(role)
        return BusConfig(connect=(self.endpoint,), connect_timeout_ms=1500, security=security)


def write_secured_site(folder: Path, site: str, address: str, port: int, hosts: dict[str, str],
                       placement: dict[str, str]) -> Path:  # fmt: skip
    """A site file with TLS and authentication whose certificates are made by the CLI."""
    certs = folder / "certs"
    assert cli_main(["certs", "--out", str(certs), "--name", address]) == 0
    lines = [
        "[site]",
        f'name = "{site}"',
        f'data_dir = "{folder / "data"}"',
        "[router]",
        f'host = "{next(h for h, a in hosts.items() if a == address)}"',
        f'listen = ["tls/{address}:{port}"]',
        "[router.tls]",
        f'ca_certificate = "{certs / "ca.pem"}"',
        f'certificate = "{certs / "router.pem"}"',
        f'private_key = "{certs / "router.key"}"',
        "[router.auth]",
        f'credentials_file = "{certs / "credentials.txt"}"',
    ]
    for host, addr in hosts.items():
        lines += [f"[hosts.{host}]", f'address = "{addr}"']
    for service, host in placement.items():
        lines += [f"[services.{service}]", f'host = "{host}"']
    path = folder / "site.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def secured(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Secured]:
    folder = tmp_path_factory.mktemp("secure")
    path = write_secured_site(
        folder,
        SITE,
        "127.0.0.1",
        free_port(),
        {"lo": "127.0.0.1"},
        {"voxeliser": "lo", "stability": "lo"},
    )
    file = load_site(path)
    logs = folder / "logs"
    with Site.from_file(file, path, "lo", log_dir=logs) as site:
        yield Secured(site, file, path, folder / "certs")


def test_client_without_credentials_is_refused(secured: Secured) -> None:
    with pytest.raises(zenoh.ZError):
        open_session(secured.bus(None)).close()
    with pytest.raises(zenoh.ZError):
        open_session(secured.bus("operator", "not-the-password")).close()
    plain = BusConfig(connect=(secured.endpoint,), connect_timeout_ms=1500, security=BusSecurity())
    with pytest.raises(zenoh.ZError):  # no CA: the router's certificate is not trusted
        open_session(plain).close()


def test_client_with_credentials_voxelises_and_analyses(secured: Secured) -> None:
    for role in ("operator", "viewer"):
        with session_scope(secured.bus(role)) as session:
            client = Client(session, SITE, timeout_s=60)
            grid = client.call(VOXELISE, VoxeliseRequest(structure="cantilever-half")).grid
            assert grid.cells.shape[0] > 0
            reply = client.call(ANALYSE, analyse_cells(grid.cells))
            assert len(reply.blocks) == grid.cells.shape[0] and reply.failing  # a cantilever


def test_cli_logs_in_from_the_environment(secured: Secured) -> None:
    env = {
        **os.environ,
        TLS_CA_ENV: str(secured.certs / "ca.pem"),
        CREDENTIALS_ENV: str(secured.certs / "credentials-operator.txt"),
        ROLE_ENV: "operator",
    }
    argv = [sys.executable, "-m", "deploy.cli", "structures", "list", "--site", SITE]
    common = ["--connect", secured.endpoint, "--timeout", "30"]
    run = subprocess.run(
        [*argv, *common], cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=60
    )
    assert run.returncode == 0, run.stderr
    assert "simple-bench" in run.stdout
    del env[CREDENTIALS_ENV], env[ROLE_ENV]
    refused = subprocess.run(
        [*argv, *common], cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=60
    )
    assert refused.returncode == 1
    assert refused.stderr.startswith("latticetwin: error:")


def test_only_fleet_and_twin_publish_robot_commands(secured: Secured) -> None:
    received: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            received.append((str(sample.key_expr), sample.payload.to_bytes()))

    topics = [keys.evt_any(SITE, s, "robots") for s in ("fleet", "twin")]
    with session_scope(secured.bus("service")) as bridge:
        subs = [bridge.declare_subscriber(t, on_sample) for t in topics]
        sessions = {
            r: open_session(secured.bus(r)) for r in ("operator", "service", "fleet", "twin")
        }
        try:
            time.sleep(0.5)
            for role, session in sessions.items():
                for service in ("fleet", "twin"):
                    session.put(keys.evt(SITE, service, "robots", "0"), role.encode())
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                with lock:
                    if len(received) >= 4:
                        break
                time.sleep(0.05)
            time.sleep(0.5)  # what the router would still pass on has arrived by now
        finally:
            for session in sessions.values():
                session.close()
            for sub in subs:
                sub.undeclare()
    senders = sorted({body.decode() for _key, body in received})
    assert senders == ["fleet", "twin"], received
    assert len(received) == 4


class Probe(Message):
    n: int


PROBE_JOB = JobProcedure("evolver", "probe", Probe, Probe)


def test_jobs_under_access_control(secured: Secured) -> None:
    """A job's submit, progress, status and result key all pass the router's rules; a viewer
    cannot reach a job procedure of the contract (the planner's ``plan``), an operator can."""

    def work(request: Probe, sink: ProgressSink) -> Probe:
        sink("count", 0.5, "half")
        return Probe(n=request.n + 1)

    runtime = ServiceRuntime("evolver", SITE, secured.bus("service"), metrics_port=None)
    runtime.data_dir = secured.certs.parent / "data"
    runtime.serve_job(PROBE_JOB, work)
    ready = threading.Event()
    thread = threading.Thread(target=runtime.run, kwargs={"ready": ready.set}, daemon=True)
    thread.start()
    plan_key = keys.rpc(SITE, "planner", "plan")
    try:
        assert ready.wait(30)
        with session_scope(secured.bus("service")) as fake_planner:
            queryable = fake_planner.declare_queryable(
                plan_key, lambda q: q.reply(plan_key, b"accepted"), complete=True
            )
            with session_scope(secured.bus("operator")) as op:
                client = Client(op, SITE, timeout_s=30)
                assert client.run_job(PROBE_JOB, Probe(n=41), timeout_s=30) == Probe(n=42)
                replies = list(op.get(plan_key, payload=b"x", timeout=5))
                assert [r.ok.payload.to_bytes() for r in replies if r.ok] == [b"accepted"]
            with session_scope(secured.bus("viewer")) as viewer:
                assert not list(viewer.get(plan_key, payload=b"x", timeout=5))
                assert Client(viewer, SITE).call(STRUCTURES, Empty()).structures
                # a viewer cannot serve a procedure either
                fake = keys.rpc(SITE, "voxeliser", "fake")
                viewer.declare_queryable(fake, lambda q: q.reply(fake, b"spoof"), complete=True)
                time.sleep(0.3)
                with session_scope(secured.bus("operator")) as op:
                    assert not list(op.get(fake, timeout=2))
            queryable.undeclare()
    finally:
        runtime.stop()
        thread.join(30)
    assert not thread.is_alive()
