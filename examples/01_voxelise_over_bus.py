"""Voxelise a benchmark structure through the bus, as any other tool would.

Start a site first (`latticetwin up`), then:

    python examples/01_voxelise_over_bus.py simple-bench
"""

from __future__ import annotations

import argparse

from proto.bus import DEFAULT_ROUTER_ENDPOINT
from proto.client import connect
from proto.voxeliser import VOXELISE, VoxeliseRequest


def main(site: str, endpoint: str, structure: str) -> None:
    with connect(site=site, endpoint=endpoint) as client:
        reply = client.call(VOXELISE, VoxeliseRequest(structure=structure), timeout_s=60)
    nx, ny, nz = reply.grid.shape
    print(f"{structure}: {reply.n_cells} cells on a {nx}x{ny}x{nz} grid")
    lowest = reply.grid.cells[reply.grid.cells[:, 2] == 0]
    print(f"{len(lowest)} cells stand on the ground")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("structure", nargs="?", default="simple-bench")
    parser.add_argument("--site", default="local")
    parser.add_argument("--connect", default=DEFAULT_ROUTER_ENDPOINT)
    args = parser.parse_args()
    main(args.site, args.connect, args.structure)
