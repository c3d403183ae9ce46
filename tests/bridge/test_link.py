"""A link and the emulator over a real WebSocket on loopback: order, acknowledgements,
reconnects without loss or repeats, pause and resume, tokens, bad packets, backpressure."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator

import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect
from websockets.sync.server import ServerConnection, serve

from proto.bridge import (
    DonePacket,
    HelloPacket,
    LinkRequest,
    MacroCommand,
    MacroPacket,
    SendRequest,
    decode_packet,
    encode_packet,
)
from services.bridge.emulator import Emulator
from services.bridge.link import Link
from services.bridge.relay import Relay, macro_packet
from services.bridge.robots import RobotConfig, RobotsFileError
from tests.bridge.support import Events, metrics, small_table
from tests.support import free_port

TOKEN = "s3cret-token"


@pytest.fixture
def emulator() -> Iterator[Emulator]:
    with Emulator(TOKEN, table=small_table(), time_scale=0.0005) as emu:
        yield emu


def forward(i: int) -> MacroCommand:
    return MacroCommand(action="goForward", payload="empty", parity="a" if i % 2 else "b")


def started(link: Link) -> Link:
    link.start()
    return link


def test_commands_run_in_order_and_are_acknowledged(emulator: Emulator) -> None:
    m, registry = metrics()
    events = Events()
    link = started(Link(RobotConfig("r1", emulator.url, TOKEN, hardware=True), m, events))
    try:
        for i in range(40):
            assert link.submit(macro_packet(forward(i)), "goForward").outcome == "sent"
        events.wait(link.idle)
    finally:
        link.stop()
    ran = emulator.executed()
    assert [e.seq for e in ran] == list(range(1, 41))
    assert all(e.status == "done" and e.poses == 22 for e in ran)
    assert [isinstance(e.packet, MacroPacket) and e.packet.parity for e in ran[:2]] == ["b", "a"]
    acks = events.kinds("acked")
    assert [a["seq"] for a in acks] == list(range(1, 41)) and all(a["latency_s"] > 0 for a in acks)
    labels = {"robot": "r1"}
    for outcome in ("acked", "sent"):
        counted = registry.get_sample_value(
            "lt_bridge_commands_total", {**labels, "outcome": outcome}
        )
        assert counted == 40
    assert registry.get_sample_value("lt_bridge_ack_latency_seconds_count") == 40
    assert registry.get_sample_value("lt_bridge_queue_depth", labels) == 0
    assert registry.get_sample_value("lt_bridge_link_up", labels) == 0  # stopped


def test_a_dropped_connection_loses_and_repeats_nothing(emulator: Emulator) -> None:
    m, _ = metrics()
    events = Events()
    emulator.time_scale = 0.002
    link = started(Link(RobotConfig("r1", emulator.url, TOKEN, hardware=True), m, events))
    try:
        for i in range(60):
            link.submit(macro_packet(forward(i)), "goForward")
            if i in (15, 40):
                events.wait(lambda n=i: len(emulator.executed()) >= n - 8)
                emulator.drop()
        events.wait(link.idle, timeout_s=20)
        status = link.status()
    finally:
        link.stop()
    seqs = [e.seq for e in emulator.executed()]
    assert seqs == list(range(1, 61))  # none lost, none run twice, in order
    assert status.reconnects >= 2 and status.counts["acked"] == 60
    assert len(events.kinds("disconnected")) >= 2 and len(events.kinds("connected")) >= 3
    assert sorted(a["seq"] for a in events.kinds("acked")) == list(range(1, 61))


def test_pause_shows_and_resume_continues(emulator: Emulator) -> None:
    m, _ = metrics()
    events = Events()
    link = started(Link(RobotConfig("r1", emulator.url, TOKEN, hardware=True), m, events))
    try:
        emulator.time_scale = 0.01
        for i in range(6):
            link.submit(macro_packet(forward(i)), "goForward")
        events.wait(lambda: len(emulator.executed()) >= 2)
        emulator.pause()
        events.wait(lambda: bool(events.kinds("paused")))
        held = len(emulator.executed())
        assert link.status().paused and held < 6
        link.resume()
        events.wait(lambda: bool(events.kinds("resumed")) and link.idle())
        assert not link.status().paused
    finally:
        link.stop()
    assert [e.seq for e in emulator.executed()] == list(range(1, 7))
    paused = events.kinds("paused")[0]["seq"]
    assert held < paused <= 6  # it paused inside a macro, which finished after the resume


def test_a_client_without_the_token_is_refused(emulator: Emulator) -> None:
    with pytest.raises(InvalidStatus) as refused:
        connect(emulator.url, proxy=None, open_timeout=2)
    assert refused.value.response.status_code == 401
    assert json.loads(refused.value.response.body)["code"] == "unauthorized"
    m, _ = metrics()
    events = Events()
    link = started(Link(RobotConfig("r1", emulator.url, "wrong", hardware=True), m, events))
    try:
        link.submit(macro_packet(forward(0)), "goForward")
        events.wait(lambda: len(events.kinds("refused")) >= 2)
        status = link.status()
    finally:
        link.stop()
    assert not status.connected and "401" in status.last_error and status.queue_depth == 1
    assert emulator.executed() == [] and emulator.state.refused >= 3


def test_the_emulator_runs_a_repeated_sequence_number_once(emulator: Emulator) -> None:
    headers = {"Authorization": f"Bearer {TOKEN}", "X-LT-Session": "s1"}
    with connect(emulator.url, additional_headers=headers, proxy=None) as ws:
        assert decode_packet(ws.recv(timeout=2)) == HelloPacket(0, small_table().tag)
        frame = encode_packet(MacroPacket(1, "goForward", "empty", "a", 0))
        ws.send(frame)
        assert decode_packet(ws.recv(timeout=2)) == DonePacket(1)
        ws.send(frame)
        assert decode_packet(ws.recv(timeout=2)) == DonePacket(1)
        ws.send(b"\x00garbage")  # dropped and logged; the connection stays
        ws.send(encode_packet(MacroPacket(2, "fly", "empty", "a", 0)))
        assert decode_packet(ws.recv(timeout=2)) == DonePacket(2, "unknown_macro")
    assert [e.seq for e in emulator.executed()] == [1, 2] and emulator.state.bad_packets == 1


def test_a_malformed_packet_from_the_robot_is_dropped_and_the_link_stays_up() -> None:
    got: list[bytes] = []

    def robot(conn: ServerConnection) -> None:
        conn.send(encode_packet(HelloPacket(0)))
        conn.send(b"\xffnot a packet")
        for frame in conn:
            packet = decode_packet(frame)
            got.append(bytes(frame))
            if isinstance(packet, MacroPacket):
                conn.send(b"\x21\x00")  # a truncated DONE
                conn.send(encode_packet(DonePacket(packet.seq)))

    server = serve(robot, "127.0.0.1", 0, compression=None, ping_interval=None)
    thread = threading.Thread(target=server.serve_forever)
    thread.start()
    m, _ = metrics()
    events = Events()
    url = f"ws://127.0.0.1:{server.socket.getsockname()[1]}"
    link = started(Link(RobotConfig("r1", url, TOKEN, hardware=True), m, events))
    try:
        link.submit(macro_packet(forward(0)), "goForward")
        link.submit(macro_packet(forward(1)), "goForward")
        events.wait(link.idle)
        status = link.status()
    finally:
        link.stop()
        server.shutdown()
        thread.join(5)
    assert len(events.kinds("bad_packet")) == 3 and status.counts["acked"] == 2
    assert status.reconnects == 0 and len(events.kinds("connected")) == 1


def test_a_full_queue_refuses_and_counts_never_blocks() -> None:
    m, registry = metrics()
    events = Events()
    url = f"ws://127.0.0.1:{free_port()}"  # nothing listens: the robot is unreachable
    link = started(Link(RobotConfig("r1", url, TOKEN, hardware=True), m, events, queue_limit=2))
    try:
        outcomes = [link.submit(macro_packet(forward(i)), "goForward").outcome for i in range(3)]
        status = link.status()
    finally:
        link.stop()
    assert outcomes == ["sent", "sent", "rejected"]
    assert status.queue_depth == 2 and status.last_seq == 2 and not status.connected
    assert len(events.kinds("backpressure")) == 1
    labels = {"robot": "r1", "outcome": "rejected"}
    assert registry.get_sample_value("lt_bridge_commands_total", labels) == 1
    assert registry.get_sample_value("lt_bridge_queue_depth", {"robot": "r1"}) == 2


def test_dry_run_prints_every_packet_and_sends_nothing(capsys: pytest.CaptureFixture[str]) -> None:
    m, _ = metrics()
    events = Events()
    url = f"ws://127.0.0.1:{free_port()}"
    link = started(Link(RobotConfig("r1", url, TOKEN, dry_run=True), m, events))
    try:
        for i in range(3):
            link.submit(macro_packet(forward(i)), "goForward")
        events.wait(link.idle)
        status = link.status()
    finally:
        link.stop()
    printed = capsys.readouterr().out
    assert printed.count("bridge_dry_run") == 3 and "MACRO #3 goForward" in printed
    assert encode_packet(MacroPacket(1, "goForward", "empty", "b", 0)).hex() in printed
    assert status.counts["dry_run"] == 3 and status.counts["sent"] == 0
    assert not events.kinds("connected")


def test_joints_are_converted_against_the_calibration_zero() -> None:
    m, _ = metrics()
    events = Events()
    zero = (0.5, -0.25, 0.0, 0.125, 1.0)
    emulator = Emulator(TOKEN, table=small_table(), time_scale=0.0, calibration_zero_rad=zero)
    emulator.start()
    config = RobotConfig("r1", emulator.url, TOKEN, hardware=True, calibration_zero_rad=zero)
    relay = Relay([config], m, events)
    relay.set_table(small_table().reply, from_cache=False)
    relay.start()
    try:
        twin = [0.1, 0.2, 0.3, 0.4, 0.5]
        sent = relay.send(SendRequest(robot="r1", joint_angles_rad=twin, move_time_s=0.01))
        assert sent.outcome == "sent" and sent.seq == 1
        missing = relay.send(
            SendRequest(robot="r1", macro=MacroCommand(action="turnLeft", payload="carrying",
                                                        parity="b"))
        )  # fmt: skip
        assert missing.outcome == "no_macro" and "6 mm" in missing.reason
        events.wait(lambda: relay.links()["r1"].idle() and len(emulator.executed()) == 1)
        ran = emulator.executed()[0].packet
        with pytest.raises(RobotsFileError):
            relay.link(LinkRequest(robot="r1", url="ws://10.1.2.3:8765"))
        with pytest.raises(RobotsFileError):
            relay.send(SendRequest(robot="r1"))
    finally:
        relay.stop()
        emulator.stop()
    assert emulator.state.pose_rad == pytest.approx(twin, abs=1e-6)
    assert ran.joint_angles_rad == pytest.approx(
        [q + z for q, z in zip(twin, zero, strict=True)], abs=1e-6
    )


def test_a_new_url_moves_the_link_and_off_closes_it(emulator: Emulator) -> None:
    m, registry = metrics()
    events = Events()
    config = RobotConfig("r1", emulator.url, TOKEN, hardware=True)
    link = started(Link(config, m, events))
    with Emulator(TOKEN, table=small_table(), time_scale=0.0) as other:
        try:
            link.submit(macro_packet(forward(0)), "goForward")
            events.wait(link.idle)
            link.reconfigure(RobotConfig("r1", other.url, TOKEN, hardware=True))
            events.wait(lambda: other.connected())
            link.submit(macro_packet(forward(1)), "goForward")
            events.wait(link.idle)
            link.reconfigure(RobotConfig("r1", other.url, TOKEN, hardware=False))
            events.wait(lambda: not link.status().connected)
            off = registry.get_sample_value("lt_bridge_link_up", {"robot": "r1"})
        finally:
            link.stop()
        assert [e.seq for e in other.executed()] == [2]
    assert [e.seq for e in emulator.executed()] == [1] and off == 0
