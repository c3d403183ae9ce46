"""A stand-in for the robot's ESP32 firmware: the bridge's protocol over a real WebSocket.

The emulator accepts one connection at a time, and only with the robot's token (the
``Authorization: Bearer`` handshake header; anything else gets HTTP 401 with a JSON reason,
logged). Its first frame is a HELLO naming the last command it finished. Commands are run in
sequence order by one executor thread, as the firmware's single motion loop would:

* MACRO: the macro table's 22 keyframe poses played over the macro's move time (9.0 s,
  §6.5.1) times ``time_scale``; a macro it does not hold is answered DONE ``unknown_macro``;
* JOINTS: one pose over its move time (robot-frame angles; the twin-frame pose is recorded);
* CMD: the debug parser: ``pause``, ``drop`` (close the connection), anything else logged.

A command whose sequence number it has already finished is answered DONE again without running;
one it already holds is ignored, so a bridge resending after a reconnect runs nothing twice.
``pause()`` stops at the next keyframe and sends PAUSED; RESUME (or ``resume()``) sends
RESUMED and goes on. ``drop()`` closes the connection (and refuses new ones for a moment);
commands received keep running meanwhile and their DONEs are reported by the next HELLO.

``python -m services.bridge.emulator --listen 127.0.0.1:8765 --token-file F [--time-scale X]
[--macros FILE]`` runs one until SIGTERM or Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import hmac
import json
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from http import HTTPStatus
from pathlib import Path
from typing import Final

import numpy as np
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response
from websockets.sync.server import Server, ServerConnection, serve

from proto.bridge import (
    HEARTBEAT,
    N_JOINTS,
    PAUSED,
    RESUME,
    RESUMED,
    SESSION_HEADER,
    TOKEN_HEADER,
    CmdPacket,
    CommandPacket,
    ControlPacket,
    DonePacket,
    DoneStatus,
    HelloPacket,
    JointsPacket,
    MacroCommand,
    MacroPacket,
    PacketError,
    decode_packet,
    describe_packet,
    encode_packet,
)
from proto.observe import configure_logging, logger
from services.bridge.macros import MacroTable, load_table_file

DEFAULT_TIME_SCALE: Final[float] = 1.0
"""Real time: a macro takes its move time (9.0 s per move, §6.5.1)."""

DROP_REFUSE_S: Final[float] = 0.2
"""How long after ``drop()`` new connections are refused, so a reconnect needs a retry."""


@dataclass(frozen=True)
class Executed:
    """One command the emulator ran: its sequence number, what it was, and the poses played."""

    seq: int
    packet: CommandPacket
    poses: int
    status: DoneStatus


@dataclass
class EmulatorState:
    last_done: int = 0
    last_received: int = 0
    session: str = ""
    executed: list[Executed] = field(default_factory=list)
    refused: int = 0
    bad_packets: int = 0
    connections: int = 0
    pose_rad: tuple[float, ...] = (0.0,) * N_JOINTS
    """The last pose played, twin-frame radians."""


class Emulator:
    """The robot's firmware, emulated. ``start`` binds; ``stop`` closes everything."""

    def __init__(
        self,
        token: str,
        host: str = "127.0.0.1",
        port: int = 0,
        table: MacroTable | None = None,
        time_scale: float = DEFAULT_TIME_SCALE,
        calibration_zero_rad: tuple[float, ...] = (0.0,) * N_JOINTS,
    ) -> None:
        self.token = token
        self.host, self.port = host, port
        self.table = table
        self.time_scale = time_scale
        self.zero = np.asarray(calibration_zero_rad, dtype=np.float64)
        self.state = EmulatorState()
        self._lock = threading.Lock()
        self._conn: ServerConnection | None = None
        self._commands: queue.Queue[CommandPacket | None] = queue.Queue()
        self._pause = threading.Condition()
        self._pause_asked = False
        self._stopping = threading.Event()
        self._refuse_until = 0.0
        self._server: Server | None = None
        self._threads: list[threading.Thread] = []
        self.paused = threading.Event()
        """Set while a macro stands paused."""

    # -- control, from a test or the debug parser ------------------------------------------------

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def pause(self) -> None:
        """Stop at the next keyframe (PAUSED goes to the bridge when it does)."""
        with self._pause:
            self._pause_asked = True

    def resume(self) -> None:
        """Release a pause, or one asked and not yet reached (RESUMED follows its PAUSED)."""
        with self._pause:
            self._pause_asked = False
            self._pause.notify_all()

    def drop(self, refuse_s: float = DROP_REFUSE_S) -> None:
        """Close the connection as a WiFi drop would, refusing new ones for ``refuse_s``."""
        with self._lock:
            conn, self._conn = self._conn, None
            self._refuse_until = time.monotonic() + refuse_s
        if conn is not None:
            logger().info("emulator_drop")
            conn.close()

    def inject(self, frame: bytes) -> bool:
        """Send a raw frame to the bridge (a garbled packet, as a noisy link would); whether a
        connection took it."""
        with self._lock:
            conn = self._conn
        if conn is None:
            return False
        try:
            conn.send(frame)
        except ConnectionClosed:
            return False
        return True

    def executed(self) -> list[Executed]:
        with self._lock:
            return list(self.state.executed)

    def connected(self) -> bool:
        with self._lock:
            return self._conn is not None

    # -- lifecycle -------------------------------------------------------------------------------

    def start(self) -> Emulator:
        self._server = serve(
            self._handle, self.host, self.port, process_request=self._check,
            compression=None, ping_interval=None, close_timeout=1.0,
        )  # fmt: skip
        self.port = int(self._server.socket.getsockname()[1])
        serving = threading.Thread(target=self._server.serve_forever, name="emulator-serve")
        executor = threading.Thread(target=self._execute, name="emulator-exec")
        self._threads = [serving, executor]
        for t in self._threads:
            t.start()
        logger().info("emulator_started", url=self.url, time_scale=self.time_scale,
                      macros=0 if self.table is None else len(self.table))  # fmt: skip
        return self

    def stop(self) -> None:
        self._stopping.set()
        self._commands.put(None)
        self.resume()
        if self._server is not None:
            self._server.shutdown()
        self.drop(0.0)
        for t in self._threads:
            t.join(5.0)
        logger().info("emulator_stopped")

    def __enter__(self) -> Emulator:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    # -- the connection --------------------------------------------------------------------------

    def _check(self, connection: ServerConnection, request: Request) -> Response | None:
        """Refuse a handshake without the robot's token (or during a drop)."""
        given = request.headers.get(TOKEN_HEADER, "")
        expected = f"Bearer {self.token}"
        if not hmac.compare_digest(given.encode(), expected.encode()):
            with self._lock:
                self.state.refused += 1
            logger().warning("emulator_refused", reason="wrong or missing token",
                             remote=str(connection.remote_address))  # fmt: skip
            body = json.dumps({"code": "unauthorized", "message": "wrong or missing token"})
            response = connection.respond(HTTPStatus.UNAUTHORIZED, body + "\n")
            response.headers = Headers({"Content-Type": "application/json",
                                        "Content-Length": str(len(response.body))})  # fmt: skip
            return response
        if time.monotonic() < self._refuse_until:
            return connection.respond(HTTPStatus.SERVICE_UNAVAILABLE, "link dropped\n")
        return None

    def _handle(self, conn: ServerConnection) -> None:
        session = conn.request.headers.get(SESSION_HEADER, "") if conn.request else ""
        with self._lock:
            old, self._conn = self._conn, conn
            if session != self.state.session:  # a new bridge session numbers from 1 again
                self.state.session = session
                self.state.last_done = self.state.last_received = 0
            self.state.connections += 1
            last = self.state.last_done
        if old is not None:
            old.close()
        tag = "" if self.table is None else self.table.tag
        try:
            conn.send(encode_packet(HelloPacket(last, tag)))
            for frame in conn:
                self._on_frame(conn, frame)
        except ConnectionClosed:
            pass
        finally:
            with self._lock:
                if self._conn is conn:
                    self._conn = None

    def _on_frame(self, conn: ServerConnection, frame: bytes | str) -> None:
        try:
            packet = decode_packet(frame)
        except PacketError as exc:
            with self._lock:
                self.state.bad_packets += 1
            logger().warning("emulator_bad_packet", reason=str(exc))
            return
        if isinstance(packet, ControlPacket):
            if packet.command == HEARTBEAT:
                conn.send(encode_packet(ControlPacket(HEARTBEAT)))
            elif packet.command == RESUME:
                self.resume()
            return
        if not isinstance(packet, MacroPacket | JointsPacket | CmdPacket):
            logger().warning("emulator_unexpected_packet", packet=describe_packet(packet))
            return
        with self._lock:
            if packet.seq <= self.state.last_done:
                again = True
            elif packet.seq <= self.state.last_received:
                return  # held already: its DONE comes when it runs
            else:
                again = False
                self.state.last_received = packet.seq
        if again:
            conn.send(encode_packet(DonePacket(packet.seq)))
        else:
            self._commands.put(packet)

    def _send(self, packet: DonePacket | ControlPacket) -> None:
        with self._lock:
            conn = self._conn
        if conn is None:
            return
        with contextlib.suppress(ConnectionClosed):  # gone: the next HELLO reports it
            conn.send(encode_packet(packet))

    # -- the motion loop -------------------------------------------------------------------------

    def _hold(self, seq: int) -> None:
        """Wait here while a pause is asked: PAUSED, then RESUMED once it is released."""
        with self._pause:
            if not self._pause_asked:
                return
            self.paused.set()
        logger().info("emulator_paused", seq=seq)
        self._send(ControlPacket(PAUSED, seq))
        with self._pause:
            self._pause.wait_for(lambda: not self._pause_asked)
            self.paused.clear()
        logger().info("emulator_resumed", seq=seq)
        self._send(ControlPacket(RESUMED, seq))

    def _play(self, seq: int, poses_rad: np.ndarray, duration_s: float) -> int:
        """Play (n, 5) poses over ``duration_s`` (scaled); the number played."""
        n = len(poses_rad)
        step_s = duration_s * self.time_scale / max(1, n - 1)
        for k in range(n):
            if self._stopping.is_set():
                break
            self._hold(seq)
            if k and step_s > 0:
                time.sleep(step_s)
            with self._lock:
                self.state.pose_rad = tuple(float(v) for v in poses_rad[k])
        return n

    def _execute(self) -> None:
        while True:
            packet = self._commands.get()
            if packet is None or self._stopping.is_set():
                return
            status: DoneStatus = "done"
            poses = 0
            if isinstance(packet, MacroPacket):
                macro = None
                if self.table is not None:
                    macro = self.table.get(
                        MacroCommand(
                            action=packet.action,
                            payload=packet.payload,
                            parity=packet.parity,
                            entry_split_half=packet.entry_split_half,
                        )
                    )
                if macro is None:
                    status = "unknown_macro"
                    logger().warning("emulator_unknown_macro", seq=packet.seq,
                                     packet=describe_packet(packet))  # fmt: skip
                else:
                    poses = self._play(packet.seq, macro.joint_angles_rad, macro.duration_s)
            elif isinstance(packet, JointsPacket):
                twin = np.asarray(packet.joint_angles_rad, dtype=np.float64) - self.zero
                poses = self._play(packet.seq, twin[None], packet.move_time_s)
            else:
                status = self._debug(packet)
            with self._lock:
                self.state.executed.append(Executed(packet.seq, packet, poses, status))
                self.state.last_done = max(self.state.last_done, packet.seq)
            self._send(DonePacket(packet.seq, status))

    def _debug(self, packet: CmdPacket) -> DoneStatus:
        """The firmware's debug parser."""
        word = packet.text.strip().lower()
        logger().info("emulator_cmd", seq=packet.seq, text=packet.text)
        if word == "pause":
            self.pause()
            self._hold(packet.seq)
        elif word == "drop":
            threading.Thread(target=self.drop, name="emulator-drop").start()
        elif word not in ("ping", "status"):
            return "bad_command"
        return "done"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m services.bridge.emulator",
        description="Emulate a MILAbot's ESP32 on a WebSocket until SIGTERM or Ctrl-C.",
    )
    parser.add_argument("--listen", default="127.0.0.1:8765", help="HOST:PORT to bind")
    parser.add_argument("--token-file", type=Path, required=True, help="the robot's token")
    parser.add_argument("--time-scale", type=float, default=DEFAULT_TIME_SCALE,
                        help="multiplies every move time (0.01: 100x faster)")  # fmt: skip
    parser.add_argument("--macros", type=Path, default=None,
                        help="the macro table (the bridge's cached macros-*.msgpack)")  # fmt: skip
    args = parser.parse_args(argv)
    configure_logging("bridge-emulator")
    host, _, port = args.listen.rpartition(":")
    try:
        token = args.token_file.read_text().strip()
        table = None if args.macros is None else MacroTable(load_table_file(args.macros))
        emulator = Emulator(token, host or "127.0.0.1", int(port), table, args.time_scale)
        emulator.start()
    except (OSError, ValueError) as exc:
        logger().error("emulator_failed", reason=f"{type(exc).__name__}: {exc}")
        return 1
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    print(f"READY {emulator.url}", flush=True)
    while not stop.wait(0.2):
        pass
    emulator.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
