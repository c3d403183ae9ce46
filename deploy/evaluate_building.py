"""The report's building sections, redrawn from our runs beside the thesis's values: §6.3's
target evolution (Table 6.1, Fig. 6.7), §6.4's builds in three modes (Fig. 6.8), §6.5's cubes
and throughput (Figs. 6.9, 6.10)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from deploy import evaluate_thesis as thesis
from deploy.evaluate_doc import GREY, Section, Table, fmt_s, save
from deploy.plots import ORANGE, TEAL, throughput_plot
from services.fleet import cost

# -- §6.3 ----------------------------------------------------------------------------------------


def evolution_report(data: dict[str, Any], out: Path) -> Section:
    """Table 6.1 regenerated and Fig. 6.7's patch-wise growth."""
    sec = Section("§6.3 Target evolution (Table 6.1, Fig. 6.7)")
    rows = []
    for r in data["evolutions"]:
        ref = thesis.TABLE_6_1.get(r["structure"])
        grown = r["voxels_grown"] - r["voxels_raw"]
        rows.append(
            [
                r["structure"],
                f"{r['voxels_raw']} -> {r['voxels_grown']}",
                f"{r['coverage']:.0%}",
                r["blocks"],
                r["outcome"],
                f"{r['detect_grow_s']:.2f}",
                f"{r['total_s']:.1f}",
                "-" if ref is None else f"{ref.raw} -> {ref.grown}",
                "-" if ref is None else "100 %",
                "-" if ref is None else ref.bricks,
                "-" if ref is None else f"{ref.time_s:g} s",
            ]
        )
        cover = "level with the thesis" if r["buildable"] else "worse than the thesis"
        sec.compare(
            "§6.3 Table 6.1",
            f"{r['structure']}: coverage of the original",
            f"{r['coverage']:.0%}",
            "100 %",
            cover,
        )
        if ref is not None:
            same_shape = abs(r["voxels_raw"] - ref.raw) <= thesis.TOLERANCE * ref.raw
            sec.compare(
                "§6.3 Table 6.1",
                f"{r['structure']}: voxels added by growth",
                f"+{grown} ({r['voxels_raw']} raw)",
                f"+{ref.grown - ref.raw} ({ref.raw} raw)",
                thesis.verdict(float(grown), float(ref.grown - ref.raw), "lower")
                if same_shape
                else "context: our shape differs in size from the thesis's",
            )
            sec.compare(
                "§6.3 Table 6.1",
                f"{r['structure']}: bricks",
                str(r["blocks"]),
                str(ref.bricks),
                thesis.verdict(r["blocks"], ref.bricks, None),
            )
            sec.compare(
                "§6.3 Table 6.1",
                f"{r['structure']}: time (job total)",
                f"{r['total_s']:.1f} s",
                f"{ref.time_s:g} s",
                thesis.verdict(r["total_s"], ref.time_s, "lower"),
            )
    shapes = [r for r in data["evolutions"] if r["structure"].startswith("gen-")]
    if shapes:
        built = sum(r["buildable"] for r in shapes)
        sec.compare(
            "§6.3",
            "generalisation shapes at 100 % coverage of the original",
            f"{built} of {len(shapes)}",
            "13 of 13",
            "level with the thesis" if built == len(shapes) else "worse than the thesis",
        )
    warm = "warm-started" if data.get("warm_start", True) else "from scratch (not warm-started)"
    cap = data["rl_max_env_steps"]
    capped = "uncapped" if cap is None else f"capped at {cap} PPO steps per patch"
    sec.text(f"Final builds by the policy, {warm}, {capped}; time is the job's whole run.")
    sec.table(
        Table(
            "Table 6.1 regenerated: growth, then the policy's build, beside the thesis's rows",
            [
                "structure",
                "ours: voxels raw -> grown",
                "coverage",
                "bricks",
                "outcome",
                "detect+grow s",
                "total s",
                "thesis: raw -> grown",
                "thesis: coverage",
                "thesis: bricks",
                "thesis: time",
            ],
            rows,
        )
    )
    patches = [
        (r["structure"], p)
        for r in data["evolutions"]
        for p in r["patches"]
        or [  # a target the reply lists no patch growth for: the whole target as one bar
            {
                "patch": "all",
                "voxels": r["voxels_raw"],
                "added": r["voxels_grown"] - r["voxels_raw"],
            }
        ]
    ]
    if patches:
        fig, ax = plt.subplots(figsize=(max(5.0, 0.6 * len(patches) + 2), 3.8))
        labels = [f"{n}\np{p['patch']}" for n, p in patches]
        raw = [p["voxels"] for _, p in patches]
        added = [p["added"] for _, p in patches]
        ax.bar(range(len(patches)), raw, color=GREY, label="original voxels")
        ax.bar(range(len(patches)), added, bottom=raw, color=TEAL, label="support grown")
        ax.set_xticks(range(len(patches)), labels, fontsize=7)
        ax.set_ylabel("voxels")
        ax.set_title("Fig. 6.7: patch-wise evolution")
        ax.legend(fontsize=7)
        path = save(fig, out / "fig-6-7-evolution.png")
        arche = [r for r in data["evolutions"] if r["structure"] == "arche"]
        note = (
            ""
            if arche
            else (
                " The arche itself runs only in the full evaluation; here each "
                "evolved shape's own patches are shown."
            )
        )
        sec.figure(
            path,
            "Fig. 6.7 redrawn from the evolve replies: each bar a planner patch, "
            "grey the original voxels, teal the support grown before it builds (thesis: "
            f"the arche grows by about 15 %, its arch patch twice the piers').{note}",
        )
        for r in arche:
            share = (r["voxels_grown"] - r["voxels_raw"]) / r["voxels_raw"]
            sec.compare(
                "§6.3 Fig. 6.7",
                "arche growth",
                f"{share:.0%}",
                "about 15 %",
                thesis.verdict(share, thesis.ARCHE_GROWTH, "lower"),
            )
    return sec


