"""``mgdispatch report``: the paper's case studies as a self-contained report folder.

:func:`make_report` runs the three case studies through :func:`mgdispatch.run.run_cases` (the
same pipeline as ``mgdispatch run``) and writes, into ``reports/<workbook stem>/`` by default::

    report.html    self-contained: tables, figures as base64 PNG, inline CSS, no scripts
    report.md      the same tables, figures linked from figures/
    summary.json   exactly the contract of ``mgdispatch run`` (see mgdispatch/run.py)
    results.xlsx   report_* tables, input_* (the workbook echoed), res_* (Case 0 LP), sim_case<k>
    figures/       fig2a-c (frequency per case), fig3 (Case 0 P_m and P_r), fig4 (comparison)

Tables are built once (:class:`Table`) and rendered to HTML, Markdown and Excel from the same
raw numbers.  Figures use matplotlib's object API only (``Figure`` + ``FigureCanvasAgg``).

Writing is atomic at the folder level: everything is assembled in a hidden temporary folder
next to the target (same filesystem), then the old report is renamed aside, the new one renamed
in, and the old one deleted.  A failure before the swap removes the temporary folder and
leaves the previous report as it was; the input workbook is only ever read.
"""
from __future__ import annotations

import base64
import hashlib
import html
import io
import logging
import math
import os
import platform
import re
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from . import __version__
from .calibrate import PUBLISHED, SAVINGS_PCT
from .case import Case
from .errors import MgdispatchError
from .progress import Progress, silent
from .validate import validate_case

log = logging.getLogger(__name__)

#: The entries a report folder holds; an existing folder with anything else is never replaced.
REPORT_ENTRIES = frozenset({"report.html", "report.md", "summary.json", "results.xlsx", "figures"})
FIGURES_DIR = "figures"
CASE_LETTER = {"0": "a", "1": "b", "2": "c"}
TMP_TAG, OLD_TAG = ".tmp-", ".old-"
#: A calibrated case further than this (relative) from its published cost is flagged "off target"
#: (mgdispatch.calibrate fits Case 2 within 0.1 % and Case 1 within 0.5 %).
OFF_TARGET = 0.005


class ReportError(MgdispatchError):
    """The report cannot be written where asked (unwritable, not a report folder...): exit 1."""


# ----------------------------------------------------------------------------- tables


@dataclass(frozen=True)
class Col:
    """A table column: header (with unit), Python format spec for numbers, text for a missing value."""

    label: str
    fmt: str = ""  # "" = str(); else e.g. ".4f"
    missing: str = "-"

    def text(self, v: Any) -> str:
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return self.missing
        if self.fmt and isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool):
            return format(float(v), self.fmt)
        return str(v)


@dataclass
class Table:
    """Rows of raw values with column formats; ``key`` names the results.xlsx sheet ``report_<key>``."""

    key: str
    title: str
    columns: list[Col]
    rows: list[list[Any]]
    note: str = ""

    @property
    def labels(self) -> list[str]:
        return [c.label for c in self.columns]

    def frame(self) -> pd.DataFrame:
        return pd.DataFrame(self.rows, columns=self.labels)

    def text_rows(self) -> list[list[str]]:
        return [[c.text(v) for c, v in zip(self.columns, row)] for row in self.rows]


def interval_costs(case: Case, cr) -> list[tuple[float, float, float]]:
    """(start s, end s, cost $) of the case's simulated P_m in each set-point interval of T^S;
    they add up to ``cr.cost_usd`` (the same sum over the fast grid, split by interval)."""
    from .cases import trajectory_cost
    from .profiles import slow_of_fast, slow_times

    which = slow_of_fast(case)
    starts = slow_times(case)
    dt_S = float(case.settings["dt_S"])
    return [(float(a), float(a + dt_S), trajectory_cost(case, cr.grid.P_m[which == j])) for j, a in enumerate(starts)]


