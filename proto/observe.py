"""Observability shared by every service: Prometheus metrics and structlog JSON logs.

Each service process owns one ``CollectorRegistry`` (never the global one) served over HTTP on a
loopback port by default. Every metric name starts with ``lt_``; the RPC metrics below are the
same in every service, so one Grafana dashboard reads them all.
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass
from typing import Any, Final, TextIO

import structlog
from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, start_http_server

METRIC_PREFIX: Final[str] = "lt_"
DEFAULT_METRICS_HOST: Final[str] = "127.0.0.1"
"""Metrics bind to loopback unless a site file names another address."""

LATENCY_BUCKETS_S: Final[tuple[float, ...]] = (
    0.0005,
    0.001,
    0.0025,
    0.005,
    0.01,
    0.025,
    0.05,
    0.1,
    0.25,
    0.5,
    1.0,
    2.5,
    5.0,
    10.0,
    30.0,
    60.0,
)
"""Request latency buckets: sub-millisecond bus hops up to minute-long solves."""


@dataclass
class RpcMetrics:
    """The per-procedure metrics every service exports."""

    registry: CollectorRegistry
    requests: Counter
    errors: Counter
    latency: Histogram
    up: Gauge
    in_flight: Gauge


def rpc_metrics(service: str, registry: CollectorRegistry | None = None) -> RpcMetrics:
    """Create the RPC metrics for one service in its own registry."""
    reg = registry if registry is not None else CollectorRegistry()
    requests = Counter(
        "lt_rpc_requests",
        "Requests answered, by procedure and outcome (ok or error).",
        ["service", "procedure", "outcome"],
        registry=reg,
    )
    errors = Counter(
        "lt_rpc_errors",
        "Error replies, by procedure and error code.",
        ["service", "procedure", "code"],
        registry=reg,
    )
    latency = Histogram(
        "lt_rpc_duration_seconds",
        "Time from receiving a query to sending its reply.",
        ["service", "procedure"],
        buckets=LATENCY_BUCKETS_S,
        registry=reg,
    )
    up = Gauge("lt_service_up", "1 while the service is serving.", ["service"], registry=reg)
    in_flight = Gauge("lt_rpc_in_flight", "Requests being handled now.", ["service"], registry=reg)
    up.labels(service=service).set(0)
    return RpcMetrics(reg, requests, errors, latency, up, in_flight)


JOB_DURATION_BUCKETS_S: Final[tuple[float, ...]] = (
    0.1,
    1.0,
    10.0,
    60.0,
    300.0,
    900.0,
    1800.0,
    3600.0,
    7200.0,
    14400.0,
)
"""Job duration buckets: sub-second test jobs up to training and village builds of hours."""


@dataclass
class JobMetrics:
    """The long-work metrics of a service that serves jobs (same registry as its RPC metrics).

    ``submits`` answers: started (a new job), resumed (a failed or interrupted one run again),
    from_store (done or still in flight: nothing new started). ``finished`` outcomes: done,
    failed, interrupted.
    """

    submits: Counter
    finished: Counter
    running: Gauge
    queued: Gauge
    duration: Histogram


def job_metrics(service: str, registry: CollectorRegistry) -> JobMetrics:
    """Create the job metrics for one service in its registry."""
    submits = Counter(
        "lt_job_submits",
        "Job submits, by procedure and answer (started, resumed, from_store).",
        ["service", "procedure", "answer"],
        registry=registry,
    )
    finished = Counter(
        "lt_jobs",
        "Job runs finished, by procedure and outcome (done, failed, interrupted).",
        ["service", "procedure", "outcome"],
        registry=registry,
    )
    running = Gauge("lt_jobs_running", "Jobs running now.", ["service"], registry=registry)
    queued = Gauge(
        "lt_jobs_queued", "Jobs waiting for a job worker.", ["service"], registry=registry
    )
    duration = Histogram(
        "lt_job_duration_seconds",
        "Time a job's work ran, from start to done, failed or interrupted.",
        ["service", "procedure"],
        buckets=JOB_DURATION_BUCKETS_S,
        registry=registry,
    )
    running.labels(service=service).set(0)
    queued.labels(service=service).set(0)
    return JobMetrics(submits, finished, running, queued, duration)


def serve_metrics(registry: CollectorRegistry, port: int, host: str = DEFAULT_METRICS_HOST) -> Any:
    """Serve ``/metrics`` on ``host:port`` (0 picks a free port); returns the HTTP server."""
    server, _thread = start_http_server(port, addr=host, registry=registry)
    return server


def configure_logging(service: str, stream: TextIO = sys.stderr, level: int = logging.INFO) -> None:
    """structlog to JSON lines on ``stream``, every event tagged with the service name."""
    structlog.configure(
        processors=[
            structlog.contextvars.merge_contextvars,
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            structlog.processors.format_exc_info,
            structlog.processors.JSONRenderer(),
        ],
        wrapper_class=structlog.make_filtering_bound_logger(level),
        logger_factory=structlog.PrintLoggerFactory(file=stream),
        cache_logger_on_first_use=False,
    )
    structlog.contextvars.bind_contextvars(service=service)


def logger() -> Any:
    """The process's structlog logger."""
    return structlog.get_logger()
