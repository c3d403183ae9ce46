"""Load on a local site: concurrent clients against the voxeliser and stability services, and
whether a health query still gets through, per handler-thread count.

For each ``--threads`` setting a site of its own (voxeliser + stability, every service started
with ``--threads N``) runs on loopback; ``--clients`` spawned client processes then send
``analyse`` (a few blocks) and ``voxelise`` (a benchmark structure) queries, alternately and
back to back, for ``--duration-s``, while one more process asks each service for ``info`` once
every ``--health-interval-s`` and times it. Printed per setting: requests per second, the
50/90/99th-percentile round trip per procedure, errors; the slowest health answer and the
health queries that failed or took longer than ``--health-timeout-s`` (misses).

Clients are spawned, never forked: this process holds the site's router session.

    .venv/bin/python bench/load.py [--clients 4] [--duration-s 20] [--threads 1,2,4]
"""

from __future__ import annotations

import argparse
import multiprocessing
import tempfile
import time
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import numpy as np

from deploy.site import Site, free_loopback_port
from proto.client import connect
from proto.errors import LatticeTwinError
from proto.messages import Empty
from proto.procedures import info
from proto.stability import ANALYSE, AnalyseRequest, BlockCells, StructureInput
from proto.voxeliser import VOXELISE, VoxeliseRequest

SITE: Final[str] = "load"
SERVICES: Final[tuple[str, ...]] = ("voxeliser", "stability")

START_DELAY_S: Final[float] = 5.0
"""Time given to the spawned clients to import and connect before every one starts at once."""

CALL_TIMEOUT_S: Final[float] = 30.0
"""Per-call timeout of the load clients: a slower call counts as an error."""


def few_blocks() -> AnalyseRequest:
    """Three 2x1 blocks: two stacked on the ground and one half over the edge (a cantilever)."""
    blocks = [
        BlockCells(block_id="a", cells=np.array([[0, 0, 0], [1, 0, 0]])),
        BlockCells(block_id="b", cells=np.array([[0, 0, 1], [1, 0, 1]])),
        BlockCells(block_id="c", cells=np.array([[1, 0, 2], [2, 0, 2]])),
    ]
    return AnalyseRequest(structure=StructureInput(blocks=blocks))


@dataclass
class Calls:
    """What one client saw: round trips in seconds per procedure, and error kinds."""

    latency_s: dict[str, list[float]] = field(default_factory=dict)
    errors: Counter[str] = field(default_factory=Counter)


def load_client(endpoint: str, structure: str, start_unix_s: float, end_unix_s: float) -> Calls:
    """One client process: ``analyse`` and ``voxelise`` in turn, back to back, until the end."""
    calls = Calls({ANALYSE.name: [], VOXELISE.name: []})
    analyse_request, voxelise_request = few_blocks(), VoxeliseRequest(structure=structure)
    with connect(site=SITE, endpoint=endpoint, timeout_s=CALL_TIMEOUT_S) as client:
        time.sleep(max(0.0, start_unix_s - time.time()))
        turn = 0
        while time.time() < end_unix_s:
            t0 = time.perf_counter()
            try:
                if turn % 2 == 0:
                    client.call(ANALYSE, analyse_request)
                    name = ANALYSE.name
                else:
                    client.call(VOXELISE, voxelise_request)
                    name = VOXELISE.name
                calls.latency_s[name].append(time.perf_counter() - t0)
            except LatticeTwinError as exc:
                name = ANALYSE.name if turn % 2 == 0 else VOXELISE.name
                calls.errors[f"{name}: {type(exc).__name__}"] += 1
            turn += 1
    return calls


@dataclass
class Health:
    """What the health client saw per service: every ``info`` round trip, and the misses."""

    latency_s: dict[str, list[float]] = field(default_factory=dict)
    misses: Counter[str] = field(default_factory=Counter)


def health_client(
    endpoint: str, start_unix_s: float, end_unix_s: float, interval_s: float, timeout_s: float
) -> Health:
    """Ask every service for ``info`` once per ``interval_s``; a failure or a late answer is a
    miss."""
    health = Health({s: [] for s in SERVICES})
    with connect(site=SITE, endpoint=endpoint, timeout_s=timeout_s) as client:
        time.sleep(max(0.0, start_unix_s - time.time()))
        next_s = time.time()
        while next_s < end_unix_s:
            for service in SERVICES:
                t0 = time.perf_counter()
                try:
                    client.call(info(service), Empty())
                    elapsed_s = time.perf_counter() - t0
                    health.latency_s[service].append(elapsed_s)
                    if elapsed_s > timeout_s:
                        health.misses[service] += 1
                except LatticeTwinError:
                    health.latency_s[service].append(time.perf_counter() - t0)
                    health.misses[service] += 1
            next_s += interval_s
            time.sleep(max(0.0, next_s - time.time()))
    return health


@dataclass(frozen=True)
class Setting:
    threads: int
    duration_s: float
    calls: list[Calls]
    health: Health


