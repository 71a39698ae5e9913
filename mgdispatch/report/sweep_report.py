"""The sweep report: one self-contained HTML page, and its figures as PNG, from the rows of a sweep.

A sweep runs many scenarios (the case workbook with some values overridden: the *axes*) and per
scenario one or more studies ("0", "1", "2", "security"); ``rows`` holds one row per (scenario,
study) with the scenario's axis values, its status and message, and its metrics (cost, nadir,
...; NaN where the status is not "ok").  ``info`` describes the sweep (name, workbook, studies,
f_min, axes, and optionally its independent parts, ``sets``); each axis names its ``part`` and how
it combines there (``combine``; ``chain``: axes of one part with the same chain are zipped).  The
report shows, in order, the sections with something to show:

Overview
    the sweep's name, workbook, scenarios, f_min and axes; per study the rows ok, failed and invalid.
Against each axis
    per axis of listed values: the cost and the lowest nadir against the value, one line per study;
    where other axes vary in the same rows, their mean with the min-max as a band.
Two axes
    per grid of two such axes (the first :data:`MAX_HEATMAPS`; never two axes zipped into one chain,
    whose values walk side by side): the mean nadir as a heatmap per study.
Monte Carlo
    per population sampled from distributions: histograms and empirical CDFs of the nadir and the
    cost, their statistics, and the probability that the nadir falls below f_min with its 95 %
    Wilson score interval (over the ok samples); and its upper bound counting every not-ok sample
    as a breach, with its 95 % Wilson upper limit.
Largest load step
    per load-step axis (with f_min): the largest step that, with every smaller one, keeps the nadir at
    or above f_min, and the first step that does not.
Failed scenarios
    every row whose status is not "ok", with its message.

A scenario's axis columns outside its part of the sweep are NaN; each analysis uses only the rows
where its axes are set.  Text from the sweep definition, the workbook and error messages is escaped
for HTML (:func:`html.escape`) and for figures (``figures.plain_text``), and never part of a file name.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..studies.paper.names import CASE_NAMES
from ..studies.sweep.definition import AxisInfo, SweepInfo
from ..studies.sweep.rows import STATUSES
from .figures import new_figure, plain_text, figure_png
from .render import Figure, Page, Section, is_number, page_html, write_page
from .tables import Col, Table

STUDY_LABELS = {**{k: f"Case {k}: {name}" for k, name in CASE_NAMES.items()}, "security": "security-constrained dispatch"}
STUDY_COLORS = {"0": "tab:green", "1": "tab:orange", "2": "tab:purple", "security": "black"}
#: The colours of studies without one of their own, and every study's marker, by the study's position.
OTHER_COLORS = ("tab:blue", "tab:red", "tab:brown", "tab:cyan")
MARKERS = ("o", "s", "^", "D", "v")
#: The standard normal quantile of a two-sided 95 % interval.
Z95 = 1.959963984540054
MAX_HEATMAPS = 3
#: The most tick labels on a heatmap's axis.
MAX_TICKS = 20
MAX_FAILED_ROWS = 200
#: The most values of an axis listed in the axes table.
MAX_LISTED = 20
#: Every figure file of the sweep report starts with this; only such files are removed as stale.
PREFIX = "sweep_"
COST = plain_text("cost [$]")
NADIR = "lowest nadir [Hz]"
#: The Monte Carlo table's upper bound of the breach probability.
BREACH_OR_NOT_OK = "P(nadir < f_min), not-ok counted as breaches"


# ----------------------------------------------------------------------------- helpers


def study_label(study: str) -> str:
    return STUDY_LABELS.get(study, f"study {study}")


def _style(study: str, i: int) -> dict[str, Any]:
    """Colour, marker and legend label of the ``i``-th study (the same in every figure)."""
    color = STUDY_COLORS.get(study, OTHER_COLORS[i % len(OTHER_COLORS)])
    return dict(color=color, marker=MARKERS[i % len(MARKERS)], label=plain_text(study_label(study)))


def _studies(rows: pd.DataFrame, info: SweepInfo) -> list[str]:
    """The sweep's studies, then any other found in the rows."""
    return list(dict.fromkeys([*info.studies, *rows["study"]]))


def _axes(info: SweepInfo, kind: str) -> list[AxisInfo]:
    return info.axes_of(kind)


