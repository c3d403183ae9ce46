"""Long work through real Zenoh sessions on loopback: submit, progress, stored results, restart.

The job procedure is defined here: ``count`` sums 0..n-1, reporting progress at each step.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import zenoh
from pydantic import Field

from deploy.site import Site
from proto import codec, keys
from proto.bus import BusConfig, ServiceRuntime, session_scope
from proto.client import Client
from proto.errors import RemoteError, ServiceError, ServiceUnavailable
from proto.jobs import ProgressSink
from proto.messages import Empty, ErrorReply, JobQuery, Message, Progress
from proto.procedures import JobProcedure, info, job_result, job_status

pytestmark = pytest.mark.integration

SITE = "jobs"
SERVICE = "counter"


class CountRequest(Message):
    n: int = Field(ge=0)
    fail_at: int | None = None
    crash_at: int | None = None


class CountResult(Message):
    total: int


class Refused(ServiceError):
    code = "refused"


COUNT = JobProcedure(SERVICE, "count", CountRequest, CountResult)


class Counter:
    """The work, with a per-request run count so tests see what ran again."""

    def __init__(self, step_s: float) -> None:
        self.step_s = step_s
        self.runs: dict[int, int] = {}
        self.started = threading.Event()

    def __call__(self, request: CountRequest, sink: ProgressSink) -> CountResult:
        self.runs[request.n] = self.runs.get(request.n, 0) + 1
        self.started.set()
        total = 0
        for i in range(request.n):
            sink("count", i / max(1, request.n), f"{i} of {request.n}")
            if i == request.fail_at:
                raise Refused(f"will not count past {i}", field="fail_at")
            if i == request.crash_at:
                raise RuntimeError("a bug in the work")
            total += i
            time.sleep(self.step_s)
        return CountResult(total=total)


def _until_reachable(client: Client, service: str) -> None:
    """A queryable declared a moment ago reaches the router shortly after: ask until it does."""
    deadline = time.monotonic() + 5
    while True:
        try:
            client.call(info(service), Empty(), timeout_s=1)
            return
        except ServiceUnavailable:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


@contextmanager
def running(
    endpoint: str, client: Client, data_dir: Path, counter: Counter, max_pending_jobs: int = 64
) -> Iterator[ServiceRuntime]:
    runtime = ServiceRuntime(
        SERVICE,
        SITE,
        BusConfig(connect=(endpoint,)),
        data_dir=data_dir,
        max_pending_jobs=max_pending_jobs,
    )
    runtime.serve_job(COUNT, counter)
    ready = threading.Event()
    thread = threading.Thread(target=runtime.run, kwargs={"ready": ready.set})
    thread.start()
    try:
        assert ready.wait(10), "service did not start"
        _until_reachable(client, SERVICE)
        yield runtime
    finally:
        runtime.stop()
        thread.join(10)
        assert not thread.is_alive(), "service did not stop"


@pytest.fixture
def client(router_endpoint: str) -> Iterator[Client]:
    with session_scope(BusConfig(connect=(router_endpoint,))) as session:
        yield Client(session, SITE, timeout_s=5.0)


def _sample(runtime: ServiceRuntime, name: str, **labels: str) -> float:
    value = runtime.metrics.registry.get_sample_value(name, {"service": SERVICE, **labels})
    return value or 0.0


def _get_result_key(client: Client, job_id: str, fmt: codec.WireFormat = codec.MSGPACK) -> object:
    replies = list(
        client.session.get(
            keys.job(SITE, job_id, "result"), encoding=zenoh.Encoding(fmt), timeout=5
        )
    )
    assert len(replies) == 1
    reply = replies[0]
    if reply.ok is not None:
        assert str(reply.ok.key_expr) == keys.job(SITE, job_id, "result")
        return codec.decode(reply.ok.payload.to_bytes(), CountResult, fmt)
    assert reply.err is not None
    return codec.decode(reply.err.payload.to_bytes(), ErrorReply, fmt)


def test_submit_at_once_progress_result_and_store(
    router_endpoint: str, client: Client, tmp_path: Path
) -> None:
    counter = Counter(step_s=0.05)
    with running(router_endpoint, client, tmp_path, counter) as runtime:
        t0 = time.perf_counter()
        submitted = client.submit(COUNT, CountRequest(n=16))
        assert time.perf_counter() - t0 < 0.5, "submit must answer at once"
        assert submitted.job_id.startswith(f"{SERVICE}-")
        assert submitted.state == "queued" and not submitted.from_store
        seen: list[Progress] = []
        result = client.wait(COUNT, submitted.job_id, timeout_s=5, on_progress=seen.append)
        assert result == CountResult(total=sum(range(16)))
        counted = [p for p in seen if p.stage == "count"]
        assert 2 <= len(counted) <= 8, f"progress not rate-limited or missing: {seen}"
        assert [p.fraction_done for p in counted] == sorted(p.fraction_done for p in counted)
        assert all(p.job_id == submitted.job_id for p in seen)

        again = client.submit(COUNT, CountRequest(n=16))
        assert (again.job_id, again.state, again.from_store) == (submitted.job_id, "done", True)
        assert client.run_job(COUNT, CountRequest(n=16), timeout_s=5).total == sum(range(16))
        client.wire_format = codec.JSON  # the same request in JSON is the same job
        assert client.submit(COUNT, CountRequest(n=16)) == again
        client.wire_format = codec.MSGPACK
        assert counter.runs == {16: 1}, "a done job ran again"

        status = client.call(job_status(SERVICE), JobQuery(job_id=submitted.job_id))
        assert (status.state, status.fraction_done, status.procedure) == ("done", 1.0, "count")
        assert _get_result_key(client, submitted.job_id) == result
        assert _get_result_key(client, submitted.job_id, codec.JSON) == result
        assert _sample(runtime, "lt_jobs_total", procedure="count", outcome="done") == 1
        assert _sample(runtime, "lt_job_submits_total", procedure="count", answer="from_store") == 3
        assert _sample(runtime, "lt_jobs_running") == 0
        assert _sample(runtime, "lt_job_duration_seconds_count", procedure="count") == 1
    assert (tmp_path / SERVICE / "jobs.sqlite").is_file()


def test_failing_work_is_a_structured_error_and_the_service_survives(
    router_endpoint: str, client: Client, tmp_path: Path
) -> None:
    counter = Counter(step_s=0.0)
    with running(router_endpoint, client, tmp_path, counter) as runtime:
        with pytest.raises(RemoteError) as refused:
            client.run_job(COUNT, CountRequest(n=5, fail_at=2), timeout_s=5)
        assert refused.value.error.code == "refused"
        assert refused.value.error.field == "fail_at"
        assert refused.value.error.service == SERVICE
        with pytest.raises(RemoteError) as crashed:
            client.run_job(COUNT, CountRequest(n=6, crash_at=1), timeout_s=5)
        assert crashed.value.error.code == "internal"
        assert "a bug in the work" in crashed.value.error.message

        failed_id = client.submit(COUNT, CountRequest(n=5, fail_at=2)).job_id
        with pytest.raises(RemoteError):
            client.wait(COUNT, failed_id, timeout_s=5)
        stored = client.call(job_result(SERVICE), JobQuery(job_id=failed_id))
        assert stored.result is None and stored.error is not None
        assert stored.error.code == "refused"
        key_error = _get_result_key(client, failed_id)
        assert isinstance(key_error, ErrorReply) and key_error.code == "refused"
        assert counter.runs[5] == 2, "a failed job is run again when submitted again"

        assert client.run_job(COUNT, CountRequest(n=4), timeout_s=5).total == 6
        assert _sample(runtime, "lt_jobs_total", procedure="count", outcome="failed") == 3


def test_jobs_past_the_cap_are_refused_and_nothing_accepted_is_lost(
    router_endpoint: str, client: Client, tmp_path: Path
) -> None:
    counter = Counter(step_s=0.05)
    with running(router_endpoint, client, tmp_path, counter, max_pending_jobs=2):
        first = client.submit(COUNT, CountRequest(n=20))
        second = client.submit(COUNT, CountRequest(n=21))  # queued behind the first
        with pytest.raises(RemoteError) as refused:
            client.submit(COUNT, CountRequest(n=22))
        assert refused.value.error.code == "too_many_jobs"
        assert refused.value.error.service == SERVICE
        again = client.submit(COUNT, CountRequest(n=20))  # an accepted job is still answered
        assert again.job_id == first.job_id and again.from_store
        assert client.wait(COUNT, first.job_id, timeout_s=10).total == sum(range(20))
        assert client.wait(COUNT, second.job_id, timeout_s=10).total == sum(range(21))
        # the refused job left nothing in the store, and is accepted once there is room
        assert client.run_job(COUNT, CountRequest(n=22), timeout_s=10).total == sum(range(22))
        assert counter.runs == {20: 1, 21: 1, 22: 1}


def test_unknown_jobs_unfinished_jobs_and_bad_input(
    router_endpoint: str, client: Client, tmp_path: Path
) -> None:
    counter = Counter(step_s=0.05)
    with running(router_endpoint, client, tmp_path, counter):
        unknown = JobQuery(job_id=f"{SERVICE}-0000000000000000")
        for procedure in (job_status(SERVICE), job_result(SERVICE)):
            with pytest.raises(RemoteError) as exc:
                client.call(procedure, unknown)
            assert exc.value.error.code == "unknown_job"
        key_error = _get_result_key(client, unknown.job_id)
        assert isinstance(key_error, ErrorReply) and key_error.code == "unknown_job"

        slow = client.submit(COUNT, CountRequest(n=20))
        assert counter.started.wait(5)
        with pytest.raises(RemoteError) as not_done:
            client.call(job_result(SERVICE), JobQuery(job_id=slow.job_id))
        assert not_done.value.error.code == "job_not_done"

        rpc = keys.rpc(SITE, SERVICE, "job_status")
        for payload in (b"\xc1", codec.encode(ErrorReply(code="x", message="y"))):
            (reply,) = client.session.get(rpc, payload=payload, timeout=5)
            assert reply.err is not None
            assert codec.decode(reply.err.payload.to_bytes(), ErrorReply).code == "bad_request"
        (reply,) = client.session.get(
            keys.rpc(SITE, SERVICE, "count"),
            payload=b'{"n": -1}',
            encoding=zenoh.Encoding(codec.JSON),
            timeout=5,
        )
        assert reply.err is not None
        assert codec.decode(reply.err.payload.to_bytes(), ErrorReply, codec.JSON).field == "n"

        # the service's result queryable answers its own job ids only, and no wildcards
        assert not list(client.session.get(keys.job(SITE, "other-123", "result"), timeout=2))
        assert not list(client.session.get(f"lt/{SITE}/@v1/jobs/**", timeout=2))


def test_restart_serves_finished_results_and_resumes_interrupted_jobs(
    router_endpoint: str, client: Client, tmp_path: Path
) -> None:
    first = Counter(step_s=0.05)
    with running(router_endpoint, client, tmp_path, first):
        done_id = client.submit(COUNT, CountRequest(n=3)).job_id
        assert client.wait(COUNT, done_id, timeout_s=5).total == 3
        first.started.clear()
        slow_id = client.submit(COUNT, CountRequest(n=200)).job_id
        assert first.started.wait(5)
    # the stop unwound the slow job at its next progress report
    second = Counter(step_s=0.0)
    with running(router_endpoint, client, tmp_path, second):
        again = client.submit(COUNT, CountRequest(n=3))
        assert again.from_store and again.job_id == done_id
        assert _get_result_key(client, done_id) == CountResult(total=3)
        status = client.call(job_status(SERVICE), JobQuery(job_id=slow_id))
        assert status.state == "interrupted"
        with pytest.raises(RemoteError) as interrupted:
            client.wait(COUNT, slow_id, timeout_s=5)
        assert interrupted.value.error.code == "job_interrupted"
        resumed = client.submit(COUNT, CountRequest(n=200))
        assert resumed.job_id == slow_id and not resumed.from_store
        assert client.wait(COUNT, slow_id, timeout_s=5).total == sum(range(200))
        assert second.runs == {200: 1}


def test_site_passes_its_data_folder_to_every_service(tmp_path: Path) -> None:
    site = Site(name=SITE, services=["voxeliser"], data_dir=tmp_path / "data")
    argv = site.service_argv("voxeliser")
    assert argv[argv.index("--data-dir") + 1] == str((tmp_path / "data").resolve())
