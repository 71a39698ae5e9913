"""The one shape of every report: a :class:`Page` of :class:`Section` s (a heading, its tables, its
figures), rendered as one Markdown file and one self-contained HTML file by :func:`page_markdown`
and :func:`page_html`, and written by :func:`write_page`.  The run's report (:mod:`.write`), the
sweep report (:mod:`.sweep_report`) and the mpc report (:mod:`.mpc_report`) each build a Page;
nothing else renders.

:data:`SECTIONS` orders the run's report: each section lists its tables (by key) and its figures
(by file-name prefix).  Every string from a workbook is escaped for the format it lands in: HTML by
:func:`html.escape`, Markdown by :func:`md_text` (the text renders as itself: no tags, links,
emphasis or table breaks).
"""
from __future__ import annotations

import base64
import html
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import __version__
from ..data.case import Case
from ..studies.paper.names import CASE_NAMES
from ..studies.run import OPF_KEY
from .figures import caption
from .tables import Col, Table

FIGURES_DIR = "figures"


def write_figures(folder: Path, pngs: dict[str, bytes], prefix: str) -> None:
    """``folder/figures/<name>`` for each PNG, each atomically; figures named ``prefix*.png`` that an
    earlier report wrote there and this one has not are removed (others are left alone)."""
    from .._fs import atomic_write

    figures = Path(folder) / FIGURES_DIR
    for name, data in pngs.items():
        atomic_write(figures / name, lambda tmp, data=data: Path(tmp).write_bytes(data), suffix=".png")
    if figures.is_dir():
        for old in figures.iterdir():
            if old.name.startswith(prefix) and old.suffix == ".png" and old.name not in pngs and old.is_file():
                old.unlink()


SECTIONS = (
    ("Standard OPF", ("opf", "opf_dispatch"), ()),
    ("Operation cost", ("costs", "savings"), ("fig4",)),
    ("Frequency", ("nadir",), ("fig2a", "fig2b", "fig2c")),
    ("Batteries", ("storage",), ("fig6",)),
    ("Frequency security", ("security_limits", "security", "security_baselines", "security_cost", "security_lp"),
     ("fig5",)),
    ("Case 0: LP against simulation", ("lp_vs_sim",), ("fig3",)),
    ("Data provenance", ("provenance", "calibrated"), ()),
    ("Run metadata", ("metadata",), ()),
)


def _figs_of(prefixes, names):
    return [n for p in prefixes for n in names if n.split("_", 1)[0] == p]


def run_sections(tables: dict[str, Table], figure_names: list[str]) -> list["Section"]:
    """The run's report in :data:`SECTIONS` order: each section's tables and figures (a run of some
    cases only, the standard OPF alone: no frequency, no figures, leaves the others out)."""
    return [Section(head, tuple(tables[k] for k in tkeys if k in tables),
                    tuple(Figure(n, caption(n), n.split("_", 1)[0]) for n in _figs_of(fkeys, figure_names)))
            for head, tkeys, fkeys in SECTIONS]


#: Markdown's entity-escaped characters (HTML's three, and the line breaks: workbook text never
#: starts a line, so it never makes a heading, list, quote, table row or link definition).
_MD_ENTITIES = {"&": "&amp;", "<": "&lt;", ">": "&gt;", "\n": "&#10;", "\r": "&#13;",
                "\u2028": "&#8232;", "\u2029": "&#8233;", "~": "&#126;"}  # ~: GFM strike-through
#: Backslash-escaped wherever they stand (escapes, code spans, emphasis, headings, table cells).
_MD_ALWAYS = frozenset("\\`*#|")
#: A list marker at the start of the text ("- x", "+ x", "1. x"): its character gets a backslash.
_MD_LEADING = re.compile(r"^( {0,3})([-+]|\d{1,9}(?=[.)](?:\s|$)))")


def md_text(text: str) -> str:
    """``text`` as Markdown that renders as the literal text (CommonMark / GitHub Markdown): ``& < >``
    and line breaks as HTML entities; backslash before ``\\ ` * # |``, before ``_`` unless inside a
    word (``load_scale`` stays), before ``[ ] ( ) !`` where they would make a link, image or
    footnote (``](``, ``][``, ``]:``, ``![``, ``[^``: plain brackets such as ``[MW]`` stay), and
    before a leading list marker.  Plain prose and identifiers come out unchanged."""
    out = []
    n = len(text)
    for i, ch in enumerate(text):
        prev = text[i - 1] if i else ""
        nxt = text[i + 1] if i + 1 < n else ""
        if ch in _MD_ENTITIES:
            out.append(_MD_ENTITIES[ch])
        elif ch in _MD_ALWAYS:
            out.append("\\" + ch)
        elif ch == "_":
            out.append(ch if prev.isalnum() and nxt.isalnum() else "\\_")
        elif ((ch == "]" and nxt in ("(", "[", ":")) or (ch in "([" and prev == "]")
              or (ch == "!" and nxt == "[") or (ch == "[" and nxt == "^")):
            out.append("\\" + ch)
        else:
            out.append(ch)
    escaped = "".join(out)
    m = _MD_LEADING.match(escaped)
    if m:  # "\\- x", "\\+ x", "1\\. x"
        at = m.end(1) if not m.group(2)[0].isdigit() else m.end(2)
        escaped = escaped[:at] + "\\" + escaped[at:]
    return escaped


