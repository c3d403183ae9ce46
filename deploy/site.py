"""A site on this machine: the router (if it lives here) plus this host's services as spawned
processes.

``Site.start`` opens the router, spawns each service that has a process
(``services/<name>/__main__.py``) with ``subprocess`` (never fork: a forked child of a process
with an open Zenoh session hangs), and waits for their liveliness tokens. ``Site.stop`` sends
SIGTERM, waits, kills what is left, and closes the router. The router session also serves the
site's own procedures, ``status`` and ``down``, so ``latticetwin status`` and
``latticetwin down`` reach a site started in another terminal. Every service gets the site's
data folder (``--data-dir``), where its job store lives (ARCHITECTURE.md, Long work).

``Site.from_file`` starts the part of a site file (``deploy/sites/*.toml``) that belongs on one
host: the router only where ``[router] host`` names it, the services placed there, each with
its metrics port, role and credentials. With ``restart=True`` the launcher supervises like
systemd's ``Restart=on-failure``: a service that dies is started again after a backoff, and
as its job store lives in the data folder, every result it had finished is still there.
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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Final

import zenoh

from deploy.security import missing_files, router_security
from deploy.sitefile import SERVICE_ROLE, SiteFile
from proto import codec, keys
from proto.bus import (
    DEFAULT_DATA_DIR,
    DEFAULT_ROUTER_ENDPOINT,
    BusConfig,
    BusSecurity,
    live_services,
    open_session,
    router_config,
)
from proto.site import DOWN, STATUS, LiveService, SiteStatus

START_TIMEOUT_S: Final[float] = 60.0
"""How long ``start`` waits for every service's liveliness token."""

STOP_GRACE_S: Final[float] = 10.0
"""How long a service has to exit after SIGTERM before it is killed."""

RESTART_BACKOFF_S: Final[float] = 0.5
"""Wait before restarting a service that died; doubled after each quick death."""

RESTART_BACKOFF_MAX_S: Final[float] = 10.0
"""The longest wait between restarts (systemd's ``RestartSec`` in the generated units is 2 s)."""

