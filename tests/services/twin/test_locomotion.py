"""The locomotion catalog (§4.3, Table 4.1): counts, names, legality in every facing and parity,
time-reversal of climbs, and the costs that keep §4.4's heuristic a lower bound."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from proto.lattice import HALF_PITCH_M, PITCH_M
from services.twin.locomotion import (
    ACTIONS,
    BY_NAME,
    CATALOG,
    FAMILY_COUNTS,
    NOMINAL_MOVE_S,
    REALIGN_SLACK,
    SWITCH_LEG,
    TURN_COST,
    Action,
    apply_action,
    swing_endpoints_m,
)
from services.twin.stance import Goal, heuristic, legal_stance, successor
from services.twin.world import LEFT, Foot, Stance, World, to_world

BASE_HALF = 4
"""Sole height of the planted foot in the test terrains: two voxels, room to descend."""


def start_stance(action: Action, heading: int, moving: int) -> Stance:
    """The action's canonical entry stance, planted foot at (0, 0) on BASE_HALF."""
    di, dj = to_world(heading, *action.entry_offset_cells)
    planted = Foot(0, 0, BASE_HALF, heading)
    mover = Foot(di, dj, BASE_HALF + (action.entry_split_half or 0), heading)
    feet = (mover, planted) if moving == 0 else (planted, mover)
    return Stance(feet, heading, moving)


def terrain_for(stances: list[Stance]) -> World:
    """Pillars under every stripe of the stances, later stances overriding shared columns."""
    heights: dict[tuple[int, int], int] = {}
    for s in stances:
        for f in s.feet:
            for c in f.stripe():
                heights[c] = f.h
    return World.from_heights(heights)


def test_catalog_matches_table_4_1() -> None:
    assert len(CATALOG) == 61
    counts = Counter(a.family for a in ACTIONS)
    assert counts == FAMILY_COUNTS
    assert [FAMILY_COUNTS[f] for f in FAMILY_COUNTS] == [4, 6, 6, 5, 22, 18, 1]
    assert SWITCH_LEG not in CATALOG and SWITCH_LEG in ACTIONS
    assert len({a.name for a in ACTIONS}) == len(ACTIONS) == len(BY_NAME)
    for name in ("goForward", "forwardHalf", "climbUpFlatStairTall", "sideStepFlatRight"):
        assert name in BY_NAME
    assert all(a.name[0].islower() and "_" not in a.name for a in ACTIONS)
    assert all(a.duration_s == NOMINAL_MOVE_S for a in ACTIONS)


def test_families_keep_their_vocabulary() -> None:
    """Walk is level, climbs rise or drop, side-steps never rise, turns turn (Table 4.1)."""
    for a in CATALOG:
        if a.family == "walk":
            assert a.rise_half == 0 and a.lateral_cells == 0 and a.entry_stance == "flat"
        if a.family == "climbUp":
            assert a.rise_half > 0 and a.turn_quarters == 0
        if a.family == "climbDown":
            assert a.rise_half < 0 and a.turn_quarters == 0
        if a.family == "sideStep":
            assert a.rise_half <= 0 and a.forward_cells == 0 and abs(a.lateral_cells) in (1, 2)
        assert (a.family == "turn") == (a.turn_quarters != 0)
        assert a.flips_parity
    assert BY_NAME["goForward"].cost == 1.0 and BY_NAME["goForward"].forward_cells == 2
    assert min(a.cost for a in CATALOG if a.family == "turn") >= TURN_COST


@pytest.mark.parametrize("heading", range(4))
@pytest.mark.parametrize("moving", (0, 1))
@pytest.mark.parametrize("action", CATALOG, ids=lambda a: a.name)
def test_every_action_is_legal_in_every_facing_and_parity(
    action: Action, heading: int, moving: int
) -> None:
    start = start_stance(action, heading, moving)
    end = apply_action(start, action)
    assert end is not None
    world = terrain_for([start, end])
    assert legal_stance(world, start)
    got = successor(world, start, action)
    assert got == end
    assert legal_stance(world, end)
    assert end.moving == 1 - moving  # parity follows the action
    assert end.heading == (heading + action.turn_quarters) % 4
    landed = end.feet[moving]
    assert landed.h - end.feet[1 - moving].h == action.exit_split_half
    # The same move rotated: the robot-frame displacement is the action's, in every facing.
    di, dj = to_world(heading, action.forward_cells, action.lateral_cells)
    mover = start.feet[moving]
    assert (landed.i - mover.i, landed.j - mover.j, landed.h - mover.h) == (
        di,
        dj,
        action.rise_half,
    )
    if action.entry_split_half == 0 and action.rise_half == 0:  # level: also on a bare floor
        a, b = (Foot(f.i, f.j, 0, f.yaw) for f in start.feet)
        on_floor = Stance((a, b), heading, moving)
        assert successor(World(frozenset()), on_floor, action) is not None


def test_switch_leg_toggles_parity_in_place() -> None:
    start = start_stance(BY_NAME["goForward"], 0, 0)
    assert apply_action(start, SWITCH_LEG) == Stance(start.feet, 0, 1)


def test_wrong_split_is_refused() -> None:
    start = start_stance(BY_NAME["goForward"], 0, 0)
    world = terrain_for([start])
    assert successor(world, start, BY_NAME["climbUpStairFlatHalf"]) is None


