"""Command-line settings every service process shares: site, bus endpoints, metrics, data.

Services call ``add_service_arguments`` in their ``__main__`` and ``bus_from_args`` to turn the
parsed flags into a ``BusConfig``; the launcher passes the same flags to every process.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import zenoh

from proto.bus import (
    CREDENTIALS_ENV,
    DEFAULT_DATA_DIR,
    DEFAULT_ROUTER_ENDPOINT,
    ROLE_ENV,
    TLS_CA_ENV,
    BusConfig,
    BusSecurity,
    CredentialsError,
    ServiceRuntime,
    security_from_env,
)
from proto.observe import DEFAULT_METRICS_HOST, configure_logging, logger


def add_service_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--site", default="local", help="site name (a key chunk)")
    parser.add_argument(
        "--mode", default="client", choices=["client", "peer"], help="Zenoh session mode"
    )
    parser.add_argument(
        "--connect",
        action="append",
        default=None,
        help=f"router endpoint to connect to (repeatable; default {DEFAULT_ROUTER_ENDPOINT})",
    )
    parser.add_argument(
        "--listen", action="append", default=[], help="endpoint to listen on (peer mode)"
    )
    parser.add_argument(
        "--metrics-port", type=int, default=0, help="Prometheus port (0: any free port; -1: off)"
    )
    parser.add_argument(
        "--metrics-host", default=DEFAULT_METRICS_HOST, help="address /metrics binds to"
    )
    parser.add_argument(
        "--data-dir",
        type=Path,
        default=DEFAULT_DATA_DIR,
        help=f"the site's data folder; job stores go in <data-dir>/<service>/ "
        f"(default {DEFAULT_DATA_DIR}/, relative to the working directory)",
    )
    parser.add_argument(
        "--threads", type=int, default=None, help="handler threads (default: the service's own)"
    )
    parser.add_argument(
        "--tls-ca",
        type=Path,
        default=None,
        help=f"CA certificate the router's TLS certificate is checked against (or ${TLS_CA_ENV})",
    )
    parser.add_argument(
        "--credentials",
        type=Path,
        default=None,
        help=f"credentials file of role:password lines (or ${CREDENTIALS_ENV}); needs --role",
    )
    parser.add_argument(
        "--role", default=None, help=f"the user this service logs in as (or ${ROLE_ENV})"
    )


def security_from_args(args: argparse.Namespace) -> BusSecurity | None:
    """TLS and credentials from the flags; the environment fills what the flags leave out."""
    from_env = security_from_env()
    ca: Path | None = args.tls_ca or (from_env.ca_certificate if from_env else None)
    if args.credentials is None and args.role is None:
        if from_env is not None and from_env.user is not None:
            return BusSecurity(ca, from_env.user, from_env.password)
        return BusSecurity(ca_certificate=ca) if ca is not None else None
    if args.credentials is None or args.role is None:
        raise CredentialsError("--credentials and --role go together")
    return BusSecurity.for_role(args.credentials, args.role, ca)


def bus_from_args(args: argparse.Namespace) -> BusConfig:
    return BusConfig(
        mode=args.mode,
        connect=tuple(args.connect or [DEFAULT_ROUTER_ENDPOINT]),
        listen=tuple(args.listen),
        security=security_from_args(args),
    )


def metrics_port_from_args(args: argparse.Namespace) -> int | None:
    port: int = args.metrics_port
    return None if port < 0 else port


def data_dir_from_args(args: argparse.Namespace) -> Path:
    """The data folder, made absolute so the logs name the file that is used."""
    data_dir: Path = args.data_dir
    return data_dir.resolve()


def run_or_exit(runtime: ServiceRuntime) -> int:
    """Run a service; a router that cannot be reached or a port in use is one log line and
    exit code 1, not a traceback."""
    try:
        runtime.run()
    except (zenoh.ZError, OSError) as exc:
        logger().error("service_failed", reason=f"{type(exc).__name__}: {exc}")
        return 1
    return 0


def service_main(
    service: str, build: Callable[..., ServiceRuntime], argv: list[str] | None = None
) -> int:
    """What every ``python -m services.<name>`` does: flags, JSON logs, serve until stopped.

    ``build(site, bus, metrics_port, metrics_host)`` returns the service's runtime; its job
    store goes under ``--data-dir`` unless ``build`` named a folder itself.
    """
    parser = argparse.ArgumentParser(
        prog=f"python -m services.{service}",
        description=f"Run the {service} service until SIGTERM or Ctrl-C.",
    )
    add_service_arguments(parser)
    args = parser.parse_args(argv)
    configure_logging(service)
    try:
        bus = bus_from_args(args)
    except CredentialsError as exc:
        logger().error("service_failed", reason=str(exc))
        return 1
    runtime = build(args.site, bus, metrics_port_from_args(args), args.metrics_host)
    if runtime.data_dir is None:
        runtime.data_dir = data_dir_from_args(args)
    if args.threads is not None:
        runtime.threads = args.threads
    return run_or_exit(runtime)
