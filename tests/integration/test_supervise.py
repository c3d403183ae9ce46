"""A supervised site from a site file: kill -9 a service, it comes back, and its job store still
has every result it had finished."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from deploy.site import Site
from deploy.sitefile import load_site
from proto import codec, keys
from proto.client import connect
from proto.messages import Empty, JobQuery, VoxelGrid
from proto.planner import PLAN, PlanReply, PlanRequest
from proto.procedures import info, job_result
from tests.support import free_port

pytestmark = pytest.mark.integration

SITE = "supervised"
RESTART_WAIT_S = 60.0


@pytest.fixture
def site(tmp_path: Path) -> Iterator[Site]:
    path = tmp_path / "site.toml"
    path.write_text(
        "\n".join(
            [
                "[site]",
                f'name = "{SITE}"',
                f'data_dir = "{tmp_path / "data"}"',
                "[router]",
                'host = "here"',
                f'listen = ["tcp/127.0.0.1:{free_port()}"]',
                "[hosts.here]",
                'address = "127.0.0.1"',
                "[services.planner]",
                'host = "here"',
                "",
            ]
        )
    )
    site = Site.from_file(load_site(path), path, "here", log_dir=tmp_path / "logs", restart=True)
    with site:
        yield site


def _box() -> PlanRequest:
    cells = np.array([[x, y, z] for x in range(4) for y in range(4) for z in range(2)], np.int32)
    grid = VoxelGrid(origin_m=(0, 0, 0), pitch_m=0.075, shape=(4, 4, 2), cells=cells)
    return PlanRequest(target=grid, name="box", strategy="search", certify=False, robots=False)


def test_killed_service_comes_back_with_its_finished_results(site: Site) -> None:
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=30) as client:
        submitted = client.submit(PLAN, _box())
        reply = client.wait(PLAN, submitted.job_id, timeout_s=120)
        assert reply.coverage == 1.0
        first_pid = client.call(info("planner"), Empty()).pid
        os.kill(first_pid, signal.SIGKILL)
        deadline = time.monotonic() + RESTART_WAIT_S
        new_pid = None
        while time.monotonic() < deadline:
            try:
                new_pid = client.call(info("planner"), Empty(), timeout_s=2).pid
            except Exception:  # ServiceUnavailable while it is down, CallTimeout while starting
                new_pid = None
            if new_pid is not None and new_pid != first_pid:
                break
            time.sleep(0.2)
        assert new_pid is not None and new_pid != first_pid, "the planner did not come back"
        assert site.restarts == {"planner": 1}
        stored = client.call(job_result("planner"), JobQuery(job_id=submitted.job_id))
        assert stored.status.state == "done" and stored.result is not None
        assert codec.decode(stored.result, PlanReply) == reply
        replies = list(client.session.get(keys.job(SITE, submitted.job_id, "result"), timeout=10))
        assert replies and replies[0].ok is not None
        assert codec.decode(replies[0].ok.payload.to_bytes(), PlanReply) == reply
        again = client.submit(PLAN, _box())
        assert again.job_id == submitted.job_id and again.from_store
    log = (site.log_dir or Path()) / "supervisor.log"
    assert "planner restarted" in log.read_text()
