"""The hardware case of §5.3.3 on loopback: the cantilever planned, built by the twin, and every
planned move relayed by the bridge (a real process, given a robots file) over a real WebSocket
to the emulator, through a pause, a resume and a dropped connection."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time
import urllib.request
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from prometheus_client.parser import text_string_to_metric_families

from deploy.cli import main as cli_main
from deploy.site import Site
from proto import codec, keys
from proto.bridge import (
    EVENT_TOPIC,
    LINK,
    RESUME_ROBOT,
    SEND,
    STATUS,
    BridgeEvent,
    BridgeStatus,
    LinkRequest,
    LinkStatus,
    MacroPacket,
    RobotRequest,
    SendRequest,
)
from proto.client import Client, connect
from proto.fleet import BUILD as FLEET_BUILD
from proto.fleet import FleetBuildRequest, SceneStructure, VillageScene
from proto.messages import Empty
from proto.planner import PLAN, PlanRequest
from proto.procedures import info
from proto.twin import (
    BUILD,
    MACROS,
    BuildRequest,
    FootState,
    MacrosRequest,
    RobotEvent,
    StanceState,
)
from proto.voxeliser import VOXELISE, VoxeliseRequest
from services.bridge.emulator import Emulator
from services.bridge.macros import MacroTable
from tests.support import free_port

pytestmark = pytest.mark.integration

SITE = "bridge"
ROBOT = "milabot-1"
TOKEN = "cantilever-token"
TIME_SCALE = 0.002
"""A 9 s move in 18 ms: the cantilever's 220 moves in about 4 s."""
LOCOMOTION = ("walk", "return", "step_on")


@dataclass
class Rig:
    site: Site
    emulator: Emulator
    bridge: subprocess.Popen[bytes]
    events: list[BridgeEvent]
    lock: threading.Lock

    def seen(self, kind: str) -> list[BridgeEvent]:
        with self.lock:
            return [e for e in self.events if e.kind == kind]


def wait_for(test: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not test():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def robot_status(client: Client, name: str = ROBOT) -> LinkStatus:
    reply: BridgeStatus = client.call(STATUS, Empty())
    return next(r for r in reply.robots if r.robot == name)


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    root = tmp_path_factory.mktemp("bridge")
    (root / "token").write_text(TOKEN + "\n")
    site = Site(
        name=SITE,
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        services=["voxeliser", "stability", "planner", "twin", "fleet"],
        log_dir=root / "logs",
        data_dir=root / "data",
    )
    emulator = Emulator(TOKEN, time_scale=TIME_SCALE)
    events: list[BridgeEvent] = []
    lock = threading.Lock()
    bridge: subprocess.Popen[bytes] | None = None
    log = (root / "bridge.log").open("ab")
    with site, log:
        emulator.start()
        try:
            robots = root / "site.toml"
            robots.write_text(
                f'[robots.{ROBOT}]\nurl = "{emulator.url}"\ntoken_file = "token"\n'
                "hardware = true\ntwin_robot = 0\n"
            )
            argv = [*site.service_argv("bridge"), "--robots", str(robots)]
            bridge = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=log)
            with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:

                def on_event(sample: object) -> None:
                    event = codec.decode(sample.payload.to_bytes(), BridgeEvent)  # type: ignore[attr-defined]
                    with lock:
                        events.append(event)

                sub = client.session.declare_subscriber(
                    keys.evt_any(SITE, "bridge", EVENT_TOPIC), on_event
                )
                try:
                    # the firmware's table is generated from the same clip library (§5.3.2)
                    reply = client.call(MACROS, MacrosRequest(), timeout_s=600)
                    emulator.table = MacroTable(reply)

                    def bridge_ready() -> bool:
                        try:
                            status = client.call(STATUS, Empty(), timeout_s=5)
                        except Exception:
                            return False
                        return status.macro_table.loaded and all(r.connected for r in status.robots)

                    wait_for(bridge_ready, 60, "the bridge's macro table and link")
                    yield Rig(site, emulator, bridge, events, lock)
                finally:
                    sub.undeclare()
        finally:
            if bridge is not None:
                bridge.send_signal(signal.SIGTERM)
                try:
                    bridge.wait(10)
                except subprocess.TimeoutExpired:
                    bridge.kill()
                    bridge.wait()
            emulator.stop()


