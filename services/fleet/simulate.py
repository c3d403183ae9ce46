"""Fleet simulation: many robots on many structures, on one clock (§5.1.2, §5.1.3).

Every structure of a ``Layout`` is built by its own fleet. Its blocks (a chain as its Table D.1
members, ordered by the stagger pass as in the twin's build, ``proto.order``) go to the robot
of the nearest stock stripe and are released tier by tier
(``services.fleet.partition``). Each robot's cycle for one block, pickup, walk, place, step-on
in real mode, return, is planned by the twin (its ``cycle`` procedure, injected here as
``CyclePlanner``) against the world built so far near the structure, with every other robot's
stance on its column as an obstacle. Each robot climbs its own column (``services.fleet.column``:
Fig. 5.3d's pre-placed 2x4x2 pedestal raised by 2x4x1 climb plates, or the twin's 2x2 pad):
before a block whose top course is k the robot first raises its column with climb plates until
its top is at course k, rising with its own structure (a plate is a *support*); a robot whose
pedestal stands above a block lays it from the ground beside the column, and climbs onto the
column with the first cycle that needs it. A column dragged into the structure makes the
blocks it overlaps support: its robot places them first in their course, as climb steps, and
plates close only what the structure leaves open.

**Order.** Within a tier each robot keeps the certified order of its own blocks, and a block
waits for every block before it in the certified order that touches it (below it, under its
overhang, above its seat or beside it, ``touching_earlier``), whoever places that one: robots
reorder only blocks that do not touch.

**Time.** Cycles are planned one at a time, by the robot with the earliest clock whose next
block is ready, and placed on that robot's own clock. A planned cycle then starts at the
earliest time at which

1. its tier is released (every block of the tier below has landed, Fig. 5.3c);
2. every block planned before it near where it walks has landed (it was planned against them);
3. it lands its block after every cycle planned before it that walks there has finished (they
   were planned without it);
4. no other robot's cycle sweeps a column it sweeps during the same time (defer-and-retry: each
   deferral is a *conflict*);
5. its pickup finds a free place at its feed, where robots share a feed point of finite
   capacity (§7.2-7.3; each such deferral is a *feed wait*).

Nearness is by plan column: the cells a cycle's stances stand on and its block lands in,
grown by ``NEAR_CELLS``. So no two robots stand in one column at one time, and every cycle
meets the world it was planned against.

**The elevator** (Figure 5.4). Each robot's climb column is also its elevator's track: the
elevator carries one block at a time from ground stock up the column to the pad top, where
the robot picks it up, in half-voxel steps (one lobe pitch, ``ELEVATOR_HALF_STEP_S`` each, the
robot's own climb quantum), goes back down for the next and climbs again as soon as it is
down. A cycle's pickup waits until its block is at the pad top: the elevator gates the build
only where a cycle is quicker than the ride (every ride is counted, half-steps and waits).

**Drop-outs and stalls** (§7.2-7.3's dynamic reassignment). A robot given a drop-out time
stops before its first cycle that would start after it, at home on its pad. A robot given a
stall time stops dead at that time, in the middle of whatever cycle it is in: the moves it
finished stand (its block too, if it was placed), the rest does not happen, and its body stays
in the stance it last reached, an obstacle to the others and, where that stance is on the
structure, a load on every later stance check. The coordinator learns of a stall when the
robot's heartbeat has been missing ``HEARTBEAT_TIMEOUT_S``; only then is its work, the block
it was carrying included, re-auctioned. Either way the remaining blocks go, by auction, to the
robots of the structure still working: each block to the lowest bid, a robot's bid being its
distance to the block (the nearest stock stripe) plus the time until it is free.

**Handing on** (§7.2-7.3's dynamic reassignment again). A robot stands where it stands: a
block its twin cycle cannot place from its column (no family validates from a stance it can
walk to, no stance with a walk home), may well be placeable by a robot on another face. A
block its column cannot rise to (a climb plate no stance can drop,
``StructureOutcome.column_stops``) is first tried from the column top as it is, since it may
be in reach from there; only if that fails too is it handed on. Such a block goes, by the
same auction, to the lowest bidder among the structure's working robots that have not tried
it, in its own tier, the certified order kept; only a block every working robot has tried is
reported, with the last one's reason (the twin's), and the build goes on. Pure module: no
zenoh; the planner is a function.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Final, Literal

import numpy as np

from proto.catalog import placement_cells
from proto.fleet import robot_id
from proto.lattice import HALF_VOXELS_PER_VOXEL
from proto.messages import BlockPlacement
from proto.order import expand_chains, stagger_order
from proto.twin import CycleReply, CycleRequest, CycleStep, StanceState
from services.fleet.column import (
    PEDESTAL_COURSES,
    ColumnPlan,
    column_first,
    column_stance,
    column_width,
    ground_stripe,
    next_level,
    pad_stance,
    plan_columns,
    stance_columns,
)
from services.fleet.partition import PAD_CELLS, Stripe, gated_waves, partition, stock_stripes
from services.fleet.scene import Layout, PlacedStructure, block_cells

CyclePlanner = Callable[[CycleRequest], CycleReply]
"""The twin's ``cycle`` procedure (over the bus in the service)."""

STANCE_RETRIES: Final[int] = 2
"""Cycles planned again, each with the rejected stance's stripes barred, before the block is
reported (§7.2-7.3: every stance checked against the structure it stands on)."""

