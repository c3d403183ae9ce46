"""``latticetwin bridge status|dry-run|resume|link``: the hardware link (§5.3.2)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from deploy.cli_common import CliError, add_command, add_common, emit, site_client
from proto import codec
from proto.bridge import (
    DRY_RUN,
    LINK,
    RESUME_ROBOT,
    STATUS,
    DryRunRequest,
    LinkRequest,
    LinkStatus,
    RobotRequest,
)
from proto.messages import Empty


def link_line(s: LinkStatus) -> str:
    """One robot's link in one line."""
    state = "dry run" if s.dry_run else ("on" if s.hardware else "off")
    up = "connected" if s.connected else "not connected"
    counts = ", ".join(f"{k} {v}" for k, v in s.counts.items() if v)
    missing = ", ".join(f"{a} x{n}" for a, n in sorted(s.no_macro.items()))
    line = (
        f"{s.robot} (twin robot {s.twin_robot}) {s.url}: link {state}, {up}"
        f"{', PAUSED' if s.paused else ''}; queue {s.queue_depth} ({s.in_flight} in flight), "
        f"last #{s.last_seq}, acked #{s.last_acked_seq}; {counts or 'no commands'}; "
        f"{s.reconnects} reconnects"
    )
    if s.last_error:
        line += f"; last error: {s.last_error}"
    if missing:
        line += f"\n    no macro: {missing}"
    return line


def cmd_status(args: argparse.Namespace) -> None:
    with site_client(args) as client:
        reply = client.call(STATUS, Empty())
    t = reply.macro_table
    table = (
        f"macro table {t.library_key[:12]} (model {t.model_hash[:12]}): {t.macros} macros for "
        f"{t.actions} actions, {len(t.missing)} variants without one"
        f"{' (from the cache)' if t.from_cache else ''}"
        if t.loaded
        else "no macro table yet (the twin has not answered macros)"
    )
    lines = [table] + [link_line(s) for s in reply.robots]
    if not reply.robots:
        lines.append("no robots (give the bridge --robots FILE, or latticetwin bridge link)")
    emit(args, codec.to_jsonable(reply), "\n".join(lines))


def cmd_dry_run(args: argparse.Namespace) -> None:
    with site_client(args) as client:
        reply = client.call(DRY_RUN, DryRunRequest(robot=args.robot, on=not args.off))
    emit(args, codec.to_jsonable(reply), link_line(reply))


def cmd_resume(args: argparse.Namespace) -> None:
    with site_client(args) as client:
        reply = client.call(RESUME_ROBOT, RobotRequest(robot=args.robot))
    emit(args, codec.to_jsonable(reply), f"RESUME sent\n{link_line(reply)}")


def cmd_link(args: argparse.Namespace) -> None:
    token = None
    if args.token_file is not None:
        try:
            token = Path(args.token_file).read_text().strip()
        except OSError as exc:
            raise CliError(f"cannot read {args.token_file}: {exc}") from None
    hardware = True if args.on else (False if args.off else None)
    request = LinkRequest(
        robot=args.robot, url=args.url, token=token, hardware=hardware, twin_robot=args.twin_robot
    )
    with site_client(args) as client:
        reply = client.call(LINK, request)
    emit(args, codec.to_jsonable(reply), link_line(reply))


def add_commands(subs: Any) -> None:
    p = add_command(
        subs,
        "bridge",
        "the hardware link to the robots (§5.3.2): links, dry run, resume",
        "latticetwin bridge status",
        lambda a: None,
    )
    bsubs = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    q = add_command(
        bsubs,
        "status",
        "every robot's link, queue and commands, and the macro table",
        "latticetwin bridge status --json",
        cmd_status,
    )
    add_common(q)
    q = add_command(
        bsubs,
        "dry-run",
        "print every packet for ROBOT instead of sending it (--off: send again)",
        "latticetwin bridge dry-run milabot-1",
        cmd_dry_run,
    )
    add_common(q)
    q.add_argument("robot", help="the robot's name (its [robots.NAME] table)")
    q.add_argument("--off", action="store_true", help="leave dry-run mode")
    q = add_command(
        bsubs,
        "resume",
        "release ROBOT's macro paused mid-sequence",
        "latticetwin bridge resume milabot-1",
        cmd_resume,
    )
    add_common(q)
    q.add_argument("robot", help="the robot's name")
    q = add_command(
        bsubs,
        "link",
        "add a robot or change its link (a URL on loopback or the robots file's own)",
        "latticetwin bridge link milabot-1 --url ws://127.0.0.1:8765 --token-file tok --on",
        cmd_link,
    )
    add_common(q)
    q.add_argument("robot", help="the robot's name")
    q.add_argument("--url", default=None, help="the robot's WebSocket, ws://HOST:PORT")
    q.add_argument("--token-file", default=None, help="file holding the robot's token")
    q.add_argument("--twin-robot", type=int, default=None, help="its robot id in twin events")
    onoff = q.add_mutually_exclusive_group()
    onoff.add_argument("--on", action="store_true", help="turn the hardware link on")
    onoff.add_argument("--off", action="store_true", help="turn the hardware link off")