def test_the_cantilever_build_drives_the_emulator_through_pause_and_drop(rig: Rig) -> None:
    """§5.3.3: the whole cantilever, built by the fleet (fleet -> bridge -> emulator), every
    planned macro run once, in order, through a pause, a resume and a dropped connection."""
    with connect(site=SITE, endpoint=rig.site.endpoint, timeout_s=60) as client:
        voxels = client.call(VOXELISE, VoxeliseRequest(structure="cantilever-half"))
        plan = client.run_job(
            PLAN,
            PlanRequest(target=voxels.grid, name="cantilever-half", strategy="search"),
            timeout_s=300,
        )
        before = len(rig.emulator.executed())
        entry = SceneStructure(
            id="cantilever", name="cantilever-half", blocks=plan.structure.blocks, robots=1
        )
        scene = VillageScene(name="cantilever", structures=[entry])
        build = client.run_job(FLEET_BUILD, FleetBuildRequest(scene=scene), timeout_s=300)
        assert build.robots == ["cantilever:0"] and build.placements == len(plan.structure.blocks)
        moves = [e for e in build.events if e.kind in LOCOMOTION]
        gestures = [e for e in build.events if e.kind not in LOCOMOTION]
        assert len(moves) > 100 and gestures

        wait_for(lambda: len(rig.emulator.executed()) - before >= len(moves) // 4, 30, "a quarter")
        rig.emulator.pause()
        wait_for(lambda: bool(rig.seen("paused")), 10, "PAUSED on the bus")
        assert robot_status(client).paused
        held = len(rig.emulator.executed())
        time.sleep(0.2)
        assert len(rig.emulator.executed()) == held  # it stands still until resumed
        client.call(RESUME_ROBOT, RobotRequest(robot=ROBOT))
        wait_for(lambda: bool(rig.seen("resumed")), 10, "RESUMED on the bus")

        wait_for(lambda: len(rig.emulator.executed()) - before >= len(moves) // 2, 30, "a half")
        rig.emulator.drop()
        wait_for(lambda: robot_status(client).queue_depth == 0, 60, "the build to finish")
        status = robot_status(client)

    ran = rig.emulator.executed()[before:]
    assert [e.packet.action for e in ran if isinstance(e.packet, MacroPacket)] == [
        e.action for e in moves
    ]  # exactly the planned macros, in order: none lost, none repeated
    assert [e.seq for e in ran] == list(range(ran[0].seq, ran[0].seq + len(moves)))
    assert all(e.status == "done" and e.poses == 22 for e in ran)
    previous = {e.robot: e.stance for e in build.events[:1]}
    variants = []
    for e in build.events[1:]:
        if e.kind in LOCOMOTION:
            before_stance = previous[e.robot]
            variants.append(
                ("carrying" if e.kind == "walk" else "empty",
                 "a" if before_stance.moving == 1 else "b")
            )  # fmt: skip
        previous[e.robot] = e.stance
    assert [(e.packet.payload, e.packet.parity) for e in ran] == variants  # type: ignore[union-attr]
    assert status.reconnects >= 1 and status.counts["acked"] >= len(moves)
    assert sum(status.no_macro.values()) == len(gestures)
    assert set(status.no_macro) == {e.action for e in gestures}
    acked = [e for e in rig.seen("acked") if e.seq is not None and e.seq >= ran[0].seq]
    assert sorted({e.seq for e in acked}) == [e.seq for e in ran]
    assert rig.seen("disconnected") and len(rig.seen("connected")) >= 2


def test_the_twins_build_drives_the_emulator_the_same_way(rig: Rig) -> None:
    """The twin's own build job, played on its robots' key, runs every planned macro once, in
    order, as the fleet's does."""
    with connect(site=SITE, endpoint=rig.site.endpoint, timeout_s=60) as client:
        voxels = client.call(VOXELISE, VoxeliseRequest(structure="cantilever-half"))
        plan = client.run_job(
            PLAN,
            PlanRequest(target=voxels.grid, name="cantilever-half", strategy="search"),
            timeout_s=300,
        )
        before = len(rig.emulator.executed())
        build = client.run_job(
            BUILD, BuildRequest(name="cantilever", blocks=plan.structure.blocks), timeout_s=300
        )
        assert build.placements_done == build.placements_planned == len(plan.structure.blocks)
        moves = [e for e in build.events if e.kind in LOCOMOTION]
        wait_for(
            lambda: (
                len(rig.emulator.executed()) - before >= len(moves)
                and robot_status(client).queue_depth == 0
            ),
            60,
            "the twin's build on the robot",
        )
    ran = rig.emulator.executed()[before:]
    assert [e.packet.action for e in ran if isinstance(e.packet, MacroPacket)] == [
        e.action for e in moves
    ]


def test_a_wrong_token_is_refused_and_a_garbled_packet_is_dropped(rig: Rig) -> None:
    """Nothing without the robot's token drives it; garbage from the robot's side or on the
    bus is logged and dropped, and the bridge goes on."""
    with connect(site=SITE, endpoint=rig.site.endpoint, timeout_s=30) as client:
        intruder = LinkRequest(
            robot="intruder", url=rig.emulator.url, token="guess", hardware=True, twin_robot=7
        )
        client.call(LINK, intruder)
        wait_for(lambda: any(e.robot == "intruder" for e in rig.seen("refused")), 10, "refusal")
        refused = robot_status(client, "intruder")
        assert not refused.connected and "401" in refused.last_error
        client.call(LINK, LinkRequest(robot="intruder", hardware=False))
        assert robot_status(client).connected  # the robot's own link was never displaced

        client.session.put(keys.evt(SITE, "twin", "robots", "0"), b"\xc1 not an event")
        assert rig.emulator.inject(b"\x21\x00\x05")
        wait_for(lambda: bool(rig.seen("bad_packet")), 10, "the bad packet reported")
        sent = client.call(SEND, SendRequest(robot=ROBOT, cmd="ping"))
        wait_for(lambda: robot_status(client).last_acked_seq >= (sent.seq or 0), 10, "the ack")
        assert robot_status(client).connected and rig.bridge.poll() is None


def test_a_fleet_publisher_is_relayed_the_same_way(rig: Rig) -> None:
    """The fleet's robot states (issue 8) reach the robot exactly as the twin's do."""
    feet = [
        FootState(i=0, j=0, h_half_voxels=0, yaw_quarter_turns=0),
        FootState(i=1, j=0, h_half_voxels=0, yaw_quarter_turns=0),
    ]
    moves = [("pickup", "pickup", 0), ("return", "goForward", 1), ("walk", "goForward", 0)]
    ran = len(rig.emulator.executed())
    with connect(site=SITE, endpoint=rig.site.endpoint, timeout_s=30) as client:
        for n, (kind, action, moving) in enumerate(moves):
            event = RobotEvent(
                time_s=9.0 * n, duration_s=9.0, robot=0, kind=kind, action=action,
                stance=StanceState(feet=feet, heading_quarter_turns=0, moving=moving), block=None,
                cells=np.zeros((0, 3), dtype=np.int32),
            )  # fmt: skip
            client.session.put(keys.evt(SITE, "fleet", "robots", "0"), codec.encode(event))
        wait_for(lambda: len(rig.emulator.executed()) >= ran + 2, 10, "the fleet's two moves")
    got = [e.packet for e in rig.emulator.executed()[ran:]]
    assert got == [
        MacroPacket(got[0].seq, "goForward", "empty", "b", 0),
        MacroPacket(got[0].seq + 1, "goForward", "carrying", "a", 0),
    ]


def test_dry_run_status_and_metrics_from_the_command_line(
    rig: Rig, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--site", SITE, "--connect", rig.site.endpoint, "--json"]
    assert cli_main(["bridge", "dry-run", ROBOT, *common]) == 0
    assert json.loads(capsys.readouterr().out)["dry_run"] is True
    with connect(site=SITE, endpoint=rig.site.endpoint, timeout_s=30) as client:
        ran = len(rig.emulator.executed())
        client.call(SEND, SendRequest(robot=ROBOT, cmd="ping"))
        wait_for(lambda: bool(rig.seen("dry_run")), 10, "the dry-run print")
        assert len(rig.emulator.executed()) == ran  # printed, not sent
        assert "CMD" in rig.seen("dry_run")[-1].detail
        about = client.call(info("bridge"), Empty())
    assert cli_main(["bridge", "dry-run", ROBOT, "--off", *common]) == 0
    capsys.readouterr()
    with connect(site=SITE, endpoint=rig.site.endpoint, timeout_s=30) as client:
        wait_for(lambda: robot_status(client).connected, 10, "the link back on")
    assert cli_main(["bridge", "resume", ROBOT, *common]) == 0
    capsys.readouterr()
    assert cli_main(["bridge", "status", *common]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status["macro_table"]["loaded"] and status["macro_table"]["macros"] > 200
    assert about.metrics_port is not None
    url = f"http://127.0.0.1:{about.metrics_port}/metrics"
    body = urllib.request.urlopen(url, timeout=5).read().decode()
    samples = {
        (s.name, tuple(sorted(s.labels.items()))): s.value
        for f in text_string_to_metric_families(body)
        for s in f.samples
    }
    assert samples[("lt_bridge_link_up", (("robot", ROBOT),))] == 1
    assert samples[("lt_bridge_commands_total", (("outcome", "dry_run"), ("robot", ROBOT)))] == 1
    assert samples[("lt_bridge_commands_total", (("outcome", "acked"), ("robot", ROBOT)))] > 100
    assert ("lt_bridge_queue_depth", (("robot", ROBOT),)) in samples
    assert samples[("lt_bridge_ack_latency_seconds_count", ())] > 100
    assert Path(rig.site.log_dir or ".").is_dir()
