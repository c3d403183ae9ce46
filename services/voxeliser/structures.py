"""The fourteen benchmark structures of Table D.3, generated as triangle meshes.

Table D.3 lists each structure's name, its voxel count at 75 mm and its role in the design
document, but not its geometry; the shapes here are reconstructions from the names, the
captions and Chapter 6 (the cantilever is a column with a deck grown outward, the arche two
solid piers and an arch, the covered shelter and the archway two "walls" of near-identical
size, the enclosed bench the largest target that fits one 16^3 planner window, and so on).
Each is sized so that the project's voxeliser gives the table's count to within a few
percent, and drawn for a lattice that the planner tiles with 2x2, 2x3 and 2x4 blocks: walls,
legs and decks are two or more cells thick, spans are even, every layer holds an even number
of cells, and every part stands on the ground except a cantilever's intended overhang.

Meshes are in metres, Z up, with the bounding box's minimum corner at the origin and the
ground at z = 0. Each mesh is a set of closed, outward-wound pieces (``structure_pieces``)
that touch along faces but never overlap in volume, so that ray parity and winding numbers
both read the union correctly. Box-like parts are boxes on cell boundaries; curved parts
(arches, vaults, wheels, bends) and sloped roofs are elevations extruded along y, see
:mod:`services.voxeliser.shapes`. All dimensions below are in cells of ``PITCH_M``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import cache
from typing import Final

import numpy as np
from numpy.typing import NDArray

from proto.lattice import PITCH_M
from services.voxeliser.errors import UnknownStructureError
from services.voxeliser.generalisation import GENERALISATION_SPECS, SHAPES, shape_pieces
from services.voxeliser.mesh import TriangleMesh
from services.voxeliser.shapes import (
    CellMesh,
    arc,
    arc_segments,
    band,
    disc,
    grid_pieces,
    half_ring,
    merge,
    over_arc,
    prism_xz,
    under_arc,
)
from services.voxeliser.spec import StructureSpec

STRUCTURES: Final[tuple[StructureSpec, ...]] = (
    StructureSpec(
        "cantilever-half",
        "Cantilever, half",
        96,
        "the headline dead-end and repair case",
        "a 2x4 column six courses tall carrying a two-course 6x4 deck that overhangs four "
        "cells to one side; 6 x 4 x 8 cells",
    ),
    StructureSpec(
        "cantilever-deck",
        "Cantilever, deck",
        100,
        "second repair case",
        "a squat 2x5 wall four courses tall under a broad two-course 6x5 deck overhanging "
        "four cells to one side; 6 x 5 x 6 cells",
    ),
    StructureSpec(
        "simple-bench",
        "Simple bench",
        192,
        "smallest full benchmark",
        "a two-course 16x4 seat on two 2x4 legs four courses tall, open underneath; "
        "16 x 4 x 6 cells",
    ),
    StructureSpec(
        "voxel-cart",
        "Voxel cart",
        808,
        "the four-robot fleet case",
        "an open 18x10 tray (two-course floor, three-course rim) on two axles with four "
        "round wheels of radius 2; 18 x 14 x 8 cells",
    ),
    StructureSpec(
        "single-layer",
        "Single layer",
        864,
        "flat-tiling reference",
        "one flat 24x36 course on the ground; 24 x 36 x 1 cells",
    ),
    StructureSpec(
        "c-pod",
        "C-pod",
        1324,
        "",
        "a two-cell-thick C in elevation (floor, rounded lower bend, back, cantilevered "
        "roof) open to +x, extruded 20 cells deep; 16 x 20 x 12 cells",
    ),
    StructureSpec(
        "covered-shelter",
        "Covered shelter",
        1568,
        "holds the one stubborn patch",
        "a 24-long back wall with two short wing walls under a two-course roof whose canopy "
        "overhangs six cells beyond them; 24 x 14 x 14 cells",
    ),
    StructureSpec(
        "archway",
        "Archway",
        1728,
        "near-identical size, an order of magnitude cheaper",
        "a 24x24 wall, four cells thick, pierced by a round-headed opening 12 wide springing "
        "at 8; 24 x 4 x 24 cells",
    ),
    StructureSpec(
        "tiny-house-v2",
        "Tiny house v2",
        2126,
        "",
        "a 16x18 house, walls two thick and ten courses with a door and five windows, under "
        "a semicircular barrel-vault crown with closed ends; 16 x 18 x 18 cells",
    ),
    StructureSpec(
        "tiny-house-v1",
        "Tiny house v1",
        2372,
        "twelve easy patches",
        "a 16x20 house, walls two thick and 14 courses with a door and five windows, under "
        "a two-course 1:2 gable roof with closed gables and end eaves; 16 x 24 x 18 cells",
    ),
    StructureSpec(
        "enclosed-bench",
        "Enclosed bench",
        2992,
        "largest single-window benchmark",
        "a boxed bench seat with backrest, enclosed by a thick back, two full-height sides "
        "and a roof, open at the front; 16 x 16 x 16 cells",
    ),
    StructureSpec(
        "small-bridge",
        "Small bridge",
        6240,
        "",
        "a 14-wide, four-course deck with parapets spanning 32 cells between two solid "
        "8-long abutments, its soffit a segmental arch; 48 x 14 x 17 cells",
    ),
    StructureSpec(
        "arche",
        "Arche",
        6540,
        "patch-wise evolution case",
        "two solid 8x10 piers sixteen tall carrying a semicircular arch ring eight thick "
        "(radii 12 to 20); 40 x 10 x 36 cells",
    ),
    StructureSpec(
        "bhutan-house",
        "Bhutan house",
        9808,
        "largest target attempted",
        "a two-storey 32x24 house with floors, door, windows and a projecting rabsel bay, "
        "an open attic on posts and a shallow gable roof with deep eaves; 40 x 32 x 34 cells",
    ),
)
"""Table D.3, in the table's order."""

