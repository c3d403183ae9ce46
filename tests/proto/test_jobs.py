"""The job store without the bus: ids, get-or-create, the lifecycle, and a real SQLite file."""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from proto import codec, keys
from proto.jobs import (
    INTERRUPTED_MESSAGE,
    JobInterrupted,
    JobNotDoneError,
    JobPool,
    JobStore,
    RateLimitedSink,
    TooManyJobsError,
    UnknownJobError,
    job_id_for,
    request_hash,
    store_path,
)
from proto.messages import ErrorReply, JobQuery

REQUEST = codec.encode(JobQuery(job_id="x"))
OTHER = codec.encode(JobQuery(job_id="y"))


@pytest.fixture
def store(tmp_path: Path) -> Iterator[JobStore]:
    with JobStore.for_service(tmp_path, "planner") as opened:
        yield opened


def test_job_ids_are_stable_and_key_safe() -> None:
    job_id = job_id_for("planner", "train", REQUEST)
    assert job_id == job_id_for("planner", "train", REQUEST)
    assert job_id.startswith("planner-") and len(job_id) == len("planner-") + 16
    assert keys.chunk(job_id) == job_id
    assert job_id != job_id_for("planner", "train", OTHER)
    assert job_id != job_id_for("planner", "evolve", REQUEST)
    # the procedure name and the request cannot run into each other
    assert request_hash("ab", b"c") != request_hash("a", b"bc")
    # a fixed vector: changing the hash would orphan every stored job
    assert request_hash("train", b"") == (
        "8ec284e467dead9072860855b73f617f6fb8079b5d264d76065ba83acc86bc30"
    )


def test_store_is_one_wal_file_per_service(store: JobStore, tmp_path: Path) -> None:
    assert store.path == store_path(tmp_path, "planner") == tmp_path / "planner" / "jobs.sqlite"
    assert store.path.is_file()
    assert store.journal_mode == "wal"


def test_repeated_submit_maps_to_the_same_job(store: JobStore) -> None:
    first = store.submit("train", REQUEST)
    assert first.run and not first.from_store
    assert first.record.state == "queued"
    assert first.record.job_id == job_id_for("planner", "train", REQUEST)
    again = store.submit("train", REQUEST)
    assert again.record.job_id == first.record.job_id
    assert not again.run and again.from_store
    assert store.submit("train", OTHER).record.job_id != first.record.job_id


def test_lifecycle_done_then_answered_from_store(store: JobStore) -> None:
    job_id = store.submit("train", REQUEST).record.job_id
    with pytest.raises(JobNotDoneError):
        store.result(job_id)
    store.mark_running(job_id)
    store.mark_progress(job_id, "rollout", 0.5, "half")
    status = store.status(job_id)
    assert (status.state, status.stage, status.fraction_done, status.message) == (
        "running",
        "rollout",
        0.5,
        "half",
    )
    store.mark_done(job_id, b"result")
    assert store.result(job_id) == b"result"
    assert store.status(job_id).fraction_done == 1.0
    again = store.submit("train", REQUEST)
    assert again.from_store and again.record.state == "done"


def test_failed_jobs_keep_their_error_and_rerun(store: JobStore) -> None:
    job_id = store.submit("train", REQUEST).record.job_id
    store.mark_running(job_id)
    error = ErrorReply(code="bad_mesh", message="no faces", field="mesh", service="planner")
    store.mark_failed(job_id, error)
    status = store.status(job_id)
    assert status.state == "failed" and status.error == error
    rerun = store.submit("train", REQUEST)
    assert rerun.run and rerun.record.state == "queued" and rerun.record.error is None
    assert rerun.record.attempts == 1


def test_unknown_jobs(store: JobStore) -> None:
    with pytest.raises(UnknownJobError):
        store.status("planner-0000000000000000")
    with pytest.raises(UnknownJobError):
        store.result("planner-0000000000000000")
    assert store.get("planner-0000000000000000") is None