# -- §6.4 ----------------------------------------------------------------------------------------


def builds_report(data: dict[str, Any], out: Path) -> Section:
    """Fig. 6.8: each structure's three build modes, the step-on overhead and speed-up."""
    sec = Section("§6.4 Structure builds in three modes (Fig. 6.8)")
    rows = data["builds"]
    fig, ax = plt.subplots(figsize=(8.0, 4.0))
    modes = (("sequential", GREY), ("step_on", ORANGE), ("parallel", TEAL))
    for m_i, (mode, colour) in enumerate(modes):
        xs = [i + (m_i - 1) * 0.27 for i in range(len(rows))]
        ax.bar(
            xs,
            [r[mode]["sim_s"] / 60 for r in rows],
            0.27,
            color=colour,
            label=mode.replace("_", "-"),
        )
    ax.set_xticks(
        range(len(rows)),
        [f"{r['structure']} ({r['robots']})" for r in rows],
        fontsize=8,
    )
    ax.set_ylabel("simulated build time (min)")
    ax.set_title("Fig. 6.8: build time in three modes (fleet size in brackets)")
    ax.legend(fontsize=8)
    path = save(fig, out / "fig-6-8-builds.png")
    sec.figure(
        path,
        "Fig. 6.8 redrawn from the fleet's build jobs (simulated clock): "
        "sequential, sequential with step-on, the fleet in parallel (thesis: step-on "
        "costs 26-37 % at two robots and 10 % at four; the parallel build divides the "
        "sequential one by the fleet size).",
    )
    if data.get("check_stances", True):
        sec.text("Every stance of every build was checked with the stability service.")
    else:
        sec.text(
            "These builds did not check stances with the stability service (as the thesis's "
            "did not): on the larger structures one check costs seconds here, a limit-load or "
            "exact solve per stance. The quick profile's builds check every stance."
        )
    table_rows = []
    for r in rows:
        seq, step, par = (
            r["sequential"]["sim_s"],
            r["step_on"]["sim_s"],
            r["parallel"]["sim_s"],
        )
        overhead = step / seq - 1 if seq else float("nan")
        speedup = seq / par if par else float("nan")
        low, high = thesis.STEP_ON_OVERHEAD.get(r["robots"], (float("nan"), float("nan")))
        v_over = thesis.in_range(overhead, low, high, "lower") if math.isfinite(low) else ""
        v_speed = thesis.verdict(speedup, float(r["robots"]), "higher")
        partial = ""
        if r["plan_coverage"] < 1.0:  # a partial build: its times say little about the whole
            partial = f"worse than the thesis: the plan covers {r['plan_coverage']:.0%}"
            v_over, v_speed = partial, partial
        placed = f"{r['parallel']['placements']}/{r['parallel']['planned']}"
        table_rows.append(
            [
                f"{r['structure']} ({r['robots']})",
                f"{r['plan_coverage']:.0%} ({r.get('plan_strategy', 'search')})",
                placed,
                fmt_s(seq),
                fmt_s(step),
                fmt_s(par),
                f"{overhead:+.0%}",
                "-"
                if not math.isfinite(low)
                else (f"{low:.0%}" if low == high else f"{low:.0%}-{high:.0%}"),
                f"{speedup:.2f}x",
                f"{r['robots']}x",
                r["sequential"]["moves"],
                r["step_on"]["moves"],
            ]
        )
        if math.isfinite(low):
            sec.compare(
                "§6.4 Fig. 6.8",
                f"{r['structure']} ({r['robots']} robots): step-on overhead",
                f"{overhead:+.0%}",
                (f"{low:.0%}" if low == high else f"{low:.0%}-{high:.0%}"),
                v_over,
            )
        sec.compare(
            "§6.4 Fig. 6.8",
            f"{r['structure']} ({r['robots']} robots): parallel speed-up",
            f"{speedup:.2f}x",
            f"{r['robots']}x",
            v_speed,
        )
        if r["structure"] == "voxel-cart":
            for mode, ref in (
                ("sequential", thesis.VOXEL_CART_MIN[0]),
                ("parallel", thesis.VOXEL_CART_MIN[1]),
            ):
                ours_s = r[mode]["sim_s"]
                sec.compare(
                    "§6.4",
                    f"voxel cart (4 robots), {mode}",
                    fmt_s(ours_s),
                    fmt_s(60 * ref),
                    partial or thesis.verdict(ours_s, 60 * ref, "lower"),
                )
    sec.table(
        Table(
            "Fig. 6.8's builds beside the thesis (§6.4)",
            [
                "structure (robots)",
                "plan coverage (planner)",
                "placed",
                "sequential",
                "seq + step-on",
                "parallel",
                "ours: step-on",
                "thesis: step-on",
                "ours: speed-up",
                "thesis: speed-up",
                "moves",
                "moves step-on",
            ],
            table_rows,
        )
    )
    return sec