_BY_NAME: Final[dict[str, StructureSpec]] = {
    s.name: s for s in (*STRUCTURES, *GENERALISATION_SPECS)
}


def structure_names() -> list[str]:
    """The structures' ids in Table D.3 order."""
    return [s.name for s in STRUCTURES]


def get_spec(name: str) -> StructureSpec:
    """The Table D.3 row for ``name``; raises UnknownStructureError (field "structure")."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise UnknownStructureError(
            f"unknown structure {name!r}; Table D.3 lists {', '.join(structure_names())}; "
            f"the generalisation shapes of §6.3 are {', '.join(SHAPES)}",
            field="structure",
        ) from None


def structure_mesh(name: str) -> TriangleMesh:
    """The structure as one triangle mesh in metres (its pieces concatenated, not merged).

    Bounding-box minimum at the origin, Z up, ground at z = 0. Raises UnknownStructureError.
    """
    return _to_metres(merge(_cell_pieces(name)))


def structure_pieces(name: str) -> tuple[TriangleMesh, ...]:
    """The closed pieces ``structure_mesh`` concatenates, each in metres, same frame.

    Pieces touch along faces and never overlap in volume. Raises UnknownStructureError.
    """
    return tuple(_to_metres(p) for p in _cell_pieces(name))


def _to_metres(mesh: CellMesh) -> TriangleMesh:
    return TriangleMesh(
        vertices_m=np.asarray(mesh.vertices * PITCH_M, dtype=np.float64),
        faces=np.array(mesh.faces, dtype=np.int64),
    )


@cache
def _cell_pieces(name: str) -> tuple[CellMesh, ...]:
    """The structure's pieces in cell units, moved so that the bounding box starts at 0."""
    get_spec(name)
    pieces = shape_pieces(name) if name in SHAPES else _BUILDERS[name]()
    low = np.min([p.vertices.min(axis=0) for p in pieces], axis=0)
    if not np.array_equal(low, np.round(low)):
        raise ValueError(f"{name}: the bounding box does not start on a cell boundary: {low}")
    return tuple(p.translated(-low) for p in pieces)


# -- helpers ---------------------------------------------------------------------------------


def _grid(nx: int, ny: int, nz: int) -> NDArray[np.bool_]:
    return np.zeros((nx, ny, nz), dtype=np.bool_)