def calibrated_cases(case: Case) -> dict[str, str]:
    """Case key -> the setting calibrated to its published cost (from the provenance: a
    ``calibrated: ... Case k cost ...`` source, as written by ``mgdispatch calibrate``)."""
    prov = case.provenance_table()
    out: dict[str, str] = {}
    for _, r in prov[prov["kind"] == "calibrated"].iterrows():
        m = re.search(r"case\s*(\d)\s+cost", str(r["source"]), flags=re.I)
        if m:
            name = r["key"] if r["sheet"] == "system" else f"{r['sheet']}.{r['key']}.{r['column']}"
            out.setdefault(m.group(1), name)
    return out


def cost_table(case: Case, summary: dict, results: dict) -> Table:
    """Cases 0, 1, 2: cost per set-point interval and in total, the paper's value beside ours."""
    cal = calibrated_cases(case)
    keys = [k for k in ("0", "1", "2") if k in summary["cases"]]
    spans = interval_costs(case, results[keys[0]])
    cols = [Col("case"), Col("what")]
    cols += [Col(f"cost {a:g}-{b:g} s [$]", ".4f") for a, b, _ in spans]
    cols += [Col("cost total [$]", ".4f"), Col("paper [$]", ".3f"), Col("difference [$]", "+.4f"),
             Col("difference [%]", "+.2f"), Col("ours is")]
    rows = []
    for k in keys:
        c = summary["cases"][k]
        ours, paper = float(c["cost_usd"]), PUBLISHED.get(k)
        per = [cost for _, _, cost in interval_costs(case, results[k])]
        status = f"calibrated ({cal[k]})" if k in cal else "predicted"
        if k in cal and paper and abs(ours - paper) > OFF_TARGET * paper:
            status += ", off target"
        rows.append([k, c["name"], *per, ours, paper, ours - paper if paper else None,
                     100 * (ours - paper) / paper if paper else None, status])
    return Table("costs", "Operation cost (Table II quadratic cost of the simulated P_m)", cols, rows,
                 note="Cost of a case: sum over the 0.05 s grid and the generators of C_g(P_m) dt / 3600 with "
                      "Table II's coefficients and the simulated mechanical power. 'paper' is Sec. IV-B "
                      "(published for the paper's 18-bus shipboard system). 'calibrated' marks a case whose "
                      "published cost was used to fit a workbook value (named); the others are predictions. "
                      "'off target': a calibrated case now more than 0.5 % from its target (the workbook changed "
                      "since; mgdispatch calibrate refits).")


def savings_table(case: Case, summary: dict) -> Table:
    cal = calibrated_cases(case)
    cols = [Col("quantity"), Col("ours [%]", ".2f"), Col("paper [%]", ".2f"), Col("difference [points]", "+.2f"),
            Col("ours is")]
    rows = []
    if "savings_pct" in summary:
        s = float(summary["savings_pct"])
        rows.append(["savings of Case 0 against Case 1", s, SAVINGS_PCT, s - SAVINGS_PCT,
                     "calibrated" if "0" in cal else "predicted"])
    return Table("savings", "Savings of the dynamics-aware OPF", cols, rows,
                 note="100 (cost 1 - cost 0) / cost 1; the paper reports 7.04 %.")


def nadir_table(case: Case, summary: dict) -> Table:
    band = case.settings["settle_band"]
    cols = [Col("case"), Col("generator"), Col("nadir [Hz]", ".3f"), Col("nadir at [s]", ".2f"),
            Col("largest |RoCoF| [Hz/s]", ".3f"), Col("deviation at T [mHz]", "+.2f"),
            Col("settling time [s]", ".2f", missing="not settled")]
    rows = []
    for k, c in summary["cases"].items():
        if "nadir_hz" not in c:
            continue
        for g in c["nadir_hz"]:
            rows.append([k, g, c["nadir_hz"][g], c["nadir_t_s"][g], c["rocof_max_hz_s"][g], c["df_T_mhz"][g],
                         c["settling_s"][g]])
    return Table("nadir", "Frequency of every generator after the load step", cols, rows,
                 note=f"From the fine simulation. Settling time: after the first event, until the frequency stays "
                      f"within +-{band:g} mHz of nominal ('not settled' if it is outside at T).")


