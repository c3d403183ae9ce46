"""``python -m services.planner``: run the planner service until SIGTERM or Ctrl-C."""

import sys

from proto.launch import service_main
from services.planner.service import build

if __name__ == "__main__":
    sys.exit(service_main("planner", build))
