"""Garbage straight onto the keys of real services (issue 12, part 1).

A site on loopback with the voxeliser, the stability service and the planner; every procedure
of each gets a few dozen hostile payloads through a raw ``session.get``, in msgpack and JSON
(garbage the decoder happens to take is not sent). Each answer
must be the structured error the contract's decoder gives for that payload (same code,
message and field, naming the service), and afterwards each service must still be the same
process, answer ``info`` and serve a valid request.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any, Final

import msgpack
import numpy as np
import pytest
import zenoh

from deploy.site import Site
from proto import codec, keys
from proto.bus import BusConfig, session_scope
from proto.client import Client
from proto.errors import DecodeError
from proto.messages import Empty, ErrorReply, VoxelGrid
from proto.planner import PATTERN, PatternRequest
from proto.procedures import info
from proto.stability import ANALYSE, AnalyseRequest, BlockCells, StructureInput
from proto.voxeliser import VOXELISE, VoxeliseRequest
from tests.fuzz.payloads import (
    AnyProcedure,
    all_procedures,
    bit_flipped,
    decode_like_runtime,
    encode_value,
    procedure_id,
    seed_dict,
)
from tests.support import free_port

pytestmark = pytest.mark.integration

SITE: Final = "fuzz"
SERVICES: Final[tuple[str, ...]] = ("voxeliser", "stability", "planner")
LIVE: Final = [p for p in all_procedures() if p.service in SERVICES]
QUERY_TIMEOUT_S: Final[float] = 10.0


def garbage(procedure: AnyProcedure) -> list[tuple[bytes, codec.WireFormat]]:
    """A few dozen hostile payloads for one procedure, deterministic."""
    rng = np.random.default_rng(12)
    seed = seed_dict(procedure.request_type)
    valid = encode_value(seed, codec.MSGPACK)
    valid_json = encode_value(seed, codec.JSON)
    first = next(iter(seed), None)
    out: list[tuple[bytes, codec.WireFormat]] = [
        (valid_json, codec.MSGPACK),  # JSON where msgpack is expected
        (valid, codec.JSON),  # msgpack where JSON is expected
        (b"\xc1", codec.MSGPACK),  # the one byte msgpack never uses
        (b"\xdd\xff\xff\xff\xff", codec.MSGPACK),  # an array header claiming 4 G items
        (b"\x91" * 10_000, codec.MSGPACK),  # nesting past the stack
        (msgpack.packb([1, 2, 3]), codec.MSGPACK),
        (b"[1, 2, 3]", codec.JSON),
        (b"{", codec.JSON),
        (encode_value({**seed, "schema_version": 2}, codec.MSGPACK), codec.MSGPACK),
        (encode_value({**seed, "schema_version": "1"}, codec.JSON), codec.JSON),
        (encode_value({**seed, "surprise": True}, codec.MSGPACK), codec.MSGPACK),
        (encode_value({**seed, "surprise": math.nan}, codec.JSON), codec.JSON),
    ]
    if first is not None:
        missing = {k: v for k, v in seed.items() if k != first}
        out += [
            (encode_value(missing, codec.MSGPACK), codec.MSGPACK),
            (encode_value({**seed, first: [math.inf] * 5000}, codec.MSGPACK), codec.MSGPACK),
            (encode_value({**seed, first: -(2**63)}, codec.JSON), codec.JSON),
            (
                encode_value(
                    {**seed, first: {"dtype": "int64", "shape": [2**20, 2**20], "data": b""}},
                    codec.MSGPACK,
                ),
                codec.MSGPACK,
            ),
        ]
    for k in range(8):
        out.append((rng.bytes(int(rng.integers(1, 200))), codec.MSGPACK if k % 2 else codec.JSON))
    for _ in range(6):
        flips = [int(p) for p in rng.integers(0, 8 * len(valid), 3)]
        out.append((bit_flipped(valid, flips), codec.MSGPACK))
        out.append(
            (
                valid[: int(rng.integers(1, len(valid)))] if len(valid) > 1 else b"\xc1",
                codec.MSGPACK,
            )
        )
    return out


def expected_error(
    payload: bytes, procedure: AnyProcedure, fmt: codec.WireFormat
) -> ErrorReply | None:
    """The structured error the decoder gives here, or None for a payload it takes."""
    try:
        decode_like_runtime(payload, procedure, fmt)
    except DecodeError as exc:
        return exc.error
    return None


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Site]:
    with Site(
        name=SITE,
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        services=list(SERVICES),
        log_dir=tmp_path_factory.mktemp("logs"),
        data_dir=tmp_path_factory.mktemp("data"),
    ) as running:
        yield running


@pytest.fixture(scope="module")
def session(site: Site) -> Iterator[zenoh.Session]:
    with session_scope(BusConfig(mode="client", connect=(site.endpoint,))) as s:
        yield s


def raw_query(
    session: zenoh.Session, procedure: AnyProcedure, payload: bytes, fmt: codec.WireFormat
) -> tuple[bytes | None, ErrorReply | None]:
    """One ``get`` on the procedure's key: the ok body, or the decoded error reply."""
    key = keys.rpc(SITE, procedure.service, procedure.name)
    replies = list(
        session.get(key, payload=payload, encoding=zenoh.Encoding(fmt), timeout=QUERY_TIMEOUT_S)
    )
    assert len(replies) == 1, f"{key}: {len(replies)} replies"
    reply = replies[0]
    if reply.ok is not None:
        return reply.ok.payload.to_bytes(), None
    assert reply.err is not None
    body = reply.err.payload.to_bytes()
    return None, codec.decode(body, ErrorReply, codec.wire_format(str(reply.err.encoding)))


