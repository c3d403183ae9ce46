"""The hardware link's throughput and latency: twin events -> bridge process -> emulator.

A local site runs the bridge as its own process; the emulator (time scale 0: a macro is done
the moment it arrives, so the figures are the link's, not the robot's) listens on a loopback
WebSocket in this process; this process also plays the twin, publishing ``RobotEvent``s on
``lt/{site}/@v1/twin/evt/robots/0`` (goForward moves, the parity alternating), and listens for
the bridge's ``acked`` events. The bridge's macro table is the twin's own, compiled here for
the actions played and given to the bridge through its cache (the twin is not started).

Prints commands per second relayed (a burst queued at once, until its last acknowledgement)
and the end-to-end latency from publish to the acknowledgement on the bus (one command at a
time: median, p99).

    .venv/bin/python bench/bridge.py [--burst 1000] [--samples 300]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from deploy.site import Site, free_loopback_port
from proto import codec, keys
from proto.bridge import EVENT_TOPIC, LINK, STATUS, BridgeEvent, LinkRequest
from proto.client import connect
from proto.messages import Empty
from proto.twin import FootState, MacrosRequest, RobotEvent, StanceState
from services.bridge.emulator import Emulator
from services.bridge.macros import MacroTable, save_table
from services.bridge.settings import QUEUE_LIMIT
from services.twin.clips import compile_library
from services.twin.handlers import handle_macros
from services.twin.locomotion import BY_NAME

SITE = "bench-bridge"
TOKEN = "bench-token"
ACTION = "goForward"


def _event(n: int) -> RobotEvent:
    """The n-th event: a pickup (its stance the start), then goForward moves (return kind, so
    empty-handed), each leaving the other gripper moving."""
    feet = [
        FootState(i=0, j=0, h_half_voxels=0, yaw_quarter_turns=0),
        FootState(i=1, j=0, h_half_voxels=0, yaw_quarter_turns=0),
    ]
    return RobotEvent(
        time_s=9.0 * n, duration_s=9.0, robot=0, kind="pickup" if n == 0 else "return",
        action="pickup" if n == 0 else ACTION,
        stance=StanceState(feet=feet, heading_quarter_turns=0, moving=n % 2), block=None,
        cells=np.zeros((0, 3), dtype=np.int32),
    )  # fmt: skip


class Acks:
    """The bridge's acked events, by sequence number, with the time they arrived."""

    def __init__(self) -> None:
        self.at: dict[int, float] = {}
        self.cond = threading.Condition()

    def __call__(self, sample: zenoh.Sample) -> None:
        event = codec.decode(sample.payload.to_bytes(), BridgeEvent)
        if event.kind == "acked" and event.seq is not None:
            with self.cond:
                self.at[event.seq] = time.perf_counter()
                self.cond.notify_all()

    def wait(self, seq: int, timeout_s: float = 10.0) -> float:
        with self.cond:
            if not self.cond.wait_for(lambda: seq in self.at, timeout_s):
                raise TimeoutError(f"no ack of #{seq} within {timeout_s:g} s")
            return self.at[seq]


def run(burst: int, samples: int) -> None:
    library = compile_library(actions=[BY_NAME[ACTION]], key="bench-" + "0" * 58)
    table = handle_macros(MacrosRequest(), library.key, lambda: library)
    with tempfile.TemporaryDirectory(prefix="lt-bench-bridge-") as tmp:
        data = Path(tmp) / "data"
        save_table(data / "bridge" / "macros", table)
        site = Site(
            name=SITE, listen=(f"tcp/127.0.0.1:{free_loopback_port()}",), services=["bridge"],
            log_dir=Path(tmp) / "logs", data_dir=data,
        )  # fmt: skip
        emulator = Emulator(TOKEN, table=MacroTable(table), time_scale=0.0)
        with site, emulator, connect(site=SITE, endpoint=site.endpoint, timeout_s=10) as client:
            deadline = time.monotonic() + 30
            while not client.call(STATUS, Empty()).macro_table.loaded:
                if time.monotonic() > deadline:
                    raise TimeoutError("the bridge did not load its macro table")
                time.sleep(0.05)
            request = LinkRequest(
                robot="bench", url=emulator.url, token=TOKEN, hardware=True, twin_robot=0
            )
            client.call(LINK, request)
            while not client.call(STATUS, Empty()).robots[0].connected:
                time.sleep(0.02)
            acks = Acks()
            sub = client.session.declare_subscriber(keys.evt_any(SITE, "bridge", EVENT_TOPIC), acks)
            pub = client.session.declare_publisher(
                keys.evt(SITE, "twin", "robots", "0"), encoding=zenoh.Encoding(codec.MSGPACK),
                congestion_control=zenoh.CongestionControl.BLOCK,
            )  # fmt: skip
            try:
                frames = [codec.encode(_event(n)) for n in range(1 + samples + burst)]
                pub.put(frames[0])  # the pickup: its stance starts the translation
                latencies = []
                for n in range(1, samples + 1):  # one at a time: publish to ack
                    t0 = time.perf_counter()
                    pub.put(frames[n])
                    latencies.append(acks.wait(n) - t0)
                t0 = time.perf_counter()
                for frame in frames[samples + 1 :]:  # a burst, queued at once
                    pub.put(frame)
                t_last = acks.wait(samples + burst, timeout_s=120)
            finally:
                sub.undeclare()
                pub.undeclare()
            ran = len(emulator.executed())
    q = statistics.quantiles(latencies, n=100)
    print(
        f"bridge relay, loopback (bridge process, emulator at time scale 0, {ran} macros run):\n"
        f"  throughput: {burst} commands queued at once, {burst / (t_last - t0):,.0f} commands/s "
        f"relayed to their last acknowledgement\n"
        f"  latency publish -> acknowledgement on the bus, one at a time ({samples} commands): "
        f"median {statistics.median(latencies) * 1e3:.2f} ms, p99 {q[98] * 1e3:.2f} ms"
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--burst", type=int, default=1000, help=f"at most {QUEUE_LIMIT}")
    parser.add_argument("--samples", type=int, default=300, help="latency samples")
    args = parser.parse_args()
    if not 0 < args.burst <= QUEUE_LIMIT:
        parser.error(f"--burst must be 1..{QUEUE_LIMIT}: the bridge refuses beyond its queue")
    run(args.burst, args.samples)
