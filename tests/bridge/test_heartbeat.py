"""§7.1's long runs: a robot that goes silent is noticed by its missed heartbeats and
reconnected; the emulator runs as its own process from the command line."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from http import HTTPStatus
from pathlib import Path

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response
from websockets.sync.server import ServerConnection, serve

from proto.bridge import HEARTBEAT, ControlPacket, HelloPacket, decode_packet, encode_packet
from services.bridge import settings
from services.bridge.link import Link
from services.bridge.relay import macro_packet
from services.bridge.robots import RobotConfig
from tests.bridge.support import Events, metrics
from tests.bridge.test_link import forward
from tests.support import REPO_ROOT, free_port


def test_a_silent_robot_is_dropped_and_reconnected(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(settings, "HEARTBEAT_INTERVAL_S", 0.05)
    monkeypatch.setattr(settings, "HEARTBEAT_TIMEOUT_S", 0.3)
    connections: list[int] = []
    heartbeats: list[int] = []

    def robot(conn: ServerConnection) -> None:  # answers nothing after its HELLO
        connections.append(1)
        conn.send(encode_packet(HelloPacket(0)))
        try:
            for frame in conn:
                if decode_packet(frame) == ControlPacket(HEARTBEAT):
                    heartbeats.append(1)
        except ConnectionClosed:
            pass

    server = serve(robot, "127.0.0.1", 0, compression=None, ping_interval=None)
    thread = threading.Thread(target=server.serve_forever)
    thread.start()
    m, _ = metrics()
    events = Events()
    url = f"ws://127.0.0.1:{server.socket.getsockname()[1]}"
    link = Link(RobotConfig("r1", url, "t", hardware=True), m, events)
    link.start()
    try:
        events.wait(lambda: len(connections) >= 2, timeout_s=10)
        status = link.status()
    finally:
        link.stop()
        server.shutdown()
        thread.join(5)
    assert heartbeats and status.reconnects >= 1
    assert "silent" in events.kinds("disconnected")[0]["detail"]


def test_the_emulator_process_serves_until_sigterm(tmp_path: Path) -> None:
    token_file = tmp_path / "token"
    token_file.write_text("proc-token\n")
    port = free_port()
    argv = [sys.executable, "-m", "services.bridge.emulator", "--listen", f"127.0.0.1:{port}",
            "--token-file", str(token_file), "--time-scale", "0"]  # fmt: skip
    proc = subprocess.Popen(argv, cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    m, _ = metrics()
    events = Events()
    link = Link(RobotConfig("r1", f"ws://127.0.0.1:{port}", "proc-token", hardware=True), m, events)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().decode().startswith(f"READY ws://127.0.0.1:{port}")
        link.start()
        link.submit(macro_packet(forward(0)), "goForward")  # no table: unknown_macro, still DONE
        events.wait(link.idle)
        acked = events.kinds("acked")
    finally:
        link.stop()
        proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        assert proc.wait(10) == 0 and time.monotonic() - t0 < 5
        if proc.stdout is not None:
            proc.stdout.close()
    assert acked and acked[0]["detail"] == "unknown_macro"


def test_a_redirect_elsewhere_is_not_followed() -> None:
    """The bridge connects only where the robots file says, even when told to go elsewhere."""
    reached: list[int] = []

    def elsewhere(conn: ServerConnection) -> None:
        reached.append(1)
        conn.send(encode_packet(HelloPacket(0)))

    def redirect(conn: ServerConnection, _request: Request) -> Response:
        response = conn.respond(HTTPStatus.FOUND, "moved\n")
        response.headers["Location"] = target_url
        return response

    target = serve(elsewhere, "127.0.0.1", 0, compression=None, ping_interval=None)
    target_url = f"ws://127.0.0.1:{target.socket.getsockname()[1]}"
    front = serve(lambda c: None, "127.0.0.1", 0, process_request=redirect)
    threads = [threading.Thread(target=s.serve_forever) for s in (target, front)]
    for t in threads:
        t.start()
    m, _ = metrics()
    events = Events()
    url = f"ws://127.0.0.1:{front.socket.getsockname()[1]}"
    link = Link(RobotConfig("r1", url, "t", hardware=True), m, events)
    link.start()
    try:
        events.wait(lambda: "redirected" in link.status().last_error, timeout_s=10)
        status = link.status()
    finally:
        link.stop()
        for s in (target, front):
            s.shutdown()
        for t in threads:
            t.join(5)
    assert not status.connected and not events.kinds("connected")
