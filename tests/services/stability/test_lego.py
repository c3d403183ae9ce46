"""StableLego's nine labelled structures in the LEGO model, and press/pull complementarity.

The structures live beside the checkout, in ``<repo>/../shared/peers/stablelego`` (resolved from
this file). Each must get its authors' label (``labels.json``); the two thin margins the field
note reports (stair_20 fails at 1.0055 T, stick_heavy at 1.0215 T) are checked too.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from services.stability.equilibrium import analyse, prepare, solve_cold
from services.stability.formats import read_brickgpt, read_stablelego
from services.stability.loads import CellLoads
from services.stability.model import LEGO_KNOB_CAPACITY_N
from services.stability.types import Block, StabilitySettings

STABLELEGO_DIR = Path(__file__).resolve().parents[3].parent / "shared" / "peers" / "stablelego"
LEGO = StabilitySettings(model="lego")


@cache
def _labels() -> dict[str, bool]:
    labels = json.loads((STABLELEGO_DIR / "labels.json").read_text())
    return {name: entry["label"].startswith("stable") for name, entry in labels.items()}


def _structure(name: str) -> list[Block]:
    return read_stablelego((STABLELEGO_DIR / name).read_text())


STRUCTURES = sorted(_labels()) if (STABLELEGO_DIR / "labels.json").is_file() else []


def test_the_nine_structures_are_there() -> None:
    assert len(STRUCTURES) == 9, f"expected nine labelled structures in {STABLELEGO_DIR}"


@pytest.mark.parametrize("name", STRUCTURES)
def test_stablelego_label(name: str) -> None:
    report = analyse(_structure(name), settings=LEGO)
    assert report.stable == _labels()[name], [(b.block_id, b.status) for b in report.failing]
    assert report.solver_status == "Optimal"


@pytest.mark.parametrize(
    ("name", "ratio"), [("stair_20.json", 1.0055), ("stick_heavy.json", 1.0215)]
)
def test_thin_margins_match_the_field_note(name: str, ratio: float) -> None:
    """The failing brick is "2", just over T (note §7.1), as StableLego's own Gurobi run finds."""
    report = analyse(_structure(name), settings=LEGO)
    assert [b.block_id for b in report.failing] == ["2"]
    worst = max(b.max_tension_n for b in report.blocks) / LEGO_KNOB_CAPACITY_N
    assert worst == pytest.approx(ratio, abs=5e-4)


BRICKGPT_TEXT = """\
2x4 (0,0,0)
2x4 (0,2,1)
1x2 (0,4,2)

2x2 (1,0,1)
"""


def _all_lego_structures() -> list[list[Block]]:
    return [_structure(name) for name in STRUCTURES] + [read_brickgpt(BRICKGPT_TEXT)]


def test_press_and_pull_are_complementary_without_a_bilinear_constraint() -> None:
    """Eq. 3.5, P U = 0 at every contact point, holds at the LP optimum of every structure:
    beta > 0 on each pull makes any optimum complementary (lowering both by min(P, U) keeps
    the balance and lowers the cost). Checked on real solves, contact by contact."""
    checked, most_pull = 0, 0.0
    for blocks in _all_lego_structures():
        problem = prepare(blocks, LEGO)
        lower, upper = problem.row_bounds(CellLoads.none())
        x = solve_cold(problem, lower, upper).x
        press, pull = x[problem.lp.press_col], x[problem.lp.pull_col]
        assert press.shape == pull.shape and press.size > 0
        assert float(np.minimum(press, pull).max()) <= 1e-9
        most_pull = max(most_pull, float(pull.max()))
        checked += press.size
    assert checked > 1000
    assert most_pull > 0.5 * LEGO_KNOB_CAPACITY_N  # real tension, not a vacuous check


def test_lego_masses_come_from_the_library() -> None:
    blocks = read_brickgpt(BRICKGPT_TEXT)
    assert [b.mass_kg for b in blocks] == [0.00216, 0.00216, 0.00081, 0.00115]
    assert [len(b.cells) for b in blocks] == [8, 8, 2, 4]
    weight = next(b for b in _structure("external_weight_fail.json") if b.block_id == "4")
    assert weight.mass_kg == 0.2