def _values(rows: pd.DataFrame, name: str) -> np.ndarray:
    """The distinct values of axis ``name`` in ``rows``, sorted, NaN left out."""
    return np.unique(rows[name].dropna().to_numpy(dtype=float))


def _varying(rows: pd.DataFrame, axes: list[AxisInfo]) -> list[str]:
    """The names of ``axes`` with two or more distinct values in ``rows``."""
    return [a.name for a in axes if len(_values(rows, a.name)) >= 2]


def _ok(rows: pd.DataFrame) -> pd.DataFrame:
    return rows[rows["status"] == "ok"]


def _num(v: Any) -> str:
    return f"{v:g}" if is_number(v) else str(v)


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a proportion ``k`` of ``n`` (p = k/n):
    (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n), clipped to [0, 1]."""
    p, z2 = k / n, z * z
    den = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


# ----------------------------------------------------------------------------- overview


def overview_table(rows: pd.DataFrame, info: SweepInfo, studies: list[str]) -> Table:
    f_min = info.f_min_hz
    items: list[list[Any]] = [
        ["study name", str(info.name)], ["case workbook", str(info.workbook)],
        ["scenarios", info.scenarios], ["scenarios with results", rows["scenario_id"].nunique()],
        ["studies", "; ".join(study_label(s) for s in studies)],
        ["f_min [Hz]", f_min if f_min is not None else "not given: no breach probability, no largest load step"]]
    if info.sets:
        items.append(["parts (independent sub-sweeps)", "; ".join(", ".join(map(str, s)) for s in info.sets)])
    items.append(["mgdispatch of the rows", ", ".join(sorted(set(rows["mgdispatch"].astype(str)))) or "-"])
    return Table("overview", "Sweep", [Col("item"), Col("value")], items)


def status_table(rows: pd.DataFrame, studies: list[str]) -> Table:
    cols = [Col("study"), *(Col(s, ".0f") for s in STATUSES), Col("rows", ".0f")]
    out = []
    for s in studies:
        st = rows.loc[rows["study"] == s, "status"]
        out.append([study_label(s), *(int((st == k).sum()) for k in STATUSES), len(st)])
    return Table("overview_status", "Rows per study and status", cols, out)


def _tested(axis: AxisInfo) -> str:
    """What an axis takes: its values, or its distribution with the samples and seed."""
    if axis.kind == "distribution":
        d = dict(axis.distribution or {})
        params = ", ".join(f"{k} {_num(v)}" for k, v in d.items()
                           if k not in ("name", "samples", "seed") and v is not None)
        return f"{d.get('name', '?')} ({params}), {d.get('samples', '?')} samples, seed {d.get('seed', '-')}"
    values = list(axis.values)
    shown = ", ".join(_num(v) for v in values[:MAX_LISTED])
    return shown + (f", ... ({len(values)} values)" if len(values) > MAX_LISTED else "")


def axes_table(info: SweepInfo) -> Table:
    cols = [Col("axis"), Col("target"), Col("mode"), Col("part"), Col("values tested"), Col("load step")]
    out = [[a.name, a.target, a.mode, a.part, _tested(a), "yes" if a.load_step else "no"] for a in info.axes]
    return Table("axes", "Axes", cols, out)


# ----------------------------------------------------------------------------- against each axis


def _by_value(rows: pd.DataFrame, axis: str, column: str) -> pd.DataFrame:
    """Per distinct value of ``axis``: mean, min, max and count of ``column``."""
    return rows.groupby(axis)[column].agg(["mean", "min", "max", "count"])


def fig_axis(rows: pd.DataFrame, axis: str, studies: list[str], f_min: float | None):
    """Cost and lowest nadir of the ok rows against ``axis``, one line per study; a band where rows share a value."""
    fig = new_figure(10, 4.0)
    ax_cost, ax_nadir = fig.subplots(1, 2, sharex=True)
    ok = _ok(rows)
    for i, s in enumerate(studies):
        part, style = ok[ok["study"] == s], _style(s, i)
        if part.empty:
            continue
        for ax, col in ((ax_cost, "cost_usd"), (ax_nadir, "nadir_hz")):
            st = _by_value(part, axis, col)
            x = st.index.to_numpy(dtype=float)
            ax.plot(x, st["mean"], lw=1.5, ms=4, **style)
            if (st["count"] > 1).any():
                ax.fill_between(x, st["min"], st["max"], color=style["color"], alpha=0.15, lw=0)
    if f_min is not None:
        ax_nadir.axhline(f_min, color="tab:red", ls="--", lw=1.0, label=f"f_min = {f_min:g} Hz")
    ax_cost.set(xlabel=plain_text(axis), ylabel=COST, title="(a) cost")
    ax_nadir.set(xlabel=plain_text(axis), ylabel=NADIR, title="(b) lowest nadir")
    for ax in (ax_cost, ax_nadir):
        ax.grid(True, alpha=0.3)
    ax_nadir.legend(loc="best", fontsize=8)
    return fig


def axis_section(rows: pd.DataFrame, info: SweepInfo, studies: list[str]) -> list[tuple[str, str, Any]]:
    """(file name, caption, figure) per axis of listed values with two or more values."""
    out = []
    for i, axis in enumerate(info.axes):
        name = axis.name
        sub = rows.dropna(subset=[name])
        if axis.kind != "values" or len(_values(sub, name)) < 2 or _ok(sub).empty:
            continue
        others = [n for n in _varying(sub, info.axes) if n != name]
        cap = f"Cost and lowest nadir (over the generators) against {name}, per study (ok rows only)."
        if others:
            verb = "vary" if len(others) > 1 else "varies"
            cap += f" {', '.join(others)} {verb} in the same rows: the line is the mean over them, the band the min-max."
        if info.f_min_hz is not None:
            cap += " Dashed red: f_min."
        out.append((f"{PREFIX}axis_{i}.png", cap, fig_axis(sub, name, studies, info.f_min_hz)))
    return out


# ----------------------------------------------------------------------------- two axes


def chains(info: SweepInfo) -> dict[str, tuple[str, int]]:
    """Axis name -> (part, chain): axes with the same pair walk side by side (``combine = "zip"``: one
    value of each per scenario).  From each axis's ``chain`` where the info has it; else as the
    definition combines them (a ``zip`` axis joins the chain of the axis above it in its part); an
    axis with neither key is its own chain."""
    out: dict[str, tuple[str, int]] = {}
    last: dict[str, int] = {}  # part -> the chain of its last axis
    for i, a in enumerate(info.axes):
        part = str(a.part)
        if a.chain is not None:
            chain = int(a.chain)
        elif a.combine == "zip" and part in last:
            chain = last[part]
        else:
            chain = -1 - i  # its own (negative: never a given chain number)
        out[a.name] = (part, chain)
        last[part] = chain
    return out


def grid_pairs(rows: pd.DataFrame, info: SweepInfo) -> list[tuple[str, str]]:
    """Pairs of axes of listed values forming a grid (each two or more values where both are set; never
    two zipped axes of one chain, whose values only make a diagonal), the first few."""
    names = [a.name for a in _axes(info, "values")]
    chain = chains(info)
    pairs = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if chain[a] == chain[b]:
                continue
            both = rows.dropna(subset=[a, b])
            if len(_values(both, a)) >= 2 and len(_values(both, b)) >= 2:
                pairs.append((a, b))
    return pairs[:MAX_HEATMAPS]


def nadir_grid(ok: pd.DataFrame, a: str, b: str, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """The mean nadir of ``ok`` per cell (value of ``b``, value of ``a``): shape (len(ys), len(xs)), NaN where none."""
    if ok.empty:
        return np.full((len(ys), len(xs)), np.nan)
    mean = ok.groupby([b, a])["nadir_hz"].mean().unstack(a)
    return mean.reindex(index=ys, columns=xs).to_numpy(dtype=float)


def _ticks(set_ticks, values: np.ndarray, **kw) -> None:
    """Label the cells of a heatmap's axis with their values (every k-th of many, at most MAX_TICKS)."""
    at = np.arange(0, len(values), math.ceil(len(values) / MAX_TICKS))
    set_ticks(at, [f"{values[i]:g}" for i in at], fontsize=7, **kw)


