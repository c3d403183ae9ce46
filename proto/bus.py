"""The one wrapper around ``zenoh``: sessions, served procedures, liveliness, clean shutdown.

Facts this module is built on (verified against eclipse-zenoh 1.10.2):

* ``zenoh.Config()`` defaults listen on every interface and scout by multicast; we always build
  the config ourselves, multicast off, loopback unless the caller names other endpoints.
* Zenoh runs one callback at a time per queryable, so handlers are handed to a thread pool;
  the ``Query`` is held with ``with query:`` so it is finalised when its worker is done.
* Replies go on the queryable's concrete key, never on the query's (possibly wildcard) key.
* A session left open at exit can hang the process, and ``fork`` after opening a session
  hangs the child: services stop through ``ServiceRuntime.stop`` and spawn, never fork.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import FrameType
from typing import Any, Final, Literal

import zenoh

from proto import codec, keys
from proto.errors import DecodeError, ServiceError
from proto.messages import Empty, ErrorReply, Message, ServiceInfo
from proto.observe import RpcMetrics, logger, rpc_metrics, serve_metrics
from proto.procedures import Procedure, Rep, Req, info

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

VERSION: Final[str] = importlib.metadata.version("latticetwin")
"""The installed package's version, as pyproject.toml names it."""


@dataclass(frozen=True)
class BusConfig:
    """How to join the bus: mode and explicit endpoints, nothing left to Zenoh's defaults."""

    mode: Mode = "client"
    connect: tuple[str, ...] = (DEFAULT_ROUTER_ENDPOINT,)
    listen: tuple[str, ...] = ()
    connect_timeout_ms: int = CLIENT_CONNECT_TIMEOUT_MS

    def to_zenoh(self) -> zenoh.Config:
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
        return zenoh.Config.from_json5(json.dumps(cfg))


def router_config(listen: Sequence[str] = (DEFAULT_ROUTER_ENDPOINT,)) -> BusConfig:
    """A site router listening on ``listen`` (loopback by default)."""
    return BusConfig(mode="router", connect=(), listen=tuple(listen))


def open_session(config: BusConfig) -> zenoh.Session:
    """Open a Zenoh session; raises zenoh.ZError when no router can be reached in time."""
    zenoh.try_init_log_from_env()
    return zenoh.open(config.to_zenoh())


def instance_name() -> str:
    """A key-safe name for this process: host and pid."""
    host = "".join(c if c.isalnum() or c in "-_." else "-" for c in socket.gethostname())
    return f"{host or 'host'}-{os.getpid()}"


Handler = Callable[[Any], Message]


@dataclass
class _Served:
    procedure: Procedure[Any, Any]
    handler: Handler


@dataclass
class ServiceRuntime:
    """One service process on the bus: its procedures, metrics, logs and liveliness token.

    Usage::

        runtime = ServiceRuntime("voxeliser", site="local", bus=BusConfig())
        runtime.serve(VOXELISE, handle_voxelise)
        runtime.run()          # blocks until SIGTERM/SIGINT or stop(), then closes cleanly
    """

    service: str
    site: str
    bus: BusConfig
    metrics_port: int | None = 0
    metrics_host: str = "127.0.0.1"
    threads: int = HANDLER_THREADS
    metrics: RpcMetrics = field(init=False)
    instance: str = field(default_factory=instance_name)

    def __post_init__(self) -> None:
        keys.chunk(self.service, "service")
        keys.chunk(self.site, "site")
        self.metrics = rpc_metrics(self.service)
        self._served: dict[str, _Served] = {}
        self._stop = threading.Event()
        self._started_unix_s = time.time()
        self._bound_metrics_port: int | None = None
        self.session: zenoh.Session | None = None
        """The open session while ``run`` serves; handlers may query other services on it."""
        self.serve(info(self.service), self._info)

    def serve(self, procedure: Procedure[Req, Rep], handler: Callable[[Req], Rep]) -> None:
        """Register ``handler`` for ``procedure``; call before ``run``."""
        if procedure.service != self.service:
            raise ValueError(f"{procedure.name} belongs to {procedure.service}, not {self.service}")
        self._served[procedure.name] = _Served(procedure, handler)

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
        try:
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
            token = session.liveliness().declare_token(
                keys.alive(self.site, self.service, self.instance)
            )
            self.metrics.up.labels(service=self.service).set(1)
            log.info(
                "service_started",
                instance=self.instance,
                procedures=sorted(self._served),
                metrics_port=self._bound_metrics_port,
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
        finally:
            pool.shutdown(wait=False, cancel_futures=True)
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
