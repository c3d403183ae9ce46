"""Placements (§4.5, §4.6, Appendix C.3): the 21 families, Eq. 4.1, the gesture's validation and
collision-aware family selection (Fig. 4.8b)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from proto.catalog import placement_cells
from proto.lattice import PITCH_M
from services.twin.dimensions import GRIPPER_BEHIND_FOOT_M
from services.twin.families import (
    BY_NAME,
    CARRY_LATCH_BEHIND_CELLS,
    FAMILIES,
    STYLES,
    Family,
    block_drop_heights,
    landing_cells_2x2,
    pickup_orientation,
    placed_orientation,
)
from services.twin.kinematics import fk
from services.twin.locomotion import SWITCH_LEG
from services.twin.placement import (
    choose_placement,
    is_first_support,
    symmetry_period,
    validate_family,
)
from services.twin.placement_gesture import (
    CARRY_TOP_HALF_VOXELS,
    Payload,
    block_columns,
    carry_lift_half,
    footprint,
    keyframes,
)
from services.twin.stance import legal_stance
from services.twin.world import FORWARD, Foot, Stance, World

OPEN = World(frozenset())

TARGET = ((0, 0, 0), (0, 1, 0), (1, 0, 0), (1, 1, 0))
"""A 2x2 on the ground at columns 0..1 x 0..1."""


def resting(family: Family, planted: Foot, parity: int) -> Stance:
    """The resting stance around ``planted`` whose moving foot is the one ``family`` swings,
    the moving foot stored as feet[parity]."""
    fx, fy = FORWARD[planted.yaw]
    sign = 1 if family.swing_foot == "front" else -1
    moving = Foot(planted.i + sign * fx, planted.j + sign * fy, planted.h, planted.yaw)
    feet = (moving, planted) if parity == 0 else (planted, moving)
    return Stance(feet, planted.yaw, parity)


def corridor() -> World:
    """Fig. 4.8b: two walls three voxels tall flank a two-cell corridor (x = 0, 1) where the
    target sits, so both side swings sweep into a built block."""
    return World.from_cells((x, y, k) for x in (-1, 2) for y in range(-3, 5) for k in range(3))


START = Stance((Foot(0, 7, 0, 3), Foot(0, 6, 0, 3)), 3, 0)
"""Facing -y at the corridor's open end (stripes across the heading cover x = 0, 1)."""


# -- the catalog of families -----------------------------------------------------------------


def test_twenty_one_families_in_nine_styles() -> None:
    assert len(FAMILIES) == 21 and len(BY_NAME) == 21
    assert {f.style for f in FAMILIES} == set(STYLES) and len(STYLES) == 9
    counts = {s: sum(f.style == s for f in FAMILIES) for s in STYLES}
    assert counts == {
        "from_behind": 3, "from_left": 2, "from_right": 2, "side_left": 3, "side_right": 3,
        "corner_left": 2, "corner_right": 2, "side_corner_left": 2, "side_corner_right": 2,
    }  # fmt: skip
    assert all(sum(f.offset == "base" for f in FAMILIES if f.style == s) == 1 for s in STYLES)


def test_family_geometry_follows_the_thesis() -> None:
    """§4.5 and Fig. 4.7: from-behind keeps the back foot planted and does not turn the block;
    from-left/right swing 180° and flip it; sides and corners swing 90° and turn it 90° or 270°;
    every family drops level with the stance, most at 0, 1, 2 and some at -1 (Table 2.2)."""
    assert sum(set(f.drop_heights) >= {0, 1, 2} for f in FAMILIES) >= 15
    assert sum(-1 in f.drop_heights for f in FAMILIES) >= 10
    for f in FAMILIES:
        assert f.drop_heights[0] == 0 and set(f.drop_heights) <= {-1, 0, 1, 2}
        assert f.delta_q == round(f.swing_deg / 90) % 4
        if f.style == "from_behind":
            assert (f.swing_foot, f.swing_deg_abs, f.delta_q) == ("front", 0.0, 0)
            assert f.latch_cells[0] < 0  # behind the stance
        else:
            assert f.swing_foot == "back"
        if f.style in ("from_left", "from_right", "side_corner_left", "side_corner_right"):
            assert (f.swing_deg_abs, f.delta_q) == (180.0, 2)
        if f.style.startswith(("side_l", "side_r", "corner")):
            assert f.swing_deg_abs == 90.0 and f.delta_q in (1, 3)
        if f.style in ("from_left", "from_right"):
            assert f.latch_cells[0] > 1  # ahead of the planted foot
        if f.style.endswith("_left"):
            assert f.swing_deg < 0 and f.latch_cells[1] >= 0
        if f.style.endswith("_right"):
            assert f.swing_deg > 0 and f.latch_cells[1] <= 0
    assert BY_NAME["side_left"].delta_q == 3 and BY_NAME["side_right"].delta_q == 1


