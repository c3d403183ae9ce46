"""What the fuzz tests share: every procedure of the contract, a valid seed payload for each
request type, hypothesis strategies for hostile payloads, and the runtime's decode step.

Procedures are found, not listed: every ``Procedure`` and ``JobProcedure`` constant of every
``proto`` module (``deploy.contract``, as the API docs and access control find them; a job
procedure through its submit query), plus the procedures the runtime
adds to each service (``info``; ``job_status`` and ``job_result`` where there is long work). A
new procedure is fuzzed as soon as it is declared; if its request type has a required field of
a kind the seed builder cannot fill, ``test_every_request_type_has_a_valid_seed`` says so.
"""

from __future__ import annotations

import base64
import json
import math
import types
import typing
from collections.abc import Callable
from typing import Any, Final, Literal, Union

import annotated_types
import msgpack
from hypothesis import strategies as st
from pydantic import BaseModel, PlainValidator
from pydantic.fields import FieldInfo

from deploy.contract import declared_procedures
from proto import codec, keys
from proto.messages import Empty, Message
from proto.procedures import JobProcedure, Procedure, info, job_result, job_status

AnyProcedure = Procedure[Any, Any]
Json = Any


def all_procedures() -> list[AnyProcedure]:
    """Every procedure a service or the site answers, one per key, sorted by key: what
    ``deploy.contract`` finds in ``proto/`` (a job through its submit query), plus what the
    runtime adds to every service (``info``) and to each with long work (``job_status``,
    ``job_result``)."""
    found: dict[tuple[str, str], AnyProcedure] = {}
    job_services: set[str] = set()
    for declared in declared_procedures():
        value = declared.procedure
        if isinstance(value, JobProcedure):
            found[(value.service, value.name)] = value.submit
            job_services.add(value.service)
        else:
            found[(value.service, value.name)] = value
    for service in {service for service, _ in found} - {keys.SITE_SERVICE}:
        found[(service, "info")] = info(service)
    for service in job_services:
        found[(service, "job_status")] = job_status(service)
        found[(service, "job_result")] = job_result(service)
    return [found[k] for k in sorted(found)]


def procedure_id(procedure: AnyProcedure) -> str:
    return f"{procedure.service}.{procedure.name}"


# -- the runtime's decode step ---------------------------------------------------------------


def decode_like_runtime(payload: bytes, procedure: AnyProcedure, encoding: str | None) -> Message:
    """Decode a query's payload exactly as ``ServiceRuntime._answer`` does before the handler:
    the wire format from the query's encoding, an empty payload standing for ``Empty()``."""
    fmt = codec.wire_format(encoding)
    if not payload and procedure.request_type is Empty:
        payload = codec.encode(Empty())
    request: Message = codec.decode(payload, procedure.request_type, fmt)
    return request


# -- valid seeds -----------------------------------------------------------------------------

ARRAY_SEED: Final[dict[str, Json]] = {"dtype": "int64", "shape": [1, 3], "data": bytes(24)}
"""A valid wire array: one int64 cell (0, 0, 0)."""

SEED_OVERRIDES: Final[dict[str, dict[str, Json]]] = {
    # Request types whose model validator wants one of several optional fields.
    "VoxeliseRequest": {"structure": "simple-bench"},
    "StructureInput": {"blocks": [{"block_id": "b0", "cells": ARRAY_SEED}]},
}
"""Fields the seed builder cannot guess, by model name (merged over its guess)."""


def _is_array(annotation: object) -> bool:
    return typing.get_origin(annotation) is typing.Annotated and any(
        isinstance(meta, PlainValidator) for meta in typing.get_args(annotation)[1:]
    )


