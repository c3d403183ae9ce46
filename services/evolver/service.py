"""The evolver on the bus: the only file of this service that touches the transport.

Its oracle is the stability service: each verdict the supports loop needs is an ``analyse``
query on the evolver's own session.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from proto.bus import SOLVER_HANDLER_THREADS, BusConfig, ServiceRuntime
from proto.client import Client
from proto.errors import ServiceError
from proto.evolver import SERVICE, SUPPORTS, SupportsReply, SupportsRequest
from proto.stability import ANALYSE, AnalyseRequest, BlockCells, SolveSettings, StructureInput
from services.evolver.handlers import handle_supports
from services.evolver.supports import Oracle

ORACLE_TIMEOUT_S = 300.0
"""Per-verdict timeout of the stability query (the largest cold solves take tens of seconds)."""


class OracleUnavailableError(ServiceError):
    code = "stability_unavailable"


def bus_oracle(runtime: ServiceRuntime, t_snap_n: float) -> Oracle:
    """An oracle that asks the site's stability service for the failing blocks."""
    if runtime.session is None:
        raise OracleUnavailableError("the evolver is not connected to the bus")
    client = Client(runtime.session, runtime.site, timeout_s=ORACLE_TIMEOUT_S)
    settings = SolveSettings(t_snap_n=t_snap_n)

    def oracle(blocks: Sequence[tuple[str, np.ndarray]]) -> tuple[str, ...]:
        request = AnalyseRequest(
            structure=StructureInput(
                blocks=[BlockCells(block_id=b, cells=c.astype(np.int32)) for b, c in blocks]
            ),
            settings=settings,
        )
        return tuple(client.call(ANALYSE, request).failing)

    return oracle


def build(
    site: str, bus: BusConfig, metrics_port: int | None = 0, metrics_host: str = "127.0.0.1"
) -> ServiceRuntime:
    """The evolver's runtime with its procedures registered."""
    runtime = ServiceRuntime(
        SERVICE,
        site,
        bus,
        metrics_port=metrics_port,
        metrics_host=metrics_host,
        threads=SOLVER_HANDLER_THREADS,
    )

    def supports(request: SupportsRequest) -> SupportsReply:
        return handle_supports(request, bus_oracle(runtime, request.t_snap_n))

    runtime.serve(SUPPORTS, supports)
    return runtime