def fig_heatmap(rows: pd.DataFrame, a: str, b: str, studies: list[str], f_min: float | None):
    """The mean nadir over the grid of ``a`` and ``b``, one panel per study on one colour scale; None without a number."""
    from matplotlib import colormaps

    xs, ys, ok = _values(rows, a), _values(rows, b), _ok(rows)
    shown = [s for s in studies if (rows["study"] == s).any()]
    grids = [nadir_grid(ok[ok["study"] == s], a, b, xs, ys) for s in shown]
    finite = np.concatenate([g.ravel() for g in grids])
    finite = finite[np.isfinite(finite)]
    if not finite.size:
        return None
    fig = new_figure(3.4 * len(shown) + 1.4, 3.8)
    axes = fig.subplots(1, len(shown), sharey=True, squeeze=False).ravel()
    cmap = colormaps["viridis"].with_extremes(bad="0.85")
    for ax, s, z in zip(axes, shown, grids):
        im = ax.imshow(np.ma.masked_invalid(z), origin="lower", aspect="auto", cmap=cmap,
                       vmin=finite.min(), vmax=finite.max())
        _ticks(ax.set_xticks, xs, rotation=90 if len(xs) > 8 else 0)
        _ticks(ax.set_yticks, ys)
        ax.set_xlabel(plain_text(a))
        ax.set_title(plain_text(study_label(s).replace(": ", ":\n", 1)), fontsize=8)
    axes[0].set_ylabel(plain_text(b))
    bar = fig.colorbar(im, ax=list(axes), label=NADIR)
    if f_min is not None and finite.min() <= f_min <= finite.max():
        bar.ax.axhline(f_min, color="tab:red", ls="--", lw=1.2)
    return fig


