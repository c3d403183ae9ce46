"""The studio: a viser page where the pipeline runs, a client of the services like any other.

``Studio(client)`` opens a viser server on 127.0.0.1 (a free port unless one is named) and
builds the page: a benchmark structure (or an uploaded mesh) voxelised by the voxeliser; a
block pattern from the planner analysed by the stability service at the T_snap of a slider,
each block on the green-to-magenta verdict ramp with an inspector; a plan job with its
progress bar; and a build timeline (step slider, Play, Pause, speed): the twin's build of
the plan, move by move, the robots (drawn simplified: two foot pads and a body) walking and
the blocks appearing as they are placed, or the planned blocks one per step when no twin is
up. A village: copies of the planned structure duplicated, moved and turned, laid out by the
fleet's ``scene`` and built by its ``build`` job, every robot on one clock, each block in the
colour of the robot that placed it (Fig. 5.2). A hardware toggle links a robot to the bridge
(dry run by default: the bridge prints each packet instead of sending it) and mirrors the
page's playback to it: each move of the timeline's first robot, once and in order, published
on the studio's robot topic that the bridge relays, playback waiting whenever the robot falls
MIRROR_AHEAD_MAX commands behind; the link's state shows on the page, with Resume when the
robot paused. Every number on the page came back over the bus; the studio computes none.

Threads: viser runs button callbacks on its thread pool. One action runs at a time (``busy``
in ``state``); a click while another action runs is answered with a message, not queued.
Playback runs on a thread of its own, bounded by the timeline's steps; the link's state is
polled on another while the hardware toggle is on.
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
import time
from pathlib import PurePath
from typing import Any, Final, Literal

import numpy as np
import viser
from numpy.typing import NDArray

from deploy.site import free_loopback_port
from proto import codec, keys
from proto.bridge import LINK, RESUME_ROBOT, LinkRequest, RobotRequest
from proto.bridge import STATUS as BRIDGE_STATUS
from proto.bus import put_commands
from proto.catalog import placement_cells
from proto.client import Client
from proto.errors import LatticeTwinError, ServiceUnavailable
from proto.evolver import EVOLVE, SUPPORTS, EvolveReply, EvolveRequest, SupportsRequest
from proto.fleet import BUILD as FLEET_BUILD
from proto.fleet import (
    SCENE,
    FleetBuildReply,
    FleetBuildRequest,
    Pose,
    SceneRequest,
    SceneStructure,
    VillageScene,
)
from proto.lattice import SNAP_FIT_FRESH_N
from proto.messages import Empty, Progress, Structure, VoxelGrid
from proto.planner import PATTERN, PLAN, PatternRequest, PlanReply, PlanRequest
from proto.stability import ANALYSE, AnalyseReply, AnalyseRequest, SolveSettings, StructureInput
from proto.twin import BUILD, ROBOT_TOPIC, BuildReply, BuildRequest, RobotEvent
from proto.voxeliser import MESH_FILE_TYPES, STRUCTURES, VOXELISE, VoxeliseReply, VoxeliseRequest
from services.studio.scene import (
    LOADED_RGB,
    SELECTED_RGB,
    BlockCells,
    block_order_steps,
    box_mesh,
    cell_centres_m,
    event_blocks,
    event_steps,
    focus_block,
    footprint_pads,
    inspector_markdown,
    next_copy_offset,
    placed_scales,
    robot_boxes,
    robot_colours,
    stances_at,
    structure_blocks,
    verdict_blocks,
    verdict_colours,
    verdict_summary,
    with_placed_extras,
)

STUDIO_SOURCE: Final[str] = "studio"
"""The key chunk the page publishes its mirrored robot events under (a bridge command
source, ``proto.bridge.COMMAND_SOURCES``)."""

DEFAULT_HOST: Final[str] = "127.0.0.1"
"""The studio binds to loopback unless told otherwise (viser's own default is 0.0.0.0)."""

DEFAULT_STRUCTURE: Final[str] = "simple-bench"
"""The benchmark the dropdown opens on: the smallest full benchmark of Table D.3."""

PATTERN_STRATEGIES: Final[tuple[str, ...]] = ("greedy", "ilp")
"""The planner's block patterns (§3.2.2): greedy layer by layer, or the staggered MIP."""

SUPPORT_MODES: Final[tuple[str, ...]] = ("tree", "columns")
"""The evolver's support material (§3.2.1): a branching tree or simple columns."""

PATTERN_TIME_LIMIT_S: Final[float] = 10.0
"""Time limit of the pattern MIP (the demo's; small benchmarks solve in about a second)."""

PLAN_TIMEOUT_S: Final[float] = 900.0
"""How long the studio follows a plan job before giving up (the demo's job timeout)."""

T_SNAP_RANGE_N: Final[tuple[float, float, float]] = (1.0, 100.0, 1.0)
"""T_snap slider (min, max, step) in newtons; the thesis sweeps 4 to 400 N (Figs. 3.6, 3.7)."""

DEFAULT_SPEED_STEPS_PER_S: Final[float] = 10.0
"""Playback speed the build timeline opens on: robot moves (or blocks) per second."""

MIN_SPEED_STEPS_PER_S: Final[float] = 0.1
MIN_TICK_S: Final[float] = 0.05
"""Playback redraws at most 20 times a second; faster speeds advance several steps a tick."""

MESH_UNITS: Final[tuple[str, ...]] = ("mm", "cm", "m", "in")
"""Units an uploaded mesh may be in (STL carries none)."""

VILLAGE_GAP_CELLS: Final[int] = 5
"""Clear cells a duplicated copy keeps from the others: one more than the fleet's 4 (its
stock stripes and walking lanes, §5.1.2), which refuses copies any closer."""

MAX_VILLAGE_COPIES: Final[int] = 8
"""Copies the page lays out at most (the fleet takes 64 per structure; the page stays light)."""

VILLAGE_ROBOTS: Final[tuple[int, int, int]] = (1, 4, 2)
"""Robots per copy: (min, max, initial)."""

HARDWARE_ROBOT: Final[str] = "studio"
"""The bridge's name for the robot the page links (its twin robot 0)."""

HARDWARE_URL: Final[str] = "ws://127.0.0.1:8765"
"""The robot's WebSocket the link field opens on: a robot or emulator on this machine (the
bridge connects elsewhere only to a URL its robots file names)."""

HARDWARE_POLL_S: Final[float] = 1.0
"""How often the page asks the bridge for the link's state while the toggle is on."""

MIRROR_ROBOT_ID: Final[int] = 1_000_000
"""The robot id of the page's mirrored events and of its link (the link's ``twin_robot``):
past any id a twin or fleet build numbers its robots with, so the robot follows the page's
playback alone, never a build the twin or fleet runs meanwhile."""

MIRRORED_TIMELINE_ROBOT: Final[int] = 0
"""The robot of the timeline the hardware mirrors (a build's first robot)."""

MIRROR_AHEAD_MAX: Final[int] = 32
"""Commands the robot's queue may hold before playback waits for it (the bridge queues 1024
at most and refuses the rest): the page never outruns the robot by more than this."""

MIRROR_WAIT_S: Final[float] = 600.0
"""How long playback waits for the robot's queue to drain before it stops (a paused robot
waits for Resume)."""

Stage = Literal["empty", "loaded", "analysed", "planned"]
HardwareMode = Literal["off", "dry_run", "hardware"]


def _set_value(handle: Any, value: float | str | bool) -> None:
    """Set a GUI input's value from the server (viser's typed property reads as read-only
    to mypy through its props mixins)."""
    handle.value = value


@dataclasses.dataclass(frozen=True)
class StudioState:
    """What the page shows, for tests and tools; a snapshot, replaced on every change.

    stage: how far the pipeline has run. n_cells: voxels drawn. n_blocks: blocks of the
    layout (analysed) or the plan (planned). failing: blocks the last verdict fails.
    support_voxels: support material the evolver added under the analysed layout.
    t_snap_n: the T_snap of the last verdict, newtons. plan_fraction: the plan job's progress,
    0..1. timeline: "robots" when the twin built the plan (a step is one robot move), "blocks"
    when no twin is up (a step is one block), "fleet" for a village (a step is one move of any
    robot). step: where the timeline is, of n_steps; placed: blocks standing at that step.
    copies: the village's copies laid out (0: none yet). hardware: the link's mode;
    link_connected, link_paused: the robot's link as the bridge last said; relayed: commands
    the bridge took for it (sent or printed), acked: those the robot finished. busy: the
    running action, or "". message: the last outcome in words; error: the last failure, or "".
    """

    stage: Stage = "empty"
    structure: str = ""
    n_cells: int = 0
    n_blocks: int = 0
    failing: int = 0
    support_voxels: int = 0
    t_snap_n: float = SNAP_FIT_FRESH_N
    plan_fraction: float = 0.0
    buildable: bool | None = None
    timeline: Literal["", "robots", "blocks", "fleet"] = ""
    step: int = 0
    n_steps: int = 0
    placed: int = 0
    playing: bool = False
    copies: int = 0
    hardware: HardwareMode = "off"
    link_connected: bool = False
    link_paused: bool = False
    relayed: int = 0
    acked: int = 0
    busy: str = ""
    message: str = ""
    error: str = ""


class Studio:
    """The studio page over one bus client. ``stop`` ends playback and the web server.

    host, port: where the page is served (port None: a free one). structure: the benchmark the
    dropdown opens on. plan_timeout_s: how long a plan job is followed, seconds.
    """

    def __init__(
        self,
        client: Client,
        host: str = DEFAULT_HOST,
        port: int | None = None,
        structure: str = DEFAULT_STRUCTURE,
        plan_timeout_s: float = PLAN_TIMEOUT_S,
    ) -> None:
        self.client = client
        self.plan_timeout_s = plan_timeout_s
        self._state = StudioState()
        self._state_lock = threading.Lock()
        self._action = threading.Lock()
        self._stop_play = threading.Event()
        self._player: threading.Thread | None = None
        self._grid: VoxelGrid | None = None
        self._layout: Structure | None = None
        self._verdict: AnalyseReply | None = None
        self._drawn: BlockCells | None = None
        self._colours: NDArray[np.uint8] | None = None
        self._mesh: viser.BatchedMeshHandle | None = None
        self._robots: viser.BatchedMeshHandle | None = None
        self._events: list[RobotEvent] = []
        self._block_steps: NDArray[np.int64] = np.zeros(0, dtype=np.int64)
        self._n_planned = 0
        self._planned: Structure | None = None
        self._poses: list[Pose] = []
        self._footprints: list[tuple[int, int, int, int]] = []
        self._pads: viser.BatchedMeshHandle | None = None
        self._stop_poll = threading.Event()
        self._poller: threading.Thread | None = None
        self._mirrored_upto = 0
        """Timeline events already sent to the robot: it does each move once, in order."""
        listing = client.call(STRUCTURES, Empty()).structures
        names = [s.name for s in listing] or [DEFAULT_STRUCTURE]  # Table D.3, then the gen-*
        self.server = viser.ViserServer(
            host=host, port=port if port is not None else free_loopback_port(), verbose=False
        )
        self.server.gui.configure_theme(control_width="large", show_share_button=False)
        self._build_gui(names, structure if structure in names else names[0])

    # -- the page ------------------------------------------------------------------------

    def _build_gui(self, names: list[str], initial: str) -> None:
        gui = self.server.gui
        self._status = gui.add_markdown("Pick a structure and press **Load**.")
        with gui.add_folder("Structure"):
            self._structure = gui.add_dropdown("Benchmark", names, initial_value=initial)
            load = gui.add_button("Load")
            self._unit = gui.add_dropdown("Mesh unit", MESH_UNITS, initial_value="mm")
            upload = gui.add_upload_button("Upload mesh", mime_type="*/*")
        with gui.add_folder("Stability"):
            self._pattern = gui.add_dropdown("Pattern", PATTERN_STRATEGIES, initial_value="greedy")
            lo, hi, step = T_SNAP_RANGE_N
            self._t_snap = gui.add_slider("T_snap (N)", lo, hi, step, SNAP_FIT_FRESH_N)
            analyse = gui.add_button("Analyse")
            self._support_mode = gui.add_dropdown("Supports", SUPPORT_MODES, initial_value="tree")
            supports = gui.add_button("Add supports")
            self._inspector = gui.add_markdown("No verdict yet.")
        with gui.add_folder("Plan"):
            plan = gui.add_button("Plan")
            evolve = gui.add_button("Evolve target")
            self._progress = gui.add_progress_bar(0.0)
        with gui.add_folder("Build"):
            self._step = gui.add_slider("Step", 0, 1, 1, 0, disabled=True)
            play = gui.add_button("Play")
            pause = gui.add_button("Pause")
            self._speed = gui.add_number(
                "Speed (moves/s)", DEFAULT_SPEED_STEPS_PER_S, min=0.5, max=200.0, step=0.5
            )
        with gui.add_folder("Village"):
            self._village = gui.add_markdown("Plan a structure, then duplicate it.")
            duplicate = gui.add_button("Duplicate")
            self._copy = gui.add_dropdown("Copy", ("1",), initial_value="1")
            self._move_by = gui.add_vector2("Move by (cells)", (0.0, 0.0), step=1.0)
            move = gui.add_button("Move")
            turn = gui.add_button("Turn 90°")
            remove = gui.add_button("Remove copy")
            lo_r, hi_r, initial_r = VILLAGE_ROBOTS
            self._village_robots = gui.add_number(
                "Robots per copy", initial_r, min=lo_r, max=hi_r, step=1
            )
            build_village = gui.add_button("Build village")
        with gui.add_folder("Hardware"):
            self._hw_url = gui.add_text("Robot URL", HARDWARE_URL)
            self._hw_token = gui.add_text("Token", "")
            self._hw_dry = gui.add_checkbox("Dry run", True)
            self._hw_mirror = gui.add_checkbox("Mirror to hardware", False)
            self._hw_status = gui.add_markdown("Link off.")
            self._resume = gui.add_button("Resume", disabled=True)

        @load.on_click
        def _(_: viser.GuiEvent[Any]) -> None:
            self._run("load", lambda: self.load(self._structure.value))

        @upload.on_upload
        def _(_: viser.GuiEvent[Any]) -> None:
            file = upload.value
            self._run("upload", lambda: self.load_mesh(file.content, file.name, self._unit.value))

        @analyse.on_click
        def _(_: viser.GuiEvent[Any]) -> None:
            self._run("analyse", self.analyse)

        @self._t_snap.on_update
        def _(_: viser.GuiEvent[Any]) -> None:
            if self._layout is not None and self.state.stage == "analysed":
                self._run("analyse", self._reanalyse, quiet=True)

        @supports.on_click
        def _(_: viser.GuiEvent[Any]) -> None:
            self._run("supports", self.add_supports)

        @plan.on_click
        def _(_: viser.GuiEvent[Any]) -> None:
            self._run("plan", self.plan)

        @evolve.on_click
        def _(_: viser.GuiEvent[Any]) -> None:
            self._run("evolve", self.evolve)

        @play.on_click
        def _(_: viser.GuiEvent[Any]) -> None:
            self.play()

        @pause.on_click
        def _(_: viser.GuiEvent[Any]) -> None:
            self.pause()

        @self._step.on_update
        def _(event: viser.GuiEvent[Any]) -> None:
            if event.client is not None:  # a drag in the page, not our own playback
                self.pause()
                self._show_step(int(self._step.value))

        @duplicate.on_click
        def _(_: viser.GuiEvent[Any]) -> None:
            self._run("village", self.duplicate)

        @move.on_click
        def _(_: viser.GuiEvent[Any]) -> None:
            di, dj = (round(float(v)) for v in self._move_by.value)
            self._run("village", lambda: self.move_copy(self._copy_index(), di, dj))

        @turn.on_click
        def _(_: viser.GuiEvent[Any]) -> None:
            self._run("village", lambda: self.turn_copy(self._copy_index()))

        @remove.on_click
        def _(_: viser.GuiEvent[Any]) -> None:
            self._run("village", lambda: self.remove_copy(self._copy_index()))

        @build_village.on_click
        def _(_: viser.GuiEvent[Any]) -> None:
            self._run("village build", self.build_village)

        @self._hw_mirror.on_update
        def _(_: viser.GuiEvent[Any]) -> None:
            self._run("hardware", self._apply_link)

        @self._hw_dry.on_update
        def _(_: viser.GuiEvent[Any]) -> None:
            if self.state.hardware != "off":
                self._run("hardware", self._apply_link)

        @self._resume.on_click
        def _(_: viser.GuiEvent[Any]) -> None:
            self._run("resume", self.resume_robot)

    @property
    def events(self) -> tuple[RobotEvent, ...]:
        """The timeline's events: the twin's build of the plan, or the fleet's village."""
        return tuple(self._events)

    @property
    def poses(self) -> tuple[Pose, ...]:
        """The village's copies as the fleet last accepted them (empty: none laid out)."""
        return tuple(self._poses)

    @property
    def url(self) -> str:
        """The page's address, http://HOST:PORT."""
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    @property
    def state(self) -> StudioState:
        with self._state_lock:
            return self._state

    def _set(self, **changes: Any) -> StudioState:
        with self._state_lock:
            self._state = dataclasses.replace(self._state, **changes)
            state = self._state
        text = f"**Error:** {state.error}" if state.error else state.message
        busy = f"*{state.busy}…*\n\n" if state.busy else ""
        self._status.content = busy + (text or " ")
        return state

    def _run(self, name: str, action: Any, quiet: bool = False) -> None:
        """Run one action unless another is running; its failure becomes the page's error."""
        if not self._action.acquire(blocking=False):
            if not quiet:
                self._set(message=f"busy with {self.state.busy}; try again when it ends")
            return
        try:
            self._set(busy=name, error="")
            action()
        except LatticeTwinError as exc:
            self._set(error=f"{name}: {exc}")
        finally:
            self._set(busy="")
            self._action.release()

    # -- actions: each a client call (or job) and a redraw ---------------------------------

    def pick(self, name: str) -> None:
        """Choose a structure in the Benchmark dropdown, as a user does (then press Load)."""
        _set_value(self._structure, name)

    def load(self, name: str) -> None:
        """Voxelise a benchmark structure (Table D.3) and show its cells."""
        self._show_grid(self.client.call(VOXELISE, VoxeliseRequest(structure=name)), name)

    def load_mesh(self, content: bytes, file_name: str, unit: str) -> None:
        """Voxelise an uploaded mesh (its type from the file name) and show its cells."""
        suffix = PurePath(file_name).suffix.lower().lstrip(".")
        if suffix not in MESH_FILE_TYPES:
            self._set(error=f"{file_name}: not one of {', '.join(MESH_FILE_TYPES)}")
            return
        request = VoxeliseRequest(mesh=content, file_type=suffix, unit=unit)
        self._show_grid(self.client.call(VOXELISE, request), PurePath(file_name).stem)

    def analyse(self) -> None:
        """Pattern the loaded cells (planner) and analyse the layout (stability)."""
        if self._grid is None:
            self._set(message="load a structure first")
            return
        pattern = self.client.call(
            PATTERN,
            PatternRequest(
                target=self._grid,
                name=self.state.structure,
                strategy=self._pattern.value,
                time_limit_s=PATTERN_TIME_LIMIT_S,
            ),
        )
        self._layout = pattern.structure
        self._set(support_voxels=0)
        self._reanalyse()
        untileable = int(pattern.untileable.shape[0])
        if untileable:
            self._set(message=f"{self.state.message}; {untileable} cells no block covers")

    def _reanalyse(self) -> None:
        """The current layout's verdict at the slider's T_snap, again until the slider rests."""
        assert self._layout is not None
        for _ in range(8):  # bounded: a slider dragged during a solve is caught up
            t_snap_n = float(self._t_snap.value)
            reply = self._verdict_of(self._layout, t_snap_n)
            blocks = verdict_blocks(reply)
            self._verdict = reply
            self._events = []
            self._show_robots(0)
            self._draw(blocks, verdict_colours(blocks, reply), np.ones(len(blocks.cells)))
            focus = focus_block(reply)
            if focus is not None:
                self._inspect(focus.block_id)
            self._set(
                stage="analysed",
                n_blocks=blocks.n_blocks,
                n_cells=len(blocks.cells),
                failing=len(reply.failing),
                t_snap_n=t_snap_n,
                step=0,
                n_steps=0,
                message=f"{self._pattern.value} layout: {verdict_summary(reply, t_snap_n)}",
            )
            if float(self._t_snap.value) == t_snap_n:
                return

    def add_supports(self) -> None:
        """Support blocks under the analysed layout from the evolver (§3.2.1: simple columns
        or a tree) until the verdict clears; the supported layout analysed again."""
        if self._layout is None or self.state.stage != "analysed":
            self._set(message="analyse a layout first")
            return
        mode = self._support_mode.value
        reply = self.client.call(
            SUPPORTS,
            SupportsRequest(
                structure=self._layout,
                mode=mode,
                t_snap_n=float(self._t_snap.value),
            ),
        )
        blocks = [*self._layout.blocks, *reply.supports]
        self._layout = self._layout.model_copy(update={"blocks": blocks})
        self._reanalyse()
        self._set(
            support_voxels=self.state.support_voxels + reply.support_voxels,
            message=(
                f"{self.state.message}; {reply.support_voxels} support voxels by {mode} "
                f"({reply.fraction:.0%} of the structure)"
                + ("" if reply.stable else f", still failing: {reply.reason}")
            ),
        )

    def set_t_snap(self, t_snap_n: float) -> None:
        """Move the T_snap slider (newtons), as a drag in the page does: an analysed layout
        is analysed again at the new capacity."""
        _set_value(self._t_snap, t_snap_n)

    def plan(self) -> None:
        """The planner's ``plan`` job (search), its progress on the bar; the plan's final
        structure analysed for its colours; then the twin's ``build`` job on the plan's blocks
        for the robots' timeline (blocks one per step when no twin is up)."""

        def summary(reply: PlanReply) -> str:
            verdict = "buildable" if reply.buildable else f"NOT buildable ({reply.cause})"
            return f"plan: {reply.blocks} blocks, coverage {reply.coverage:.0%}, {verdict}"

        self._planning_job("plan", summary)

    def evolve(self) -> None:
        """The evolver's ``evolve`` job (§3.4): the target probed, grown where it does not
        build and planned with the growth as scaffold; then shown and built as a plan is."""

        def summary(reply: EvolveReply) -> str:
            rules = ", ".join(reply.violations) or "none"
            return (
                f"evolve: {reply.outcome} (rules: {rules}), {reply.voxels_raw} -> "
                f"{reply.voxels_used} voxels, coverage of the original {reply.coverage:.0%}"
            )

        self._planning_job("evolve", summary)

    def _planning_job(self, kind: Literal["plan", "evolve"], summary: Any) -> None:
        """Run the planner's plan or the evolver's evolve job (search) on the loaded target,
        its progress on the bar, and show its structure as a plan (``_show_plan``)."""
        if self._grid is None:
            self._set(message="load a structure first")
            return
        t_snap_n = float(self._t_snap.value)
        fields = {"target": self._grid, "name": self.state.structure, "strategy": "search"}
        self._progress.animated = True

        def on_progress(p: Progress) -> None:
            _set_value(self._progress, round(100.0 * p.fraction_done, 1))
            self._set(plan_fraction=p.fraction_done, message=f"{kind} {p.stage}: {p.message}")

        try:
            reply: PlanReply | EvolveReply
            if kind == "plan":
                reply = self.client.run_job(
                    PLAN, PlanRequest(**fields, t_snap_n=t_snap_n), self.plan_timeout_s,
                    on_progress,
                )  # fmt: skip
            else:
                reply = self.client.run_job(
                    EVOLVE, EvolveRequest(**fields, t_snap_n=t_snap_n), self.plan_timeout_s,
                    on_progress,
                )  # fmt: skip
            self._show_plan(reply.structure, t_snap_n, reply.buildable, summary(reply), on_progress)
        finally:
            self._progress.animated = False

    def _show_plan(
        self,
        structure: Structure,
        t_snap_n: float,
        buildable: bool,
        summary: str,
        on_progress: Any,
    ) -> None:
        """A planned structure's verdict colours and the twin's build of it as the timeline
        (blocks one per step when no twin is up)."""
        blocks = structure_blocks(structure)
        verdict = self._verdict_of(structure, t_snap_n)
        try:
            build: BuildReply | None = self.client.run_job(
                BUILD,
                BuildRequest(name=self.state.structure, blocks=list(structure.blocks)),
                timeout_s=self.plan_timeout_s,
                on_progress=on_progress,
            )
        except ServiceUnavailable:
            build = None
        _set_value(self._progress, 100.0)
        self._events = list(build.events) if build is not None else []
        self._mirrored_upto = 0
        self._n_planned = blocks.n_blocks
        self._planned = structure
        self._clear_village()
        if build is not None:  # the climb plates the robots lay join the drawing
            placed = [e.cells for e in self._events]
            blocks = with_placed_extras(blocks, placed)
            self._block_steps = event_steps(blocks, placed)
        else:
            self._block_steps = block_order_steps(blocks)
        n_steps = len(self._events) if build is not None else blocks.n_blocks
        self._verdict = verdict
        self._draw(
            blocks, verdict_colours(blocks, verdict), placed_scales(blocks, self._block_steps, 0)
        )
        focus = focus_block(verdict)
        if focus is not None:
            self._inspect(focus.block_id)
        self._step.max = max(1, n_steps)
        _set_value(self._step, 0)
        self._step.disabled = False
        robots = f"{build.total_moves} robot moves" if build is not None else "no twin up"
        self._set(
            stage="planned",
            n_blocks=self._n_planned,
            n_cells=len(blocks.cells),
            failing=len(verdict.failing),
            t_snap_n=t_snap_n,
            plan_fraction=1.0,
            buildable=buildable,
            timeline="robots" if build is not None else "blocks",
            step=0,
            n_steps=n_steps,
            placed=0,
            message=f"{summary}; {robots}; press Play",
        )
        self._show_robots(0)

    def set_speed(self, steps_per_s: float) -> None:
        """Set the playback speed box: timeline steps (robot moves, or blocks) per second."""
        _set_value(self._speed, steps_per_s)

    def play(self) -> None:
        """Play the build timeline at the speed box's rate, from the start when finished."""
        state = self.state
        if state.stage != "planned":
            self._set(message="plan a build first")
            return
        if self._player is not None and self._player.is_alive():
            return
        if state.step >= state.n_steps:
            self._show_step(0)
        self._stop_play.clear()
        self._set(playing=True)
        self._player = threading.Thread(target=self._play_loop, name="studio-play", daemon=True)
        self._player.start()

    def pause(self) -> None:
        """Stop playback where it is."""
        self._stop_play.set()
        player = self._player
        if player is not None and player is not threading.current_thread():
            player.join(timeout=5.0)
        self._set(playing=False)

    def _play_loop(self) -> None:
        for _ in range(self.state.n_steps + 1):  # bounded: every tick advances a step or more
            speed = max(float(self._speed.value), MIN_SPEED_STEPS_PER_S)
            tick_s = max(1.0 / speed, MIN_TICK_S)
            if self._stop_play.wait(tick_s):
                break
            if not self._robot_keeps_up():
                break
            step = min(self.state.step + max(1, round(speed * tick_s)), self.state.n_steps)
            self._show_step(step)
            self._mirror(step)
            if step >= self.state.n_steps:
                break
        self._set(playing=False)

    def _robot_keeps_up(self) -> bool:
        """While the hardware mirrors: wait (bounded) until the robot's queue holds fewer
        than MIRROR_AHEAD_MAX commands. False when it did not drain in MIRROR_WAIT_S."""
        if self.state.hardware == "off":
            return True
        deadline = time.monotonic() + MIRROR_WAIT_S
        while True:
            try:
                status = self.client.call(BRIDGE_STATUS, Empty(), timeout_s=5.0)
                mine = [r for r in status.robots if r.robot == HARDWARE_ROBOT]
            except LatticeTwinError:
                mine = []
            if not mine or mine[0].queue_depth < MIRROR_AHEAD_MAX:
                return True
            if time.monotonic() > deadline:
                self._set(error=f"the robot did not take its next move in {MIRROR_WAIT_S:g} s")
                return False
            if self._stop_play.wait(0.2):
                return True

    def _mirror(self, step: int) -> None:
        """Send the mirrored robot's events up to ``step`` the robot has not had, in order,
        on the studio's robot topic, which the bridge relays (dry run: it prints them)."""
        if self.state.hardware == "off" or step <= self._mirrored_upto:
            return
        key = keys.evt(self.client.site, STUDIO_SOURCE, ROBOT_TOPIC, str(MIRROR_ROBOT_ID))
        put_commands(self.client.session, (
            (key, codec.encode(e.model_copy(update={"robot": MIRROR_ROBOT_ID})))
            for e in self._events[self._mirrored_upto : step]
            if e.robot == MIRRORED_TIMELINE_ROBOT
        ))  # fmt: skip
        self._mirrored_upto = step

    def _show_step(self, step: int) -> None:
        """Show the build at timeline ``step``: the blocks placed by then (scale 0 for the
        rest) and the robots where they stand."""
        if self._drawn is None or self._mesh is None or self.state.stage != "planned":
            return
        step = max(0, min(step, self.state.n_steps))
        scales = placed_scales(self._drawn, self._block_steps, step)
        self._mesh.batched_scales = scales
        if int(self._step.value) != step:
            _set_value(self._step, step)
        placed = int(np.sum(self._block_steps[: self._n_planned] <= step))
        self._show_robots(step)
        moves = f", move {step} of {self.state.n_steps}" if self._events else ""
        plates = int(np.sum(self._block_steps[self._n_planned :] <= step))
        plates_text = f", {plates} climb supports" if plates else ""
        self._set(
            step=step,
            placed=placed,
            message=f"build: {placed} of {self._n_planned} blocks placed{plates_text}{moves}",
        )

    def _show_robots(self, step: int) -> None:
        """Draw the twin's robots as they stand after ``step`` events (none without a twin)."""
        if self._robots is not None:
            self._robots.remove()
            self._robots = None
        if not self._events or self._grid is None:
            return
        n_robots = 1 + max(e.robot for e in self._events)
        stances = stances_at(
            [e.stance for e in self._events], [e.robot for e in self._events], n_robots, step
        )
        positions, scales, colours = robot_boxes(stances, self._grid.origin_m, self._grid.pitch_m)
        self._robots = self._boxes("/robots", positions, scales, colours)

    def _boxes(
        self,
        name: str,
        positions: NDArray[np.float32],
        scales: NDArray[np.floating],
        colours: NDArray[np.uint8],
    ) -> viser.BatchedMeshHandle:
        """One batched mesh of the lattice's box, a position, scale and colour per box."""
        assert self._grid is not None
        vertices, faces = box_mesh(self._grid.pitch_m)
        return self.server.scene.add_batched_meshes_simple(
            name,
            vertices,
            faces,
            batched_wxyzs=np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (len(positions), 1)),
            batched_positions=positions,
            batched_scales=np.asarray(scales, dtype=np.float32),
            batched_colors=colours,
            flat_shading=True,
            lod="off",
        )

    # -- the village: copies of the plan laid out and built by the fleet ---------------------

    def _copy_index(self) -> int:
        """The copy the dropdown names, 0-based."""
        return int(self._copy.value) - 1

    def _scene(self, poses: list[Pose]) -> VillageScene:
        assert self._planned is not None
        name = self.state.structure or "structure"
        ident = "".join(c if c.isalnum() or c in "-_" else "-" for c in name)[:32] or "s"
        return VillageScene(
            name=f"{name} village",
            structures=[
                SceneStructure(
                    id=ident,
                    name=name,
                    blocks=list(self._planned.blocks),
                    robots=int(self._village_robots.value),
                    poses=poses,
                )
            ],
        )

    def _lay_out(self, poses: list[Pose]) -> None:
        """Ask the fleet to lay ``poses`` out; keep them only if it accepts (a copy that
        overlaps another or stands too close is its ``bad_scene``, shown as the error)."""
        if self._planned is None or self.state.stage != "planned":
            self._set(message="plan a structure first")
            return
        reply = self.client.call(SCENE, SceneRequest(scene=self._scene(poses)))
        self._poses = poses
        self._footprints = [s.footprint for s in reply.structures]
        self._copy.options = tuple(str(k + 1) for k in range(len(poses)))
        rows = [
            f"| {k + 1} | {p.offset_cells[0]}, {p.offset_cells[1]} | {90 * p.yaw_quarter_turns}° "
            f"| {s.footprint[0]}..{s.footprint[2]} x {s.footprint[1]}..{s.footprint[3]} "
            f"| {len(s.robots)} |"
            for k, (p, s) in enumerate(zip(poses, reply.structures, strict=True))
        ]
        self._village.content = "\n".join(
            [
                "| copy | offset | turn | footprint (i x j) | robots |",
                "|---|---|---|---|---|",
                *rows,
            ]
        )
        self._draw_pads()
        self._set(copies=len(poses), message=f"village: {len(poses)} copies, "
                  f"{reply.placements} placements, {len(reply.robots)} robots")  # fmt: skip

    def _draw_pads(self) -> None:
        """The copies' footprints as flat pads on the ground, one colour a copy."""
        if self._pads is not None:
            self._pads.remove()
            self._pads = None
        if not self._footprints or self._grid is None:
            return
        positions, scales, colours = footprint_pads(
            self._footprints, self._grid.origin_m, self._grid.pitch_m
        )
        self._pads = self._boxes("/village", positions, scales, colours)

    def _clear_village(self) -> None:
        self._poses, self._footprints = [], []
        self._copy.options = ("1",)
        self._village.content = "Plan a structure, then duplicate it."
        self._draw_pads()
        self._set(copies=0)

    def duplicate(self) -> None:
        """Add a copy of the planned structure ``VILLAGE_GAP_CELLS`` past the others (the
        first press lays out the original and its copy)."""
        if self._planned is None or self.state.stage != "planned":
            self._set(message="plan a structure first")
            return
        poses = self._poses or [Pose()]
        if len(poses) >= MAX_VILLAGE_COPIES:
            self._set(message=f"the page lays out {MAX_VILLAGE_COPIES} copies at most")
            return
        if not self._footprints:
            self._lay_out(poses)
        offset = next_copy_offset(self._footprints, VILLAGE_GAP_CELLS)
        self._lay_out([*poses, Pose(offset_cells=offset)])
        _set_value(self._copy, str(len(self._poses)))

    def move_copy(self, index: int, di: int, dj: int) -> None:
        """Move copy ``index`` (0-based) by (di, dj) cells, if the fleet accepts the layout."""
        if not 0 <= index < len(self._poses):
            self._set(message="duplicate the structure first")
            return
        pose = self._poses[index]
        i, j = pose.offset_cells
        moved = pose.model_copy(update={"offset_cells": (i + di, j + dj)})
        self._lay_out([moved if k == index else p for k, p in enumerate(self._poses)])

    def turn_copy(self, index: int) -> None:
        """Turn copy ``index`` (0-based) a quarter turn about +z around its footprint corner."""
        if not 0 <= index < len(self._poses):
            self._set(message="duplicate the structure first")
            return
        pose = self._poses[index]
        turned = pose.model_copy(update={"yaw_quarter_turns": (pose.yaw_quarter_turns + 1) % 4})
        self._lay_out([turned if k == index else p for k, p in enumerate(self._poses)])

    def remove_copy(self, index: int) -> None:
        """Remove copy ``index`` (0-based); the last one left stays."""
        if not 0 <= index < len(self._poses) or len(self._poses) == 1:
            self._set(message="no copy to remove")
            return
        self._lay_out([p for k, p in enumerate(self._poses) if k != index])
        _set_value(self._copy, "1")

    def build_village(self) -> None:
        """The fleet's ``build`` job on the village: every copy's robots on one clock; the
        timeline plays every robot's moves, each block in its robot's colour (Fig. 5.2)."""
        if self._planned is None or self.state.stage != "planned":
            self._set(message="plan a structure first")
            return
        poses = self._poses or [Pose()]
        self._progress.animated = True

        def on_progress(p: Progress) -> None:
            _set_value(self._progress, round(100.0 * p.fraction_done, 1))
            self._set(message=f"village {p.stage}: {p.message}")

        try:
            reply: FleetBuildReply = self.client.run_job(
                FLEET_BUILD,
                FleetBuildRequest(scene=self._scene(poses)),
                timeout_s=self.plan_timeout_s,
                on_progress=on_progress,
            )
        finally:
            self._progress.animated = False
        _set_value(self._progress, 100.0)
        self.pause()
        self._events = list(reply.events)
        self._mirrored_upto = 0
        placing = [e for e in self._events if len(e.cells)]
        pedestals = [
            placement_cells(b.block, b.yaw_quarter_turns, b.anchor)
            for s in reply.structures
            for b in s.preplaced
        ]
        blocks, steps = event_blocks([e.cells for e in self._events], pedestals)
        self._block_steps = steps
        self._n_planned = blocks.n_blocks - len(pedestals)  # the pedestals last, not placed
        self._verdict = None
        self._inspector.content = (
            "The village: each block in the colour of its robot, the pre-placed climb "
            "pedestals pale yellow."
        )
        self._draw(
            blocks,
            robot_colours(blocks, [e.robot for e in placing] + [-1] * len(pedestals)),
            placed_scales(blocks, steps, 0),
        )
        if len(blocks.cells):
            self._frame_camera(blocks.cells)
        n_steps = len(self._events)
        self._step.max = max(1, n_steps)
        _set_value(self._step, 0)
        self._step.disabled = False
        placed = sum(s.placed for s in reply.structures)
        planned = sum(s.placements_planned for s in reply.structures)
        self._set(
            timeline="fleet",
            step=0,
            n_steps=n_steps,
            placed=0,
            n_blocks=self._n_planned,
            n_cells=len(blocks.cells),
            copies=len(poses),
            message=(
                f"village: {placed} of {planned} placements by {len(reply.robots)} robots, "
                f"{reply.moves} moves, {reply.conflicts} conflicts, simulated "
                f"{reply.sim_time_s / 60.0:.1f} min; press Play"
            ),
        )
        self._show_robots(0)

    # -- the hardware link: the bridge relays what the twin builds ---------------------------

    def set_hardware(
        self, mirror: bool, dry_run: bool = True, url: str | None = None, token: str = ""
    ) -> None:
        """Set the Hardware folder as a user does (URL and token first, then the toggles)."""
        if url is not None:
            _set_value(self._hw_url, url)
        _set_value(self._hw_token, token)
        if bool(self._hw_dry.value) != dry_run:
            _set_value(self._hw_dry, dry_run)
        if bool(self._hw_mirror.value) != mirror:
            _set_value(self._hw_mirror, mirror)

    def _apply_link(self) -> None:
        """Link the robot to the bridge as the toggles say: dry run (the bridge prints each
        packet), the hardware link (sends them, needs the token), or off."""
        mirror, dry = bool(self._hw_mirror.value), bool(self._hw_dry.value)
        if not mirror:
            if self.state.hardware != "off":
                self.client.call(
                    LINK, LinkRequest(robot=HARDWARE_ROBOT, hardware=False, dry_run=False)
                )
            self._stop_poll.set()
            self._hw_status.content = "Link off."
            self._resume.disabled = True
            self._set(hardware="off", link_connected=False, link_paused=False,
                      message="hardware link off")  # fmt: skip
            return
        token = str(self._hw_token.value).strip() or None
        status = self.client.call(
            LINK,
            LinkRequest(
                robot=HARDWARE_ROBOT,
                url=str(self._hw_url.value).strip(),
                token=token,
                hardware=not dry,
                dry_run=dry,
                twin_robot=MIRROR_ROBOT_ID,
            ),
        )
        mode: HardwareMode = "dry_run" if dry else "hardware"
        self._set(hardware=mode, message=f"robot linked to the bridge ({mode.replace('_', ' ')}): "
                  "it follows the build as it plays")  # fmt: skip
        self._show_link(status.connected, status.paused, status.counts, status.last_error)
        if self._poller is None or not self._poller.is_alive():
            self._stop_poll.clear()
            self._poller = threading.Thread(target=self._poll_link, name="studio-link", daemon=True)
            self._poller.start()

    def _show_link(
        self, connected: bool, paused: bool, counts: dict[str, int], last_error: str
    ) -> None:
        mode = self.state.hardware
        relayed = counts.get("sent", 0) + counts.get("dry_run", 0)
        acked = counts.get("acked", 0)
        if mode == "dry_run":
            line = f"**Dry run**: {relayed} packets printed, none sent"
        else:
            link = "connected" if connected else f"not connected ({last_error or 'connecting'})"
            line = f"**Hardware**: {link}; {relayed} sent, {acked} done"
        if paused:
            line += "\n\n**The robot paused**: press Resume"
        self._hw_status.content = line
        self._resume.disabled = not paused
        if paused and not self.state.link_paused:  # said once, at the top, where it is seen
            self._set(message="the robot paused mid-macro: press Resume under Hardware")
        self._set(link_connected=connected, link_paused=paused, relayed=relayed, acked=acked)

    def _poll_link(self) -> None:
        """The link's state every HARDWARE_POLL_S while the toggle is on."""
        while not self._stop_poll.wait(HARDWARE_POLL_S):
            try:
                status = self.client.call(BRIDGE_STATUS, Empty(), timeout_s=5.0)
            except LatticeTwinError as exc:
                self._hw_status.content = f"bridge unreachable: {exc}"
                continue
            mine = [r for r in status.robots if r.robot == HARDWARE_ROBOT]
            if mine and self.state.hardware != "off":
                r = mine[0]
                self._show_link(r.connected, r.paused, r.counts, r.last_error)

    def resume_robot(self) -> None:
        """Release a macro the robot paused (its RESUME over the bridge)."""
        status = self.client.call(RESUME_ROBOT, RobotRequest(robot=HARDWARE_ROBOT))
        self._show_link(status.connected, status.paused, status.counts, status.last_error)
        self._set(message="resume sent to the robot")

    def stop(self) -> None:
        """End playback and the link's polling, turn the robot's link off, close the page."""
        self._stop_play.set()
        self._stop_poll.set()
        if self._player is not None:
            self._player.join(timeout=5.0)
        if self._poller is not None:
            self._poller.join(timeout=10.0)
        if self.state.hardware != "off":
            with contextlib.suppress(LatticeTwinError):  # a bridge gone holds no link of ours
                self.client.call(
                    LINK, LinkRequest(robot=HARDWARE_ROBOT, hardware=False, dry_run=False)
                )
        self.server.stop()

    # -- drawing -----------------------------------------------------------------------------

    def _verdict_of(self, structure: Structure, t_snap_n: float) -> AnalyseReply:
        document = codec.encode(structure, codec.JSON).decode()
        reply: AnalyseReply = self.client.call(
            ANALYSE,
            AnalyseRequest(
                structure=StructureInput(document=document, format="lattice"),
                settings=SolveSettings(t_snap_n=t_snap_n),
            ),
        )
        return reply

    def _show_grid(self, reply: VoxeliseReply, name: str) -> None:
        self.pause()
        self._grid = reply.grid
        self._layout = None
        self._planned = None
        self._clear_village()
        self._verdict = None
        self._events = []
        self._show_robots(0)
        cells = np.asarray(reply.grid.cells, dtype=np.int64)
        blocks = BlockCells(
            tuple(str(i) for i in range(len(cells))), cells, np.arange(len(cells), dtype=np.int64)
        )
        colours = np.tile(np.array(LOADED_RGB, dtype=np.uint8), (len(cells), 1))
        self._draw(blocks, colours, np.ones(len(cells)))
        self._frame_camera()
        self._step.disabled = True
        _set_value(self._progress, 0.0)
        self._inspector.content = "No verdict yet."
        warnings = f" ({'; '.join(reply.warnings)})" if reply.warnings else ""
        self._set(
            stage="loaded",
            structure=name,
            n_cells=reply.n_cells,
            n_blocks=0,
            failing=0,
            support_voxels=0,
            plan_fraction=0.0,
            buildable=None,
            step=0,
            n_steps=0,
            message=f"{name}: {reply.n_cells} cells at {reply.grid.pitch_m * 1e3:g} mm{warnings}",
        )

    def _draw(
        self, blocks: BlockCells, colours: NDArray[np.uint8], scales: NDArray[np.floating]
    ) -> None:
        """Replace the drawn cells: one batched box mesh, a colour and a scale per cell."""
        assert self._grid is not None
        if self._mesh is not None:
            self._mesh.remove()
            self._mesh = None
        self._drawn, self._colours = blocks, colours
        if len(blocks.cells) == 0:
            return
        centres = cell_centres_m(blocks.cells, self._grid.origin_m, self._grid.pitch_m)
        mesh = self._boxes("/structure", centres, scales, colours)

        @mesh.on_click
        def _(event: viser.SceneNodePointerEvent[viser.BatchedMeshHandle]) -> None:
            if event.instance_index is not None and self._drawn is not None:
                index = int(self._drawn.block_of_cell[event.instance_index])
                self._inspect(self._drawn.block_ids[index])

        self._mesh = mesh

    def _inspect(self, block_id: str) -> None:
        """Show one block in the inspector and tint it (the rest keep their verdict colour)."""
        verdict = self._verdict
        drawn = self._drawn
        if verdict is None or drawn is None:
            return
        match = [v for v in verdict.blocks if v.block_id == block_id]
        if not match:
            return
        self._inspector.content = inspector_markdown(verdict, match[0], self.state.t_snap_n)
        if self._mesh is not None and self._colours is not None and block_id in drawn.block_ids:
            tinted = self._colours.copy()
            tinted[drawn.block_of_cell == drawn.block_ids.index(block_id)] = SELECTED_RGB
            focus = focus_block(verdict)
            if focus is not None and focus.block_id == block_id:
                tinted = self._colours  # the default focus keeps the verdict colours
            self._mesh.batched_colors = tinted

    def _frame_camera(self, shown: NDArray[np.integer] | None = None) -> None:
        """Point the camera at the loaded cells (or ``shown``, (n, 3)) from the (+x, -y, +z)
        side, over a ground grid under them."""
        assert self._grid is not None
        cells = np.asarray(self._grid.cells if shown is None else shown, dtype=np.float64)
        if len(cells) == 0:
            return
        pitch = self._grid.pitch_m
        origin = np.asarray(self._grid.origin_m, dtype=np.float64)
        lo = origin + cells.min(axis=0) * pitch
        hi = origin + (cells.max(axis=0) + 1.0) * pitch
        centre = (lo + hi) / 2.0
        span_m = float(np.linalg.norm(hi - lo))
        eye = centre + np.array([0.9, -1.3, 0.8]) * max(span_m, pitch) * 0.8
        self.server.initial_camera.position = tuple(eye)
        self.server.initial_camera.look_at = tuple(centre)
        for client in self.server.get_clients().values():
            client.camera.position = tuple(eye)
            client.camera.look_at = tuple(centre)
        self.server.scene.add_grid(
            "/ground",
            width=float(hi[0] - lo[0]) + 4 * pitch,
            height=float(hi[1] - lo[1]) + 4 * pitch,
            cell_size=pitch,
            position=(float(centre[0]), float(centre[1]), float(origin[2])),
        )