def lp_vs_sim_table(case: Case, summary: dict) -> Table:
    lv = summary.get("lp_vs_simulation", {})
    cols = [Col("generator"), Col("P_m at T, LP [MW]", ".4f"), Col("P_m at T, simulation [MW]", ".4f"),
            Col("difference [%]", "+.3f")]
    rows = [[g, lv["steady_state_P_m_lp_MW"][g], lv["steady_state_P_m_sim_MW"][g],
             lv["steady_state_P_m_diff_pct"][g]] for g in lv.get("steady_state_P_m_diff_pct", {})]
    note = ""
    if lv:
        c0 = summary["cases"]["0"]
        note = (f"Largest transient difference {lv['max_transient_diff_MW']:.3f} MW (generator "
                f"{lv['max_transient_diff_gen']}, t = {lv['max_transient_diff_t_s']:.2f} s). Case 0 cost: "
                f"LP ${c0['cost_lp_usd']:.4f}, simulation ${c0['cost_usd']:.4f}; LP objective "
                f"{c0['objective']:.4f} (with the frequency penalty), status {c0['status']}.")
    return Table("lp_vs_sim", "Case 0: the LP against the simulation (the paper's Fig. 3 claim)", cols, rows, note)


def provenance_tables(case: Case) -> tuple[Table, Table]:
    """Counts of the case's data values by source kind (paper / reconstructed / calibrated / ...),
    in total and per sheet; and the calibrated values with their source."""
    prov = case.provenance_table()
    kinds = [k for k in ("paper", "reconstructed", "calibrated", "other", "undocumented") if (prov["kind"] == k).any()]
    counts = prov.groupby(["sheet", "kind"], sort=False).size().unstack("kind", fill_value=0)
    cols = [Col("sheet")] + [Col(k) for k in kinds] + [Col("values")]
    rows = [[sheet] + [int(counts.loc[sheet].get(k, 0)) for k in kinds] + [int(counts.loc[sheet].sum())]
            for sheet in counts.index]
    rows.append(["all sheets"] + [int((prov["kind"] == k).sum()) for k in kinds] + [len(prov)])
    summary = Table("provenance", "Data provenance: where the workbook's values come from", cols, rows,
                    note="Every data value of the workbook with its documented source (provenance sheet): "
                         "'paper' = the paper's tables and text, 'reconstructed' = documented reconstruction "
                         "(data_xlsx/README.md), 'calibrated' = fitted to a published cost.")
    cal = prov[prov["kind"] == "calibrated"]
    rows = []
    for _, r in cal.iterrows():
        value = case.settings.get(r["key"]) if r["sheet"] == "system" else case.tables[r["sheet"]].loc[r["key"], r["column"]]
        rows.append([r["sheet"], r["key"], r["column"], value, r["source"]])
    calibrated = Table("calibrated", "Calibrated values", [Col("sheet"), Col("key"), Col("column"),
                                                           Col("value", ".6g"), Col("source")], rows)
    return summary, calibrated


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def metadata_table(workbook: Path, summary: dict, results: dict, options: dict, timings: dict) -> Table:
    """Versions, options and timings of the run."""
    rows: list[list[Any]] = []
    data = workbook.read_bytes()
    rows += [["generated (UTC)", datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S")],
             ["workbook", str(workbook)], ["workbook sha256", hashlib.sha256(data).hexdigest()]]
    rows += [["mgdispatch", __version__], ["Python", f"{platform.python_version()} ({platform.platform()})"]]
    for dist in ("pyomo", "highspy", "numpy", "scipy", "pandas", "matplotlib", "openpyxl"):
        rows.append([dist, _version(dist)])
    if "0" in results:
        st = results["0"].dispatch.status
        rows += [["LP solver (Case 0)", f"{st.solver} {st.solver_version or ''} via Pyomo interface {st.interface}"],
                 ["solver options", ", ".join(f"{k}={v}" for k, v in st.options.items()) or "(defaults)"],
                 ["Case 0 LP size", f"{summary['cases']['0']['variables']} variables, "
                                    f"{summary['cases']['0']['constraints']} constraints"]]
    rows += [[f"option {k}", v] for k, v in options.items()]
    for k, v in timings.items():
        rows.append([f"time {k} [s]", f"{v:.3f}"])
    return Table("metadata", "Run metadata", [Col("item"), Col("value")], rows)


def build_tables(case: Case, workbook: Path, summary: dict, results: dict, options: dict,
                 timings: dict) -> dict[str, Table]:
    """Every table of the report, by key (the results.xlsx sheet is ``report_<key>``)."""
    prov, cal = provenance_tables(case)
    tables = [cost_table(case, summary, results), savings_table(case, summary), nadir_table(case, summary),
              lp_vs_sim_table(case, summary), prov, cal, metadata_table(workbook, summary, results, options, timings)]
    return {t.key: t for t in tables}


# ----------------------------------------------------------------------------- figures


def _new_figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def fig_frequency(case: Case, cr, ylim: tuple[float, float] | None = None):
    """The paper's Fig. 2 (a-c): every generator's frequency in one case (fine simulation)."""
    from .cases import NAMES

    fig = _new_figure(8.5, 4.2)
    ax = fig.add_subplot()
    sim = cr.sim
    for j, g in enumerate(sim.gen_ids):
        ax.plot(sim.t, sim.f_hz[:, j], lw=1.6, label=f"generator {g}")
    f_nom = float(case.settings["f_nom"])
    ax.axhline(f_nom, color="0.4", lw=0.9, ls=":", label=f"nominal {f_nom:g} Hz")
    ax.set(xlabel="time t [s]", ylabel="frequency f [Hz]", xlim=(float(sim.t[0]), float(sim.t[-1])),
           title=f"Fig. 2{CASE_LETTER.get(cr.key, '')}: Case {cr.key}, {NAMES[cr.key]}")
    if ylim:
        ax.set_ylim(*ylim)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", ncols=2, fontsize=9)
    return fig


def fig_setpoints(case: Case, cr0):
    """The paper's Fig. 3 (a-d): per generator, Case 0's P_m and set-points P_r from the LP
    (solid and dashed black) with the simulated P_m overlaid (dashed red), in MW."""
    gens = list(case.generators.index)
    S_base = float(case.settings["S_base"])
    ncols = 2 if len(gens) > 1 else 1
    nrows = math.ceil(len(gens) / ncols)
    fig = _new_figure(10, 3.3 * nrows + 0.4)
    lp = cr0.dispatch.results.gen
    sim = cr0.sim
    axes = fig.subplots(nrows, ncols, sharex=True, squeeze=False).ravel()
    for j, g in enumerate(gens):
        ax = axes[j]
        rows = lp.xs(g, level="gen")
        t = rows.index.to_numpy(dtype=float)
        ax.plot(t, rows["P_m"].to_numpy() * S_base, color="black", lw=1.6, label="P_m, LP")
        ax.step(t, rows["P_r"].to_numpy() * S_base, where="post", color="black", ls="--", lw=1.2,
                label="set-point P_r, LP")
        ax.plot(sim.t, sim.P_m[:, sim.gen_ids.index(g)] * S_base, color="tab:red", ls="--", lw=1.4,
                label="P_m, simulation")
        ax.set(title=f"({chr(ord('a') + j)}) generator {g}", xlabel="time t [s]", ylabel="power [MW]",
               xlim=(0.0, float(case.settings["T"])))
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    for ax in axes[len(gens):]:
        ax.set_visible(False)
    fig.suptitle("Fig. 3: Case 0 mechanical power and set-points")
    return fig


def fig_comparison(summary: dict):
    """The three cases side by side: cost (ours and the paper's) and the largest frequency drop."""
    from .cases import NAMES

    keys = [k for k in ("0", "1", "2") if k in summary["cases"]]
    fig = _new_figure(10, 4.0)
    ax_cost, ax_nadir = fig.subplots(1, 2)
    x = np.arange(len(keys))
    ours = [summary["cases"][k]["cost_usd"] for k in keys]
    paper = [PUBLISHED.get(k, np.nan) for k in keys]
    b1 = ax_cost.bar(x - 0.2, ours, 0.4, label="ours (simulated)", color="tab:blue")
    b2 = ax_cost.bar(x + 0.2, paper, 0.4, label="paper (Sec. IV-B)", color="0.65")
    ax_cost.bar_label(b1, fmt="%.3f", fontsize=8)
    ax_cost.bar_label(b2, fmt="%.3f", fontsize=8)
    ax_cost.set(xticks=x, xticklabels=[f"Case {k}" for k in keys], ylabel="operation cost [$]",
                title="(a) operation cost over the horizon", ylim=(0, 1.25 * np.nanmax(ours + paper)))
    ax_cost.legend(loc="upper left", ncols=2, fontsize=9)
    f_nom = float(summary["case_info"]["f_nom_Hz"])
    drop = [1e3 * (f_nom - min(summary["cases"][k]["nadir_hz"].values())) for k in keys]
    b3 = ax_nadir.bar(x, drop, 0.5, color=["tab:green", "tab:orange", "tab:purple"][:len(keys)])
    ax_nadir.bar_label(b3, fmt="%.0f", fontsize=8)
    ax_nadir.set(ylim=(0, 1.2 * max(drop + [1e-3])), xticks=x, xticklabels=[f"Case {k}" for k in keys],
                 ylabel=f"largest drop below {f_nom:g} Hz [mHz]", title="(b) deepest frequency nadir of any generator")
    for ax in (ax_cost, ax_nadir):
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle("Case comparison: " + "; ".join(f"{k} = {NAMES[k]}" for k in keys), fontsize=9)
    return fig


def build_figures(case: Case, summary: dict, results: dict) -> dict[str, Any]:
    """File name -> Figure, in report order; Fig. 2a-c share their frequency axis."""
    lo = min(min(c["nadir_hz"].values()) for c in summary["cases"].values())
    hi = max(float(np.max(r.sim.f_hz)) for r in results.values())
    pad = 0.06 * max(hi - lo, 1e-3)
    ylim = (lo - pad, hi + pad)
    figs: dict[str, Any] = {}
    for k, r in results.items():
        figs[f"fig2{CASE_LETTER[k]}_frequency_case{k}.png"] = fig_frequency(case, r, ylim)
    if "0" in results:
        figs["fig3_case0_power_setpoints.png"] = fig_setpoints(case, results["0"])
    figs["fig4_case_comparison.png"] = fig_comparison(summary)
    return figs


def figure_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


FIGURE_CAPTIONS = {
    "fig2a": "Fig. 2a: generator frequencies, Case 0 (dynamics-aware OPF).",
    "fig2b": "Fig. 2b: generator frequencies, Case 1 (standard OPF, primary control and AGC).",
    "fig2c": "Fig. 2c: generator frequencies, Case 2 (standard OPF, primary control only).",
    "fig3": "Fig. 3: Case 0 per generator: P_m (solid black) and set-points P_r (dashed black) from the LP, "
            "simulated P_m (dashed red).",
    "fig4": "Case comparison: cost (ours and the paper's) and the deepest frequency nadir.",
}


def caption(name: str) -> str:
    return FIGURE_CAPTIONS.get(name.split("_", 1)[0], name)


# ----------------------------------------------------------------------------- renderers

SECTIONS = (
    ("Operation cost", ("costs", "savings"), ("fig4",)),
    ("Frequency", ("nadir",), ("fig2a", "fig2b", "fig2c")),
    ("Case 0: LP against simulation", ("lp_vs_sim",), ("fig3",)),
    ("Data provenance", ("provenance", "calibrated"), ()),
    ("Run metadata", ("metadata",), ()),
)


def _figs_of(prefixes, names):
    return [n for p in prefixes for n in names if n.split("_", 1)[0] == p]


def _intro(case: Case, workbook: Path) -> str:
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


def input_sheets(case: Case) -> dict[str, pd.DataFrame]:
    """The workbook's inputs as read (``input_system`` as name/value/unit, ``input_<sheet>`` tables)."""
    from .schema import SHEETS

    out = {}
    for name, spec in SHEETS.items():
        if spec.kind == "settings":
            out[f"input_{name}"] = pd.DataFrame(
                [(c.name, case.settings.get(c.name), c.unit) for c in spec.columns],
                columns=["name", "value", "unit"]).set_index("name")
        elif name in case.tables:
            out[f"input_{name}"] = case.tables[name]
    return out


# ----------------------------------------------------------------------------- atomic folder


def default_out(workbook: str | os.PathLike) -> Path:
    """``reports/<workbook stem>`` (relative to the working directory)."""
    return Path("reports") / Path(workbook).stem


def check_target(target: Path, workbook: Path) -> None:
    """Refuse targets the swap would damage: a file, a folder with foreign entries, the workbook's folder."""
    if target.is_symlink() or (target.exists() and not target.is_dir()):
        raise ReportError(f"{target} exists and is not a folder; choose another --out")
    if target.exists() and target.resolve() in workbook.resolve().parents:
        raise ReportError(f"{target} holds the input workbook {workbook}; choose another --out")
    if target.is_dir():
        foreign = sorted(set(os.listdir(target)) - REPORT_ENTRIES)
        if foreign:
            shown = ", ".join(foreign[:5]) + (" ..." if len(foreign) > 5 else "")
            raise ReportError(f"{target} exists and holds files that are not part of a report ({shown}); "
                              "it is replaced as a whole, so choose another --out or remove them")


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def make_staging(target: Path) -> Path:
    """An empty hidden folder next to ``target`` (same file system, so the final move is a rename)."""
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}{TMP_TAG}", dir=parent))
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it 0700; a report folder is an ordinary folder
    except OSError as exc:
        raise ReportError(f"cannot write the report to {target}: {_why_unwritable(parent, exc)}") from None
    return tmp


