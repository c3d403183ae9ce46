"""``latticetwin``: the command line. Every command is a client of the bus, like any other tool.

Each command prints a human summary by default and its full result as JSON on stdout with
``--json``, writes files only under ``--out``, and exits non-zero with a one-line reason.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

import zenoh

from deploy import (
    cli_bridge,
    cli_evaluate,
    cli_evolver,
    cli_fleet,
    cli_planner,
    cli_site,
    cli_stability,
    cli_studio,
    cli_twin,
    cli_voxel,
)
from deploy.cli_common import CliError, add_command, emit
from deploy.site import SiteError
from proto.errors import LatticeTwinError


def cmd_demo(args: argparse.Namespace) -> None:
    from deploy.demo import run_demo, summary_text

    summary = run_demo(args.out, progress=not args.json)
    emit(args, summary, summary_text(summary))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="latticetwin",
        description="LatticeTwin: a physics-aware digital twin for robotic lattice assembly.",
        epilog=(
            "example:\n  latticetwin up --detach\n"
            "  latticetwin voxelise simple-bench --out out/\n  latticetwin down"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    subs = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    cli_site.add_commands(subs)
    cli_voxel.add_commands(subs)
    cli_stability.add_commands(subs)
    cli_planner.add_commands(subs)
    cli_evolver.add_commands(subs)
    cli_twin.add_commands(subs)
    cli_fleet.add_commands(subs)
    cli_bridge.add_commands(subs)
    cli_studio.add_commands(subs)
    cli_evaluate.add_commands(subs)
    p = add_command(
        subs,
        "demo",
        "run the whole pipeline on a local site and write a report",
        "latticetwin demo --out out/demo",
        cmd_demo,
    )
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="report folder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    return parser


def _exit_on_sigterm(signum: int, _frame: object) -> None:
    """SIGTERM as an exit: the command's ``with`` blocks unwind, so a site it started stops
    its services instead of leaving them running."""
    raise SystemExit(128 + signum)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    on_main_thread = threading.current_thread() is threading.main_thread()
    if on_main_thread and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _exit_on_sigterm)  # commands may set their own
    try:
        args.func(args)
    except (CliError, LatticeTwinError, SiteError, OSError, ValueError) as exc:
        print(f"latticetwin: error: {exc}", file=sys.stderr)
        return 1
    except zenoh.ZError:
        print(
            f"latticetwin: error: no site router answers at {getattr(args, 'connect', '')} "
            "(start a site with `latticetwin up`, or pass --connect)",
            file=sys.stderr,
        )
        return 1
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
