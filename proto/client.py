"""The typed synchronous client: one call, one typed reply, or a clear exception.

    with connect(site="local") as client:
        reply = client.call(VOXELISE, VoxeliseRequest(structure="simple-bench"), timeout_s=30)

A query that no queryable matches ends at once with no reply in Zenoh 1.x: that becomes
``ServiceUnavailable``, never a hang. A slow service becomes ``CallTimeout``; a structured
error reply becomes ``RemoteError``.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Final

import zenoh

from proto import codec, keys
from proto.bus import DEFAULT_ROUTER_ENDPOINT, BusConfig, open_session
from proto.errors import CallTimeout, DecodeError, RemoteError, ServiceUnavailable
from proto.messages import ErrorReply
from proto.procedures import Procedure, Rep, Req

DEFAULT_TIMEOUT_S: Final[float] = 30.0
"""Per-call timeout when the caller names none."""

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
