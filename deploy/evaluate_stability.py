"""The report's stability section, redrawn from our runs beside the thesis's values: the
force balance's solve time against size (§3.1.6, Fig. 3.8) and the robot-load map against an
exact solve per robot load (§7.2)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import NullFormatter

from deploy import evaluate_thesis as thesis
from deploy.evaluate_doc import GREY, Section, Table, save
from deploy.plots import TEAL

# -- §3.1.6 and §7.2 -----------------------------------------------------------------------------


def stability_report(data: dict[str, Any], out: Path) -> Section:
    """Solve time against size beside Fig. 3.8, and the load map against exact solves."""
    sec = Section("Stability solve times and the robot-load map (§3.1.6, Fig. 3.8, §7.2)")
    solves = data["solves"]
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(11.0, 4.0))
    ax_a.scatter(
        [s["voxels"] for s in solves],
        [s["solve_s"] for s in solves],
        color=TEAL,
        label="ours: analyse, solve s (HiGHS)",
    )
    ax_a.scatter(
        [s["voxels"] for s in solves],
        [s["round_trip_s"] for s in solves],
        color=TEAL,
        marker="s",
        facecolors="none",
        label="ours: round trip s",
    )
    ref = list(thesis.SOLVE_S.values())
    ax_a.scatter(
        [v for v, _ in ref],
        [s for _, s in ref],
        marker="x",
        color="black",
        label="thesis: Fig. 3.8 (Gurobi)",
    )
    ax_a.set_xscale("log")
    ax_a.set_yscale("log")
    ax_a.xaxis.set_minor_formatter(NullFormatter())
    ax_a.set_xlabel("voxels (greedy layout)")
    ax_a.set_ylabel("seconds")
    ax_a.set_title("(a) force balance against size")
    ax_a.legend(fontsize=7)
    maps = data["load_maps"]
    if maps:
        x = np.arange(len(maps))
        exact = [m["top_cells"] * m["exact_median_s"] for m in maps]
        ax_b.bar(x - 0.2, exact, 0.4, color=GREY, label="exact solve per top cell")
        ax_b.bar(x + 0.2, [m["map_s"] for m in maps], 0.4, color=TEAL, label="one load map")
        ax_b.set_xticks(x, [f"{m['structure']}\n{m['top_cells']} cells" for m in maps], fontsize=8)
        ax_b.set_ylabel("seconds per structure state")
        ax_b.legend(fontsize=7)
    ax_b.set_title("(b) every walkable cell checked: map against exact")
    path = save(fig, out / "fig-stability.png")
    sec.figure(
        path,
        "(a) The stability service's solve on greedily patterned Table D.3 "
        "structures against size, beside Fig. 3.8's times (voxel cart 1.2 s, covered "
        "shelter and archway 2.7 s, enclosed bench 4.6 s; §3.1.6: 'one to five "
        "seconds'). (b) The robot-load map of a state against an exact solve for a "
        "robot's weight on each walkable top cell.",
    )
    rows = []
    for s in solves:
        r = thesis.SOLVE_S.get(s["structure"])
        v = "" if r is None else thesis.verdict(s["solve_s"], r[1], "lower")
        rows.append(
            [
                s["structure"],
                s["voxels"],
                s["blocks"],
                s["rows"],
                s["cols"],
                f"{s['build_s']:.3f}",
                f"{s['solve_s']:.3f}",
                f"{s['round_trip_s']:.3f}",
                s["failing"],
                "-" if r is None else f"{r[1]:g} s at {r[0]}",
                v or "-",
            ]
        )
        if r is not None:
            sec.compare(
                "§3.1.6 Fig. 3.8",
                f"{s['structure']}: force-balance solve",
                f"{s['solve_s']:.2f} s at {s['voxels']}",
                f"{r[1]:g} s at {r[0]}",
                v,
            )
    sec.table(
        Table(
            "Force-balance solves (greedy layouts, T_snap = 40 N) beside Fig. 3.8",
            [
                "structure",
                "voxels",
                "blocks",
                "LP rows",
                "LP cols",
                "build s",
                "solve s",
                "round trip s",
                "failing blocks",
                "thesis",
                "verdict",
            ],
            rows,
        )
    )
    m_rows = []
    for m in maps:
        m_rows.append(
            [
                m["structure"],
                m["voxels"],
                m["top_cells"],
                f"{m['map_s']:.2f}",
                f"{1e3 * m['exact_median_s']:.1f}",
                f"{1e6 * m['lookup_median_s']:.1f}",
                f"{m['speedup']:.1f}x",
                f"{m['map_s'] / m['exact_median_s']:.0f}",
                f"{m['exact_median_s'] / max(m['lookup_median_s'], 1e-9):,.0f}x",
                f"{m['agree']}/{m['checks']}",
                m["safe_by_map"],
            ]
        )
        sec.compare(
            "§7.2",
            f"{m['structure']}: load map speed-up over exact per-cell solves",
            f"{m['speedup']:.1f}x ({m['agree']}/{m['checks']} agree)",
            thesis.LOAD_MAP_THESIS,
            "better than the thesis (it has no such check)",
        )
    if m_rows:
        sec.table(
            Table(
                "The robot-load map against exact solves: one robot's weight (44.1 N) "
                "on evenly spaced walkable top cells of the MIP layout; speed-up = top "
                "cells x exact median / map solve (every walkable cell checked once per "
                "state); break-even: checks per state from which the map is cheaper; per "
                "check: an exact solve against a lookup once the map exists (the map decides "
                "a whole load on one cell either way)",
                [
                    "structure",
                    "voxels",
                    "top cells",
                    "map s",
                    "exact ms (median)",
                    "lookup us",
                    "speed-up",
                    "break-even checks",
                    "per check",
                    "map = exact",
                    "safe by map",
                ],
                m_rows,
            )
        )
    return sec