def heatmap_section(rows: pd.DataFrame, info: SweepInfo, studies: list[str]) -> list[tuple[str, str, Any]]:
    out = []
    for i, (a, b) in enumerate(grid_pairs(rows, info)):
        both = rows.dropna(subset=[a, b])
        fig = fig_heatmap(both, a, b, studies, info.f_min_hz)
        if fig is not None:
            cap = (f"Lowest nadir over {a} ({len(_values(both, a))} values) x {b} ({len(_values(both, b))} values), "
                   "per study: the mean of the ok rows in each cell (grey: none ok)"
                   + ("; dashed red on the colour bar: f_min (where in its range)." if info.f_min_hz is not None else "."))
            out.append((f"{PREFIX}heatmap_{i}.png", cap, fig))
    return out


# ----------------------------------------------------------------------------- Monte Carlo


def populations(rows: pd.DataFrame, info: SweepInfo) -> list[tuple[list[str], pd.DataFrame]]:
    """(sampled axes, rows) of each Monte Carlo population: the rows setting the same distribution axes."""
    names = [a.name for a in _axes(info, "distribution")]
    if not names:
        return []
    set_ = rows[names].notna().to_numpy()
    out = []
    for pattern in dict.fromkeys(map(tuple, set_)):
        if any(pattern):
            out.append(([n for n, on in zip(names, pattern) if on], rows[(set_ == pattern).all(axis=1)]))
    return out


def _stats(rows: pd.DataFrame, f_min: float | None) -> list[Any]:
    """Samples ok and not; nadir mean, std, min, 5th percentile; cost mean, std; with f_min the breaches,
    their share and its Wilson interval (over the ok samples), then the share counting every sample
    without a nadir (failed, invalid) as a breach, over all samples, and its Wilson upper limit.  The
    std is the sample's (n - 1)."""
    ok = _ok(rows)
    nadir, cost = ok["nadir_hz"].dropna().to_numpy(dtype=float), ok["cost_usd"].dropna().to_numpy(dtype=float)
    out: list[Any] = [len(ok), len(rows) - len(ok)]
    out += ([nadir.mean(), nadir.std(ddof=1) if nadir.size > 1 else None, nadir.min(), np.percentile(nadir, 5)]
            if nadir.size else [None] * 4)
    out += [cost.mean() if cost.size else None, cost.std(ddof=1) if cost.size > 1 else None]
    if f_min is not None:
        k = int((nadir < f_min).sum())
        out += [k, k / nadir.size, *wilson_interval(k, nadir.size)] if nadir.size else [None] * 4
        n, k_all = len(rows), k + len(rows) - nadir.size
        out += [k_all / n, wilson_interval(k_all, n)[1]] if n else [None] * 2
    return out


