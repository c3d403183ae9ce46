"""Digital-twin benchmark (§4.2, §4.3, §4.4, §6.5, Fig. 6.9): IK, the clip catalog, stance A*, and
the solid cubes built by one robot out of 2x2 blocks.

It prints IK solve times (median and p95, cold from no seed and warm along keyframed paths),
the compile seconds and validation summary of the clip catalog (when ``services.twin.clips``
is built), stance A* times and expanded nodes (a flat walk, the twelve-course staircase of
Fig. 4.4, and a walled-in goal proven unreachable), then one row per solid cube: placements,
climb plates, moves, moves per placement, simulated seconds per placement, simulated build
time and the wall seconds its planning took, beside the thesis's figures.

    .venv/bin/python bench/twin.py                       # everything, cubes 4, 8 and 16
    .venv/bin/python bench/twin.py --cubes 4 8           # skip the 16³ (minutes of planning)
    .venv/bin/python bench/twin.py --cubes 4 --real-mode # step back onto each placed block
    .venv/bin/python bench/twin.py --skip-ik --skip-clips --skip-astar

The thesis's figures (§6.5, Fig. 6.9, one robot, 2x2 blocks): 18 / 134 / 1,038 "placements"
(predicted n³/4 = 16 / 128 / 1,024), 7.9 / 8.5 / 14.4 s per placement, simulated build time
2 min 22 s / 19 min / 4 h 09 min for the 4³ / 8³ / 16³ cubes; a move takes 9.0 s (§6.5.1).
Its count is placements plus "the handful of extra moves the robot spends repositioning" on the
twin's playback clock; ours counts every move of every cycle (pickup, each walk action, the
gesture, the walk home) at 9.0 s each, so moves per placement and seconds per placement are
the walk's honest cost and sit well above the thesis's.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from services.twin.build import BuildSettings, build_structure
from services.twin.kinematics import fk, ik
from services.twin.robot import default_robot
from services.twin.stagger import solid_cube_blocks
from services.twin.stance import Goal, PlanResult, PlanSettings, plan
from services.twin.world import Foot, Stance, World

THESIS_CUBES: dict[int, tuple[int, float, str]] = {
    4: (18, 7.9, "2 min 22 s"),
    8: (134, 8.5, "19 min"),
    16: (1038, 14.4, "4 h 09 min"),
}
"""Fig. 6.9 and §6.5: edge -> (placements, s per placement, simulated build time)."""

START = Stance((Foot(-1, 1, 0, 0), Foot(0, 1, 0, 0)), 0, 0)
"""Resting stance on the floor facing +x, feet over columns j = 1, 2."""


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q))


def hms(seconds: float) -> str:
    s = round(seconds)
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h} h {m:02d} min {sec:02d} s" if h else f"{m} min {sec:02d} s"


def bench_ik(n_cold: int, n_paths: int, keyframes: int, seed: int) -> None:
    """Cold: random joints within 90 % of the limits, FK, then IK from no seed. Warm: paths of
    ``keyframes`` poses interpolated between two random configurations, each solve seeded with
    the previous solution (as the clip compiler does)."""
    rob = default_robot()
    rng = np.random.default_rng(seed)
    lo, hi = 0.9 * rob.lower_rad, 0.9 * rob.upper_rad

    def timed(target: np.ndarray, q_prev: np.ndarray | None) -> tuple[float, bool, np.ndarray]:
        t0 = time.perf_counter()
        res = ik(target, q_prev, robot=rob)
        return (time.perf_counter() - t0) * 1e3, res.success, res.q_rad

    cold: list[float] = []
    cold_ok = 0
    for _ in range(n_cold):
        target = fk(rng.uniform(lo, hi), rob).base_T_foot_b
        ms, ok, _ = timed(target, None)
        cold.append(ms)
        cold_ok += int(ok)
    warm: list[float] = []
    warm_ok = 0
    for _ in range(n_paths):
        qa, qb = rng.uniform(lo, hi), rng.uniform(lo, hi)
        q_prev = ik(fk(qa, rob).base_T_foot_b, None, robot=rob).q_rad
        for t in np.linspace(0.0, 1.0, keyframes)[1:]:
            ms, ok, q_prev = timed(fk(qa + t * (qb - qa), rob).base_T_foot_b, q_prev)
            warm.append(ms)
            warm_ok += int(ok)
    print("== IK (kinematics.ik, targets from FK of random joints)")
    for name, xs, n_ok in (("cold", cold, cold_ok), ("warm", warm, warm_ok)):
        print(
            f"  {name:5s} n={len(xs):5d}  median {statistics.median(xs):7.3f} ms  "
            f"p95 {pct(xs, 95):7.3f} ms  solved {n_ok}/{len(xs)}"
        )
    sys.stdout.flush()


def bench_clips() -> None:
    """The catalog's compile seconds and validation summary, if the clips modules exist."""
    print("== clip catalog")
    try:
        from services.twin.clip_cache import load_or_compile
        from services.twin.clip_validation import validate
    except ImportError:
        print("  clips: not built")
        return
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        library = load_or_compile(Path(tmp))
        wall = time.perf_counter() - t0
    print(
        f"  compiled {len(library.clips)} clips ({library.n_keyframes} keyframes) in "
        f"{library.compile_s:.1f} s ({wall:.1f} s with the cache write); "
        f"{len(library.failed)} failed"
    )
    t0 = time.perf_counter()
    report = validate(library)
    print(
        f"  validation: {report.runs_passed}/{report.runs} runs passed over {report.clips} core "
        f"clips ({report.actions} actions, {report.facings} facings x {report.offsets} offsets), "
        f"worst FK miss {report.worst_error_mm:.3f} mm, {report.branch_jumps} branch jumps, "
        f"{time.perf_counter() - t0:.1f} s"
    )
    sys.stdout.flush()


