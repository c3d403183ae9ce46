"""The twin on the bus: the only file of this service that touches the transport.

``fk``, ``ik`` and ``path`` answer in milliseconds. ``catalog`` reports the compiled clip
library of §4.3 and its validation: the library is compiled on the first call (about 20 s)
and cached under ``<data-dir>/twin/clips`` by a hash of the model, so later calls and
restarts load it in milliseconds.
"""

from __future__ import annotations

import tempfile
import threading
from pathlib import Path
from typing import Final

from proto.bus import BusConfig, ServiceRuntime
from proto.messages import Empty
from proto.twin import CATALOG, FK, IK, PATH, SERVICE, CatalogReply
from services.twin.clip_cache import load_or_compile
from services.twin.clip_validation import ValidationReport, validate
from services.twin.clips import ClipLibrary
from services.twin.handlers import ROBOT_LOCK, handle_catalog, handle_fk, handle_ik, handle_path

CLIP_DIR: Final[str] = "clips"
"""Folder of the clip cache under the twin's data folder."""


def build(
    site: str, bus: BusConfig, metrics_port: int | None = 0, metrics_host: str = "127.0.0.1"
) -> ServiceRuntime:
    """The twin's runtime with its procedures registered."""
    runtime = ServiceRuntime(
        SERVICE, site, bus, metrics_port=metrics_port, metrics_host=metrics_host
    )
    lock = threading.Lock()
    compiled: list[tuple[ClipLibrary, ValidationReport]] = []
    scratch: list[tempfile.TemporaryDirectory[str]] = []

    def library() -> tuple[ClipLibrary, ValidationReport]:
        with lock:  # one compile, whoever asks first; the others wait for it
            if not compiled:
                if runtime.data_dir is not None:
                    root = runtime.data_dir / SERVICE / CLIP_DIR
                else:
                    scratch.append(tempfile.TemporaryDirectory(prefix="lt-twin-clips-"))
                    root = Path(scratch[0].name)
                with ROBOT_LOCK:
                    lib = load_or_compile(root)
                    compiled.append((lib, validate(lib)))
            return compiled[0]

    def catalog(request: Empty) -> CatalogReply:
        return handle_catalog(request, *library())

    runtime.serve(FK, handle_fk)
    runtime.serve(IK, handle_ik)
    runtime.serve(CATALOG, catalog)
    runtime.serve(PATH, handle_path)
    return runtime
