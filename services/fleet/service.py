"""The fleet on the bus: the only file of this service that touches the transport.

``scene`` lays a village scene (or a handoff) out and answers the merged layout; ``build`` is
a job that simulates every structure's fleet on one clock, each robot's cycle planned by the
site's twin (its ``cycle`` procedure, one query per cycle on the fleet's own session) and each
of its stances on the structure checked by the site's stability service (``load_map`` once
per state, ``analyse`` where the map does not decide), and then plays the timeline on
``lt/{site}/@v1/fleet/evt/robots/{i}``, where the bridge relays it
to robots whose hardware link is on.
"""

from __future__ import annotations

import contextlib
from typing import Final

import zenoh
from prometheus_client import Counter, Gauge, Histogram

from proto import codec, keys
from proto.bus import SOLVER_HANDLER_THREADS, BusConfig, ServiceRuntime, put_commands
from proto.client import Client
from proto.errors import ServiceError
from proto.fleet import (
    BUILD,
    ROBOT_TOPIC,
    SCENE,
    SERVICE,
    FleetBuildReply,
    FleetBuildRequest,
)
from proto.jobs import ProgressSink
from proto.stability import ANALYSE, LOAD_MAP, SolveSettings
from proto.twin import CYCLE, CycleReply, CycleRequest
from services.fleet.handlers import handle_build, handle_scene
from services.fleet.simulate import CyclePlanner, StanceJudge
from services.fleet.stances import stability_service_judge

CYCLE_TIMEOUT_S: Final[float] = 120.0
"""Longest one cycle query to the twin may take (a long carried walk's A* is seconds)."""

STABILITY_TIMEOUT_S: Final[float] = 300.0
"""Longest one load map or exact solve may take (large structures' maps take seconds)."""


class TwinUnavailableError(ServiceError):
    code = "twin_unavailable"


def build(
    site: str, bus: BusConfig, metrics_port: int | None = 0, metrics_host: str = "127.0.0.1"
) -> ServiceRuntime:
    """The fleet's runtime with its procedures registered."""
    runtime = ServiceRuntime(
        SERVICE,
        site,
        bus,
        metrics_port=metrics_port,
        metrics_host=metrics_host,
        threads=SOLVER_HANDLER_THREADS,
    )
    registry = runtime.metrics.registry
    placed = Gauge(
        "lt_fleet_blocks_placed",
        "Blocks placed so far in the running or last build, per structure copy.",
        ["structure"],
        registry=registry,
    )
    planned = Gauge(
        "lt_fleet_blocks_planned",
        "Blocks the running or last build places, per structure copy.",
        ["structure"],
        registry=registry,
    )
    cycles = Histogram(
        "lt_fleet_cycle_plan_seconds",
        "Wall seconds of one cycle query to the twin.",
        registry=registry,
    )
    conflicts = Counter(
        "lt_fleet_conflicts_total", "Cycles deferred for another robot (defer-and-retry).",
        registry=registry,
    )  # fmt: skip

    def twin_planner() -> CyclePlanner:
        if runtime.session is None:
            raise TwinUnavailableError("the fleet is not connected to the bus")
        client = Client(runtime.session, runtime.site, timeout_s=CYCLE_TIMEOUT_S)

        def plan(request: CycleRequest) -> CycleReply:
            with cycles.time():
                return client.call(CYCLE, request)

        return plan

    def stability(t_snap_n: float) -> StanceJudge:
        if runtime.session is None:
            raise TwinUnavailableError("the fleet is not connected to the bus")
        client = Client(runtime.session, runtime.site, timeout_s=STABILITY_TIMEOUT_S)
        return stability_service_judge(
            lambda r: client.call(LOAD_MAP, r),
            lambda r: client.call(ANALYSE, r),
            SolveSettings(t_snap_n=t_snap_n),
        )

    def on_placed(copy_id: str, n: int, total: int) -> None:
        placed.labels(structure=copy_id).set(n)
        planned.labels(structure=copy_id).set(total)

    def build_job(request: FleetBuildRequest, sink: ProgressSink) -> FleetBuildReply:
        judge = stability(request.t_snap_n) if request.check_stances else None
        reply = handle_build(request, twin_planner(), sink, on_placed, judge)
        conflicts.inc(reply.conflicts)
        for s in reply.structures:
            placed.labels(structure=s.copy_id).set(s.placed)
            planned.labels(structure=s.copy_id).set(s.placements_planned)
        session = runtime.session
        if request.play and session is not None:
            with contextlib.suppress(zenoh.ZError):  # a closing session keeps the result
                put_commands(session, (
                    (keys.evt(runtime.site, SERVICE, ROBOT_TOPIC, str(e.robot)), codec.encode(e))
                    for e in reply.events
                ))  # fmt: skip
        return reply

    runtime.serve(SCENE, handle_scene)
    runtime.serve_job(BUILD, build_job)
    return runtime