def test_preference_order_is_c3s() -> None:
    """Sides, then from-behind, then the 180° swings, corners and side-corners (§4.6)."""
    ranks = [f.rank for f in FAMILIES]
    assert ranks == sorted(ranks)
    first = {f.rank: f.style for f in FAMILIES}
    assert first[0].startswith("side_") and first[1] == "from_behind"
    assert first[2].startswith("from_") and first[3].startswith("corner")
    assert first[4].startswith("side_corner")


def test_landing_cells_of_a_2x2_are_a_lattice_square() -> None:
    for f in FAMILIES:
        cells = landing_cells_2x2(f)
        assert len(set(cells)) == 4 and all(f2 % 2 == 0 and l2 % 2 for f2, l2 in cells)


def test_latch_offset_is_the_models() -> None:
    assert pytest.approx(GRIPPER_BEHIND_FOOT_M / PITCH_M) == CARRY_LATCH_BEHIND_CELLS


# -- Eq. 4.1 ---------------------------------------------------------------------------------


def test_eq_4_1_round_trips() -> None:
    for f, q, n in itertools.product(FAMILIES, range(4), range(-9, 10)):
        placed = placed_orientation(q, n, f)
        assert placed == (q + n + f.delta_q) % 4
        assert pickup_orientation(placed, n, f) == q
        assert placed_orientation(pickup_orientation(q, n, f), n, f) == q


def test_symmetry_periods() -> None:
    assert symmetry_period("2x2") == 1
    assert symmetry_period("2x4") == 2
    assert symmetry_period("2x2x2-o1") == 4


# -- validation ------------------------------------------------------------------------------


@pytest.mark.parametrize("parity", [0, 1])
@pytest.mark.parametrize("family", FAMILIES, ids=lambda f: f.name)
def test_every_family_validates_on_open_floor(family: Family, parity: int) -> None:
    stance = resting(family, Foot(4, 4, 0, 1), parity)
    check = validate_family(OPEN, stance, family, Payload("2x2", 1), 0)
    assert check.ok, check.detail
    assert len(check.q_rad) == len(check.keyframes) >= 3
    assert [k.name for k in check.keyframes][-2:] == ["present", "seat"]
    assert all(c[2] == 0 for c in check.landing_cells) and len(check.landing_cells) == 4


@pytest.mark.parametrize("family", FAMILIES, ids=lambda f: f.name)
def test_the_seat_keyframe_puts_the_gripper_on_the_block(family: Family) -> None:
    """FK of the seat keyframe: the latch point lies on the landing cells' top face, centred."""
    planted = Foot(0, 0, 0, 0)
    stance = resting(family, planted, 1)  # foot_b free: the URDF's gripper is the payload's
    check = validate_family(OPEN, stance, family, Payload(), 0)
    p_m = fk(np.array(check.q_rad[-1])).base_p_gripper_m
    cells = np.array(check.landing_cells, dtype=np.float64)
    centre_cells = cells[:, :2].mean(axis=0) - np.array(planted.centre2()) / 2
    assert p_m[:2] / PITCH_M == pytest.approx(centre_cells, abs=1e-3)
    assert p_m[2] / PITCH_M == pytest.approx(1.0, abs=1e-3)  # block top, one voxel up


