"""Shared message types: the base model, arrays on the wire, and the messages every service uses.

Every message is a frozen pydantic model that forbids unknown fields and carries
``schema_version``; a payload of another version is rejected at decode. Numpy arrays cross the
wire as ``{"dtype", "shape", "data"}`` with the raw little-endian bytes (base64 in JSON).
Service-specific calls live beside this module (``proto/voxeliser.py``, ...).
"""

from __future__ import annotations

import base64
import binascii
from typing import Annotated, Any, Final, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, PlainSerializer, PlainValidator

SCHEMA_VERSION: Final = 1
"""Version of every payload's schema; bumped on any incompatible change."""

_ALLOWED_DTYPES: Final[frozenset[str]] = frozenset(
    {"bool", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "float32", "float64"}
)


MAX_ARRAY_BYTES: Final[int] = 256 * 2**20
"""Cap on one array's declared size on the wire; a payload asking for more is refused before
anything is allocated (the transport caps a whole message well below this anyway)."""


def _array_from_wire(value: Any) -> NDArray[Any]:
    if isinstance(value, np.ndarray):
        return value
    if not isinstance(value, dict) or set(value) != {"dtype", "shape", "data"}:
        raise ValueError("an array is an object with exactly the keys dtype, shape and data")
    dtype, shape, data = value["dtype"], value["shape"], value["data"]
    if not isinstance(dtype, str) or dtype not in _ALLOWED_DTYPES:
        raise ValueError(f"array dtype {dtype!r} is not one of {sorted(_ALLOWED_DTYPES)}")
    if not isinstance(shape, list | tuple) or not all(
        type(n) is int and n >= 0
        for n in shape  # bool is an int subclass: refused too
    ):
        raise ValueError("array shape must be a list of non-negative integers")
    if isinstance(data, str):  # JSON carries the bytes as base64 (pydantic writes URL-safe)
        try:
            data = base64.b64decode(data, altchars=b"-_", validate=True)
        except binascii.Error as exc:
            raise ValueError(f"array data is not valid base64: {exc}") from exc
    if not isinstance(data, bytes | bytearray):
        raise ValueError("array data must be bytes (base64 in JSON)")
    dt = np.dtype(dtype).newbyteorder("<")
    expected = dt.itemsize
    for n in shape:  # Python ints: a product past 2**64 cannot wrap to a small size
        expected *= n
    if expected > MAX_ARRAY_BYTES:
        raise ValueError(
            f"array shape {list(shape)} needs {expected:,} bytes, over the cap of "
            f"{MAX_ARRAY_BYTES:,}"
        )
    if len(data) != expected:
        raise ValueError(f"array data has {len(data)} bytes, shape {list(shape)} needs {expected}")
    return (
        np.frombuffer(bytes(data), dtype=dt)
        .astype(dt.newbyteorder("="), copy=True)
        .reshape(tuple(shape))
    )


def _cells_from_wire(value: Any) -> NDArray[Any]:
    array = _array_from_wire(value)
    if array.size == 0:
        return array.reshape(0, 3)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"cells must be an (n, 3) array of lattice indices, not {array.shape}")
    if array.dtype.kind not in "iu":
        raise ValueError(f"cells must be integer lattice indices, not {array.dtype.name}")
    return array


def _array_to_wire(array: NDArray[Any]) -> dict[str, Any]:
    dt = array.dtype.newbyteorder("<")
    return {
        "dtype": array.dtype.name,
        "shape": list(array.shape),
        "data": np.ascontiguousarray(array, dtype=dt).tobytes(),
    }


Array = Annotated[
    NDArray[Any],
    PlainValidator(_array_from_wire),
    PlainSerializer(_array_to_wire),
]
"""A numpy array field: (dtype, shape, bytes) on the wire."""

Cells = Annotated[
    NDArray[Any],
    PlainValidator(_cells_from_wire),
    PlainSerializer(_array_to_wire),
]
"""An (n, 3) integer array of lattice cell indices; any empty array decodes as (0, 3)."""


