"""The 21 placement families of §4.5 (Figure 4.5) and the orientation law of §4.5.1 (Eq. 4.1).

A placement is a walk plus a rotate-and-drop gesture around the planted foot (§4.5). A family
fixes the gesture's geometry, in the planted foot's robot frame (x ahead along the heading, y
to the left, origin at the planted stripe's centre, lengths in cells):

* which foot swings: the *back* foot for every style but from-behind, which keeps the back foot
  planted and swings the front one back over it (§4.5: "From behind keeps the back foot
  planted and drops directly behind the stance"). This is the foot-parity the arrival stance
  must match;
* the signed swing of the free foot about the planted foot's vertical axis (θ0): negative
  sweeps through the robot's left (the back foot comes round the left side), positive through
  its right; 0 for from-behind;
* ``delta_q``, Δ_family of Eq. 4.1 in quarter turns, the yaw the swing gives the block
  (Figure 4.7: placing ahead flips it 180°, side placements turn it 90° or 270°);
* ``latch_cells``, where the payload gripper's latch point ends, i.e. the centre of a carried
  2x2 block's footprint, so a 2x2 lands on ``landing_cells_2x2``.

The nine styles and the breakdown into 21 (the badges of Figure 4.5 are not in the text, so the
split is a choice; §4.5 says the base styles are "extended by lateral and forward offset
variants"): from_behind 3 (centred, one cell left, one cell right), from_left 2 and from_right
2 (adjacent ahead, one cell further), side_left 3 and side_right 3 (beside the stance, one cell
ahead, one cell back), corner_left 2 and corner_right 2 (the front corner, one cell further
ahead), side_corner_left 2 and side_corner_right 2 (three cells out, one cell further ahead).

Preference (§4.6, Appendix C.3): side approaches first (they move the foot least), then
from-behind, then the 180° swings, corners and side-corners, which reach furthest but sweep the
most volume. Within a style the base family comes before its variants.

Pure module: no pinocchio, no world.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Literal, get_args

Style = Literal[
    "from_behind",
    "from_left",
    "from_right",
    "side_left",
    "side_right",
    "corner_left",
    "corner_right",
    "side_corner_left",
    "side_corner_right",
]
"""The nine base styles of Figure 4.5."""

SwingFoot = Literal["back", "front"]
"""Which foot of a resting stance the gesture swings (the other stays planted)."""

STYLES: Final[tuple[Style, ...]] = get_args(Style)
"""The nine styles, in Figure 4.5's order of description (§4.5)."""

QUARTER_TURNS: Final[int] = 4
"""Orientations are quarter turns about +z, modulo four."""

DROP_HEIGHTS_VOXELS: Final[tuple[int, ...]] = (0, 1, 2, -1)
"""Heights of the block's bottom above the planted sole, voxels, in the order tried: §4.5's
"zero, one, or two voxels relative to the stance" and Table 2.2's "Place (z = −1 to +2)"."""

CARRY_LATCH_BEHIND_CELLS: Final[float] = 1.5
"""The latch point's distance behind the free foot's sole centre, cells: GRIPPER_BEHIND_FOOT_M
(112.5 mm) over the pitch. Restated here so this module stays free of the model; a test checks
it against ``dimensions.py``."""


@dataclass(frozen=True)
class Family:
    """One placement family (see the module docstring for the frame)."""

    name: str
    style: Style
    swing_foot: SwingFoot
    """The foot the gesture swings; the arrival stance's moving foot must be this one."""
    swing_deg: float
    """Signed yaw of the free foot about the planted foot's axis: < 0 through the left."""
    delta_q: int
    """Δ_family of Eq. 4.1, quarter turns (0..3): the swing's yaw modulo a full turn."""
    latch_cells: tuple[float, float]
    """(forward, left) of the latch point at the drop, cells from the planted stripe centre:
    the centre of a carried 2x2 block's footprint."""
    rank: int
    """Preference rank, 0 first (§4.6, Appendix C.3)."""
    offset: str
    """The variant: "base", or the offset it adds ("left", "right", "ahead", "back", "out")."""
    drop_heights: tuple[int, ...] = DROP_HEIGHTS_VOXELS
    """Drop heights this family offers, voxels relative to the planted sole, in trial order."""

    @property
    def swing_deg_abs(self) -> float:
        """The swing's magnitude, 0, 90 or 180 degrees (Figure 4.5's arcs)."""
        return abs(self.swing_deg)


def landing_cells_2x2(family: Family) -> tuple[tuple[int, int], ...]:
    """The four cells a 2x2 lands on: (forward, left) of each cell centre from the planted
    stripe centre, doubled (half-cell units). The planted stripe's own cells sit at (0, ±1), so
    a cell on the lattice has an even forward and an odd left value."""
    f2, l2 = round(2 * family.latch_cells[0]), round(2 * family.latch_cells[1])
    return tuple((f2 + df, l2 + dl) for df in (-1, 1) for dl in (-1, 1))


ABOVE_ONLY: Final[tuple[int, ...]] = (0, 1, 2)
"""Drop heights of a family whose free foot ends over the planted one at the seat, so it
cannot lower a block a voxel below the stance without the foot entering the planted foot's
envelope (or, folded right over it, breaking the elbow's limit)."""

