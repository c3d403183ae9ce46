"""``python -m services.voxeliser``: run the voxeliser service until SIGTERM or Ctrl-C."""

import sys

from proto.launch import service_main
from services.voxeliser.service import build

if __name__ == "__main__":
    sys.exit(service_main("voxeliser", build))
