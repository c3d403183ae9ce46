"""``python -m services.voxeliser``: run the voxeliser service until SIGTERM or Ctrl-C."""

from __future__ import annotations

import argparse
import sys

from proto.launch import add_service_arguments, bus_from_args, metrics_port_from_args, run_or_exit
from proto.observe import configure_logging
from services.voxeliser.service import build


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m services.voxeliser", description=__doc__)
    add_service_arguments(parser)
    args = parser.parse_args()
    configure_logging("voxeliser")
    runtime = build(args.site, bus_from_args(args), metrics_port_from_args(args), args.metrics_host)
    return run_or_exit(runtime)


if __name__ == "__main__":
    sys.exit(main())