def test_swing_is_blocked_by_a_lintel_over_a_dip() -> None:
    crest = BY_NAME["crestDipTall"]
    start = start_stance(crest, 0, 0)
    end = apply_action(start, crest)
    assert end is not None
    world = terrain_for([start, end])
    assert successor(world, start, crest) == end
    # a lintel over the planted foot, above its headroom but inside the arch the swing needs
    lintel = {(0, j, s) for j in (0, 1) for s in (BASE_HALF + 4, BASE_HALF + 5)}
    blocked = World(world.slabs | lintel)
    assert legal_stance(blocked, start)
    assert successor(blocked, start, crest) is None


def reversed_stance(stance: Stance) -> Stance:
    """The same feet seen from the opposite heading, the foot that just landed leading again."""

    def flip(f: Foot) -> Foot:
        lx, ly = LEFT[f.yaw % 4]
        return Foot(f.i + lx, f.j + ly, f.h, (f.yaw + 2) % 4)

    return Stance(
        (flip(stance.feet[0]), flip(stance.feet[1])), (stance.heading + 2) % 4, 1 - stance.moving
    )


_REVERSE = {"FlatStair": "StairFlat", "StairFlat": "FlatStair", "StairStair": "StairStair"}


@pytest.mark.parametrize("heading", range(4))
@pytest.mark.parametrize("up", [a for a in CATALOG if a.family == "climbUp"], ids=lambda a: a.name)
def test_climb_up_then_matching_climb_down_returns_to_start(up: Action, heading: int) -> None:
    transition, size = up.name[len("climbUp") : -4], up.name[-4:]
    down = BY_NAME[f"climbDown{_REVERSE[transition]}{size}"]
    start = start_stance(up, heading, 0)
    end = apply_action(start, up)
    assert end is not None
    world = terrain_for([start, end])
    top = successor(world, start, up)
    assert top is not None
    back = successor(world, reversed_stance(top), down)
    assert back is not None
    assert {f.key for f in back.feet} == {f.key for f in start.feet}
    assert back.feet[0].key == start.feet[0].key  # the same gripper went up and came down


GOALS = [
    Goal(Foot(i, j, h, yaw), heading=hd)
    for i, j in ((6, 0), (-5, 3), (0, -7), (2, 2), (0, 0))
    for h in (0, 4, 9)
    for yaw in (0, 1)
    for hd in (None, 0, 1, 2)
]


@pytest.mark.parametrize("heading", range(4))
def test_heuristic_never_drops_more_than_the_action_cost(heading: int) -> None:
    """§4.4: h is a lower bound because no move lowers it by more than its cost; a turn leaves
    the planted foot along the new heading and pays the next move's re-seating too."""
    for action in ACTIONS:
        start = start_stance(action, heading, 0)
        end = apply_action(start, action)
        assert end is not None
        for goal in GOALS:
            drop = heuristic(start, goal) - heuristic(end, goal)
            assert drop <= action.cost + 1e-9, (action.name, goal)
        if action.family != "turn":
            continue
        world = terrain_for([start, end])
        for nxt_action in ACTIONS:
            nxt = successor(world, end, nxt_action)
            if nxt is None:
                continue
            for goal in GOALS:
                drop = heuristic(start, goal) - heuristic(nxt, goal)
                assert drop <= action.cost + nxt_action.cost + 1e-9
                assert heuristic(end, goal) - heuristic(nxt, goal) <= (
                    nxt_action.cost + REALIGN_SLACK + 1e-9
                )


def test_swing_endpoints_in_the_planted_frame() -> None:
    start, end = swing_endpoints_m(BY_NAME["goForward"])
    np.testing.assert_allclose(start[:3, 3], [-PITCH_M, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(end[:3, 3], [PITCH_M, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(end[:3, :3], np.eye(3), atol=1e-12)
    _, up = swing_endpoints_m(BY_NAME["climbUpFlatStairTall"])
    np.testing.assert_allclose(up[2, 3], 2 * HALF_PITCH_M)
    _, e_left = swing_endpoints_m(BY_NAME["turnLeft"])
    _, e_right = swing_endpoints_m(BY_NAME["turnRight"])
    np.testing.assert_allclose(e_left[:2, :2], [[0, -1], [1, 0]], atol=1e-12)
    # mirror images: the left landing is the right landing reflected across the heading
    np.testing.assert_allclose(e_left[:3, 3] * [1, -1, 1], e_right[:3, 3], atol=1e-12)
    for action in ACTIONS:
        a, b = swing_endpoints_m(action)
        assert a.shape == b.shape == (4, 4)


def respelled(f: Foot) -> Foot:
    """The same stripe named from its other end."""
    lx, ly = LEFT[f.yaw % 4]
    return Foot(f.i + lx, f.j + ly, f.h, (f.yaw + 2) % 4)


@pytest.mark.parametrize("heading", range(4))
def test_moves_depend_on_the_stripes_not_their_spelling(heading: int) -> None:
    for action in CATALOG:
        start = start_stance(action, heading, 0)
        end = apply_action(start, action)
        assert end is not None
        other = Stance((respelled(start.feet[0]), respelled(start.feet[1])), heading, 0)
        assert other.key == start.key
        again = apply_action(other, action)
        assert again is not None and again.key == end.key, action.name
        # after a turn the planted foot lies along the heading; its next move is spelling-free too
        if action.family == "turn":
            world = terrain_for([start, end])
            flipped = Stance((end.feet[0], respelled(end.feet[1])), end.heading, end.moving)
            for nxt_action in ACTIONS:
                a, b = successor(world, end, nxt_action), successor(world, flipped, nxt_action)
                assert (a is None) == (b is None)
                assert a is None or b is None or a.key == b.key