def is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)


def intro_text(case: Case, workbook: Path, cases=("0", "1", "2"), contingencies: int | None = None) -> str:
    """The paragraph under the report's title: the case in one sentence and what the reported cases
    are (``cases``: the run's keys; ``contingencies``: how many the security study considered, None
    without one; plain text: each renderer escapes it)."""
    i = case.summary()
    head = (f"Workbook {workbook.name}: {i['buses']} buses, {i['lines']} lines, {i['generators']} generators, "
            f"{i['P_d_total_MW']:.3f} MW of load (x {i['load_scale']:.6g})")
    if list(cases) == [OPF_KEY]:
        return head + ". The standard OPF alone: the steady dispatch at t0 (no dynamics, no simulation)."
    names = ", ".join(f"{k} = {CASE_NAMES[k]}" for k in cases if k in CASE_NAMES)
    text = (head + f"; horizon {i['horizon_s']:g} s on a {case.settings['dt_D']:g} s grid with set-points every "
            f"{case.settings['dt_S']:g} s. Cases as in the paper's Sec. IV: {names}.")
    if contingencies is not None:
        text += (f" Frequency security: the base case and {contingencies} "
                 f"contingenc{'y' if contingencies == 1 else 'ies'} under the security-constrained dispatch and "
                 "under Cases 0, 1 and 2.")
    return text


def md_table(t: Table) -> list[str]:
    """A table as Markdown lines (### title, pipe table, note): text through :func:`md_text`, numbers
    and missing-value marks as formatted; one row "(none)" when it has no rows."""
    def cell(col: Col, v: Any) -> str:
        text = col.text(v)
        return text if v is None or is_number(v) else md_text(text)

    def row(cells) -> str:
        return "| " + " | ".join(cells) + " |"

    out = [f"### {md_text(t.title)}", "", row(md_text(c) for c in t.labels), row(["---"] * len(t.columns))]
    out += ([row(cell(c, v) for c, v in zip(t.columns, r)) for r in t.rows]
            or [row(["(none)"] + [""] * (len(t.columns) - 1))])
    return out + [""] + ([md_text(t.note), ""] if t.note else [])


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


#: The Content-Security-Policy of every HTML page: no fetch but data: images and inline style, no scripts.
CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"


def html_cell(col: Col, v: Any) -> str:
    """One ``<td>``: the value as ``col`` formats it, escaped; a number (with a format) right-aligned
    with its exact value in ``data-value`` (empty for NaN)."""
    text = html.escape(col.text(v))
    if is_number(v) and col.fmt:
        raw = "" if (isinstance(v, float) and math.isnan(v)) else repr(float(v))
        return f'<td class="num" data-value="{raw}">{text}</td>'
    return f"<td>{text}</td>"


def html_table(table: Table, cell: Callable[[Col, Any], str] = html_cell) -> str:
    """A table's ``<h3>`` title, ``<table id=key>`` (one row "(none)" when it has no rows) and note;
    ``cell`` writes each ``<td>``."""
    esc = html.escape
    parts = [f'<h3>{esc(table.title)}</h3><table id="{esc(table.key)}"><thead><tr>'
             + "".join(f"<th>{esc(c)}</th>" for c in table.labels) + "</tr></thead><tbody>"]
    parts += ["<tr>" + "".join(cell(c, v) for c, v in zip(table.columns, r)) + "</tr>" for r in table.rows]
    if not table.rows:
        parts.append(f'<tr><td colspan="{len(table.columns)}">(none)</td></tr>')
    parts.append("</tbody></table>")
    if table.note:
        parts.append(f'<p class="note">{esc(table.note)}</p>')
    return "\n".join(parts)


def html_figure(name: str, png: bytes, caption: str) -> str:
    """A ``<figure id=name>`` with the PNG as a data: URI and ``caption`` as its alt text and caption."""
    esc = html.escape
    b64 = base64.b64encode(png).decode("ascii")
    return (f'<figure id="{esc(name)}"><img src="data:image/png;base64,{b64}" '
            f'alt="{esc(caption)}"><figcaption>{esc(caption)}</figcaption></figure>')


def html_page(title: str, intro: str, body_parts: list[str], footer: str) -> str:
    """One HTML file with everything inside: CSS inline, no scripts, :data:`CSP`.  ``title`` and
    ``intro`` are plain text (escaped here); ``body_parts`` and ``footer`` are HTML, already escaped."""
    esc = html.escape
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f'<meta http-equiv="Content-Security-Policy" content="{CSP}">',
             f"<title>{esc(title)}</title><style>{CSS}</style></head><body>",
             f"<h1>{esc(title)}</h1>", f"<p>{esc(intro)}</p>", *body_parts, footer + "</body></html>"]
    return "\n".join(parts)


