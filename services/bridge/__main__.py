"""``python -m services.bridge``: run the bridge until SIGTERM or Ctrl-C.

Besides the flags every service takes, ``--robots FILE`` names the TOML file (the site file)
whose ``[robots.NAME]`` tables give each robot's link (``services.bridge.robots``).
"""

import argparse
import functools
import sys
from pathlib import Path

from proto.launch import service_main
from proto.observe import configure_logging, logger
from services.bridge.robots import RobotsFileError, load_robots
from services.bridge.service import build

if __name__ == "__main__":
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--robots", type=Path, default=None)
    known, rest = pre.parse_known_args()
    try:
        robots = [] if known.robots is None else load_robots(known.robots)
    except RobotsFileError as exc:
        configure_logging("bridge")
        logger().error("service_failed", reason=f"{exc.field}: {exc.message}")
        sys.exit(1)
    sys.exit(service_main("bridge", functools.partial(build, robots=robots), rest))
