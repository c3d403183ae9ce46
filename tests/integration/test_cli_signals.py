"""A command that started a site and is sent SIGTERM stops the site's services before it
exits (a process manager's stop, a CI timeout): nothing it started keeps running."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

SERVICES = ("voxeliser", "stability", "planner", "evolver", "twin", "fleet", "bridge")


def _processes_naming(text: str) -> list[int]:
    """PIDs whose command line contains ``text`` (this test's own folder)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if text in cmdline and int(entry.name) != os.getpid():
            found.append(int(entry.name))
    return found


def test_sigterm_to_the_demo_stops_the_site_it_started(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = subprocess.Popen(
        [sys.executable, "-m", "deploy.cli", "demo", "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        data = str(out / "data")
        deadline = time.monotonic() + 120
        while len(_processes_naming(data)) < len(SERVICES):  # every service up
            assert proc.poll() is None, "the demo ended before its site was up"
            assert time.monotonic() < deadline, "the demo's site did not start"
            time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=90) == 128 + signal.SIGTERM
        deadline = time.monotonic() + 30
        while _processes_naming(data) and time.monotonic() < deadline:
            time.sleep(0.5)
        assert _processes_naming(data) == []
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in _processes_naming(str(out / "data")):
            os.kill(pid, signal.SIGKILL)
