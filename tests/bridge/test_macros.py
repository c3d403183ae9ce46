"""Events become the right clip variant; a robots file becomes links (or a named error)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from proto.bridge import MacroCommand
from proto.twin import FootState, RobotEvent, StanceState
from services.bridge.macros import (
    NoMacro,
    Translator,
    load_cached,
    parity_of,
    save_table,
    split_of,
)
from services.bridge.robots import RobotsFileError, is_loopback, load_robots
from tests.bridge.support import small_table


def stance(h0: int, h1: int, moving: int) -> StanceState:
    return StanceState(
        feet=[
            FootState(i=0, j=0, h_half_voxels=h0, yaw_quarter_turns=0),
            FootState(i=1, j=0, h_half_voxels=h1, yaw_quarter_turns=0),
        ],
        heading_quarter_turns=0,
        moving=moving,
    )


def event(kind: str, action: str, after: StanceState, t: float = 0.0) -> RobotEvent:
    return RobotEvent(
        time_s=t, duration_s=9.0, robot=0, kind=kind, action=action, stance=after, block=0,
        cells=np.zeros((0, 3), dtype=np.int32),
    )  # fmt: skip


def test_parity_and_split_come_from_the_stance_before() -> None:
    # feet[0] is foot_a: moving 1 swings foot_b with foot_a planted, the clip parity "a"
    assert parity_of(stance(0, 0, 1)) == "a" and parity_of(stance(0, 0, 0)) == "b"
    assert split_of(stance(2, 0, 0)) == 2 and split_of(stance(2, 0, 1)) == -2


def test_a_walk_carries_a_return_does_not_and_gestures_have_no_macro() -> None:
    table, tr = small_table(), Translator()
    first = tr.command(event("pickup", "pickup", stance(0, 0, 0)), table)
    assert isinstance(first, NoMacro) and "gesture" in first.reason
    walk = tr.command(event("walk", "goForward", stance(0, 0, 1)), table)
    assert walk == MacroCommand(action="goForward", payload="carrying", parity="b")
    back = tr.command(event("return", "goForward", stance(0, 0, 0)), table)
    assert back == MacroCommand(action="goForward", payload="empty", parity="a")


def test_a_failed_clip_is_named_and_an_unseen_start_is_reported() -> None:
    table = small_table()
    cold = Translator().command(event("walk", "goForward", stance(0, 0, 1)), table)
    assert isinstance(cold, NoMacro) and "unknown" in cold.reason
    tr = Translator()
    tr.command(event("pickup", "pickup", stance(0, 0, 0)), table)
    failed = tr.command(event("walk", "turnLeft", stance(0, 0, 1)), table)
    assert isinstance(failed, NoMacro) and "6 mm" in failed.reason
    assert "not a catalog action" in table.why_missing(MacroCommand(action="fly"))
    assert len(table.missing_names()) == 1


def test_the_table_cache_round_trips(tmp_path: Path) -> None:
    assert load_cached(tmp_path) is None
    table = small_table()
    path = save_table(tmp_path, table.reply)
    assert path.name.startswith("macros-abab")
    assert load_cached(tmp_path) == table.reply


ROBOTS = """
[site]
name = "lab"

[robots.milabot-1]
url = "ws://127.0.0.1:8765"
token_file = "tok"
hardware = true
calibration_zero_rad = [0.1, 0, 0, 0, -0.1]

[robots.milabot-2]
url = "ws://10.0.0.12:8765"
token_env = "LT_TEST_TOKEN_2"
twin_robot = 5
"""


def test_a_robots_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "tok").write_text("s3cret\n")
    monkeypatch.setenv("LT_TEST_TOKEN_2", "other")
    path = tmp_path / "site.toml"
    path.write_text(ROBOTS)
    one, two = load_robots(path)
    assert (one.name, one.token, one.hardware, one.twin_robot) == ("milabot-1", "s3cret", True, 0)
    assert one.calibration_zero_rad == (0.1, 0.0, 0.0, 0.0, -0.1)
    assert (two.token, two.hardware, two.twin_robot) == ("other", False, 5)
    assert is_loopback(one.url) and not is_loopback(two.url)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ('[robots.a]\nhardware = true\nurl = "ws://127.0.0.1:1"\n', "robots.a.token_file"),
        ('[robots.a]\nurl = "http://127.0.0.1:1"\n', "robots.a.url"),
        ('[robots.a]\nurl = "ws://127.0.0.1"\n', "robots.a.url"),
        ('[robots.a]\nurl = "ws://127.0.0.1:1"\ncolour = 1\n', "robots.a.colour"),
        ('[robots."a b"]\nurl = "ws://127.0.0.1:1"\n', 'robots.a b'),
        ('[robots.a]\nurl = "ws://127.0.0.1:1"\ncalibration_zero_rad = [1]\n',
         "robots.a.calibration_zero_rad"),
        ('[robots.a]\nurl = "ws://127.0.0.1:1"\ntoken_file = "missing"\n', "robots.a.token_file"),
    ],
)  # fmt: skip
def test_a_bad_robots_file_names_its_field(tmp_path: Path, text: str, field: str) -> None:
    path = tmp_path / "site.toml"
    path.write_text(text)
    with pytest.raises(RobotsFileError) as exc:
        load_robots(path)
    assert exc.value.field == field