def tag_cell(col: Col, v: Any) -> str:
    """The run's report's ``<td>``: the "ours is" column (calibrated or predicted) as a coloured tag."""
    if col.label == "ours is" and not (is_number(v) and col.fmt):
        text = html.escape(col.text(v))
        kind = "calibrated" if text.startswith("calibrated") else "predicted"
        return f'<td><span class="tag {kind}">{text}</span></td>'
    return html_cell(col, v)


@dataclass(frozen=True)
class Figure:
    """A figure of a page: its PNG's file name under figures/, its caption (plain text, escaped where
    it is written) and the HTML id of its ``<figure>`` (default: the file name without ``.png``)."""
    file: str
    caption: str
    anchor: str | None = None

    @property
    def html_id(self) -> str:
        return self.anchor if self.anchor is not None else self.file.removesuffix(".png")


@dataclass(frozen=True)
class Section:
    """A heading with its tables and figures; a section with neither is not shown."""
    heading: str
    tables: tuple[Table, ...] = ()
    figures: tuple[Figure, ...] = ()


@dataclass(frozen=True)
class Page:
    """One report: title, intro and banner (plain text), its sections, the command that made it and
    the files beside report.html (named in its footer, figures/ added there when the page has any).
    ``cell`` writes each HTML ``<td>``."""
    title: str
    intro: str
    sections: tuple[Section, ...]
    command: str
    beside: tuple[str, ...]
    banner: str | None = None
    cell: Callable[[Col, Any], str] = html_cell

    @property
    def shown(self) -> list[Section]:
        return [s for s in self.sections if s.tables or s.figures]


def page_markdown(page: Page) -> str:
    """report.md: every text (title, banner, intro, headings, table headers and cells, notes, captions)
    goes through :func:`md_text`; numbers and missing-value marks are written as formatted."""
    md = md_text
    out = [f"# {md(page.title)}", ""]
    if page.banner:
        out += [f"**{md(page.banner)}**", ""]
    out += [md(page.intro), ""]
    for sec in page.shown:
        out += [f"## {md(sec.heading)}", ""]
        for t in sec.tables:
            out += md_table(t)
        for f in sec.figures:  # the alt text's own brackets too: a lone "]" would end it
            alt = md(f.caption).replace("[", "&#91;").replace("]", "&#93;")
            out += [f"![{alt}]({FIGURES_DIR}/{f.file})", "", f"*{md(f.caption)}*", ""]
    return "\n".join(out)


def page_html(page: Page, pngs: dict[str, bytes]) -> str:
    """report.html: one file with everything inside (CSS inline, the PNG figures of ``pngs`` as data:
    URIs, no scripts, :data:`CSP`: no fetch but data: images, so it renders offline)."""
    esc = html.escape
    parts = [f'<p class="note" id="banner"><strong>{esc(page.banner)}</strong></p>'] if page.banner else []
    for sec in page.shown:
        parts.append(f"<h2>{esc(sec.heading)}</h2>")
        parts += [html_table(t, page.cell) for t in sec.tables]
        parts += [html_figure(f.html_id, pngs[f.file], f.caption) for f in sec.figures]
    beside = page.beside + ((f"{FIGURES_DIR}/",) if pngs else ())
    footer = (f'<p class="note">Made by mgdispatch {esc(__version__)} (<code>{esc(page.command)}</code>). '
              f"Files beside this one: {esc(', '.join(beside))}.</p>")
    return html_page(page.title, page.intro, parts, footer)


def write_page(folder: Path, page: Page, pngs: dict[str, bytes], prefix: str) -> list[Path]:
    """``folder/report.md``, ``folder/report.html`` and ``folder/figures/<name>`` of ``pngs``, each
    atomically (figures named ``prefix*.png`` of an earlier page that this one has not are removed);
    return the files written, report.html last."""
    from .._fs import write_text

    folder = Path(folder)
    write_figures(folder, pngs, prefix)
    md = write_text(folder / "report.md", page_markdown(page))
    return [folder / FIGURES_DIR / n for n in pngs] + [md, write_text(folder / "report.html", page_html(page, pngs))]


def write_tables_xlsx(path: Path, tables, prefix: str) -> Path:
    """``path`` (a study's results.xlsx): one sheet ``<prefix><key>`` per Table, strings stored as text
    (never a formula), written atomically."""
    import io

    import pandas as pd

    from ..data.xlsx_write import strings_as_text, write_xlsx

    xw = pd.ExcelWriter(io.BytesIO(), engine="openpyxl")  # only fills the book; write_xlsx serialises it
    for t in tables:
        t.frame().to_excel(xw, sheet_name=f"{prefix}{t.key}", index=False)
    return write_xlsx(path, strings_as_text(xw.book), suffix=".xlsx")
