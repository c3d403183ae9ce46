"""Long work without the transport: job ids, the SQLite job store, progress sinks, a job pool.

ARCHITECTURE.md, Long work: job records and results live in one SQLite file per service (WAL
mode) under the site's data folder, keyed by a hash of the request. This module never imports
zenoh; ``proto/bus.py`` wires it to queries and publications.

Job lifecycle (a row of the ``jobs`` table)::

    submit ──► queued ──► running ──► done        (result stored; a repeat submit reads it)
                  │          ├──────► failed      (ErrorReply stored; a repeat submit reruns)
                  └──────────┴──────► interrupted (the process stopped or crashed; resubmit
                                                   resumes, i.e. runs the work again)

One store file belongs to one service process: opening it marks every job that an earlier
process left queued or running as ``interrupted``.
"""

from __future__ import annotations

import hashlib
import queue
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Final, Protocol, cast

from proto.errors import ServiceError
from proto.messages import ErrorReply, JobState, JobStatus
from proto.sqlite import open_store

STORE_FILE_NAME: Final[str] = "jobs.sqlite"
"""``<data_dir>/<service>/jobs.sqlite``: one store per service."""

STORE_SCHEMA_VERSION: Final[int] = 1
"""``PRAGMA user_version`` of a store this code writes; another version is refused."""

JOB_HASH_HEX: Final[int] = 16
"""Hex digits of the request's SHA-256 kept in a job id (64 bits: no collisions in practice)."""


PROGRESS_MIN_INTERVAL_S: Final[float] = 0.2
"""A progress sink forwards at most one update per this interval (a few per second), plus every
change of stage: a tight loop reporting progress costs neither the bus nor the store."""

INTERRUPTED_MESSAGE: Final[str] = "the service stopped before the job finished; submit to resume"

_UNFINISHED: Final[tuple[JobState, ...]] = ("queued", "running")
_RERUN: Final[tuple[JobState, ...]] = ("failed", "interrupted")

_SCHEMA: Final[str] = """
CREATE TABLE IF NOT EXISTS jobs (
    job_id          TEXT PRIMARY KEY,
    request_hash    TEXT NOT NULL,
    procedure       TEXT NOT NULL,
    state           TEXT NOT NULL,
    fraction_done   REAL NOT NULL DEFAULT 0.0,
    stage           TEXT NOT NULL DEFAULT '',
    message         TEXT NOT NULL DEFAULT '',
    created_unix_s  REAL NOT NULL,
    updated_unix_s  REAL NOT NULL,
    attempts        INTEGER NOT NULL DEFAULT 0,
    request         BLOB NOT NULL,
    result          BLOB,
    error           TEXT
);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs (state);
"""


class UnknownJobError(ServiceError):
    code = "unknown_job"


class JobNotDoneError(ServiceError):
    code = "job_not_done"


class JobsUnavailableError(ServiceError):
    code = "jobs_unavailable"


class TooManyJobsError(ServiceError):
    """A new job while the service already holds its cap of queued and running jobs."""

    code = "too_many_jobs"


class JobInterrupted(Exception):
    """Raised by a progress sink inside ``work`` when the service is stopping."""


class JobStoreError(RuntimeError):
    """A store file that this code cannot use (another schema version)."""


def request_hash(procedure: str, request: bytes) -> str:
    """SHA-256 of the procedure name and the canonical request bytes, as hex."""
    digest = hashlib.sha256()
    digest.update(procedure.encode())
    digest.update(b"\x00")
    digest.update(request)
    return digest.hexdigest()


def job_id_for(service: str, procedure: str, request: bytes) -> str:
    """``{service}-{16 hex}``: the same request to the same procedure is the same job."""
    return f"{service}-{request_hash(procedure, request)[:JOB_HASH_HEX]}"


def store_path(data_dir: Path, service: str) -> Path:
    return data_dir / service / STORE_FILE_NAME


@dataclass(frozen=True)
class JobRecord:
    """One row of the store."""

    job_id: str
    request_hash: str
    procedure: str
    state: JobState
    fraction_done: float
    stage: str
    message: str
    created_unix_s: float
    updated_unix_s: float
    attempts: int
    request: bytes
    result: bytes | None
    error: ErrorReply | None

    def status(self, service: str) -> JobStatus:
        return JobStatus(
            job_id=self.job_id,
            service=service,
            state=self.state,
            fraction_done=self.fraction_done,
            message=self.message,
            created_unix_s=self.created_unix_s,
            updated_unix_s=self.updated_unix_s,
            procedure=self.procedure,
            stage=self.stage,
            error=self.error,
        )


