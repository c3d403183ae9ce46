"""The twin on the bus: the only file of this service that touches the transport.

``fk``, ``ik``, ``path`` and ``place`` answer in milliseconds; ``build`` is a job that plans and
simulates one structure's build and then plays its timeline, publishing every robot state on
``lt/{site}/@v1/twin/evt/robots/{robot}``. ``catalog`` reports the compiled clip
library of §4.3 and its validation: the library is compiled on the first call (about 20 s)
and cached under ``<data-dir>/twin/clips`` by a hash of the model, so later calls and
restarts load it in milliseconds. ``macros`` answers the bridge's macro table (§5.3.2) from
the same library.
"""

from __future__ import annotations

import contextlib
import tempfile
import threading
from pathlib import Path
from typing import Final

import zenoh

from proto import codec, keys
from proto.bus import BusConfig, ServiceRuntime, put_commands
from proto.jobs import ProgressSink
from proto.messages import Empty
from proto.twin import (
    BUILD,
    CATALOG,
    CYCLE,
    FK,
    IK,
    MACROS,
    PATH,
    PLACE,
    ROBOT_TOPIC,
    SERVICE,
    BuildReply,
    BuildRequest,
    CatalogReply,
    MacrosReply,
    MacrosRequest,
)
from services.twin.clip_cache import library_key, load_or_compile
from services.twin.clip_validation import ValidationReport, validate
from services.twin.clips import ClipLibrary
from services.twin.handlers import (
    ROBOT_LOCK,
    handle_build,
    handle_catalog,
    handle_cycle,
    handle_fk,
    handle_ik,
    handle_macros,
    handle_path,
    handle_place,
)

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

    def macros(request: MacrosRequest) -> MacrosReply:
        with ROBOT_LOCK:
            key = library_key()
        return handle_macros(request, key, lambda: library()[0])

    def build_job(request: BuildRequest, sink: ProgressSink) -> BuildReply:
        reply = handle_build(request, sink)
        session = runtime.session
        if session is not None:  # play the timeline: every robot state on its event key
            with contextlib.suppress(zenoh.ZError):  # a closing session keeps the result
                put_commands(session, (
                    (keys.evt(runtime.site, SERVICE, ROBOT_TOPIC, str(e.robot)), codec.encode(e))
                    for e in reply.events
                ))  # fmt: skip
        return reply

    runtime.serve(FK, handle_fk)
    runtime.serve(IK, handle_ik)
    runtime.serve(CATALOG, catalog)
    runtime.serve(MACROS, macros)
    runtime.serve(PATH, handle_path)
    runtime.serve(PLACE, handle_place)
    runtime.serve(CYCLE, handle_cycle)
    runtime.serve_job(BUILD, build_job)
    return runtime
