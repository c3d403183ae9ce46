"""The report's planning sections, redrawn from our runs beside the thesis's values: §6.1's
pattern verdicts and support material (Figs. 6.1, 6.2) and §6.2's action funnel and training
cost (Figs. 6.3-6.6)."""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from deploy import evaluate_thesis as thesis
from deploy.evaluate_doc import GREY, Section, Table, fit_log, save
from deploy.plots import ORANGE, TEAL

# -- §6.1 ----------------------------------------------------------------------------------------


def patterns_report(data: dict[str, Any], plans: list[dict[str, Any]], out: Path) -> Section:
    """Figs. 6.1 and 6.2 and their tables; the suite's plans join Fig. 6.1 as the planner."""
    sec = Section("§6.1 Patterns and supports (Figs. 6.1, 6.2)")
    rows = data["patterns"]
    names = list(dict.fromkeys(r["structure"] for r in rows))
    by = {(r["structure"], r["strategy"]): r for r in rows}
    planned = {(p["structure"], p["strategy"]): p for p in plans if p["seed"] in (None, 0)}
    strategies = ["greedy", "ilp", "search", "rl"]
    lowest = 100.0
    fig, ax = plt.subplots(figsize=(9.0, 4.4))
    width = 0.2
    for s_i, strategy in enumerate(strategies):
        xs, ys, labels = [], [], []
        for n_i, name in enumerate(names):
            r = by.get((name, strategy)) or planned.get((name, strategy))
            if r is None:
                continue
            placed = r.get("placed_voxels", r["voxels"])
            unstable = (
                r["unstable_voxels"]
                if strategy in ("greedy", "ilp")
                else (r["unstable_voxels"] + round((1.0 - r["coverage"]) * r["voxels"]))
            )
            xs.append(n_i + (s_i - 1.5) * width)
            ys.append(100.0 * (1.0 - unstable / placed) if placed else 100.0)
            labels.append(str(unstable))
        colour = (GREY, TEAL, "#5b8def", ORANGE)[s_i]
        if not xs:
            continue
        lowest = min(lowest, *ys)
        bars = ax.bar(xs, ys, width, label=f"ours: {strategy}", color=colour)
        for bar, label in zip(bars, labels, strict=True):
            ax.annotate(
                label,
                (bar.get_x() + width / 2, bar.get_height()),
                ha="center",
                va="bottom",
                fontsize=6,
            )
    for n_i, name in enumerate(names):
        ref = thesis.FIG_6_1.get(name)
        if ref is None:
            continue
        for s_i, unstable in ((0, ref.greedy_unstable), (1, ref.ilp_unstable)):
            ax.scatter(
                n_i + (s_i - 1.5) * width,
                100.0 * (1 - unstable / ref.voxels),
                marker="x",
                color="black",
                zorder=4,
                s=30,
            )
    ax.scatter([], [], marker="x", color="black", label="thesis (Fig. 3.8, §6.1)")
    ax.axhline(100.0, ls="--", color="black", lw=0.8)
    ax.set_ylim(max(0.0, min(lowest, 75.0) - 5.0), 104)
    ax.set_xticks(range(len(names)), names, fontsize=8)
    ax.set_ylabel("voxels passing the analysis (%)")
    ax.set_title("Fig. 6.1: verdicts per pattern strategy (planner: unstable + uncovered)")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=5)
    path = save(fig, out / "fig-6-1-verdicts.png")
    table_rows = []
    for name in names:
        ref = thesis.FIG_6_1.get(name)
        for strategy in ("greedy", "ilp"):
            r = by[(name, strategy)]
            theirs: int | None = None
            their_share: float | None = None
            if ref is not None:
                theirs = ref.greedy_unstable if strategy == "greedy" else ref.ilp_unstable
                their_share = theirs / ref.voxels
            v = thesis.verdict(  # shares, as the two voxelisations differ a little in size
                1.0 - r["pass_rate"], their_share, "lower"
            )
            their_text = "-" if ref is None else f"{theirs} of {ref.voxels}"
            table_rows.append(
                [
                    name,
                    strategy,
                    f"{r['unstable_voxels']} of {r['placed_voxels']}",
                    f"{r['pass_rate']:.1%}",
                    their_text,
                    r["blocks"],
                    r["untileable"],
                    f"{r['pattern_s']:.2f}",
                    r["status"],
                    v or "-",
                ]
            )
            sec.compare(
                "§6.1 Fig. 6.1",
                f"{name} {strategy}: unstable voxels",
                f"{r['unstable_voxels']} of {r['placed_voxels']}",
                their_text,
                v,
            )
    for name in names:
        for strategy in ("search", "rl"):
            p = planned.get((name, strategy))
            if p is None:
                continue
            ok = p["buildable"] and p["unstable_voxels"] == 0
            v = "level with the thesis" if ok else "worse than the thesis"
            sec.compare(
                "§6.2 Fig. 6.1",
                f"{name} planner ({strategy}): unstable voxels",
                f"{p['unstable_voxels']}, coverage {p['coverage']:.0%}",
                "0 (policy, every target)",
                v,
            )
    sec.figure(
        path,
        "Fig. 6.1 redrawn: each bar the share of voxels that pass the force "
        "balance at 40 N, labelled with the unstable count; crosses are the thesis's "
        "greedy and MIP values (Fig. 3.8, §6.1). The planner's bars (the suite's plans, "
        "seed 0) count uncovered target voxels as failing.",
    )
    sec.table(
        Table(
            "Pattern verdicts (T_snap = 40 N) beside the thesis (Fig. 3.8, §6.1)",
            [
                "structure",
                "strategy",
                "ours: unstable",
                "ours: pass",
                "thesis: unstable",
                "blocks",
                "untileable",
                "pattern s",
                "MIP status",
                "verdict",
            ],
            table_rows,
        )
    )
    supports = data["supports"]
    if supports:
        fig, ax = plt.subplots(figsize=(8.0, 4.0))
        s_names = list(dict.fromkeys(r["structure"] for r in supports))
        for m_i, mode in enumerate(("columns", "tree")):
            vals = {r["structure"]: r for r in supports if r["mode"] == mode}
            xs = [i + (m_i - 0.5) * 0.38 for i in range(len(s_names))]
            ys = [100 * vals[n]["fraction"] if n in vals else 0.0 for n in s_names]
            bars = ax.bar(xs, ys, 0.38, label=f"ours: {mode}", color=(GREY, TEAL)[m_i])
            for bar, n in zip(bars, s_names, strict=True):
                if n in vals:
                    ax.annotate(
                        str(vals[n]["support_voxels"]),
                        (bar.get_x() + 0.19, bar.get_height()),
                        ha="center",
                        va="bottom",
                        fontsize=8,
                        weight="bold",
                    )
        for m_i, mode in enumerate(("columns", "tree")):
            low, high = thesis.SUPPORT_FRACTION[mode]
            ax.axhspan(
                100 * low,
                100 * high,
                color=(GREY, TEAL)[m_i],
                alpha=0.12,
                label=f"thesis range, {mode}",
            )
        ax.axhline(100, ls="--", color="black", lw=0.8)
        ax.set_yscale("log")
        ax.set_xticks(range(len(s_names)), s_names, fontsize=8)
        ax.set_ylabel("support voxels / structure voxels (%)")
        ax.set_title("Fig. 6.2: support material per support strategy")
        ax.legend(fontsize=7)
        path = save(fig, out / "fig-6-2-supports.png")
        sec.figure(
            path,
            "Fig. 6.2 redrawn: support material under the greedy layout until the "
            "verdict clears, as a share of the structure (bold: support voxels); shaded: "
            "the thesis's ranges over its four targets, columns 33-432 %, tree 2-61 % "
            "(§6.1).",
        )
        s_rows = []
        for r in supports:
            low, high = thesis.SUPPORT_FRACTION[r["mode"]]
            v = thesis.in_range(r["fraction"], low, high, "lower")
            if not r["stable"]:
                v = "worse than the thesis (does not clear)"
            s_rows.append(
                [
                    r["structure"],
                    r["mode"],
                    r["support_voxels"],
                    r["structure_voxels"],
                    f"{r['fraction']:.0%}",
                    f"{100 * low:.0f}-{100 * high:.0f} %",
                    "yes" if r["stable"] else "NO",
                    r["iterations"],
                    f"{r['seconds']:.1f}",
                    v,
                ]
            )
            sec.compare(
                "§6.1 Fig. 6.2",
                f"{r['structure']} {r['mode']}: support / structure",
                f"{r['fraction']:.0%}",
                f"{100 * low:.0f}-{100 * high:.0f} %",
                v,
            )
        sec.table(
            Table(
                "Support material under the greedy layout beside the thesis (§6.1)",
                [
                    "structure",
                    "mode",
                    "support voxels",
                    "structure voxels",
                    "ours",
                    "thesis range",
                    "stands",
                    "iterations",
                    "s",
                    "verdict",
                ],
                s_rows,
            )
        )
    return sec


