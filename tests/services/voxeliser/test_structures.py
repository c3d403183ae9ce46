"""The Table D.3 benchmark structures: counts through the real voxeliser, and their shapes.

Every structure is voxelised the way the service does it (prepare, then voxelise) and must
land within 10 % of Table D.3. The shape tests read the occupancy grid (x, y, z; z up) and
check what each name promises: legs and a seat, a span with a clear gap, a curved intrados,
an overhang with nothing under it, a door through a wall, and so on.
"""

from __future__ import annotations

import re
from functools import cache

import igl
import numpy as np
import pytest
import trimesh
from numpy.typing import NDArray

from proto.lattice import PITCH_M
from proto.voxeliser import StructureMeshRequest
from services.voxeliser.errors import UnknownStructureError
from services.voxeliser.generalisation import SHAPES
from services.voxeliser.handlers import handle_structure_mesh
from services.voxeliser.meshio import load_mesh, prepare
from services.voxeliser.structures import (
    STRUCTURES,
    StructureSpec,
    get_spec,
    structure_mesh,
    structure_names,
    structure_pieces,
)
from services.voxeliser.voxelise import VoxelResult, voxelise

TABLE_D3: dict[str, int] = {
    "cantilever-half": 96,
    "cantilever-deck": 100,
    "simple-bench": 192,
    "voxel-cart": 808,
    "single-layer": 864,
    "c-pod": 1324,
    "covered-shelter": 1568,
    "archway": 1728,
    "tiny-house-v2": 2126,
    "tiny-house-v1": 2372,
    "enclosed-bench": 2992,
    "small-bridge": 6240,
    "arche": 6540,
    "bhutan-house": 9808,
}
NAMES = list(TABLE_D3)
HOUSES = ["tiny-house-v1", "tiny-house-v2", "bhutan-house"]


@cache
def _result(name: str) -> VoxelResult:
    return voxelise(prepare(structure_mesh(name)).mesh)


def _occ(name: str) -> NDArray[np.bool_]:
    return _result(name).occupancy


