"""The voxeliser's mesh path (load_mesh, prepare, voxelise: what ``handle_voxelise`` runs) on
hostile meshes (issue 12, part 1).

Every case ends in a VoxeliserError with its code, or a valid reply, within a deadline and a
memory bound: truncated and corrupted STL, NaN and inf vertices, degenerate faces, a grid of a
billion cells, coordinates near the float64 limit, overlapping triangles past the ray-test
budget, empty and random bytes in every format, and unknown file types.
"""

from __future__ import annotations

import struct
import time
import tracemalloc
from datetime import timedelta
from pathlib import Path
from typing import Final

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from proto.voxeliser import MESH_FILE_TYPES, VoxeliseReply, VoxeliseRequest
from services.voxeliser import meshio, voxelise
from services.voxeliser.errors import (
    GridTooLargeError,
    MeshFormatError,
    MeshTooLargeError,
    ScaleError,
    VoxeliserError,
)
from services.voxeliser.handlers import handle_voxelise
from services.voxeliser.meshio import load_mesh
from tests.fuzz.payloads import bit_flipped

MEMORY_BOUND_B: Final[int] = 256 * 2**20
"""Peak Python-traced allocation (numpy included) any one hostile mesh may cost."""

TIME_BOUND_S: Final[float] = 5.0

