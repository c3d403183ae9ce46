"""Exceptions of the contract and the client.

LatticeTwinError        base of everything the client raises
├── DecodeError         a payload that does not parse or validate (carries the ErrorReply)
├── ServiceUnavailable  no queryable answered: the service is not on the bus
├── CallTimeout         the service was there but did not answer in time
├── RemoteError         the service answered with a structured ErrorReply
└── ServiceError        base of each service's own hierarchy: broken input it was given
                        (code, message, field become the ErrorReply it answers with)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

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
