"""systemd units for one host of a site: the router (where it lives) and each service.

Every unit restarts its process on failure (``Restart=on-failure``, ``RestartSec=2``), stops
it with SIGTERM (the services' clean shutdown) and runs from the repository folder with the
virtual environment that generated it, so every machine needs both at the same path (as the
Ray cluster does, ``deploy/ray/README.md``). A site's units are grouped by
``latticetwin-{site}.target``: ``systemctl start latticetwin-village.target``.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Final

from deploy.site import Site
from deploy.sitefile import SiteFile

RESTART_SEC: Final[int] = 2
"""systemd's wait before a restart (the in-process supervisor backs off from 0.5 s)."""

STOP_TIMEOUT_S: Final[int] = 15
"""Longer than a service's own grace for running jobs, shorter than an operator's patience."""


def unit_name(site: str, part: str) -> str:
    return f"latticetwin-{site}-{part}.service"


def _unit(
    description: str, exec_start: list[str], workdir: Path, after: list[str], target: str
) -> str:
    return "\n".join(
        [
            "[Unit]",
            f"Description={description}",
            f"After=network-online.target {' '.join(after)}".rstrip(),
            "Wants=network-online.target",
            f"PartOf={target}",
            "",
            "[Service]",
            "Type=simple",
            f"WorkingDirectory={workdir}",
            "Environment=PYTHONUNBUFFERED=1",
            f"ExecStart={shlex.join(exec_start)}",
            "Restart=on-failure",
            f"RestartSec={RESTART_SEC}",
            "KillSignal=SIGTERM",
            f"TimeoutStopSec={STOP_TIMEOUT_S}",
            "",
            "[Install]",
            f"WantedBy={target}",
            "",
        ]
    )


def host_units(site: SiteFile, path: Path, host: str, workdir: Path) -> dict[str, str]:
    """File name -> text of every unit ``host`` runs, plus the site's target."""
    name = site.site.name
    target = f"latticetwin-{name}.target"
    launcher = Site.from_file(site, path, host)
    units: dict[str, str] = {}
    after: list[str] = []
    if site.router.host == host:
        router = unit_name(name, "router")
        units[router] = _unit(
            f"LatticeTwin router ({name} site)",
            [sys.executable, "-m", "deploy.cli", "router", "--site", str(path.resolve())],
            workdir,
            [],
            target,
        )
        after = [router]
    for service in launcher.expected:
        units[unit_name(name, service)] = _unit(
            f"LatticeTwin {service} ({name} site)",
            launcher.service_argv(service),
            workdir,
            after,
            target,
        )
    units[target] = "\n".join(
        [
            "[Unit]",
            f"Description=LatticeTwin {name} site: the part on {host}",
            f"Wants={' '.join(sorted(u for u in units if u != target))}",
            "",
            "[Install]",
            "WantedBy=multi-user.target",
            "",
        ]
    )
    return units
