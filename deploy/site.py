"""A local site: one router-mode Zenoh session plus every service as a spawned process.

``Site.start`` opens the router, spawns each service that has a process
(``services/<name>/__main__.py``) with ``subprocess`` (never fork: a forked child of a process
with an open Zenoh session hangs), and waits for their liveliness tokens. ``Site.stop`` sends
SIGTERM, waits, kills what is left, and closes the router. The router session also serves the
site's own procedures, ``status`` and ``down``, so ``latticetwin status`` and
``latticetwin down`` reach a site started in another terminal. Every service gets the site's
data folder (``--data-dir``), where its job store lives (ARCHITECTURE.md, Long work).
"""

from __future__ import annotations

import importlib.util
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Final

import zenoh

from proto import codec, keys
from proto.bus import (
    DEFAULT_DATA_DIR,
    DEFAULT_ROUTER_ENDPOINT,
    live_services,
    open_session,
    router_config,
)
from proto.site import DOWN, STATUS, LiveService, SiteStatus

START_TIMEOUT_S: Final[float] = 60.0
"""How long ``start`` waits for every service's liveliness token."""

STOP_GRACE_S: Final[float] = 10.0
"""How long a service has to exit after SIGTERM before it is killed."""


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (for a site of one's own)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class SiteError(RuntimeError):
    """The site could not start: a port in use, a service that died or never came up."""


def services_with_process() -> list[str]:
    """The services of ARCHITECTURE.md that have a process to run, in pipeline order."""
    return [s for s in keys.SERVICES if importlib.util.find_spec(f"services.{s}.__main__")]


@dataclass
class Site:
    """A site on this machine. Use as a context manager, or call ``start``/``stop``."""

    name: str = "local"
    listen: Sequence[str] = (DEFAULT_ROUTER_ENDPOINT,)
    services: Sequence[str] | None = None
    log_dir: Path | None = None
    metrics_host: str = "127.0.0.1"
    data_dir: Path = DEFAULT_DATA_DIR
    """The site's data folder (job stores, one per service); relative to the working directory
    unless absolute."""
    processes: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        keys.chunk(self.name, "site")
        self._router: zenoh.Session | None = None
        self._queryables: list[zenoh.Queryable[None]] = []
        self._logs: list[IO[bytes]] = []
        self.stopped = threading.Event()

    @property
    def endpoint(self) -> str:
        return self.listen[0]

    @property
    def expected(self) -> list[str]:
        return list(self.services) if self.services is not None else services_with_process()

    def __enter__(self) -> Site:
        self.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    def start(self, on_ready: Callable[[str], None] | None = None) -> None:
        """Open the router, spawn the services, wait until each has announced itself."""
        try:
            self._router = open_session(router_config(self.listen))
        except zenoh.ZError as exc:
            raise SiteError(f"cannot open the router on {list(self.listen)}: {exc}") from exc
        self._serve_site_procedures(self._router)
        try:
            for service in self.expected:
                self.processes[service] = self._spawn(service)
            self._wait_ready(on_ready)
        except BaseException:
            self.stop()
            raise

    def service_argv(self, service: str) -> list[str]:
        """The command line that runs one service of this site."""
        return [
            sys.executable,
            "-m",
            f"services.{service}",
            "--site",
            self.name,
            "--connect",
            self.endpoint,
            "--metrics-host",
            self.metrics_host,
            "--data-dir",
            str(self.data_dir.resolve()),
        ]

    def _spawn(self, service: str) -> subprocess.Popen[bytes]:
        argv = self.service_argv(service)
        stderr: IO[bytes] | None = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            stderr = (self.log_dir / f"{service}.log").open("ab")
            self._logs.append(stderr)
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        return subprocess.Popen(
            argv, stdin=subprocess.DEVNULL, stdout=stderr, stderr=stderr, env=env
        )

    def _wait_ready(self, on_ready: Callable[[str], None] | None) -> None:
        assert self._router is not None
        pending = set(self.expected)
        deadline = time.monotonic() + START_TIMEOUT_S
        while pending:
            for service, proc in self.processes.items():
                if proc.poll() is not None:
                    raise SiteError(
                        f"{service} exited with code {proc.returncode} while starting"
                        + (f"; see {self.log_dir / (service + '.log')}" if self.log_dir else "")
                    )
            for service, _instance in live_services(self._router, self.name, timeout_s=0.5):
                if service in pending:
                    pending.discard(service)
                    if on_ready is not None:
                        on_ready(service)
            if pending and time.monotonic() > deadline:
                raise SiteError(f"services not up after {START_TIMEOUT_S:g} s: {sorted(pending)}")
            if pending:
                time.sleep(0.1)

    def status(self) -> SiteStatus:
        assert self._router is not None, "the site is not started"
        live = live_services(self._router, self.name, timeout_s=0.5)
        return SiteStatus(
            site=self.name,
            router=list(self.listen),
            services=[LiveService(service=s, instance=i) for s, i in live],
            expected=self.expected,
        )

    def _serve_site_procedures(self, router: zenoh.Session) -> None:
        def reply(query: zenoh.Query, key: str, then_stop: bool) -> None:
            fmt = codec.wire_format(str(query.encoding) if query.encoding is not None else None)
            query.reply(key, codec.encode(self.status(), fmt), encoding=zenoh.Encoding(fmt))
            if then_stop:
                self.stopped.set()

        for procedure, then_stop in ((STATUS, False), (DOWN, True)):
            key = keys.rpc(self.name, procedure.service, procedure.name)

            def on_query(query: zenoh.Query, key: str = key, then_stop: bool = then_stop) -> None:
                reply(query, key, then_stop)

            self._queryables.append(router.declare_queryable(key, on_query, complete=True))

    def wait(self) -> None:
        """Block until ``down`` is called or SIGINT/SIGTERM arrives (main thread only)."""

        def _on_signal(_signum: int, _frame: object) -> None:
            self.stopped.set()

        signal.signal(signal.SIGTERM, _on_signal)
        signal.signal(signal.SIGINT, _on_signal)
        while not self.stopped.wait(0.2):
            dead = [s for s, p in self.processes.items() if p.poll() is not None]
            if dead:
                raise SiteError(f"service(s) exited: {dead}")

    def stop(self) -> None:
        """Stop every service (SIGTERM, then SIGKILL after the grace period) and the router."""
        for proc in self.processes.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for proc in self.processes.values():
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.processes.clear()
        for q in self._queryables:
            q.undeclare()
        self._queryables.clear()
        if self._router is not None:
            self._router.close()
            self._router = None
        for log in self._logs:
            log.close()
        self._logs.clear()
        self.stopped.set()
