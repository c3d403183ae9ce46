"""The studio page end to end in headless Chromium: a site (voxeliser, stability, planner,
evolver, twin) as real processes, the studio in-process, the page driven by clicking its
buttons.

Loads a benchmark structure, analyses its greedy layout (verdict colours, magenta where blocks
fail) and again at a worn T_snap, adds supports under it, plans it (the twin builds the plan),
plays the robots' build with a pause to the end, uploads a mesh through the page's file input,
and screenshots each stage; every request the page makes goes to 127.0.0.1. A second test
links an emulated robot through the page's hardware toggle (the twin's build relayed to it,
paused and resumed from the page), then lays out a village of two copies, one turned, and
plays the fleet's build of it to the end.
"""

from __future__ import annotations

import io
import queue
import threading
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Final

import numpy as np
import pytest
import trimesh
import zenoh
from numpy.typing import NDArray
from PIL import Image

from deploy.browser import (
    APT_TIMEOUT_S,
    RENDER_SETTLE_S,
    Browser,
    find_chromium,
    non_local_requests,
    page_screenshot,
    scroll_to_button,
)
from deploy.cli import build_parser
from deploy.cli_studio import serve_studio
from deploy.site import Site
from proto.bridge import STATUS as BRIDGE_STATUS
from proto.client import Client, connect
from proto.errors import LatticeTwinError, RemoteError
from proto.messages import Empty
from proto.twin import MACROS, MacrosRequest
from proto.voxeliser import STRUCTURE_MESH, StructureMeshRequest
from services.bridge.emulator import Emulator
from services.bridge.macros import MacroTable
from services.studio import Studio, StudioState
from services.studio.scene import ROBOT_PALETTE
from tests.support import free_port

pytestmark = pytest.mark.integration

SITE: Final[str] = "studio"
STRUCTURE: Final[str] = "cantilever-half"
"""96 cells: its greedy layout fails blocks at 40 N, and the search plans it in seconds."""

PAGE_TIMEOUT_S: Final[float] = 60.0
ACTION_TIMEOUT_S: Final[float] = 30.0
PLAN_TIMEOUT_S: Final[float] = 120.0
PLAY_SPEED_MOVES_PER_S: Final[float] = 60.0
PLAY_TIMEOUT_S: Final[float] = 60.0


@pytest.fixture(scope="module")
def chromium() -> str:
    binary = find_chromium()
    if binary is None:
        pytest.skip("no Chromium (apt-get install chromium chromium-driver, as root)")
    return binary


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Site]:
    with Site(
        name=SITE,
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        services=["voxeliser", "stability", "planner", "evolver", "twin", "fleet", "bridge"],
        log_dir=tmp_path_factory.mktemp("logs"),
        data_dir=tmp_path_factory.mktemp("data"),
    ) as running:
        yield running


def _wait(studio: Studio, ready: Callable[[StudioState], bool], timeout_s: float) -> StudioState:
    deadline = time.monotonic() + timeout_s
    while True:
        state = studio.state
        assert not state.error, state.error
        if ready(state) and not state.busy:
            return state
        if time.monotonic() > deadline:
            raise TimeoutError(f"the studio did not get there in {timeout_s:g} s: {state}")
        time.sleep(0.2)


def _pixels(path: Path) -> NDArray[np.int16]:
    with Image.open(path) as image:
        assert image.format == "PNG"
        return np.asarray(image.convert("RGB"), dtype=np.int16).reshape(-1, 3)


def _magenta(px: NDArray[np.int16]) -> int:
    """Pixels of the failing-block magenta (214, 0, 160) under the page's lighting."""
    r, g, b = px[:, 0], px[:, 1], px[:, 2]
    return int(np.sum((r > 90) & (b > 60) & (g < 0.45 * r) & (g < 0.6 * b)))


def _green(px: NDArray[np.int16]) -> int:
    """Pixels of the verdict ramp's green end (40, 170, 80) under the page's lighting."""
    r, g, b = px[:, 0], px[:, 1], px[:, 2]
    return int(np.sum((g > 90) & (g > r + 25) & (g > b + 10)))


def _shot(page: Browser, path: Path) -> Path:
    return page_screenshot(page, path, RENDER_SETTLE_S)


