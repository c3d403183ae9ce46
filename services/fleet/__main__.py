"""``python -m services.fleet``: run the fleet service until SIGTERM or Ctrl-C."""

import sys

from proto.launch import service_main
from services.fleet.service import build

if __name__ == "__main__":
    sys.exit(service_main("fleet", build))
