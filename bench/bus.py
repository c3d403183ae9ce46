"""Round trips through a local site: client -> router -> voxeliser process and back.

Prints, for a tiny call (``info``) and for voxelising benchmark structures, the median and
90th-percentile round-trip time and the time the voxeliser itself spent, in msgpack and JSON.
Service logs go to a temporary folder.

    .venv/bin/python bench/bus.py [--calls 50]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from deploy.site import Site, free_loopback_port
from proto import codec
from proto.client import Client, connect
from proto.messages import Empty
from proto.procedures import info
from proto.voxeliser import VOXELISE, VoxeliseRequest


def _time(call: Callable[[], float], n: int) -> tuple[list[float], list[float]]:
    call()  # warm: first query declares routes
    trips, inside = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        inner = call()
        trips.append(time.perf_counter() - t0)
        inside.append(inner)
    return trips, inside


def _row(name: str, trips: list[float], inside: list[float]) -> str:
    q = statistics.quantiles(trips, n=10)
    return (
        f"{name:<34} {statistics.median(trips) * 1e3:8.2f} {q[8] * 1e3:8.2f} "
        f"{statistics.median(inside) * 1e3:10.2f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--calls", type=int, default=50)
    args = parser.parse_args()
    logs = Path(tempfile.mkdtemp(prefix="lt-bench-"))
    with Site(
        name="bench", listen=(f"tcp/127.0.0.1:{free_loopback_port()}",), log_dir=logs
    ) as site:
        print(
            f"{'call':<34} {'median':>8} {'p90':>8} {'in service':>10}   (ms, {args.calls} calls)"
        )
        for fmt in (codec.MSGPACK, codec.JSON):
            with connect(site=site.name, endpoint=site.endpoint, wire_format=fmt) as client:
                print(
                    _row(
                        f"info [{fmt.split('/')[1]}]", *_time(lambda c=client: _info(c), args.calls)
                    )
                )
                for name in ("simple-bench", "enclosed-bench", "bhutan-house"):
                    request = VoxeliseRequest(structure=name)
                    print(
                        _row(
                            f"voxelise {name} [{fmt.split('/')[1]}]",
                            *_time(lambda c=client, r=request: _voxelise(c, r), args.calls),
                        )
                    )


def _info(client: Client) -> float:
    client.call(info("voxeliser"), Empty())
    return 0.0


def _voxelise(client: Client, request: VoxeliseRequest) -> float:
    reply = client.call(VOXELISE, request)
    return reply.load_s + reply.voxelise_s


if __name__ == "__main__":
    main()
