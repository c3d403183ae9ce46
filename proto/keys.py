"""Key expressions (ARCHITECTURE.md, Keys): every key string is built here and nowhere else.

    lt/{site}/@v1/{service}/rpc/{procedure}      queryables (request -> reply)
    lt/{site}/@v1/{service}/evt/{topic...}       publications
    lt/{site}/@v1/@alive/{service}/{instance}    liveliness tokens
    lt/{site}/@v1/jobs/{job_id}/{progress|result} long work

``@v1`` and ``@alive`` are verbatim chunks: ``lt/site/**`` does not match them, so discovery
and protocol majors stay apart from ordinary traffic and must be named explicitly.
"""

from __future__ import annotations

import re
from typing import Final, Literal

ROOT: Final[str] = "lt"
API_VERSION: Final[str] = "@v1"
ALIVE: Final[str] = "@alive"

SERVICES: Final[tuple[str, ...]] = (
    "voxeliser",
    "stability",
    "planner",
    "evolver",
    "twin",
    "fleet",
    "bridge",
)
"""Every pipeline service of ARCHITECTURE.md, in pipeline order."""

SITE_SERVICE: Final[str] = "site"
"""The launcher's own queryables (status, down) live under this service name."""

_CHUNK_RE: Final = re.compile(r"^[A-Za-z0-9_.\-]+$")


class KeyExprError(ValueError):
    """A key chunk that is empty or holds a character Zenoh reserves."""


def chunk(value: str, what: str = "key chunk") -> str:
    """Check one key chunk: non-empty, only letters, digits, ``_``, ``.``, ``-``."""
    if not _CHUNK_RE.match(value):
        raise KeyExprError(f"{what} {value!r} must be non-empty letters, digits, '_', '.' or '-'")
    return value


def _base(site: str) -> str:
    return f"{ROOT}/{chunk(site, 'site')}/{API_VERSION}"


def rpc(site: str, service: str, procedure: str) -> str:
    """The queryable key of one procedure."""
    return f"{_base(site)}/{chunk(service, 'service')}/rpc/{chunk(procedure, 'procedure')}"


def rpc_all(site: str, service: str) -> str:
    """Every procedure of one service."""
    return f"{_base(site)}/{chunk(service, 'service')}/rpc/*"


def evt(site: str, service: str, *topic: str) -> str:
    """A publication key: ``evt`` followed by one or more topic chunks."""
    if not topic:
        raise KeyExprError("an event key needs at least one topic chunk")
    tail = "/".join(chunk(t, "topic") for t in topic)
    return f"{_base(site)}/{chunk(service, 'service')}/evt/{tail}"


def evt_any(site: str, service: str, *topic: str) -> str:
    """Every publication under ``evt/{topic...}``, one chunk deeper (e.g. every robot)."""
    return f"{evt(site, service, *topic)}/*"


def alive(site: str, service: str, instance: str) -> str:
    """The liveliness token of one service instance."""
    return f"{_base(site)}/{ALIVE}/{chunk(service, 'service')}/{chunk(instance, 'instance')}"


def alive_all(site: str) -> str:
    """Every liveliness token of a site."""
    return f"{_base(site)}/{ALIVE}/**"


def alive_service(site: str, service: str) -> str:
    """Every instance's token of one service."""
    return f"{_base(site)}/{ALIVE}/{chunk(service, 'service')}/*"


def parse_alive(key: str) -> tuple[str, str, str]:
    """(site, service, instance) of a liveliness key; raises KeyExprError on any other key."""
    parts = key.split("/")
    if len(parts) != 6 or parts[0] != ROOT or parts[2] != API_VERSION or parts[3] != ALIVE:
        raise KeyExprError(f"{key!r} is not a liveliness key")
    return parts[1], parts[4], parts[5]


def job(site: str, job_id: str, kind: Literal["progress", "result"]) -> str:
    """The key on which a job publishes its progress, or stores its result."""
    return f"{_base(site)}/jobs/{chunk(job_id, 'job id')}/{kind}"


def job_results(site: str, service: str) -> str:
    """The result key of every job of one service: ``$*`` matches within the job id chunk
    (job ids are ``{service}-{hash}``), so one queryable answers for all of them."""
    return f"{_base(site)}/jobs/{chunk(service, 'service')}-$*/result"


def parse_job(key: str) -> tuple[str, str, str]:
    """(site, job_id, kind) of a concrete job key; raises KeyExprError on any other key,
    wildcards included."""
    parts = key.split("/")
    if len(parts) != 6 or parts[0] != ROOT or parts[2] != API_VERSION or parts[3] != "jobs":
        raise KeyExprError(f"{key!r} is not a job key")
    if parts[5] not in ("progress", "result"):
        raise KeyExprError(f"{key!r} is not a job key")
    return chunk(parts[1], "site"), chunk(parts[4], "job id"), parts[5]
