"""Every procedure's request decoder on hostile payloads (issue 12, part 1).

Whatever arrives on a procedure's key, the runtime's decode step either yields a valid request
or raises ``DecodeError`` carrying a structured ``ErrorReply`` (code ``bad_request`` or
``schema_version``), within a per-example deadline: random bytes, random msgpack values,
mutated valid payloads, bit flips, truncations, JSON where msgpack is expected, and arrays with
hostile dtypes and shapes. The regressions it found (a TypeError out of the array decoder, a
declared size that wrapped past 2**64, cells that are not (n, 3)) are pinned below.
"""

from __future__ import annotations

import tracemalloc
import warnings
from datetime import timedelta
from typing import Any, Final

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import proto.voxeliser
from proto import codec
from proto.errors import DecodeError
from proto.messages import Empty, ErrorReply, Message, VoxelGrid
from proto.procedures import Procedure
from proto.stability import ANALYSE
from proto.voxeliser import VOXELISE
from tests.fuzz.payloads import (
    AnyProcedure,
    all_procedures,
    bit_flipped,
    decode_like_runtime,
    encode_value,
    msgpack_values,
    mutated,
    procedure_id,
    seed_dict,
)

PROCEDURES: Final = all_procedures()
ENCODINGS: Final[tuple[str | None, ...]] = (None, "application/msgpack", "application/json")

DEADLINE: Final = timedelta(seconds=2)
"""Per-example bound. A decode takes well under a millisecond; the slowest case, a 20,000-item
list with an error in every item, takes pydantic ~0.1-0.7 s on a loaded 2-core machine."""

