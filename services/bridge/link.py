"""One robot's link: a bounded queue, one worker thread, one WebSocket (§5.3.2, §7.1).

Commands are numbered and queued in arrival order by ``submit``, which never blocks: a full
queue refuses the command (``rejected``, counted and reported), so a Zenoh callback or a build
playing its timeline can never stall on a robot, and no accepted command is ever dropped. The
worker sends them in order, at most ``IN_FLIGHT_WINDOW`` ahead of the robot's DONEs, and keeps
every unacknowledged one. A lost connection (closed, refused, or silent past
``HEARTBEAT_TIMEOUT_S``) is retried with exponential backoff; the robot's HELLO then names the
last command it finished, those still held are marked acknowledged, and the rest are resent in
order. The robot drops what it already has by sequence number, so across a reconnect nothing is
lost and nothing runs twice.

Dry-run mode takes commands off the queue and prints each packet (its bytes and its meaning)
instead of sending it. RESUME and HEARTBEAT are control packets: they jump the queue.

Pure module: no zenoh (events leave through ``on_event``).
"""

from __future__ import annotations

import collections
import contextlib
import queue
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from http import HTTPStatus
from typing import Any

from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidStatus, InvalidURI
from websockets.sync.client import ClientConnection, connect

from proto.bridge import (
    HEARTBEAT,
    PAUSED,
    RESUME,
    RESUMED,
    SESSION_HEADER,
    TOKEN_HEADER,
    CommandPacket,
    ControlPacket,
    DonePacket,
    EventKind,
    HelloPacket,
    LinkStatus,
    Outcome,
    PacketError,
    SendReply,
    decode_packet,
    describe_packet,
    encode_packet,
)
from proto.observe import logger
from services.bridge import settings
from services.bridge.metrics import BridgeMetrics
from services.bridge.robots import RobotConfig

EventFn = Callable[..., None]
"""``on_event(robot, kind, seq=None, action="", detail="", latency_s=None, source_time_s=None)``."""

PacketFn = Callable[[int], CommandPacket]
"""Builds a command's packet from its sequence number."""

OUTCOMES: tuple[Outcome, ...] = ("sent", "acked", "dry_run", "rejected", "no_macro")


@dataclass
class _Command:
    seq: int
    packet: CommandPacket
    action: str
    accepted_s: float
    source_time_s: float | None
    sent: bool = False


@dataclass
class LinkCounts:
    """Every command's fate, and the actions that had no macro."""

    by_outcome: dict[str, int] = field(default_factory=lambda: dict.fromkeys(OUTCOMES, 0))
    no_macro: collections.Counter[str] = field(default_factory=collections.Counter)


_WAKE: object = object()
"""The inbox item that only wakes the worker (a command queued, a resume, new settings)."""


class _LinkLost(Exception):
    """The connection is gone (closed, silent, or refused): reconnect."""


