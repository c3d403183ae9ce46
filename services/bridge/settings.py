"""The bridge's tunables, each named once with where its value comes from."""

from __future__ import annotations

from typing import Final

QUEUE_LIMIT: Final[int] = 1024
"""Commands one robot's queue holds (accepted, not yet acknowledged). A build's timeline is
played onto the bus at once when the job ends (the twin's ``build``): the hardware cantilever of
§5.3.3 is 254 events, a 4³ cube about 350, so a whole build fits and waits for the robot; a
command beyond the limit is refused at enqueue, counted (``rejected``) and reported on the bus,
never silently lost."""

IN_FLIGHT_WINDOW: Final[int] = 8
"""Commands sent to a robot ahead of its acknowledgements: the ESP32's receive buffer, and what a
reconnect may have to resend."""

RECONNECT_MIN_S: Final[float] = 0.05
"""First wait before reconnecting; doubled after each failure up to ``RECONNECT_MAX_S``."""

RECONNECT_MAX_S: Final[float] = 2.0
"""Longest wait between reconnect attempts (the thesis's app "retries automatically")."""

CONNECT_TIMEOUT_S: Final[float] = 2.0
"""Time for the TCP connect, the WebSocket handshake and the robot's HELLO."""

HEARTBEAT_INTERVAL_S: Final[float] = 1.0
"""A HEARTBEAT goes out when nothing was sent for this long (§7.1: uptime over a long run)."""

HEARTBEAT_TIMEOUT_S: Final[float] = 4.0
"""A link that heard nothing (no DONE, no heartbeat answer) for this long is dropped and
reconnected: four missed heartbeats, as Zenoh's own lease/keep-alive ratio."""

POLL_S: Final[float] = 0.02
"""Longest a link's worker sleeps on its queue in dry-run mode, or with its link off, before
it looks at its settings again (a connected worker wakes at once on a command or a frame)."""

MACRO_FETCH_RETRY_S: Final[float] = 1.0
"""Wait between asks for the twin's macro table while the twin is not on the bus."""

MACRO_FETCH_TIMEOUT_S: Final[float] = 600.0
"""How long the twin may take to answer ``macros``: its first call compiles the clip library
(about 20 s on a 2-core machine)."""