@pytest.mark.parametrize("yaw", range(4))
@pytest.mark.parametrize("family", FAMILIES, ids=lambda f: f.name)
def test_the_swept_block_at_the_seat_is_the_landing(family: Family, yaw: int) -> None:
    """The box the sweep checks at the seat keyframe covers exactly the landing's columns, for
    a block with a distinct footprint per orientation (a 2x4), in every facing. (A 2x4 whose
    long axis points at the stance lands on the planted foot: a collision, not a miss.)"""
    stance = resting(family, Foot(5, -3, 0, (yaw + 1) % 4), 0)
    payload = Payload("2x4", yaw)
    check = validate_family(OPEN, stance, family, payload, 0)
    assert check.ok or "planted foot" in check.detail, check.detail
    landing = {(i, j) for i, j, _ in check.landing_cells}
    assert set(block_columns(stance, payload, check.keyframes[-1])) == landing
    assert len(landing) == 8


def test_wrong_foot_free_is_a_parity_failure() -> None:
    side = BY_NAME["side_left"]
    good = resting(side, Foot(4, 4, 0, 0), 0)
    swapped = Stance(good.feet, good.heading, 1)  # the back foot planted instead
    assert validate_family(OPEN, good, side, Payload(), 0).ok
    assert validate_family(OPEN, swapped, side, Payload(), 0).reason == "parity"
    assert validate_family(OPEN, swapped, BY_NAME["from_behind"], Payload(), 0).ok


def drop_world(family: Family, drop: int) -> tuple[World, Stance]:
    """The block's seat raised on a plinth ``drop`` voxels high, or, for -1, the robot on a
    platform one voxel up and the seat on the ground."""
    if drop >= 0:
        stance = resting(family, Foot(0, 0, 0, 0), 0)
        seat = validate_family(OPEN, stance, family, Payload(), 0).landing_cells
        return World.from_cells((i, j, k) for i, j, _ in seat for k in range(drop)), stance
    stance = resting(family, Foot(0, 0, 2, 0), 0)
    return World.from_cells((i, j, 0) for f in stance.feet for i, j in f.stripe()), stance


@pytest.mark.parametrize("family", FAMILIES, ids=lambda f: f.name)
def test_offered_drop_heights_are_exactly_those_that_validate(family: Family) -> None:
    """Every drop height a family offers validates on an open site, the others do not."""
    for drop in (-1, 0, 1, 2):
        world, stance = drop_world(family, drop)
        check = validate_family(world, stance, family, Payload(), drop)
        assert check.ok == (drop in family.drop_heights), (drop, check.detail)
        if check.ok:
            assert {c[2] for c in check.landing_cells} == {max(drop, 0)}


def test_drop_heights_against_a_plinth() -> None:
    """One stance serves several courses (§4.5): a block onto a plinth one or two voxels up,
    and one voxel down off a platform (Table 2.2's z = -1)."""
    side = BY_NAME["side_left_back"]
    stance = resting(side, Foot(0, 0, 0, 0), 0)  # block lands on columns -2..-1 x 2..3
    for drop in (1, 2):
        plinth = World.from_cells((i, j, k) for i in (-2, -1) for j in (2, 3) for k in range(drop))
        check = validate_family(plinth, stance, side, Payload(), drop)
        assert check.ok, check.detail
        assert {c[2] for c in check.landing_cells} == {drop}
    assert validate_family(OPEN, stance, side, Payload(), 1).reason == "unsupported"
    platform = World.from_cells((i, j, 0) for i in (-1, 0) for j in (0, 1))
    high = resting(side, Foot(0, 0, 2, 0), 0)
    check = validate_family(platform, high, side, Payload(), -1)
    assert check.ok, check.detail
    assert {c[2] for c in check.landing_cells} == {0}