def montecarlo_table(pops, studies: list[str], f_min: float | None) -> Table:
    cols = [Col("sampled axes"), Col("study"), Col("samples ok", ".0f"), Col("not ok", ".0f"),
            Col("nadir mean [Hz]", ".4f"), Col("nadir std [Hz]", ".4f"), Col("nadir min [Hz]", ".4f"),
            Col("nadir 5th percentile [Hz]", ".4f"), Col("cost mean [$]", ".6f"), Col("cost std [$]", ".6f")]
    if f_min is not None:
        cols += [Col("nadir < f_min", ".0f"), Col("P(nadir < f_min)", ".4f"), Col("95 % interval, low", ".4f"),
                 Col("95 % interval, high", ".4f"), Col(BREACH_OR_NOT_OK, ".4f"),
                 Col("95 % upper limit, not-ok counted as breaches", ".4f")]
    out = [[", ".join(names), study_label(s), *_stats(part[part["study"] == s], f_min)]
           for names, part in pops for s in studies if (part["study"] == s).any()]
    note = ("Over the ok samples of each population (a failed or invalid sample counts in neither the statistics "
            "nor the breach probability, only in its upper bound); std: the sample standard deviation; percentile: linear interpolation.")
    if f_min is not None:
        note += (f" Breach probability: the share of ok samples whose nadir is below f_min = {f_min:g} Hz, with its "
                 "95 % Wilson score interval. Leaving the not-ok samples out biases it low (a failed sample, e.g. an "
                 "infeasible LP at a high load, is the likely breach): its upper bound counts every not-ok sample "
                 "as a breach, (breaches + not ok) / all samples, with its own 95 % Wilson upper limit.")
    return Table("montecarlo", "Monte Carlo: nadir and cost per study", cols, out, note=note)


def fig_montecarlo(rows: pd.DataFrame, studies: list[str], f_min: float | None, names: list[str]):
    """Histogram (left) and empirical CDF (right) of the nadir (top) and the cost (bottom), studies overlaid."""
    fig = new_figure(10, 7.0)
    panels = fig.subplots(2, 2)
    ok = _ok(rows)
    for (ax_hist, ax_cdf), col, label in zip(panels, ("nadir_hz", "cost_usd"), (NADIR, COST)):
        data = {s: ok.loc[ok["study"] == s, col].dropna().to_numpy(dtype=float) for s in studies}
        data = {s: v for s, v in data.items() if v.size}
        if not data:
            continue
        bins = np.histogram_bin_edges(np.concatenate(list(data.values())), bins=20)
        for i, s in enumerate(studies):
            if s in data:
                style = _style(s, i)
                ax_hist.hist(data[s], bins=bins, histtype="step", lw=1.5, color=style["color"], label=style["label"])
                ax_cdf.ecdf(data[s], color=style["color"], lw=1.5, label=style["label"])
        if col == "nadir_hz" and f_min is not None:
            for ax in (ax_hist, ax_cdf):
                ax.axvline(f_min, color="tab:red", ls="--", lw=1.0, label=f"f_min = {f_min:g} Hz")
        ax_hist.set(xlabel=label, ylabel="samples")
        ax_cdf.set(xlabel=label, ylabel="share of samples at or below", ylim=(0, 1.02))
    for ax in panels.ravel():
        ax.grid(True, alpha=0.3)
    panels[0][1].legend(loc="best", fontsize=8)
    fig.suptitle(plain_text("Monte Carlo over " + ", ".join(names)), fontsize=10)
    return fig


def montecarlo_section(rows: pd.DataFrame, info: SweepInfo, studies: list[str]):
    """The table and a figure per population (``sweep_montecarlo.png``; numbered when several)."""
    pops = [(names, part) for names, part in populations(rows, info) if not part.empty]
    if not pops:
        return [], []
    f_min = info.f_min_hz
    figs = []
    for i, (names, part) in enumerate(pops):
        if _ok(part).empty:
            continue
        file = f"{PREFIX}montecarlo.png" if len(pops) == 1 else f"{PREFIX}montecarlo_{i}.png"
        others = _varying(part, _axes(info, "values"))
        cap = (f"Monte Carlo over {', '.join(names)}: histogram and empirical CDF of the lowest nadir and of the "
               "cost, per study (ok samples)" + (f", pooled over {', '.join(others)}" if others else "")
               + ("; dashed red: f_min." if f_min is not None else "."))
        figs.append((file, cap, fig_montecarlo(part, studies, f_min, names)))
    return [montecarlo_table(pops, studies, f_min)], figs


