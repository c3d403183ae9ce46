"""Connection models as data: where the contact forces of §3.1 act, what they may carry.

The LP assembly (``assemble.py``) is written once against :class:`ConnectionModel`; the two
models differ only in the values below, never in branches spread through the code.

Geometry of one vertical interface (a cell and the cell of another block directly above it,
or a ground-layer cell and the ground), in cells from the lower cell's centre, on the interface
plane (the lower cell's top face; the ground's plane for a ground contact)::

          y
          ^        clip y+ (0, +1/2)
          |   +------------o------------+
          |   |                         |
          |   |        *  (1/8, +1/8)   |       * contact points (the interlock triangle,
   clip x-o   |   *(-1/4,0)             o clip    §3.1.3): press P >= 0, and where the model
   (-1/2,0)   |        *  (1/8, -1/8)   | x+      allows it pull U >= 0; one free lateral
          |   |                         | (1/2,0) blocking pair (Kx, Ky) at the centre
          |   +------------o------------+
          |                clip y- (0, -1/2)        --> x

* MILAbot voxel (§3.1, Figure 3.5): the block "stacks through an interlock at the centre of its
  top face and is retained by snap-fit clips at the edges". So the three interlock points carry
  press only (bearing) and the pull-apart of an interface goes through the four clips on the
  lower cell's top-face edges. Clip tension T(d) >= 0 pulls the upper cell down and the lower
  cell up at the edge midpoint; eq. 3.6 caps each axis pair, T(x+) + T(x-) <= T_snap and
  T(y+) + T(y-) <= T_snap (the tensions are non-negative, so |.| is the sum). An overhanging
  block is thus held by the clips of the block it hangs from: a couple of the press at the
  front of the interlock and the clip tension at the back edge, lever 5/8 of a cell.
  The ground is a base plate with the same interface (press, blocking, clips), its plane at
  ``GROUND_CONTACT_BELOW_CENTRE_M`` below the ground-layer cell centre (Table A.2).
  Neighbour presses H >= 0 act at the centre of the shared side face. Side dovetails (Table A.1,
  "reference only") are not modelled: leaving out a tie can only add failures.
* LEGO (StableLego, ``py_scripts/stabiliy_analysis.py``): the same triangle of knob contacts,
  or four points (0, +-1/4), (+-1/4, 0) when the upper brick is one stud wide; each point
  presses and pulls without limit in the LP, and the pull is checked after the solve against
  T = 100 grams-force per knob contact; ground contacts pull too (the baseplate). Side presses
  act on the brick's bottom edge (StableLego's hh/2 lever), knob blocking at the interface.

Every tension a block "owns" is on its bottom interfaces (the connection it hangs from), as in
StableLego's ``f_down``: those are what the block's max-tension, margin and score are about.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from proto.lattice import (
    CELL_MASS_KG,
    GRAVITY_M_PER_S2,
    GROUND_CONTACT_BELOW_CENTRE_M,
    PITCH_M,
)
from services.stability.errors import BadSettingsError
from services.stability.types import ConnectionModelName, StabilitySettings

INTERLOCK_TRIANGLE_CELLS: Final[tuple[tuple[float, float], ...]] = (
    (1 / 8, -1 / 8),
    (-1 / 4, 0.0),
    (1 / 8, 1 / 8),
)
"""The three contact points of a vertical interface, (dx, dy) cells from the cell centre
(§3.1.3, inside the 28 mm central interlock; StableLego's 3-point knob layout, same order)."""

LEGO_NARROW_CONTACTS_STUDS: Final[tuple[tuple[float, float], ...]] = (
    (0.0, -1 / 4),
    (-1 / 4, 0.0),
    (0.0, 1 / 4),
    (1 / 4, 0.0),
)
"""StableLego's 4-point knob layout, used when the upper brick is one stud wide (1xN)."""

CLIP_EDGES_CELLS: Final[tuple[tuple[float, float], ...]] = (
    (0.5, 0.0),
    (-0.5, 0.0),
    (0.0, 0.5),
    (0.0, -0.5),
)
"""Snap-fit clip points on the top-face edge midpoints, in the order x+, x-, y+, y-."""

CLIP_AXIS_OF_EDGE: Final[tuple[int, ...]] = (0, 0, 1, 1)
"""Which eq. 3.6 pair (0: x, 1: y) each clip of CLIP_EDGES_CELLS belongs to."""

LEGO_STUD_PITCH_M: Final[float] = 0.0078
"""StableLego ``Brick_Unit_Length`` (config.json): stud pitch, metres."""

LEGO_BRICK_HEIGHT_M: Final[float] = 0.0096
"""StableLego ``Brick_Unit_Height`` (config.json): one brick layer, metres."""

LEGO_KNOB_CAPACITY_GF: Final[float] = 100.0
"""StableLego ``T`` (config.json): pull capacity of one knob contact, grams-force."""

LEGO_KNOB_CAPACITY_N: Final[float] = LEGO_KNOB_CAPACITY_GF / 1000.0 * GRAVITY_M_PER_S2
"""T in newtons, as StableLego converts it (``T / 1000 * g`` with its g = 9.8, Table A.2's g)."""


@dataclass(frozen=True)
class LegoBrickType:
    """One entry of StableLego's ``lego_library.json``: footprint in studs and mass."""

    height_studs: int
    width_studs: int
    mass_kg: float


LEGO_LIBRARY: Final[dict[str, LegoBrickType]] = {
    "1": LegoBrickType(2, 2, 0.2),
    "2": LegoBrickType(2, 4, 0.00216),
    "3": LegoBrickType(2, 6, 0.00323),
    "4": LegoBrickType(1, 8, 0.00303),
    "5": LegoBrickType(1, 4, 0.00157),
    "6": LegoBrickType(1, 6, 0.00228),
    "9": LegoBrickType(1, 2, 0.00081),
    "10": LegoBrickType(1, 1, 0.00043),
    "12": LegoBrickType(2, 2, 0.00115),
}
"""StableLego's ``lego_library.json`` (commit a838172): brick id -> type. Id "1" is not a brick
but a 0.2 kg 2x2 weight placed on the structure as an external load."""

LEGO_WEIGHT_BRICK_ID: Final[str] = "1"
"""The library id of StableLego's 2x2 test weight; every other id is a real brick."""


@dataclass(frozen=True)
class ConnectionModel:
    """How blocks touch and what each contact may carry; see the module docstring.

    Lengths are metres; offsets are in cells of ``pitch_m`` (x, y) from the cell centre.
    """

    name: ConnectionModelName
    pitch_m: float
    """Horizontal cell pitch (x and y)."""
    layer_height_m: float
    """Vertical cell pitch (one layer)."""
    moment_scale_m: float
    """Moment rows are divided by this length so their residuals are newtons like the force
    rows (note §9.4; the pitch), and N and N*m weigh alike in the objective."""
    cell_mass_kg: float | None
    """Mass of one cell for blocks that give none; ``None``: every block must give its mass."""
    contacts_cells: tuple[tuple[float, float], ...]
    """Contact points of a vertical interface, (dx, dy) cells from the cell centre."""
    narrow_contacts_cells: tuple[tuple[float, float], ...] | None
    """Contact points used instead when the upper block is one cell wide; ``None``: never."""
    contact_pull: bool
    """Contacts carry pull U >= 0 besides press P >= 0 (LEGO knobs); False: press only."""
    clips: bool
    """Snap-fit clips on the lower cell's top-face edges between blocks (eq. 3.6)."""
    ground_clips: bool
    """The ground carries the same clips (a base plate of the same interface)."""
    ground_plane_below_centre_m: float
    """Height of the ground contact plane below a ground-layer cell's centre."""
    side_press_dz_m: float
    """Height of a neighbour press above the cell centre (0: side-face centre)."""
    tension_in_lp: bool
    """True: the tension capacity is a constraint of the LP (eq. 3.6, this work); False: the LP
    leaves tension free and the verdict checks it afterwards (StableLego)."""
    fixed_tension_capacity_n: float | None
    """The tension capacity per group, or ``None`` to take ``settings.t_snap_n``."""
    crushing: bool
    """Check each block's compression against ``settings.c_max_n``."""

    def tension_capacity_n(self, settings: StabilitySettings) -> float:
        """Capacity of one tension group: a clip pair (MILAbot) or one knob contact (LEGO)."""
        if self.fixed_tension_capacity_n is not None:
            return self.fixed_tension_capacity_n
        return settings.t_snap_n


MILABOT: Final[ConnectionModel] = ConnectionModel(
    name="milabot",
    pitch_m=PITCH_M,
    layer_height_m=PITCH_M,
    moment_scale_m=PITCH_M,
    cell_mass_kg=CELL_MASS_KG,
    contacts_cells=INTERLOCK_TRIANGLE_CELLS,
    narrow_contacts_cells=None,
    contact_pull=False,
    clips=True,
    ground_clips=True,
    ground_plane_below_centre_m=GROUND_CONTACT_BELOW_CENTRE_M,
    side_press_dz_m=0.0,
    tension_in_lp=True,
    fixed_tension_capacity_n=None,
    crushing=True,
)
"""The MILAbot v2 voxel (§3.1, Appendix A): the default."""

LEGO: Final[ConnectionModel] = ConnectionModel(
    name="lego",
    pitch_m=LEGO_STUD_PITCH_M,
    layer_height_m=LEGO_BRICK_HEIGHT_M,
    moment_scale_m=LEGO_STUD_PITCH_M,
    cell_mass_kg=None,
    contacts_cells=INTERLOCK_TRIANGLE_CELLS,
    narrow_contacts_cells=LEGO_NARROW_CONTACTS_STUDS,
    contact_pull=True,
    clips=False,
    ground_clips=False,
    ground_plane_below_centre_m=LEGO_BRICK_HEIGHT_M / 2.0,
    side_press_dz_m=-LEGO_BRICK_HEIGHT_M / 2.0,
    tension_in_lp=False,
    fixed_tension_capacity_n=LEGO_KNOB_CAPACITY_N,
    crushing=False,
)
"""StableLego's knob model with its constants (config.json, lego_library.json)."""

MODELS: Final[dict[str, ConnectionModel]] = {"milabot": MILABOT, "lego": LEGO}
"""The connection models by ``StabilitySettings.model``."""


def checked_model(settings: StabilitySettings) -> ConnectionModel:
    """The connection model of ``settings``, after checking its numbers (``BadSettingsError``)."""
    if settings.model not in MODELS:
        raise BadSettingsError(
            f"unknown connection model {settings.model!r}; known: {sorted(MODELS)}",
            "settings.model",
        )
    for name, value, strictly in (
        ("t_snap_n", settings.t_snap_n, True),
        ("c_max_n", settings.c_max_n, True),
        ("alpha", settings.alpha, False),
        ("beta", settings.beta, True),
    ):
        ok = isinstance(value, int | float) and math.isfinite(value)
        ok = ok and (value > 0.0 if strictly else value >= 0.0)
        if not ok:
            bound = "> 0" if strictly else ">= 0"
            raise BadSettingsError(
                f"settings.{name} = {value!r}; it must be a finite number {bound}"
                + (
                    " (beta > 0 is what makes press and pull complementary)"
                    if name == "beta"
                    else ""
                ),
                f"settings.{name}",
            )
    return MODELS[settings.model]