def test_a_two_course_block_may_hang_its_lower_course_below_the_reach() -> None:
    """Table 2.2's z is where the gripper is: a family that reaches a voxel below the stance
    sets a two-course block with its top course there and its bottom two voxels down; a
    one-course block, and a family that reaches no lower than the stance, gain nothing."""
    side_corner = BY_NAME["side_corner_left"]  # offers 0 and -1
    assert block_drop_heights(side_corner, 1) == side_corner.drop_heights
    assert block_drop_heights(side_corner, 2) == (*side_corner.drop_heights, -2)
    above = BY_NAME["from_behind"]  # 0, 1, 2: a two-course block's bottom may go to -1
    assert block_drop_heights(above, 2) == (*above.drop_heights, -1)
    for family in FAMILIES:
        if -1 not in family.drop_heights:
            continue
        stance = resting(family, Foot(0, 0, 4, 0), 0)  # soles two voxels up, on a platform
        platform = World.from_cells((i, j, k) for f in stance.feet for i, j in f.stripe()
                                    for k in (0, 1))  # fmt: skip
        tall = Payload("2x2x2")
        assert not validate_family(platform, stance, family, Payload(), -2).ok
        check = validate_family(platform, stance, family, tall, -2)
        if check.ok:
            assert {c[2] for c in check.landing_cells} == {0, 1}
            return
    raise AssertionError("no family sets a two-course block two voxels below its stance")


def test_a_wall_beside_the_stance_is_a_collision() -> None:
    side = BY_NAME["side_left"]
    stance = resting(side, Foot(1, -2, 0, 0), 0)  # in the corridor, target on its left
    world = corridor()
    assert legal_stance(world, stance)
    check = validate_family(world, stance, side, Payload(), 0)
    assert check.reason == "collision" and "structure" in check.detail
    assert validate_family(OPEN, stance, side, Payload(), 0).landing_cells == TARGET


def test_an_occupied_seat_is_a_collision() -> None:
    side = BY_NAME["side_left"]
    stance = resting(side, Foot(1, -2, 0, 0), 0)
    world = World.from_cells([(0, 0, 0)])
    assert validate_family(world, stance, side, Payload(), 0).reason == "collision"


# -- selection -------------------------------------------------------------------------------


def test_selection_falls_through_to_from_behind() -> None:
    """Fig. 4.8b: both side swings hit a built block, so from-behind is the first to validate."""
    world = corridor()
    assert not is_first_support(world, TARGET)
    choice = choose_placement(world, START, TARGET, 0, 0)
    assert choice.status == "placed", choice.reason
    assert choice.family is not None and choice.family.style == "from_behind"
    assert choice.landing_cells == TARGET
    tried = [a for a in choice.attempts if a.reason.startswith("collision")]
    assert {a.family for a in tried} >= {"side_left", "side_right"}
    assert all(BY_NAME[a.family].rank <= choice.family.rank for a in choice.attempts)
    assert choice.stance is not None and choice.walk[-1].stance == choice.stance
    assert legal_stance(world, choice.stance)


def test_chosen_landing_equals_target_and_eq_4_1_holds() -> None:
    """A 2x4 (two-fold symmetric) beside a built course: the landing is the target, and the
    walk's turns and the family's Δ give the planned orientation (Eq. 4.1)."""
    world = World.from_cells((i, j, 0) for i in range(8, 12) for j in range(0, 6))
    cells = placement_cells("2x4", 1, (8, 6, 0))
    choice = choose_placement(world, START, cells, 1, 0, block_name="2x4")
    assert choice.status == "placed", choice.reason
    assert choice.family is not None and choice.placed_orientation is not None
    assert choice.landing_cells == tuple(sorted(map(tuple, cells.tolist())))
    assert (choice.placed_orientation - 1) % symmetry_period("2x4") == 0
    assert choice.placed_orientation == placed_orientation(0, choice.n_turns, choice.family)
    assert choice.stance is not None
    assert (choice.stance.heading - START.heading - choice.n_turns) % 4 == 0


def test_first_support_prefers_from_behind() -> None:
    """Algorithm 3: on bare ground, nothing beside it, the from-behind drop bootstraps."""
    assert is_first_support(OPEN, TARGET)
    choice = choose_placement(OPEN, START, TARGET, 0, 0)
    assert choice.status == "placed" and choice.family is not None
    assert choice.family.style == "from_behind" and choice.attempts == ()
    assert choice.landing_cells == TARGET


