"""Skin panels in the twin (§5.2.3): a panel's plate occupies volume the robots walk and reach
across, so the world sees it as an obstacle nothing stands on, and a clad build walks around
every panel from the moment it is set."""

from __future__ import annotations

import numpy as np
import pytest

from proto.messages import BlockPlacement
from proto.skins import Panel, SkinLayout
from proto.twin import BuildRequest
from services.planner.skins import skin_layout
from services.twin.build import BuildSettings, body_slabs, build_structure, panel_slabs
from services.twin.handlers import BadTwinRequestError, handle_build
from services.twin.stagger import cells_of
from services.twin.stance import legal_stance
from services.twin.world import Foot, Stance, World


def _row(n: int) -> list[BlockPlacement]:
    """n 2x2 blocks in a row along +x, one course on the ground."""
    return [
        BlockPlacement(block="2x2", yaw_quarter_turns=0, anchor=(2 * a, 0, 0)) for a in range(n)
    ]


def test_a_blocked_slab_obstructs_and_carries_nothing() -> None:
    # Heading +y, each foot's stripe along x: one stance on the ground beside the wall's -y
    # face, one on its top.
    ground = Stance((Foot(1, -1, 0, 1), Foot(1, -3, 0, 1)), 1, 0)
    on_top = Stance((Foot(1, 0, 2, 1), Foot(1, 1, 2, 1)), 1, 0)
    wall = World.from_cells([(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)])
    plate = Panel(module="2x1", face="-y", cells=[(0, 0, 0), (1, 0, 0)])
    slabs = panel_slabs(plate)
    assert slabs == {(i, -1, s) for i in (0, 1) for s in (0, 1)}
    clad = wall.with_slabs(blocked=slabs)
    assert legal_stance(wall, ground) and not legal_stance(clad, ground)
    assert legal_stance(clad, on_top)  # the plate lies below the sole there
    # A blocked slab is no floor: the same slabs solid carry a foot, blocked they do not.
    over = Foot(1, -1, 2, 1).stripe()
    assert World(frozenset(slabs)).stripe_legal(over, 2)
    assert not World(frozenset(), frozenset(slabs)).stripe_legal(over, 2)
    assert World(frozenset(), frozenset(slabs)).surfaces_half(0, -1) == ()


def test_a_clad_build_walks_around_every_panel_it_has_set() -> None:
    blocks = _row(3)
    cells = np.array([c for b in blocks for c in cells_of(b)])
    layout = skin_layout(cells, ("+x", "-x", "+y", "-y"), (), blocks)
    settings = BuildSettings(climb_column=False)  # stock on the ground: the robot walks beside
    bare = build_structure(blocks, 1, settings)
    clad = build_structure(blocks, 1, settings, skin=layout)
    assert clad.placements_done == bare.placements_done == len(blocks)
    set_at = dict(clad.panels_set)
    assert len(set_at) + len(clad.panels_late) == len(layout.panels)
    assert any(t < clad.sim_time_s for t in set_at.values())  # set during the build, not after

    def inside_panels(events: tuple) -> int:  # type: ignore[type-arg]
        return sum(
            1
            for e in events
            for p, t in set_at.items()
            if t <= e.time_s and body_slabs(e.stance) & panel_slabs(layout.panels[p])
        )

    assert inside_panels(bare.events) > 0  # unclad, the robot walks where the panels go
    assert inside_panels(clad.events) == 0  # clad, never once a panel is up
    assert clad.total_moves > bare.total_moves  # the way round is longer


def test_a_top_skin_goes_on_after_the_last_block() -> None:
    blocks = _row(2)
    top = Panel(module="2x2", face="+z", cells=[(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)])
    result = build_structure(blocks, 1, skin=SkinLayout(panels=[top]))
    assert result.panels_set == ((0, result.sim_time_s),)


def test_the_build_job_refuses_a_panel_off_the_structure() -> None:
    off = Panel(module="2x1", face="-y", cells=[(5, 0, 0), (6, 0, 0)])
    request = BuildRequest(blocks=_row(1), skin=SkinLayout(panels=[off]))
    with pytest.raises(BadTwinRequestError, match="covers cells no block fills"):
        handle_build(request, lambda *_: None)
    buried = Panel(module="2x1", face="+x", cells=[(0, 0, 0), (0, 1, 0)])
    request = BuildRequest(blocks=_row(2), skin=SkinLayout(panels=[buried]))
    with pytest.raises(BadTwinRequestError, match="inside the structure"):
        handle_build(request, lambda *_: None)


def test_the_build_job_reports_when_each_panel_went_in() -> None:
    blocks = _row(3)
    cells = np.array([c for b in blocks for c in cells_of(b)])
    layout = skin_layout(cells, ("+y", "-y"), (), blocks)
    reply = handle_build(BuildRequest(blocks=blocks, skin=layout), lambda *_: None)
    assert len(reply.panels_set_s) == len(layout.panels)
    assert all(0.0 <= t <= reply.sim_time_s for t in reply.panels_set_s if t >= 0)
    assert sum(t < 0 for t in reply.panels_set_s) == len(reply.panels_late)