class Message(BaseModel):
    """Base of every payload: frozen, no unknown fields, versioned."""

    model_config = ConfigDict(
        frozen=True,
        extra="forbid",
        arbitrary_types_allowed=True,
        ser_json_bytes="base64",
        val_json_bytes="base64",
    )

    schema_version: Literal[1] = SCHEMA_VERSION

    def __eq__(self, other: object) -> bool:
        # Arrays compare elementwise; two messages are equal when every field is.
        if type(self) is not type(other):
            return NotImplemented
        return _deep_equal(self.__dict__, other.__dict__)

    __hash__ = None  # type: ignore[assignment]


def _deep_equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and bool(np.array_equal(a, b))
        )
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_deep_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_deep_equal(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


Vec3 = tuple[float, float, float]
Index3 = tuple[int, int, int]


class ErrorReply(Message):
    """A structured error: what a service answers to input it cannot take."""

    code: str = Field(description="machine-readable cause, e.g. bad_request, bad_mesh")
    message: str = Field(description="one human-readable sentence")
    field: str | None = Field(default=None, description="the request field at fault, if any")
    service: str | None = None


class Empty(Message):
    """A request that needs no arguments."""


class ServiceInfo(Message):
    """What a running service says about itself (procedure ``info`` on every service)."""

    service: str
    instance: str
    pid: int
    version: str
    procedures: list[str]
    metrics_port: int | None
    started_unix_s: float


JobState = Literal["queued", "running", "done", "failed", "interrupted"]
"""queued -> running -> done | failed; a job left queued or running by a stopped or crashed
process is ``interrupted``. Submitting a failed or interrupted job again runs it again."""

JOB_ID_PATTERN: Final[str] = r"^[A-Za-z0-9_.\-]+$"
"""A job id is one key chunk: ``{service}-{16 hex digits of the request hash}``."""


class JobStatus(Message):
    """The state of one piece of long work (ARCHITECTURE.md, Long work)."""

    job_id: str
    service: str
    state: JobState
    fraction_done: float = Field(ge=0.0, le=1.0)
    message: str = ""
    created_unix_s: float
    updated_unix_s: float
    procedure: str = ""
    stage: str = ""
    error: ErrorReply | None = Field(default=None, description="why the job failed, if it did")


class Progress(Message):
    """One progress publication on a job's key."""

    job_id: str
    stage: str
    fraction_done: float = Field(ge=0.0, le=1.0)
    message: str = ""
    state: JobState = "running"


class JobSubmitted(Message):
    """The immediate answer to a job's submit query: where to follow it and fetch its result.

    ``from_store`` is true when the store already held this job (done, or still queued or
    running from an earlier submit) and nothing new was started.
    """

    job_id: str = Field(pattern=JOB_ID_PATTERN)
    state: JobState
    from_store: bool


class JobQuery(Message):
    """Names one job (procedures ``job_status`` and ``job_result``)."""

    job_id: str = Field(pattern=JOB_ID_PATTERN)


class JobResult(Message):
    """A finished job: its status and either its result or its error.

    ``result`` is the msgpack encoding of the job procedure's result type; the client's
    ``wait`` decodes it into that type. The job's result key answers with the decoded form.
    """

    status: JobStatus
    result: bytes | None = None
    error: ErrorReply | None = None


class VoxelGrid(Message):
    """Occupied cells on the 75 mm lattice.

    cells: (n_cells, 3) int32 cell indices (i, j, k), sorted lexicographically.
    origin_m: world position of cell (0, 0, 0)'s minimum corner. shape: the grid's cell counts.
    """

    origin_m: Vec3
    pitch_m: float = Field(gt=0.0)
    shape: Index3
    cells: Cells

    @property
    def n_cells(self) -> int:
        return int(self.cells.shape[0])


class BlockPlacement(Message):
    """One catalog block placed on the grid: its name, yaw and anchor cell."""

    block: str = Field(description="a catalog name, Table D.1 or D.2")
    yaw_quarter_turns: int = Field(ge=0, le=3)
    anchor: Index3 = Field(description="cell index of the rotated block's min corner")


class Structure(Message):
    """A target or a built state: its cells and, once patterned, its blocks."""

    name: str
    grid: VoxelGrid
    blocks: list[BlockPlacement] = Field(default_factory=list)