def staircase(courses: int) -> World:
    """Fig. 4.4's staircase: one-voxel risers, two-cell treads, four cells wide, from x = 4."""
    heights = {
        (x, j): 2 * n for n in range(1, courses + 1) for x in range(2 + 2 * n, 4 + 2 * n)
        for j in range(4)
    }  # fmt: skip
    return World.from_heights(heights)


def walled_in() -> World:
    """A ring wall three voxels tall around columns 9..13 x -2..3: taller than any catalog
    climb, so the goal inside is unreachable (the pre-check proves it)."""
    return World.from_cells(
        (i, j, k) for i in range(8, 15) for j in range(-3, 5) for k in range(3)
        if not (9 <= i <= 13 and -2 <= j <= 3)
    )  # fmt: skip


def bench_astar(repeats: int) -> None:
    cases: list[tuple[str, Callable[[], PlanResult]]] = [
        ("flat walk, 10 cells", lambda: plan(World(frozenset()), START, Goal(Foot(10, 1, 0, 0)))),
        ("12-course staircase", lambda: plan(staircase(12), START, Goal(Foot(27, 1, 24, 0)))),
        ("walled-in goal", lambda: plan(walled_in(), START, Goal(Foot(11, 0, 0, 0)))),
        (
            "walled-in, no pre-check",
            lambda: plan(
                walled_in(), START, Goal(Foot(11, 0, 0, 0)), settings=PlanSettings(precheck=False)
            ),
        ),
    ]
    print(f"== stance A* (median of {repeats} searches, fresh world each)")
    for name, run in cases:
        times, last = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            last = run()
            times.append((time.perf_counter() - t0) * 1e3)
        assert last is not None
        print(
            f"  {name:24s} {last.status:12s} {len(last.path):3d} moves  "
            f"{last.expanded:6d} expanded  median {statistics.median(times):8.2f} ms  "
            f"({last.reason})"
        )
    sys.stdout.flush()


def bench_cubes(edges: list[int], real_mode: bool) -> None:
    mode = "real mode (step-on)" if real_mode else "walk-back"
    print(f"== solid cubes, one robot, 2x2 blocks, {mode} (Fig. 6.9; thesis in brackets)")
    print(
        f"  {'cube':5s} {'placed':>11s} {'plates':>6s} {'failed':>6s} {'moves':>6s} "
        f"{'moves/pl':>8s} {'sim s/pl':>13s} {'sim build time':>30s} {'plan wall s':>11s}"
    )
    sys.stdout.flush()
    for n in edges:
        result = build_structure(solid_cube_blocks(n), 1, BuildSettings(real_mode=real_mode))
        th_pl, th_spp, th_time = THESIS_CUBES.get(n, (0, 0.0, "-"))
        stepped = sum(p.stepped_on for p in result.placements)
        print(
            f"  {n:2d}^3  {result.placements_done:4d} [{th_pl:4d}] {result.supports_placed:6d} "
            f"{len(result.failed):6d} {result.total_moves:6d} {result.moves_per_placement:8.1f} "
            f"{result.sim_s_per_placement:6.1f} [{th_spp:4.1f}] "
            f"{hms(result.sim_time_s):>16s} [{th_time:>10s}] {result.planning_wall_s:11.1f}"
            + (f"  step-ons {stepped}" if real_mode else "")
        )
        sys.stdout.flush()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--cubes", type=int, nargs="*", default=[4, 8, 16])
    parser.add_argument("--real-mode", action="store_true", help="step back onto each block")
    parser.add_argument("--ik-cold", type=int, default=500, help="cold IK solves")
    parser.add_argument("--ik-paths", type=int, default=50, help="warm keyframed paths")
    parser.add_argument("--ik-keyframes", type=int, default=20, help="keyframes per path")
    parser.add_argument("--astar-repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip-ik", action="store_true")
    parser.add_argument("--skip-clips", action="store_true")
    parser.add_argument("--skip-astar", action="store_true")
    args = parser.parse_args(argv)
    if not args.skip_ik:
        bench_ik(args.ik_cold, args.ik_paths, args.ik_keyframes, args.seed)
    if not args.skip_clips:
        bench_clips()
    if not args.skip_astar:
        bench_astar(args.astar_repeats)
    if args.cubes:
        bench_cubes(args.cubes, args.real_mode)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
