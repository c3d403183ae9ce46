"""The typed synchronous client: one call, one typed reply, or a clear exception.

    with connect(site="local") as client:
        reply = client.call(VOXELISE, VoxeliseRequest(structure="simple-bench"), timeout_s=30)

A query that no queryable matches ends at once with no reply in Zenoh 1.x: that becomes
``ServiceUnavailable``, never a hang. A slow service becomes ``CallTimeout``; a structured
error reply becomes ``RemoteError``.

Long work (``JobProcedure``) is submitted, then waited for::

    submitted = client.submit(TRAIN, request)                  # at once: job id and state
    result = client.wait(TRAIN, submitted.job_id, timeout_s=3600, on_progress=print)
    result = client.run_job(TRAIN, request, timeout_s=3600)    # both in one
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Final

import zenoh

from proto import codec, keys
from proto.bus import DEFAULT_ROUTER_ENDPOINT, BusConfig, open_session
from proto.errors import CallTimeout, DecodeError, RemoteError, ServiceUnavailable
from proto.messages import ErrorReply, JobQuery, JobStatus, JobSubmitted, Progress
from proto.procedures import JobProcedure, Procedure, Rep, Req, job_result, job_status

DEFAULT_TIMEOUT_S: Final[float] = 30.0
"""Per-call timeout when the caller names none."""

JOB_POLL_INTERVAL_S: Final[float] = 0.25
"""How often ``wait`` asks ``job_status``; a final progress message makes it ask at once."""

_ZENOH_TIMEOUT_PAYLOAD: Final[bytes] = b"Timeout"


@dataclass
class Client:
    """Calls procedures on one site over an open session."""

    session: zenoh.Session
    site: str
    wire_format: codec.WireFormat = codec.MSGPACK
    timeout_s: float = DEFAULT_TIMEOUT_S

    def call(
        self, procedure: Procedure[Req, Rep], request: Req, timeout_s: float | None = None
    ) -> Rep:
        """Send ``request`` and return the typed reply."""
        if not isinstance(request, procedure.request_type):
            raise TypeError(
                f"{procedure.name} takes {procedure.request_type.__name__}, "
                f"not {type(request).__name__}"
            )
        timeout = self.timeout_s if timeout_s is None else timeout_s
        key = keys.rpc(self.site, procedure.service, procedure.name)
        replies = self.session.get(
            key,
            payload=codec.encode(request, self.wire_format),
            encoding=zenoh.Encoding(self.wire_format),
            timeout=timeout,
        )
        for reply in replies:
            if reply.ok is not None:
                fmt = codec.wire_format(str(reply.ok.encoding))
                return codec.decode(reply.ok.payload.to_bytes(), procedure.reply_type, fmt)
            err = reply.err
            if err is None:
                continue
            body = err.payload.to_bytes()
            if body == _ZENOH_TIMEOUT_PAYLOAD:
                raise CallTimeout(procedure.service, key, timeout)
            try:
                error = codec.decode(body, ErrorReply, codec.wire_format(str(err.encoding)))
            except DecodeError:
                error = ErrorReply(code="bad_reply", message=body[:200].decode(errors="replace"))
            raise RemoteError(error)
        raise ServiceUnavailable(procedure.service, key)

    def submit(self, procedure: JobProcedure[Req, Rep], request: Req) -> JobSubmitted:
        """Start long work (or find it in the service's store); answers at once."""
        return self.call(procedure.submit, request)

    def wait(
        self,
        procedure: JobProcedure[Req, Rep],
        job_id: str,
        timeout_s: float,
        on_progress: Callable[[Progress], None] | None = None,
    ) -> Rep:
        """Follow a job until it ends; its typed result, or RemoteError with its stored error
        (code ``job_interrupted`` when it was interrupted), or CallTimeout after ``timeout_s``.

        ``on_progress`` runs on the calling thread for each progress message published.
        """
        key = keys.job(self.site, job_id, "progress")
        progress: queue.Queue[bytes] = queue.Queue()

        def on_sample(sample: zenoh.Sample) -> None:
            progress.put(sample.payload.to_bytes())

        deadline = time.monotonic() + timeout_s
        subscriber = self.session.declare_subscriber(key, on_sample)
        try:
            next_poll_s = 0.0
            while True:
                now = time.monotonic()
                if now >= next_poll_s:
                    status = self.call(
                        job_status(procedure.service),
                        JobQuery(job_id=job_id),
                        timeout_s=max(0.1, min(self.timeout_s, deadline - now)),
                    )
                    if status.state in ("done", "failed", "interrupted"):
                        return self._finished(procedure, status)
                    next_poll_s = now + JOB_POLL_INTERVAL_S
                if now >= deadline:
                    raise CallTimeout(procedure.service, key, timeout_s)
                try:
                    body = progress.get(timeout=max(0.0, min(next_poll_s, deadline) - now))
                except queue.Empty:
                    continue
                try:
                    message = codec.decode(body, Progress)
                except DecodeError:
                    continue
                if on_progress is not None:
                    on_progress(message)
                if message.state != "running":
                    next_poll_s = 0.0
        finally:
            subscriber.undeclare()

    def run_job(
        self,
        procedure: JobProcedure[Req, Rep],
        request: Req,
        timeout_s: float,
        on_progress: Callable[[Progress], None] | None = None,
    ) -> Rep:
        """``submit`` then ``wait``: the job's typed result."""
        submitted = self.submit(procedure, request)
        return self.wait(procedure, submitted.job_id, timeout_s, on_progress)

    def _finished(self, procedure: JobProcedure[Req, Rep], status: JobStatus) -> Rep:
        if status.state == "interrupted":
            raise RemoteError(
                ErrorReply(
                    code="job_interrupted",
                    message=f"job {status.job_id} was interrupted; submit it again to resume",
                    service=procedure.service,
                )
            )
        if status.state == "failed":
            raise RemoteError(
                status.error
                or ErrorReply(code="job_failed", message=status.message, service=procedure.service)
            )
        result = self.call(job_result(procedure.service), JobQuery(job_id=status.job_id))
        if result.error is not None:
            raise RemoteError(result.error)
        if result.result is None:
            raise RemoteError(ErrorReply(code="bad_reply", message="a done job without a result"))
        return codec.decode(result.result, procedure.result_type)


@contextmanager
def connect(
    site: str = "local",
    endpoint: str = DEFAULT_ROUTER_ENDPOINT,
    wire_format: codec.WireFormat = codec.MSGPACK,
    timeout_s: float = DEFAULT_TIMEOUT_S,
) -> Iterator[Client]:
    """A client-mode session to the site's router, closed when the block ends."""
    session = open_session(BusConfig(mode="client", connect=(endpoint,), connect_timeout_ms=2000))
    try:
        yield Client(session, site, wire_format, timeout_s)
    finally:
        session.close()