HEARTBEAT_S: Final[float] = 10.0
"""How often a robot reports to the coordinator (a heartbeat)."""
HEARTBEAT_MISSED: Final[int] = 3
"""Heartbeats missed in a row before the coordinator declares a robot stalled."""
HEARTBEAT_TIMEOUT_S: Final[float] = HEARTBEAT_S * HEARTBEAT_MISSED
"""From a stall to its detection: the robot's work is re-auctioned only then."""
ELEVATOR_HALF_STEP_S: Final[float] = 2.0
"""One elevator step, half a voxel: the drive wheels turn one lobe pitch (Figure 5.4). The
thesis gives no time for it; 2 s (a robot move is 9 s) is this model's assumption."""
BID_S_PER_CELL: Final[float] = 9.0
"""A bid's price of one cell of distance to the block, seconds (a move is 9 s, §6.5.1)."""

OnPlaced = Callable[[str, int, int], None]
"""Called after each structure placement: (copy id, placed so far, placements planned)."""

Cell = tuple[int, int, int]
Column = tuple[int, int]

StanceJudge = Callable[
    [
        Sequence[tuple[str, tuple[Cell, ...]]],
        Sequence[StanceState],
        Sequence[Sequence[StanceState]],
    ],
    int | None,
]
"""Given a structure's blocks as they stand (id, cells) and stances of a robot on it, the index
of the first stance the structure does not carry, or None (the stability service's load map
with an exact solve where the map does not decide, in the service)."""

PLACE_REACH_BELOW_VOXELS: Final[int] = -1
"""The lowest a block's bottom may be below the sole of the robot that places it, voxels
(Table 2.2's "Place (z = -1 to +2)"): from a two-course pedestal's top, course 1."""

NEAR_CELLS: Final[int] = 1
"""How far (plan cells) a cycle's columns are grown for the ordering rules 2-4: a carried block
and a climbing body reach a cell beyond the stripes they stand on."""

WORLD_MARGIN_CELLS: Final[int] = PAD_CELLS + 2
"""Cells around a structure's footprint whose built cells the twin is sent (its pads and the
lanes around them; structures stand ``scene.SITE_GAP_CELLS`` apart)."""


def _on_structure(s: StanceState) -> bool:
    """Whether a stance has a foot above the ground (on the structure or its climb column;
    the judge loads the cells under the feet that the structure and the columns hold)."""
    return any(f.h_half_voxels > 0 for f in s.feet)


def _grow(cols: set[Column], n: int) -> set[Column]:
    return {(i + di, j + dj) for i, j in cols for di in range(-n, n + 1) for dj in range(-n, n + 1)}


@dataclass
class FleetRobot:
    """One robot of the fleet, on one structure copy."""

    name: str
    copy_id: str
    index: int
    stripe: Stripe
    real_mode: bool
    column: ColumnPlan | None = None
    """Its climb column (None: a bare 2x2 pad on the ground at its stripe)."""
    pad_top: int = 0
    """The column's top, voxels: 0 on the ground, 2 on a pedestal, one more per climb plate."""
    ground: Stripe | None = None
    """The 2x2 ground stance it works from until it climbs onto its column (a pedestal's
    robot, ``services.fleet.column``); None: it starts on its column."""
    mounted: bool = True
    """Whether it stands on its column (else at its ground stance)."""
    clock_s: float = 0.0
    drop_s: float | None = None
    stall_s: float | None = None
    """When it stalls (stops dead mid-cycle); None: it does not."""
    alive: bool = True
    body: StanceState | None = None
    """Where a stalled robot's body stands (None: at home on its pad)."""
    lift_ready_s: float = 0.0
    """When the elevator has the robot's next block at the pad top."""
    feed: tuple[str, int] | None = None
    """The shared feed point it picks up from (copy id, feed index); None: its own."""

    @property
    def home(self) -> StanceState:
        """Where it picks up: its column top, or its ground stance before it climbs on."""
        if not self.mounted and self.ground is not None:
            return pad_stance(self.ground)
        return column_stance(self.stripe, self.pad_top)

    @property
    def obstacle(self) -> StanceState:
        """Where the others must plan around it: its stalled body, else its home."""
        return self.body if self.body is not None else self.home


@dataclass(frozen=True)
class FleetEvent:
    """One move of one robot on the scene's clock."""

    time_s: float
    duration_s: float
    robot: str
    structure: str
    kind: str
    action: str
    stance: StanceState
    block: int | None
    """Index into the structure's blocks (None for a climb plate)."""
    cells: tuple[Cell, ...] = ()


@dataclass(frozen=True)
class Reservation:
    robot: str
    start_s: float
    end_s: float
    land_s: float
    columns: frozenset[Column]
    """Where the cycle stands and lands, grown by NEAR_CELLS."""
    landed: frozenset[Column]


@dataclass
class StructureOutcome:
    """How one structure copy's build went."""

    copy_id: str
    placements_planned: int
    placed: int = 0
    supports: int = 0
    moves: int = 0
    step_on_moves: int = 0
    finish_s: float = 0.0
    failed: list[tuple[int | None, str, str]] = field(default_factory=list)
    """(block index or None for a plate, robot, reason)."""
    preplaced: list[BlockPlacement] = field(default_factory=list)
    """Support standing from t = 0, placed by no robot (the columns' pedestals)."""
    reclassified: list[int] = field(default_factory=list)
    """Blocks (indices into the structure's blocks) a column made support and its robot
    placed as climb steps (each also counted in ``placed``)."""
    elevator_half_steps: int = 0
    """Half-voxel steps its robots' elevators made, up and down."""
    elevator_wait_s: float = 0.0
    """Time cycles waited for their block to come up the column."""
    column_stops: list[tuple[str, int, str]] = field(default_factory=list)
    """(robot, course, reason): columns that stopped rising, a climb plate at that course
    not placed (the robot's blocks above it handed on, module docstring)."""
    handed_on: int = 0
    """Blocks a robot could not place and handed on to another (module docstring)."""


