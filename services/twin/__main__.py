"""``python -m services.twin``: run the twin service until SIGTERM or Ctrl-C."""

import sys

from proto.launch import service_main
from services.twin.service import build

if __name__ == "__main__":
    sys.exit(service_main("twin", build))
