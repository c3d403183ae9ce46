"""The evaluation's report: Chapter 6's figures redrawn from our runs (matplotlib, Agg) and
tables with the thesis's values beside ours, written as ``index.html`` and ``index.md``.

The sections (``deploy.evaluate_planning``, ``deploy.evaluate_building``,
``deploy.evaluate_stability``) are lists of blocks (paragraphs, tables, figures,
``deploy.evaluate_doc``) that two writers here turn into HTML and Markdown, so both hold the
same content. Every table carries the machine, the commit and
the seeds; every comparison row says plainly where ours is worse than the thesis. A summary
table at the top collects every comparison of the sections below.
"""

from __future__ import annotations

import html
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from deploy import evaluate_thesis as thesis
from deploy.evaluate_building import (
    builds_report,
    cost_report,
    evolution_report,
)
from deploy.evaluate_doc import Section, Table, fmt_s
from deploy.evaluate_planning import patterns_report, sequences_report
from deploy.evaluate_stability import stability_report

# -- the writers ---------------------------------------------------------------------------------


def _stamp(results: dict[str, Any]) -> str:
    m = results["machine"]
    seeds = ", ".join(map(str, results["seeds"]))
    return (
        f"machine: {m['platform']}, {m['processor']}, {m['cpus']} CPUs, Python "
        f"{m['python']}; commit {results['commit']}; seeds {seeds}"
    )


def build_sections(results: dict[str, Any], out: Path) -> list[Section]:
    """Every section's figures (written to ``out``), tables and comparisons."""
    data = results["sections"]
    plans = data.get("sequences", {}).get("plans", [])
    makers: list[tuple[str, Callable[[], Section]]] = [
        ("patterns", lambda: patterns_report(data["patterns"], plans, out)),
        ("sequences", lambda: sequences_report(data["sequences"], out)),
        ("evolution", lambda: evolution_report(data["evolution"], out)),
        ("builds", lambda: builds_report(data["builds"], out)),
        ("cost", lambda: cost_report(data["cost"], out)),
        ("stability", lambda: stability_report(data["stability"], out)),
    ]
    return [make() for key, make in makers if key in data]


def _intro(results: dict[str, Any]) -> list[str]:
    p = results["profile"]
    total = results.get("total_s", results["wall_s"])
    sections = ", ".join(f"{k} {fmt_s(v)}" for k, v in results["section_s"].items())
    return [
        f"Every number below is a reply of the site's services to the queries the CLI and the "
        f"studio send (plan, evolve and build are jobs), run by <code>latticetwin evaluate"
        f"{' --quick' if p['name'] == 'quick' else ''}</code>: profile <b>{p['name']}</b>, "
        f"{_stamp(results)}; through {results.get('site', 'a site')}.",
        f"The run took {fmt_s(total)} of wall clock ({sections}). The thesis's training costs "
        f"are wall clock on {thesis.THESIS_MACHINE}; its build times, like ours, are simulated.",
        "Where a number of ours is worse than the thesis's, its row says "
        "<b>worse than the thesis</b>; 'level' is within 10 %. Rows without a verdict are "
        "context (a different structure or a quantity the thesis does not contest).",
    ]


def _html_table(table: Table, stamp: str) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in table.header)
    body = "".join(
        "<tr>"
        + "".join(
            f"<td class='worse'>{html.escape(str(c))}</td>"
            if "worse than the thesis" in str(c)
            else f"<td>{html.escape(str(c))}</td>"
            for c in row
        )
        + "</tr>"
        for row in table.rows
    )
    return (
        f"<table><caption>{html.escape(table.caption)}<br><small>{html.escape(stamp)}"
        f"</small></caption><tr>{head}</tr>{body}</table>"
    )


def _md_cell(value: Any) -> str:
    return str(value).replace("|", "\\|").replace("\n", " ")


def _md_table(table: Table, stamp: str) -> str:
    lines = [
        f"**{table.caption}** ({stamp})",
        "",
        "| " + " | ".join(_md_cell(h) for h in table.header) + " |",
        "|" + "---|" * len(table.header),
    ]
    lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in table.rows]
    return "\n".join(lines)


def _summary(sections: list[Section]) -> Table:
    rows = [
        [c.where, c.quantity, c.ours, c.thesis, c.verdict or "-"]
        for s in sections
        for c in s.compares
    ]
    return Table(
        "Our figures against the thesis's, every number of this report",
        ["where", "quantity", "ours", "thesis", "verdict"],
        rows,
    )


def _strip_tags(text: str) -> str:
    for tag in ("<code>", "</code>", "<b>", "</b>"):
        text = text.replace(tag, "`" if "code" in tag else "**")
    return text


def write_report(out: Path, results: dict[str, Any]) -> tuple[Path, Path]:
    """Draw the figures, write ``index.html``, ``index.md`` and ``results.json`` under ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    sections = build_sections(results, out)
    stamp = _stamp(results)
    summary = _summary(sections)
    worse = sum("worse than the thesis" in r[4] for r in summary.rows)
    tally = f"{len(summary.rows)} numbers compared; {worse} of ours are worse than the thesis's."
    title = "LatticeTwin evaluation: Chapter 6 regenerated from our runs"
    html_parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>body{{font-family:sans-serif;"
        "max-width:1200px;margin:2em auto}table{border-collapse:collapse;margin:1em 0}"
        "td,th{border:1px solid #ccc;padding:2px 6px;font-size:13px}caption{text-align:left;"
        "font-weight:bold}td.worse,p.worse{background:#fde2dd}figure{margin:1em 0}"
        "</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        *(f"<p>{p}</p>" for p in _intro(results)),
        f"<h2>Summary</h2><p>{html.escape(tally)}</p>{_html_table(summary, stamp)}",
    ]
    md_parts = [
        f"# {title}",
        "",
        *(_strip_tags(p) + "\n" for p in _intro(results)),
        "## Summary",
        "",
        tally,
        "",
        _md_table(summary, stamp),
        "",
    ]
    for sec in sections:
        html_parts.append(f"<h2>{html.escape(sec.title)}</h2>")
        md_parts += [f"## {sec.title}", ""]
        worse_here = [c.quantity for c in sec.compares if "worse than the thesis" in c.verdict]
        if worse_here:
            line = "Worse than the thesis in this section: " + "; ".join(worse_here) + "."
            html_parts.append(f"<p class='worse'>{html.escape(line)}</p>")
            md_parts += [f"**{line}**", ""]
        for kind, item in sec.blocks:
            if kind == "p":
                html_parts.append(f"<p>{html.escape(item)}</p>")
                md_parts += [item, ""]
            elif kind == "table":
                html_parts.append(_html_table(item, stamp))
                md_parts += [_md_table(item, stamp), ""]
            else:
                name, caption = item
                html_parts.append(
                    f"<figure><img src='{html.escape(name)}' width='960'>"
                    f"<figcaption>{html.escape(caption)}</figcaption></figure>"
                )
                md_parts += [f"![{name}]({name})", "", f"*{caption}*", ""]
    html_parts.append("</body></html>")
    index_html, index_md = out / "index.html", out / "index.md"
    index_html.write_text("\n".join(html_parts))
    index_md.write_text("\n".join(md_parts))
    return index_html, index_md