_DROPS: Final[dict[str, tuple[int, ...]]] = {
    "side_left": ABOVE_ONLY,
    "side_right": ABOVE_ONLY,
    "side_left_ahead": ABOVE_ONLY,
    "side_right_ahead": ABOVE_ONLY,
    "from_behind": ABOVE_ONLY,
    "from_behind_left": ABOVE_ONLY,
    "from_behind_right": ABOVE_ONLY,
    "from_left": ABOVE_ONLY,
    "from_right": ABOVE_ONLY,
    "corner_left_ahead": (0, 1, -1),
    "corner_right_ahead": (0, 1, -1),
    "side_corner_left": (0, -1),
    "side_corner_right": (0, -1),
    "side_corner_left_ahead": (0, 1, -1),
    "side_corner_right_ahead": (0, 1, -1),
}
"""Families that do not offer every height of DROP_HEIGHTS_VOXELS, and what they offer: the
heights at which the gesture validates on an open site with the lengths of ``dimensions.py``
(a test re-derives the table). The far reaches lose their upper drops to the 300 mm arm; §4.5
says every family reaches 0 to 2, which these assumed lengths do not give."""


def block_drop_heights(family: Family, courses: int) -> tuple[int, ...]:
    """The heights of a block's bottom above the planted sole, voxels, at which ``family`` may
    set a block of ``courses`` courses, in trial order: the family's own heights, then those at
    which the course the gripper holds, the top one, is at one of them (Table 2.2's z is the
    height the arm reaches, and the gripper latches a block by its top: a two-course block with
    its top course a voxel below the stance has its bottom two below). Validation still decides
    each: the keyframes' IK reaches for the latch and the sweep checks every course."""
    shifted = tuple(d - (courses - 1) for d in family.drop_heights)
    return family.drop_heights + tuple(d for d in shifted if d not in family.drop_heights)


def _fam(
    style: Style,
    offset: str,
    swing_foot: SwingFoot,
    swing_deg: float,
    latch: tuple[float, float],
    rank: int,
) -> Family:
    name = style if offset == "base" else f"{style}_{offset}"
    delta = round(swing_deg / 90.0) % QUARTER_TURNS
    drops = _DROPS.get(name, DROP_HEIGHTS_VOXELS)
    return Family(name, style, swing_foot, swing_deg, delta, latch, rank, offset, drops)


def _build() -> tuple[Family, ...]:
    """The 21 families, in preference order."""
    out: list[Family] = []
    # Side: a 90° swing through one side, the 2x2 beside the stance (the stance's two rows).
    for offset, df in (("base", 0.0), ("ahead", 1.0), ("back", -1.0)):
        out.append(_fam("side_left", offset, "back", -90.0, (-0.5 + df, 2.0), 0))
        out.append(_fam("side_right", offset, "back", 90.0, (-0.5 + df, -2.0), 0))
    # From behind: no swing, the front foot folds back, the 2x2 right behind the back foot.
    for offset, dl in (("base", 0.0), ("left", 1.0), ("right", -1.0)):
        out.append(_fam("from_behind", offset, "front", 0.0, (-1.5, dl), 1))
    # The 180° swings, around the left or the right, the 2x2 ahead of the planted foot.
    for offset, df in (("base", 0.0), ("ahead", 1.0)):
        out.append(_fam("from_left", offset, "back", -180.0, (1.5 + df, 0.0), 2))
        out.append(_fam("from_right", offset, "back", 180.0, (1.5 + df, 0.0), 2))
    # Corners: a 90° swing, the 2x2 at the stance's front corner.
    for offset, df in (("base", 0.0), ("ahead", 1.0)):
        out.append(_fam("corner_left", offset, "back", -90.0, (1.5 + df, 2.0), 3))
        out.append(_fam("corner_right", offset, "back", 90.0, (1.5 + df, -2.0), 3))
    # Side-corners: a 180° spin and a step outward, the 2x2 three cells out at the corner.
    for offset, df in (("base", 0.0), ("ahead", 1.0)):
        out.append(_fam("side_corner_left", offset, "back", -180.0, (0.5 + df, 3.0), 4))
        out.append(_fam("side_corner_right", offset, "back", 180.0, (0.5 + df, -3.0), 4))
    return tuple(out)


FAMILIES: Final[tuple[Family, ...]] = _build()
"""The 21 placement families (§4.5), in the preference order of §4.6."""

BY_NAME: Final[dict[str, Family]] = {f.name: f for f in FAMILIES}
"""Every family by name."""


def placed_orientation(carried_q: int, n_turns: int, family: Family) -> int:
    """Eq. 4.1: o_placed = o_carried + 90°·n_turns + Δ_family, all in quarter turns (mod 4).

    ``n_turns`` is the signed count of quarter turns walked between pickup and the placement
    stance (left positive)."""
    return (carried_q + n_turns + family.delta_q) % QUARTER_TURNS


def pickup_orientation(placed_q: int, n_turns: int, family: Family) -> int:
    """Eq. 4.1 inverted (§4.5.1): the orientation the block must have at pickup so that the
    walk's ``n_turns`` and the family's Δ leave it at ``placed_q``."""
    return (placed_q - n_turns - family.delta_q) % QUARTER_TURNS