RESTART_STABLE_S: Final[float] = 30.0
"""A service that ran this long before dying is restarted after the shortest backoff again."""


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
    run_router: bool = True
    """Open the router here; False: the services connect to ``connect`` on another host."""
    connect: Sequence[str] | None = None
    """Endpoints services and the launcher dial (default: the first ``listen`` endpoint)."""
    router_security: BusSecurity | None = None
    """TLS, user dictionary and access control of the router (None: loopback, none)."""
    site_file: SiteFile | None = None
    """The site file this part comes from: how the launcher logs in (as a service) to watch
    liveliness when the router is on another host."""
    service_args: Mapping[str, Sequence[str]] = field(default_factory=dict)
    """Extra flags per service (metrics port, role, credentials, Ray address, robots file)."""
    restart: bool = False
    """Supervise: start a service that dies again, with backoff (the systemd units' policy)."""
    skipped: Sequence[str] = ()
    """Services the site file places here that have no process in this checkout yet."""

    def __post_init__(self) -> None:
        keys.chunk(self.name, "site")
        self._router: zenoh.Session | None = None
        self._watch: zenoh.Session | None = None
        self._queryables: list[zenoh.Queryable[None]] = []
        self._logs: list[IO[bytes]] = []
        self._supervisor: threading.Thread | None = None
        self._stopping = threading.Event()
        self.restarts: dict[str, int] = {}
        """How many times each service was restarted by the supervisor."""
        self.stopped = threading.Event()

    @classmethod
    def from_file(
        cls,
        site: SiteFile,
        path: Path,
        host: str,
        log_dir: Path | None = None,
        restart: bool = False,
    ) -> Site:
        """The part of the site in ``path`` that runs on ``host``."""
        runnable = set(services_with_process())
        placed = site.services_on(host)
        services = [s for s in placed if s in runnable]
        run_router = site.router.host == host
        return cls(
            name=site.site.name,
            listen=tuple(site.router.listen),
            connect=tuple(site.router.endpoints),
            services=services,
            log_dir=log_dir,
            metrics_host=site.hosts[host].address,
            data_dir=site.site.data_dir,
            run_router=run_router,
            router_security=router_security(site) if run_router else None,
            site_file=site,
            service_args={s: site_service_args(site, path, s) for s in services},
            restart=restart,
            skipped=[s for s in placed if s not in runnable],
        )

    @property
    def endpoint(self) -> str:
        return self.connect[0] if self.connect else self.listen[0]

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
        self._stopping.clear()
        missing = missing_files(self.router_security) if self.run_router else []
        if missing:
            raise SiteError(f"{missing[0]} is missing: generate it with `latticetwin certs`")
        if self.run_router:
            try:
                self._router = open_session(router_config(self.listen, self.router_security))
            except zenoh.ZError as exc:
                raise SiteError(f"cannot open the router on {list(self.listen)}: {exc}") from exc
            self._watch = self._router
            self._serve_site_procedures(self._router)
        try:
            if self._watch is None:
                self._watch = self._open_watch()
            for service in self.expected:
                self.processes[service] = self._spawn(service)
            self._wait_ready(on_ready)
            if self.restart:
                self._supervisor = threading.Thread(
                    target=self._supervise, name=f"site-{self.name}-supervisor", daemon=True
                )
                self._supervisor.start()
        except BaseException:
            self.stop()
            raise

    def _open_watch(self) -> zenoh.Session:
        """A client session to the site's router on another host, to watch liveliness."""
        bus = BusConfig(
            connect=tuple(self.connect or self.listen[:1]),
            connect_timeout_ms=int(START_TIMEOUT_S * 1000),
            security=(self.site_file.client_security(SERVICE_ROLE) if self.site_file else None)
            or BusSecurity(),
        )
        try:
            return open_session(bus)
        except zenoh.ZError as exc:
            raise SiteError(f"no site router answers at {list(bus.connect)}: {exc}") from exc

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
            *self.service_args.get(service, ()),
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
        assert self._watch is not None
        pending = set(self.expected)
        deadline = time.monotonic() + START_TIMEOUT_S
        while pending:
            for service, proc in self.processes.items():
                if proc.poll() is not None:
                    raise SiteError(
                        f"{service} exited with code {proc.returncode} while starting"
                        + (f"; see {self.log_dir / (service + '.log')}" if self.log_dir else "")
                    )
            for service, _instance in live_services(self._watch, self.name, timeout_s=0.5):
                if service in pending:
                    pending.discard(service)
                    if on_ready is not None:
                        on_ready(service)
            if pending and time.monotonic() > deadline:
                raise SiteError(f"services not up after {START_TIMEOUT_S:g} s: {sorted(pending)}")
            if pending:
                time.sleep(0.1)

    def _supervise(self) -> None:
        """Restart dead services with backoff until ``stop`` (runs on its own thread)."""
        backoff = dict.fromkeys(self.expected, RESTART_BACKOFF_S)
        started = dict.fromkeys(self.expected, time.monotonic())
        due: dict[str, float] = {}
        while not self._stopping.wait(0.2):
            now = time.monotonic()
            for service, proc in list(self.processes.items()):
                if proc.poll() is None:
                    continue
                if service not in due:
                    if now - started[service] > RESTART_STABLE_S:
                        backoff[service] = RESTART_BACKOFF_S
                    due[service] = now + backoff[service]
                    self._note(
                        f"{service} exited with code {proc.returncode}; "
                        f"restarting in {backoff[service]:g} s"
                    )
                elif now >= due[service]:
                    del due[service]
                    self.processes[service] = self._spawn(service)
                    started[service] = now
                    backoff[service] = min(2 * backoff[service], RESTART_BACKOFF_MAX_S)
                    self.restarts[service] = self.restarts.get(service, 0) + 1
                    self._note(f"{service} restarted (pid {self.processes[service].pid})")

    def _note(self, line: str) -> None:
        """One supervisor line in the site's log (stderr without a log folder)."""
        stamp = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        if self.log_dir is not None:
            with (self.log_dir / "supervisor.log").open("a") as log:
                log.write(f"{stamp} {line}\n")
        else:
            print(f"{stamp} {line}", file=sys.stderr)

    def status(self) -> SiteStatus:
        assert self._watch is not None, "the site is not started"
        live = live_services(self._watch, self.name, timeout_s=0.5)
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
            if self.restart:
                continue
            dead = [s for s, p in self.processes.items() if p.poll() is not None]
            if dead:
                raise SiteError(f"service(s) exited: {dead}")

    def stop(self) -> None:
        """Stop every service (SIGTERM, then SIGKILL after the grace period) and the router."""
        self._stopping.set()
        if self._supervisor is not None:
            self._supervisor.join()
            self._supervisor = None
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
        if self._watch is not None and self._watch is not self._router:
            self._watch.close()
        self._watch = None
        if self._router is not None:
            self._router.close()
            self._router = None
        for log in self._logs:
            log.close()
        self._logs.clear()
        self.stopped.set()


def site_service_args(site: SiteFile, path: Path, service: str) -> list[str]:
    """The flags a site file gives one service beyond site, router and data folder: its
    metrics port, threads, TLS CA, credentials and role; the planner's Ray address; the
    bridge's robots (read from the site file itself)."""
    section = site.services[service]
    args = ["--metrics-port", str(section.metrics_port)]
    if section.threads is not None:
        args += ["--threads", str(section.threads)]
    if site.router.tls is not None:
        args += ["--tls-ca", str(site.router.tls.ca_certificate.resolve())]
    if site.router.auth is not None:
        args += [
            "--credentials",
            str(site.router.auth.credentials_file.resolve()),
            "--role",
            site.role_of(service),
        ]
    if service == "planner" and site.site.ray_address:
        args += ["--ray-address", site.site.ray_address]
    if service == "bridge" and site.robots:
        args += ["--robots", str(path.resolve())]
    return args