@dataclass(frozen=True)
class FleetResult:
    """A fleet simulation: every event, each structure's outcome, and the coordination costs."""

    events: tuple[FleetEvent, ...]
    structures: tuple[StructureOutcome, ...]
    conflicts: int
    """Deferrals of rule 4 (two robots' cycles in one column at one time)."""
    feed_waits: int
    """Deferrals of rule 5 (a shared feed serving as many robots as it can)."""
    stance_rejections: int
    """Cycles planned again because a stance would stand where the structure does not carry
    the robot."""
    reassigned: int
    """Blocks moved from a robot that dropped out to another."""
    sim_time_s: float
    wall_s: float
    cycles_planned: int

    @property
    def placements(self) -> int:
        return sum(s.placed for s in self.structures)


@dataclass
class _Copy:
    """A structure copy's state during the simulation."""

    placed: PlacedStructure
    units: list[BlockPlacement]
    source: list[int]
    waves: list[dict[int, deque[int]]]
    tier: int = 0
    release_s: float = 0.0
    tier_end_s: float = 0.0
    busy_until_s: float = 0.0
    """When its last cycle ends (the sequential mode starts the next one there)."""
    bounds: tuple[int, int, int, int] = (0, 0, 0, 0)
    """The footprint grown by WORLD_MARGIN_CELLS: the world the twin is sent."""
    cells: set[Cell] = field(default_factory=set)
    """Cells its robots placed (blocks and climb plates)."""
    built: list[tuple[str, tuple[Cell, ...]]] = field(default_factory=list)
    """Its blocks as placed, (id, cells), for the stance checks: the structure's and its
    columns' (pedestals and climb plates carry the robots standing on them)."""
    column_owner: dict[int, int] = field(default_factory=dict)
    """Units a climb column reclassified as support -> the column's robot."""
    neighbours: list[str] = field(default_factory=list)
    """Copies whose bounds meet this one's."""
    deps: list[set[int]] = field(default_factory=list)
    """For each unit, the earlier units (certified order) it touches (``touching_earlier``)."""
    done: set[int] = field(default_factory=set)
    """Units planned (placed or reported)."""
    tried: dict[int, set[int]] = field(default_factory=dict)
    """Units -> the robots (indices) that could not place them (handing on)."""
    not_before: dict[int, float] = field(default_factory=dict)
    """Units re-auctioned from a stalled robot: none starts before the stall was detected."""
    standing: list[tuple[float, float, str, StanceState]] = field(default_factory=list)
    """Stances its robots hold on it (start, end, robot, stance) that a later cycle may
    overlap: the combined loads of the stance checks."""

    def ready(self, u: int) -> bool:
        return self.deps[u] <= self.done


def touching_earlier(units: Sequence[BlockPlacement]) -> list[set[int]]:
    """For each unit, the units before it in the certified order whose plan columns meet its
    own grown by one cell: below it, under its overhang, above its seat, or beside it (a
    lateral snap-fit it may lean on). Robots keep the certified order between such pairs and
    only reorder blocks that do not touch, or, as the tiers must, a block of a higher course
    the certified order puts first (a stitched order may)."""
    cells = [block_cells(b) for b in units]
    cols = [{(int(c[0]), int(c[1])) for c in cs} for cs in cells]
    low = [int(cs[:, 2].min()) for cs in cells]
    owner: dict[Column, list[int]] = {}
    for u, cs in enumerate(cols):
        for c in cs:
            owner.setdefault(c, []).append(u)
    out: list[set[int]] = []
    for u, cs in enumerate(cols):
        near = _grow(cs, 1)
        # an earlier block of a higher tier (its lowest course above this one's) is released
        # only once this tier is complete, so it cannot come first: the waves reorder them
        out.append({v for c in near for v in owner.get(c, ()) if v < u and low[v] <= low[u]})
    return out


def _meet(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    return a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]


