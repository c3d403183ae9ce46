"""The building-sequence executor (§4.6, §5.1.2): one structure, one or more robots in turn.

Each block of the sequence (after the stagger pass, ``services.twin.stagger``) is one cycle of
the robot whose turn it is (round-robin, one robot moving at a time on one simulated clock,
§5.1.2's "one robot plays at a time in the executor"):

1. **stock.** Every robot draws from its own *stock stripe* (§5.1.2's work partition): a 2x2
   pad flush against one face of the structure's footprint (robot r takes
   ``BuildSettings.stock_faces[r % len]``), centred on it, the robot standing on it facing the
   structure with the stock presented behind it. The pad is the *climb column* of Fig. 5.3d:
   before a block whose top course is k, a robot whose pad is lower first raises it with 2x2
   climb plates it places like any block (*supports*), so the pad top stays flush with the
   working course (a voxel above the bottom of a two-course block) and the robot never has to
   climb more than the catalog's risers;
2. **pickup** from behind, a fixed gesture (``PICKUP_MOVES``, ``PICKUP_S``);
3. **walk**, carrying, and **place**: ``choose_placement`` picks the family against the world
   as built so far plus the other robots' bodies and plans the walk; every carried
   orientation the feed can present is tried (§4.5.1: the feed presents the block in the
   orientation Eq. 4.1 asks for);
4. **return.** In real mode (a per-robot flag, §5.1.2) the robot first steps back onto the
   placed block, a 2x1 tread on its top, and then walks home; the whole path (place, step on,
   return) must validate, else it falls back to the plain return walk. Off real mode it
   always walks straight back to its stock pad.

**Skins** (§5.2.3). With a skin layout, each wall panel goes into the world at the first
moment its cells all stand and its plate's volume (``panel_slabs``) is free of climb plates
and robots, unless a block already covers the stance it is placed from
(``proto.skins.stance_cover_cells``: then it is walled in and reported); top skins go in once
every block is down. From then on its plate is an obstacle nothing stands on, for every
walk, stance and carried block. No robot time is charged for a panel: the twin has no
validated panel gesture yet, so panels are set, not placed.

A block with no feasible family is recorded in ``BuildResult.failed`` and the build goes on;
a robot that cannot get home is *stranded* and its later blocks fail with that reason.
Durations: every locomotion action its ``duration_s`` (9.0 s, §6.5.1), the gestures theirs.

Pure module: no zenoh, no I/O.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Final, Literal

from proto.catalog import block as catalog_block
from proto.lattice import HALF_VOXELS_PER_VOXEL
from proto.messages import BlockPlacement
from proto.skins import Panel, SkinLayout, stance_cover_cells, volume_cells
from services.twin.locomotion import NOMINAL_MOVE_S
from services.twin.placement import (
    PlacementChoice,
    PlacementSettings,
    choose_placement,
    symmetry_period,
    walk_stances,
)
from services.twin.stagger import Cell, auto_order, cells_of, expand_chains, stagger_order
from services.twin.stance import Goal, PlanSettings, Step, plan
from services.twin.timeline import BuildResult, Event, EventKind, FailedBlock, Placement
from services.twin.world import (
    STANCE_HEADROOM_HALF_VOXELS,
    Foot,
    Slab,
    Stance,
    World,
)

PICKUP_S: Final[float] = NOMINAL_MOVE_S
"""Duration of the pickup from behind: one movement, 9.0 s (§2.2, §6.5.1)."""

PICKUP_MOVES: Final[int] = 1
"""Moves a pickup counts: one (§2.2's "Pick up / hand off" is one movement)."""

PLACE_S: Final[float] = NOMINAL_MOVE_S
"""Duration of the rotate-and-drop gesture: one movement, 9.0 s (§6.5.1)."""

PLACE_MOVES: Final[int] = 1
"""Moves a placement gesture counts: one (§6.5, "one move per 2x2 block")."""

CLIMB_PLATE: Final[str] = "2x2"
"""The block that raises a stock pad by one voxel (Fig. 5.3d's climb plate, sized to the pad)."""

PLATE_DROP_HEIGHTS: Final[tuple[int, ...]] = (-1, 0)
"""Drop heights a climb plate is placed at: from the structure's top or level with the pad,
never from below, where the robot would be left under a pad it cannot climb."""

GATE_RETRIES: Final[int] = 3
"""Choices retried, each with the last arrival stance barred, when the robot could not walk
home from it (Algorithm 3, line 20: the there-and-back gate)."""

STEP_ON_NODE_BUDGET: Final[int] = 8_000
"""A* budget of one step-on search: the tread is a few moves away, so a short search."""

Face = Literal["-x", "+x", "-y", "+y"]
"""A face of the structure's footprint a stock pad stands against."""


@dataclass(frozen=True)
class BuildSettings:
    """Executor settings; the defaults are §4.6's and §5.1.2's."""

    order: Literal["given", "auto"] = "given"
    """"given": the sequence as supplied (the planner's, §4.6); "auto": by height then across
    the layer (``stagger.auto_order``)."""
    stagger_pass: bool = True
    """Run the stagger topological pass over the sequence (§4.6's first gate)."""
    real_mode: bool | tuple[bool, ...] = False
    """Step back onto each placed block (§5.1.2); one flag for all robots or one per robot."""
    stock_faces: tuple[Face, ...] = ("-x", "+x", "-y", "+y")
    """The face each robot's stock pad stands against, robot r taking entry r % len."""
    stock_gap_cells: int = 0
    """Cells between the footprint and the pad (0: flush, as Fig. 5.3d's pedestal)."""
    climb_column: bool = True
    """Raise each pad with climb plates to the working course; off, the stock stays on the
    ground."""
    placement: PlacementSettings | None = None
    """Family selection settings (None: §4.6's)."""
    plan_settings: PlanSettings | None = None
    """Stance A* settings of the return walks (None: §4.4's)."""


def stock_stance(cells: Sequence[Cell], face: Face, gap: int, h: int = 0) -> Stance:
    """The pickup stance on the 2x2 pad against ``face`` of the cells' footprint: facing the
    structure, back foot (``feet[0]``, the moving one) at the outer edge."""
    i0, i1 = min(c[0] for c in cells), max(c[0] for c in cells)
    j0, j1 = min(c[1] for c in cells), max(c[1] for c in cells)
    ic, jc = (i0 + i1 + 1) // 2, (j0 + j1 + 1) // 2
    if face == "-x":
        back, front, heading = Foot(i0 - 2 - gap, jc - 1, h, 0), Foot(i0 - 1 - gap, jc - 1, h, 0), 0
    elif face == "+x":
        back, front, heading = Foot(i1 + 2 + gap, jc, h, 2), Foot(i1 + 1 + gap, jc, h, 2), 2
    elif face == "-y":
        back, front, heading = Foot(ic, j0 - 2 - gap, h, 1), Foot(ic, j0 - 1 - gap, h, 1), 1
    else:
        back, front, heading = Foot(ic - 1, j1 + 2 + gap, h, 3), Foot(ic - 1, j1 + 1 + gap, h, 3), 3
    return Stance((back, front), heading, 0)


def pad_cells(pickup: Stance) -> tuple[Cell, ...]:
    """The 2x2 pad under a pickup stance, at the layer just below its soles."""
    k = pickup.feet[0].h // HALF_VOXELS_PER_VOXEL - 1
    return tuple(sorted((i, j, k) for f in pickup.feet for i, j in f.stripe()))


def _raised(stance: Stance, dh: int) -> Stance:
    feet = tuple(replace(f, h=f.h + dh) for f in stance.feet)
    return Stance((feet[0], feet[1]), stance.heading, stance.moving)


def same_place(a: Stance, b: Stance) -> bool:
    """Whether two stances stand on the same stripes with the same heading (either parity)."""
    return a.heading % 4 == b.heading % 4 and {f.key for f in a.feet} == {f.key for f in b.feet}


def walk_to(
    world: World, start: Stance, home: Stance, settings: PlanSettings | None
) -> tuple[Step, ...] | None:
    """A walk (not carrying) from ``start`` onto ``home``'s stripes and heading, either foot
    planted last (the arrival's parity is free), or None."""
    if same_place(start, home):
        return ()
    for moving in (home.moving, 1 - home.moving):
        cand = Stance(home.feet, home.heading, moving)
        steps, arrival, _ = walk_stances(world, start, cand, None, settings)  # type: ignore[arg-type]
        if arrival is not None:
            return steps
    return None


def panel_slabs(panel: Panel) -> frozenset[Slab]:
    """A skin panel's plate as blocked slabs: both slabs of every neighbouring cell it lies in
    (``proto.skins.volume_cells``). The 12 mm plate fills only the face side of those cells,
    but a foot's stripe or a swung leg there would meet it, so the whole cell is refused."""
    return frozenset(
        (int(i), int(j), 2 * int(k) + d) for i, j, k in volume_cells(panel).tolist() for d in (0, 1)
    )


def body_slabs(stance: Stance) -> set[tuple[int, int, int]]:
    """A robot standing at ``stance`` as an obstacle for the others: its stripes up to the
    stance headroom, half-voxel slabs."""
    return {
        (i, j, s)
        for f in stance.feet
        for i, j in f.stripe()
        for s in range(f.h, f.h + STANCE_HEADROOM_HALF_VOXELS)
    }


@dataclass
class _Robot:
    """A robot's mutable state during the build."""

    rid: int
    stance: Stance
    pickup: Stance
    real_mode: bool
    stranded: str = ""

    def body_slabs(self) -> set[tuple[int, int, int]]:
        """The robot as an obstacle for the others (``body_slabs``)."""
        return body_slabs(self.stance)


def _tread_goals(cells: Sequence[Cell]) -> list[Foot]:
    """2x1 treads on the top of a placed block: every stripe of two top cells (§5.1.2)."""
    k_top = max(c[2] for c in cells)
    top = {(i, j) for i, j, k in cells if k == k_top}
    h = HALF_VOXELS_PER_VOXEL * (k_top + 1)
    goals = [Foot(i, j, h, 0) for i, j in sorted(top) if (i, j + 1) in top]
    goals += [Foot(i, j, h, 1) for i, j in sorted(top) if (i - 1, j) in top]
    return goals


@dataclass(frozen=True)
class CycleStep:
    """One move of a planned cycle: what, how long, and the stance it leaves the robot in."""

    kind: EventKind
    action: str
    duration_s: float
    stance: Stance


@dataclass(frozen=True)
class CyclePlan:
    """One robot's pickup-walk-place-return cycle for one block, planned against a world."""

    steps: tuple[CycleStep, ...]
    family: str
    landed: tuple[Cell, ...]
    walk_moves: int
    """Carried walk actions before the gesture."""
    stepped_on: bool

    @property
    def duration_s(self) -> float:
        return sum(st.duration_s for st in self.steps)

    @property
    def moves(self) -> int:
        """Every move: the pickup, each walk, step-on and return action, and the gesture."""
        return len(self.steps)


def select_placement(
    world: World, stance: Stance, home: Stance, name: str, cells: Sequence[Cell],
    orientation: int, *, support: bool, settings: BuildSettings,
) -> tuple[PlacementChoice, tuple[Step, ...]] | str:  # fmt: skip
    """``choose_placement`` behind Algorithm 3's there-and-back gate: a choice whose arrival
    stance has no walk home once the block is down is retried with that stance's stripes
    barred (up to GATE_RETRIES times). The choice and the walk home, or why not."""
    base = settings.placement or PlacementSettings()
    placement = replace(base, drop_heights=PLATE_DROP_HEIGHTS) if support else base
    barred: set[tuple[int, int, int]] = set()
    reason = ""
    for _ in range(GATE_RETRIES + 1):
        trial = world.with_slabs(blocked=barred) if barred else world
        choice = None
        for q in range(symmetry_period(name)):  # the feed presents what Eq. 4.1 asks for
            choice = choose_placement(
                trial, stance, cells, orientation, (orientation + q) % 4,
                block_name=name, settings=placement,
            )  # fmt: skip
            if choice.status == "placed":
                break
        if choice is None or choice.status != "placed" or choice.stance is None:
            return reason or (choice.reason if choice else "no orientation")
        landed = {(i, j, 2 * k + d) for i, j, k in choice.landing_cells for d in (0, 1)}
        after = world.with_slabs(landed)
        walk = walk_to(after, choice.stance, home, settings.plan_settings)
        if walk is not None:
            return choice, walk
        reason = "no placement stance with a walk back to the stock stripe"
        barred |= {(i, j, f.h + d) for f in choice.stance.feet for i, j in f.stripe()
                   for d in range(STANCE_HEADROOM_HALF_VOXELS)}  # fmt: skip
    return reason


def step_on_walks(
    world: World, stance: Stance, home: Stance, cells: Sequence[Cell], settings: BuildSettings
) -> tuple[tuple[Step, ...] | None, tuple[Step, ...] | None]:
    """§5.1.2's real mode: a walk onto a tread of the placed block and a walk home from it,
    both found, or (None, None). Of every tread with both walks, the one whose step-on and walk
    home take the least time (the first in ``_tread_goals``'s order on a tie): the thesis names
    no tread, and the first one found, taken before, was the lowest (i, j) on the block top
    wherever the robot stood (on the two-robot simple bench that made the step-on premium
    26.8 % of the sequential build instead of 17.8 %)."""
    base = settings.plan_settings or PlanSettings()
    short = replace(base, node_budget=STEP_ON_NODE_BUDGET)
    best: tuple[tuple[Step, ...], tuple[Step, ...]] | None = None
    best_s = 0.0
    for tread in _tread_goals(cells):
        if not world.stripe_legal(tread.stripe(), tread.h):
            continue
        on = plan(world, stance, Goal(tread), None, short)
        if on.status != "found":
            continue
        end = on.path[-1].stance if on.path else stance
        steps = walk_to(world, end, home, settings.plan_settings)
        if steps is None:
            continue
        total_s = sum(st.action.duration_s for st in (*on.path, *steps))
        if best is None or total_s < best_s:
            best, best_s = (on.path, steps), total_s
    return best if best is not None else (None, None)


def plan_cycle(
    world: World, stance: Stance, home: Stance, name: str, cells: Sequence[Cell],
    orientation: int, *, support: bool = False, real_mode: bool = False,
    settings: BuildSettings | None = None,
) -> CyclePlan | str:  # fmt: skip
    """One cycle (module docstring, steps 2-4) for the block ``name`` landing on ``cells``
    with yaw ``orientation``, by a robot standing at ``stance`` on its stock pad, ending at
    ``home``; ``world`` holds the built slabs and every other robot's body. A climb plate
    (``support``) drops only from the pad's level or a voxel above. The plan, or why none."""
    s = settings or BuildSettings()
    picked = select_placement(world, stance, home, name, cells, orientation, support=support,
                              settings=s)  # fmt: skip
    if isinstance(picked, str):
        return picked
    choice, walk = picked
    assert choice.stance is not None and choice.family is not None
    steps = [CycleStep("pickup", "pickup", PICKUP_S, stance)]
    steps += [CycleStep("walk", st.action.name, st.action.duration_s, st.stance)
              for st in choice.walk]  # fmt: skip
    landed = tuple(choice.landing_cells)
    steps.append(CycleStep("support" if support else "place", choice.family.name, PLACE_S,
                           choice.stance))  # fmt: skip
    stepped = False
    if real_mode and not support:
        after = world.with_slabs({(i, j, 2 * k + d) for i, j, k in landed for d in (0, 1)})
        on, walk_on = step_on_walks(after, choice.stance, home, landed, s)
        if on is not None and walk_on is not None:
            stepped, walk = True, walk_on
            steps += [CycleStep("step_on", st.action.name, st.action.duration_s, st.stance)
                      for st in on]  # fmt: skip
    steps += [CycleStep("return", st.action.name, st.action.duration_s, st.stance) for st in walk]
    return CyclePlan(tuple(steps), choice.family.name, landed, len(choice.walk), stepped)


class _Executor:
    """One build: the world, the clock, the robots and the records."""

    def __init__(
        self, blocks: Sequence[BlockPlacement], n_robots: int, s: BuildSettings,
        skin: SkinLayout | None = None,
    ) -> None:  # fmt: skip
        self.blocks, self.s = blocks, s
        self.slabs: set[tuple[int, int, int]] = set()
        self.panels: list[Panel] = list(skin.panels) if skin else []
        self.pending = [p for p, panel in enumerate(self.panels) if panel.face != "+z"]
        self.panel_slabs: set[Slab] = set()
        self.panels_set: list[tuple[int, float]] = []
        self.panels_late: list[tuple[int, str]] = []
        self.clock = 0.0
        self.events: list[Event] = []
        self.placements: list[Placement] = []
        self.failed: list[FailedBlock] = []
        every = [c for b in blocks for c in cells_of(b)] or [(0, 0, 0)]
        flags = s.real_mode if isinstance(s.real_mode, tuple) else (s.real_mode,) * n_robots
        self.robots: list[_Robot] = []
        for r in range(n_robots):
            pick = stock_stance(every, s.stock_faces[r % len(s.stock_faces)], s.stock_gap_cells)
            real = bool(flags[r]) if r < len(flags) else False
            self.robots.append(_Robot(r, pick, pick, real))

    def world_for(self, rid: int) -> World:
        """The built world plus every other robot's body and the panels set so far
        (obstacles nothing stands on)."""
        blocked = set(self.panel_slabs)
        for other in self.robots:
            if other.rid != rid:
                blocked |= other.body_slabs()
        return World(frozenset(self.slabs), frozenset(blocked))

    def stands(self, cells: Iterable[Sequence[int]]) -> bool:
        """Whether every one of these cells has been placed."""
        return all((int(i), int(j), 2 * int(k)) in self.slabs for i, j, k in cells)

    def set_panels(self, final: bool = False) -> None:
        """Set every pending wall panel whose moment has come (module docstring); with
        ``final``, the top skins too, and report the wall panels still waiting."""
        bodies = set().union(*(r.body_slabs() for r in self.robots))
        waiting: list[int] = []
        for p in self.pending:
            panel = self.panels[p]
            if not self.stands(panel.cells):
                waiting.append(p)
                continue
            cover = [c for c in stance_cover_cells(panel) if self.stands([c])]
            if cover:
                self.panels_late.append(
                    (p, f"walled in: the block at {cover[0]} covers its stance")
                )
                continue
            plate = panel_slabs(panel)
            if plate & (self.slabs | bodies):
                waiting.append(p)
                continue
            self.panel_slabs |= plate
            self.panels_set.append((p, self.clock))
        self.pending = waiting
        if not final:
            return
        for p in waiting:
            why = (
                "a climb plate or a robot stood in its plate's volume to the end"
                if self.stands(self.panels[p].cells)
                else "its cells never all stood"
            )
            self.panels_late.append((p, why))
        self.pending = []
        for p, panel in enumerate(self.panels):
            if panel.face == "+z":
                self.panel_slabs |= panel_slabs(panel)
                self.panels_set.append((p, self.clock))

    def emit(self, rob: _Robot, kind: EventKind, action: str, dur: float, stance: Stance,
             block: int | None, cells: tuple[Cell, ...] = ()) -> None:  # fmt: skip
        self.events.append(Event(self.clock, dur, rob.rid, kind, action, stance, block, cells))
        self.clock += dur
        rob.stance = stance

    def walk_home(self, rob: _Robot, world: World, home: Stance) -> tuple[Step, ...] | None:
        """The walk from where the robot stands to ``home`` exactly, or None."""
        return walk_to(world, rob.stance, home, self.s.plan_settings)

    def cycle(self, rob: _Robot, idx: int | None, name: str, cells: Sequence[Cell],
              orientation: int, home: Stance | None = None) -> bool:  # fmt: skip
        """Pickup, walk, place and return (to ``home``, default the robot's pickup stance, which
        it becomes) for one block; False (and recorded) if it fails."""
        if rob.stranded:
            self.failed.append(FailedBlock(idx, name, rob.rid, rob.stranded))
            return False
        if not same_place(rob.stance, rob.pickup):  # a return that failed last cycle: try it again
            back = self.walk_home(rob, self.world_for(rob.rid), rob.pickup)
            if back is None:
                rob.stranded = "the robot is stranded: no walk back to its stock stripe"
                self.failed.append(FailedBlock(idx, name, rob.rid, rob.stranded))
                return False
            for st in back:
                self.emit(rob, "return", st.action.name, st.action.duration_s, st.stance, idx)
        target_home = home or rob.pickup
        planned = plan_cycle(
            self.world_for(rob.rid), rob.stance, target_home, name, cells, orientation,
            support=idx is None, real_mode=rob.real_mode, settings=self.s,
        )  # fmt: skip
        if isinstance(planned, str):
            self.failed.append(FailedBlock(idx, name, rob.rid, planned))
            return False
        start, n0 = self.clock, len(self.events)
        for step in planned.steps:
            landed = planned.landed if step.kind in ("place", "support") else ()
            self.emit(rob, step.kind, step.action, step.duration_s, step.stance, idx, landed)
        self.slabs |= {(i, j, 2 * k + d) for i, j, k in planned.landed for d in (0, 1)}
        rob.pickup = target_home
        self.set_panels()
        own = self.events[n0:]
        moves = (
            PICKUP_MOVES + PLACE_MOVES + sum(e.kind in ("walk", "step_on", "return") for e in own)
        )
        n_back = sum(e.kind in ("step_on", "return") for e in own)
        self.placements.append(Placement(
            idx, name, rob.rid, planned.family, planned.landed, moves, planned.walk_moves,
            n_back, planned.stepped_on, start, self.clock,
        ))  # fmt: skip
        return True

    def raise_pad(self, rob: _Robot, k_target: int) -> None:
        """Climb plates onto the robot's pad until its top is at course ``k_target``."""
        for _ in range(max(0, k_target - rob.pickup.feet[0].h // HALF_VOXELS_PER_VOXEL)):
            raised = _raised(rob.pickup, HALF_VOXELS_PER_VOXEL)
            if not self.cycle(rob, None, CLIMB_PLATE, pad_cells(raised), 0, home=raised):
                return


def build_structure(
    blocks: Sequence[BlockPlacement], robots: int = 1, settings: BuildSettings | None = None,
    skin: SkinLayout | None = None,
) -> BuildResult:  # fmt: skip
    """Build ``blocks`` with ``robots`` robots taking turns (module docstring); every block is
    placed or reported in ``failed``, never raised. A chain is placed as its members
    (``stagger.expand_chains``), each one placement of the chain's sequence index. With
    ``skin``, its panels are set as the build reaches them (module docstring)."""
    t0 = time.perf_counter()
    s = settings or BuildSettings()
    if robots < 1:
        raise ValueError(f"a build needs at least one robot, not {robots}")
    units, source = expand_chains(blocks)
    base = auto_order(units) if s.order == "auto" else list(range(len(units)))
    order = [base[i] for i in stagger_order([units[i] for i in base])] if s.stagger_pass else base
    ex = _Executor(units, robots, s, skin)
    starts = tuple(r.stance for r in ex.robots)
    for turn, u in enumerate(order):
        rob = ex.robots[turn % robots]
        b = units[u]
        cells = cells_of(b)
        if s.climb_column:
            # To the block's top course, so that the structure it leaves stands at most a
            # voxel above the pad (a two-course block placed from a pad at its bottom course
            # would leave the next climb plate two voxels below every stance).
            ex.raise_pad(rob, max(c[2] for c in cells))
        if catalog_block(b.block).n_cells != len(cells):  # pragma: no cover - catalog invariant
            raise ValueError(f"block {source[u]} is not a catalog block")
        ex.cycle(rob, source[u], b.block, cells, b.yaw_quarter_turns)
    ex.set_panels(final=True)
    done = sum(p.block is not None for p in ex.placements)
    moves = sum(p.moves for p in ex.placements)
    return BuildResult(
        tuple(ex.events), tuple(ex.placements), tuple(ex.failed),
        tuple(source[u] for u in order), starts, moves, done, len(ex.placements) - done,
        ex.clock, time.perf_counter() - t0,
        moves / done if done else 0.0, ex.clock / done if done else 0.0, len(units),
        tuple(ex.panels_set), tuple(ex.panels_late),
    )  # fmt: skip
