"""Faults on a real site on loopback: a service killed mid-job, the router killed mid-job, a
planner pool worker killed mid-patch (issue 12).

Every fault is ``SIGKILL``: nothing gets to clean up, so what survives is what was persisted
(the job stores under the site's data folder) and what the runtime redoes on its own
(supervised restarts, Zenoh reconnection, the planner's patch retry).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import pytest

from deploy.site import Site
from proto.client import Client, connect
from proto.errors import CallTimeout, LatticeTwinError, RemoteError, ServiceUnavailable
from proto.evolver import EVOLVE, EvolveRequest
from proto.fleet import BUILD as FLEET_BUILD
from proto.fleet import FleetBuildRequest, Pose, SceneStructure, VillageScene
from proto.messages import BlockPlacement, Empty, JobQuery, Message, VoxelGrid
from proto.planner import PLAN, PlanReply, PlanRequest
from proto.procedures import JobProcedure, info, job_result, job_status
from proto.twin import BUILD as TWIN_BUILD
from proto.twin import BuildRequest
from proto.voxeliser import VOXELISE, VoxeliseRequest
from tests.support import REPO_ROOT, free_port

pytestmark = pytest.mark.integration

SITE = "faults"
SERVICES = ("voxeliser", "stability", "planner", "twin", "fleet", "evolver")

CALL_TIMEOUT_S = 30.0
"""Per-call timeout of the tests' clients."""

JOB_TIMEOUT_S = 120.0
"""The longest any job here may take (they take 1 to 6 s alone on a 2-core machine)."""

RUNNING_WAIT_S = 30.0
"""How long a submitted job may stay queued before the test gives up on seeing it run."""

RESTART_WAIT_S = 60.0
"""How long a killed service has to come back under the site's supervisor."""

RECONNECT_WAIT_S = 60.0
"""How long clients and services have to find a restarted router."""

HEALTH_INTERVAL_S = 0.25
"""How often the health watcher asks every other service for ``info``."""

HEALTH_TIMEOUT_S = 5.0
"""An ``info`` that takes longer than this is a miss: the service hung."""


def _grid(cells: np.ndarray) -> VoxelGrid:
    cells = np.asarray(cells, dtype=np.int32)
    shape = tuple(int(v) + 1 for v in cells.max(axis=0))
    return VoxelGrid(origin_m=(0, 0, 0), pitch_m=0.075, shape=shape, cells=cells)


def _box(nx: int, ny: int, nz: int) -> np.ndarray:
    return np.array([[x, y, z] for x in range(nx) for y in range(ny) for z in range(nz)])


WALL = [  # the search planner's 8x2x2 wall (tests/integration/test_fleet_service.py)
    BlockPlacement(block="2x4", yaw_quarter_turns=1, anchor=(0, 0, 0)),
    BlockPlacement(block="2x4x2-o2-y", yaw_quarter_turns=1, anchor=(2, 0, 0)),
    BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(0, 0, 1)),
    BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(6, 0, 1)),
]


def _scene(name: str, blocks: list[BlockPlacement]) -> FleetBuildRequest:
    structure = SceneStructure(id=name, name=name, blocks=blocks, robots=2, poses=[Pose()])
    return FleetBuildRequest(scene=VillageScene(name=name, structures=[structure]))


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Site]:
    """Every service with long work and what they call, supervised (restart on death)."""
    with Site(
        name=SITE,
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        services=SERVICES,
        log_dir=tmp_path_factory.mktemp("logs"),
        data_dir=tmp_path_factory.mktemp("data"),
        restart=True,
    ) as running:
        yield running


@pytest.fixture(scope="module")
def client(site: Site) -> Iterator[Client]:
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=CALL_TIMEOUT_S) as c:
        yield c


@dataclass
class Health:
    """``info`` round trips of the services a fault must not touch, asked over and over."""

    services: tuple[str, ...]
    latency_s: dict[str, float] = field(default_factory=dict)
    """The slowest answer of each service."""
    misses: list[str] = field(default_factory=list)
    """``service: error`` of every ``info`` that failed or took over HEALTH_TIMEOUT_S."""
    calls: int = 0