class _Sim:
    def __init__(
        self,
        layout: Layout,
        planner: CyclePlanner,
        drop_s: Mapping[str, float],
        real_mode: bool | None,
        on_placed: OnPlaced | None = None,
        sequential: bool = False,
        judge: StanceJudge | None = None,
        stall_s: Mapping[str, float] | None = None,
    ) -> None:
        stall_s = stall_s or {}
        self.stalls = 0
        self.last_reason = ""
        """Why the last cycle, or climb, that failed did (``run`` reports or hands it on)."""
        self.planner = planner
        self.judge = judge
        self.stance_rejections = 0
        self.on_placed = on_placed
        self.sequential = sequential
        self.events: list[FleetEvent] = []
        self.reservations: list[Reservation] = []
        self.by_column: dict[Column, list[int]] = {}
        self.conflicts = 0
        self.reassigned = 0
        self.cycles = 0
        self.copies: dict[str, _Copy] = {}
        self.robots: list[FleetRobot] = []
        self.outcomes: dict[str, StructureOutcome] = {}
        self.feed_capacity: dict[tuple[str, int], int] = {}
        self.feed_use: dict[tuple[str, int], list[tuple[float, float]]] = {}
        """Each shared feed's committed pickups, (start, end)."""
        self.feed_waits = 0
        for s in layout.structures:
            # chains as their members, in the stagger pass's order (as the twin's build):
            # interlocking members come straight down only one way round
            units, source = expand_chains(s.blocks)
            staggered = stagger_order(units)
            units, source = [units[u] for u in staggered], [source[u] for u in staggered]
            start = PEDESTAL_COURSES if s.climb_column == "pedestal" else 0
            stripes = stock_stripes(
                units, len(s.robots), width=column_width(s.climb_column), start_level=start
            )
            given = {c.robot: c for c in s.columns}
            stripes = [given.get(st.robot, st) for st in stripes]
            plans = plan_columns(units, stripes, s.climb_column)
            owner_of = {u: r for r, plan in plans.items() for u in plan.reclassified}
            order = column_first(units, set(owner_of))
            units, source = [units[u] for u in order], [source[u] for u in order]
            new_index = {old: new for new, old in enumerate(order)}
            owner_of = {new_index[u]: r for u, r in owner_of.items()}
            starts = {r: plan.start_level for r, plan in plans.items()}
            owners = partition(units, stripes, fixed=owner_of, start_levels=starts)
            waves = [{r: deque(q) for r, q in w.queues.items()} for w in gated_waves(units, owners)]
            i0, j0, i1, j1 = s.footprint
            m = WORLD_MARGIN_CELLS
            copy = _Copy(s, units, source, waves, bounds=(i0 - m, j0 - m, i1 + m, j1 + m),
                         deps=touching_earlier(units))  # fmt: skip
            copy.column_owner = owner_of
            self.copies[s.copy_id] = copy
            outcome = StructureOutcome(s.copy_id, len(units))
            self.outcomes[s.copy_id] = outcome
            taken = {c for st in stripes for c in st.columns} | {(c[0], c[1]) for c in s.cells}
            for r in sorted(plans):
                pedestal = plans[r].pedestal
                if pedestal is not None:
                    cells = tuple(
                        (int(i), int(j), int(k))
                        for i, j, k in placement_cells(
                            pedestal.block, pedestal.yaw_quarter_turns, pedestal.anchor
                        ).tolist()
                    )
                    copy.cells |= set(cells)
                    copy.built.append((f"{len(copy.built)}:{pedestal.block}", cells))
                    outcome.preplaced.append(pedestal)
            rm = s.real_mode if real_mode is None else real_mode
            feed_of = {r: n for n, (members, _) in enumerate(s.feeds) for r in members}
            for n, (_, capacity) in enumerate(s.feeds):
                self.feed_capacity[(s.copy_id, n)] = capacity
                self.feed_use[(s.copy_id, n)] = []
            grounds: set[Column] = set()
            for r, stripe in enumerate(stripes):
                name = robot_id(s.copy_id, r)
                feed = (s.copy_id, feed_of[r]) if r in feed_of else None
                plan = plans[r]
                ground = None
                if plan.pedestal is not None:
                    ground = ground_stripe(stripe, (taken - stripe.columns) | grounds)
                    grounds |= ground.columns
                self.robots.append(
                    FleetRobot(
                        name,
                        s.copy_id,
                        r,
                        stripe,
                        rm,
                        column=plan,
                        pad_top=plan.start_level,
                        ground=ground,
                        mounted=ground is None,
                        drop_s=drop_s.get(name),
                        stall_s=stall_s.get(name),
                        feed=feed,
                    )
                )

        for a in self.copies.values():
            a.neighbours = [
                b.placed.copy_id for b in self.copies.values()
                if b is not a and _meet(a.bounds, b.bounds)
            ]  # fmt: skip

    # -- the world the twin is sent -------------------------------------------------------
    def _request(
        self, rob: FleetRobot, block: BlockPlacement, support: bool, home: StanceState,
        barred: Sequence[StanceState] = (),
    ) -> CycleRequest:  # fmt: skip
        copy = self.copies[rob.copy_id]
        i0, j0, i1, j1 = copy.bounds
        near = list(copy.cells)
        for other in copy.neighbours:
            near += [c for c in self.copies[other].cells if i0 <= c[0] <= i1 and j0 <= c[1] <= j1]
        others = [
            o.obstacle for o in self.robots
            if o is not rob and i0 <= o.stripe.pad_i <= i1 and j0 <= o.stripe.pad_j <= j1
        ]  # fmt: skip
        return CycleRequest(
            cells=np.asarray(near, dtype=np.int32).reshape(-1, 3),
            robots=others + list(barred),
            start=rob.home,
            home=home,
            block=block,
            support=support,
            real_mode=rob.real_mode,
        )

    # -- scheduling ---------------------------------------------------------------------
    def _candidates(self, cols: set[Column]) -> set[int]:
        out: set[int] = set()
        for c in cols:
            out.update(self.by_column.get(c, ()))
        return out

    def _schedule(
        self, rob: FleetRobot, reply: CycleReply, earliest_s: float
    ) -> tuple[float, int, int, Reservation]:
        """The start time of a planned cycle under rules 1-4 (module docstring), the deferrals
        rule 4 made, the feed waits rule 5 made, and the reservation it would hold (not yet
        committed)."""
        stood: set[Column] = set()
        for st in reply.steps:
            stood |= stance_columns(st.stance)
        landed = {(int(c[0]), int(c[1])) for c in reply.landed_cells.tolist()}
        cols = _grow(stood | landed, NEAR_CELLS)
        land_cols = _grow(landed, NEAR_CELLS)
        offset = 0.0
        for st in reply.steps:
            offset += st.duration_s
            if st.kind in ("place", "support"):
                break
        d = reply.duration_s
        near = [self.reservations[i] for i in sorted(self._candidates(cols | land_cols))]
        s = earliest_s
        for r in near:  # rule 2: what it was planned against has landed
            if r.landed & cols:
                s = max(s, r.land_s)
        pickup = (
            reply.steps[0].duration_s if reply.steps and reply.steps[0].kind == "pickup" else 0.0
        )
        feed = self.feed_use.get(rob.feed) if rob.feed is not None else None
        capacity = self.feed_capacity.get(rob.feed, 0) if rob.feed is not None else 0
        deferred = waits = 0
        for _ in range(2 * len(near) + len(feed or ()) + 1):  # s only moves later: bounded
            moved = False
            for r in near:
                if r.columns & land_cols and s + offset < r.end_s:  # rule 3
                    s, moved = r.end_s - offset, True
                if r.robot != rob.name and r.columns & cols and r.start_s < s + d and s < r.end_s:
                    s, moved = r.end_s, True  # rule 4: defer and retry
                    deferred += 1
            if feed is not None and pickup > 0.0:  # rule 5: a free place at a shared feed
                busy = [t1 for t0, t1 in feed if t0 < s + pickup and s < t1]
                if len(busy) >= capacity:
                    s, moved = min(busy), True
                    waits += 1
            if not moved:
                break
        return s, deferred, waits, Reservation(rob.name, s, s + d, s + offset, frozenset(cols),
                                        frozenset(landed))  # fmt: skip

    def _commit(
        self, rob: FleetRobot, res: Reservation, deferred: int, waits: int, pickup_s: float
    ) -> None:
        self.conflicts += deferred
        self.feed_waits += waits
        if rob.feed is not None and pickup_s > 0.0:
            self.feed_use[rob.feed].append((res.start_s, res.start_s + pickup_s))
        self.reservations.append(res)
        for c in res.columns:
            self.by_column.setdefault(c, []).append(len(self.reservations) - 1)

    def run_cycle(
        self,
        rob: FleetRobot,
        block: BlockPlacement,
        idx: int | None,
        home: StanceState | None = None,
        fallback: StanceState | None = None,
        report: bool = True,
    ) -> bool | Literal["stalled"] | None:
        """Plan, schedule and record one cycle, ending at ``home`` (default where it started;
        a column stance: the robot's column top is that stance's level once the block is
        down), or at ``fallback`` where the twin finds no cycle to ``home``; False if the twin
        found none (its reason in ``last_reason``, and in the outcome's ``failed`` if
        ``report``), None if it would start at or after the robot's drop-out time (nothing
        recorded: the robot drops), "stalled" if the robot stalls before it places the block
        (the moves before the stall recorded, its body left where they took it; the block
        still to be placed)."""
        copy = self.copies[rob.copy_id]
        out = self.outcomes[rob.copy_id]
        support = idx is None
        climbs = home is not None
        home = home if home is not None else rob.home
        from_h = rob.home.feet[0].h_half_voxels
        block_idx = None if idx is None else copy.source[idx]
        barred: list[StanceState] = []
        earliest = max(rob.clock_s, copy.release_s)
        if self.sequential:
            earliest = max(earliest, copy.busy_until_s)
        if idx is not None:  # a block re-auctioned from a stalled robot waits for the detection
            earliest = max(earliest, copy.not_before.get(idx, 0.0))
        lifted = max(earliest, rob.lift_ready_s)  # its block up the column to the pad top
        out.elevator_wait_s += lifted - earliest
        earliest = lifted
        for attempt in range(STANCE_RETRIES + 1):
            reply = self.planner(self._request(rob, block, support, home, barred))
            self.cycles += 1
            if reply.status != "planned" and fallback is not None:
                home, climbs, fallback = fallback, False, None
                reply = self.planner(self._request(rob, block, support, home, barred))
                self.cycles += 1
            if reply.status != "planned":
                self.last_reason = reply.reason
                if report:
                    out.failed.append((block_idx, rob.name, reply.reason))
                return False
            start, deferred, waits, res = self._schedule(rob, reply, earliest)
            if rob.drop_s is not None and start >= rob.drop_s:
                return None
            bad = self._unstable_stance(copy, rob, reply, start, (block_idx, block))
            if bad is None:
                break
            self.stance_rejections += 1
            barred.append(bad)
            if attempt == STANCE_RETRIES:
                self.last_reason = ("every cycle found stands the robot where the structure "
                                    "does not carry it (stability service)")  # fmt: skip
                if report:
                    out.failed.append((block_idx, rob.name, self.last_reason))
                return False
        steps = list(reply.steps)
        stall = rob.stall_s
        stalled = stall is not None and start + reply.duration_s > stall
        if stalled:
            assert stall is not None
            steps = self._before_stall(steps, start, stall)
            res = self._stalled_reservation(res, start, stall, steps)
        first = steps[0] if steps else None
        pickup_s = first.duration_s if first and first.kind == "pickup" else 0.0
        self._commit(rob, res, deferred, waits, pickup_s)
        if first is not None and first.kind == "pickup":
            self._lift(rob, out, start + pickup_s, from_h, home.feet[0].h_half_voxels)
        placed = not stalled or any(st.kind in ("place", "support") for st in steps)
        t = start
        landed = (
            tuple((int(i), int(j), int(k)) for i, j, k in reply.landed_cells.tolist())
            if placed
            else ()
        )
        for st in steps:
            cells = landed if st.kind in ("place", "support") else ()
            self.events.append(FleetEvent(t, st.duration_s, rob.name, rob.copy_id, st.kind,
                                          st.action, st.stance, block_idx, cells))  # fmt: skip
            if self.judge is not None and _on_structure(st.stance):
                copy.standing.append((t, t + st.duration_s, rob.name, st.stance))
            t += st.duration_s
        rob.clock_s = t
        copy.busy_until_s = max(copy.busy_until_s, t)
        out.moves += len(steps)
        out.step_on_moves += sum(st.kind == "step_on" for st in steps)
        out.finish_s = max(out.finish_s, t)
        if stalled:
            assert stall is not None
            self._stall(rob, copy, steps[-1].stance if steps else rob.home, stall)
        if not placed:
            return "stalled"
        copy.cells |= set(landed)
        copy.built.append((f"{len(copy.built)}:{block.block}", landed))
        copy.tier_end_s = max(copy.tier_end_s, self.reservations[-1].land_s)
        if climbs:  # it walked home onto its column top
            rob.mounted = True
            rob.pad_top = home.feet[0].h_half_voxels // HALF_VOXELS_PER_VOXEL
        if support:
            out.supports += 1
        else:
            out.placed += 1
            if self.on_placed is not None:
                self.on_placed(rob.copy_id, out.placed, out.placements_planned)
        return True  # placed (a robot that stalled after placing is already out of the fleet)

    @staticmethod
    def _lift(
        rob: FleetRobot, out: StructureOutcome, picked_s: float, from_h: int, to_h: int
    ) -> None:
        """The elevator, unloaded at ``picked_s`` at ``from_h`` (half-voxels), rides down and
        brings the next block up to ``to_h``, where the robot will pick it up (its column top,
        one course higher after a climb plate; the ground before it climbs onto a pedestal)."""
        down, up = from_h, to_h
        rob.lift_ready_s = picked_s + (down + up) * ELEVATOR_HALF_STEP_S
        out.elevator_half_steps += down + up

    @staticmethod
    def _before_stall(steps: list[CycleStep], start_s: float, stall_s: float) -> list[CycleStep]:
        """The steps of a cycle that end by the stall (the one under way does not finish)."""
        kept: list[CycleStep] = []
        t = start_s
        for st in steps:
            if t + st.duration_s > stall_s:
                break
            kept.append(st)
            t += st.duration_s
        return kept

    @staticmethod
    def _stalled_reservation(
        res: Reservation, start_s: float, stall_s: float, steps: list[CycleStep]
    ) -> Reservation:
        """A cycle's reservation cut at the stall: its columns until then, its landing only
        if it placed. (The body left there is the others' obstacle in the twin's plans, not a
        reservation: one that never ended would defer every cycle near it for ever.)"""
        placed = any(st.kind in ("place", "support") for st in steps)
        return Reservation(
            res.robot,
            start_s,
            stall_s,
            res.land_s if placed else stall_s,
            res.columns,
            res.landed if placed else frozenset(),
        )

    def _stall(self, rob: FleetRobot, copy: _Copy, body: StanceState, stall_s: float) -> None:
        """The robot stops dead at ``stall_s`` in ``body``: an obstacle, and a load where it
        stands on the structure (``run`` re-auctions its work once the heartbeat times out)."""
        rob.body = body
        rob.clock_s = stall_s
        self.stalls += 1
        if _on_structure(body):
            copy.standing.append((stall_s, math.inf, rob.name, body))

    def _others_standing(
        self, copy: _Copy, rob: FleetRobot, t0: float, t1: float
    ) -> list[StanceState]:
        """Stances other robots hold on the copy at some time in [t0, t1)."""
        return [s for a, b, name, s in copy.standing if name != rob.name and a < t1 and t0 < b]

    def _prune_standing(self, copy: _Copy) -> None:
        """Forget stances that ended before every working robot's clock: no cycle still to
        be scheduled on the copy can overlap them (each starts at its robot's clock or later)."""
        clocks = [r.clock_s for r in self.robots if r.copy_id == copy.placed.copy_id and r.alive]
        if clocks:
            now = min(clocks)
            copy.standing = [x for x in copy.standing if x[1] > now]

    def _unstable_stance(
        self,
        copy: _Copy,
        rob: FleetRobot,
        reply: CycleReply,
        start_s: float,
        block: tuple[int | None, BlockPlacement] | None,
    ) -> StanceState | None:
        """The first stance of the cycle (scheduled at ``start_s``) that stands on the
        structure where it does not carry the robot together with every other robot standing
        on it meanwhile: the stances before the gesture on the structure as built, those after
        it with the block placed too. None without a judge or when all stand."""
        if self.judge is None:
            return None
        self._prune_standing(copy)
        before: list[StanceState] = []
        after: list[StanceState] = []
        others_before: list[list[StanceState]] = []
        others_after: list[list[StanceState]] = []
        seen: dict[str, int] = {}
        placed = False
        t = start_s
        for st in reply.steps:
            t0, t = t, t + st.duration_s
            if st.kind in ("place", "support"):
                placed = True
            if not _on_structure(st.stance):
                continue
            stances, others = (after, others_after) if placed else (before, others_before)
            key = f"{placed}:{st.stance.model_dump_json()}"
            meanwhile = self._others_standing(copy, rob, t0, t)
            if key in seen:  # one check per stance, with everyone who stands meanwhile
                known = others[seen[key]]
                known += [s for s in meanwhile if s not in known]
                continue
            seen[key] = len(stances)
            stances.append(st.stance)
            others.append(meanwhile)
        landed = tuple((int(i), int(j), int(k)) for i, j, k in reply.landed_cells.tolist())
        states: list[
            tuple[list[tuple[str, tuple[Cell, ...]]], list[StanceState], list[list[StanceState]]]
        ] = [(list(copy.built), before, others_before)]
        if block is not None:
            states.append(
                (
                    [*copy.built, (f"{len(copy.built)}:{block[1].block}", landed)],
                    after,
                    others_after,
                )
            )
        for blocks, stances, others in states:
            if stances and blocks:
                bad = self.judge(blocks, stances, others)
                if bad is not None:
                    return stances[bad]
        return None

    def raise_pad(self, rob: FleetRobot, k_top: int) -> bool | Literal["stalled"] | None:
        """Climb plates onto the robot's column until its top is at course ``k_top``, course
        by course: the plates that close what the structure leaves open (``ColumnPlan.plates``;
        the blocks a dragged column reclassified are placed in their own tiers, first), each
        cycle ending on the column top it made. As ``run_cycle`` answers (None: a plate would
        start after the robot drops out); False where a course stays open: the column stops
        there for this block (``StructureOutcome.column_stops``; why in ``last_reason``; a
        later block tries again, the world having changed)."""
        copy = self.copies[rob.copy_id]
        out = self.outcomes[rob.copy_id]
        while rob.pad_top < k_top:
            course = rob.pad_top
            plates = rob.column.plates(course) if rob.column is not None else []
            for plate in plates:
                cells = {(int(i), int(j), int(k)) for i, j, k in block_cells(plate).tolist()}
                level = next_level(rob.stripe, copy.cells | cells, rob.pad_top)
                done = self.run_cycle(
                    rob, plate, None, column_stance(rob.stripe, level), report=False
                )
                if done is False:
                    self._stop_column(rob, out, course, self.last_reason)
                    return False
                if done is not True:
                    return done
                if rob.body is not None:  # it stalled on the way back from the plate
                    return "stalled"
            level = next_level(rob.stripe, copy.cells, course)
            if level <= course:
                self._stop_column(
                    rob, out, course, "the structure blocks that close it are not placed"
                )
                return False
            rob.pad_top = max(rob.pad_top, level)  # the structure closed it, or its plates did
        return True

    def _stop_column(self, rob: FleetRobot, out: StructureOutcome, course: int, why: str) -> None:
        """The robot's column could not rise past ``course`` (``raise_pad``)."""
        out.column_stops.append((rob.name, course, why))
        self.last_reason = f"its climb plate could not be placed at course {course}: {why}"

    def _climb_for(
        self, rob: FleetRobot, copy: _Copy, u: int
    ) -> tuple[bool | Literal["stalled"] | None, StanceState | None, StanceState | None]:
        """Before unit ``u``: the column raised as far as the block needs (``raise_pad``'s
        answer), the stance its cycle ends at when that cycle climbs (None: back where it
        started), and where it ends instead if the twin finds no such cycle (None: nowhere).
        A block its column reclassified is placed from the column top at its lowest course,
        and the walk home ends on the column top above it. A robot that has not climbed onto
        its pedestal yet lays from the ground a block out of reach below the pedestal's top
        (``PLACE_REACH_BELOW_VOXELS``), and one no higher than the top, climbing onto the
        column on the way home where the courses it built make a staircase (the tiers are
        gated: the courses below are complete), else from the ground too. Any other block is
        placed from the column top at its top course, the first one to need the column
        climbing onto it; where the column stops below that course, from the top it has."""
        b = copy.units[u]
        cells = block_cells(b)
        if copy.column_owner.get(u) == rob.index:
            raised = self.raise_pad(rob, int(cells[:, 2].min()))
            landed = {(int(i), int(j), int(k)) for i, j, k in cells.tolist()}
            level = next_level(rob.stripe, copy.cells | landed, rob.pad_top)
            return raised, column_stance(rob.stripe, level), None
        k_top = int(cells[:, 2].max())
        if not rob.mounted:
            if int(cells[:, 2].min()) < rob.pad_top + PLACE_REACH_BELOW_VOXELS:
                return True, None, None
            if k_top <= rob.pad_top:
                return True, column_stance(rob.stripe, rob.pad_top), rob.home
        raised = self.raise_pad(rob, k_top)
        if raised is True and not rob.mounted:
            return True, column_stance(rob.stripe, rob.pad_top), None
        if raised is False:
            # The column stopped below the block's top course (``column_stops``), but the
            # block may still be in reach from the top it has (Table 2.2: z = -1 to +2): the
            # robot tries it from where it stands, the twin validating every stance and
            # gesture, and the block is handed on only if that fails too.
            return True, None, None
        return raised, None, None

    # -- the main loop ------------------------------------------------------------------
    def _drop(self, rob: FleetRobot, detect_s: float | None = None) -> None:
        """The robot stops; its remaining blocks are auctioned to the robots still working
        (module docstring); after a stall, none starts before ``detect_s``."""
        if not rob.alive:
            return
        rob.alive = False
        copy = self.copies[rob.copy_id]
        alive = [o for o in self.robots if o.copy_id == rob.copy_id and o.alive]
        for wave in copy.waves:
            left = list(wave.pop(rob.index, ()))
            if not left:
                continue
            if not alive:
                for u in left:
                    self.outcomes[rob.copy_id].failed.append(
                        (copy.source[u], rob.name, "no robot of the structure is left to place it")
                    )
                continue
            for u in left:
                owner = min(alive, key=lambda o: (self._bid(o, copy.units[u]), o.index))
                wave.setdefault(owner.index, deque()).append(u)
                if detect_s is not None:
                    copy.not_before[u] = detect_s
                self.reassigned += 1
            for q in wave.values():  # keep the certified order within the tier
                ordered = sorted(q)
                q.clear()
                q.extend(ordered)

    def _hand_on(self, copy: _Copy, rob: FleetRobot, u: int) -> bool:
        """Unit ``u``, which ``rob`` could not place, to the lowest bidder among the copy's
        working robots that have not tried it, in the current tier (module docstring); False,
        nothing changed, where there is none. A unit a column reclassified stays its column's
        robot's."""
        tried = copy.tried.setdefault(u, set())
        tried.add(rob.index)
        if copy.column_owner.get(u) is not None:
            return False
        able = [
            o for o in self.robots
            if o.copy_id == rob.copy_id and o.alive and o.index not in tried
        ]  # fmt: skip
        if not able:
            return False
        owner = min(able, key=lambda o: (self._bid(o, copy.units[u]), o.index))
        queue = copy.waves[copy.tier].setdefault(owner.index, deque())
        queue.append(u)
        ordered = sorted(queue)  # the certified order within the tier
        queue.clear()
        queue.extend(ordered)
        self.outcomes[rob.copy_id].handed_on += 1
        return True

    @staticmethod
    def _bid(rob: FleetRobot, block: BlockPlacement) -> float:
        """A robot's price for a block, seconds: its distance to the block (from its stock
        stripe, cells) at BID_S_PER_CELL, plus its clock (when it is free)."""
        cells = block_cells(block)
        ci, cj = float(cells[:, 0].mean()), float(cells[:, 1].mean())
        distance = abs(rob.stripe.pad_i - ci) + abs(rob.stripe.pad_j - cj)
        return distance * BID_S_PER_CELL + rob.clock_s

    def _advance_tiers(self) -> None:
        for copy in self.copies.values():
            while copy.tier < len(copy.waves) and not any(copy.waves[copy.tier].values()):
                copy.tier += 1
                copy.release_s = max(copy.release_s, copy.tier_end_s)

    def _report_stuck(self) -> None:
        """Every unit no robot can start (its robots gone, or waiting on blocks that will not
        come) reported, so that no block is left unaccounted for."""
        for rob in self.robots:
            copy = self.copies[rob.copy_id]
            for wave in copy.waves[copy.tier :]:
                for u in wave.get(rob.index, ()):
                    if u in copy.done:
                        continue
                    waits = sorted(copy.source[v] for v in copy.deps[u] - copy.done)
                    why = (
                        f"never started: it waits on blocks {waits} that were not placed"
                        if waits
                        else "never started: its tier was not released"
                    )
                    self.outcomes[rob.copy_id].failed.append((copy.source[u], rob.name, why))
                    copy.done.add(u)

    def run(self) -> None:
        total = sum(len(c.units) for c in self.copies.values())
        # one unit, one hand-on (at most one per robot and unit) or one drop-out per pass
        for _ in range(total * (len(self.robots) + 1) + 2 * len(self.robots) + 1):
            self._advance_tiers()
            ready = [
                r for r in self.robots
                if r.alive and (c := self.copies[r.copy_id]).tier < len(c.waves)
                and (q := c.waves[c.tier].get(r.index)) and c.ready(q[0])
            ]  # fmt: skip
            if not ready:
                self._report_stuck()
                return
            rob = min(ready, key=lambda r: (r.clock_s, r.name))
            copy = self.copies[rob.copy_id]
            if rob.drop_s is not None and max(rob.clock_s, copy.release_s) >= rob.drop_s:
                self._drop(rob)
                continue
            queue = copy.waves[copy.tier][rob.index]
            u = queue.popleft()
            b = copy.units[u]
            raised, home, fallback = self._climb_for(rob, copy, u)
            done = (
                self.run_cycle(rob, b, u, home, fallback, report=False)
                if raised is True
                else raised
            )
            if done is None:  # it would start after the robot drops out
                queue.appendleft(u)
                self._drop(rob)
                continue
            if rob.body is not None:  # it stalled: its work, this block too if it is not
                if done == "stalled":  # placed, goes to auction once the heartbeat times out
                    queue.appendleft(u)
                else:
                    copy.done.add(u)
                self._drop(rob, detect_s=rob.clock_s + HEARTBEAT_TIMEOUT_S)
                continue
            if done is False and self._hand_on(copy, rob, u):
                continue
            copy.done.add(u)
            if done is True and copy.column_owner.get(u) == rob.index:
                out = self.outcomes[rob.copy_id]
                if copy.source[u] not in out.reclassified:
                    out.reclassified.append(copy.source[u])
            if done is False:
                self.outcomes[rob.copy_id].failed.append(
                    (copy.source[u], rob.name, self.last_reason)
                )


