"""One service as a real process: SIGTERM and SIGINT stop it cleanly, its token goes away."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

import pytest
import zenoh

from proto import keys
from proto.bus import BusConfig, live_services, session_scope
from tests.support import REPO_ROOT

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_stops_the_service_and_its_token_goes(router_endpoint: str, sig: int) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.voxeliser", "--site", "sig", "--connect", router_endpoint],
        cwd=REPO_ROOT,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        with session_scope(BusConfig(connect=(router_endpoint,))) as session:
            gone = threading.Event()

            def on_change(sample: zenoh.Sample) -> None:
                if sample.kind == zenoh.SampleKind.DELETE:
                    gone.set()

            watcher = session.liveliness().declare_subscriber(
                keys.alive_all("sig"), on_change, history=True
            )
            deadline = time.monotonic() + 30
            found = live_services(session, "sig", 0.5)
            while not found and time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.1)
                found = live_services(session, "sig", 0.5)
            assert found, f"the service never announced itself (exit code {proc.poll()})"
            proc.send_signal(sig)
            assert proc.wait(10) == 0
            assert gone.wait(5), "the liveliness token outlived the process"
            watcher.undeclare()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    _out, err = proc.communicate()
    events = [line for line in err.splitlines() if line.startswith("{")]
    assert any('"service_stopped"' in e for e in events), err
