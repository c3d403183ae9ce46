"""A procedure: one queryable of one service, with its request and reply types.

Both sides use the same object: the service declares a handler for it, the client calls it,
so a request and its reply can never disagree on their types.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Generic, TypeVar

from proto.messages import Empty, Message, ServiceInfo

Req = TypeVar("Req", bound=Message)
Rep = TypeVar("Rep", bound=Message)


@dataclass(frozen=True)
class Procedure(Generic[Req, Rep]):
    """``lt/{site}/@v1/{service}/rpc/{name}``: request ``request_type``, reply ``reply_type``."""

    service: str
    name: str
    request_type: type[Req]
    reply_type: type[Rep]


INFO_PROCEDURE: Final[str] = "info"


def info(service: str) -> Procedure[Empty, ServiceInfo]:
    """Every service answers ``info`` with its identity, procedures and metrics port."""
    return Procedure(service, INFO_PROCEDURE, Empty, ServiceInfo)