@dataclass(frozen=True)
class Submission:
    """What ``JobStore.submit`` decided: the record now, and whether the caller must run it."""

    record: JobRecord
    run: bool

    @property
    def from_store(self) -> bool:
        return not self.run


class JobStore:
    """The job records of one service in one SQLite file, safe to share between threads.

    One connection guarded by a lock: writes are small (a state change, a progress fraction
    a few times a second, one result), so serialising them costs nothing worth a pool.
    """

    def __init__(self, path: Path, service: str, clock: Callable[[], float] = time.time) -> None:
        self.path = path
        self.service = service
        self._clock = clock
        self._lock = threading.Lock()
        self._db = open_store(path, _SCHEMA, STORE_SCHEMA_VERSION, "store", JobStoreError)
        self._closed = False
        try:
            self.interrupt_unfinished()
        except BaseException:
            self._db.close()
            raise

    @classmethod
    def for_service(cls, data_dir: Path, service: str) -> JobStore:
        return cls(store_path(data_dir, service), service)

    @property
    def journal_mode(self) -> str:
        with self._lock:
            return str(self._db.execute("PRAGMA journal_mode").fetchone()[0]).lower()

    def close(self) -> None:
        with self._lock:
            if not self._closed:
                self._closed = True
                self._db.close()

    def __enter__(self) -> JobStore:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    def submit(self, procedure: str, request: bytes, accept_new: bool = True) -> Submission:
        """Get the job of this request, or create it; says whether it must run now.

        New jobs and failed or interrupted ones are (re)queued and must run; done, queued
        and running ones are answered as they stand. With ``accept_new`` False a job that
        would have to run raises TooManyJobsError and nothing is written.
        """
        digest = request_hash(procedure, request)
        job_id = f"{self.service}-{digest[:JOB_HASH_HEX]}"
        now = self._clock()
        with self._transaction() as db:
            row = db.execute("SELECT state FROM jobs WHERE job_id = ?", (job_id,)).fetchone()
            if not accept_new and (row is None or row[0] in _RERUN):
                raise TooManyJobsError(
                    "the service holds as many queued and running jobs as it takes: "
                    "submit again when one has finished",
                    field="job",
                )
            if row is None:
                db.execute(
                    "INSERT INTO jobs (job_id, request_hash, procedure, state, created_unix_s,"
                    " updated_unix_s, request) VALUES (?, ?, ?, 'queued', ?, ?, ?)",
                    (job_id, digest, procedure, now, now, request),
                )
                run = True
            elif row[0] in _RERUN:
                db.execute(
                    "UPDATE jobs SET state = 'queued', fraction_done = 0.0, stage = '',"
                    " message = '', error = NULL, updated_unix_s = ? WHERE job_id = ?",
                    (now, job_id),
                )
                run = True
            else:
                run = False
            record = self._get(db, job_id)
        assert record is not None
        return Submission(record, run)

    def mark_running(self, job_id: str) -> None:
        self._update(job_id, "state = 'running', attempts = attempts + 1")

    def mark_progress(self, job_id: str, stage: str, fraction_done: float, message: str) -> None:
        self._update(
            job_id,
            "fraction_done = ?, stage = ?, message = ?",
            (min(1.0, max(0.0, fraction_done)), stage, message),
        )

    def mark_done(self, job_id: str, result: bytes) -> None:
        self._update(
            job_id,
            "state = 'done', fraction_done = 1.0, message = '', result = ?, error = NULL",
            (result,),
        )

    def mark_failed(self, job_id: str, error: ErrorReply) -> None:
        self._update(
            job_id,
            "state = 'failed', message = ?, error = ?",
            (error.message, error.model_dump_json()),
        )

    def mark_interrupted(self, job_id: str) -> None:
        self._update(job_id, "state = 'interrupted', message = ?", (INTERRUPTED_MESSAGE,))

    def interrupt_unfinished(self) -> list[str]:
        """Mark every queued or running job interrupted; returns their ids."""
        now = self._clock()
        with self._transaction() as db:
            ids = [
                str(r[0])
                for r in db.execute(
                    "SELECT job_id FROM jobs WHERE state IN (?, ?) ORDER BY job_id", _UNFINISHED
                )
            ]
            db.execute(
                "UPDATE jobs SET state = 'interrupted', message = ?, updated_unix_s = ?"
                " WHERE state IN (?, ?)",
                (INTERRUPTED_MESSAGE, now, *_UNFINISHED),
            )
        return ids

    def get(self, job_id: str) -> JobRecord | None:
        with self._lock:
            return self._get(self._db, job_id)

    def status(self, job_id: str) -> JobStatus:
        """The job's status; UnknownJobError when the store has no such job."""
        record = self.get(job_id)
        if record is None:
            raise UnknownJobError(f"no job {job_id} in the {self.service} store", field="job_id")
        return record.status(self.service)

    def result(self, job_id: str) -> bytes:
        """The stored result bytes of a done job; UnknownJobError or JobNotDoneError otherwise."""
        record = self.get(job_id)
        if record is None:
            raise UnknownJobError(f"no job {job_id} in the {self.service} store", field="job_id")
        if record.state != "done" or record.result is None:
            raise JobNotDoneError(f"job {job_id} is {record.state}", field="job_id")
        return record.result

    def _update(self, job_id: str, assignments: str, params: tuple[object, ...] = ()) -> None:
        with self._lock:
            self._db.execute(
                f"UPDATE jobs SET {assignments}, updated_unix_s = ? WHERE job_id = ?",
                (*params, self._clock(), job_id),
            )

    @staticmethod
    def _get(db: sqlite3.Connection, job_id: str) -> JobRecord | None:
        row = db.execute(
            "SELECT job_id, request_hash, procedure, state, fraction_done, stage, message,"
            " created_unix_s, updated_unix_s, attempts, request, result, error"
            " FROM jobs WHERE job_id = ?",
            (job_id,),
        ).fetchone()
        if row is None:
            return None
        error = ErrorReply.model_validate_json(row[12]) if row[12] is not None else None
        return JobRecord(
            job_id=row[0],
            request_hash=row[1],
            procedure=row[2],
            state=cast(JobState, row[3]),
            fraction_done=float(row[4]),
            stage=row[5],
            message=row[6],
            created_unix_s=float(row[7]),
            updated_unix_s=float(row[8]),
            attempts=int(row[9]),
            request=bytes(row[10]),
            result=None if row[11] is None else bytes(row[11]),
            error=error,
        )


