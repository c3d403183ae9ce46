"""What every ``latticetwin`` command shares: the one-line error, output, the client, flags."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any

from tqdm import tqdm

from proto.bus import DEFAULT_ROUTER_ENDPOINT
from proto.client import connect
from proto.messages import Progress


class CliError(Exception):
    """A one-line reason to exit non-zero."""


def emit(args: argparse.Namespace, result: Any, human: str) -> None:
    """The full result as JSON on stdout with --json, else the human summary."""
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(human)


def site_client(args: argparse.Namespace) -> Any:
    """A client session to the site the flags name."""
    return connect(site=args.site, endpoint=args.connect, timeout_s=args.timeout)


def add_common(p: argparse.ArgumentParser) -> None:
    """--site, --connect, --timeout and --json, for every command that talks to a site."""
    p.add_argument("--site", default="local", help="site name (default: local)")
    p.add_argument(
        "--connect",
        default=DEFAULT_ROUTER_ENDPOINT,
        help=f"the site router's endpoint (default: {DEFAULT_ROUTER_ENDPOINT})",
    )
    p.add_argument("--timeout", type=float, default=60.0, help="per-call timeout, seconds")
    p.add_argument("--json", action="store_true", help="print the full result as JSON on stdout")


def add_command(
    subs: Any, name: str, help_: str, example: str, func: Callable[[argparse.Namespace], None]
) -> argparse.ArgumentParser:
    """A subcommand whose --help ends with an example."""
    p: argparse.ArgumentParser = subs.add_parser(
        name,
        help=help_,
        description=help_,
        epilog=f"example:\n  {example}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.set_defaults(func=func)
    return p


def run_job_with_bar(
    client: Any, procedure: Any, request: Any, desc: str, args: argparse.Namespace
) -> Any:
    """``client.run_job`` with its progress as a bar on stderr (none with ``--json``), waiting
    up to ``args.job_timeout`` seconds."""
    bar = tqdm(total=100, desc=desc, unit="%", disable=args.json)

    def on_progress(p: Progress) -> None:
        bar.set_postfix_str(f"{p.stage}: {p.message}"[:60])
        bar.n = round(100 * p.fraction_done)
        bar.refresh()

    try:
        return client.run_job(
            procedure, request, timeout_s=args.job_timeout, on_progress=on_progress
        )
    finally:
        bar.close()
