"""Detect, probe, grow, build (§3.4.2) with the real planner and force balance in this process."""

from __future__ import annotations

import numpy as np
import pytest

from proto.lattice import PITCH_M
from proto.messages import VoxelGrid
from proto.planner import PatchBox, PatchesRequest, PlanReply, PlanRequest
from services.evolver.evolve import ProbeRole, built_cells, evolve_target, guided_growth
from services.planner.handlers import handle_patches, handle_plan
from services.voxeliser.generalisation import SHAPES, box
from tests.services.planner.test_plan import InlineExecutor, physics


def _grid(cells: np.ndarray) -> VoxelGrid:
    return VoxelGrid(
        origin_m=(0.0, 0.0, 0.0),
        pitch_m=PITCH_M,
        shape=tuple(int(v) + 1 for v in cells.max(axis=0)),
        cells=np.unique(cells, axis=0).astype(np.int32),
    )


class Planner:
    """The planner's own handlers, search strategy, every prefix certified; records calls."""

    def __init__(self) -> None:
        self.calls: list[tuple[ProbeRole, int, int]] = []

    def plan(self, required: np.ndarray, scaffold: np.ndarray, role: ProbeRole) -> PlanReply:
        self.calls.append((role, len(required), len(scaffold)))
        request = PlanRequest(
            target=_grid(required),
            strategy="search",
            scaffold=scaffold.astype(np.int32) if len(scaffold) else None,
        )
        return handle_plan(request, lambda *_a: None, physics, InlineExecutor(), None)

    def patches(self, cells: np.ndarray) -> list[PatchBox]:
        return list(handle_patches(PatchesRequest(target=_grid(cells))).patches)


def test_a_buildable_target_goes_to_the_planner_unchanged() -> None:
    planner = Planner()
    cells = SHAPES["gen-control"].cells
    out = evolve_target(cells, planner.plan, planner.patches)
    assert out.outcome == "as_is" and not out.growth and len(out.scaffold) == 0
    assert np.array_equal(out.required, np.unique(cells, axis=0))
    assert [role for role, _r, _s in planner.calls] == ["probe", "build"]
    assert out.coverage == 1.0 and out.used == len(cells)


@pytest.mark.parametrize("name", ["gen-odd-deck-5x7", "gen-tower", "gen-portal-short-leg"])
def test_an_unbuildable_target_is_grown_then_built_covering_the_original(name: str) -> None:
    planner = Planner()
    cells = SHAPES[name].cells
    out = evolve_target(cells, planner.plan, planner.patches, reuse_probe=True)
    assert out.outcome == "grown"
    assert not out.probes[0].builds and out.probes[-1].builds
    assert out.coverage == 1.0 and out.plan.buildable and out.plan.unstable_voxels == 0
    original = {tuple(c) for c in cells.tolist()}
    offered = {tuple(c) for c in out.scaffold.tolist()}
    assert not offered & original  # growth is scaffold, never required
    filled = built_cells(out.plan)
    assert original <= filled <= original | offered
    assert len(cells) < out.used <= len(cells) + len(out.scaffold)
    assert out.detect_grow_s < 1.0


def test_growth_is_reported_per_patch_of_the_planners_grid() -> None:
    """Two shapes side by side, 20 cells apart: two patches, each grown in its own window."""
    deck = SHAPES["gen-odd-deck-5x7"].cells
    cells = np.concatenate([deck, deck + np.array([20, 0, 0])])
    planner = Planner()
    out = evolve_target(cells, planner.plan, planner.patches, reuse_probe=True)
    assert [p[2] for p in out.patch_growth] == [35, 35]
    assert all(p[3] > 0 for p in out.patch_growth)
    assert {g.patch_id for g in out.growth} == {0, 1}
    assert out.coverage == 1.0


def test_an_untileable_target_with_no_room_reports_stuck_without_looping() -> None:
    """A 3x3 slab: growth pads it, but the probe is capped so that it finds nothing."""
    calls: list[int] = []

    def never(required: np.ndarray, scaffold: np.ndarray, role: ProbeRole) -> PlanReply:
        calls.append(len(scaffold))
        reply = Planner().plan(required, np.zeros((0, 3), dtype=np.int64), role)
        return reply  # the growth is never offered: every probe dead-ends

    cells = box(0, 0, 0, 3, 3, 1)
    out = evolve_target(cells, never, Planner().patches, grow_rounds=3)
    assert out.outcome == "stuck" and out.coverage < 1.0
    assert len(calls) <= 1 + 3 + 1  # first probe, at most one per round, the final build


def test_guided_growth_supports_and_widens_what_the_probe_left() -> None:
    shape = {(x, y, 0) for x in range(4) for y in range(2)} | {(1, 0, 2)}
    add, reason = guided_growth({(1, 0, 2)}, shape)
    assert (1, 0, 1) in add  # the empty cell under it, down to the slab
    window = {(1, 0, 2), (2, 0, 2), (1, 1, 2), (2, 1, 2)} | {(0, 0, 2), (0, 1, 2)}
    assert len(add & window) == 3  # the missing three of one 2x2 window around it
    assert all(c not in shape for c in add) and "uncovered" in reason