def _why_unwritable(folder: Path, exc: OSError) -> str:
    """The reason in words: which part of the path is a file, or lacks write permission."""
    p = folder
    while not p.exists() and p != p.parent:
        p = p.parent
    if p.exists() and not p.is_dir():
        return f"{p} is a file, not a folder"
    if p.is_dir() and not os.access(p, os.W_OK | os.X_OK):
        return f"no permission to create files in {p}"
    return f"{exc.strerror or exc} ({getattr(exc, 'filename', None) or folder})"


def swap_in(tmp: Path, target: Path) -> None:
    """Rename the old report aside, the new one in, then delete the old one.  If the second
    rename fails the old report is renamed back."""
    old = None
    if target.exists():
        old = target.parent / tmp.name.replace(TMP_TAG, OLD_TAG, 1)
        os.rename(target, old)
    try:
        os.rename(tmp, target)
    except BaseException:
        if old is not None:
            os.rename(old, target)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
        if old.exists():
            log.warning("could not delete the previous report, renamed aside to %s", old)


# ----------------------------------------------------------------------------- the report


@dataclass
class Report:
    """What :func:`make_report` wrote: the folder, its files, the summary (as in summary.json),
    the case results, the tables, and the per-stage times (s)."""

    out: Path
    files: list[Path]
    summary: dict[str, Any]
    results: dict[str, Any] = field(repr=False)
    tables: dict[str, Table] = field(repr=False)
    timings_s: dict[str, float] = field(default_factory=dict)