def _number(metadata: list[Any], kind: type[int] | type[float]) -> int | float:
    """A number inside the field's bounds: 1 unless a bound forbids it (the seed test says
    when a combination of bounds defeats this)."""
    value = 1.0
    for meta in metadata:
        if isinstance(meta, annotated_types.Gt) and not value > typing.cast(float, meta.gt):
            value = float(typing.cast(float, meta.gt)) + 1.0
        if isinstance(meta, annotated_types.Ge) and not value >= typing.cast(float, meta.ge):
            value = float(typing.cast(float, meta.ge))
        if isinstance(meta, annotated_types.Lt) and not value < typing.cast(float, meta.lt):
            value = float(typing.cast(float, meta.lt)) - 1.0
        if isinstance(meta, annotated_types.Le) and not value <= typing.cast(float, meta.le):
            value = float(typing.cast(float, meta.le))
    return kind(value)


def seed_value(annotation: object, metadata: list[Any] | None = None) -> Json:
    """A plausible wire value for one annotation (python values; bytes stay bytes)."""
    metadata = metadata or []
    if _is_array(annotation) or any(isinstance(m, PlainValidator) for m in metadata):
        return dict(ARRAY_SEED)
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        extra = [m for a in args[1:] for m in (a.metadata if isinstance(a, FieldInfo) else [a])]
        return seed_value(args[0], [*metadata, *extra])
    if origin is Literal:
        return args[0]
    if origin in (Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        return seed_value(options[0], metadata)
    if origin is tuple:
        return [seed_value(a) for a in args if a is not Ellipsis]
    if origin in (list, set, frozenset):
        length = max(
            [m.min_length for m in metadata if isinstance(m, annotated_types.MinLen)] + [0]
        )
        return [seed_value(args[0]) for _ in range(length)]
    if origin is dict:
        return {}
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return seed_dict(annotation)
    if annotation is bool:
        return False
    if annotation is int:
        return _number(metadata, int)
    if annotation is float:
        return _number(metadata, float)
    if annotation is str:
        return "a"
    if annotation is bytes:
        return b"\x00"
    raise TypeError(f"no seed for {annotation!r}")


def seed_dict(model: type[BaseModel]) -> dict[str, Json]:
    """Every required field of ``model`` filled, then the model's overrides merged in."""
    out: dict[str, Json] = {}
    for name, field in model.model_fields.items():
        if field.is_required():
            out[name] = seed_value(field.annotation, list(field.metadata))
    out.update(SEED_OVERRIDES.get(model.__name__, {}))
    return out


def to_json_data(value: Json) -> Json:
    """A seed as JSON data: bytes as URL-safe base64, as pydantic reads them."""
    if isinstance(value, bytes):
        return base64.urlsafe_b64encode(value).decode()
    if isinstance(value, dict):
        return {k: to_json_data(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_json_data(v) for v in value]
    return value


def encode_value(value: Json, fmt: codec.WireFormat) -> bytes:
    """Wire bytes of a python value, in either format (NaN and inf allowed in JSON)."""
    if fmt == codec.JSON:
        return json.dumps(to_json_data(value)).encode()
    packed: bytes = msgpack.packb(value, use_bin_type=True)
    return packed


# -- strategies ------------------------------------------------------------------------------

HUGE_INTS: Final[tuple[int, ...]] = (-(2**63), -1, 2**31, 2**32, 2**63 - 1, 2**64 - 1)

scalars: Final = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    st.sampled_from(HUGE_INTS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, -0.0]),
    st.text(max_size=20),
    st.binary(max_size=40),
)

msgpack_values: Final = st.recursive(
    scalars,
    lambda children: st.one_of(
        st.lists(children, max_size=5),
        st.dictionaries(st.text(max_size=10), children, max_size=5),
    ),
    max_leaves=20,
)
"""Anything msgpack can carry (string keys: the codec refuses others at unpack)."""

hostile_arrays: Final = st.fixed_dictionaries(
    {
        "dtype": st.one_of(
            st.sampled_from(["int64", "float64", "bool", "object", "<U8", "complex128", "V8"]),
            msgpack_values,
        ),
        "shape": st.one_of(
            st.lists(st.sampled_from([0, 1, 3, -1, 2**20, 2**31, 2**32, 2**62]), max_size=4),
            msgpack_values,
        ),
        "data": st.one_of(st.binary(max_size=64), st.text(max_size=20), msgpack_values),
    }
)
"""Wire arrays with hostile dtypes, shapes (negative, overflowing, huge) and data."""

