"""Site commands: ``up``, ``down``, ``status``."""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import zenoh
from tqdm import tqdm

from deploy.cli_common import CliError, add_command, add_common, emit, site_client
from deploy.site import Site
from proto import codec
from proto.bus import DEFAULT_DATA_DIR, DEFAULT_ROUTER_ENDPOINT
from proto.client import connect
from proto.errors import LatticeTwinError
from proto.messages import Empty
from proto.site import DOWN, STATUS, SiteStatus


def cmd_up(args: argparse.Namespace) -> None:
    if args.detach:
        argv = [
            sys.executable,
            "-m",
            "deploy.cli",
            "up",
            "--site",
            args.site,
            "--listen",
            args.listen,
            "--data-dir",
            str(args.data_dir.resolve()),
        ]
        if args.logs:
            argv += ["--logs", str(args.logs)]
        # the detached site must not hold our stdout/stderr open: its own output goes to its log
        log: Any = subprocess.DEVNULL
        if args.logs:
            args.logs.mkdir(parents=True, exist_ok=True)
            log = (args.logs / "site.log").open("ab")
        proc = subprocess.Popen(
            argv, stdin=subprocess.DEVNULL, stdout=log, stderr=log, start_new_session=True
        )
        status = _wait_for_site(args.site, args.listen, proc)
        result = {"pid": proc.pid, "status": codec.to_jsonable(status)}
        emit(args, result, f"site {args.site} up on {args.listen} (pid {proc.pid})")
        return
    site = Site(name=args.site, listen=(args.listen,), log_dir=args.logs, data_dir=args.data_dir)
    bar = tqdm(total=len(site.expected), desc="starting services", unit="svc", file=sys.stderr)
    try:
        site.start(on_ready=lambda _s: _tick(bar))
    finally:
        bar.close()
    try:
        status = site.status()
        names = ", ".join(s.service for s in status.services) or "none"
        print(
            f"site {args.site} up on {args.listen}: {names}. "
            "Ctrl-C or `latticetwin down` stops it.",
            file=sys.stderr,
        )
        site.wait()
    finally:
        site.stop()
        print(f"site {args.site} stopped", file=sys.stderr)


def _tick(bar: tqdm[Any]) -> None:
    bar.update(1)


def _wait_for_site(site: str, endpoint: str, proc: subprocess.Popen[bytes]) -> SiteStatus:
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise CliError(f"the site process exited with code {proc.returncode}")
        try:
            with connect(site=site, endpoint=endpoint, timeout_s=2) as client:
                status = client.call(STATUS, Empty())
                if {s.service for s in status.services} >= set(status.expected):
                    return status
        except (LatticeTwinError, zenoh.ZError):
            pass
        time.sleep(0.5)
    raise CliError("the site did not come up within 90 s")


def cmd_down(args: argparse.Namespace) -> None:
    with site_client(args) as client:
        status = client.call(DOWN, Empty())
    emit(args, codec.to_jsonable(status), f"site {args.site} stopping")


def cmd_status(args: argparse.Namespace) -> None:
    with site_client(args) as client:
        status = client.call(STATUS, Empty())
    lines = [f"site {status.site} on {', '.join(status.router)}"]
    live = {s.service: s.instance for s in status.services}
    for name in status.expected:
        lines.append(f"  {name:<10} {'up   ' + live[name] if name in live else 'DOWN'}")
    emit(args, codec.to_jsonable(status), "\n".join(lines))


def add_commands(subs: Any) -> None:
    p = add_command(
        subs, "up", "start a local site: router plus every service", "latticetwin up", cmd_up
    )
    p.add_argument("--site", default="local", help="site name (default: local)")
    p.add_argument("--json", action="store_true", help="print the site's status as JSON")
    p.add_argument("--listen", default=DEFAULT_ROUTER_ENDPOINT, help="router endpoint to listen on")
    p.add_argument("--logs", type=Path, default=None, help="write service logs to this folder")
    p.add_argument(
        "--data-dir",
        type=Path,
        default=DEFAULT_DATA_DIR,
        help=f"the site's data folder: job stores, model registry (default: {DEFAULT_DATA_DIR})",
    )
    p.add_argument("--detach", action="store_true", help="return once the site is up")

    p = add_command(subs, "down", "stop a running site", "latticetwin down", cmd_down)
    add_common(p)
    p = add_command(
        subs, "status", "list the site's live services", "latticetwin status --json", cmd_status
    )
    add_common(p)
