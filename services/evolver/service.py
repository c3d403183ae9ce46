"""The evolver on the bus: the only file of this service that touches the transport.

Its oracle is the stability service: each verdict the supports loop needs is an ``analyse``
query on the evolver's own session. ``evolve`` is a job; its probes and its final build are
``plan`` jobs of the site's planner, and the patch grid it grows on is the planner's
``patches`` answer.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from proto.bus import SOLVER_HANDLER_THREADS, BusConfig, ServiceRuntime
from proto.client import Client
from proto.errors import ServiceError
from proto.evolver import (
    EVOLVE,
    SERVICE,
    SUPPORTS,
    EvolveReply,
    EvolveRequest,
    SupportsReply,
    SupportsRequest,
)
from proto.jobs import ProgressSink
from proto.messages import Progress
from proto.planner import PATCHES, PLAN, PatchBox, PatchesRequest, PlanReply, PlanRequest
from proto.stability import ANALYSE, AnalyseRequest, BlockCells, SolveSettings, StructureInput
from services.evolver.evolve import PatchesFn, PlanFn, ProbeRole
from services.evolver.handlers import grid_of, handle_evolve, handle_supports
from services.evolver.supports import Oracle

ORACLE_TIMEOUT_S = 300.0
"""Per-verdict timeout of the stability query (the largest cold solves take tens of seconds)."""


PLAN_TIMEOUT_S = 3_600.0
"""Longest one probe or build plan job may take before the evolve job fails."""


class OracleUnavailableError(ServiceError):
    code = "stability_unavailable"


class PlannerUnavailableError(ServiceError):
    code = "planner_unavailable"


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


def bus_planner(
    runtime: ServiceRuntime, request: EvolveRequest, sink: ProgressSink
) -> tuple[PlanFn, PatchesFn]:
    """The site's planner as the evolution loop's ``plan`` and ``patches``."""
    if runtime.session is None:
        raise PlannerUnavailableError("the evolver is not connected to the bus")
    client = Client(runtime.session, runtime.site, timeout_s=ORACLE_TIMEOUT_S)

    def plan(required: np.ndarray, scaffold: np.ndarray, role: ProbeRole) -> PlanReply:
        probe = role == "probe"
        plan_request = PlanRequest(
            target=grid_of(request.target, required),
            name=f"{request.name}-{role}",
            strategy="search" if probe else request.strategy,
            scaffold=scaffold.astype(np.int32) if len(scaffold) else None,
            seed=request.seed,
            max_env_steps=request.max_env_steps,
            **({"node_budget": request.probe_node_budget} if probe else {}),
            patch_time_limit_s=request.patch_time_limit_s,
            t_snap_n=request.t_snap_n,
            robots=request.robots,
            certify=request.certify,
            warm_start=request.warm_start,
            executor=request.executor,
        )

        def forward(p: Progress) -> None:
            lo, span = (0.1, 0.4) if probe else (0.5, 0.5)
            sink(role, lo + span * p.fraction_done, f"{p.stage}: {p.message}"[:120])

        return client.run_job(PLAN, plan_request, PLAN_TIMEOUT_S, forward)

    def patches(cells: np.ndarray) -> list[PatchBox]:
        reply = client.call(PATCHES, PatchesRequest(target=grid_of(request.target, cells)))
        return list(reply.patches)

    return plan, patches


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

    def evolve(request: EvolveRequest, sink: ProgressSink) -> EvolveReply:
        plan, patches = bus_planner(runtime, request, sink)
        return handle_evolve(request, plan, patches, sink)

    runtime.serve(SUPPORTS, supports)
    runtime.serve_job(EVOLVE, evolve)
    return runtime
