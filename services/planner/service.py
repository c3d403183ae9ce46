"""The planner on the bus: the only file of this service that touches the transport."""

from __future__ import annotations

from proto.bus import SOLVER_HANDLER_THREADS, BusConfig, ServiceRuntime
from proto.planner import PATTERN, SERVICE
from services.planner.handlers import handle_pattern


def build(
    site: str, bus: BusConfig, metrics_port: int | None = 0, metrics_host: str = "127.0.0.1"
) -> ServiceRuntime:
    """The planner's runtime with its procedures registered."""
    runtime = ServiceRuntime(
        SERVICE,
        site,
        bus,
        metrics_port=metrics_port,
        metrics_host=metrics_host,
        threads=SOLVER_HANDLER_THREADS,
    )
    runtime.serve(PATTERN, handle_pattern)
    return runtime