# -- §6.5 ----------------------------------------------------------------------------------------


def cost_report(data: dict[str, Any], out: Path) -> Section:
    """Fig. 6.9's cubes and projection, Fig. 6.10 and eq. 6.6 at the cubes' moves per cell."""
    sec = Section("§6.5 Build cost and throughput (Figs. 6.9, 6.10)")
    cubes = data["cubes"]
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(11.0, 4.2))
    edges = [c["edge"] for c in cubes]
    x = np.arange(len(cubes))
    ax_a.bar(x - 0.2, [c["sim_s"] / 60 for c in cubes], 0.4, color=TEAL, label="ours")
    ax_a.bar(
        x + 0.2,
        [thesis.CUBES[e].sim_s / 60 if e in thesis.CUBES else 0 for e in edges],
        0.4,
        color=GREY,
        label="thesis (§6.5)",
    )
    ax_a.set_yscale("log")
    ax_a.set_xticks(x, [f"{e}^3" for e in edges])
    ax_a.set_ylabel("simulated build time (min)")
    ax_a.set_title("(a) solid cubes, one robot")
    ax_a.legend(fontsize=8)
    grid = np.array([4, 8, 16, 32, 64, 128], float)
    ax_b.plot(grid, grid**3 / 4, "--", color="black", lw=1, label="n^3/4")
    ax_b.scatter(
        edges,
        [c["placements"] for c in cubes],
        color=TEAL,
        zorder=3,
        label="ours: placements",
    )
    ax_b.scatter(
        edges,
        [c["moves"] for c in cubes],
        color=TEAL,
        marker="s",
        facecolors="none",
        label="ours: moves",
    )
    known = [e for e in edges if e in thesis.CUBES]
    ax_b.scatter(
        known,
        [thesis.CUBES[e].moves for e in known],
        marker="x",
        color="black",
        label="thesis: measured",
    )
    beyond = grid[grid > 16]
    ax_b.scatter(beyond, beyond**3 / 4, color=ORANGE, label="projection, (n/16)^3 robots")
    for n in beyond:
        ax_b.annotate(
            f"{int((n / 16) ** 3)} robots",
            (n, n**3 / 4),
            fontsize=7,
            textcoords="offset points",
            xytext=(-10, 6),
            color=ORANGE,
        )
    ax_b.set_xscale("log", base=2)
    ax_b.set_yscale("log")
    ax_b.set_xlabel("cube edge (cells)")
    ax_b.set_ylabel("count")
    ax_b.set_title("(b) placements against edge")
    ax_b.legend(fontsize=7)
    path = save(fig, out / "fig-6-9-cubes.png")
    largest = max(cubes, key=lambda c: c["edge"]) if cubes else None
    proj = (
        ""
        if largest is None or largest["edge"] != 16
        else (
            f" Beyond 16^3, one robot per patch: a 32^3 cube takes 8 robots and a 128^3 512, each "
            f"building one 16^3 patch in about {fmt_s(largest['sim_s'])} (thesis: 4 h 09 min)."
        )
    )
    sec.figure(
        path,
        "Fig. 6.9 redrawn from the twin's build jobs: (a) simulated time per cube "
        "beside the thesis's 2 min 22 s, 19 min and 4 h 09 min; (b) placements and moves "
        f"against the n^3/4 line, with the projection carried forward.{proj}",
    )
    rows = []
    for c in cubes:
        ref = thesis.CUBES.get(c["edge"])
        rows.append(
            [
                f"{c['edge']}^3",
                f"{c['placements']}/{c['planned']}",
                c["moves"],
                "-" if ref is None else f"{ref.moves} (n^3/4 = {ref.predicted})",
                fmt_s(c["sim_s"]),
                "-" if ref is None else fmt_s(ref.sim_s),
                f"{c['sim_s_per_placement']:.1f}",
                "-" if ref is None else f"{ref.s_per_placement:g}",
                f"{c['wall_s']:.1f}",
            ]
        )
        if ref is not None:
            sec.compare(
                "§6.5 Fig. 6.9",
                f"{c['edge']}^3 cube: simulated time",
                fmt_s(c["sim_s"]),
                fmt_s(ref.sim_s),
                thesis.verdict(c["sim_s"], ref.sim_s, "lower"),
            )
            sec.compare(
                "§6.5 Fig. 6.9",
                f"{c['edge']}^3 cube: moves (placements)",
                f"{c['moves']} ({c['placements']})",
                f"{ref.moves} ({ref.predicted})",
                thesis.verdict(c["moves"], ref.moves, "lower"),
            )
            sec.compare(
                "§6.5",
                f"{c['edge']}^3 cube: simulated s per placement",
                f"{c['sim_s_per_placement']:.1f}",
                f"{ref.s_per_placement:g}",
                thesis.verdict(c["sim_s_per_placement"], ref.s_per_placement, "lower"),
            )
    sec.table(
        Table(
            "Solid cubes beside the thesis (§6.5)",
            [
                "cube",
                "placed",
                "ours: moves",
                "thesis: moves",
                "ours: time",
                "thesis: time",
                "ours: s/placement",
                "thesis: s/placement",
                "wall s",
            ],
            rows,
        )
    )
    mu = data["moves_per_cell"]
    if data["rate_mm3_per_min"] is not None:
        mine = cost.ours(mu)
        path = throughput_plot(out / "fig-6-10-throughput.png", mine)
        sec.figure(
            path,
            "Fig. 6.10 redrawn (eqs. 6.1-6.6): the thesis's MILAbot v2 (teal) at "
            f"0.525 moves per cell and ours (orange) at the cubes' {mu:.2f}.",
        )
        sec.compare(
            "§6.5.1 eq. 6.1",
            "moves per cell placed (the cubes)",
            f"{mu:.2f}",
            "0.525",
            thesis.verdict(mu, cost.MOVES_PER_CELL_V2, "lower"),
        )
        sec.compare(
            "§6.5.1 eq. 6.3",
            "Q_v2, mm^3/min",
            f"{mine.rate_mm3_per_min:.3g}",
            f"{cost.MILABOT_V2.rate_mm3_per_min:.3g}",
            thesis.verdict(mine.rate_mm3_per_min, cost.MILABOT_V2.rate_mm3_per_min, "higher"),
        )
        m_rows = []
        for m in data["matches"]:
            n_o, r_o = m["ours"]
            n_t, r_t = thesis.MATCHES.get(m["system"], tuple(m["thesis"]))
            v = thesis.verdict(float(r_o), float(r_t), "higher")
            m_rows.append(
                [
                    m["system"],
                    f"{m['rate_mm3_per_min']:.3g}",
                    f"{m['price_usd']:,.0f}",
                    n_o,
                    f"{r_o:.1f}x",
                    n_t,
                    f"{r_t:g}x",
                    v,
                ]
            )
            sec.compare(
                "§6.5.2 eq. 6.6",
                f"{m['system']}: MILAbots to match, times cheaper",
                f"{n_o}, {r_o:.1f}x",
                f"{n_t}, {r_t:g}x",
                v,
            )
        sec.table(
            Table(
                "Eq. 6.6 at our moves per cell beside the thesis (§6.5.2)",
                [
                    "system",
                    "rate mm^3/min",
                    "price USD",
                    "ours: N",
                    "ours: cheaper",
                    "thesis: N",
                    "thesis: cheaper",
                    "verdict",
                ],
                m_rows,
            )
        )
    return sec
