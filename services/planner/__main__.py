"""``python -m services.planner``: run the planner service until SIGTERM or Ctrl-C.

Besides the flags every service takes, ``--ray-address HOST:PORT`` names the site's Ray
cluster (what ``LT_RAY_ADDRESS`` names; the site launcher passes the site file's
``ray_address``).
"""

import argparse
import os
import sys

from proto.launch import service_main
from services.planner.service import RAY_ADDRESS_ENV, build

if __name__ == "__main__":
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--ray-address", default=None)
    known, rest = pre.parse_known_args()
    if known.ray_address:
        os.environ[RAY_ADDRESS_ENV] = known.ray_address
    sys.exit(service_main("planner", build, rest))
