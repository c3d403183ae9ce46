"""``latticetwin studio``: the browser page where the pipeline runs (issue 11).

The studio is a client of the site like any other command. It joins the site the flags name
(a site file's router, with the file's TLS and an ``operator`` login where it has them); when
no router answers on a loopback endpoint and no site file was given, it starts a local site
there with the services it needs, and stops it again on the way out. It prints the page's
address and serves until Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, Final
from urllib.parse import urlparse

import zenoh

from deploy.cli_common import CliError, add_command
from deploy.site import Site
from deploy.sitefile import OPERATOR_ROLE, load_site
from proto.bus import DEFAULT_DATA_DIR, DEFAULT_ROUTER_ENDPOINT, BusConfig, open_session
from proto.client import Client, connect

STUDIO_SERVICES: Final[tuple[str, ...]] = (
    "voxeliser", "stability", "planner", "evolver", "twin", "fleet", "bridge",
)  # fmt: skip
"""The services the studio's page calls: load, analyse, supports, plan and evolve, the robots'
build, the village's fleet and the hardware link."""

LOOPBACK_HOSTS: Final[frozenset[str]] = frozenset({"127.0.0.1", "localhost", "::1"})


@contextmanager
def site_file_client(path: Path, timeout_s: float) -> Iterator[Client]:
    """A client of the site a site file describes, logged in as the operator where the
    router asks for a login."""
    site_file = load_site(path)
    security = site_file.client_security(OPERATOR_ROLE)
    config = BusConfig(connect=tuple(site_file.router.endpoints), security=security)
    session = open_session(config)
    try:
        yield Client(session, site_file.site.name, timeout_s=timeout_s)
    finally:
        session.close()


def _is_loopback(endpoint: str) -> bool:
    """True for a ``tcp/HOST:PORT`` endpoint on this machine's loopback."""
    proto, _, address = endpoint.partition("/")
    host = urlparse(f"//{address}").hostname
    return proto == "tcp" and host in LOOPBACK_HOSTS


def serve_studio(
    args: argparse.Namespace,
    stop: threading.Event,
    on_ready: Callable[[str], None] = print,
    on_note: Callable[[str], None] = print,
) -> None:
    """Join (or start) the site, serve the studio until ``stop`` is set, stop what started.

    ``on_ready`` gets the page's address once it serves; ``on_note`` a line when a local
    site is started."""
    from services.studio import Studio  # viser is imported only by this command

    with ExitStack() as stack:
        if args.site_file is not None:
            client = stack.enter_context(site_file_client(args.site_file, args.timeout))
        else:
            try:
                client = stack.enter_context(
                    connect(site=args.site, endpoint=args.connect, timeout_s=args.timeout)
                )
            except zenoh.ZError as exc:
                if not _is_loopback(args.connect):
                    raise CliError(f"no site router answers at {args.connect}") from exc
                on_note(f"no site at {args.connect}: starting one ({', '.join(STUDIO_SERVICES)})")
                site = Site(
                    name=args.site,
                    listen=(args.connect,),
                    services=list(STUDIO_SERVICES),
                    log_dir=args.logs,
                    data_dir=args.data_dir,
                )
                site.start()
                stack.callback(site.stop)
                client = stack.enter_context(
                    connect(site=args.site, endpoint=site.endpoint, timeout_s=args.timeout)
                )
        studio = Studio(client, host=args.host, port=args.port, structure=args.structure)
        stack.callback(studio.stop)
        on_ready(studio.url)
        while not stop.wait(0.5):
            pass


def cmd_studio(args: argparse.Namespace) -> None:
    stop = threading.Event()

    def on_signal(_signum: int, _frame: Any) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        serve_studio(
            args, stop, on_ready=lambda url: print(f"studio: {url}  (Ctrl-C stops)", flush=True)
        )
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def add_commands(subs: Any) -> None:
    p = add_command(
        subs,
        "studio",
        "serve the studio page on 127.0.0.1 (load, analyse, plan or evolve, play, village, "
        "hardware link)",
        "latticetwin studio --port 8080",
        cmd_studio,
    )
    p.add_argument("--site", default="local", help="site name (default: local)")
    p.add_argument(
        "--connect",
        default=DEFAULT_ROUTER_ENDPOINT,
        help=f"the site router's endpoint; a local site starts here if none answers "
        f"(default: {DEFAULT_ROUTER_ENDPOINT})",
    )
    p.add_argument(
        "--site-file",
        type=Path,
        default=None,
        help="join the site a site file describes (its router, TLS and operator login)",
    )
    p.add_argument("--port", type=int, default=None, help="the page's port (default: a free one)")
    p.add_argument(
        "--host", default="127.0.0.1", help="address the page binds (default: 127.0.0.1)"
    )
    p.add_argument("--structure", default="simple-bench", help="the benchmark the page opens on")
    p.add_argument("--timeout", type=float, default=60.0, help="per-call timeout, seconds")
    p.add_argument(
        "--data-dir",
        type=Path,
        default=DEFAULT_DATA_DIR,
        help=f"a started site's data folder (default: {DEFAULT_DATA_DIR})",
    )
    p.add_argument("--logs", type=Path, default=None, help="a started site's log folder")
