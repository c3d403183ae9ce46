"""A site across three network namespaces joined by veth pairs: the secured router on a hub,
the voxeliser and stability on an edge machine, and a client on a third machine that
voxelises and analyses through them. Skipped where namespaces cannot be made (not root)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from proto.bus import CREDENTIALS_ENV, ROLE_ENV, TLS_CA_ENV
from tests.integration.test_security import write_secured_site
from tests.support import REPO_ROOT

pytestmark = pytest.mark.integration

SITE = "netns"
HUB, EDGE, CLIENT = "10.231.1.1", "10.231.1.2", "10.231.2.2"
HUB_TO_CLIENT = "10.231.2.1"
PORT = 7447
UP_WAIT_S = 60.0


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10, check=False)


def _must(*args: str) -> None:
    run = _ip(*args)
    if run.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {run.stderr.strip()}")


@dataclass
class Namespaces:
    hub: str
    edge: str
    client: str

    def exec(self, ns: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", ns, *argv]


@pytest.fixture(scope="module")
def namespaces() -> Iterator[Namespaces]:
    if shutil.which("ip") is None:
        pytest.skip("network namespaces: the `ip` command (iproute2) is not installed")
    if os.geteuid() != 0:
        pytest.skip("network namespaces: creating them needs root (CAP_NET_ADMIN)")
    tag = f"lt{os.getpid() % 100000}"
    ns = Namespaces(f"{tag}-hub", f"{tag}-edge", f"{tag}-cli")
    probe = _ip("netns", "add", ns.hub)
    if probe.returncode != 0:
        pytest.skip(f"network namespaces cannot be created here: {probe.stderr.strip()}")
    made = [ns.hub]
    try:
        for name in (ns.edge, ns.client):
            _must("netns", "add", name)
            made.append(name)
        for peer, ns_peer, hub_addr, peer_addr in (
            ("e", ns.edge, HUB, EDGE),
            ("c", ns.client, HUB_TO_CLIENT, CLIENT),
        ):
            hub_end, peer_end = f"{tag}h{peer}", f"{tag}{peer}h"
            _must("link", "add", hub_end, "type", "veth", "peer", "name", peer_end)
            _must("link", "set", hub_end, "netns", ns.hub)
            _must("link", "set", peer_end, "netns", ns_peer)
            _must("-n", ns.hub, "addr", "add", f"{hub_addr}/24", "dev", hub_end)
            _must("-n", ns_peer, "addr", "add", f"{peer_addr}/24", "dev", peer_end)
            _must("-n", ns.hub, "link", "set", hub_end, "up")
            _must("-n", ns_peer, "link", "set", peer_end, "up")
            _must("-n", ns_peer, "route", "add", "default", "via", hub_addr)
        for name in made:
            _must("-n", name, "link", "set", "lo", "up")
        forward = subprocess.run(
            ["ip", "netns", "exec", ns.hub, "sysctl", "-qw", "net.ipv4.ip_forward=1"],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
        assert forward.returncode == 0, forward.stderr
        yield ns
    finally:
        for name in made:
            _ip("netns", "del", name)
    assert not {ns.hub, ns.edge, ns.client} & set(_ip("netns", "list").stdout.split())


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_router_services_and_client_on_three_hosts(namespaces: Namespaces, tmp_path: Path) -> None:
    path = write_secured_site(
        tmp_path,
        SITE,
        HUB,
        PORT,
        {"hub": HUB, "edge": EDGE},
        {"voxeliser": "edge", "stability": "edge"},
    )
    endpoint = f"tls/{HUB}:{PORT}"
    cli = [sys.executable, "-m", "deploy.cli"]
    logs = tmp_path / "logs"
    started: list[subprocess.Popen[bytes]] = []
    try:
        for ns, argv in (
            (namespaces.hub, [*cli, "router", "--site", str(path), "--logs", str(logs / "hub")]),
            (namespaces.edge, [*cli, "up", "--site", str(path), "--host", "edge", "--logs",
                               str(logs / "edge")]),
        ):  # fmt: skip
            log = (tmp_path / f"{ns}.out").open("wb")
            started.append(
                subprocess.Popen(
                    namespaces.exec(ns, argv),
                    cwd=REPO_ROOT,
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=log,
                )
            )
            log.close()
        certs = tmp_path / "certs"
        env = {
            **os.environ,
            TLS_CA_ENV: str(certs / "ca.pem"),
            CREDENTIALS_ENV: str(certs / "credentials-operator.txt"),
            ROLE_ENV: "operator",
        }
        deadline = time.monotonic() + UP_WAIT_S
        live: set[str] = set()
        while time.monotonic() < deadline and not live >= {"voxeliser", "stability"}:
            for proc in started:
                assert proc.poll() is None, (tmp_path / f"{namespaces.hub}.out").read_text()
            status = subprocess.run(
                namespaces.exec(
                    namespaces.client,
                    [
                        *cli,
                        "status",
                        "--site",
                        SITE,
                        "--connect",
                        endpoint,
                        "--json",
                        "--timeout",
                        "5",
                    ],
                ),
                cwd=REPO_ROOT,
                env=env,
                capture_output=True,
                text=True,
                timeout=30,
            )
            if status.returncode == 0:
                live = {s["service"] for s in json.loads(status.stdout)["services"]}
            else:
                time.sleep(0.5)
        assert live >= {"voxeliser", "stability"}, (tmp_path / f"{namespaces.edge}.out").read_text()
        example = REPO_ROOT / "examples" / "01_voxelise_over_bus.py"
        run = subprocess.run(
            namespaces.exec(
                namespaces.client,
                [sys.executable, str(example), "archway", "--site", SITE, "--connect", endpoint],
            ),
            cwd=REPO_ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert run.returncode == 0, run.stderr
        assert "archway:" in run.stdout and "stand on the ground" in run.stdout
        # the same machine without credentials is refused by the router
        del env[CREDENTIALS_ENV], env[ROLE_ENV]
        refused = subprocess.run(
            namespaces.exec(
                namespaces.client,
                [*cli, "status", "--site", SITE, "--connect", endpoint, "--timeout", "5"],
            ),
            cwd=REPO_ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert refused.returncode == 1
    finally:
        for proc in reversed(started):
            _stop(proc)