# -- §6.2 ----------------------------------------------------------------------------------------


def _rl_by_structure(plans: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for p in plans:
        if p["strategy"] == "rl":
            out.setdefault(p["structure"], []).append(p)
    return out


def sequences_report(data: dict[str, Any], out: Path) -> Section:
    """Figs. 6.3-6.6 from the plan replies: funnel, branching, cost per structure and per patch."""
    sec = Section("§6.2 Sequence planning (Figs. 6.3-6.6)")
    plans = data["plans"]
    cap = data["rl_max_env_steps"]
    if cap is not None:
        sec.text(
            f"The policy is capped at {cap} PPO steps per patch in this run (the thesis's "
            "runs are uncapped); a patch the cap stops hands over to the policy-guided "
            "search, so training costs here are lower bounds of an uncapped run."
        )
    if not data.get("warm_start", True):
        sec.text(
            "Every patch's policy trains from scratch here; the thesis's and the full run's "
            "patches warm-start from the cantilever policy (§3.3.4), trained once per site."
        )
    search = [p for p in plans if p["strategy"] == "search"]
    rl = _rl_by_structure(plans)
    # Fig. 6.3
    largest = max(search, key=lambda p: p["voxels"]) if search else None
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(11.0, 4.2))
    if largest is not None and largest["funnel"] is not None:
        stages = ["conceivable", "in bounds", "on target", "legal (median)"]
        x = np.arange(4)
        ax_a.bar(
            x - 0.2,
            largest["funnel"],
            0.4,
            color=TEAL,
            label=f"ours: {largest['structure']}",
        )
        ax_a.bar(
            x + 0.2,
            thesis.FUNNEL_ENCLOSED_BENCH,
            0.4,
            color=GREY,
            label="thesis: enclosed bench",
        )
        ax_a.set_yscale("log")
        ax_a.set_xticks(x, stages, fontsize=8)
        ax_a.set_title("(a) action funnel, widest patch")
        ax_a.legend(fontsize=7)
    names = [p["structure"] for p in search]
    med = [p["legal_median"] for p in search]
    p90 = [p["legal_p90"] for p in search]
    ax_b.errorbar(
        range(len(names)),
        med,
        yerr=[[0] * len(med), np.subtract(p90, med)],
        fmt="o",
        color=TEAL,
        capsize=3,
        label="ours: median (bar to p90)",
    )
    ax_b.axhline(thesis.LEGAL_MEDIAN, color=GREY, ls="--", label="thesis: suite median 5")
    ax_b.axhline(thesis.LEGAL_P90_MAX, color=GREY, ls=":", label="thesis: 90 % <= 18")
    ax_b.set_xticks(range(len(names)), names, rotation=35, ha="right", fontsize=7)
    ax_b.set_ylabel("legal placements per step")
    ax_b.set_title("(b) branching factor per structure (search's steps)")
    ax_b.legend(fontsize=7)
    path = save(fig, out / "fig-6-3-funnel.png")
    sec.figure(
        path,
        "Fig. 6.3 redrawn from the plan replies: (a) the funnel of the largest "
        "structure's widest patch beside the thesis's enclosed bench (90 112, 49 860, "
        "3 641, 12); (b) legal placements per build step, median and 90th percentile "
        "(the thesis: a median of 5 and 90 % at 18 or fewer across the suite).",
    )
    if largest is not None and largest["funnel"] is not None:
        for label, ours_v, theirs_v in zip(
            ("conceivable", "in bounds", "on target", "legal median"),
            largest["funnel"],
            thesis.FUNNEL_ENCLOSED_BENCH,
            strict=True,
        ):
            # the first two stages are the workspace's, the same for any target; a larger
            # on-target table or legal set is a weaker reduction than the thesis's
            v = thesis.verdict(float(ours_v), float(theirs_v), "lower")
            sec.compare(
                "§6.2 Fig. 6.3(a)",
                f"funnel, {label} ({largest['structure']})",
                f"{ours_v:,.0f}",
                f"{theirs_v:,.0f} (enclosed bench)",
                v,
            )
    if med:
        suite_med = statistics.median(med)
        worst_p90 = max(p90)
        sec.compare(
            "§6.2 Fig. 6.3(b)",
            "legal placements per step, median over structures",
            f"{suite_med:.1f}",
            "5",
            thesis.verdict(suite_med, 5.0, "lower"),
        )
        sec.compare(
            "§6.2 Fig. 6.3(b)",
            "legal placements per step, largest p90",
            f"{worst_p90:.0f}",
            "<= 18",
            "level with the thesis" if worst_p90 <= 18 else "worse than the thesis",
        )
    rows = []
    for p in plans:
        rows.append(
            [
                p["structure"],
                p["strategy"],
                "-" if p["seed"] is None else p["seed"],
                p["voxels"],
                p["patches"],
                p["unique_patches"],
                f"{p['coverage']:.1%}",
                p["unstable_voxels"],
                "yes" if p["buildable"] else "NO",
                p["blocks"],
                f"{p['legal_median']:.0f}",
                f"{p['legal_p90']:.0f}",
                p["env_steps"],
                f"{p['train_s']:.1f}",
                f"{p['plan_s']:.1f}",
                f"{p['wall_s']:.1f}",
            ]
        )
    sec.table(
        Table(
            "Every plan job (the policy's coverage and verdict beside the thesis's "
            "'no unstable voxel on any target', §6.2)",
            [
                "structure",
                "strategy",
                "seed",
                "voxels",
                "patches",
                "unique",
                "coverage",
                "unstable",
                "buildable",
                "blocks",
                "legal med",
                "legal p90",
                "env steps",
                "train s",
                "plan s",
                "round trip s",
            ],
            rows,
        )
    )
    # Figs. 6.4 and 6.5
    order = sorted(rl, key=lambda n: rl[n][0]["voxels"])
    if order:
        voxels = [rl[n][0]["voxels"] for n in order]
        secs = [[p["plan_s"] for p in rl[n]] for n in order]
        steps = [[p["env_steps"] for p in rl[n]] for n in order]
        fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(11.0, 4.0))
        for ax, values, named, label in (
            (ax_a, secs, thesis.TRAIN_S, "wall s (plan job)"),
            (ax_b, steps, thesis.TRAIN_STEPS, "PPO env steps"),
        ):
            mean = [statistics.mean(v) for v in values]
            lo = [mean[i] - min(v) for i, v in enumerate(values)]
            hi = [max(v) - mean[i] for i, v in enumerate(values)]
            ax.bar(
                range(len(order)),
                mean,
                yerr=[lo, hi],
                color=TEAL,
                capsize=3,
                label="ours: mean, min-max over seeds",
            )
            xs = [i for i, n in enumerate(order) if n in named]
            ax.scatter(
                xs,
                [named[order[i]] for i in xs],
                marker="x",
                color="black",
                zorder=4,
                label="thesis (§6.2.1)",
            )
            ax.set_yscale("log")
            ax.set_xticks(
                range(len(order)),
                [f"{n}\n{v}" for n, v in zip(order, voxels, strict=True)],
                fontsize=7,
            )
            ax.set_ylabel(label)
            ax.legend(fontsize=7)
        ax_a.set_title("(a) wall-clock, log")
        ax_b.set_title("(b) environment steps, log")
        path = save(fig, out / "fig-6-4-training-cost.png")
        sec.figure(
            path,
            "Fig. 6.4 redrawn: the policy's cost per structure, ordered by size, "
            "over the seeds; crosses: the thesis's named values (cantilever 3.7 s, "
            "archway 22 s / 3.1k steps, C-pod 94 s / 10.8k, covered shelter 278 s / "
            "17.4k).",
        )
        fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(10.0, 4.0))
        fits = {}
        for ax, values, label, fit_ref in (
            (ax_a, secs, "wall s", thesis.FIT_TIME),
            (ax_b, steps, "env steps", thesis.FIT_STEPS),
        ):
            xs = [v for v, vals in zip(voxels, values, strict=True) for _ in vals]
            ys = [max(y, 1e-3) for vals in values for y in vals]
            ax.scatter(xs, ys, color=TEAL, label="ours, one point per run")
            fit = fit_log(xs, ys)
            fits[label] = fit
            if fit is not None:
                gx = np.array([min(xs), max(xs)], float)
                c = np.mean(np.log10(ys)) - fit[0] * np.mean(np.log10(xs))
                ax.plot(
                    gx,
                    10 ** (c + fit[0] * np.log10(gx)),
                    "--",
                    color=TEAL,
                    label=f"ours: slope {fit[0]:+.2f}, r {fit[1]:+.2f}",
                )
            ax.plot(
                [],
                [],
                " ",
                label=f"thesis: slope {fit_ref[0]:+.2f}, r {fit_ref[1]:+.2f}",
            )
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("target voxels")
            ax.set_ylabel(label)
            ax.legend(fontsize=7)
        ax_a.set_title("(a) wall-clock against size")
        ax_b.set_title("(b) env steps against size")
        path = save(fig, out / "fig-6-5-cost-fit.png")
        sec.figure(
            path,
            "Fig. 6.5 redrawn: the policy's cost against target size, log-log, with "
            "the least-squares fit (thesis: slope +1.08, r +0.86 for time; +0.84, r +0.89 "
            "for steps). With fewer than three sizes no fit is drawn.",
        )
        for label, fit_ref in (
            ("wall s", thesis.FIT_TIME),
            ("env steps", thesis.FIT_STEPS),
        ):
            fit = fits[label]
            sec.compare(
                "§6.2.1 Fig. 6.5",
                f"cost fit slope, {label}",
                "no fit (< 3 sizes)" if fit is None else f"{fit[0]:+.2f} (r {fit[1]:+.2f})",
                f"{fit_ref[0]:+.2f} (r {fit_ref[1]:+.2f})",
                "" if fit is None else "context",
            )
        for n in order:
            if n in thesis.TRAIN_S:
                mean_s = statistics.mean(p["plan_s"] for p in rl[n])
                sec.compare(
                    "§6.2.1 Fig. 6.4(a)",
                    f"{n}: policy wall s (mean over seeds)",
                    f"{mean_s:.1f}",
                    f"{thesis.TRAIN_S[n]:g}",
                    thesis.verdict(mean_s, thesis.TRAIN_S[n], "lower"),
                )
            if n in thesis.TRAIN_STEPS:
                mean_steps = statistics.mean(p["env_steps"] for p in rl[n])
                sec.compare(
                    "§6.2.1 Fig. 6.4(b)",
                    f"{n}: policy env steps (mean over seeds)",
                    f"{mean_steps:,.0f}",
                    f"{thesis.TRAIN_STEPS[n]:,.0f}",
                    thesis.verdict(mean_steps, thesis.TRAIN_STEPS[n], "lower"),
                )
        full = [s for s in data["suites"] if s["strategy"] == "rl"]
        if full and set(order) >= set(thesis.TRAIN_S):
            mean_min = statistics.mean(s["wall_s"] for s in full) / 60
            sec.compare(
                "§6.2.1 Fig. 6.4",
                "whole suite, policy, min (mean over seeds)",
                f"{mean_min:.1f}",
                "12.8",
                thesis.verdict(mean_min, 12.8, "lower"),
            )
        ok = sum(p["buildable"] and p["unstable_voxels"] == 0 for n in order for p in rl[n])
        total = sum(len(rl[n]) for n in order)
        sec.compare(
            "§6.2 / §6.2.1",
            "policy runs to a full-coverage, all-prefix-stable build",
            f"{ok} of {total}",
            "every structure",
            "level with the thesis" if ok == total else "worse than the thesis",
        )
        # Fig. 6.6
        costs = [c for n in order for p in rl[n] for c in p["patch_costs"]]
        if costs:
            fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(10.0, 3.8))
            for ax, key, median_ref, label in (
                (ax_a, "steps", thesis.PATCH_MEDIAN[0], "env steps"),
                (ax_b, "solve_s", thesis.PATCH_MEDIAN[1], "seconds"),
            ):
                vals = np.sort([max(c[key], 1e-3) for c in costs])
                ax.step(
                    np.concatenate([vals[:1], vals]),
                    np.arange(0, len(vals) + 1) / len(vals),
                    where="post",
                    color=TEAL,
                    label=f"ours: {len(vals)} patches, median {np.median(vals):.3g}",
                )
                ax.axvline(
                    median_ref,
                    color=GREY,
                    ls="--",
                    label=f"thesis median {median_ref:g}",
                )
                ax.set_xscale("log")
                ax.set_xlabel(label)
                ax.set_ylabel("share of patches")
                ax.legend(fontsize=7)
            ax_a.set_title("(a) env steps per patch")
            ax_b.set_title("(b) wall seconds per patch")
            path = save(fig, out / "fig-6-6-patch-cost.png")
            sec.figure(
                path,
                "Fig. 6.6 redrawn: every trained unique patch over every seed, as "
                "cumulative distributions (thesis: median 1 024 steps and 5.2 s over 32 "
                "patches; slowest 16 384 steps, 270 s).",
            )
            med_steps = float(np.median([c["steps"] for c in costs]))
            med_s = float(np.median([c["solve_s"] for c in costs]))
            sec.compare(
                "§6.2.1 Fig. 6.6",
                "median patch, env steps",
                f"{med_steps:,.0f}",
                "1,024",
                thesis.verdict(med_steps, 1024.0, "lower"),
            )
            sec.compare(
                "§6.2.1 Fig. 6.6",
                "median patch, s",
                f"{med_s:.1f}",
                "5.2",
                thesis.verdict(med_s, 5.2, "lower"),
            )
            worst = max(costs, key=lambda c: c["solve_s"])
            sec.compare(
                "§6.2.1 Fig. 6.6",
                "slowest patch, steps / s",
                f"{worst['steps']:,} / {worst['solve_s']:.1f}",
                "16,384 / 270",
                thesis.verdict(worst["solve_s"], 270.0, "lower"),
            )
    return sec
