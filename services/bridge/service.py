"""The bridge on the bus: the only file of this service that touches the transport.

It subscribes to the ``RobotEvent``s of every command source (``lt/{site}/@v1/{twin,fleet}/
evt/robots/*``), one reader thread per source draining a FIFO channel (so a Zenoh thread never
waits on a robot), and hands them in arrival order to the relay; it publishes every link event
as a ``BridgeEvent`` on ``lt/{site}/@v1/bridge/evt/robots/{robot}``; and it keeps the macro
table: the cached one from ``<data-dir>/bridge/macros/`` at once, then the twin's (``macros``,
asked until the twin answers; unchanged tables are not sent again).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import Final

import zenoh

from proto import codec, keys
from proto.bridge import (
    COMMAND_SOURCES,
    DRY_RUN,
    EVENT_TOPIC,
    LINK,
    RESUME_ROBOT,
    SEND,
    SERVICE,
    STATUS,
    BridgeEvent,
    BridgeStatus,
    EventKind,
)
from proto.bus import BusConfig, ServiceRuntime
from proto.client import Client
from proto.errors import DecodeError, LatticeTwinError
from proto.messages import Empty
from proto.observe import logger
from proto.twin import MACROS, ROBOT_TOPIC, MacrosRequest, RobotEvent
from services.bridge import settings
from services.bridge.macros import load_cached, save_table
from services.bridge.metrics import bridge_metrics
from services.bridge.relay import Relay
from services.bridge.robots import RobotConfig

MACRO_DIR: Final[str] = "macros"
"""Folder of the macro table cache under the bridge's data folder."""

SUBSCRIBER_CHANNEL: Final[int] = 4096
"""Events a source's channel holds before Zenoh waits for the reader (which only decodes and
enqueues, so it never falls that far behind)."""


class BridgeRuntime(ServiceRuntime):
    """A ServiceRuntime that also runs the relay while it serves."""

    relay: Relay

    def run(self, ready: Callable[[], None] | None = None) -> None:
        stop = threading.Event()
        threads: list[threading.Thread] = []

        def started() -> None:
            session = self.session
            assert session is not None
            for source in COMMAND_SOURCES:
                sub = session.declare_subscriber(
                    keys.evt_any(self.site, source, ROBOT_TOPIC),
                    zenoh.handlers.FifoChannel(SUBSCRIBER_CHANNEL),
                )
                threads.append(_thread(f"bridge-sub-{source}", _read, self.relay, source, sub))
            threads.append(_thread("bridge-macros", _fetch_macros, self, stop))
            self.relay.start()
            if ready is not None:
                ready()

        try:
            super().run(started)
        finally:
            stop.set()
            self.relay.stop()
            for t in threads:
                t.join(5.0)


def _thread(name: str, target: Callable[..., None], *args: object) -> threading.Thread:
    t = threading.Thread(target=target, args=args, name=name, daemon=True)
    t.start()
    return t


def _read(
    relay: Relay, source: str, sub: zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]]
) -> None:
    """Decode and relay one source's events until the session closes."""
    while True:
        try:
            sample = sub.recv()
        except zenoh.ZError:  # the session closed: the channel is empty and closed
            return
        try:
            event = codec.decode(sample.payload.to_bytes(), RobotEvent)
        except DecodeError as exc:
            logger().warning("bridge_bad_event", source=source, key=str(sample.key_expr),
                             reason=exc.error.message)  # fmt: skip
            continue
        try:
            relay.on_robot_event(source, event)
        except Exception:  # a bug must not stop the relay
            logger().exception("bridge_relay_error", source=source)


def _fetch_macros(runtime: BridgeRuntime, stop: threading.Event) -> None:
    """The cached table at once, then the twin's, asked until it answers."""
    folder = None if runtime.data_dir is None else runtime.data_dir / SERVICE / MACRO_DIR
    cached = None if folder is None else load_cached(folder)
    if cached is not None:
        runtime.relay.set_table(cached, from_cache=True)
        logger().info("bridge_macros_cached", macros=len(cached.macros),
                      library_key=cached.library_key[:16])  # fmt: skip
    known = None if cached is None else cached.library_key
    while not stop.is_set():
        session = runtime.session
        if session is None:
            return
        try:
            reply = Client(session, runtime.site).call(
                MACROS,
                MacrosRequest(known_library_key=known),
                timeout_s=settings.MACRO_FETCH_TIMEOUT_S,
            )
        except (LatticeTwinError, zenoh.ZError) as exc:
            logger().debug("bridge_macros_wait", reason=str(exc))
            stop.wait(settings.MACRO_FETCH_RETRY_S)
            continue
        if not reply.unchanged:
            runtime.relay.set_table(reply, from_cache=False)
            if folder is not None:
                save_table(folder, reply)
        logger().info("bridge_macros", macros=len(runtime.relay.table or ()),
                      missing=len(reply.missing), unchanged=reply.unchanged)  # fmt: skip
        return


def build(
    site: str,
    bus: BusConfig,
    metrics_port: int | None = 0,
    metrics_host: str = "127.0.0.1",
    robots: list[RobotConfig] | None = None,
) -> BridgeRuntime:
    """The bridge's runtime: its procedures, its metrics and its relay for ``robots``."""
    runtime = BridgeRuntime(
        SERVICE, site, bus, metrics_port=metrics_port, metrics_host=metrics_host
    )
    metrics = bridge_metrics(runtime.metrics.registry)

    def publish(
        robot: str, kind: EventKind, seq: int | None = None, action: str = "", detail: str = "",
        latency_s: float | None = None, source_time_s: float | None = None,
    ) -> None:  # fmt: skip
        session = runtime.session
        if session is None:
            return
        event = BridgeEvent(
            robot=robot, kind=kind, seq=seq, action=action, detail=detail, latency_s=latency_s,
            source_time_s=source_time_s, time_unix_s=time.time(),
        )  # fmt: skip
        with contextlib.suppress(zenoh.ZError):  # a closing session must not stop a link
            session.put(
                keys.evt(site, SERVICE, EVENT_TOPIC, robot),
                codec.encode(event),
                encoding=zenoh.Encoding(codec.MSGPACK),
            )

    relay = Relay(list(robots or ()), metrics, publish)
    runtime.relay = relay

    def status(_request: Empty) -> BridgeStatus:
        return relay.status()

    runtime.serve(STATUS, status)
    runtime.serve(LINK, relay.link)
    runtime.serve(DRY_RUN, relay.dry_run)
    runtime.serve(RESUME_ROBOT, relay.resume)
    runtime.serve(SEND, relay.send)
    return runtime
