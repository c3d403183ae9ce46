"""Skin panels (§5.2.3): the layout over exposed faces, its loads on the force balance, and its
place in a build order."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from proto.lattice import PITCH_M
from proto.messages import BlockPlacement
from proto.skins import (
    PANEL_AREAL_MASS_KG_M2,
    WALL_FACES,
    Panel,
    boxes_overlap,
    panel_box_m,
    panel_weight_n,
    volume_cells,
)
from proto.stability import AnalyseRequest, BlockCells, SolveSettings, StructureInput
from services.planner.skins import (
    exposed_faces,
    order_problems,
    order_with_skin,
    panel_loads,
    skin_layout,
)
from services.stability.examples import cantilever
from services.stability.handlers import handle_analyse


def _box(nx: int, ny: int, nz: int) -> np.ndarray:
    return np.array(list(itertools.product(range(nx), range(ny), range(nz))), dtype=np.int64)


def _covered(panels: list[Panel]) -> set[tuple[tuple[int, int, int], str]]:
    out = set()
    for p in panels:
        for c in p.cells:
            key = ((int(c[0]), int(c[1]), int(c[2])), p.face)
            assert key not in out, f"two panels cover {key}"
            out.add(key)
    return out


def _assert_sound(cells: np.ndarray, panels: list[Panel]) -> None:
    """No plate shares volume with another or with a structure cell."""
    boxes = [panel_box_m(p) for p in panels]
    for a, b in itertools.combinations(range(len(boxes)), 2):
        assert not boxes_overlap(boxes[a], boxes[b]), (panels[a], panels[b])
    occupied = {tuple(c) for c in cells.tolist()}
    for p, box in zip(panels, boxes, strict=True):
        assert not any(tuple(c) in occupied for c in volume_cells(p).tolist()), p
        for c in occupied:
            cell_box = (np.asarray(c) * PITCH_M, (np.asarray(c) + 1.0) * PITCH_M)
            assert not boxes_overlap(box, cell_box), (p, c)


def test_a_box_is_clad_in_2x2_panels_on_every_wall() -> None:
    cells = _box(4, 2, 4)
    layout = skin_layout(cells)
    assert [p.module for p in layout.panels] == ["2x2"] * 12  # (2 + 2 + 4 + 4) x 4 / 4
    assert layout.bare == {} and layout.openings == 0
    occupied = {tuple(c) for c in cells.tolist()}
    exposed = {(c, f) for f in WALL_FACES for c in exposed_faces(occupied, f)}  # type: ignore[arg-type]
    assert _covered(layout.panels) == exposed
    _assert_sound(cells, layout.panels)


def test_odd_faces_take_2x1_modules_and_a_face_no_module_fits_stays_bare() -> None:
    cells = _box(3, 1, 1)  # a bar: 3 x 1 long faces, 1 x 1 ends
    layout = skin_layout(cells)
    modules = sorted(p.module for p in layout.panels)
    assert modules == ["2x1", "2x1"]  # one on each long face
    assert layout.bare == {
        "+x": [(2, 0, 0)],
        "-x": [(0, 0, 0)],
        "+y": [(2, 0, 0)],
        "-y": [(2, 0, 0)],
    }


def test_openings_stay_open_and_are_counted() -> None:
    cells = _box(4, 1, 2)
    openings = [((1, 0, 0), "-y"), ((2, 0, 0), "-y")]  # a door in the -y wall
    layout = skin_layout(cells, openings=openings)
    covered = _covered(layout.panels)
    assert layout.openings == 2
    assert all(o not in covered for o in [((1, 0, 0), "-y"), ((2, 0, 0), "-y")])
    assert ((0, 0, 0), "-y") in covered and ((1, 0, 1), "-y") in covered


def test_plates_at_a_concave_corner_never_overlap() -> None:
    # an L of towers: the exterior cell (1, 0, k) is beside both (0, 0, k) (+x) and
    # (1, 1, k) (-y), where two plates would meet
    cells = np.array([[i, j, k] for i, j in ((0, 0), (0, 1), (1, 1)) for k in range(4)])
    layout = skin_layout(cells, faces=("+x", "-x", "+y", "-y", "+z"))
    _assert_sound(cells, layout.panels)
    assert len(layout.panels) > 0 and sum(len(v) for v in layout.bare.values()) > 0


def test_panel_loads_carry_exactly_the_panels_weight() -> None:
    layout = skin_layout(_box(4, 2, 4))
    loads = panel_loads(layout)
    assert sum(x.force_n for x in loads) == pytest.approx(12 * panel_weight_n("2x2"))
    assert panel_weight_n("2x2") == pytest.approx(4 * PITCH_M**2 * PANEL_AREAL_MASS_KG_M2 * 9.8)
    assert len({x.cell for x in loads}) == len(loads)  # one load per cell, summed


def test_the_clad_cantilever_carries_its_panels_and_fails_sooner() -> None:
    blocks = cantilever(2)  # a 2x2x2 column and a 4x2 beam overhanging two cells
    cells = np.concatenate([b.cells for b in blocks])
    layout = skin_layout(cells)
    loads = panel_loads(layout)
    weight_n = sum(x.force_n for x in loads)
    structure = StructureInput(
        blocks=[BlockCells(block_id=b.block_id, cells=b.cells) for b in blocks]
    )

    def verdicts(t_snap_n: float, clad: bool) -> dict[str, object]:
        reply = handle_analyse(
            AnalyseRequest(
                structure=structure,
                loads=loads if clad else [],
                settings=SolveSettings(t_snap_n=t_snap_n),
            )
        )
        return {"stable": reply.stable, **{v.block_id: v for v in reply.blocks}}

    bare, clad = verdicts(40.0, False), verdicts(40.0, True)
    # vertical equilibrium: the column takes exactly the panels' weight more
    assert clad["column"].compression_n - bare["column"].compression_n == pytest.approx(  # type: ignore[attr-defined]
        weight_n, rel=1e-6
    )
    bare_t, clad_t = bare["beam"].max_tension_n, clad["beam"].max_tension_n  # type: ignore[attr-defined]
    assert clad_t > 1.3 * bare_t  # the beam's own panels pull on its root snap
    between = (bare_t + clad_t) / 2
    assert verdicts(between, False)["stable"] and not verdicts(between, True)["stable"]


def _course_box(nx: int, ny: int, nz: int) -> list[BlockPlacement]:
    """An nx x ny x nz box of 2x2 blocks (one course tall), built course by course."""
    return [
        BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(i, j, k))
        for k in range(nz)
        for j in range(0, ny, 2)
        for i in range(0, nx, 2)
    ]


def test_every_panel_goes_in_after_its_carriers_and_before_its_stance_is_covered() -> None:
    blocks = _course_box(4, 4, 6)
    cells = _box(4, 4, 6)
    layout = skin_layout(cells, faces=("+x", "-x", "+y", "-y", "+z"))
    order = order_with_skin(blocks, layout)
    assert order.unreachable == ()
    assert sorted(i for kind, i in order.steps if kind == "panel") == list(
        range(len(layout.panels))
    )
    assert order_problems(blocks, layout, order.steps) == []
    # a panel over courses 2-3 waits for course 3, and goes in before course 4
    steps = list(order.steps)
    first = next(i for i, p in enumerate(layout.panels) if p.face == "+x" and p.cells[0][2] == 2)
    at = steps.index(("panel", first))
    done = {i for kind, i in steps[:at] if kind == "block"}
    # four 2x2s a course; the panel's cells (x = 3, y 0-1) are in blocks 9 and 13
    assert layout.panels[first].cells[0][:2] == (3, 0)
    assert {9, 13} <= done and not (set(range(16, 20)) & done)


def test_a_wrong_order_is_caught() -> None:
    blocks = _course_box(2, 2, 4)
    layout = skin_layout(_box(2, 2, 4))
    high = next(i for i, p in enumerate(layout.panels) if min(c[2] for c in p.cells) == 2)
    late = [("block", b) for b in range(len(blocks))] + [("panel", high)]
    early = [("panel", high)] + [("block", b) for b in range(len(blocks))]
    assert order_problems(blocks, layout, late) == []  # the top course: never walled in
    assert "before block" in order_problems(blocks, layout, early)[0]
    taller = _course_box(2, 2, 6)
    wall = skin_layout(_box(2, 2, 6))
    mid = next(i for i, p in enumerate(wall.panels) if min(c[2] for c in p.cells) == 2)
    walled = [("block", b) for b in range(len(taller))] + [("panel", mid)]
    assert any("covered its stance" in p for p in order_problems(taller, wall, walled))


def test_a_panel_with_no_moment_to_go_in_is_reported_unreachable() -> None:
    # 2x2x2 blocks span two courses: a panel over courses 3-4 is carried by the block over
    # courses 4-5, which also covers the stance on course 4
    blocks = [
        BlockPlacement(block="2x2x2", yaw_quarter_turns=0, anchor=(0, 0, k)) for k in (0, 2, 4)
    ]
    layout = skin_layout(_box(2, 2, 6))
    shifted = Panel(module="2x2", face="+x", cells=[(1, 0, 3), (1, 1, 3), (1, 0, 4), (1, 1, 4)])
    odd = layout.model_copy(update={"panels": [*layout.panels, shifted]})
    order = order_with_skin(blocks, odd)
    assert [p for p, _ in order.unreachable] == [len(layout.panels)]
    assert "covers its stance" in order.unreachable[0][1]
    assert order_problems(blocks, layout, order_with_skin(blocks, layout).steps) == []


def test_a_layout_that_knows_the_order_lays_only_placeable_panels() -> None:
    # two-course blocks staggered by one course against the face grid: a 2x2 over courses
    # 1-2 would be carried and covered by the same block, so the layout lays 2x1s instead
    blocks = [BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(0, 0, 0))] + [
        BlockPlacement(block="2x2x2", yaw_quarter_turns=0, anchor=(0, 0, k)) for k in (1, 3)
    ]
    cells = _box(2, 2, 5)
    blind = skin_layout(cells)
    aware = skin_layout(cells, blocks=blocks)
    assert order_with_skin(blocks, blind).unreachable  # the blind layout has stuck panels
    order = order_with_skin(blocks, aware)
    assert order.unreachable == () and order_problems(blocks, aware, order.steps) == []
    assert len(aware.panels) >= len(blind.panels) - 4 and aware.panels
    _assert_sound(cells, aware.panels)