def _stage(progress: Progress, timings: dict, name: str, detail: str, func: Callable[[], Any],
           done: Callable[[Any], str] = lambda out: ""):
    """Run ``func`` as stage ``name``: progress lines at start and end, its time in ``timings``."""
    progress.start(name, detail)
    t0 = time.perf_counter()
    try:
        out = func()
    except BaseException:
        progress.failed(name)
        raise
    timings[name] = time.perf_counter() - t0
    log.debug("report stage %s: %.3f s", name, timings[name])
    progress.done(name, timings[name], done(out))
    return out


def _ordinary_permissions(files: list[Path]) -> None:
    """Temporary-file writers create 0600 files; a report is read by whoever reads the folder."""
    umask = _umask()
    for f in files:
        os.chmod(f, 0o666 & ~umask)


def write_files(folder: Path, case: Case, workbook: Path, summary: dict, results: dict, pngs: dict[str, bytes],
                options: dict, timings: dict) -> tuple[dict[str, Table], list[Path]]:
    """Write every file of the report into ``folder`` (the staging folder); return the tables
    and the files written.  ``summary["timings_s"]["write"]`` becomes the results.xlsx time, as
    in ``mgdispatch run``."""
    from .run import trajectory_sheets, write_json_atomic

    files = []
    (folder / FIGURES_DIR).mkdir()
    for name, png in pngs.items():
        (folder / FIGURES_DIR / name).write_bytes(png)
        files.append(folder / FIGURES_DIR / name)
    tables = build_tables(case, workbook, summary, results, options, timings)
    t0 = time.perf_counter()
    extra = {f"report_{k}": t.frame() for k, t in tables.items()}
    extra.update(input_sheets(case))
    extra.update(trajectory_sheets(results))
    results["0"].dispatch.results.to_excel(folder / "results.xlsx", extra=extra)
    summary["timings_s"]["write"] = time.perf_counter() - t0
    write_json_atomic(folder / "summary.json", summary)
    title = f"mgdispatch report: {workbook.stem}"
    intro = _intro(case, workbook)
    (folder / "report.md").write_text(render_markdown(title, intro, tables, list(pngs)), encoding="utf-8")
    (folder / "report.html").write_text(render_html(title, intro, tables, pngs), encoding="utf-8")
    files += [folder / n for n in ("results.xlsx", "summary.json", "report.md", "report.html")]
    _ordinary_permissions(files)
    return tables, files