class Link:
    """One robot's queue, worker and connection. ``start`` once, ``stop`` once."""

    def __init__(
        self,
        config: RobotConfig,
        metrics: BridgeMetrics,
        on_event: EventFn,
        session_id: str | None = None,
        queue_limit: int = settings.QUEUE_LIMIT,
    ) -> None:
        self.config = config
        self.metrics = metrics
        self.on_event = on_event
        self.session_id = session_id or uuid.uuid4().hex
        self._queue: queue.Queue[_Command] = queue.Queue(maxsize=queue_limit)
        self._control: collections.deque[ControlPacket] = collections.deque()
        self._unacked: collections.OrderedDict[int, _Command] = collections.OrderedDict()
        self._lock = threading.Lock()
        self._seq = 0
        self._last_acked = 0
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._inbox: queue.Queue[tuple[object, object]] = queue.Queue()
        """What wakes a connected worker: (WAKE, None) from the sender's side, or (the
        connection's token, frame or ConnectionClosed) from that connection's reader thread."""
        self._thread = threading.Thread(
            target=self._work, name=f"bridge-link-{config.name}", daemon=True
        )
        self.counts = LinkCounts()
        self.connected = False
        self.paused = False
        self.reconnects = 0
        self.last_error = ""
        self.robot_table_tag = ""
        self._woken = False
        labels = {"robot": config.name}
        metrics.link_up.labels(**labels).set(0)
        metrics.queue_depth.labels(**labels).set(0)
        for outcome in OUTCOMES:
            metrics.commands.labels(outcome=outcome, **labels)

    # -- the sender's side (any thread, never blocks) -------------------------------------------

    @property
    def relaying(self) -> bool:
        """Whether commands are taken: the hardware link is on, or dry-run prints them."""
        return self.config.hardware or self.config.dry_run

    def submit(self, build: PacketFn, action: str, source_time_s: float | None = None) -> SendReply:
        """Number and queue one command; ``rejected`` at once when the queue is full."""
        name = self.config.name
        with self._lock:
            if self._queue.full():
                self._count("rejected")
                reply = SendReply(robot=name, seq=None, outcome="rejected", reason="queue full")
            else:
                self._seq += 1
                command = _Command(self._seq, build(self._seq), action, time.monotonic(),
                                   source_time_s)  # fmt: skip
                self._queue.put_nowait(command)
                reply = SendReply(robot=name, seq=command.seq, outcome="sent", reason="queued")
            self._update_depth()
        if reply.outcome == "rejected":
            logger().warning("bridge_backpressure", robot=name, action=action,
                             queue_limit=self._queue.maxsize)  # fmt: skip
            detail = f"queue of {self._queue.maxsize} full: command refused"
            self.on_event(name, "backpressure", action=action, detail=detail)
        self._nudge()
        return reply

    def no_macro(self, action: str, reason: str, source_time_s: float | None = None) -> None:
        """Record an action that cannot be mirrored (counted per action and reported)."""
        with self._lock:
            self._count("no_macro")
            self.counts.no_macro[action] += 1
        logger().warning("bridge_no_macro", robot=self.config.name, action=action, reason=reason)
        self.on_event(self.config.name, "no_macro", action=action, detail=reason,
                      source_time_s=source_time_s)  # fmt: skip

    def resume(self) -> None:
        """Send RESUME ahead of every queued command."""
        self._control.append(ControlPacket(RESUME))
        self._nudge()

    def reconfigure(self, config: RobotConfig) -> None:
        """New settings (url, token, hardware, dry run); a changed url or token reconnects."""
        with self._lock:
            self.config = config
        self._nudge()

    def status(self) -> LinkStatus:
        with self._lock:
            c = self.config
            return LinkStatus(
                robot=c.name,
                twin_robot=c.twin_robot,
                url=c.url,
                hardware=c.hardware,
                dry_run=c.dry_run,
                connected=self.connected,
                paused=self.paused,
                queue_depth=self._queue.qsize() + len(self._unacked),
                in_flight=len(self._unacked),
                last_seq=self._seq,
                last_acked_seq=self._last_acked,
                counts=dict(self.counts.by_outcome),
                no_macro=dict(self.counts.no_macro),
                reconnects=self.reconnects,
                last_error=self.last_error,
                robot_table_tag=self.robot_table_tag,
            )

    def idle(self) -> bool:
        """Nothing queued and nothing waiting for its DONE."""
        with self._lock:
            return self._queue.empty() and not self._unacked

    # -- lifecycle -------------------------------------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        self._nudge()
        if self._thread.is_alive():
            self._thread.join(timeout_s)

    # -- the worker ------------------------------------------------------------------------------

    def _nudge(self) -> None:
        self._wake.set()
        with self._lock:  # at most one wake waits in the inbox, however many commands arrive
            if self._woken:
                return
            self._woken = True
        self._inbox.put((_WAKE, None))

    def _count(self, outcome: Outcome) -> None:
        self.counts.by_outcome[outcome] += 1
        self.metrics.commands.labels(robot=self.config.name, outcome=outcome).inc()

    def _update_depth(self) -> None:
        depth = self._queue.qsize() + len(self._unacked)
        self.metrics.queue_depth.labels(robot=self.config.name).set(depth)

    def _set_connected(self, up: bool, detail: str = "") -> None:
        if up == self.connected:
            return
        self.connected = up
        self.metrics.link_up.labels(robot=self.config.name).set(1 if up else 0)
        kind: EventKind = "connected" if up else "disconnected"
        logger().info(f"bridge_{kind}", robot=self.config.name, url=self.config.url, detail=detail)
        self.on_event(self.config.name, kind, detail=detail)

    def _work(self) -> None:
        backoff_s = settings.RECONNECT_MIN_S
        while not self._stop.is_set():
            config = self.config
            if config.dry_run:
                self._dry_run_some()
                continue
            if not config.hardware or config.token is None:
                self._wake.wait(settings.POLL_S * 5)
                self._wake.clear()
                continue
            connected = False
            try:
                with self._connect(config) as conn:
                    self._hello(conn)
                    connected = True
                    backoff_s = settings.RECONNECT_MIN_S
                    self._serve(conn, config)
            except _LinkLost as exc:
                self.last_error = str(exc)
            finally:
                self._set_connected(False, "stopped" if self._stop.is_set() else self.last_error)
            if connected:
                self.reconnects += 1
            else:
                self._stop.wait(backoff_s)
                backoff_s = min(settings.RECONNECT_MAX_S, backoff_s * 2)

    def _dry_run_some(self) -> None:
        """Print the next queued command's packet instead of sending it."""
        command: _Command | None = None
        with self._lock:  # off the queue and counted in one step, so idle() never lies
            with contextlib.suppress(queue.Empty):
                command = self._queue.get_nowait()
            if command is not None:
                self._count("dry_run")
                self._last_acked = command.seq
                self._update_depth()
        if command is None:
            self._wake.wait(settings.POLL_S * 5)
            self._wake.clear()
            return
        frame = encode_packet(command.packet)
        logger().info("bridge_dry_run", robot=self.config.name, seq=command.seq,
                      packet=describe_packet(command.packet), bytes=frame.hex())  # fmt: skip
        self.on_event(self.config.name, "dry_run", seq=command.seq, action=command.action,
                      detail=describe_packet(command.packet),
                      source_time_s=command.source_time_s)  # fmt: skip

    @contextlib.contextmanager
    def _connect(self, config: RobotConfig) -> Iterator[ClientConnection]:
        """An open WebSocket to the robot, with its token; _LinkLost when there is none."""
        headers = {TOKEN_HEADER: f"Bearer {config.token}", SESSION_HEADER: self.session_id}
        try:
            conn = connect(
                config.url, additional_headers=headers, open_timeout=settings.CONNECT_TIMEOUT_S,
                ping_interval=None, compression=None, proxy=None, close_timeout=1.0,
            )  # fmt: skip
        except InvalidStatus as exc:
            status = exc.response.status_code
            if HTTPStatus.MULTIPLE_CHOICES <= status < HTTPStatus.BAD_REQUEST:
                # The sync client never follows a redirect: connect only where it says.
                where = exc.response.headers.get("Location", "?")
                reason = f"{config.url} redirected to {where}: not followed"
            else:
                reason = f"refused by the robot: HTTP {status}"
                if status in (HTTPStatus.UNAUTHORIZED, HTTPStatus.FORBIDDEN):
                    reason += " (wrong or missing token)"
            logger().warning("bridge_refused", robot=config.name, url=config.url, status=status)
            self.on_event(config.name, "refused", detail=reason)
            raise _LinkLost(reason) from exc
        except (OSError, InvalidHandshake, InvalidURI, TimeoutError) as exc:
            raise _LinkLost(f"cannot connect to {config.url}: {type(exc).__name__}: {exc}") from exc
        try:
            yield conn
        finally:
            conn.close()

    def _hello(self, conn: ClientConnection) -> None:
        """The robot's HELLO: what it finished while the link was down is acknowledged."""
        hello = self._recv(conn, settings.CONNECT_TIMEOUT_S)
        if not isinstance(hello, HelloPacket):
            raise _LinkLost("the robot's first packet was not a HELLO")
        self.robot_table_tag = hello.table_tag
        self._set_connected(True, f"robot finished #{hello.last_done_seq}")
        self._acknowledge_through(hello.last_done_seq, via="hello")

    def _recv(self, conn: ClientConnection, timeout_s: float) -> Any:
        """The next well-formed packet, None on timeout (before the reader thread starts)."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                frame = conn.recv(timeout=max(0.0, deadline - time.monotonic()))
            except TimeoutError:
                return None
            except ConnectionClosed as exc:
                raise _LinkLost(f"connection closed: {exc}") from exc
            packet = self._decode(frame)
            if packet is not None or time.monotonic() >= deadline:
                return packet

    def _send(self, conn: ClientConnection, frame: bytes) -> None:
        try:
            conn.send(frame)
        except ConnectionClosed as exc:
            raise _LinkLost(f"connection closed: {exc}") from exc

    def _read(self, conn: ClientConnection, token: object) -> None:
        """One connection's reader: every frame into the inbox, then how it closed."""
        try:
            for frame in conn:
                self._inbox.put((token, frame))
        except ConnectionClosed as exc:
            self._inbox.put((token, exc))
            return
        self._inbox.put((token, ConnectionClosed(None, None)))

    def _serve(self, conn: ClientConnection, linked: RobotConfig) -> None:
        """Send, resend and hear acknowledgements until the link is lost or stopped: all state
        changes happen on this thread; a reader thread only hands it the connection's frames."""
        token = object()
        reader = threading.Thread(target=self._read, args=(conn, token), daemon=True,
                                  name=f"bridge-read-{self.config.name}")  # fmt: skip
        reader.start()
        try:
            resend = list(self._unacked.values())
            for command in resend:  # in order, what is not DONE (the robot drops what it has)
                self._send(conn, encode_packet(command.packet))
            if resend:
                logger().info("bridge_resent", robot=self.config.name, commands=len(resend),
                              first=resend[0].seq, last=resend[-1].seq)  # fmt: skip
            heard_s = sent_s = time.monotonic()
            while not self._stop.is_set():
                config = self.config
                if config.dry_run or not config.hardware or config.url != linked.url:
                    return
                if config.token != linked.token:
                    return
                while self._control:
                    self._send(conn, encode_packet(self._control.popleft()))
                    sent_s = time.monotonic()
                while len(self._unacked) < settings.IN_FLIGHT_WINDOW:
                    with self._lock:  # from the queue to the held commands in one step
                        try:
                            command = self._queue.get_nowait()
                        except queue.Empty:
                            break
                        self._unacked[command.seq] = command
                    self._send(conn, encode_packet(command.packet))
                    sent_s = time.monotonic()
                    with self._lock:
                        if not command.sent:
                            command.sent = True
                            self._count("sent")
                    self.on_event(config.name, "sent", seq=command.seq, action=command.action,
                                  source_time_s=command.source_time_s)  # fmt: skip
                now = time.monotonic()
                wait_s = min(sent_s + settings.HEARTBEAT_INTERVAL_S,
                             heard_s + settings.HEARTBEAT_TIMEOUT_S) - now  # fmt: skip
                try:
                    source, item = self._inbox.get(timeout=max(0.0, wait_s))
                except queue.Empty:
                    source, item = None, None
                now = time.monotonic()
                if source is _WAKE:
                    with self._lock:
                        self._woken = False
                elif source is token:
                    if isinstance(item, ConnectionClosed):
                        raise _LinkLost(f"connection closed: {item}")
                    heard_s = now
                    packet = self._decode(item)
                    if packet is not None:
                        self._handle(packet)
                if now - heard_s > settings.HEARTBEAT_TIMEOUT_S:
                    raise _LinkLost(f"the robot was silent for {settings.HEARTBEAT_TIMEOUT_S:g} s")
                if now - sent_s >= settings.HEARTBEAT_INTERVAL_S:
                    self._send(conn, encode_packet(ControlPacket(HEARTBEAT)))
                    sent_s = now
        finally:
            conn.close()
            reader.join(settings.CONNECT_TIMEOUT_S)

    def _decode(self, frame: object) -> Any:
        """A frame's packet, or None: a malformed one is logged, reported and dropped."""
        try:
            return decode_packet(frame)  # type: ignore[arg-type]
        except PacketError as exc:
            logger().warning("bridge_bad_packet", robot=self.config.name, reason=str(exc))
            self.on_event(self.config.name, "bad_packet", detail=str(exc))
            return None

    def _handle(self, packet: Any) -> None:
        name = self.config.name
        if isinstance(packet, DonePacket):
            self._acknowledge_through(packet.seq, via="done", status=packet.status)
        elif isinstance(packet, ControlPacket) and packet.command == PAUSED:
            self.paused = True
            logger().info("bridge_paused", robot=name, seq=packet.seq)
            self.on_event(name, "paused", seq=packet.seq or None)
        elif isinstance(packet, ControlPacket) and packet.command == RESUMED:
            self.paused = False
            logger().info("bridge_resumed", robot=name, seq=packet.seq)
            self.on_event(name, "resumed", seq=packet.seq or None)
        elif isinstance(packet, HelloPacket):
            self._acknowledge_through(packet.last_done_seq, via="hello")

    def _acknowledge_through(self, seq: int, via: str, status: str = "done") -> None:
        """Every held command up to ``seq`` is done (the robot runs them in order)."""
        done: list[_Command] = []
        with self._lock:
            while self._unacked and next(iter(self._unacked)) <= seq:
                done.append(self._unacked.popitem(last=False)[1])
            # commands still queued (never sent) that the robot already has, after a restart of
            # the robot's session numbering cannot happen: numbers belong to this session.
            self._last_acked = max(self._last_acked, seq)
            now = time.monotonic()
            for command in done:
                self._count("acked")
                self.metrics.ack_latency.observe(now - command.accepted_s)
            self._update_depth()
        for command in done:
            detail = status if via == "done" else f"{status} (reported by HELLO after a reconnect)"
            self.on_event(self.config.name, "acked", seq=command.seq, action=command.action,
                          detail=detail, latency_s=now - command.accepted_s,
                          source_time_s=command.source_time_s)  # fmt: skip


def with_overrides(config: RobotConfig, **changes: Any) -> RobotConfig:
    """``config`` with the fields given (None values ignored)."""
    return replace(config, **{k: v for k, v in changes.items() if v is not None})