def _wall_ring(occ: NDArray[np.bool_], x: int, y: int, z0: int, z1: int, t: int) -> None:
    """Paint a rectangular ring of walls t thick, outer x by y from (0, 0), courses z0..z1."""
    occ[0:x, 0:y, z0:z1] = True
    occ[t : x - t, t : y - t, z0:z1] = False


# -- the structures --------------------------------------------------------------------------


def _cantilever_half() -> list[CellMesh]:
    """Column and one-sided deck: the headline dead-end case (Figures 3.14a, 3.16b, 5.12).

    A 2x4 column, 6 courses, rises first; the deck, 6x4 and two courses thick, then extends
    four cells beyond it with nothing underneath. 48 + 48 = 96 cells, Table D.3's count
    exactly. The deck is two courses so that every layer can be tiled by 2xN blocks; its
    first course is still a one-course cantilever during the build, the dead end.
    """
    occ = _grid(6, 4, 8)
    occ[0:2, :, 0:6] = True
    occ[0:6, :, 6:8] = True
    return grid_pieces(occ)


def _cantilever_deck() -> list[CellMesh]:
    """A broad deck on a short wall: the second repair case.

    Squatter and wider than the half cantilever: a 2x5 wall four courses tall under a 6x5
    two-course deck overhanging four cells. 40 + 60 = 100 cells, exactly. Five cells wide is
    odd, but every layer holds an even count and 2x5 tiles as 2x2 + 2x3.
    """
    occ = _grid(6, 5, 6)
    occ[0:2, :, 0:4] = True
    occ[0:6, :, 4:6] = True
    return grid_pieces(occ)


def _simple_bench() -> list[CellMesh]:
    """The smallest full benchmark: a seat on two legs (Figure 3.8a).

    Seat 16x4 (1.2 m x 0.3 m), two courses; legs 2x4 at both ends, four courses, so the seat
    top is at 45 cm and the 12-cell gap under it is open. 128 + 2 * 32 = 192, exactly.
    """
    occ = _grid(16, 4, 6)
    occ[0:2, :, 0:4] = True
    occ[14:16, :, 0:4] = True
    occ[:, :, 4:6] = True
    return grid_pieces(occ)


def _voxel_cart() -> list[CellMesh]:
    """A cart: open tray on two axles and four wheels (the four-robot fleet case).

    Tray 18x10: floor two courses (z 3-5), rim two thick and three courses high (z 5-8).
    Axles 2x2 under the floor at x 2-4 and 14-16 join wheel pairs outboard of the tray; each
    wheel is a disc of radius 2 cells, two thick, touching the ground at one line (12 cells
    per slice). 360 + 288 + 80 + 96 = 824 cells against the table's 808 (+2 %).
    """
    occ = _grid(18, 14, 8)
    occ[0:18, 2:12, 3:5] = True
    occ[0:18, 2:12, 5:8] = True
    occ[2:16, 4:10, 5:8] = False
    occ[2:4, 2:12, 1:3] = True
    occ[14:16, 2:12, 1:3] = True
    pieces = grid_pieces(occ)
    wheel_cx, wheel_r = (3.0, 15.0), 2.0
    for cx in wheel_cx:
        wheel = disc(cx, wheel_r, wheel_r)
        pieces.append(prism_xz(wheel, 0.0, 2.0))
        pieces.append(prism_xz(wheel, 12.0, 14.0))
    return pieces


def _single_layer() -> list[CellMesh]:
    """The flat-tiling reference: one course of 24x36 = 864 cells, exactly."""
    return grid_pieces(np.ones((24, 36, 1), dtype=np.bool_))


def _c_pod() -> list[CellMesh]:
    """A pod whose elevation is a C: floor, back, roof, open to +x.

    Shell two cells thick; the back turns into the floor through a quarter ring of outer
    radius 4 (inner 2), and meets the roof in a square corner, so the roof cantilevers 10
    cells from the back wall's top and the planner corbels it out with staggers hung from the
    course behind (a longer roof fails the force balance at T_snap = 40 N). 16 long with a
    porch in front, 12 high (60 cm clear inside), roof 10 long, extruded 20 deep: 66 cells a
    slice, 1320 against the table's 1324 (-0.3 %).
    """
    t, r, h, length, roof, depth = 2, 4, 12, 16, 10, 20
    occ = _grid(length, depth, h)
    occ[r:length, :, 0:t] = True  # floor
    occ[0:roof, :, h - t : h] = True  # roof
    occ[0:t, :, r : h - t] = True  # back
    pieces = grid_pieces(occ)
    n = arc_segments(r, 90.0)
    bend = band(arc(r, r, r - t, 180.0, 270.0, n), arc(r, r, r, 180.0, 270.0, n))
    pieces.append(prism_xz(bend, 0.0, float(depth)))
    return pieces