def test_enclosed_block_is_reported_infeasible() -> None:
    walls = World.from_cells(
        (x, y, k)
        for x in range(-3, 5)
        for y in range(-3, 5)
        for k in range(3)
        if not (0 <= x <= 1 and 0 <= y <= 1)
    )
    choice = choose_placement(walls, START, TARGET, 0, 0)
    assert choice.status == "infeasible" and choice.family is None
    assert choice.attempts and choice.walk == ()


def test_parity_is_fixed_by_switching_legs() -> None:
    """Standing on the right stripes with the wrong foot free, the walk is one switchLeg."""
    family = BY_NAME["from_behind"]
    right = resting(family, Foot(1, 2, 0, 1), 0)  # facing +y, TARGET right behind
    assert validate_family(OPEN, right, family, Payload(), 0).landing_cells == TARGET
    wrong = Stance(right.feet, right.heading, 1 - right.moving)
    choice = choose_placement(OPEN, wrong, TARGET, 0, 0)
    assert choice.status == "placed" and choice.family == family
    assert [s.action for s in choice.walk] == [SWITCH_LEG] and choice.stance == right


def test_both_legs_solve_the_same_gesture() -> None:
    """Foot_a free (the chain reversed) and foot_b free reach every keyframe alike, and FK of the
    reversed solve puts foot_a where the keyframe asks."""
    family = BY_NAME["corner_left"]
    a = validate_family(OPEN, resting(family, Foot(3, 3, 0, 2), 0), family, Payload(), 0)
    b = validate_family(OPEN, resting(family, Foot(3, 3, 0, 2), 1), family, Payload(), 0)
    assert a.ok and b.ok and a.landing_cells == b.landing_cells
    seat_b = fk(np.array(b.q_rad[-1])).base_T_foot_b
    seat_a = np.linalg.inv(fk(np.array(a.q_rad[-1])).base_T_foot_b)
    assert seat_a == pytest.approx(seat_b, abs=1e-4)


def test_malformed_target_raises() -> None:
    with pytest.raises(ValueError):
        choose_placement(OPEN, START, [(0, 0, 0), (5, 5, 0)], 0, 0)


# -- two-course blocks -----------------------------------------------------------------------


def cell_slabs(cells: np.ndarray) -> set[tuple[int, int, int]]:
    return {(int(i), int(j), 2 * int(k) + d) for i, j, k in cells.tolist() for d in (0, 1)}


def cell_tuples(cells: np.ndarray) -> tuple[tuple[int, int, int], ...]:
    return tuple(sorted((int(i), int(j), int(k)) for i, j, k in cells.tolist()))


def test_a_two_course_block_validates_on_open_floor() -> None:
    """A 2x2x2 hangs a voxel lower under the same latch point as a 2x2 (the arm cannot lift
    its top to 300 mm over the sole), so the gesture reaches every keyframe and the block lands
    on the target."""
    anchor = (0, 0, 0)
    cells = placement_cells("2x2x2", 0, anchor)
    choice = choose_placement(OPEN, START, cells, 0, 0, block_name="2x2x2")
    assert choice.status == "placed", choice.reason
    assert choice.landing_cells == cell_tuples(cells)
    assert choice.check is not None and choice.check.ok
    assert len(choice.check.q_rad) == len(choice.check.keyframes)
    assert {c[2] for c in choice.landing_cells} == {0, 1}


@pytest.mark.parametrize("name", ["2x2", "2x2x2", "2x2x2-o1", "2x4x2-o2-y", "2x8x2-o2-y-chain"])
def test_every_block_is_carried_with_its_top_at_the_same_height(name: str) -> None:
    """The carry keyframe's latch point (the block's top) does not depend on the block, and the
    walk's carried box is the carry keyframe's."""
    family = BY_NAME["side_left"]
    stance = resting(family, Foot(4, 4, 0, 1), 0)
    payload = Payload(name, 1)
    _, _, height = footprint(payload)
    carry = keyframes(stance, family, payload, 0)[0]
    assert carry.name == "carry" and carry.bottom_half + height == CARRY_TOP_HALF_VOXELS
    assert carry.bottom_half == carry_lift_half(payload)
    assert validate_family(OPEN, stance, family, payload, 0).ok


