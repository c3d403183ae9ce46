"""The evaluation report's document model: sections of paragraphs, tables and figures, each
section with the comparisons of ours against the thesis it makes, and the helpers the figure
modules share (matplotlib on the Agg backend, headless).

The writers (``deploy.evaluate_report``) turn the same blocks into HTML and Markdown, so both
files hold the same content.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

GREY: Final[str] = "#888888"
DPI: Final[int] = 110


@dataclass
class Table:
    """A table of the report, stamped with the machine, commit and seeds when written."""

    caption: str
    header: list[str]
    rows: list[list[Any]]


@dataclass
class Compare:
    """One number of ours beside the thesis's."""

    where: str
    quantity: str
    ours: str
    thesis: str
    verdict: str


@dataclass
class Section:
    """One section of the report: its heading, text, tables, figures and comparisons."""

    title: str
    blocks: list[tuple[str, Any]] = field(default_factory=list)
    compares: list[Compare] = field(default_factory=list)

    def text(self, paragraph: str) -> None:
        self.blocks.append(("p", paragraph))

    def table(self, table: Table) -> None:
        self.blocks.append(("table", table))

    def figure(self, path: Path, caption: str) -> None:
        self.blocks.append(("figure", (path.name, caption)))

    def compare(self, where: str, quantity: str, ours: str, theirs: str, verdict: str) -> None:
        self.compares.append(Compare(where, quantity, ours, theirs, verdict))


def fmt_s(seconds: float) -> str:
    """Seconds as "4 h 09 min", "2 min 22 s" or "3.7 s"."""
    if not math.isfinite(seconds):
        return "-"
    if seconds < 60:
        return f"{seconds:.1f} s"
    h, rem = divmod(round(seconds), 3600)
    m, s = divmod(rem, 60)
    return f"{h} h {m:02d} min" if h else f"{m} min {s:02d} s"


def save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def fit_log(x: Sequence[float], y: Sequence[float]) -> tuple[float, float] | None:
    """Least-squares slope and Pearson r of log10 y on log10 x (None under three sizes)."""
    xs, ys = np.log10(np.asarray(x, float)), np.log10(np.asarray(y, float))
    ok = np.isfinite(xs) & np.isfinite(ys)
    if len(np.unique(xs[ok])) < 3 or np.ptp(ys[ok]) == 0:
        return None
    slope = float(np.polyfit(xs[ok], ys[ok], 1)[0])
    return slope, float(np.corrcoef(xs[ok], ys[ok])[0, 1])