def _covered_shelter() -> list[CellMesh]:
    """A bus-stop shelter: back wall, two wing walls and a deep two-course canopy roof.

    Back wall 24 long, 2 thick, 12 courses (90 cm); wing walls 2 thick reaching 6 cells
    forward; the roof covers 24x14, so it cantilevers 6 cells beyond the wings, the overhang
    that makes this the hardest target for supports (Figure 3.9b). 576 + 288 + 672 = 1536
    against the table's 1568 (-2 %).
    """
    occ = _grid(24, 14, 14)
    occ[:, 0:2, 0:12] = True
    occ[0:2, 2:8, 0:12] = True
    occ[22:24, 2:8, 0:12] = True
    occ[:, :, 12:14] = True
    return grid_pieces(occ)


def _archway() -> list[CellMesh]:
    """A wall pierced by a round-headed arch: the other "wall" of Figure 6.5.

    24 wide, 24 tall, 4 thick. The opening is 12 wide with vertical jambs to 8 courses and a
    semicircular head of radius 6 (crown at 14, 10 courses of wall above). 424 cells per
    slice, so 1696 against the table's 1728 (-1.9 %).
    """
    w, h, depth, half, spring = 24, 24, 4, 6, 8
    cx, z_top = w // 2, spring + half + 2
    occ = np.ones((w, depth, h), dtype=np.bool_)
    occ[cx - half : cx + half, :, 0:z_top] = False
    pieces = grid_pieces(occ)
    pieces.append(prism_xz(over_arc(cx, spring, half, z_top), 0.0, float(depth)))
    return pieces


