"""Site commands: ``up``, ``down``, ``status``, ``router``, and the files a site deployment
needs: ``certs``, ``systemd``, ``prometheus``.

``up --site`` takes a site name (the local default) or a site file (``deploy/sites/*.toml``);
with a file, ``--host`` names the part of the site this machine runs.
"""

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
from deploy.scrape import scrape_config
from deploy.security import generate_certs, router_config_text, router_names
from deploy.site import Site
from deploy.sitefile import ROLES, load_site
from deploy.units import host_units
from proto import codec
from proto.bus import DEFAULT_DATA_DIR, DEFAULT_ROUTER_ENDPOINT
from proto.client import connect
from proto.errors import LatticeTwinError
from proto.messages import Empty
from proto.site import DOWN, STATUS, SiteStatus


def _site_file(value: str) -> Path | None:
    """The site file ``--site`` names, or None when it names a site (the local default)."""
    path = Path(value)
    if value.endswith(".toml") or path.is_file():
        return path
    return None


def _site_from_args(args: argparse.Namespace) -> tuple[Site, str]:
    """The launcher for ``up``/``router`` and the endpoint its status answers on."""
    path = _site_file(args.site)
    if path is None:
        if args.host is not None:
            raise CliError("--host needs a site file: --site deploy/sites/NAME.toml")
        site = Site(
            name=args.site,
            listen=(args.listen,),
            log_dir=args.logs,
            data_dir=args.data_dir,
            restart=args.supervise,
        )
        return site, args.listen
    site_file = load_site(path)
    host = args.host or site_file.default_host()
    site = Site.from_file(site_file, path, host, log_dir=args.logs, restart=args.supervise)
    return site, site.endpoint


def cmd_up(args: argparse.Namespace) -> None:
    path = _site_file(args.site)
    if args.detach and path is not None:
        raise CliError("--detach runs a local site; with a site file use --supervise or systemd")
    if args.detach:
        argv = [sys.executable, "-m", "deploy.cli", "up", "--site", args.site]
        argv += ["--listen", args.listen, "--data-dir", str(args.data_dir.resolve())]
        if args.supervise:
            argv.append("--supervise")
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
        if path is not None:
            raise CliError(
                "--detach runs a local site; with a site file use --supervise or systemd"
            )
        status = _wait_for_site(args.site, args.listen, proc)
        result = {"pid": proc.pid, "status": codec.to_jsonable(status)}
        emit(args, result, f"site {args.site} up on {args.listen} (pid {proc.pid})")
        return
    site, endpoint = _site_from_args(args)
    if args.only_router:
        site.services = []
        if not site.run_router:
            raise CliError("the site file places the router on another host")
    for service in site.skipped:
        print(f"{service}: not in this checkout yet, skipped", file=sys.stderr)
    bar = tqdm(total=len(site.expected), desc="starting services", unit="svc", file=sys.stderr)
    try:
        site.start(on_ready=lambda _s: _tick(bar))
    finally:
        bar.close()
    try:
        status = site.status()
        here = set(site.expected)
        names = ", ".join(s.service for s in status.services if s.service in here) or "none"
        print(
            f"site {site.name} up on {endpoint}: {names}. "
            + ("Ctrl-C or `latticetwin down` stops it." if site.run_router else "Ctrl-C stops it."),
            file=sys.stderr,
        )
        site.wait()
    finally:
        site.stop()
        print(f"site {site.name} stopped", file=sys.stderr)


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


def cmd_router(args: argparse.Namespace) -> None:
    """``up`` for the router's host with no services: what the router's systemd unit runs."""
    args.host = load_site(Path(args.site)).router.host
    args.only_router = True
    args.detach = False
    cmd_up(args)


def cmd_certs(args: argparse.Namespace) -> None:
    names: list[str] = list(args.name)
    if args.site is not None:
        names = [*router_names(load_site(args.site)), *names]
    if not names:
        names = ["127.0.0.1", "localhost"]
    files = generate_certs(args.out, names, ROLES, overwrite=args.force)
    result = {
        "ca_certificate": str(files.ca_certificate),
        "certificate": str(files.certificate),
        "private_key": str(files.private_key),
        "credentials_file": str(files.credentials_file),
        "role_files": {r: str(p) for r, p in files.role_files.items()},
        "names": names,
    }
    emit(
        args,
        result,
        f"CA, router certificate for {', '.join(names)} and credentials for "
        f"{', '.join(ROLES)} in {args.out}/ (keep them out of git)",
    )


