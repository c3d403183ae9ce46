"""The one wrapper around ``zenoh``: sessions, served procedures, liveliness, clean shutdown.

Facts this module is built on (verified against eclipse-zenoh 1.10.2):

* ``zenoh.Config()`` defaults listen on every interface and scout by multicast; we always build
  the config ourselves, multicast off, loopback unless the caller names other endpoints.
* Zenoh runs one callback at a time per queryable, so handlers are handed to a thread pool;
  the ``Query`` is held with ``with query:`` so it is finalised when its worker is done.
* Replies go on the queryable's concrete key, never on the query's (possibly wildcard) key.
* A session left open at exit can hang the process, and ``fork`` after opening a session
  hangs the child: services stop through ``ServiceRuntime.stop`` and spawn, never fork.
* A ``$*`` inside a chunk matches within it: one queryable on ``jobs/{service}-$*/result``
  answers ``get`` on every job id of that service (checked in tests/integration/test_jobs.py).
* Beyond loopback a site's router listens on ``tls/...`` with user/password authentication
  (``transport.auth.usrpwd.dictionary_file``, ``user:password`` lines) and access control; a
  client without the right credentials never opens (``zenoh.open`` raises after its connect
  timeout), and a message the access control denies is dropped without an error
  (tests/integration/test_security.py).
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import signal
import socket
import sqlite3
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, Final, Literal

import zenoh

from proto import codec, keys
from proto.errors import DecodeError, ServiceError
from proto.jobs import (
    JobInterrupted,
    JobNotDoneError,
    JobPool,
    JobStore,
    JobsUnavailableError,
    ProgressSink,
    RateLimitedSink,
    UnknownJobError,
)
from proto.keys import KeyExprError
from proto.messages import (
    Empty,
    ErrorReply,
    JobQuery,
    JobResult,
    JobState,
    JobStatus,
    JobSubmitted,
    Message,
    Progress,
    ServiceInfo,
)
from proto.observe import JobMetrics, RpcMetrics, job_metrics, logger, rpc_metrics, serve_metrics
from proto.procedures import JobProcedure, Procedure, Rep, Req, info, job_result, job_status

Mode = Literal["peer", "client", "router"]

DEFAULT_ROUTER_ENDPOINT: Final[str] = "tcp/127.0.0.1:7447"
"""Where a local site's router listens, and where services and clients connect by default."""

CLIENT_CONNECT_TIMEOUT_MS: Final[int] = 10_000
"""How long a client-mode session waits for its router before giving up (retrying meanwhile)."""

HANDLER_THREADS: Final[int] = 4
"""Worker threads per service: handlers of one queryable would otherwise run one at a time."""

SOLVER_HANDLER_THREADS: Final[int] = 2
"""Worker threads for services whose handlers run LP/MIP solves: one per core of a 2-core
edge machine, so concurrent requests do not thrash each other."""

JOB_WORKERS: Final[int] = 1
"""Job worker threads per service: long work runs one job at a time unless a service asks for
more (training and village builds each use the whole machine)."""

MAX_PENDING_JOBS: Final[int] = 64
"""Queued and running jobs one service holds at most; a new job past it is refused with
``too_many_jobs`` (a job already done, queued or running is still answered)."""

JOB_STOP_GRACE_S: Final[float] = 2.0
"""How long a stopping service waits for running jobs to reach their next progress report
(where they unwind as interrupted) before it marks them interrupted and exits."""

DEFAULT_DATA_DIR: Final[Path] = Path("data")
"""The site's data folder when none is named (relative to the working directory); each
service's job store is ``<data_dir>/<service>/jobs.sqlite``."""

VERSION: Final[str] = importlib.metadata.version("latticetwin")
"""The installed package's version, as pyproject.toml names it."""


CREDENTIALS_ENV: Final[str] = "LT_CREDENTIALS"
"""Environment variable naming a credentials file (``role:password`` lines, written by
``latticetwin certs``); with ``LT_ROLE`` it gives a client its user and password."""

ROLE_ENV: Final[str] = "LT_ROLE"
"""Environment variable naming the role (the Zenoh username) a client logs in as."""