def _house_walls(
    x: int, y: int, h: int, door_x: tuple[int, int], door_h: int, nz: int
) -> NDArray[np.bool_]:
    """Ring walls two thick with a door in the front (y = 0) wall and windows in the others.

    Windows are 4 wide and 4 tall with the sill at course 4; two in each long side, one in
    the back. Returns the painted grid, nz courses tall.
    """
    occ = _grid(x, y, nz)
    _wall_ring(occ, x, y, 0, h, 2)
    occ[door_x[0] : door_x[1], 0:2, 0:door_h] = False
    sill, head = 4, 8
    for y0 in (y // 2 - 6, y // 2 + 2):
        occ[0:2, y0 : y0 + 4, sill:head] = False
        occ[x - 2 : x, y0 : y0 + 4, sill:head] = False
    occ[x // 2 - 2 : x // 2 + 2, y - 2 : y, sill:head] = False
    return occ


def _tiny_house_v2() -> list[CellMesh]:
    """The Fab 26 tiny house with its crown profile (Figure 5.10): walls under a barrel vault.

    Walls 16x18, two thick, 10 courses (75 cm), with a 4x8 door and five 4x4 windows. The
    crown is a semicircular vault of outer radius 8 and inner 6 springing from the long
    walls' tops, its ends closed by half-disc walls two thick. The second version is the
    smaller one in Table D.3, so it is two cells shorter and four courses lower than v1:
    2064 cells against the table's 2126 (-3 %).
    """
    x, y, h = 16, 18, 10
    pieces = grid_pieces(_house_walls(x, y, h, (6, 10), 8, h))
    cx, r_out = x / 2, x / 2
    pieces.append(prism_xz(half_ring(cx, h, r_out - 2, r_out), 0.0, float(y)))
    end = under_arc(cx, h, r_out - 2)
    pieces.append(prism_xz(end, 0.0, 2.0))
    pieces.append(prism_xz(end, float(y - 2), float(y)))
    return pieces


def _tiny_house_v1() -> list[CellMesh]:
    """The first tiny house: walls, door and windows under a gable roof.

    Walls 16x20, two thick, 14 courses (1.05 m), 4x8 door and five 4x4 windows. The roof is
    a two-cell-thick chevron at slope 1:2, flat for 3 cells over each wall top so that every
    course of it is an even number of cells wide (a 3-wide course over the eaves has no block
    that can hang it), rising 2 to a flat ridge 2 cells wide, running 2 cells past both gable
    walls; the gables are closed two thick. 2384 cells against the table's 2372 (+0.5 %).
    """
    x, y, h = 16, 20, 14
    pieces = grid_pieces(_house_walls(x, y, h, (6, 10), 8, h), offset=(0, 2, 0))
    flat, rise = 3.0, 2.0
    run = 2.0 * rise
    soffit = [
        (0.0, h),
        (flat, h),
        (flat + run, h + rise),
        (x - flat - run, h + rise),
        (x - flat, h),
        (float(x), h),
    ]
    roof = band(soffit, [(px, pz + 2) for px, pz in soffit])
    pieces.append(prism_xz(roof, 0.0, float(y + 4)))
    gable = band([(flat, h), (flat + run, h), (x - flat - run, h), (x - flat, h)], soffit[1:5])
    pieces.append(prism_xz(gable, 2.0, 4.0))
    pieces.append(prism_xz(gable, float(y), float(y + 2)))
    return pieces


def _enclosed_bench() -> list[CellMesh]:
    """A bench enclosed by back, sides and roof: the largest single-window target.

    Fits one 16^3 planner window exactly. Back wall 16x4, 16 tall; side walls 2 thick, full
    height and depth; roof 12x12, two courses; the seat is a boxed 12x10 block six courses
    tall (45 cm) with a 12x2 backrest eight courses above it. 1024 + 768 + 288 + 720 + 192 =
    2992 cells, exactly.
    """
    occ = _grid(16, 16, 16)
    occ[:, 0:4, :] = True  # back
    occ[0:2, 4:16, :] = True  # sides
    occ[14:16, 4:16, :] = True
    occ[2:14, 4:16, 14:16] = True  # roof
    occ[2:14, 4:14, 0:6] = True  # seat
    occ[2:14, 4:6, 6:14] = True  # backrest
    return grid_pieces(occ)


def _small_bridge() -> list[CellMesh]:
    """A deck bridge: a clear 32-cell span between two solid abutments.

    Abutments 8x14, 14 courses, at both ends; the deck spans between them 4 courses thick
    (soffit at 10) and carries parapets 2 thick and 3 high along both edges over the whole
    48-cell length (3.6 m). Under the deck a segmental arch (rise 3, springing at 6) thickens
    the haunches, so the clear height is 6 at the abutments and 9 at mid-span. 6372 cells
    against the table's 6240 (+2 %).
    """
    length, width, abut, deck_lo, deck_hi, rail = 48, 14, 8, 10, 14, 3
    occ = _grid(length, width, deck_hi + rail)
    occ[0:abut, :, 0:deck_hi] = True
    occ[length - abut : length, :, 0:deck_hi] = True
    occ[abut : length - abut, :, deck_lo:deck_hi] = True
    occ[:, 0:2, deck_hi : deck_hi + rail] = True
    occ[:, width - 2 : width, deck_hi : deck_hi + rail] = True
    pieces = grid_pieces(occ)
    spring, crown = 6.0, 9.0
    half_span, rise = (length - 2 * abut) / 2, crown - spring
    radius = (half_span**2 + rise**2) / (2 * rise)
    cx, cz = length / 2, crown - radius
    sweep = math.degrees(math.asin(half_span / radius))
    curve = arc(cx, cz, radius, 90.0 + sweep, 90.0 - sweep, arc_segments(radius, 2 * sweep))
    pieces.append(prism_xz(band(curve, [(px, deck_lo) for px, _ in curve]), 0.0, float(width)))
    return pieces


def _arche() -> list[CellMesh]:
    """Two solid piers and a semicircular arch: the patch-wise evolution case (Figure 6.7).

    40 wide (3 m), 10 deep. Piers 8x10, 16 courses; the ring, 8 thick (radii 12 and 20),
    springs from their full tops, so the crown is at 36 (2.7 m) over a 24-cell clear span.
    2 * 1280 + 4080 = 6640 cells against the table's 6540 (+1.5 %).
    """
    w, depth, pier, spring = 40, 10, 8, 16
    occ = _grid(w, depth, spring)
    occ[0:pier, :, :] = True
    occ[w - pier : w, :, :] = True
    pieces = grid_pieces(occ)
    pieces.append(prism_xz(half_ring(w / 2, spring, w / 2 - pier, w / 2), 0.0, float(depth)))
    return pieces


def _bhutan_house() -> list[CellMesh]:
    """A two-storey Bhutanese house: the largest target attempted.

    Footprint 32x24 (2.4 m x 1.8 m) with walls two thick. Ground storey 11 courses with a
    4x8 door and small 2x2 windows; a two-course floor; upper storey 10 courses with 4x4
    windows and a rabsel, a 16-wide bay projecting 2 cells from the front wall (a cantilever)
    with its own windows; a two-course ceiling; an open attic four courses tall on six 2x2
    posts; and a shallow gable roof (slope 1:4, two courses, the vernacular's low pitch) with
    4-cell eaves on every side. 9936 cells against the table's 9808 (+1.3 %). Built in a
    frame whose walls start at (4, 4) so that the eaves start at 0.
    """
    x, y, e = 32, 24, 4
    g_top, f_top, u_top, c_top, roof_z = 11, 13, 23, 25, 29
    occ = _grid(x, y + 2, roof_z)  # y index 2 is the front wall's outer face
    walls = occ[:, 2:, :]
    _wall_ring(walls, x, y, 0, g_top, 2)
    walls[:, :, g_top:f_top] = True
    _wall_ring(walls, x, y, f_top, u_top, 2)
    walls[:, :, u_top:c_top] = True
    walls[14:18, 0:2, 0:8] = False  # door
    for wx in (4, 8, 22, 26):
        walls[wx : wx + 2, 0:2, 4:6] = False
        walls[wx : wx + 2, y - 2 : y, 4:6] = False
    for wy in (6, 16):
        walls[0:2, wy : wy + 2, 4:6] = False
        walls[x - 2 : x, wy : wy + 2, 4:6] = False
        walls[0:2, wy : wy + 4, f_top + 3 : f_top + 7] = False
        walls[x - 2 : x, wy : wy + 4, f_top + 3 : f_top + 7] = False
    for wx in (4, 24):
        walls[wx : wx + 4, y - 2 : y, f_top + 3 : f_top + 7] = False
    occ[8:24, 0:2, f_top:u_top] = True  # rabsel, cantilevered from the front wall
    for wx in (10, 18):
        occ[wx : wx + 4, 0:4, f_top + 3 : f_top + 7] = False
    for px in (0, x - 2):
        for py in (0, y // 2 - 1, y - 2):
            walls[px : px + 2, py : py + 2, c_top:roof_z] = True
    pieces = grid_pieces(occ, offset=(e, e - 2, 0))
    mid = e + x / 2
    soffit = [
        (0.0, roof_z),
        (2.0 * e, roof_z),
        (mid, roof_z + (mid - 2 * e) / 4),
        (x + 0.0, roof_z),
        (x + 2.0 * e, roof_z),
    ]
    roof = band(soffit, [(px, pz + 2) for px, pz in soffit])
    pieces.append(prism_xz(roof, 0.0, float(y + 2 * e)))
    return pieces


_BUILDERS: Final[dict[str, Callable[[], list[CellMesh]]]] = {
    "cantilever-half": _cantilever_half,
    "cantilever-deck": _cantilever_deck,
    "simple-bench": _simple_bench,
    "voxel-cart": _voxel_cart,
    "single-layer": _single_layer,
    "c-pod": _c_pod,
    "covered-shelter": _covered_shelter,
    "archway": _archway,
    "tiny-house-v2": _tiny_house_v2,
    "tiny-house-v1": _tiny_house_v1,
    "enclosed-bench": _enclosed_bench,
    "small-bridge": _small_bridge,
    "arche": _arche,
    "bhutan-house": _bhutan_house,
}