FUZZ: Final = settings(
    max_examples=60,
    deadline=timedelta(seconds=TIME_BOUND_S),
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

FUZZ_CODES: Final[frozenset[str]] = frozenset({"bad_mesh", "grid_too_large", "mesh_too_large"})
"""What a hostile mesh may be answered with (bad_scale needs a bad unit or scale)."""


def binary_stl(triangles: NDArray[np.float64]) -> bytes:
    """A binary STL of (n, 3, 3) corners."""
    corners = np.asarray(triangles, dtype="<f4").reshape(-1, 3, 3)
    records = np.zeros(corners.shape[0], dtype=meshio._STL_RECORD_DTYPE)
    records["corners"] = corners
    return bytes(80) + struct.pack("<I", corners.shape[0]) + records.tobytes()


def ascii_stl(triangles: NDArray[np.float64]) -> bytes:
    lines = ["solid fuzz"]
    for tri in np.asarray(triangles).reshape(-1, 3, 3):
        lines += ["facet normal 0 0 0", "outer loop"]
        lines += [f"vertex {x!r} {y!r} {z!r}" for x, y, z in tri.tolist()]
        lines += ["endloop", "endfacet"]
    return ("\n".join([*lines, "endsolid fuzz"]) + "\n").encode()


BOX: Final = trimesh.creation.box(extents=(0.3, 0.45, 0.6))
BOX_TRIANGLES: Final[NDArray[np.float64]] = np.asarray(BOX.triangles, dtype=np.float64)
BOX_STL: Final = binary_stl(BOX_TRIANGLES)
BOX_ASCII_STL: Final = ascii_stl(BOX_TRIANGLES)
BOX_FILES: Final[dict[str, bytes]] = {
    kind: meshio.export_mesh(load_mesh(BOX_STL, "stl"), kind) for kind in MESH_FILE_TYPES
}
"""The same box in every format the voxeliser reads (this also warms up trimesh's loaders)."""

BOX_CELLS: Final = handle_voxelise(VoxeliseRequest(mesh=BOX_STL, file_type="stl")).n_cells


def voxelise_bounded(request: VoxeliseRequest) -> VoxeliseReply | VoxeliserError:
    """Run the handler's path; its reply or its VoxeliserError, within the time and memory
    bounds (anything else escapes and fails the test)."""
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        outcome: VoxeliseReply | VoxeliserError = handle_voxelise(request)
    except VoxeliserError as exc:
        outcome = exc
    finally:
        elapsed_s = time.perf_counter() - t0
        _, peak_b = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert peak_b < MEMORY_BOUND_B, f"peak {peak_b / 2**20:.0f} MiB"
    assert elapsed_s < TIME_BOUND_S
    return outcome


def mesh_request(data: bytes, file_type: str = "stl") -> VoxeliseRequest:
    return VoxeliseRequest.model_validate({"mesh": data, "file_type": file_type})


def expect_error(
    request: VoxeliseRequest, kind: type[VoxeliserError], code: str, field: str
) -> VoxeliserError:
    outcome = voxelise_bounded(request)
    assert isinstance(outcome, kind), outcome
    assert (outcome.code, outcome.field) == (code, field)
    assert outcome.message
    return outcome


def check_fuzz_outcome(outcome: VoxeliseReply | VoxeliserError) -> None:
    if isinstance(outcome, VoxeliserError):
        assert outcome.code in FUZZ_CODES, outcome
        assert outcome.field == "mesh", outcome
        return
    assert outcome.n_cells == outcome.grid.n_cells
    assert outcome.grid.cells.ndim == 2 and outcome.grid.cells.shape[1] == 3
    n_grid = outcome.grid.shape[0] * outcome.grid.shape[1] * outcome.grid.shape[2]
    assert n_grid <= voxelise.MAX_GRID_CELLS


# -- fixed hostile meshes --------------------------------------------------------------------


def test_a_valid_box_voxelises() -> None:
    """The seed of the mutations below is itself good, in every format."""
    for kind, data in BOX_FILES.items():
        outcome = voxelise_bounded(mesh_request(data, kind))
        assert isinstance(outcome, VoxeliseReply), (kind, outcome)
        assert outcome.n_cells == BOX_CELLS == 4 * 6 * 8


@pytest.mark.parametrize("kind", MESH_FILE_TYPES)
def test_empty_file(kind: str) -> None:
    expect_error(mesh_request(b"", kind), MeshFormatError, "bad_mesh", "mesh")


@pytest.mark.parametrize("cut", [1, 50, 80, 83, 84, 100, len(BOX_STL) - 1])
def test_truncated_binary_stl(cut: int) -> None:
    expect_error(mesh_request(BOX_STL[:cut]), MeshFormatError, "bad_mesh", "mesh")


def test_binary_stl_whose_count_lies() -> None:
    lying = BOX_STL[:80] + struct.pack("<I", 2**32 - 1) + BOX_STL[84:]
    expect_error(mesh_request(lying), MeshFormatError, "bad_mesh", "mesh")


def test_ascii_stl_cut_inside_a_facet() -> None:
    cut = BOX_ASCII_STL.index(b"vertex") + len(b"vertex 0.1")
    expect_error(mesh_request(BOX_ASCII_STL[:cut]), MeshFormatError, "bad_mesh", "mesh")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("fmt", ["binary", "ascii"])
def test_non_finite_vertex(bad: float, fmt: str) -> None:
    triangles = BOX_TRIANGLES.copy()
    triangles[3, 1, 2] = bad
    data = binary_stl(triangles) if fmt == "binary" else ascii_stl(triangles)
    error = expect_error(mesh_request(data), MeshFormatError, "bad_mesh", "mesh")
    assert "non-finite" in error.message


def test_only_zero_area_faces() -> None:
    collinear = np.array([[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]] * 4)
    point = np.zeros((2, 3, 3))
    error = expect_error(
        mesh_request(binary_stl(np.concatenate([collinear, point]))),
        MeshFormatError,
        "bad_mesh",
        "mesh",
    )
    assert "degenerate" in error.message


def test_zero_area_faces_beside_a_solid_are_dropped() -> None:
    slivers = np.array([[[0.0, 0.0, 0.0], [0.1, 0.1, 0.1], [0.2, 0.2, 0.2]]] * 50)
    outcome = voxelise_bounded(mesh_request(binary_stl(np.concatenate([BOX_TRIANGLES, slivers]))))
    assert isinstance(outcome, VoxeliseReply)
    assert outcome.n_cells == BOX_CELLS


def test_a_billion_cell_bounding_box_is_refused_before_any_grid() -> None:
    huge = trimesh.creation.box(extents=(75.0, 75.0, 75.0))  # 1000^3 cells at 75 mm
    error = expect_error(
        mesh_request(binary_stl(np.asarray(huge.triangles))),
        GridTooLargeError,
        "grid_too_large",
        "scale",
    )
    assert "1,000,000,000 cells" in error.message


def test_max_cells_cannot_lift_the_service_cap() -> None:
    huge = trimesh.creation.box(extents=(75.0, 75.0, 75.0))
    request = VoxeliseRequest(
        mesh=binary_stl(np.asarray(huge.triangles)), file_type="stl", max_cells=10**12
    )
    error = expect_error(request, GridTooLargeError, "grid_too_large", "max_cells")
    assert f"{voxelise.MAX_GRID_CELLS:,}" in error.message


@pytest.mark.parametrize("coordinate", [1.7e308, -1e300, 1e10])
def test_coordinates_past_the_limit(coordinate: float) -> None:
    obj = f"v {coordinate!r} 0 0\nv 0 1 0\nv 0 0 1\nv 0 0 0\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n"
    error = expect_error(mesh_request(obj.encode(), "obj"), MeshFormatError, "bad_mesh", "mesh")
    assert "past the limit" in error.message


def test_a_scale_that_overflows_float64() -> None:
    request = VoxeliseRequest(mesh=BOX_STL, file_type="stl", scale=1e308)
    expect_error(request, MeshFormatError, "bad_mesh", "mesh")


def test_overlapping_triangles_past_the_ray_test_budget() -> None:
    rng = np.random.default_rng(0)
    big = np.asarray(trimesh.creation.box(extents=(11.0, 11.0, 11.0)).triangles)
    copies = np.concatenate([big + rng.uniform(0.0, 0.05, 3) for _ in range(100)])
    error = expect_error(
        mesh_request(binary_stl(copies)), MeshTooLargeError, "mesh_too_large", "mesh"
    )
    assert f"{voxelise.MAX_RAY_TESTS:,}" in error.message


def test_a_file_over_the_byte_cap(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(meshio, "MAX_MESH_BYTES", len(BOX_STL) - 1)
    error = expect_error(mesh_request(BOX_STL), MeshTooLargeError, "mesh_too_large", "mesh")
    assert f"{len(BOX_STL):,} bytes" in error.message


def test_a_mesh_over_the_triangle_cap(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(meshio, "MAX_MESH_TRIANGLES", BOX_TRIANGLES.shape[0] - 1)
    error = expect_error(mesh_request(BOX_STL), MeshTooLargeError, "mesh_too_large", "mesh")
    assert f"{BOX_TRIANGLES.shape[0]:,} triangles" in error.message


@pytest.mark.parametrize("file_type", ["step", "", ".", "stl2", "3mf"])
def test_unknown_format_strings(file_type: str) -> None:
    with pytest.raises(MeshFormatError) as caught:
        load_mesh(BOX_STL, file_type)
    assert (caught.value.code, caught.value.field) == ("bad_mesh", "file_type")


def test_format_strings_ignore_case_and_dot() -> None:
    assert load_mesh(BOX_STL, ".STL").n_triangles == BOX_TRIANGLES.shape[0]


def test_wrong_extension_on_a_path(tmp_path: Path) -> None:
    path = tmp_path / "box.step"
    path.write_bytes(BOX_STL)
    with pytest.raises(MeshFormatError) as caught:
        load_mesh(path)
    assert (caught.value.code, caught.value.field) == ("bad_mesh", "file_type")


@pytest.mark.parametrize(("unit", "scale"), [("ft", None), (None, -1.0), (None, float("nan"))])
def test_bad_unit_or_scale(unit: str | None, scale: float | None) -> None:
    with pytest.raises(ScaleError) as caught:
        load_mesh(BOX_STL, "stl", unit, scale)
    assert caught.value.code == "bad_scale"
    assert caught.value.field == ("unit" if unit else "scale")


@pytest.mark.parametrize("kind", MESH_FILE_TYPES)
def test_json_text_as_a_mesh(kind: str) -> None:
    data = b'{"mesh": [1, 2, 3], "file_type": "stl", "schema_version": 1}'
    expect_error(mesh_request(data, kind), MeshFormatError, "bad_mesh", "mesh")


def test_lying_ply_and_off_headers_allocate_nothing() -> None:
    ply = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\n"
        b"property float x\nproperty float y\nproperty float z\nelement face 4000000000\n"
        b"property list uchar int vertex_indices\nend_header\n" + bytes(100)
    )
    expect_error(mesh_request(ply, "ply"), MeshFormatError, "bad_mesh", "mesh")
    off = b"OFF\n4000000000 4000000000 0\n0 0 0\n"
    expect_error(mesh_request(off, "off"), MeshFormatError, "bad_mesh", "mesh")


# -- properties ------------------------------------------------------------------------------


@FUZZ
@given(data=st.binary(max_size=2048), kind=st.sampled_from(MESH_FILE_TYPES))
def test_random_bytes_in_every_format(data: bytes, kind: str) -> None:
    check_fuzz_outcome(voxelise_bounded(mesh_request(data, kind)))


@FUZZ
@given(
    source=st.sampled_from(MESH_FILE_TYPES),
    kind=st.sampled_from(MESH_FILE_TYPES),
    positions=st.lists(st.integers(min_value=0), max_size=8),
    cut=st.integers(min_value=1),
)
def test_corrupted_files_in_every_format(
    source: str, kind: str, positions: list[int], cut: int
) -> None:
    """A valid file, bit-flipped and cut short, read as its own or another format."""
    data = BOX_FILES[source]
    data = bit_flipped(data, positions) if positions else data
    check_fuzz_outcome(voxelise_bounded(mesh_request(data[: 1 + cut % len(data)], kind)))


@FUZZ
@given(cut=st.integers(min_value=0, max_value=len(BOX_ASCII_STL) - 1))
def test_truncated_ascii_stl(cut: int) -> None:
    check_fuzz_outcome(voxelise_bounded(mesh_request(BOX_ASCII_STL[:cut])))


finite = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False)
coordinate = st.one_of(
    finite,
    st.sampled_from([np.nan, np.inf, -np.inf, 0.0, 1e38, -3e38, 1e-30]),
)


@FUZZ
@given(
    corners=st.lists(
        st.tuples(*[st.tuples(coordinate, coordinate, coordinate)] * 3), min_size=1, max_size=40
    ),
    with_box=st.booleans(),
)
def test_random_triangles(
    corners: list[tuple[tuple[float, float, float], ...]], with_box: bool
) -> None:
    """Triangle soup with degenerate, huge and non-finite corners (float32 in the file)."""
    triangles = np.asarray(corners, dtype=np.float64).reshape(-1, 3, 3)
    if with_box:
        triangles = np.concatenate([BOX_TRIANGLES, triangles])
    with np.errstate(over="ignore", invalid="ignore"):
        data = binary_stl(triangles)
    check_fuzz_outcome(voxelise_bounded(mesh_request(data)))