def _pids(session: zenoh.Session) -> dict[str, int]:
    client = Client(session, SITE, timeout_s=QUERY_TIMEOUT_S)
    return {s: client.call(info(s), Empty()).pid for s in SERVICES}


@pytest.fixture(scope="module")
def pids_before(session: zenoh.Session) -> dict[str, int]:
    return _pids(session)


@pytest.mark.parametrize("procedure", LIVE, ids=procedure_id)
def test_garbage_gets_the_decoders_structured_error(
    session: zenoh.Session, pids_before: dict[str, int], procedure: AnyProcedure
) -> None:
    sent = 0
    for payload, fmt in garbage(procedure):
        expected = expected_error(payload, procedure, fmt)
        if expected is None:
            continue  # a mutation that happens to be valid: not garbage
        body, error = raw_query(session, procedure, payload, fmt)
        assert body is None, f"{procedure_id(procedure)} took {payload[:40]!r}"
        assert error == expected.model_copy(update={"service": procedure.service})
        sent += 1
    assert sent >= 20


HOSTILE_MESHES: Final[list[tuple[dict[str, Any], str, str]]] = [
    ({"mesh": b"", "file_type": "stl"}, "bad_mesh", "mesh"),
    (
        {"mesh": b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0", "file_type": "stl"},
        "bad_mesh",
        "mesh",
    ),
    ({"mesh": bytes(84) + b"\x00" * 49, "file_type": "stl"}, "bad_mesh", "mesh"),
    ({"mesh": b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "file_type": "obj"}, "bad_mesh", "mesh"),
    (
        {"mesh": b"v 1e308 0 0\nv -1e308 0 0\nv 0 1 0\nf 1 2 3\n", "file_type": "obj"},
        "bad_mesh",
        "mesh",
    ),
    ({"mesh": b"v 0 0 0\nv 1 1 1\nv 2 2 2\nf 1 2 3\n", "file_type": "obj"}, "bad_mesh", "mesh"),
    ({"mesh": b"glTF\x02\x00\x00\x00" + b"\xff" * 40, "file_type": "glb"}, "bad_mesh", "mesh"),
    (
        {
            "mesh": b"v 0 0 0\nv 75 0 0\nv 0 75 0\nv 0 0 75\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n",
            "file_type": "obj",
        },
        "grid_too_large",
        "scale",
    ),
    ({"structure": "simple-bench", "max_cells": 10**12}, "grid_too_large", "max_cells"),
    ({"structure": "no-such-structure"}, "unknown_structure", "structure"),
]


@pytest.mark.parametrize(("request_data", "code", "field"), HOSTILE_MESHES)
def test_hostile_meshes_get_the_voxelisers_error(
    session: zenoh.Session,
    pids_before: dict[str, int],
    request_data: dict[str, Any],
    code: str,
    field: str,
) -> None:
    request = VoxeliseRequest.model_validate(request_data)
    for fmt in (codec.MSGPACK, codec.JSON):
        body, error = raw_query(session, VOXELISE, codec.encode(request, fmt), fmt)
        assert body is None and error is not None
        assert (error.code, error.field, error.service) == (code, field, "voxeliser"), error


def test_an_unhashable_dtype_is_answered_as_a_bad_request(
    session: zenoh.Session, pids_before: dict[str, int]
) -> None:
    """A TypeError once escaped the array decoder and was answered as ``internal``."""
    seed = seed_dict(ANALYSE.request_type)
    seed["structure"]["blocks"][0]["cells"]["dtype"] = []
    body, error = raw_query(session, ANALYSE, encode_value(seed, codec.MSGPACK), codec.MSGPACK)
    assert body is None and error is not None
    assert error.code == "bad_request", error


FLAT_CELLS: Final = {"dtype": "int32", "shape": [2], "data": bytes(8)}
"""Cells that are a valid array but not (n, 3): the contract's Cells type refuses them."""


@pytest.mark.parametrize(
    ("procedure", "request_data"),
    [
        (ANALYSE, {"structure": {"blocks": [{"block_id": "b0", "cells": FLAT_CELLS}]}}),
        (
            PATTERN,
            {
                "target": {"origin_m": [0, 0, 0], "pitch_m": 0.075, "shape": [1, 1, 1]}
                | {"cells": FLAT_CELLS},
                "strategy": "greedy",
            },
        ),
    ],
    ids=["stability.analyse", "planner.pattern"],
)
def test_cells_not_n_by_3_are_answered_as_a_bad_request(
    session: zenoh.Session,
    pids_before: dict[str, int],
    procedure: AnyProcedure,
    request_data: dict[str, Any],
) -> None:
    """The handlers once reshaped such cells to (-1, 3) and answered ``internal``."""
    payload = encode_value(request_data, codec.MSGPACK)
    assert expected_error(payload, procedure, codec.MSGPACK) is not None  # decode refuses it
    body, error = raw_query(session, procedure, payload, codec.MSGPACK)
    assert body is None and error is not None
    assert error.code == "bad_request", error
    assert error.field is not None and "cells" in error.field, error


def test_services_survive_and_still_serve(
    session: zenoh.Session, pids_before: dict[str, int]
) -> None:
    """Runs last in this module: same processes, info answers, a valid request works."""
    assert _pids(session) == pids_before
    client = Client(session, SITE, timeout_s=60.0)
    voxels = client.call(VOXELISE, VoxeliseRequest(structure="simple-bench"))
    assert voxels.n_cells > 0
    base = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    blocks = [BlockCells(block_id=f"c{k}", cells=base + [0, 0, k]) for k in range(2)]
    verdict = client.call(ANALYSE, AnalyseRequest(structure=StructureInput(blocks=blocks)))
    assert verdict.stable
    slab = np.array([[i, j, 0] for i in range(2) for j in range(4)], dtype=np.int32)
    target = VoxelGrid(origin_m=(0.0, 0.0, 0.0), pitch_m=0.075, shape=(2, 4, 1), cells=slab)
    pattern = client.call(PATTERN, PatternRequest(target=target, strategy="greedy"))
    assert pattern.structure.blocks and len(pattern.untileable) == 0