TLS_CA_ENV: Final[str] = "LT_TLS_CA"
"""Environment variable naming the CA certificate a client checks the site router's TLS
certificate against."""


class CredentialsError(ValueError):
    """A credentials file that is missing, malformed, or has no line for the role asked for."""


def read_credentials(path: Path, role: str) -> str:
    """The password of ``role`` in a credentials file of ``role:password`` lines (the format
    of Zenoh's ``usrpwd.dictionary_file``; blank lines and ``#`` comments are skipped)."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise CredentialsError(f"cannot read the credentials file {path}: {exc}") from exc
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        user, sep, password = line.partition(":")
        if not sep or not user or not password:
            raise CredentialsError(f"{path}: a line is not role:password")
        if user == role:
            return password
    raise CredentialsError(f"{path} has no credentials for the role {role!r}")


@dataclass(frozen=True)
class BusSecurity:
    """TLS, user/password and access control for a site beyond loopback.

    A client names ``ca_certificate`` (to check the router's TLS certificate) and its
    ``user``/``password``; the router names its ``listen_certificate``/``listen_private_key``,
    the ``dictionary_file`` of every user's password, and the ``access_control`` section
    (built by ``deploy.security.access_control``). Paths only: secrets stay in their files.
    """

    ca_certificate: Path | None = None
    user: str | None = None
    password: str | None = field(default=None, repr=False)
    listen_certificate: Path | None = None
    listen_private_key: Path | None = None
    dictionary_file: Path | None = None
    access_control: Mapping[str, Any] | None = field(default=None, repr=False)

    @classmethod
    def for_role(
        cls, credentials: Path, role: str, ca_certificate: Path | None = None
    ) -> BusSecurity:
        """A client's security: the role's password from ``credentials``, the site's CA."""
        return cls(
            ca_certificate=ca_certificate, user=role, password=read_credentials(credentials, role)
        )

    def apply(self, cfg: dict[str, Any]) -> None:
        """Write the ``transport`` and ``access_control`` sections into a Zenoh config."""
        tls: dict[str, Any] = {}
        if self.ca_certificate is not None:
            tls["root_ca_certificate"] = str(self.ca_certificate)
        if self.listen_certificate is not None and self.listen_private_key is not None:
            tls["listen_certificate"] = str(self.listen_certificate)
            tls["listen_private_key"] = str(self.listen_private_key)
        usrpwd: dict[str, Any] = {}
        if self.user is not None and self.password is not None:
            usrpwd["user"] = self.user
            usrpwd["password"] = self.password
        if self.dictionary_file is not None:
            usrpwd["dictionary_file"] = str(self.dictionary_file)
        transport: dict[str, Any] = {}
        if tls:
            transport["link"] = {"tls": tls}
        if usrpwd:
            transport["auth"] = {"usrpwd": usrpwd}
        if transport:
            cfg["transport"] = transport
        if self.access_control is not None:
            cfg["access_control"] = dict(self.access_control)


def security_from_env(env: Mapping[str, str] | None = None) -> BusSecurity | None:
    """A client's security from ``LT_TLS_CA``, ``LT_CREDENTIALS`` and ``LT_ROLE``; None when
    none of them is set (a loopback site)."""
    env = os.environ if env is None else env
    ca, credentials, role = env.get(TLS_CA_ENV), env.get(CREDENTIALS_ENV), env.get(ROLE_ENV)
    if not (ca or credentials or role):
        return None
    if bool(credentials) != bool(role):
        raise CredentialsError(f"set both {CREDENTIALS_ENV} and {ROLE_ENV}, or neither")
    if credentials and role:
        return BusSecurity.for_role(Path(credentials), role, Path(ca) if ca else None)
    return BusSecurity(ca_certificate=Path(ca) if ca else None)


@dataclass(frozen=True)
class BusConfig:
    """How to join the bus: mode and explicit endpoints, nothing left to Zenoh's defaults.

    ``security`` None means: a client or peer takes it from the environment
    (``security_from_env``), which is empty on a loopback site; a router has none.
    """

    mode: Mode = "client"
    connect: tuple[str, ...] = (DEFAULT_ROUTER_ENDPOINT,)
    listen: tuple[str, ...] = ()
    connect_timeout_ms: int = CLIENT_CONNECT_TIMEOUT_MS
    security: BusSecurity | None = None

    def to_zenoh(self) -> zenoh.Config:
        return zenoh.Config.from_json5(json.dumps(self.to_dict()))

    def to_dict(self) -> dict[str, Any]:
        """The Zenoh configuration as JSON-able data (what ``to_zenoh`` opens)."""
        cfg: dict[str, Any] = {
            "mode": self.mode,
            "connect": {"endpoints": list(self.connect)},
            "listen": {"endpoints": list(self.listen)},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
            "adminspace": {"enabled": False},
        }
        if self.mode == "router":
            cfg["scouting"]["delay"] = 0
        if self.mode in ("client", "peer") and self.connect:
            cfg["connect"]["timeout_ms"] = self.connect_timeout_ms
            cfg["connect"]["exit_on_failure"] = True
        security = self.security
        if security is None and self.mode != "router":
            security = security_from_env()
        if security is not None:
            security.apply(cfg)
        return cfg


def router_config(
    listen: Sequence[str] = (DEFAULT_ROUTER_ENDPOINT,), security: BusSecurity | None = None
) -> BusConfig:
    """A site router listening on ``listen`` (loopback, no TLS, no authentication by default)."""
    return BusConfig(mode="router", connect=(), listen=tuple(listen), security=security)


def open_session(config: BusConfig) -> zenoh.Session:
    """Open a Zenoh session; raises zenoh.ZError when no router can be reached in time."""
    zenoh.try_init_log_from_env()
    return zenoh.open(config.to_zenoh())


def put_commands(session: zenoh.Session, items: Iterable[tuple[str, bytes]]) -> None:
    """Publish msgpack payloads (key, bytes) that must not be lost, in order: robot events a
    bridge turns into robot commands. A plain ``put`` drops a sample when the outgoing buffer
    is full (zenoh's default congestion control for publications); these block until there is
    room instead."""
    encoding = zenoh.Encoding(codec.MSGPACK)
    for key, payload in items:
        session.put(
            key, payload, encoding=encoding, congestion_control=zenoh.CongestionControl.BLOCK
        )


def instance_name() -> str:
    """A key-safe name for this process: host and pid."""
    host = "".join(c if c.isalnum() or c in "-_." else "-" for c in socket.gethostname())
    return f"{host or 'host'}-{os.getpid()}"


Handler = Callable[[Any], Message]


@dataclass
class _Served:
    procedure: Procedure[Any, Any]
    handler: Handler


Work = Callable[[Any, ProgressSink], Message]


@dataclass
class _ServedJob:
    procedure: JobProcedure[Any, Any]
    work: Work


@dataclass
class ServiceRuntime:
    """One service process on the bus: its procedures, metrics, logs and liveliness token.

    Usage::

        runtime = ServiceRuntime("voxeliser", site="local", bus=BusConfig())
        runtime.serve(VOXELISE, handle_voxelise)
        runtime.run()          # blocks until SIGTERM/SIGINT or stop(), then closes cleanly

    Long work registers with ``serve_job``; its store lives under ``data_dir`` (a temporary
    folder, gone when ``run`` returns, if None: fine for library use, never for a site).
    """

    service: str
    site: str
    bus: BusConfig
    metrics_port: int | None = 0
    metrics_host: str = "127.0.0.1"
    threads: int = HANDLER_THREADS
    metrics: RpcMetrics = field(init=False)
    instance: str = field(default_factory=instance_name)
    data_dir: Path | None = None
    job_workers: int = JOB_WORKERS
    max_pending_jobs: int = MAX_PENDING_JOBS

    def __post_init__(self) -> None:
        keys.chunk(self.service, "service")
        keys.chunk(self.site, "site")
        self.metrics = rpc_metrics(self.service)
        self._served: dict[str, _Served] = {}
        self._stop = threading.Event()
        self._pending = 0
        """Jobs this process queued or runs; capped at max_pending_jobs."""
        self._pending_lock = threading.Lock()
        self._started_unix_s = time.time()
        self._bound_metrics_port: int | None = None
        self.session: zenoh.Session | None = None
        """The open session while ``run`` serves; handlers may query other services on it."""
        self._jobs: dict[str, _ServedJob] = {}
        self.job_metrics: JobMetrics | None = None
        self.store: JobStore | None = None
        """The job store while ``run`` serves, when the service has long work."""
        self._job_pool: JobPool | None = None
        self._jobs_stopping = threading.Event()
        self.serve(info(self.service), self._info)

    def serve(self, procedure: Procedure[Req, Rep], handler: Callable[[Req], Rep]) -> None:
        """Register ``handler`` for ``procedure``; call before ``run``."""
        if procedure.service != self.service:
            raise ValueError(f"{procedure.name} belongs to {procedure.service}, not {self.service}")
        self._served[procedure.name] = _Served(procedure, handler)

    def serve_job(
        self, procedure: JobProcedure[Req, Rep], work: Callable[[Req, ProgressSink], Rep]
    ) -> None:
        """Register long work; call before ``run``.

        A submit decodes the request, gets or creates its job in the store and answers
        ``JobSubmitted`` at once; ``work(request, sink)`` then runs on the job pool, reports
        through ``sink`` (published on the job's progress key) and returns the result, which is
        stored. A done job is answered from the store; a failed or interrupted one runs again.
        The first job procedure also brings ``job_status``, ``job_result`` and the result key.
        """
        if procedure.service != self.service:
            raise ValueError(f"{procedure.name} belongs to {procedure.service}, not {self.service}")
        if self.job_metrics is None:
            self.job_metrics = job_metrics(self.service, self.metrics.registry)
            self.serve(job_status(self.service), self._job_status)
            self.serve(job_result(self.service), self._job_result)
        self._jobs[procedure.name] = _ServedJob(procedure, work)
        name = procedure.name

        def submit(request: Req) -> JobSubmitted:
            return self._submit(name, request)

        self.serve(procedure.submit, submit)

    def _info(self, _request: Empty) -> ServiceInfo:
        return ServiceInfo(
            service=self.service,
            instance=self.instance,
            pid=os.getpid(),
            version=VERSION,
            procedures=sorted(self._served),
            metrics_port=self._bound_metrics_port,
            started_unix_s=self._started_unix_s,
        )

    def stop(self, *_args: object) -> None:
        """Ask ``run`` to return (safe from signal handlers and other threads)."""
        self._stop.set()

    def _install_signals(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return

        def _on_signal(_signum: int, _frame: FrameType | None) -> None:
            self._stop.set()

        signal.signal(signal.SIGTERM, _on_signal)
        signal.signal(signal.SIGINT, _on_signal)

    def run(self, ready: Callable[[], None] | None = None) -> None:
        """Serve until stopped; returns after every resource is released."""
        log = logger()
        self._install_signals()
        http = None
        pool = ThreadPoolExecutor(max_workers=self.threads, thread_name_prefix=self.service)
        session: zenoh.Session | None = None
        temp_dir: tempfile.TemporaryDirectory[str] | None = None
        try:
            if self._jobs:
                if self.data_dir is None:
                    temp_dir = tempfile.TemporaryDirectory(prefix=f"lt-{self.service}-")
                    log.warning("job_store_temporary", path=temp_dir.name)
                data_dir = Path(temp_dir.name) if temp_dir is not None else self.data_dir
                assert data_dir is not None
                self._jobs_stopping.clear()
                self.store = JobStore.for_service(data_dir, self.service)
                self._job_pool = JobPool(self.service, self.job_workers)
            if self.metrics_port is not None:
                http = serve_metrics(self.metrics.registry, self.metrics_port, self.metrics_host)
                self._bound_metrics_port = int(http.server_port)
            session = open_session(self.bus)
            self.session = session
            queryables = [
                session.declare_queryable(
                    keys.rpc(self.site, self.service, name),
                    self._callback(served, pool),
                    complete=True,
                )
                for name, served in self._served.items()
            ]
            if self._jobs:
                queryables.append(
                    session.declare_queryable(
                        keys.job_results(self.site, self.service),
                        lambda query: pool.submit(self._answer_result_key, query),
                    )
                )
            token = session.liveliness().declare_token(
                keys.alive(self.site, self.service, self.instance)
            )
            self.metrics.up.labels(service=self.service).set(1)
            log.info(
                "service_started",
                instance=self.instance,
                procedures=sorted(self._served),
                metrics_port=self._bound_metrics_port,
                job_store=None if self.store is None else str(self.store.path),
            )
            if ready is not None:
                ready()
            while not self._stop.wait(0.2):
                pass
            log.info("service_stopping")
            self.metrics.up.labels(service=self.service).set(0)
            token.undeclare()
            for q in queryables:
                q.undeclare()
            pool.shutdown(wait=True, cancel_futures=False)
            self._stop_jobs()
        finally:
            pool.shutdown(wait=False, cancel_futures=True)
            self._stop_jobs()
            if temp_dir is not None:
                temp_dir.cleanup()
            if session is not None:
                self.session = None
                session.close()
            if http is not None:
                http.shutdown()
                http.server_close()
            log.info("service_stopped")

    def _callback(self, served: _Served, pool: ThreadPoolExecutor) -> Callable[[zenoh.Query], None]:
        key = keys.rpc(self.site, self.service, served.procedure.name)

        def on_query(query: zenoh.Query) -> None:
            pool.submit(self._handle, served, key, query)

        return on_query

    def _handle(self, served: _Served, key: str, query: zenoh.Query) -> None:
        name = served.procedure.name
        labels = {"service": self.service, "procedure": name}
        t0 = time.perf_counter()
        self.metrics.in_flight.labels(service=self.service).inc()
        with query:
            fmt = codec.wire_format(str(query.encoding) if query.encoding is not None else None)
            body, error = self._answer(served, query, fmt)
            # Count before replying: a caller that reads /metrics after its reply sees its call.
            duration_s = time.perf_counter() - t0
            outcome = "ok" if error is None else "error"
            self.metrics.in_flight.labels(service=self.service).dec()
            self.metrics.requests.labels(outcome=outcome, **labels).inc()
            self.metrics.latency.labels(**labels).observe(duration_s)
            if error is not None:
                self.metrics.errors.labels(code=error.code, **labels).inc()
            logger().info(
                "rpc",
                procedure=name,
                outcome=outcome,
                code=None if error is None else error.code,
                duration_ms=round(duration_s * 1e3, 3),
            )
            if error is None:
                query.reply(key, body, encoding=zenoh.Encoding(fmt))
            else:
                error = error.model_copy(update={"service": self.service})
                query.reply_err(codec.encode(error, fmt), encoding=zenoh.Encoding(fmt))

    def _answer(
        self, served: _Served, query: zenoh.Query, fmt: codec.WireFormat
    ) -> tuple[bytes, ErrorReply | None]:
        """Decode, handle, encode: the reply's bytes, or the structured error to send."""
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            if not payload and served.procedure.request_type is Empty:
                payload = codec.encode(Empty())
            request = codec.decode(payload, served.procedure.request_type, fmt)
            return codec.encode(served.handler(request), fmt), None
        except DecodeError as exc:
            return b"", exc.error
        except ServiceError as exc:
            return b"", ErrorReply(code=exc.code, message=exc.message, field=exc.field)
        except Exception as exc:  # a bug must not take the service down
            logger().exception("rpc_internal_error", procedure=served.procedure.name)
            return b"", ErrorReply(code="internal", message=f"{type(exc).__name__}: {exc}")

    # -- long work ------------------------------------------------------------------------------

    def _require_store(self) -> JobStore:
        if self.store is None:
            raise JobsUnavailableError("the job store is closed: the service is stopping")
        return self.store

    def _stop_jobs(self) -> None:
        """Unwind running jobs, mark what is left interrupted, close the store (idempotent)."""
        self._jobs_stopping.set()
        if self._job_pool is not None:
            if not self._job_pool.shutdown(JOB_STOP_GRACE_S):
                logger().warning("jobs_still_running", grace_s=JOB_STOP_GRACE_S)
            self._job_pool = None
        if self.job_metrics is not None:
            self.job_metrics.queued.labels(service=self.service).set(0)
        if self.store is not None:
            store, self.store = self.store, None
            interrupted = store.interrupt_unfinished()
            if interrupted:
                logger().info("jobs_interrupted", jobs=interrupted)
            store.close()

    def _submit(self, name: str, request: Message) -> JobSubmitted:
        store, pool, metrics = self._require_store(), self._job_pool, self.job_metrics
        if pool is None or metrics is None or self._jobs_stopping.is_set():
            raise JobsUnavailableError("the service is stopping: submit again once it is back")
        # The canonical request: re-encoded after validation, so a JSON and a msgpack caller
        # of the same request share one job.
        with self._pending_lock:
            submission = store.submit(
                name, codec.encode(request), accept_new=self._pending < self.max_pending_jobs
            )
            if submission.run:
                self._pending += 1
        record = submission.record
        if submission.run:
            answer = "started" if record.attempts == 0 else "resumed"
            metrics.queued.labels(service=self.service).inc()
            served = self._jobs[name]
            pool.submit(lambda: self._run_job(served, record.job_id, request))
        else:
            answer = "from_store"
        metrics.submits.labels(service=self.service, procedure=name, answer=answer).inc()
        logger().info("job_submitted", procedure=name, job_id=record.job_id, answer=answer)
        return JobSubmitted(job_id=record.job_id, state=record.state, from_store=not submission.run)

    def _publish(self, progress: Progress) -> None:
        session = self.session
        if session is None:
            return
        try:
            session.put(
                keys.job(self.site, progress.job_id, "progress"),
                codec.encode(progress),
                encoding=zenoh.Encoding(codec.MSGPACK),
            )
        except zenoh.ZError as exc:  # a closing session must not fail the job
            logger().warning("job_progress_not_published", job_id=progress.job_id, reason=str(exc))

    def _run_job(self, served: _ServedJob, job_id: str, request: Message) -> None:
        metrics = self.job_metrics
        assert metrics is not None
        name = served.procedure.name
        metrics.queued.labels(service=self.service).dec()
        try:
            self._run_job_in_store(served, job_id, request, name)
        finally:
            with self._pending_lock:
                self._pending -= 1

    def _run_job_in_store(
        self, served: _ServedJob, job_id: str, request: Message, name: str
    ) -> None:
        store, metrics = self.store, self.job_metrics
        assert metrics is not None
        if store is None or self._jobs_stopping.is_set():
            return  # the stopping service marks it interrupted

        def forward(stage: str, fraction_done: float, message: str) -> None:
            store.mark_progress(job_id, stage, fraction_done, message)
            self._publish(
                Progress(job_id=job_id, stage=stage, fraction_done=fraction_done, message=message)
            )

        sink = RateLimitedSink(job_id, forward, self._jobs_stopping)
        log = logger()
        t0 = time.perf_counter()
        metrics.running.labels(service=self.service).inc()
        outcome: JobState = "failed"
        error: ErrorReply | None = None
        try:
            store.mark_running(job_id)
            log.info("job_started", procedure=name, job_id=job_id)
            self._publish(Progress(job_id=job_id, stage="started", fraction_done=0.0))
            try:
                reply = served.work(request, sink)
                if not isinstance(reply, served.procedure.result_type):
                    raise TypeError(
                        f"{name} returned {type(reply).__name__}, "
                        f"not {served.procedure.result_type.__name__}"
                    )
                store.mark_done(job_id, codec.encode(reply))
                outcome = "done"
            except JobInterrupted:
                store.mark_interrupted(job_id)
                outcome = "interrupted"
            except ServiceError as exc:
                error = ErrorReply(
                    code=exc.code, message=exc.message, field=exc.field, service=self.service
                )
            except Exception as exc:  # a bug in the work must not take the service down
                log.exception("job_internal_error", procedure=name, job_id=job_id)
                error = ErrorReply(
                    code="internal", message=f"{type(exc).__name__}: {exc}", service=self.service
                )
            if error is not None:
                store.mark_failed(job_id, error)
        except sqlite3.Error as exc:  # the store closed under a job that outlived the grace
            log.warning("job_store_closed", job_id=job_id, reason=str(exc))
            outcome = "interrupted"
        finally:
            duration_s = time.perf_counter() - t0
            metrics.running.labels(service=self.service).dec()
            metrics.finished.labels(service=self.service, procedure=name, outcome=outcome).inc()
            metrics.duration.labels(service=self.service, procedure=name).observe(duration_s)
        log.info(
            "job_finished",
            procedure=name,
            job_id=job_id,
            outcome=outcome,
            code=None if error is None else error.code,
            duration_s=round(duration_s, 3),
        )
        self._publish(
            Progress(
                job_id=job_id,
                stage=outcome,
                fraction_done=1.0 if outcome == "done" else sink.fraction_done,
                message="" if error is None else error.message,
                state=outcome,
            )
        )

    def _job_status(self, query: JobQuery) -> JobStatus:
        return self._require_store().status(query.job_id)

    def _job_result(self, query: JobQuery) -> JobResult:
        store = self._require_store()
        record = store.get(query.job_id)
        if record is None:
            raise UnknownJobError(f"no job {query.job_id} in the {self.service} store", "job_id")
        status = record.status(self.service)
        if record.state == "done":
            return JobResult(status=status, result=record.result)
        if record.state == "failed":
            return JobResult(status=status, error=record.error)
        hint = "; submit it again to resume" if record.state == "interrupted" else ""
        raise JobNotDoneError(f"job {query.job_id} is {record.state}{hint}", "job_id")

    def _answer_result_key(self, query: zenoh.Query) -> None:
        """``get lt/{site}/@v1/jobs/{job_id}/result``: the stored result in the query's format.

        Wildcard queries get no reply: a result is fetched by naming its job.
        """
        with query:
            try:
                _site, job_id, _kind = keys.parse_job(str(query.key_expr))
            except KeyExprError:
                return
            fmt = codec.wire_format(str(query.encoding) if query.encoding is not None else None)
            error: ErrorReply | None = None
            body = b""
            try:
                result = self._job_result(JobQuery(job_id=job_id))
                if result.error is not None:
                    error = result.error
                elif result.result is not None:
                    body = result.result
                    served = self._jobs.get(result.status.procedure)
                    if fmt != codec.MSGPACK and served is not None:
                        reply = codec.decode(body, served.procedure.result_type)
                        body = codec.encode(reply, fmt)
                    else:
                        fmt = codec.MSGPACK
            except ServiceError as exc:
                error = ErrorReply(code=exc.code, message=exc.message, field=exc.field)
            except Exception as exc:
                logger().exception("job_result_key_error", job_id=job_id)
                error = ErrorReply(code="internal", message=f"{type(exc).__name__}: {exc}")
            if error is None:
                query.reply(
                    keys.job(self.site, job_id, "result"), body, encoding=zenoh.Encoding(fmt)
                )
            else:
                error = error.model_copy(update={"service": self.service})
                query.reply_err(codec.encode(error, fmt), encoding=zenoh.Encoding(fmt))


@contextmanager
def session_scope(config: BusConfig) -> Iterator[zenoh.Session]:
    """A session that is closed however the block ends."""
    session = open_session(config)
    try:
        yield session
    finally:
        session.close()


def live_services(
    session: zenoh.Session, site: str, timeout_s: float = 1.0
) -> list[tuple[str, str]]:
    """(service, instance) of every liveliness token on the site, sorted."""
    found: set[tuple[str, str]] = set()
    for reply in session.liveliness().get(keys.alive_all(site), timeout=timeout_s):
        if reply.ok is not None:
            _site, service, instance = keys.parse_alive(str(reply.ok.key_expr))
            found.add((service, instance))
    return sorted(found)
