"""The stability service on the bus: the only file of this service that touches the transport."""

from __future__ import annotations

from prometheus_client import Counter, Histogram

from proto.bus import SOLVER_HANDLER_THREADS, BusConfig, ServiceRuntime
from proto.stability import (
    ANALYSE,
    CERTIFY,
    FE,
    LOAD_MAP,
    SERVICE,
    AnalyseReply,
    AnalyseRequest,
)
from services.stability.handlers import (
    handle_analyse,
    handle_certify,
    handle_fe,
    handle_load_map,
)

BLOCK_BUCKETS = (1, 10, 30, 100, 300, 1_000, 3_000, 10_000)


def build(
    site: str, bus: BusConfig, metrics_port: int | None = 0, metrics_host: str = "127.0.0.1"
) -> ServiceRuntime:
    """The stability runtime with its four procedures and its own metrics registered."""
    runtime = ServiceRuntime(
        SERVICE,
        site,
        bus,
        metrics_port=metrics_port,
        metrics_host=metrics_host,
        threads=SOLVER_HANDLER_THREADS,
    )
    registry = runtime.metrics.registry
    blocks = Histogram(
        "lt_stability_blocks",
        "Blocks per analysed state.",
        buckets=BLOCK_BUCKETS,
        registry=registry,
    )
    solve = Histogram(
        "lt_stability_solve_seconds", "HiGHS time per analysed state.", registry=registry
    )
    unstable = Counter(
        "lt_stability_unstable_states", "Analysed states with a failing block.", registry=registry
    )

    def analyse(request: AnalyseRequest) -> AnalyseReply:
        reply = handle_analyse(request)
        blocks.observe(len(reply.blocks))
        solve.observe(reply.solve_s)
        if not reply.stable:
            unstable.inc()
        return reply

    runtime.serve(ANALYSE, analyse)
    runtime.serve(CERTIFY, handle_certify)
    runtime.serve(LOAD_MAP, handle_load_map)
    runtime.serve(FE, handle_fe)
    return runtime