@pytest.mark.timeout(2 * APT_TIMEOUT_S + 300)  # a fresh machine apt-installs Chromium first
def test_studio_page_end_to_end(site: Site, chromium: str, tmp_path: Path) -> None:
    t0 = time.monotonic()
    with connect(site=SITE, endpoint=site.endpoint) as client:
        studio = Studio(client, structure=STRUCTURE, plan_timeout_s=PLAN_TIMEOUT_S)
        try:
            assert studio.url.startswith("http://127.0.0.1:")
            with Browser(chromium, tmp_path / "profile") as page:
                page.navigate(studio.url)
                page.wait_for(
                    "[...document.querySelectorAll('button')]"
                    ".some(b => b.textContent.trim() === 'Load')",
                    PAGE_TIMEOUT_S,
                )
                page.click_button("Load")
                state = _wait(studio, lambda s: s.stage == "loaded", ACTION_TIMEOUT_S)
                assert state.structure == STRUCTURE and state.n_cells == 96
                loaded = _shot(page, tmp_path / "shots" / "1-loaded.png")

                page.click_button("Analyse")
                state = _wait(studio, lambda s: s.stage == "analysed", ACTION_TIMEOUT_S)
                assert 0 < state.failing < state.n_blocks
                page.wait_for("document.body.innerText.includes('most-used connection')", 10)
                verdict = _shot(page, tmp_path / "shots" / "2-verdict.png")
                at_40_n = state.failing
                studio.set_t_snap(4.0)  # a worn snap fit fails no fewer blocks
                state = _wait(studio, lambda s: s.t_snap_n == 4.0, ACTION_TIMEOUT_S)
                assert state.stage == "analysed" and state.failing >= at_40_n
                assert "at T_snap 4 N" in state.message
                studio.set_t_snap(40.0)
                state = _wait(studio, lambda s: s.t_snap_n == 40.0, ACTION_TIMEOUT_S)
                assert state.failing == at_40_n
                page.click_button("Add supports")
                state = _wait(studio, lambda s: s.support_voxels > 0, ACTION_TIMEOUT_S)
                assert state.stage == "analysed" and state.failing < at_40_n

                page.click_button("Plan")
                state = _wait(studio, lambda s: s.stage == "planned", PLAN_TIMEOUT_S)
                assert state.buildable and state.n_steps > 0 and state.step == 0
                assert state.timeline == "robots" and state.n_steps > state.n_blocks
                studio.set_speed(PLAY_SPEED_MOVES_PER_S)
                page.click_button("Play")
                steps = state.n_steps
                _wait(studio, lambda s: s.step >= steps // 2, PLAY_TIMEOUT_S)
                page.click_button("Pause")
                state = _wait(studio, lambda s: not s.playing, ACTION_TIMEOUT_S)
                assert 0 < state.placed < state.n_blocks and state.step < steps
                building = _shot(page, tmp_path / "shots" / "3-building.png")
                page.click_button("Play")  # on from where it paused
                state = _wait(studio, lambda s: s.step == steps and not s.playing, PLAY_TIMEOUT_S)
                assert state.placed == state.n_blocks
                built = _shot(page, tmp_path / "shots" / "4-built.png")

                # upload a mesh: the structure's own STL, in millimetres (the unit's default)
                stl = client.call(STRUCTURE_MESH, StructureMeshRequest(name=STRUCTURE)).mesh
                mesh = trimesh.load(io.BytesIO(stl), file_type="stl")
                mesh.apply_scale(1000.0)
                (tmp_path / f"{STRUCTURE}-mm.stl").write_bytes(mesh.export(file_type="stl"))
                page.set_file("input[type=file]", tmp_path / f"{STRUCTURE}-mm.stl")
                state = _wait(studio, lambda s: s.structure == f"{STRUCTURE}-mm", ACTION_TIMEOUT_S)
                assert state.stage == "loaded" and state.n_cells == 96
                page.pump(0.5)
                requests = list(page.requests)
        finally:
            studio.stop()

    assert requests, "the page made no request at all"
    assert non_local_requests(requests) == []
    shots = {p.name: _pixels(p) for p in (loaded, verdict, building, built)}
    for name, px in shots.items():
        assert len(np.unique(px, axis=0)) > 50, f"{name} is nearly one colour"
    assert _magenta(shots["2-verdict.png"]) > 200, "no failing-block magenta after analysis"
    assert _green(shots["2-verdict.png"]) > 200, "no standing-block green after analysis"
    assert _magenta(shots["1-loaded.png"]) < 50, "magenta before any verdict"
    assert _green(shots["4-built.png"]) > _green(shots["3-building.png"]) > 200, "no build"
    assert time.monotonic() - t0 < 180.0


EMULATOR_TIME_SCALE: Final[float] = 0.002
"""The emulated robot's clock: a 9 s move in 18 ms."""
LOCOMOTION: Final[tuple[str, ...]] = ("walk", "return", "step_on")
"""The twin's events the bridge relays as gait macros."""


def _hue_deg(rgb: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Hue (degrees) and saturation (0..1) of (n, 3) RGB rows."""
    hi, lo = rgb.max(axis=1), rgb.min(axis=1)
    chroma = hi - lo
    r, g, b = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    safe = np.where(chroma > 0, chroma, 1.0)
    hue = np.where(
        hi == r, ((g - b) / safe) % 6, np.where(hi == g, (b - r) / safe + 2, (r - g) / safe + 4)
    )
    return 60.0 * hue, np.where(hi > 0, chroma / np.where(hi > 0, hi, 1.0), 0.0)


def _palette_pixels(px: NDArray[np.int16], rgb: tuple[int, int, int]) -> int:
    """Pixels of one robot's hue (any shade of it under the page's lighting, which washes
    colours towards white): saturated pixels within 12 degrees of its hue."""
    hue, saturation = _hue_deg(px.astype(np.float64))
    target, _ = _hue_deg(np.asarray([rgb], dtype=np.float64))
    gap = np.abs((hue - target[0] + 180.0) % 360.0 - 180.0)
    return int(np.sum((saturation > 0.3) & (gap < 12.0)))


def _bridge_ready(client: Client) -> bool:
    try:
        return bool(client.call(BRIDGE_STATUS, Empty(), timeout_s=5).macro_table.loaded)
    except LatticeTwinError:
        return False


@pytest.mark.timeout(2 * APT_TIMEOUT_S + 400)
def test_studio_hardware_toggle_and_village(site: Site, chromium: str, tmp_path: Path) -> None:
    token = "studio-token"
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        table = MacroTable(client.call(MACROS, MacrosRequest(), timeout_s=600))
        deadline = time.monotonic() + 120
        while not _bridge_ready(client):
            assert time.monotonic() < deadline, "the bridge never loaded its macro table"
            time.sleep(0.5)
        studio = Studio(client, structure=STRUCTURE, plan_timeout_s=PLAN_TIMEOUT_S)
        emulator = Emulator(token, table=table, time_scale=EMULATOR_TIME_SCALE)
        try:
            emulator.start()
            with Browser(chromium, tmp_path / "profile") as page:
                page.navigate(studio.url)
                page.wait_for(
                    "[...document.querySelectorAll('button')]"
                    ".some(b => b.textContent.trim() === 'Build village')",
                    PAGE_TIMEOUT_S,
                )
                page.click_button("Load")
                _wait(studio, lambda s: s.stage == "loaded", ACTION_TIMEOUT_S)

                # the hardware toggle: dry run first (nothing sent), then the emulated robot
                studio.set_hardware(mirror=True, dry_run=True)
                state = _wait(studio, lambda s: s.hardware == "dry_run", ACTION_TIMEOUT_S)
                studio.set_hardware(mirror=True, dry_run=False, url=emulator.url, token=token)
                state = _wait(studio, lambda s: s.hardware == "hardware" and s.link_connected, 30.0)
                page.click_button("Plan")
                state = _wait(studio, lambda s: s.stage == "planned", PLAN_TIMEOUT_S)
                moves = sum(e.kind in LOCOMOTION for e in studio.events)
                assert moves > 0 and state.relayed == 0  # the plan itself sends nothing
                studio.set_speed(PLAY_SPEED_MOVES_PER_S)
                page.click_button("Play")  # the robot follows the playback
                _wait(studio, lambda s: len(emulator.executed()) >= moves // 3, 60.0)
                emulator.pause()
                _wait(studio, lambda s: s.link_paused, 30.0)
                page.wait_for("document.body.innerText.includes('The robot paused')", 10)
                scroll_to_button(page, "Resume")
                paused = _shot(page, tmp_path / "shots" / "5-robot-paused.png")
                page.click_button("Resume")
                state = _wait(
                    studio,
                    lambda s: not s.playing and not s.link_paused and s.acked >= moves,
                    120.0,
                )
                assert state.step == state.n_steps
                relayed = [
                    e.packet.action for e in emulator.executed() if hasattr(e.packet, "action")
                ]
                planned = [e.action for e in studio.events if e.kind in LOCOMOTION]
                assert relayed == planned  # every move once, in order, through the pause
                studio.set_hardware(mirror=False)
                _wait(studio, lambda s: s.hardware == "off", ACTION_TIMEOUT_S)

                # the village: the plan and a turned copy, built by the fleet on one clock
                page.click_button("Duplicate")
                state = _wait(studio, lambda s: s.copies == 2, ACTION_TIMEOUT_S)
                page.click_button("Turn 90°")
                _wait(studio, lambda _: studio.poses[1].yaw_quarter_turns == 1, ACTION_TIMEOUT_S)
                before = studio.poses
                with pytest.raises(RemoteError) as refused:  # onto the first copy
                    studio.move_copy(1, -8, 0)
                assert refused.value.error.code == "bad_scene"
                assert studio.poses == before and studio.state.copies == 2
                scroll_to_button(page, "Build village")
                layout = _shot(page, tmp_path / "shots" / "6-village-layout.png")
                page.click_button("Build village")
                state = _wait(studio, lambda s: s.timeline == "fleet", PLAN_TIMEOUT_S)
                assert state.n_steps > 0 and state.n_blocks > 0 and state.copies == 2
                # robots 0, 1 are the first copy's, 2, 3 the turned copy's: each copy builds
                placers = sorted({e.robot for e in studio.events if len(e.cells)})
                assert set(placers) & {0, 1} and set(placers) & {2, 3}, placers
                studio.set_speed(200.0)
                page.click_button("Play")
                state = _wait(
                    studio, lambda s: s.step == s.n_steps and not s.playing, PLAY_TIMEOUT_S
                )
                assert state.placed == state.n_blocks
                village = _shot(page, tmp_path / "shots" / "7-village-built.png")
                requests = list(page.requests)
        finally:
            studio.stop()
            emulator.stop()

    assert non_local_requests(requests) == []
    with Image.open(village) as image:  # the 3-D view only: the panel's buttons are blue
        view = np.asarray(image.convert("RGB"), dtype=np.int16)
    px = view[:, : int(0.66 * view.shape[1])].reshape(-1, 3)
    coloured = [_palette_pixels(px, ROBOT_PALETTE[r]) for r in placers]
    assert min(coloured) > 100, f"not every robot's blocks show in its colour: {coloured}"
    assert len(np.unique(_pixels(paused), axis=0)) > 50
    assert len(np.unique(_pixels(layout), axis=0)) > 50


def test_studio_evolves_a_target_that_does_not_build(
    site: Site, chromium: str, tmp_path: Path
) -> None:
    """A one-course cantilever deck (§3.4, Figure 3.16) picked, loaded and evolved on the page:
    grown, planned with its growth and built by the twin."""
    with connect(site=SITE, endpoint=site.endpoint, timeout_s=60) as client:
        studio = Studio(client, structure=STRUCTURE, plan_timeout_s=PLAN_TIMEOUT_S)
        try:
            with Browser(chromium, tmp_path / "profile") as page:
                page.navigate(studio.url)
                page.wait_for(
                    "[...document.querySelectorAll('button')]"
                    ".some(b => b.textContent.trim() === 'Evolve target')",
                    PAGE_TIMEOUT_S,
                )
                studio.pick("gen-cantilever-3")
                page.click_button("Load")
                state = _wait(studio, lambda s: s.stage == "loaded", ACTION_TIMEOUT_S)
                assert state.structure == "gen-cantilever-3"
                raw = state.n_cells
                page.click_button("Evolve target")
                state = _wait(studio, lambda s: s.stage == "planned", PLAN_TIMEOUT_S)
                assert state.message.startswith("evolve: grown"), state.message
                assert state.buildable and state.failing == 0 and state.n_cells > raw
                assert state.timeline == "robots" and state.n_steps > 0
                _shot(page, tmp_path / "evolved.png")
                requests = list(page.requests)
        finally:
            studio.stop()
    assert non_local_requests(requests) == []


def test_cli_studio_starts_a_site_serves_and_stops_it(tmp_path: Path) -> None:
    """`latticetwin studio` with no site up: starts one, serves the page, stops both."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    args = build_parser().parse_args(
        ["studio", "--site", "studiocli", "--connect", endpoint, "--structure", STRUCTURE]
        + ["--data-dir", str(tmp_path / "data"), "--logs", str(tmp_path / "logs")]
    )
    stop = threading.Event()
    urls: queue.Queue[str] = queue.Queue()
    notes: list[str] = []
    failures: list[BaseException] = []

    def serve() -> None:
        try:
            serve_studio(args, stop, on_ready=urls.put, on_note=notes.append)
        except BaseException as exc:  # reported on the test's thread
            failures.append(exc)
            urls.put("")

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        url = urls.get(timeout=PAGE_TIMEOUT_S + 60.0)
        assert not failures, failures
        assert url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(url, timeout=10) as reply:
            assert reply.status == 200 and len(reply.read()) > 10_000
        assert notes and "starting one" in notes[0]
    finally:
        stop.set()
        thread.join(timeout=60.0)
    assert not thread.is_alive() and not failures, failures
    with pytest.raises(zenoh.ZError):  # the site it started is gone with it
        connect(site="studiocli", endpoint=endpoint).__enter__()