@contextmanager
def watching(endpoint: str, services: tuple[str, ...]) -> Iterator[Health]:
    """Ask each of ``services`` for ``info`` every HEALTH_INTERVAL_S until the block ends."""
    health = Health(services, dict.fromkeys(services, 0.0))
    stop = threading.Event()

    def watch() -> None:
        with connect(site=SITE, endpoint=endpoint, timeout_s=HEALTH_TIMEOUT_S) as c:
            while not stop.wait(HEALTH_INTERVAL_S):
                for service in services:
                    t0 = time.perf_counter()
                    try:
                        c.call(info(service), Empty())
                    except LatticeTwinError as exc:
                        health.misses.append(f"{service}: {type(exc).__name__}: {exc}")
                    health.latency_s[service] = max(
                        health.latency_s[service], time.perf_counter() - t0
                    )
                    health.calls += 1

    thread = threading.Thread(target=watch, name="health", daemon=True)
    thread.start()
    try:
        yield health
    finally:
        stop.set()
        thread.join(HEALTH_TIMEOUT_S * (len(services) + 1))
        assert not thread.is_alive(), "the health watcher hung"


def _wait_running(client: Client, service: str, job_id: str) -> None:
    deadline = time.monotonic() + RUNNING_WAIT_S
    while True:
        state = client.call(job_status(service), JobQuery(job_id=job_id)).state
        if state == "running":
            return
        assert state == "queued", f"{job_id} is {state} before it could be killed"
        assert time.monotonic() < deadline, f"{job_id} never started running"
        time.sleep(0.05)


def _pid(client: Client, service: str, timeout_s: float = CALL_TIMEOUT_S) -> int:
    return client.call(info(service), Empty(), timeout_s=timeout_s).pid


def _wait_new_pid(client: Client, service: str, old_pid: int) -> int:
    """Ask ``info`` until a process other than ``old_pid`` answers."""
    deadline = time.monotonic() + RESTART_WAIT_S
    while time.monotonic() < deadline:
        try:
            pid = _pid(client, service, timeout_s=2)
        except (ServiceUnavailable, CallTimeout):  # down, or starting
            pid = old_pid
        if pid != old_pid:
            return pid
        time.sleep(0.2)
    raise AssertionError(f"{service} did not come back within {RESTART_WAIT_S:g} s")


def _children(pid: int) -> dict[int, int]:
    """Spawned multiprocessing workers of ``pid``: child pid -> CPU time so far (clock ticks)."""
    found: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:  # gone meanwhile
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if int(fields[1]) == pid and b"spawn_main" in cmdline:
            found[int(entry.name)] = int(fields[11]) + int(fields[12])  # utime + stime
    return found


@dataclass(frozen=True)
class JobCase:
    """A service's long work: a quick job to finish before the kill, a slow one to kill."""

    procedure: JobProcedure[Any, Any]
    quick: Callable[[Client], Message]
    slow: Callable[[Client], Message]

    @property
    def service(self) -> str:
        return self.procedure.service


def _cantilever(client: Client) -> VoxelGrid:
    return client.call(VOXELISE, VoxeliseRequest(structure="gen-cantilever-3")).grid


def _planned_blocks(client: Client) -> list[BlockPlacement]:
    """The planner's blocks for an 8x8x4 box: a fleet build of them takes a few seconds."""
    request = PlanRequest(target=_grid(_box(8, 8, 4)), name="box8", certify=False, robots=False)
    return list(client.run_job(PLAN, request, timeout_s=JOB_TIMEOUT_S).structure.blocks)


CASES = {
    "planner": JobCase(
        PLAN,
        lambda _c: PlanRequest(target=_grid(_box(4, 4, 2)), name="box", certify=False),
        # a learner on a small box, trained from scratch: seconds in the pool worker
        lambda _c: PlanRequest(
            target=_grid(_box(4, 4, 2)),
            name="box",
            strategy="rl",
            warm_start=False,
            max_env_steps=2000,
            certify=False,
            robots=False,
        ),
    ),
    "evolver": JobCase(
        EVOLVE,
        lambda _c: EvolveRequest(target=_grid(_box(4, 4, 2)), name="box", strategy="search"),
        lambda c: EvolveRequest(target=_cantilever(c), name="cantilever", strategy="search"),
    ),
    "twin": JobCase(
        TWIN_BUILD,
        lambda _c: BuildRequest(name="cube4", cube_edge=4),
        lambda _c: BuildRequest(name="cube12", cube_edge=12),
    ),
    "fleet": JobCase(
        FLEET_BUILD,
        lambda _c: _scene("wall", WALL),
        lambda c: _scene("box8", _planned_blocks(c)),
    ),
}


