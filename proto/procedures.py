"""A procedure: one queryable of one service, with its request and reply types.

Both sides use the same object: the service declares a handler for it, the client calls it,
so a request and its reply can never disagree on their types.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Generic, TypeVar

from proto.messages import Empty, JobQuery, JobResult, JobStatus, JobSubmitted, Message, ServiceInfo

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


@dataclass(frozen=True)
class JobProcedure(Generic[Req, Rep]):
    """Long work (ARCHITECTURE.md, Long work): a submit query that answers ``JobSubmitted`` at
    once, and a result of ``result_type`` that is stored and fetched by job id.

    The submit query lives where a procedure would, ``lt/{site}/@v1/{service}/rpc/{name}``;
    progress and result live under ``lt/{site}/@v1/jobs/{job_id}/...``.
    """

    service: str
    name: str
    request_type: type[Req]
    result_type: type[Rep]

    @property
    def submit(self) -> Procedure[Req, JobSubmitted]:
        """The submit query: the request in, the job's id and state out."""
        return Procedure(self.service, self.name, self.request_type, JobSubmitted)


JOB_STATUS_PROCEDURE: Final[str] = "job_status"
JOB_RESULT_PROCEDURE: Final[str] = "job_result"


def job_status(service: str) -> Procedure[JobQuery, JobStatus]:
    """Every service with long work answers ``job_status`` for its jobs."""
    return Procedure(service, JOB_STATUS_PROCEDURE, JobQuery, JobStatus)


def job_result(service: str) -> Procedure[JobQuery, JobResult]:
    """The stored result (or error) of a finished job; ``job_not_done`` before that."""
    return Procedure(service, JOB_RESULT_PROCEDURE, JobQuery, JobResult)
