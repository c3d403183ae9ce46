"""The bridge's Prometheus metrics (in the service's own registry); dashboards name these."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram

ACK_LATENCY_BUCKETS_S: Final[tuple[float, ...]] = (
    0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0,
    300.0,
)  # fmt: skip
"""Ack latency buckets: a loopback emulator at full speed (ms) to a 9 s move behind a queue."""


@dataclass
class BridgeMetrics:
    link_up: Gauge
    """``lt_bridge_link_up{robot}``: 1 while the robot's WebSocket is connected."""
    commands: Counter
    """``lt_bridge_commands_total{robot,outcome}``: sent, acked, dry_run, rejected, no_macro."""
    queue_depth: Gauge
    """``lt_bridge_queue_depth{robot}``: commands accepted and not yet acknowledged."""
    ack_latency: Histogram
    """``lt_bridge_ack_latency_seconds``: a command's arrival at the bridge to its DONE."""


def bridge_metrics(registry: CollectorRegistry) -> BridgeMetrics:
    return BridgeMetrics(
        link_up=Gauge(
            "lt_bridge_link_up", "1 while the robot's link is connected.", ["robot"],
            registry=registry,
        ),
        commands=Counter(
            "lt_bridge_commands",
            "Robot commands by outcome (sent, acked, dry_run, rejected, no_macro).",
            ["robot", "outcome"],
            registry=registry,
        ),
        queue_depth=Gauge(
            "lt_bridge_queue_depth", "Commands accepted and not yet acknowledged.", ["robot"],
            registry=registry,
        ),
        ack_latency=Histogram(
            "lt_bridge_ack_latency_seconds",
            "Time from a command's arrival at the bridge to the robot's DONE.",
            buckets=ACK_LATENCY_BUCKETS_S,
            registry=registry,
        ),
    )  # fmt: skip