def test_reopen_marks_unfinished_interrupted_and_keeps_results(tmp_path: Path) -> None:
    with JobStore.for_service(tmp_path, "planner") as first:
        done = first.submit("train", REQUEST).record.job_id
        first.mark_running(done)
        first.mark_done(done, b"\x01\x02")
        running = first.submit("train", OTHER).record.job_id
        first.mark_running(running)
        queued = first.submit("evolve", REQUEST).record.job_id
    with JobStore.for_service(tmp_path, "planner") as second:
        assert second.result(done) == b"\x01\x02"
        for job_id in (running, queued):
            status = second.status(job_id)
            assert status.state == "interrupted"
            assert status.message == INTERRUPTED_MESSAGE
        resumed = second.submit("train", OTHER)
        assert resumed.run and resumed.record.job_id == running
    # the file is plain SQLite in WAL mode: other tools can read it
    with sqlite3.connect(store_path(tmp_path, "planner")) as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert db.execute("SELECT COUNT(*) FROM jobs").fetchone()[0] == 3


def test_concurrent_submits_create_one_job(store: JobStore) -> None:
    runs: list[bool] = []
    lock = threading.Lock()

    def submit() -> None:
        submission = store.submit("train", REQUEST)
        with lock:
            runs.append(submission.run)

    threads = [threading.Thread(target=submit) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(runs) == [False] * 7 + [True]


def test_sink_rate_limits_and_stops() -> None:
    now = [0.0]
    seen: list[tuple[str, float, str]] = []
    stopping = threading.Event()
    sink = RateLimitedSink(
        "j", lambda *a: seen.append(a), stopping, min_interval_s=4.0, clock=lambda: now[0]
    )
    assert sink.job_id == "j"
    for i in range(10):
        sink("count", i / 10)
        now[0] += 1.0
    assert [f for _s, f, _m in seen] == [0.0, 0.4, 0.8]
    sink("write", 0.95, "saving")  # a new stage is always forwarded
    assert seen[-1] == ("write", 0.95, "saving")
    sink("write", 2.0)
    stopping.set()
    with pytest.raises(JobInterrupted):
        sink("write", 1.0)


def test_pool_runs_in_order_and_drops_queued_on_shutdown() -> None:
    pool = JobPool("t", workers=1)
    started, release = threading.Event(), threading.Event()
    ran: list[int] = []

    def first() -> None:
        started.set()
        release.wait(5)
        ran.append(0)

    pool.submit(first)
    pool.submit(lambda: ran.append(1))
    assert started.wait(5)
    threading.Timer(0.1, release.set).start()
    assert pool.shutdown(5)
    assert ran == [0], "the queued task should have been dropped"
    with pytest.raises(ValueError):
        JobPool("t", workers=0)


def test_service_flags_name_the_data_folder(tmp_path: Path) -> None:
    import argparse

    from proto.bus import DEFAULT_DATA_DIR
    from proto.launch import add_service_arguments, data_dir_from_args

    parser = argparse.ArgumentParser()
    add_service_arguments(parser)
    assert parser.parse_args([]).data_dir == DEFAULT_DATA_DIR
    args = parser.parse_args(["--data-dir", str(tmp_path / "site")])
    assert data_dir_from_args(args) == (tmp_path / "site").resolve()


def test_job_keys() -> None:
    assert keys.job_results("local", "planner") == "lt/local/@v1/jobs/planner-$*/result"
    job_id = job_id_for("planner", "train", REQUEST)
    assert keys.parse_job(keys.job("local", job_id, "result")) == ("local", job_id, "result")
    for key in ("lt/local/@v1/jobs/**", "lt/local/@v1/jobs/planner-$*/result", "lt/local/x"):
        with pytest.raises(keys.KeyExprError):
            keys.parse_job(key)


def test_a_store_that_accepts_no_new_job_writes_nothing(tmp_path: Path) -> None:
    with JobStore.for_service(tmp_path, "svc") as store:
        done = store.submit("count", b"a").record.job_id
        store.mark_done(done, b"result")
        queued = store.submit("count", b"b").record.job_id
        failed = store.submit("count", b"c").record.job_id
        store.mark_failed(failed, ErrorReply(code="refused", message="no"))
        assert store.submit("count", b"a", accept_new=False).run is False
        assert store.submit("count", b"b", accept_new=False).record.job_id == queued
        for request in (b"c", b"d"):  # a rerun and a new job would have to run: refused
            with pytest.raises(TooManyJobsError):
                store.submit("count", request, accept_new=False)
        assert store.status(failed).state == "failed"
        assert store.get(job_id_for("svc", "count", b"d")) is None