# ----------------------------------------------------------------------------- largest load step


def step_rows(rows: pd.DataFrame, axis: str, info: SweepInfo) -> tuple[pd.DataFrame, list[str]]:
    """The rows of load-step ``axis``, every other axis of listed values varying there fixed at its first
    value (in the definition's order, among those tested); and the fixed values in words."""
    sub = rows.dropna(subset=[axis])
    fixed = []
    for a in _axes(info, "values"):
        name = a.name
        if name == axis or len(_values(sub, name)) < 2:
            continue
        present = set(_values(sub, name))
        first = next((float(v) for v in a.values if float(v) in present), min(present))
        sub = sub[sub[name] == first]
        fixed.append(f"{name} = {first:g}")
    return sub, fixed


def largest_step(rows: pd.DataFrame, axis: str, f_min: float) -> tuple[tuple | None, tuple | None]:
    """Of one study's rows: (value, nadir) of the largest tested step that, with every smaller one, has
    every row ok with nadir >= f_min (None if the smallest fails); and (value, nadir, why) of the
    first that does not (None if none fails).  The nadir of a step is its rows' lowest."""
    best = None
    for v, at in rows.groupby(axis):
        nadir = at["nadir_hz"].min()
        bad = at.loc[at["status"] != "ok", "status"]
        if len(bad) or not (at["nadir_hz"] >= f_min).all():
            return best, (v, nadir, f"status {bad.iloc[0]}" if len(bad) else "nadir below f_min")
        best = (v, nadir)
    return best, None


def _pct(v: float | None) -> float | None:
    return None if v is None else 100.0 * (v - 1.0)


def load_step_section(rows: pd.DataFrame, info: SweepInfo, studies: list[str]):
    """The largest-step table and figure, for the load-step axes (none without f_min)."""
    f_min = info.f_min_hz
    axes = [a.name for a in _axes(info, "values") if a.load_step]
    if f_min is None or not axes:
        return [], []
    out, notes, curves = [], [], []
    for axis in axes:
        sub, fixed = step_rows(rows, axis, info)
        if fixed:
            notes.append(f"{axis}: the other axes at their first value ({', '.join(fixed)}).")
        if (sub.groupby(["study", axis]).size() > 1).any():
            notes.append(f"{axis}: several rows per step (sampled axes): every one must pass, the nadir is the lowest.")
        for s in studies:
            part = sub[sub["study"] == s]
            if part.empty:
                continue
            best, fail = largest_step(part, axis, f_min)
            b, f = best or (None, None), fail or (None, None, None)
            out.append([axis, study_label(s), b[0], _pct(b[0]), b[1], f[0], _pct(f[0]), f[1], f[2]])
            curves.append((axis, s, part, best))
    if not out:
        return [], []
    cols = [Col("axis"), Col("study"), Col("largest step [scale]", ".4g", missing="none (the smallest fails)"),
            Col("largest step [%]", "+.1f"), Col("nadir there [Hz]", ".4f"),
            Col("first failing step [scale]", ".4g", missing="none failed"), Col("first failing step [%]", "+.1f"),
            Col("nadir there [Hz]", ".4f"), Col("fails by", missing="-")]
    note = (f"The largest tested step such that it and every smaller tested step of the study have status ok and "
            f"a nadir >= f_min = {f_min:g} Hz. A step is a load scale factor: 1.4 = +40 %. " + " ".join(notes))
    table = Table("load_step", "Largest load step within f_min", cols, out, note=note.strip())
    if all(_ok(part).empty for _, _, part, _ in curves):
        return [table], []
    cap = ("Lowest nadir against the load step per study (ok rows); dashed red: f_min; star: the largest step "
           "within f_min (with every smaller one).")
    return [table], [(f"{PREFIX}load_step.png", cap, fig_load_step(curves, axes, studies, f_min))]