FUZZ: Final = settings(
    max_examples=300,
    deadline=DEADLINE,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

STRUCTURED_CODES: Final[frozenset[str]] = frozenset({"bad_request", "schema_version"})


def _check_warnings(caught: list[warnings.WarningMessage]) -> None:
    for w in caught:
        raise AssertionError(f"decode warned {w.category.__name__}: {w.message}")


def check_decode(payload: bytes, procedure: AnyProcedure, encoding: str | None) -> None:
    """Decode as the runtime does: a valid request, or DecodeError with a structured reply."""
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            request = decode_like_runtime(payload, procedure, encoding)
        _check_warnings(caught)
    except DecodeError as exc:
        assert isinstance(exc.error, ErrorReply)
        assert exc.error.code in STRUCTURED_CODES, exc.error
        assert exc.error.message
        # The reply must itself cross the wire in the query's format.
        fmt = codec.wire_format(encoding)
        assert codec.decode(codec.encode(exc.error, fmt), ErrorReply, fmt) == exc.error
        return
    except Exception as exc:
        raise AssertionError(
            f"{procedure_id(procedure)} decode raised {type(exc).__name__}: {exc}"
        ) from exc
    assert isinstance(request, procedure.request_type)
    # A decoded request is valid: it survives its own round trip (compared as bytes, so that
    # a NaN the contract lets through compares equal to itself).
    again = codec.encode(request)
    assert codec.encode(codec.decode(again, procedure.request_type)) == again


by_procedure = pytest.mark.parametrize("procedure", PROCEDURES, ids=procedure_id)


def test_procedures_are_found_in_every_proto_module() -> None:
    names = {procedure_id(p) for p in PROCEDURES}
    assert {"voxeliser.voxelise", "stability.analyse", "planner.plan", "twin.build"} <= names
    assert {"fleet.build", "bridge.send", "evolver.evolve", "site.status"} <= names
    assert {f"{s}.info" for s in ("voxeliser", "stability", "planner", "twin", "bridge")} <= names
    assert {"planner.job_status", "planner.job_result"} <= names
    assert len(names) == len(PROCEDURES)


def test_a_new_procedure_is_picked_up(monkeypatch: pytest.MonkeyPatch) -> None:
    class PingRequest(Message):
        count: int

    ping = Procedure("voxeliser", "ping", PingRequest, Empty)
    monkeypatch.setattr(proto.voxeliser, "PING", ping, raising=False)
    assert ping in all_procedures()
    assert seed_dict(PingRequest) == {"count": 1}


@by_procedure
def test_every_request_type_has_a_valid_seed(procedure: AnyProcedure) -> None:
    seed = seed_dict(procedure.request_type)
    for fmt in (codec.MSGPACK, codec.JSON):
        request = codec.decode(encode_value(seed, fmt), procedure.request_type, fmt)
        assert isinstance(request, procedure.request_type)


@by_procedure
@FUZZ
@given(payload=st.binary(max_size=256), encoding=st.sampled_from(ENCODINGS))
def test_random_bytes(procedure: AnyProcedure, payload: bytes, encoding: str | None) -> None:
    check_decode(payload, procedure, encoding)


@by_procedure
@FUZZ
@given(value=msgpack_values, fmt=st.sampled_from([codec.MSGPACK, codec.JSON]))
def test_random_values(procedure: AnyProcedure, value: Any, fmt: codec.WireFormat) -> None:
    check_decode(encode_value(value, fmt), procedure, fmt)


@by_procedure
@FUZZ
@given(data=st.data(), fmt=st.sampled_from([codec.MSGPACK, codec.JSON]))
def test_mutated_valid_payloads(
    procedure: AnyProcedure, data: st.DataObject, fmt: codec.WireFormat
) -> None:
    value = data.draw(mutated(seed_dict(procedure.request_type)))
    check_decode(encode_value(value, fmt), procedure, fmt)


@by_procedure
@FUZZ
@given(
    positions=st.lists(st.integers(min_value=0), min_size=1, max_size=4),
    cut=st.integers(min_value=0),
    fmt=st.sampled_from([codec.MSGPACK, codec.JSON]),
)
def test_bit_flips_and_truncation(
    procedure: AnyProcedure, positions: list[int], cut: int, fmt: codec.WireFormat
) -> None:
    valid = encode_value(seed_dict(procedure.request_type), fmt)
    check_decode(bit_flipped(valid, positions), procedure, fmt)
    check_decode(valid[: cut % len(valid)], procedure, fmt)


@by_procedure
def test_json_where_msgpack_is_expected(procedure: AnyProcedure) -> None:
    text = encode_value(seed_dict(procedure.request_type), codec.JSON)
    with pytest.raises(DecodeError) as caught:
        decode_like_runtime(text, procedure, "application/msgpack")
    assert caught.value.error.code == "bad_request"
    assert "not valid msgpack" in caught.value.error.message


@by_procedure
def test_msgpack_where_json_is_expected(procedure: AnyProcedure) -> None:
    packed = encode_value(seed_dict(procedure.request_type), codec.MSGPACK)
    with pytest.raises(DecodeError) as caught:
        decode_like_runtime(packed, procedure, "application/json")
    assert caught.value.error.code == "bad_request"


@by_procedure
@pytest.mark.parametrize("fmt", [codec.MSGPACK, codec.JSON])
@pytest.mark.parametrize("version", [0, 2, -1, 2**40, "1", None])
def test_wrong_schema_version_is_named(
    procedure: AnyProcedure, fmt: codec.WireFormat, version: object
) -> None:
    payload = encode_value({**seed_dict(procedure.request_type), "schema_version": version}, fmt)
    with pytest.raises(DecodeError) as caught:
        decode_like_runtime(payload, procedure, fmt)
    assert caught.value.error.code == "schema_version"
    assert caught.value.error.field == "schema_version"


@pytest.mark.parametrize(
    "header",
    [
        b"\xdd\xff\xff\xff\xff",  # array32 claiming 2**32 - 1 items
        b"\xdf\xff\xff\xff\xff",  # map32 claiming 2**32 - 1 pairs
        b"\xc6\xff\xff\xff\xff",  # bin32 claiming 4 GiB
        b"\xdb\xff\xff\xff\xff",  # str32 claiming 4 GiB
        b"\x91" * 100_000,  # nesting past any stack
    ],
    ids=["array32", "map32", "bin32", "str32", "deep"],
)
def test_lying_length_headers_allocate_nothing(header: bytes) -> None:
    tracemalloc.start()
    try:
        with pytest.raises(DecodeError) as caught:
            decode_like_runtime(header, VOXELISE, None)
        _, peak_b = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert caught.value.error.code == "bad_request"
    assert peak_b < 32 * 2**20


def test_a_huge_declared_array_is_refused_without_allocating() -> None:
    seed = seed_dict(ANALYSE.request_type)
    blocks = seed["structure"]["blocks"]
    blocks[0]["cells"] = {"dtype": "int64", "shape": [2**20, 2**20, 3], "data": b""}
    tracemalloc.start()
    try:
        with pytest.raises(DecodeError) as caught:
            decode_like_runtime(msgpack.packb(seed), ANALYSE, None)
        _, peak_b = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert caught.value.error.code == "bad_request"
    assert caught.value.error.field is not None and "cells" in caught.value.error.field
    assert peak_b < 32 * 2**20


def _grid_with_cells(cells: dict[str, Any]) -> bytes:
    seed = seed_dict(VOXELISE.reply_type)["grid"]
    return encode_value({**seed, "cells": cells}, codec.MSGPACK)


@pytest.mark.parametrize(
    "cells",
    [
        {"dtype": [], "shape": [1, 3], "data": bytes(24)},
        {"dtype": "int64", "shape": [True, 3], "data": bytes(24)},
    ],
    ids=["unhashable-dtype", "bool-in-shape"],
)
def test_a_hostile_dtype_or_shape_is_a_bad_request(cells: dict[str, Any]) -> None:
    with pytest.raises(DecodeError) as caught:
        codec.decode(_grid_with_cells(cells), VoxelGrid)
    assert caught.value.error.code == "bad_request"
    assert caught.value.error.field is not None and "cells" in caught.value.error.field


def test_a_declared_size_past_two_to_the_64_does_not_wrap() -> None:
    payload = _grid_with_cells({"dtype": "int64", "shape": [2**32, 2**32], "data": b""})
    with pytest.raises(DecodeError) as caught:
        codec.decode(payload, VoxelGrid)
    # 2**64 cells would wrap to 0 bytes in int64 arithmetic and pass the size check.
    assert "over the cap" in caught.value.error.message


@pytest.mark.parametrize(
    "cells",
    [
        {"dtype": "int32", "shape": [2], "data": bytes(8)},
        {"dtype": "int32", "shape": [1, 2], "data": bytes(8)},
        {"dtype": "float64", "shape": [1, 3], "data": bytes(24)},
    ],
    ids=["flat", "n-by-2", "float"],
)
def test_cells_that_are_not_integer_n_by_3_are_refused(cells: dict[str, Any]) -> None:
    with pytest.raises(DecodeError) as caught:
        codec.decode(_grid_with_cells(cells), VoxelGrid)
    assert caught.value.error.code == "bad_request"
    assert "(n, 3)" in caught.value.error.message or "integer" in caught.value.error.message


def test_empty_cells_of_any_shape_decode_as_zero_by_three() -> None:
    grid = codec.decode(_grid_with_cells({"dtype": "int32", "shape": [0], "data": b""}), VoxelGrid)
    assert grid.cells.shape == (0, 3)


def test_check_decode_rejects_a_foreign_exception(monkeypatch: pytest.MonkeyPatch) -> None:
    """The checker itself can fail: a decoder raising anything but DecodeError is caught."""

    def explode(*_args: object) -> Message:
        raise RuntimeError("boom")

    monkeypatch.setattr(codec, "decode", explode)
    with pytest.raises(AssertionError, match="RuntimeError: boom"):
        check_decode(b"\x80", VOXELISE, None)