replacement_values: Final = st.one_of(msgpack_values, hostile_arrays)


def _paths(value: Json, prefix: tuple[str | int, ...] = ()) -> list[tuple[str | int, ...]]:
    """Every location inside a nested value, the root included."""
    out: list[tuple[str | int, ...]] = [prefix]
    if isinstance(value, dict):
        for k, v in value.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out += _paths(v, (*prefix, i))
    return out


def _replace(value: Json, path: tuple[str | int, ...], new: Callable[[Json], Json]) -> Json:
    if not path:
        return new(value)
    head, rest = path[0], path[1:]
    if isinstance(value, dict):
        return {k: (_replace(v, rest, new) if k == head else v) for k, v in value.items()}
    return [(_replace(v, rest, new) if i == head else v) for i, v in enumerate(value)]


_DELETE: Final = object()


def _drop_deleted(value: Json) -> Json:
    if isinstance(value, dict):
        return {k: _drop_deleted(v) for k, v in value.items() if v is not _DELETE}
    if isinstance(value, list):
        return [_drop_deleted(v) for v in value if v is not _DELETE]
    return value


def _message_types(root: type[Message] = Message) -> list[type[Message]]:
    out: list[type[Message]] = []
    for sub in root.__subclasses__():
        out += [sub, *_message_types(sub)]
    return out


FIELD_NAMES: Final[tuple[str, ...]] = tuple(
    sorted({name for model in _message_types() for name in model.model_fields})
)
"""Every field name of every message: an "extra" field is often a real optional one, so that
optional fields (absent from the seeds) get hostile values too."""


Mutation = Literal["replace", "delete", "extra", "schema_version", "nan", "negative", "huge_list"]


@st.composite
def mutated(draw: st.DrawFn, seed: dict[str, Json]) -> Json:
    """The seed with one location changed: a wrong type, a missing field, an extra or an
    optional field with any value, a wrong schema version, NaN or inf, a negative or
    overflowing number, or a very long list."""
    kind: Mutation = draw(
        st.sampled_from(
            ["replace", "delete", "extra", "schema_version", "nan", "negative", "huge_list"]
        )
    )
    if kind == "schema_version":
        version = draw(st.one_of(st.integers(-5, 5), st.sampled_from(HUGE_INTS), msgpack_values))
        return {**seed, "schema_version": version}
    path = draw(st.sampled_from(_paths(seed)))
    if kind == "replace":
        new = draw(replacement_values)
        return _replace(seed, path, lambda _old: new)
    if kind == "delete":
        return _drop_deleted(_replace(seed, path, lambda _old: _DELETE)) if path else {}
    if kind == "extra":
        name = draw(st.one_of(st.text(min_size=1, max_size=12), st.sampled_from(FIELD_NAMES)))
        extra = draw(msgpack_values)
        return _replace(
            seed, path, lambda old: {**old, name: extra} if isinstance(old, dict) else old
        )
    if kind == "nan":
        special = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        return _replace(seed, path, lambda _old: special)
    if kind == "negative":
        number = draw(st.sampled_from(HUGE_INTS + (-1.0, -1e308)))
        return _replace(seed, path, lambda _old: number)
    length = draw(st.sampled_from([1_000, 20_000]))
    item = draw(scalars)
    return _replace(seed, path, lambda _old: [item] * length)


def bit_flipped(data: bytes, positions: list[int]) -> bytes:
    """``data`` with the bits at ``positions`` (modulo its length in bits) inverted."""
    out = bytearray(data)
    for p in positions:
        bit = p % (8 * len(out))
        out[bit // 8] ^= 1 << (bit % 8)
    return bytes(out)