ORPHAN_EXIT_S: Final[float] = 10.0
"""How long a pool worker of a killed service may outlive it (it polls its parent twice a
second, then exits)."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0]
    return state != "Z"  # a zombie has exited; only its parent's wait is missing


@pytest.fixture
def orphans() -> Iterator[list[int]]:
    """Pids of pool workers whose service the test killed: each must end by itself within
    ORPHAN_EXIT_S; any left over is killed here and the test fails."""
    pids: list[int] = []
    yield pids
    deadline = time.monotonic() + ORPHAN_EXIT_S
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = [p for p in pids if _alive(p)]
    for pid in left:
        with suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    assert not left, f"pool workers outlived their killed service: {left}"


@pytest.mark.parametrize("name", list(CASES))
def test_killed_mid_job_serves_its_store_and_resumes_the_interrupted_job(
    site: Site, client: Client, orphans: list[int], name: str
) -> None:
    case = CASES[name]
    service, procedure = case.service, case.procedure
    quick, slow = case.quick(client), case.slow(client)
    others = tuple(s for s in SERVICES if s != service)
    with watching(site.endpoint, others) as health:
        done = client.run_job(procedure, quick, timeout_s=JOB_TIMEOUT_S)
        done_id = client.submit(procedure, quick).job_id
        slow_id = client.submit(procedure, slow).job_id
        _wait_running(client, service, slow_id)

        # a caller following the job when its service dies gets an error, not a hang
        followed: list[BaseException] = []

        def follow() -> None:
            try:
                client.wait(procedure, slow_id, timeout_s=JOB_TIMEOUT_S)
            except LatticeTwinError as exc:
                followed.append(exc)

        follower = threading.Thread(target=follow, daemon=True)
        follower.start()
        old_pid = _pid(client, service)
        orphans.extend(_children(old_pid))
        os.kill(old_pid, signal.SIGKILL)
        follower.join(RESTART_WAIT_S)
        assert not follower.is_alive(), "wait hung on a killed service"
        assert len(followed) == 1, "wait returned a result of a killed job"
        assert isinstance(followed[0], ServiceUnavailable | CallTimeout) or (
            isinstance(followed[0], RemoteError) and followed[0].error.code == "job_interrupted"
        ), followed[0]

        _wait_new_pid(client, service, old_pid)
        stored = client.call(job_result(service), JobQuery(job_id=done_id))
        assert stored.status.state == "done" and stored.result is not None
        again = client.submit(procedure, quick)
        assert again.job_id == done_id and again.from_store
        status = client.call(job_status(service), JobQuery(job_id=slow_id))
        assert status.state == "interrupted"
        with pytest.raises(RemoteError) as interrupted:
            client.wait(procedure, slow_id, timeout_s=JOB_TIMEOUT_S)
        assert interrupted.value.error.code == "job_interrupted"

        resumed = client.submit(procedure, slow)
        assert resumed.job_id == slow_id and not resumed.from_store
        result = client.wait(procedure, slow_id, timeout_s=JOB_TIMEOUT_S)
        assert isinstance(result, procedure.result_type)
        assert client.run_job(procedure, quick, timeout_s=JOB_TIMEOUT_S) == done
    assert site.restarts.get(service) == 1
    assert health.calls > 0 and not health.misses, health.misses


# -- the router ---------------------------------------------------------------------------------

ROUTER_SCRIPT = (
    "import sys, time\n"
    "from proto.bus import open_session, router_config\n"
    "session = open_session(router_config([sys.argv[1]]))\n"
    "while True:\n"
    "    time.sleep(1)\n"
)
"""A site router alone in a process of its own, so that it can be killed; it holds no state."""


def _start_router(endpoint: str) -> subprocess.Popen[bytes]:
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    proc = subprocess.Popen(
        [sys.executable, "-c", ROUTER_SCRIPT, endpoint],
        cwd=REPO_ROOT,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + CALL_TIMEOUT_S
    while True:
        assert proc.poll() is None, f"the router exited with code {proc.returncode}"
        try:
            with socket.create_connection((host, int(port)), timeout=0.5):
                return proc
        except OSError:
            assert time.monotonic() < deadline, "the router did not listen"
            time.sleep(0.1)


def _kill(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(CALL_TIMEOUT_S)


@pytest.fixture
def external_router() -> Iterator[tuple[str, list[subprocess.Popen[bytes]]]]:
    """A router process on a fresh loopback port; every router started on it is killed at the
    end (the test appends the ones it starts)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    routers = [_start_router(endpoint)]
    try:
        yield endpoint, routers
    finally:
        for proc in routers:
            _kill(proc)