def cmd_systemd(args: argparse.Namespace) -> None:
    site_file = load_site(args.site)
    host = args.host or site_file.default_host()
    units = host_units(site_file, args.site, host, Path.cwd())
    args.out.mkdir(parents=True, exist_ok=True)
    for name, text in units.items():
        (args.out / name).write_text(text)
    target = next(n for n in units if n.endswith(".target"))
    emit(
        args,
        {"host": host, "units": sorted(str(args.out / n) for n in units)},
        f"{len(units)} units for {host} in {args.out}/: copy them to /etc/systemd/system/, then "
        f"`systemctl daemon-reload && systemctl enable --now {target}`",
    )


def cmd_router_config(args: argparse.Namespace) -> None:
    text = router_config_text(load_site(args.site))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    emit(args, {"file": str(args.out)}, f"router configuration in {args.out}")


def cmd_prometheus(args: argparse.Namespace) -> None:
    text = scrape_config(load_site(args.site))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    emit(args, {"file": str(args.out)}, f"scrape configuration in {args.out}")


def _add_launch_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the site's status as JSON")
    p.add_argument("--logs", type=Path, default=None, help="write service logs to this folder")
    p.add_argument(
        "--supervise",
        action="store_true",
        help="restart a service that dies, with backoff (as the systemd units do)",
    )


def add_commands(subs: Any) -> None:
    p = add_command(
        subs,
        "up",
        "start a site on this machine: router plus services (a site file's part for --host)",
        "latticetwin up --site deploy/sites/village-example.toml --host edge-a --supervise",
        cmd_up,
    )
    p.add_argument(
        "--site",
        default="local",
        help="site name (default: local), or a site file deploy/sites/NAME.toml",
    )
    p.add_argument("--host", default=None, help="with a site file: the host this machine is")
    p.add_argument("--listen", default=DEFAULT_ROUTER_ENDPOINT, help="router endpoint to listen on")
    p.add_argument(
        "--data-dir",
        type=Path,
        default=DEFAULT_DATA_DIR,
        help=f"the site's data folder: job stores, model registry (default: {DEFAULT_DATA_DIR})",
    )
    p.add_argument("--detach", action="store_true", help="return once the site is up")
    _add_launch_flags(p)
    p.set_defaults(only_router=False)

    p = add_command(
        subs,
        "router",
        "run only the router of a site file (what its systemd unit runs)",
        "latticetwin router --site deploy/sites/village-example.toml",
        cmd_router,
    )
    p.add_argument("--site", required=True, help="the site file")
    _add_launch_flags(p)

    p = add_command(
        subs,
        "certs",
        "generate a CA, the router's TLS certificate and a password per role",
        "latticetwin certs --site deploy/sites/village-example.toml --out certs",
        cmd_certs,
    )
    p.add_argument("--out", type=Path, required=True, help="folder for the files (not in git)")
    p.add_argument("--site", type=Path, default=None, help="site file: the router's addresses")
    p.add_argument(
        "--name", action="append", default=[], help="another address or host name (repeatable)"
    )
    p.add_argument("--force", action="store_true", help="replace an existing CA")
    p.add_argument("--json", action="store_true", help="print the files written as JSON")

    p = add_command(
        subs,
        "systemd",
        "write the systemd units of one host of a site (restart on failure)",
        "latticetwin systemd --site deploy/sites/village-example.toml --host hub --out units",
        cmd_systemd,
    )
    p.add_argument("--site", type=Path, required=True, help="the site file")
    p.add_argument("--host", default=None, help="the host (default: the site's only one)")
    p.add_argument("--out", type=Path, required=True, help="folder for the unit files")
    p.add_argument("--json", action="store_true", help="print the files written as JSON")

    p = add_command(
        subs,
        "router-config",
        "write the Zenoh configuration the site's router opens with (TLS, users, access control)",
        "latticetwin router-config --site deploy/sites/village-example.toml --out router.json5",
        cmd_router_config,
    )
    p.add_argument("--site", type=Path, required=True, help="the site file")
    p.add_argument("--out", type=Path, required=True, help="the JSON5 file to write")
    p.add_argument("--json", action="store_true", help="print the file written as JSON")

    p = add_command(
        subs,
        "prometheus",
        "write the Prometheus scrape configuration of a site",
        "latticetwin prometheus --site deploy/sites/village-example.toml --out prometheus.yml",
        cmd_prometheus,
    )
    p.add_argument("--site", type=Path, required=True, help="the site file")
    p.add_argument("--out", type=Path, required=True, help="the prometheus.yml to write")
    p.add_argument("--json", action="store_true", help="print the file written as JSON")

    p = add_command(subs, "down", "stop a running site", "latticetwin down", cmd_down)
    add_common(p)
    p = add_command(
        subs, "status", "list the site's live services", "latticetwin status --json", cmd_status
    )
    add_common(p)
