"""``latticetwin evaluate [--quick]``: Chapter 6 regenerated through the site (issue 14).

Joins the site the flags name, or, when no router answers on a loopback endpoint (or none is
given), starts a local site of the services the benchmarks ask and stops it again; then runs
the sections and writes ``OUT/index.html`` and ``OUT/index.md`` with the figures beside the
thesis's values (``deploy.evaluate``, ``deploy.evaluate_report``).
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import sys
from pathlib import Path
from typing import Any

from deploy.cli_common import CliError, add_command, emit
from deploy.evaluate import FULL, QUICK, SECTIONS, check_sections, run_evaluation
from proto.bus import DEFAULT_ROUTER_ENDPOINT


def _sections(text: str | None) -> list[str]:
    if text is None:
        return list(SECTIONS)
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise CliError(f"--only names no section: choose from {', '.join(SECTIONS)}")
    try:
        return check_sections(names)
    except ValueError as exc:
        raise CliError(str(exc)) from exc


def cmd_evaluate(args: argparse.Namespace) -> None:
    sections = _sections(args.only)
    profile = QUICK if args.quick else FULL
    if args.seeds is not None:
        if not args.seeds or any(s < 0 for s in args.seeds):
            raise CliError("--seeds takes one or more non-negative integers")
        profile = dataclasses.replace(profile, seeds=tuple(args.seeds))

    def note(line: str) -> None:
        if not args.json:
            print(f"evaluate: {line}", file=sys.stderr, flush=True)

    def on_term(_signum: int, _frame: Any) -> None:
        raise KeyboardInterrupt  # unwinds the run, so a started site's services are stopped

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        results = run_evaluation(
            args.out, profile, sections, site=args.site, endpoint=args.connect, note=note
        )
    finally:
        signal.signal(signal.SIGTERM, previous)
    index = args.out / "index.html"
    summary: dict[str, Any] = {
        "report": str(index),
        "markdown": str(args.out / "index.md"),
        "profile": profile.name,
        "sections": list(results["sections"]),
        "seconds": results["total_s"],
        "commit": results["commit"],
    }
    emit(args, summary, f"wrote {index} ({profile.name}, {results['total_s']:.0f} s)")


def add_commands(subs: Any) -> None:
    p = add_command(
        subs,
        "evaluate",
        "run Chapter 6's benchmarks through the site and write a report beside the thesis",
        "latticetwin evaluate --quick --out report",
        cmd_evaluate,
    )
    p.add_argument(
        "--quick", action="store_true", help="the small profile (minutes; the policy capped)"
    )
    p.add_argument("--out", type=Path, default=Path("report"), help="report folder")
    p.add_argument(
        "--only",
        default=None,
        help=f"comma-separated sections to run (default: all): {', '.join(SECTIONS)}",
    )
    p.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        help="the policy's seeds (default: 0 1 quick, 0 1 2 full)",
    )
    p.add_argument("--site", default="local", help="site name (default: local)")
    p.add_argument(
        "--connect",
        default=DEFAULT_ROUTER_ENDPOINT,
        help="the site router's endpoint; a local site starts there if none answers on "
        f"loopback (default: {DEFAULT_ROUTER_ENDPOINT})",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


__all__ = ["add_commands", "cmd_evaluate"]