class ProgressSink(Protocol):
    """What ``work`` reports its progress to: ``sink("train", 0.4, "epoch 4 of 10")``.

    ``job_id`` names the job (work that checkpoints can key its checkpoints by it). A call may
    raise JobInterrupted when the service is stopping: let it propagate.
    """

    @property
    def job_id(self) -> str: ...

    def __call__(self, stage: str, fraction_done: float, message: str = "") -> None: ...


class RateLimitedSink:
    """A ProgressSink that forwards at most one update per ``min_interval_s``, and every
    change of stage, to ``forward``; raises JobInterrupted once ``stopping`` is set."""

    def __init__(
        self,
        job_id: str,
        forward: Callable[[str, float, str], None],
        stopping: threading.Event,
        min_interval_s: float = PROGRESS_MIN_INTERVAL_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._job_id = job_id
        self._forward = forward
        self._stopping = stopping
        self._min_interval_s = min_interval_s
        self._clock = clock
        self._last_s = -float("inf")
        self._last_stage: str | None = None
        self.fraction_done = 0.0

    @property
    def job_id(self) -> str:
        return self._job_id

    def __call__(self, stage: str, fraction_done: float, message: str = "") -> None:
        if self._stopping.is_set():
            raise JobInterrupted(self._job_id)
        now = self._clock()
        if stage == self._last_stage and now - self._last_s < self._min_interval_s:
            return
        self._last_s, self._last_stage = now, stage
        self.fraction_done = min(1.0, max(0.0, float(fraction_done)))
        self._forward(stage, self.fraction_done, message)


class JobPool:
    """A fixed number of daemon worker threads running queued jobs in order.

    Daemon threads, unlike ``ThreadPoolExecutor``'s, do not hold the process open at exit: a
    service told to stop marks what is still running as interrupted and exits; the job
    resumes when it is submitted again.
    """

    def __init__(self, name: str, workers: int) -> None:
        if workers < 1:
            raise ValueError("a job pool needs at least one worker")
        self._queue: queue.Queue[Callable[[], None] | None] = queue.Queue()
        self._threads = [
            threading.Thread(target=self._work, name=f"{name}-job-{i}", daemon=True)
            for i in range(workers)
        ]
        for thread in self._threads:
            thread.start()

    def submit(self, task: Callable[[], None]) -> None:
        self._queue.put(task)

    def _work(self) -> None:
        while (task := self._queue.get()) is not None:
            task()

    def shutdown(self, timeout_s: float) -> bool:
        """Drop queued tasks, let running ones finish for up to ``timeout_s``; True if all
        workers ended."""
        try:
            while True:
                self._queue.get_nowait()
        except queue.Empty:
            pass
        for _ in self._threads:
            self._queue.put(None)
        deadline = time.monotonic() + timeout_s
        for thread in self._threads:
            thread.join(max(0.0, deadline - time.monotonic()))
        return not any(t.is_alive() for t in self._threads)