def simulate(
    layout: Layout,
    planner: CyclePlanner,
    drop_s: Mapping[str, float] | None = None,
    real_mode: bool | None = None,
    on_placed: OnPlaced | None = None,
    sequential: bool = False,
    judge: StanceJudge | None = None,
    stall_s: Mapping[str, float] | None = None,
) -> FleetResult:
    """Build every structure of ``layout`` with its fleet on one clock (module docstring).
    drop_s: robot name -> the simulated time it drops out (at home, after its cycle);
    stall_s: robot name -> the simulated time it stalls (dead, mid-cycle); real_mode: force
    step-on mode on or off for every robot (None: each structure's own flag); sequential: one
    robot of a structure moves at a time (Fig. 6.8's sequential modes; the structures still
    run side by side); judge: the stance check (None: stances are not checked)."""
    t0 = time.perf_counter()
    sim = _Sim(layout, planner, drop_s or {}, real_mode, on_placed, sequential, judge, stall_s)
    sim.run()
    events = tuple(sorted(sim.events, key=lambda e: (e.time_s, e.robot)))
    end = max((e.time_s + e.duration_s for e in events), default=0.0)
    return FleetResult(
        events, tuple(sim.outcomes.values()), sim.conflicts, sim.feed_waits,
        sim.stance_rejections, sim.reassigned, end,
        time.perf_counter() - t0, sim.cycles,
    )  # fmt: skip


def occupancy_clashes(events: Sequence[FleetEvent]) -> list[tuple[str, str, float]]:
    """Pairs of robots standing in one column at one time: (robot, robot, time). Each event's
    stance is held from the event's end to the next event's start of the same robot (and the
    moving span of an event covers the stances before and after it)."""
    spans: dict[str, list[tuple[float, float, set[Column]]]] = {}
    by_robot: dict[str, list[FleetEvent]] = {}
    for e in events:
        by_robot.setdefault(e.robot, []).append(e)
    for robot, evs in by_robot.items():
        evs.sort(key=lambda e: e.time_s)
        prev: set[Column] | None = None
        out: list[tuple[float, float, set[Column]]] = []
        for e in evs:
            cols = stance_columns(e.stance)
            out.append((e.time_s, e.time_s + e.duration_s, cols | (prev or set())))
            prev = cols
        spans[robot] = out
    clashes: list[tuple[str, str, float]] = []
    names = sorted(spans)
    for a_i, a in enumerate(names):
        for b in names[a_i + 1 :]:
            for s0, s1, ca in spans[a]:
                for t0, t1, cb in spans[b]:
                    if s0 < t1 and t0 < s1 and ca & cb:
                        clashes.append((a, b, max(s0, t0)))
    return clashes