def _runs(line: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """(start, stop) of each run of True in a 1-D array."""
    padded = np.concatenate([[False], line, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _components(mask: NDArray[np.bool_]) -> int:
    """Number of face-connected components of a 2-D or 3-D boolean array."""
    label = np.where(mask, np.arange(mask.size).reshape(mask.shape) + 1, 0)
    big = mask.size + 1
    while True:
        lowest = np.where(mask, label, big)
        for axis in range(mask.ndim):
            for shift in (1, -1):
                rolled = np.roll(np.where(mask, label, big), shift, axis=axis)
                edge = [slice(None)] * mask.ndim
                edge[axis] = slice(0, 1) if shift == 1 else slice(-1, None)
                rolled[tuple(edge)] = big
                lowest = np.minimum(lowest, rolled)
        new = np.where(mask, lowest, 0)
        if np.array_equal(new, label):
            return int(np.unique(label[mask]).size)
        label = new


# -- the table -------------------------------------------------------------------------------


def test_table_order_names_and_counts() -> None:
    assert structure_names() == NAMES
    assert [s.name for s in STRUCTURES] == NAMES
    assert {s.name: s.voxels_table for s in STRUCTURES} == TABLE_D3
    assert get_spec("simple-bench") == StructureSpec(
        "simple-bench",
        "Simple bench",
        192,
        "smallest full benchmark",
        get_spec("simple-bench").description,
    )
    assert get_spec("archway").role == "near-identical size, an order of magnitude cheaper"
    assert get_spec("c-pod").role == ""
    assert get_spec("cantilever-half").title == "Cantilever, half"
    for spec in STRUCTURES:
        assert spec.title and spec.description


@pytest.mark.parametrize("call", [get_spec, structure_mesh, structure_pieces])
def test_unknown_structure_is_refused_with_the_valid_names(call: object) -> None:
    assert callable(call)
    with pytest.raises(UnknownStructureError) as info:
        call("tiny-house-v3")
    assert info.value.field == "structure"
    assert info.value.code == "unknown_structure"
    for name in NAMES:
        assert name in info.value.message


# -- meshes and counts -----------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_mesh_frame_metres_z_up_origin_at_zero(name: str) -> None:
    mesh = structure_mesh(name)
    assert mesh.vertices_m.dtype == np.float64 and mesh.vertices_m.shape[1] == 3
    assert mesh.faces.dtype == np.int64 and mesh.faces.shape[1] == 3
    low, high = mesh.bounds_m()
    np.testing.assert_allclose(low, 0.0, atol=1e-12)
    cells = high / PITCH_M
    np.testing.assert_allclose(cells, np.round(cells), atol=1e-9)
    # The description names the bounding box in cells, x by y by z.
    match = re.search(r"(\d+) x (\d+) x (\d+) cells", get_spec(name).description)
    assert match is not None
    assert tuple(int(g) for g in match.groups()) == _result(name).shape


@pytest.mark.parametrize("name", NAMES)
def test_count_within_ten_percent_of_table_d3(name: str) -> None:
    count = _result(name).n_cells
    table = TABLE_D3[name]
    assert abs(count - table) <= 0.10 * table, f"{name}: {count} cells, table {table}"
    assert voxelise(structure_mesh(name)).n_cells == count  # prepare changes nothing


@pytest.mark.parametrize("name", NAMES)
def test_voxelises_cleanly(name: str) -> None:
    prepared = prepare(structure_mesh(name))
    assert prepared.report.warnings == ()
    assert prepared.report.open_edges == 0
    assert not prepared.report.double_sided
    result = _result(name)
    assert result.warnings == ()
    assert result.disagreement_fraction == 0.0


@pytest.mark.parametrize("name", NAMES)
def test_pieces_are_closed_disjoint_and_cover_the_structure(name: str) -> None:
    pieces = structure_pieces(name)
    whole = _result(name)
    claimed = np.zeros(whole.shape, dtype=np.int32)
    for piece in pieces:
        tm = trimesh.Trimesh(piece.vertices_m, piece.faces, process=False)
        assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0.0
        part = voxelise(piece)
        offset = (part.origin_m - whole.origin_m) / PITCH_M
        np.testing.assert_allclose(offset, np.round(offset), atol=1e-9)
        cells = part.cells + np.round(offset).astype(np.int32)
        np.add.at(claimed, tuple(cells.T), 1)
    assert claimed.max() == 1, "two pieces overlap"
    np.testing.assert_array_equal(claimed == 1, whole.occupancy)


@pytest.mark.parametrize("name", NAMES)
def test_no_cell_centre_lies_near_the_surface(name: str) -> None:
    mesh = structure_mesh(name)
    grid = np.argwhere(np.ones(_result(name).shape, dtype=np.bool_))
    centres = (grid + 0.5) * PITCH_M
    d2, _, _ = igl.point_mesh_squared_distance(centres, mesh.vertices_m, mesh.faces)
    assert np.sqrt(d2.min()) > 1e-3 * PITCH_M


def test_meshes_are_deterministic_and_not_shared() -> None:
    first = structure_mesh("arche")
    first.vertices_m[:] = -1.0
    again = structure_mesh("arche")
    assert again.vertices_m.min() == 0.0
    np.testing.assert_array_equal(again.faces, structure_mesh("arche").faces)


# -- properties every structure has ----------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_stands_on_the_ground_in_one_piece(name: str) -> None:
    occ = _occ(name)
    assert occ[:, :, 0].any()
    assert _components(occ) == 1


@pytest.mark.parametrize("name", NAMES)
def test_every_layer_has_an_even_number_of_cells(name: str) -> None:
    # Every catalog block covers an even number of cells in a layer (Table D.1), so a layer
    # with an odd count admits no exact tiling (Section 6.2).
    per_layer = _occ(name).sum(axis=(0, 1))
    assert (per_layer % 2 == 0).all(), per_layer


# -- shapes ----------------------------------------------------------------------------------


def _floating(occ: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Occupied cells whose whole column below, down to the ground, is empty."""
    below_any = np.cumsum(occ, axis=2) - occ > 0
    return np.asarray(occ & ~below_any & (np.arange(occ.shape[2]) > 0), dtype=np.bool_)


@pytest.mark.parametrize("name", ["cantilever-half", "cantilever-deck"])
def test_cantilever_has_a_column_and_a_one_sided_overhang(name: str) -> None:
    occ = _occ(name)
    floating = _floating(occ)
    assert floating.sum() >= 12
    ground_x = np.flatnonzero(occ[:, :, 0].any(axis=1))
    over_x = np.flatnonzero(floating.any(axis=(1, 2)))
    assert ground_x.max() < over_x.min()  # the deck overhangs to one side only
    assert over_x.max() - ground_x.max() >= 4
    # The column rises without a gap to the deck.
    column = occ[ground_x[0], :, :].any(axis=0)
    assert column.all()


def test_simple_bench_has_two_legs_and_an_open_gap_under_the_seat() -> None:
    occ = _occ("simple-bench")
    nx, _, nz = occ.shape
    legs = _runs(np.asarray(occ[:, :, 0].any(axis=1), dtype=np.bool_))
    assert len(legs) == 2 and legs[0][0] == 0 and legs[1][1] == nx
    mid = occ[nx // 2, :, :]
    seat = np.flatnonzero(mid.any(axis=0))
    assert seat.min() >= 3 and seat.max() == nz - 1  # seat on top, nothing under it
    assert not occ[legs[0][1] : legs[1][0], :, : seat.min()].any()


def test_voxel_cart_rides_on_four_wheels_under_a_tray() -> None:
    occ = _occ("voxel-cart")
    nx, ny, nz = occ.shape
    ground = occ[:, :, 0]
    assert _components(ground) == 4
    assert ground.sum() <= 0.05 * occ.sum()
    # The wheels are round: their width varies with height.
    wheel_widths = {int(occ[:, 0, k].sum()) for k in range(4)}
    assert len(wheel_widths) >= 2
    floor = occ[:, :, 3:5].all(axis=2)
    assert floor.sum() >= 150  # a tray far wider than the contact patches
    assert not occ[nx // 2, :, :3].any()  # clear under the body between the axles
    top = occ[:, :, nz - 1]
    assert top.sum() < floor.sum() and not top[nx // 2, ny // 2]  # an open tray


def test_single_layer_is_one_flat_course() -> None:
    result = _result("single-layer")
    assert result.shape == (24, 36, 1)
    assert result.n_cells == 864 and result.occupancy.all()


def test_c_pod_is_a_c_open_to_the_front() -> None:
    occ = _occ("c-pod")
    nx, ny, nz = occ.shape
    section = occ[:, ny // 2, :]
    front = section[nx - 1, :]
    assert front[0] and not front[2:].any()  # the porch: floor only
    roof_front = section[9, :]
    assert roof_front[0] and roof_front[nz - 1] and not roof_front[2 : nz - 2].any()
    assert not section[10:, nz - 2 :].any()  # the roof ends 10 cells out
    back = section[0, :]
    assert back[nz // 2] and not back[0] and back[nz - 1]  # rounded below, square above
    assert not section[3 : nx - 1, 2 : nz - 2].any()  # hollow inside
    assert (occ == occ[:, :1, :]).all()  # the same C all along y


def test_covered_shelter_has_walls_and_an_overhanging_roof() -> None:
    occ = _occ("covered-shelter")
    nz = occ.shape[2]
    roof = occ[:, :, nz - 1]
    assert roof.all()
    canopy = _floating(occ)
    assert canopy.sum() >= 0.3 * roof.sum()
    assert occ[:, 0, : nz - 2].all()  # the back wall stands full length and height
    under = ~occ[:, :, : nz - 2].any(axis=2)
    assert under.sum() >= 0.5 * roof.size  # sheltered space under the roof


def _intrados(occ: NDArray[np.bool_]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """x of the opening's columns (empty at ground) and the first occupied z above each."""
    section = occ[:, occ.shape[1] // 2, :]
    xs = np.flatnonzero(~section[:, 0])
    heights = np.array([np.flatnonzero(section[x])[0] for x in xs])
    return xs, heights


@pytest.mark.parametrize("name", ["archway", "arche"])
def test_arch_opening_has_a_curved_head(name: str) -> None:
    occ = _occ(name)
    nx = occ.shape[0]
    xs, heights = _intrados(occ)
    assert xs.size >= 8 and xs.min() > 0 and xs.max() < nx - 1  # piers on both sides
    assert np.array_equal(xs, np.arange(xs.min(), xs.max() + 1))  # one opening
    assert len(set(heights.tolist())) >= 3  # not a rectangle with a hole
    half = xs.size // 2
    assert (np.diff(heights[:half]) >= 0).all() and (np.diff(heights[half:]) <= 0).all()
    assert heights.max() > heights.min() + 2
    assert np.array_equal(heights, heights[::-1])  # symmetric about the crown
    assert occ[:, :, 0].sum() > 0 and _runs(occ[:, 0, 0]) == [
        (0, int(xs.min())),
        (int(xs.max()) + 1, nx),
    ]


def test_arche_ring_follows_its_intrados() -> None:
    occ = _occ("arche")
    section = occ[:, occ.shape[1] // 2, :]
    nx, nz = section.shape
    assert section[nx // 2, nz - 1] and not section[0, nz - 1]  # crown on top, corners cut
    assert not section[nx // 2, : nz - 8].any()  # the ring is 8 thick at the crown


def test_small_bridge_spans_a_clear_gap_between_two_supports() -> None:
    occ = _occ("small-bridge")
    nx, ny, nz = occ.shape
    ground = _runs(occ[:, ny // 2, 0])
    assert len(ground) == 2 and ground[0][0] == 0 and ground[1][1] == nx
    gap = ground[1][0] - ground[0][1]
    assert gap >= 24
    mid = occ[nx // 2, ny // 2, :]
    soffit = int(np.flatnonzero(mid)[0])
    assert soffit >= 6 and mid[soffit:].sum() >= 3  # clear under, a deck over it
    assert not occ[ground[0][1] : ground[1][0], :, :6].any()
    clear = [
        int(np.flatnonzero(occ[x, ny // 2, :])[0]) for x in range(*(ground[0][1], ground[1][0]))
    ]
    assert max(clear) > min(clear)  # the soffit arches
    parapet = occ[:, 0, nz - 1]
    assert parapet.all() and not occ[nx // 2, ny // 2, nz - 1]


def _front_door(occ: NDArray[np.bool_]) -> tuple[int, int, int]:
    """(y of the front wall's outer face, door x start, door x stop): asserts it exists."""
    ground = occ[:, :, 0]
    y_front = int(np.flatnonzero(ground.any(axis=0))[0])
    runs = _runs(ground[:, y_front])
    assert len(runs) >= 2, "no gap in the front wall at the ground"
    start, stop = runs[0][1], runs[1][0]
    return y_front, start, stop


@pytest.mark.parametrize("name", HOUSES)
def test_house_has_a_door_through_its_front_wall(name: str) -> None:
    occ = _occ(name)
    y_front, start, stop = _front_door(occ)
    assert stop - start >= 2
    door = occ[start:stop, y_front : y_front + 2, :]
    height = int(np.flatnonzero(door.any(axis=(0, 1)))[0])
    assert height >= 6  # a door, not a notch
    assert not door[:, :, :height].any()  # through both courses of the wall
    assert door[:, :, height].all()  # a lintel over it


@pytest.mark.parametrize("name", HOUSES)
def test_house_has_windows_and_a_roof(name: str) -> None:
    occ = _occ(name)
    nx, ny, nz = occ.shape
    ground = occ[:, :, 0]
    x_side = int(np.flatnonzero(ground.any(axis=1))[0])
    side = occ[x_side, :, :]
    windows = [
        k
        for k in range(1, nz)
        if len(_runs(side[:, k])) >= 2 and side[:, k - 1].sum() > side[:, k].sum()
    ]
    assert windows, "no window in the side wall"
    # The roof covers the interior: the middle column is empty at the ground, full on top.
    column = occ[nx // 2, ny // 2, :]
    assert not column[0] and column[nz - 1]
    assert not column[: nz // 3].any()
    # Seen from above, the roof closes over the whole footprint of the walls.
    gx, gy = np.flatnonzero(ground.any(axis=1)), np.flatnonzero(ground.any(axis=0))
    seen_from_above = np.asarray(occ.any(axis=2), dtype=np.bool_)
    assert seen_from_above[gx.min() : gx.max() + 1, gy.min() : gy.max() + 1].all()


def test_tiny_house_v2_crown_is_curved_and_v1_is_a_gable() -> None:
    def top_profile(name: str) -> NDArray[np.int64]:
        occ = _occ(name)
        section = occ[:, occ.shape[1] // 2, :]
        return np.array([np.flatnonzero(section[x])[-1] for x in range(section.shape[0])])

    vault, gable = top_profile("tiny-house-v2"), top_profile("tiny-house-v1")
    for profile in (vault, gable):
        half = profile.size // 2
        assert (np.diff(profile[:half]) >= 0).all() and np.array_equal(profile, profile[::-1])
    # A semicircle climbs fast at the walls and flattens at the crown; a gable climbs evenly.
    vault_steps = np.diff(vault[: vault.size // 2])
    gable_steps = np.diff(gable[: gable.size // 2])
    assert vault_steps[0] > vault_steps[-1]
    assert gable_steps.max() - gable_steps.min() <= 1


def test_bhutan_house_has_eaves_a_rabsel_and_an_open_attic() -> None:
    occ = _occ("bhutan-house")
    ground = occ[:, :, 0]
    gx, gy = np.flatnonzero(ground.any(axis=1)), np.flatnonzero(ground.any(axis=0))
    footprint = (gx.max() - gx.min() + 1) * (gy.max() - gy.min() + 1)
    # Open attic: a few courses of posts only, between a closed ceiling and the roof.
    counts = occ.sum(axis=(0, 1))
    attic = np.flatnonzero((counts > 0) & (counts <= 0.05 * footprint))
    assert attic.size >= 3 and np.array_equal(attic, np.arange(attic.min(), attic.max() + 1))
    assert counts[attic.min() - 1] >= footprint  # the ceiling under it
    # Eaves: the roof reaches past the walls on every side.
    roof = np.asarray(occ[:, :, attic.max() + 1 :].any(axis=2), dtype=np.bool_)
    rx, ry = np.flatnonzero(roof.any(axis=1)), np.flatnonzero(roof.any(axis=0))
    assert rx.min() < gx.min() and rx.max() > gx.max()
    assert ry.min() < gy.min() and ry.max() > gy.max()
    # Rabsel: upper-storey cells in front of the ground-storey wall, nothing under them.
    rabsel = _floating(occ)[:, : gy.min(), : attic.min()]
    assert rabsel.sum() >= 16
    assert not occ[:, : gy.min(), : counts.size // 3].any()  # it starts above the ground storey


def test_enclosed_bench_seat_is_walled_in_on_three_sides_and_covered() -> None:
    occ = _occ("enclosed-bench")
    nx, ny, nz = occ.shape
    assert (nx, ny, nz) == (16, 16, 16)  # one 16^3 planner window
    runs = _runs(occ[nx // 2, ny // 2, :])
    assert runs[0][0] == 0 and len(runs) == 2  # seat from the ground, then the roof
    seat_top = runs[0][1]
    assert 4 <= seat_top <= 8
    space = ~occ[2 : nx - 2, 6:ny, seat_top : nz - 2]
    assert space.sum() >= 0.9 * space.size  # room to sit above the seat
    assert occ[0, :, :].all() and occ[nx - 1, :, :].all()  # full sides
    assert occ[:, 0, :].all()  # full back
    assert occ[:, :, nz - 1].all()  # covered
    assert not occ[2 : nx - 2, ny - 1, : nz - 2].any()  # open at the front


@pytest.mark.parametrize("name", ["simple-bench", "enclosed-bench", "arche"])
def test_stl_round_trip_keeps_the_grid(name: str) -> None:
    direct = voxelise(structure_mesh(name))
    stl = handle_structure_mesh(StructureMeshRequest(name=name)).mesh
    reloaded = voxelise(prepare(load_mesh(stl, "stl")).mesh)
    assert reloaded.shape == direct.shape
    assert np.array_equal(reloaded.cells, direct.cells)


@pytest.mark.parametrize("name", list(SHAPES))
def test_generalisation_shapes_voxelise_to_exactly_their_cells(name: str) -> None:
    """The §6.3 shapes are structures too (``latticetwin evolve gen-tower``): painted cells,
    so the voxeliser gives them back exactly, moved to start at the origin."""
    cells = SHAPES[name].cells
    result = voxelise(prepare(structure_mesh(name)).mesh)
    got = {tuple(c) for c in np.asarray(result.cells).tolist()}
    assert got == {tuple(c) for c in (cells - cells.min(axis=0)).tolist()}
    assert get_spec(name).voxels_table == len(cells)
    assert name not in structure_names()  # Table D.3 stays its fourteen rows
