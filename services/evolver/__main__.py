"""``python -m services.evolver``: run the evolver service until SIGTERM or Ctrl-C."""

import sys

from proto.launch import service_main
from services.evolver.service import build

if __name__ == "__main__":
    sys.exit(service_main("evolver", build))