def test_a_stagger_overhangs_onto_a_prebuilt_block() -> None:
    """A 2x2x2-o1 whose lower course lands on the floor and whose upper course overhangs by a
    cell onto a 2x2 built beside it: the sweep checks each course's own box, so the overhang's
    provider (inside the block's bounding box) is no collision, and the landing is the
    target."""
    name = "2x2x2-o1"
    cells = placement_cells(name, 0, (0, 0, 0))  # x 0..1 at k = 0, x 1..2 at k = 1
    provider = World.from_cells([(2, 0, 0), (2, 1, 0)])
    choice = choose_placement(provider, START, cells, 0, 0, block_name=name)
    assert choice.status == "placed", choice.reason
    assert choice.landing_cells == cell_tuples(cells)
    stance, family, check = choice.stance, choice.family, choice.check
    assert stance is not None and family is not None and check is not None
    assert choice.drop_height == 0 and check.ok
    # The plan-view boxes the sweep drops at the seat are the block's six columns, no more.
    payload = Payload(name, (stance.heading - START.heading) % 4)
    seat_kf = check.keyframes[-1]
    assert set(block_columns(stance, payload, seat_kf)) == {(i, j) for i, j, _ in cells.tolist()}
    assert validate_family(provider, stance, family, payload, 0).ok
    # A block in the overhang's own course is still a collision.
    above = World.from_cells([(2, 0, 0), (2, 1, 0), (2, 1, 1)])
    assert validate_family(above, stance, family, payload, 0).reason == "collision"


def test_a_stagger_held_by_its_overhang_alone_is_supported() -> None:
    """Support is any cell whose cell below is not the block's own: a 2x4x2-o2-y whose lower
    course spans a gap one voxel up rests on the provider under its overhang; without the
    provider it has nothing under it."""
    name = "2x4x2-o2-y"
    cells = placement_cells(name, 0, (0, 0, 1))  # y 0..3 at k = 1, y 2..5 at k = 2
    provider = World.from_cells((i, j, k) for i in (0, 1) for j in (4, 5) for k in (0, 1))
    # The block has no yaw symmetry: the feed presents it in each carried orientation in turn.
    choices = [choose_placement(provider, START, cells, 0, q, block_name=name) for q in range(4)]
    carried, choice = next((q, c) for q, c in enumerate(choices) if c.status == "placed")
    assert choice.landing_cells == cell_tuples(cells)
    stance, family = choice.stance, choice.family
    assert stance is not None and family is not None and choice.drop_height is not None
    assert legal_stance(World(provider.slabs | frozenset(cell_slabs(cells))), stance)
    payload = Payload(name, (carried + stance.heading - START.heading) % 4)
    lower_only = World.from_cells((i, j, 0) for i in (0, 1) for j in (4, 5))
    check = validate_family(lower_only, stance, family, payload, choice.drop_height)
    assert check.reason == "unsupported", check.detail


def test_a_landing_on_the_arrival_stance_is_rejected() -> None:
    """The robot stands on its arrival stance again once the block is down: a family that drops
    the block where its swinging foot stood (side_left_back here, a 2x4 right in front of the
    stock pad) would strand it, so selection passes over it to one that leaves the stance
    legal."""
    home = Stance((Foot(-2, 0, 0, 0), Foot(-1, 0, 0, 0)), 0, 0)
    cells = placement_cells("2x4", 1, (0, 0, 0))
    choice = choose_placement(OPEN, home, cells, 1, 1, block_name="2x4")
    assert choice.status == "placed", choice.reason
    assert choice.stance is not None
    assert legal_stance(World(frozenset(cell_slabs(cells))), choice.stance)
    assert any("lands on the arrival stance" in a.reason for a in choice.attempts)
