"""The robots a bridge drives, from the site file's ``[robots.NAME]`` tables.

::

    [robots.milabot-1]
    url = "ws://127.0.0.1:8765"          # the robot's WebSocket (the emulator's in tests)
    token_file = "tokens/milabot-1"      # or token_env = "LT_TOKEN_MILABOT_1"
    hardware = true                      # the link is on: commands are relayed
    dry_run = false                      # print every packet instead of sending it
    twin_robot = 0                       # the robot id the twin's and fleet's events use
    calibration_zero_rad = [0, 0, 0, 0, 0]

``twin_robot`` defaults to the table's position in the file (the first robot is 0). A token file
is read relative to the robots file. A robot whose link is on needs a token: nothing without it
can drive the robot.
"""

from __future__ import annotations

import ipaddress
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final
from urllib.parse import urlsplit

from proto.bridge import N_JOINTS
from proto.errors import ServiceError
from proto.keys import KeyExprError, chunk

WS_SCHEMES: Final[tuple[str, ...]] = ("ws", "wss")


class RobotsFileError(ServiceError):
    """A robots table or link request that cannot be used (its field named)."""

    code = "bad_robot"


@dataclass(frozen=True)
class RobotConfig:
    """One robot's link settings."""

    name: str
    url: str
    token: str | None
    hardware: bool = False
    dry_run: bool = False
    twin_robot: int = 0
    calibration_zero_rad: tuple[float, ...] = field(default=(0.0,) * N_JOINTS)
    """Each joint's encoder reading at the twin's zero, radians: robot = twin + zero."""


def check_url(url: str, what: str = "url") -> str:
    """A ws:// or wss:// URL with a host and a port."""
    parts = urlsplit(url)
    if parts.scheme not in WS_SCHEMES or not parts.hostname:
        raise RobotsFileError(f"{url!r} is not a ws:// or wss:// URL with a host", what)
    try:
        port = parts.port
    except ValueError as exc:
        raise RobotsFileError(f"{url!r} has a bad port", what) from exc
    if port is None:
        raise RobotsFileError(f"{url!r} names no port", what)
    return url


def is_loopback(url: str) -> bool:
    """Whether the URL's host is a loopback address (or ``localhost``)."""
    host = urlsplit(url).hostname or ""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _token(name: str, table: dict[str, Any], base: Path) -> str | None:
    where = f"robots.{name}"
    if "token_file" in table and "token_env" in table:
        raise RobotsFileError("give token_file or token_env, not both", f"{where}.token_file")
    if "token_file" in table:
        path = Path(str(table["token_file"]))
        path = path if path.is_absolute() else base / path
        try:
            token = path.read_text().strip()
        except OSError as exc:
            raise RobotsFileError(f"cannot read {path}: {exc}", f"{where}.token_file") from exc
    elif "token_env" in table:
        token = os.environ.get(str(table["token_env"]), "").strip()
        if not token:
            raise RobotsFileError(f"${table['token_env']} is not set", f"{where}.token_env")
    else:
        return None
    if not token:
        raise RobotsFileError("the token is empty", f"{where}.token_file")
    return token


def calibration(value: object, what: str) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != N_JOINTS:
        raise RobotsFileError(f"give {N_JOINTS} angles in radians", what)
    try:
        return tuple(float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise RobotsFileError(f"give {N_JOINTS} angles in radians", what) from exc


_KEYS: Final[frozenset[str]] = frozenset(
    {"url", "token_file", "token_env", "hardware", "dry_run", "twin_robot", "calibration_zero_rad"}
)


def parse_robots(document: dict[str, Any], base: Path) -> list[RobotConfig]:
    """The ``[robots.NAME]`` tables of a parsed TOML document (other tables are the site's)."""
    tables = document.get("robots", {})
    if not isinstance(tables, dict):
        raise RobotsFileError("robots must be a table of [robots.NAME] tables", "robots")
    out: list[RobotConfig] = []
    for index, (name, table) in enumerate(tables.items()):
        where = f"robots.{name}"
        try:
            chunk(name, "robot name")
        except KeyExprError as exc:
            raise RobotsFileError(str(exc), where) from exc
        if not isinstance(table, dict):
            raise RobotsFileError("a robot is a table", where)
        unknown = sorted(set(table) - _KEYS)
        if unknown:
            raise RobotsFileError(f"unknown keys {unknown}", f"{where}.{unknown[0]}")
        if "url" not in table:
            raise RobotsFileError("a robot needs its url", f"{where}.url")
        config = RobotConfig(
            name=name,
            url=check_url(str(table["url"]), f"{where}.url"),
            token=_token(name, table, base),
            hardware=bool(table.get("hardware", False)),
            dry_run=bool(table.get("dry_run", False)),
            twin_robot=int(table.get("twin_robot", index)),
            calibration_zero_rad=calibration(
                table.get("calibration_zero_rad", [0.0] * N_JOINTS), f"{where}.calibration_zero_rad"
            ),
        )
        if config.hardware and config.token is None:
            raise RobotsFileError("a robot whose link is on needs a token", f"{where}.token_file")
        out.append(config)
    ids = [r.twin_robot for r in out]
    if len(set(ids)) != len(ids):
        raise RobotsFileError(f"two robots share a twin_robot id: {ids}", "robots")
    return out


def load_robots(path: Path) -> list[RobotConfig]:
    """The robots of a site file (or any TOML file with ``[robots.NAME]`` tables)."""
    try:
        document = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise RobotsFileError(f"cannot read {path}: {exc}", "robots") from exc
    return parse_robots(document, path.parent)
