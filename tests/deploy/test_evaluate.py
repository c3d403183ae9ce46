"""`latticetwin evaluate`: a small real evaluation through a local site on loopback (its
figures are PNGs, its tables carry our numbers beside the thesis's, the machine, the commit
and the seeds), and one-line failures for bad input before any site starts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from deploy.cli import build_parser, main
from deploy.evaluate import FULL, QUICK, SECTIONS, Profile, run_evaluation
from deploy.evaluate_thesis import verdict
from proto.bus import DEFAULT_ROUTER_ENDPOINT

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

TINY = Profile(
    name="tiny",
    pattern_structures=("simple-bench",),
    ilp_time_limit_s=5.0,
    plan_structures=("cantilever-half",),
    rl_structures=("cantilever-half",),
    rl_max_env_steps=512,
    evolve_structures=("gen-control",),
    build_structures=(("cantilever-half", 2),),
    cube_edges=(4,),
    stability_structures=("simple-bench",),
    loadmap_structures=("simple-bench",),
    loadmap_checks=3,
    seeds=(0,),
    warm_start=False,
)
"""The smallest evaluation that still asks every service of every section: one structure a
section, the policy from scratch and capped."""


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_a_tiny_evaluation_through_a_real_site(tmp_path: Path) -> None:
    out = tmp_path / "report"
    results = run_evaluation(out, TINY, SECTIONS, note=lambda _line: None)
    assert list(results["sections"]) == list(SECTIONS)
    pngs = sorted(out.glob("*.png"))
    names = {p.name for p in pngs}
    assert {
        "fig-6-1-verdicts.png", "fig-6-2-supports.png", "fig-6-3-funnel.png",
        "fig-6-4-training-cost.png", "fig-6-6-patch-cost.png", "fig-6-7-evolution.png",
        "fig-6-8-builds.png", "fig-6-9-cubes.png", "fig-6-10-throughput.png",
        "fig-stability.png",
    } <= names  # fmt: skip
    for png in pngs:
        assert png.read_bytes()[:8] == PNG_MAGIC, png.name
    page = (out / "index.html").read_text()
    md = (out / "index.md").read_text()
    for png in pngs:
        assert png.name in page and png.name in md
    # our numbers beside the thesis's: the simple bench's greedy verdict, the 4^3 cube
    ours = results["sections"]["patterns"]["patterns"][0]
    assert ours["structure"] == "simple-bench" and ours["strategy"] == "greedy"
    assert f"{ours['unstable_voxels']} of {ours['placed_voxels']}" in md
    assert "16 of 192" in md  # the thesis's greedy simple bench (Fig. 3.8 a)
    cube = results["sections"]["cost"]["cubes"][0]
    assert cube["placements"] == cube["planned"] == 16 and cube["moves"] >= 16
    assert "2 min 22 s" in md  # the thesis's 4^3 cube (§6.5)
    # every table states the machine, the commit and the seeds
    assert results["commit"] and f"commit {results['commit']}" in md
    assert f"{results['machine']['cpus']} CPUs" in md and "seeds 0" in md
    stamp = f"commit {results['commit']}; seeds 0"
    assert page.count("<table>") == page.count("<small>machine: ") > 1
    assert page.count(stamp) == page.count("<table>") + 1  # each table and the introduction
    assert "Summary" in md and "§6.5 Fig. 6.9" in md and "worse than the thesis" in md
    saved = json.loads((out / "results.json").read_text())
    assert saved["sections"]["stability"]["load_maps"][0]["checks"] == 3
    assert saved["sections"]["builds"]["check_stances"] is True
    assert "Every stance of every build was checked" in md


def test_the_verdict_says_worse_plainly() -> None:
    assert verdict(300.0, 142.0, "lower") == "worse than the thesis"
    assert verdict(1.0, 3.7, "lower") == "better than the thesis"
    assert verdict(5.2, 5.0, "lower") == "level with the thesis"
    assert verdict(2.0, 5.0, None) == ""
    assert verdict(3.0, 0.0, "lower") == "worse than the thesis"


def test_evaluate_has_help_with_an_example(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        build_parser().parse_args(["evaluate", "--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert "example:" in out and "--quick" in out and "--only" in out
    args = build_parser().parse_args(["evaluate"])
    assert args.out == Path("report") and not args.quick and args.connect == DEFAULT_ROUTER_ENDPOINT


def test_the_quick_profile_runs_every_section_in_small() -> None:
    assert QUICK.rl_max_env_steps is not None and len(QUICK.seeds) >= 2
    assert QUICK.check_stances and not FULL.check_stances  # the full builds: hours with them
    assert set(SECTIONS) == {"patterns", "sequences", "evolution", "builds", "cost", "stability"}


def test_an_unknown_section_is_a_one_line_failure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["evaluate", "--only", "patterns,nonsense", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("latticetwin: error:") and len(err.splitlines()) == 1
    assert "nonsense" in err and "patterns" in err
    assert not any(tmp_path.iterdir())  # nothing started, nothing written


def test_an_unwritable_report_folder_is_a_one_line_failure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    assert main(["evaluate", "--only", "cost", "--out", str(blocker / "report")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("latticetwin: error: cannot write the report folder")
    assert len(err.splitlines()) == 1
