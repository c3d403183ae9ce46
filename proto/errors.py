"""Exceptions of the contract and the client.

LatticeTwinError        base of everything the client raises
├── DecodeError         a payload that does not parse or validate (carries the ErrorReply)
├── ServiceUnavailable  no queryable answered: the service is not on the bus
├── CallTimeout         the service was there but did not answer in time
├── RemoteError         the service answered with a structured ErrorReply
└── ServiceError        base of each service's own hierarchy: broken input it was given
    │                   (code, message, field become the ErrorReply it answers with)
    └── BadTargetError  a target grid no service can take (``target_cells``)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from proto.messages import ErrorReply


class LatticeTwinError(Exception):
    """Base of the contract's and the client's exceptions."""


class DecodeError(LatticeTwinError):
    def __init__(self, error: ErrorReply) -> None:
        super().__init__(error.message)
        self.error = error


class ServiceUnavailable(LatticeTwinError):
    def __init__(self, service: str, key: str) -> None:
        super().__init__(
            f"no {service} service answered on {key}; is the site up (latticetwin up)?"
        )
        self.service = service
        self.key = key


class CallTimeout(LatticeTwinError):
    def __init__(self, service: str, key: str, timeout_s: float) -> None:
        super().__init__(f"{service} did not answer {key} within {timeout_s:g} s")
        self.service = service
        self.key = key
        self.timeout_s = timeout_s


class RemoteError(LatticeTwinError):
    def __init__(self, error: ErrorReply) -> None:
        where = f" ({error.field})" if error.field else ""
        super().__init__(f"{error.code}{where}: {error.message}")
        self.error = error


class ServiceError(LatticeTwinError):
    """Raised inside a service for input it cannot take; answered as a structured error."""

    code: str = "bad_request"

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field


class BadTargetError(ServiceError):
    """A target grid with no cells, negative indices, or more cells than the procedure takes."""

    code = "bad_target"


def target_cells(cells: object, max_voxels: int, procedure: str) -> NDArray[np.int64]:
    """A request's target cells as (n, 3) int64, checked: non-empty, non-negative, at most
    ``max_voxels``; raises BadTargetError (field ``target.cells``) naming ``procedure``."""
    out: NDArray[np.int64] = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
    if not len(out):
        raise BadTargetError("the target has no cells", "target.cells")
    if out.min() < 0:
        raise BadTargetError("target cells must be non-negative grid indices", "target.cells")
    if len(out) > max_voxels:
        raise BadTargetError(
            f"the target has {len(out)} voxels; {procedure} takes at most {max_voxels}",
            "target.cells",
        )
    return out