def make_report(workbook: str | os.PathLike, out: str | os.PathLike | None = None, *, solver: str | None = None,
                method: str | None = None, tee: bool = False, progress: Progress | None = None) -> Report:
    """Run Cases 0, 1 and 2 on ``workbook`` and write the report folder ``out``
    (default ``reports/<workbook stem>``), replacing a previous report there atomically."""
    from .io import read_case
    from .run import run_cases

    progress = progress or silent()
    workbook = Path(workbook)
    target = Path(out) if out is not None else default_out(workbook)
    if target.name in ("", ".."):  # "." or "..": name the folder, so the staging folder lands beside it
        target = target.resolve()
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    check_target(target, workbook)
    new_parent = not target.parent.exists()
    tmp = make_staging(target)  # before the long run: an unwritable target fails at once
    try:
        case = _stage(progress, timings, "read", str(workbook), lambda: read_case(workbook, validate=False))
        case = _stage(progress, timings, "validate", f"{workbook.name}: every sheet and cross-sheet check",
                      lambda: validate_case(case, workbook), lambda c: f"{len(c.warnings)} warning(s)")
        t0 = time.perf_counter()
        summary = run_cases(workbook, cases="all", out=None, solver=solver, method=method, tee=tee,
                            progress=progress, case=case)
        ts = summary["timings_s"]
        timings["run_cases"] = time.perf_counter() - t0
        results = summary.pop("_results")

        def plot():
            figs = build_figures(case, summary, results)
            return {name: figure_png(fig) for name, fig in figs.items()}

        pngs = _stage(progress, timings, "plot", "Fig. 2a-c, Fig. 3, case comparison", plot,
                      lambda p: f"{len(p)} figures")
        options = {"solver": solver or f"{case.settings['solver']} (workbook)",
                   "method": method or f"{case.settings['solver_method']} (workbook)", "cases": "all",
                   "simulation": "built-in nonlinear simulator (mgdispatch.simulate)"}
        stage_times = {"read": timings["read"], "validate": timings["validate"],
                       "build + solve + simulate (run_cases)": timings["run_cases"]}
        stage_times.update({f"  of which {k}": v for k, v in ts.items()})
        stage_times["plot"] = timings["plot"]

        def write():
            tables, files = write_files(tmp, case, workbook, summary, results, pngs, options, stage_times)
            check_target(target, workbook)  # again: the folder may have changed during the run
            swap_in(tmp, target)
            return tables, [target / f.relative_to(tmp) for f in files]

        replaced = target.exists()
        tables, files = _stage(progress, timings, "write", str(target), write,
                               lambda tf: f"{len(tf[1])} files" + (", previous report replaced" if replaced else ""))
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if new_parent:
            try:
                target.parent.rmdir()  # only if empty: leave no trace of a failed first report
            except OSError:
                pass
        raise
    timings["total"] = time.perf_counter() - t_start
    return Report(target, files, summary, results, tables, timings)