def fig_load_step(curves, axes: list[str], studies: list[str], f_min: float):
    """Per load-step axis a panel: the nadir against the step per study, f_min, the largest step starred."""
    fig = new_figure(5.2 * len(axes), 4.4)
    panels = dict(zip(axes, fig.subplots(1, len(axes), squeeze=False).ravel()))
    for axis, s, part, best in curves:
        ax, style = panels[axis], _style(s, studies.index(s))
        nadir = _ok(part).groupby(axis)["nadir_hz"].min()
        ax.plot(nadir.index.to_numpy(dtype=float), nadir.to_numpy(), lw=1.5, ms=4, **style)
        if best is not None:
            ax.plot([best[0]], [best[1]], marker="*", ms=15, color=style["color"], ls="none", mec="black")
    for axis, ax in panels.items():
        ax.axhline(f_min, color="tab:red", ls="--", lw=1.0, label=f"f_min = {f_min:g} Hz")
        ax.set(xlabel=plain_text(f"{axis} (load scale factor)"), ylabel=NADIR)
        ax.secondary_xaxis("top", functions=(lambda v: 100.0 * (v - 1.0), lambda p: 1.0 + p / 100.0)).set_xlabel(
            "load step [%]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    return fig


# ----------------------------------------------------------------------------- failed scenarios


def failed_table(rows: pd.DataFrame, info: SweepInfo) -> Table:
    names = [a.name for a in info.axes]
    bad = rows[rows["status"] != "ok"]
    cols = [Col("scenario"), Col("study"), *(Col(n, ".6g") for n in names), Col("status"), Col("message")]
    out = [[r["scenario_id"], study_label(r["study"]), *(r[n] for n in names), r["status"], r["message"]]
           for _, r in bad.head(MAX_FAILED_ROWS).iterrows()]
    note = f"{len(bad)} rows not ok."
    if len(bad) > MAX_FAILED_ROWS:
        note += f" The first {MAX_FAILED_ROWS} are shown, {len(bad) - MAX_FAILED_ROWS} left out."
    return Table("failed", "Rows not ok", cols, out, note=note)


# ----------------------------------------------------------------------------- the page


def _intro(rows: pd.DataFrame, info: SweepInfo, studies: list[str]) -> str:
    return (f"Sweep {info.name} of the case workbook {info.workbook}: "
            f"{'?' if info.scenarios is None else info.scenarios} scenarios, {len(info.axes)} axes; studies "
            f"{'; '.join(study_label(s) for s in studies)}. {len(rows)} result rows, {len(_ok(rows))} ok.")


def build_page(rows: pd.DataFrame, info: SweepInfo) -> tuple[Page, dict[str, bytes]]:
    """The report :class:`~.render.Page` of a sweep's rows and its PNGs, writing nothing."""
    studies = _studies(rows, info)
    mc_tables, mc_figs = montecarlo_section(rows, info, studies)
    step_tables, step_figs = load_step_section(rows, info, studies)
    bad = rows[rows["status"] != "ok"]
    sections = [("Overview", [overview_table(rows, info, studies), status_table(rows, studies), axes_table(info)], []),
                ("Against each axis", [], axis_section(rows, info, studies)),
                ("Two axes", [], heatmap_section(rows, info, studies)),
                ("Monte Carlo", mc_tables, mc_figs),
                ("Largest load step", step_tables, step_figs),
                ("Failed scenarios", [failed_table(rows, info)] if len(bad) else [], [])]
    pngs = {name: figure_png(fig) for _, _, figs in sections for name, _, fig in figs}
    page = Page(f"mgdispatch sweep report: {info.name}", _intro(rows, info, studies),
                tuple(Section(head, tuple(tables), tuple(Figure(n, cap) for n, cap, _ in figs))
                      for head, tables, figs in sections),
                "mgdispatch sweep", ("report.md", "sweep.json", "rows/"))
    return page, pngs


def build_sweep_report(rows: pd.DataFrame, info: SweepInfo) -> tuple[str, dict[str, bytes], list[Table]]:
    """(html text, {png file name: bytes}, tables) without writing anything (used by write and by tests)."""
    page, pngs = build_page(rows, info)
    return page_html(page, pngs), pngs, [t for sec in page.shown for t in sec.tables]


def write_sweep_report(rows: pd.DataFrame, info: SweepInfo, folder: Path) -> Path:
    """Write folder/report.html, folder/report.md and folder/figures/<name>.png (each atomically; sweep_*.png
    files of an earlier report that this one has not are removed); return the report.html path."""
    page, pngs = build_page(rows, info)
    return write_page(Path(folder), page, pngs, PREFIX)[-1]