def _until(what: str, attempt: Callable[[], object]) -> None:
    deadline = time.monotonic() + RECONNECT_WAIT_S
    while True:
        try:
            attempt()
            return
        except (ServiceUnavailable, CallTimeout) as exc:
            if time.monotonic() > deadline:
                raise AssertionError(f"{what} after {RECONNECT_WAIT_S:g} s: {exc}") from exc
            time.sleep(0.2)


def test_router_killed_mid_job_clients_and_services_reconnect_and_the_job_completes(
    external_router: tuple[str, list[subprocess.Popen[bytes]]], tmp_path: Path
) -> None:
    endpoint, routers = external_router
    request = BuildRequest(name="cube12", cube_edge=12)
    with (
        Site(
            name=SITE,
            services=["twin"],
            run_router=False,
            connect=(endpoint,),
            log_dir=tmp_path / "logs",
            data_dir=tmp_path / "data",
        ) as site,
        connect(site=SITE, endpoint=endpoint, timeout_s=CALL_TIMEOUT_S) as client,
    ):
        twin_pid = _pid(client, "twin")
        job_id = client.submit(TWIN_BUILD, request).job_id
        _wait_running(client, "twin", job_id)
        _kill(routers[0])
        with pytest.raises((ServiceUnavailable, CallTimeout)):
            client.call(info("twin"), Empty(), timeout_s=2)
        routers.append(_start_router(endpoint))

        _until("the client and the twin did not find the new router", lambda: _pid(client, "twin"))
        assert _pid(client, "twin") == twin_pid, "the twin restarted instead of reconnecting"
        result = client.wait(TWIN_BUILD, job_id, timeout_s=JOB_TIMEOUT_S)
        assert result.placements_done == result.blocks and not result.failed
        live = [s.service for s in site.status().services]
        assert live == ["twin"], "the twin's liveliness token did not come back"
        with connect(site=SITE, endpoint=endpoint, timeout_s=CALL_TIMEOUT_S) as fresh:
            assert fresh.submit(TWIN_BUILD, request).from_store
        assert all(p.poll() is None for p in site.processes.values())


# -- a pool worker ------------------------------------------------------------------------------


def test_a_pool_worker_killed_mid_patch_has_its_patch_retried(site: Site, client: Client) -> None:
    """The planner trains its one patch in a spawned pool worker; kill -9 that worker while it
    trains, and the executor replaces the broken pool and runs the patch again."""
    request = PlanRequest(
        target=_grid(_box(4, 4, 2)), name="retried", strategy="rl", warm_start=False,
        max_env_steps=2000, seed=7, certify=False, robots=False,
    )  # fmt: skip
    planner_pid = _pid(client, "planner")
    job_id = client.submit(PLAN, request).job_id
    _wait_running(client, "planner", job_id)
    deadline = time.monotonic() + RUNNING_WAIT_S
    while not (workers := _children(planner_pid)):
        assert time.monotonic() < deadline, "the planner started no pool worker"
        time.sleep(0.05)
    time.sleep(1.5)  # into the training: past the worker's imports
    workers = _children(planner_pid)
    busiest = max(workers, key=workers.__getitem__)  # the one training, not an idle one
    os.kill(busiest, signal.SIGKILL)

    reply: PlanReply = client.wait(PLAN, job_id, timeout_s=JOB_TIMEOUT_S)
    assert _pid(client, "planner") == planner_pid, "the planner itself died"
    assert reply.coverage == 1.0
    assert [p.stop for p in reply.patches] != ["failed"] and all(p.complete for p in reply.patches)
    log = (site.log_dir or Path()) / "planner.log"
    retries = [line for line in log.read_text().splitlines() if '"patch_retry"' in line]
    assert len(retries) == 1 and "BrokenProcessPool" in retries[0], retries
