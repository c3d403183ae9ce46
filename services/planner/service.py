"""The planner on the bus: the only file of this service that touches the transport.

``pattern`` is a plain procedure; ``plan`` is a job. Its buildability checker certifies every
prefix through the stability service's ``certify`` on the planner's own session. Unique patches
are solved on a spawn-based local process pool, or on a Ray cluster when the site names one
(``LT_RAY_ADDRESS``, e.g. ``10.0.0.5:6379``; see ``deploy/ray/README.md``).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import NDArray
from prometheus_client import Counter, Gauge, Histogram

from proto.bus import SOLVER_HANDLER_THREADS, BusConfig, ServiceRuntime
from proto.client import Client
from proto.errors import ServiceError
from proto.jobs import ProgressSink
from proto.observe import JOB_DURATION_BUCKETS_S
from proto.planner import PATCHES, PATTERN, PLAN, SERVICE, SKIN, PlanReply, PlanRequest
from proto.stability import (
    ANALYSE,
    CERTIFY,
    AnalyseRequest,
    BlockCells,
    CertifyRequest,
    Robot,
    SolveSettings,
    StructureInput,
)
from services.planner.buildability import CertifyOracle, CertifyOutcome, Stance, StateOracle
from services.planner.executors import Executor, LocalExecutor, RayExecutor
from services.planner.handlers import handle_patches, handle_pattern, handle_plan, handle_skin
from services.planner.registry import ModelRegistry

CERTIFY_TIMEOUT_S: Final[float] = 600.0
"""Timeout of one ``certify`` query: every prefix of a 10,000-voxel build, warm-started."""

RAY_ADDRESS_ENV: Final[str] = "LT_RAY_ADDRESS"
"""Environment variable naming the site's Ray cluster; unset: the local process pool."""

LOCAL_WORKERS: Final[int] = 2
"""Worker processes of the local pool: one per core of a 2-core edge machine."""


class StabilityUnavailableError(ServiceError):
    code = "stability_unavailable"


class ExecutorUnavailableError(ServiceError):
    code = "executor_unavailable"


def bus_oracle(runtime: ServiceRuntime, t_snap_n: float) -> CertifyOracle:
    """Certify every prefix with the site's stability service."""
    if runtime.session is None:
        raise StabilityUnavailableError("the planner is not connected to the bus")
    client = Client(runtime.session, runtime.site, timeout_s=CERTIFY_TIMEOUT_S)

    def oracle(
        blocks: Sequence[tuple[str, NDArray[np.int64]]], stances: Sequence[Sequence[Stance]]
    ) -> CertifyOutcome:
        request = CertifyRequest(
            structure=StructureInput(
                blocks=[BlockCells(block_id=b, cells=c.astype(np.int32)) for b, c in blocks]
            ),
            stances=[[_robot(s) for s in step] for step in stances] if any(stances) else [],
            settings=SolveSettings(t_snap_n=t_snap_n),
        )
        reply = client.call(CERTIFY, request)
        return CertifyOutcome(
            all_stand=reply.all_stand,
            first_failing_step=reply.first_failing_step,
            failing_block_ids=tuple(v.block_id for v in reply.first_failing),
            solve_s=reply.total_s,
            failing_steps=tuple(v.step for v in reply.steps if not v.stable),
        )

    return oracle


def bus_judge(runtime: ServiceRuntime, t_snap_n: float) -> StateOracle:
    """One state's verdict from the site's stability service (``analyse``)."""
    if runtime.session is None:
        raise StabilityUnavailableError("the planner is not connected to the bus")
    client = Client(runtime.session, runtime.site, timeout_s=CERTIFY_TIMEOUT_S)

    def judge(
        blocks: Sequence[tuple[str, NDArray[np.int64]]], stances: Sequence[Stance]
    ) -> tuple[bool, tuple[str, ...]]:
        reply = client.call(
            ANALYSE,
            AnalyseRequest(
                structure=StructureInput(
                    blocks=[BlockCells(block_id=b, cells=c.astype(np.int32)) for b, c in blocks]
                ),
                robots=[_robot(s) for s in stances],
                settings=SolveSettings(t_snap_n=t_snap_n),
            ),
        )
        return reply.stable, tuple(reply.failing)

    return judge


def _robot(s: Stance) -> Robot:
    return Robot(
        feet=(s.feet_cells[0].astype(np.int32), s.feet_cells[1].astype(np.int32)),
        mass_kg=s.mass_kg,
    )


def make_executor(request: PlanRequest) -> Executor:
    """The request's executor: Ray when asked for or named by the site, else the local pool."""
    address = os.environ.get(RAY_ADDRESS_ENV)
    if request.executor == "ray" and not address:
        raise ExecutorUnavailableError(
            f"no Ray cluster: the site names none ({RAY_ADDRESS_ENV} is unset)", "executor"
        )
    if address and request.executor != "local":
        return RayExecutor(address)
    return LocalExecutor(LOCAL_WORKERS)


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
    scratch: list[tempfile.TemporaryDirectory[str]] = []

    def data_dir() -> Path:
        if runtime.data_dir is not None:
            return runtime.data_dir
        if not scratch:
            scratch.append(tempfile.TemporaryDirectory(prefix="lt-planner-models-"))
        return Path(scratch[0].name)

    registry = runtime.metrics.registry
    fraction = Gauge(
        "lt_planner_plan_fraction_done",
        "Progress of the plan job running now, 0..1 (0 when none has run).",
        registry=registry,
    )
    env_steps = Counter(
        "lt_planner_env_steps",
        "Environment steps of patch training, counted when a plan job finishes.",
        ["strategy"],
        registry=registry,
    )
    patches = Counter(
        "lt_planner_patches",
        "Unique patches solved by finished plan jobs.",
        ["strategy"],
        registry=registry,
    )
    train = Histogram(
        "lt_planner_train_seconds",
        "Patch training time of one plan job.",
        buckets=JOB_DURATION_BUCKETS_S,
        registry=registry,
    )
    plans = Counter(
        "lt_planner_plans",
        "Finished plan jobs, by strategy and the checker's verdict (buildable: true or false).",
        ["strategy", "buildable"],
        registry=registry,
    )

    def plan(request: PlanRequest, sink: ProgressSink) -> PlanReply:
        oracle = bus_oracle(runtime, request.t_snap_n) if request.certify else None
        judge = bus_judge(runtime, request.t_snap_n) if request.certify else None
        executor = make_executor(request)

        def progress(stage: str, fraction_done: float, message: str = "") -> None:
            fraction.set(fraction_done)
            sink(stage, fraction_done, message)

        try:
            with ModelRegistry(data_dir()) as models:
                reply = handle_plan(request, progress, oracle, executor, models, judge)
        finally:
            executor.close()
        fraction.set(1.0)
        env_steps.labels(strategy=reply.strategy).inc(reply.env_steps)
        patches.labels(strategy=reply.strategy).inc(reply.unique_patches)
        train.observe(reply.train_s)
        plans.labels(strategy=reply.strategy, buildable=str(reply.buildable).lower()).inc()
        return reply

    runtime.serve(PATTERN, handle_pattern)
    runtime.serve(PATCHES, handle_patches)
    runtime.serve(SKIN, handle_skin)
    runtime.serve_job(PLAN, plan)
    return runtime
