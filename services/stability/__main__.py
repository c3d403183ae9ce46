"""``python -m services.stability``: run the stability service until SIGTERM or Ctrl-C."""

import sys

from proto.launch import service_main
from services.stability.service import build

if __name__ == "__main__":
    sys.exit(service_main("stability", build))