def run_setting(args: argparse.Namespace, threads: int, logs: Path) -> Setting:
    """One site with ``threads`` handler threads per service, loaded for ``duration_s``."""
    with Site(
        name=SITE,
        listen=(f"tcp/127.0.0.1:{free_loopback_port()}",),
        services=SERVICES,
        log_dir=logs / f"threads-{threads}",
        data_dir=logs / f"threads-{threads}" / "data",
        service_args={s: ["--metrics-port", "-1", "--threads", str(threads)] for s in SERVICES},
    ) as site:
        with connect(site=SITE, endpoint=site.endpoint, timeout_s=CALL_TIMEOUT_S) as warm:
            warm.call(ANALYSE, few_blocks())  # first queries declare routes, load the solver
            warm.call(VOXELISE, VoxeliseRequest(structure=args.structure))
        start_unix_s = time.time() + START_DELAY_S
        end_unix_s = start_unix_s + args.duration_s
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(args.clients + 1, mp_context=context) as pool:
            clients = [
                pool.submit(load_client, site.endpoint, args.structure, start_unix_s, end_unix_s)
                for _ in range(args.clients)
            ]
            health = pool.submit(
                health_client,
                site.endpoint,
                start_unix_s,
                end_unix_s,
                args.health_interval_s,
                args.health_timeout_s,
            )
            return Setting(threads, args.duration_s, [c.result() for c in clients], health.result())


def _ms(values: Sequence[float], q: float) -> str:
    return f"{np.percentile(values, q) * 1e3:8.1f}" if values else f"{'-':>8}"


def print_table(settings: Sequence[Setting]) -> None:
    print(
        f"{'threads':>7} {'procedure':<10} {'calls':>7} {'req/s':>7} "
        f"{'p50 ms':>8} {'p90 ms':>8} {'p99 ms':>8} {'errors':>6}"
    )
    for s in settings:
        total_calls = 0
        for name in (ANALYSE.name, VOXELISE.name):
            latency_s = [x for c in s.calls for x in c.latency_s[name]]
            errors = sum(n for c in s.calls for k, n in c.errors.items() if k.startswith(name))
            total_calls += len(latency_s)
            print(
                f"{s.threads:>7} {name:<10} {len(latency_s):>7} "
                f"{len(latency_s) / s.duration_s:>7.1f} {_ms(latency_s, 50)} {_ms(latency_s, 90)} "
                f"{_ms(latency_s, 99)} {errors:>6}"
            )
        errors_total = sum(sum(c.errors.values()) for c in s.calls)
        print(
            f"{s.threads:>7} {'(all)':<10} {total_calls:>7} {total_calls / s.duration_s:>7.1f} "
            f"{'':>8} {'':>8} {'':>8} {errors_total:>6}"
        )
    print()
    print(f"{'threads':>7} {'health of':<10} {'polls':>7} {'max ms':>8} {'misses':>6}")
    for s in settings:
        for service in SERVICES:
            latency_s = s.health.latency_s[service]
            worst = f"{max(latency_s) * 1e3:8.1f}" if latency_s else f"{'-':>8}"
            print(
                f"{s.threads:>7} {service:<10} {len(latency_s):>7} {worst} "
                f"{s.health.misses[service]:>6}"
            )
    kinds = Counter[str]()
    for s in settings:
        for c in s.calls:
            kinds.update({f"threads {s.threads}, {k}": n for k, n in c.errors.items()})
    for kind, n in sorted(kinds.items()):
        print(f"error: {kind} x{n}")


def main(args: argparse.Namespace) -> None:
    logs = Path(tempfile.mkdtemp(prefix="lt-bench-load-"))
    print(
        f"{args.clients} clients x {args.duration_s:g} s per setting, analyse (3 blocks) and "
        f"voxelise {args.structure}; health every {args.health_interval_s:g} s "
        f"(miss: error or > {args.health_timeout_s:g} s); logs in {logs}",
        flush=True,
    )
    settings = []
    for threads in args.threads:
        settings.append(run_setting(args, threads, logs))
        print(f"threads={threads} done", flush=True)
    print()
    print_table(settings)


def _thread_counts(text: str) -> list[int]:
    counts = [int(t) for t in text.split(",") if t.strip()]
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError("a comma-separated list of thread counts >= 1")
    return counts


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clients", type=int, default=4, help="load client processes")
    parser.add_argument("--duration-s", type=float, default=20.0, help="load time per setting")
    parser.add_argument(
        "--threads", type=_thread_counts, default=[1, 2, 4], help="handler threads, e.g. 1,2,4"
    )
    parser.add_argument("--structure", default="simple-bench", help="what voxelise voxelises")
    parser.add_argument("--health-interval-s", type=float, default=1.0)
    parser.add_argument(
        "--health-timeout-s", type=float, default=2.0, help="a slower info is a miss"
    )
    main(parser.parse_args())
