"""The report's renderers: one Markdown file and one self-contained HTML file from the same tables.

:data:`SECTIONS` orders the report: each section lists its tables (by key) and its figures (by
file-name prefix).  Every string from a workbook is escaped for the format it lands in.
"""
from __future__ import annotations

import base64
import html
import math
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..data.case import Case
from .figures import caption
from .tables import Col, Table

FIGURES_DIR = "figures"


SECTIONS = (
    ("Operation cost", ("costs", "savings"), ("fig4",)),
    ("Frequency", ("nadir",), ("fig2a", "fig2b", "fig2c")),
    ("Case 0: LP against simulation", ("lp_vs_sim",), ("fig3",)),
    ("Data provenance", ("provenance", "calibrated"), ()),
    ("Run metadata", ("metadata",), ()),
)


def _figs_of(prefixes, names):
    return [n for p in prefixes for n in names if n.split("_", 1)[0] == p]


def intro_text(case: Case, workbook: Path) -> str:
    """The paragraph under the report's title: the case in one sentence and what the cases are."""
    i = case.summary()
    return (f"Workbook `{workbook.name}`: {i['buses']} buses, {i['lines']} lines, {i['generators']} generators, "
            f"{i['P_d_total_MW']:.3f} MW of load (x {i['load_scale']:.6g}); horizon {i['horizon_s']:g} s on a "
            f"{case.settings['dt_D']:g} s grid with set-points every {case.settings['dt_S']:g} s. Cases as in the "
            "paper's Sec. IV: 0 = dynamics-aware OPF, 1 = standard OPF + primary control + AGC, "
            "2 = standard OPF + primary control.")


def render_markdown(title: str, intro: str, tables: dict[str, Table], figure_names: list[str]) -> str:
    def row(cells):
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    out = [f"# {title}", "", intro, ""]
    for head, tkeys, fkeys in SECTIONS:
        out += [f"## {head}", ""]
        for k in tkeys:
            t = tables[k]
            out += [f"### {t.title}", "", row(t.labels), row(["---"] * len(t.columns))]
            out += [row(r) for r in t.text_rows()] or [row(["(none)"] + [""] * (len(t.columns) - 1))]
            out += [""] + ([t.note, ""] if t.note else [])
        for n in _figs_of(fkeys, figure_names):
            out += [f"![{caption(n)}]({FIGURES_DIR}/{n})", "", f"*{caption(n)}*", ""]
    return "\n".join(out)


CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;margin:2rem auto;
max-width:72rem;padding:0 1rem;color:#1b1b1b;line-height:1.45}
h1{font-size:1.6rem;margin-bottom:.2rem}h2{font-size:1.25rem;border-bottom:2px solid #ddd;padding-bottom:.2rem;
margin-top:2.2rem}h3{font-size:1.02rem;margin:1.2rem 0 .4rem}
table{border-collapse:collapse;margin:.3rem 0 .4rem;font-size:.9rem}
th,td{border:1px solid #ccc;padding:.25rem .55rem}th{background:#f2f4f7;text-align:left}
td.num{text-align:right;font-variant-numeric:tabular-nums}tr:nth-child(even) td{background:#fafafa}
.note{color:#555;font-size:.85rem;max-width:60rem}.tag{padding:.05rem .4rem;border-radius:.3rem;font-size:.8rem}
.calibrated{background:#fff2cc}.predicted{background:#d9ead3}
figure{margin:1rem 0}figure img{max-width:100%;height:auto;border:1px solid #eee}
figcaption{font-size:.85rem;color:#444}
"""


def render_html(title: str, intro: str, tables: dict[str, Table], figures: dict[str, bytes]) -> str:
    """One HTML file with everything inside: CSS inline, PNG figures as data: URIs, no scripts.
    The Content-Security-Policy forbids any fetch but data: images, so it renders offline."""
    esc = html.escape

    def cell(col: Col, v: Any) -> str:
        text = esc(col.text(v))
        if isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool) and col.fmt:
            raw = "" if (isinstance(v, float) and math.isnan(v)) else repr(float(v))
            return f'<td class="num" data-value="{raw}">{text}</td>'
        if col.label == "ours is":
            kind = "calibrated" if text.startswith("calibrated") else "predicted"
            return f'<td><span class="tag {kind}">{text}</span></td>'
        return f"<td>{text}</td>"

    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; img-src data:; "
             "style-src 'unsafe-inline'\">",
             f"<title>{esc(title)}</title><style>{CSS}</style></head><body>",
             f"<h1>{esc(title)}</h1>", f"<p>{esc(intro).replace('`', '')}</p>"]
    for head, tkeys, fkeys in SECTIONS:
        parts.append(f"<h2>{esc(head)}</h2>")
        for k in tkeys:
            t = tables[k]
            parts.append(f'<h3>{esc(t.title)}</h3><table id="{t.key}"><thead><tr>'
                         + "".join(f"<th>{esc(c)}</th>" for c in t.labels) + "</tr></thead><tbody>")
            for r in t.rows:
                parts.append("<tr>" + "".join(cell(c, v) for c, v in zip(t.columns, r)) + "</tr>")
            if not t.rows:
                parts.append(f'<tr><td colspan="{len(t.columns)}">(none)</td></tr>')
            parts.append("</tbody></table>")
            if t.note:
                parts.append(f'<p class="note">{esc(t.note)}</p>')
        for n in _figs_of(fkeys, list(figures)):
            b64 = base64.b64encode(figures[n]).decode("ascii")
            parts.append(f'<figure id="{esc(n.split("_", 1)[0])}"><img src="data:image/png;base64,{b64}" '
                         f'alt="{esc(caption(n))}"><figcaption>{esc(caption(n))}</figcaption></figure>')
    parts.append(f'<p class="note">Made by mgdispatch {esc(__version__)} (<code>mgdispatch report</code>). '
                 "Files beside this one: report.md, summary.json, results.xlsx, figures/.</p></body></html>")
    return "\n".join(parts)
