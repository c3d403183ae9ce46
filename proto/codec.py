"""The wire codec: msgpack by default, JSON when asked, pydantic models on both ends.

``encode`` and ``decode`` are the only functions that touch msgpack or JSON. Decoding never
raises anything but ``DecodeError``, which carries the structured ``ErrorReply`` to send back.
"""

from __future__ import annotations

import json
from typing import Final, Literal, TypeVar

import msgpack
from pydantic import ValidationError

from proto.errors import DecodeError
from proto.messages import ErrorReply, Message

WireFormat = Literal["application/msgpack", "application/json"]
MSGPACK: Final[WireFormat] = "application/msgpack"
JSON: Final[WireFormat] = "application/json"

M = TypeVar("M", bound=Message)


def wire_format(encoding: str | None) -> WireFormat:
    """The wire format an encoding string names: JSON for ``application/json...``, else msgpack."""
    if encoding is not None and encoding.split(";", 1)[0].strip() == JSON:
        return JSON
    return MSGPACK


def encode(message: Message, fmt: WireFormat = MSGPACK) -> bytes:
    """Serialise a message; arrays become (dtype, shape, bytes), bytes stay raw in msgpack."""
    if fmt == JSON:
        return message.model_dump_json().encode()
    packed: bytes = msgpack.packb(message.model_dump(mode="python"), use_bin_type=True)
    return packed


def _field_of(exc: ValidationError) -> str | None:
    errors = exc.errors()
    if not errors:
        return None
    loc = errors[0].get("loc", ())
    return ".".join(str(p) for p in loc) or None


def decode(data: bytes, model: type[M], fmt: WireFormat = MSGPACK) -> M:
    """Parse and validate a payload as ``model``; any failure raises DecodeError."""
    if not data:
        raise DecodeError(ErrorReply(code="bad_request", message="empty payload"))
    try:
        if fmt == JSON:
            return model.model_validate_json(data)
        raw = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except ValidationError as exc:
        raise DecodeError(_validation_error(exc, model)) from exc
    except (ValueError, msgpack.exceptions.ExtraData, TypeError) as exc:
        what = "JSON" if fmt == JSON else "msgpack"
        raise DecodeError(
            ErrorReply(code="bad_request", message=f"payload is not valid {what}: {exc}")
        ) from exc
    if not isinstance(raw, dict):
        raise DecodeError(
            ErrorReply(
                code="bad_request", message=f"payload must be a map, got {type(raw).__name__}"
            )
        )
    try:
        return model.model_validate(raw)
    except ValidationError as exc:
        raise DecodeError(_validation_error(exc, model)) from exc


def _validation_error(exc: ValidationError, model: type[Message]) -> ErrorReply:
    field = _field_of(exc)
    first = exc.errors()[0] if exc.errors() else {"msg": str(exc)}
    code = "schema_version" if field == "schema_version" else "bad_request"
    return ErrorReply(
        code=code,
        message=f"invalid {model.__name__}: {first.get('msg', 'invalid')}",
        field=field,
    )


def to_jsonable(message: Message) -> object:
    """A message as plain JSON data (for ``--json`` output and reports)."""
    return json.loads(message.model_dump_json())
