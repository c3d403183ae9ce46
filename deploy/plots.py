"""Figures drawn with matplotlib (headless, the Agg backend): Figure 6.10's throughput against
price, redrawn from the cost model (``services.fleet.cost``) with our own moves per cell."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from services.fleet.cost import (
    MILABOT_V1,
    MILABOT_V2,
    SYSTEMS,
    UNIT_COST_V2_USD,
    System,
    cost_ratio,
)

TEAL = "#2a9d8f"
ORANGE = "#e76f51"


def throughput_plot(path: Path, ours: System) -> Path:
    """Figure 6.10: volume rate (mm^3/min) against price (USD), log-log, for the surveyed
    systems, MILAbot v1, v2 at the thesis's moves per cell and v2 at ours; a line per v2 for
    N units (N x 1700 USD, N x the rate) with a dotted leader to each system it matches,
    labelled with N and the cost ratio (eq. 6.6)."""
    fig, ax = plt.subplots(figsize=(8.0, 5.6), dpi=110)
    top = max(s.rate_mm3_per_min for s in SYSTEMS) * 3
    for unit, colour, style in ((MILABOT_V2, TEAL, "-"), (ours, ORANGE, "--")):
        n_max = top / unit.rate_mm3_per_min
        ax.plot(
            [UNIT_COST_V2_USD, UNIT_COST_V2_USD * n_max],
            [unit.rate_mm3_per_min, unit.rate_mm3_per_min * n_max],
            style,
            color=colour,
            lw=1.5,
            label=f"N x {unit.name}",
        )
        for system in SYSTEMS:
            n, ratio = cost_ratio(system, unit.rate_mm3_per_min, UNIT_COST_V2_USD)
            x, y = n * UNIT_COST_V2_USD, n * unit.rate_mm3_per_min
            ax.plot([x, system.price_usd], [y, system.rate_mm3_per_min], ":", color=colour, lw=1)
            ax.annotate(
                f"N={n}, {ratio:.0f}x less",
                (x, y),
                textcoords="offset points",
                xytext=(-8, 6 if unit is MILABOT_V2 else -12),
                ha="right",
                fontsize=7,
                color=colour,
            )
    for system in SYSTEMS:
        ax.scatter(system.price_usd, system.rate_mm3_per_min, s=36, color="#444444", zorder=3)
        ax.annotate(system.name, (system.price_usd, system.rate_mm3_per_min),
                    textcoords="offset points", xytext=(6, -3), fontsize=8)  # fmt: skip
    for unit, colour in ((MILABOT_V1, "#888888"), (MILABOT_V2, TEAL), (ours, ORANGE)):
        ax.scatter(unit.price_usd, unit.rate_mm3_per_min, s=40, color=colour, zorder=4)
        where = (unit.price_usd, unit.rate_mm3_per_min)
        ax.annotate(unit.name, where, textcoords="offset points", xytext=(6, -3), fontsize=8,
                    color=colour)  # fmt: skip
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("price (USD)")
    ax.set_ylabel("throughput (mm$^3$/min)")
    ax.set_title("Throughput against price (Figure 6.10, eqs. 6.1-6.6)")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
