"""The report of an ``mgdispatch mpc`` run folder (docs/mpc.md, "Report"): report.html (one
self-contained page, the markup of the main report), report.md and figures/mpc_*.png.

It reads the folder only (:mod:`mgdispatch.studies.mpc.output`): summary.json with its ``mpc``
block (:meth:`mgdispatch.studies.mpc.loop.MpcRun.summary`), the intervals' rows and the trajectories.
Shown, in order:

Run
    the workbook, window, set-point interval, the duration reached (an interrupted run says where it
    stopped, first thing on the page), the forecast model in words, the profile, the band.
Results
    the table "Whole run": per strategy cost, of it the batteries', energy, lowest nadir and when,
    highest frequency, time outside the band, largest RoCoF, failed solves; the MPC's cost against
    each baseline's.
Frequency, Set-points and loads, Batteries
    the figures (:data:`FIGURES`), each long series downsampled to about :data:`MAX_POINTS` points:
    frequency and loads by a min/max envelope (:func:`envelope`: no nadir or peak is lost), powers
    and states of charge by reading one fast step in :func:`stride`.
Solve times against the real-time budget
    median, 95th percentile, largest solve and the solves over the budget (dt_S) per solver (the
    baselines share one standard-OPF solve per interval), the run's real-time factor, and a figure.
Failed solves
    the intervals whose solve failed (the previous set-points held), with the message.

Generator and battery ids come from the user's workbook: the renderers escape them (HTML, Markdown,
``figures.plain_text`` in figures) and they never name a file.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..studies.mpc.loop import STRATEGIES
from ..studies.mpc.output import read_intervals, read_trajectories
from ..studies.mpc.summary import MpcSummary, SolveStats
from ..studies.run import RunSummary
from .figures import new_figure, short_title, plain_text, figure_png
from .render import Figure, Page, Section, is_number, page_html, page_markdown, write_page
from .tables import Col, Table
from .write import ReportError

#: Every figure file of the mpc report starts with this; only such files are removed as stale.
PREFIX = "mpc_"
#: About how many points a figure draws of a series (the envelope: twice as many buckets' extremes).
MAX_POINTS = 2000
MAX_FAILED_ROWS = 200
#: The most generators drawn in the set-point figure (one panel each; the rest are left out, said so).
MAX_GEN_PANELS = 12
MAX_NOTES = 20
#: The most generator or battery ids listed in the run table.
MAX_LISTED = 30
#: Colours as the main report's cases: Case 0 (dynamics-aware) green, Case 1 (AGC) orange, Case 2 purple.
COLORS = {"mpc": "tab:green", "opf_agc": "tab:orange", "opf_primary": "tab:purple"}
OTHER_COLORS = ("tab:blue", "tab:red", "tab:brown", "tab:cyan")
#: Nominal frequencies a run is matched to when summary.json does not say its own (:func:`nominal_hz`).
NOMINALS = (50.0, 60.0)
#: The least span of the frequency axis [Hz].
MIN_SPAN_HZ = 2e-3
SOLVE_HEAD = "Solve times against the real-time budget"
#: The figures in report order: file name -> the section it is shown in.
FIGURES = {
    f"{PREFIX}frequency.png": "Frequency",
    f"{PREFIX}setpoints.png": "Set-points and loads",
    f"{PREFIX}load.png": "Set-points and loads",
    f"{PREFIX}batteries.png": "Batteries",
    f"{PREFIX}solve_times.png": SOLVE_HEAD,
}


# ----------------------------------------------------------------------------- the folder


def read_summary(out: Path) -> RunSummary:
    """summary.json of a run folder (RunSummary.of_mpc_file: leniently, a field it lacks is None);
    ReportError when it is missing, unreadable or has no ``mpc`` block."""
    path = Path(out) / "summary.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ReportError(f"{out} is not an mgdispatch mpc run folder: no summary.json") from None
    except (OSError, ValueError) as exc:
        raise ReportError(f"cannot read {path}: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("mpc"), dict):
        raise ReportError(f"{path} has no mpc block: not an mgdispatch mpc run")
    return RunSummary.of_mpc_file(data)


def _or(v: Any, default: Any) -> Any:
    """``v``, or ``default`` when the file does not say (None)."""
    return default if v is None else v


def strategy_keys(mpc: MpcSummary) -> list[str]:
    """The run's strategies, in report order (those of :data:`STRATEGIES` first)."""
    have = list(mpc.strategies)
    return [k for k in STRATEGIES if k in have] + [k for k in have if k not in STRATEGIES]


def strategy_label(key: str, mpc: MpcSummary | None = None) -> str:
    st = mpc.strategies.get(key) if mpc is not None else None
    name = (st.name if st is not None else None) or STRATEGIES.get(key, "")
    return f"{key}: {name}" if name else key


def color(key: str, i: int = 0) -> str:
    return COLORS.get(key, OTHER_COLORS[i % len(OTHER_COLORS)])


def nominal_hz(summary: RunSummary, intervals: pd.DataFrame | None = None) -> tuple[float | None, bool]:
    """(the nominal frequency, whether it was assumed): ``case_info.f_nom_Hz`` or ``settings.f_nom_hz``
    of summary.json; else the one of :data:`NOMINALS` nearest the frequencies at the intervals' ends
    (assumed); None without either."""
    for v in (summary.case_info.get("f_nom_Hz"), summary.mpc.settings.f_nom_hz):
        if is_number(v):
            return float(v), False
    if intervals is not None and len(intervals) and "f_end_hz" in intervals:
        f = float(np.nanmedian(intervals["f_end_hz"].to_numpy(float)))
        if math.isfinite(f):
            return min(NOMINALS, key=lambda n: abs(n - f)), True
    return None, True


def _g(v: Any, unit: str = "") -> str:
    if not is_number(v):
        return "-" if v is None else str(v)
    return f"{float(v):g}{unit}"


def forecast_words(fc: dict) -> str:
    """The forecast model (``settings.forecast``) in words."""
    kind = str(fc.get("kind", "?"))
    if kind == "perfect":
        return "perfect: the controller sees the true loads"
    if kind == "persistence":
        return "persistence: the load measured at each decision held over the window"
    if kind == "noise":
        return (f"noise: the true loads lagged by {_g(fc.get('delay_s'), ' s')} and scaled per load by "
                f"1 + bias + sigma e (bias {_g(fc.get('bias'))}, sigma {_g(fc.get('sigma'))}, e standard normal, "
                f"one draw per load and set-point interval; seed {_g(fc.get('seed'))})")
    if kind == "profile":
        return f"a second profile: {fc.get('profile', '?')}"
    return kind


def stopped_text(mpc: MpcSummary) -> str | None:
    """What an unfinished run says first (None for a complete one)."""
    status = mpc.status
    if status == "complete":
        return None
    where = f"t = {_g(mpc.stopped_at_s)} s of {_g(mpc.settings.duration_s)} s"
    if status == "interrupted":
        return (f"Interrupted at {where} ({_or(mpc.intervals, '?')} of {_or(mpc.intervals_planned, '?')} "
                "intervals): every table and figure covers the part simulated.")
    return (f"Stopped at {where} with status {status}: the run ended before its duration (an error?); every "
            "table and figure covers the part simulated.")


def intro_text(summary: RunSummary) -> str:
    mpc = summary.mpc
    s = mpc.settings
    fc = s.forecast
    workbook = Path(str(_or(summary.workbook, "?"))).name
    keys = strategy_keys(mpc)
    against = [k for k in keys if k != "mpc"]
    text = (f"Workbook {workbook}: the dynamics-aware OPF as a receding-horizon controller, re-solved every "
            f"{_g(s.dt_S)} s over a {_g(s.window_s)} s window from the measured state, in closed loop "
            "with the nonlinear simulator as the plant")
    text += (f", against {' and '.join(strategy_label(k, mpc) for k in against)}." if against
             else " (no baselines).")
    reached = f"{_g(mpc.simulated_s)} s of {_g(s.duration_s)} s simulated"
    text += (f" {reached}." if mpc.status == "complete"
             else f" {reached}: {_or(mpc.status, '?')} at t = {_g(mpc.stopped_at_s)} s.")
    text += f" Forecast: {forecast_words(fc)}. Loads (the truth): {_or(s.profile, '?')}."
    f_nom, assumed = nominal_hz(summary)
    band = f"±{_g(s.f_band_mhz)} mHz"
    text += f" Band: {band} around {_g(f_nom)} Hz." if f_nom is not None and not assumed else f" Band: {band}."
    return text


# ----------------------------------------------------------------------------- tables


def _listed(names: list[str]) -> str:
    shown = ", ".join(names[:MAX_LISTED])
    return shown + (f", ... ({len(names)} in all)" if len(names) > MAX_LISTED else "")


def run_table(summary: RunSummary, intervals: pd.DataFrame, ids: dict[str, list[str]] | None = None) -> Table:
    """The run's settings and what it reached; ``ids``: the generators and batteries of its trajectories."""
    mpc = summary.mpc
    s = mpc.settings
    dt_S = s.dt_S
    window = s.window_s
    per = f" ({window / dt_S:g} set-point intervals)" if is_number(window) and is_number(dt_S) and dt_S else ""
    f_nom, assumed = nominal_hz(summary, intervals)
    band = f"±{_g(s.f_band_mhz)} mHz"
    if f_nom is not None:
        band += f" around {f_nom:g} Hz" + (" (nominal assumed: summary.json does not give it)" if assumed else "")
    status = str(_or(mpc.status, "?"))
    if status != "complete":
        status += f" at t = {_g(mpc.stopped_at_s)} s"
    keys = strategy_keys(mpc)
    items: list[list[Any]] = [
        ["workbook", str(_or(summary.workbook, ""))], ["mgdispatch of the run", str(_or(summary.version, "?"))],
        ["status", status],
        ["simulated", f"{_g(mpc.simulated_s)} s of {_g(s.duration_s)} s "
                      f"({_or(mpc.intervals, '?')} of {_or(mpc.intervals_planned, '?')} intervals)"],
        ["window", f"{_g(window)} s{per}"], ["set-point interval dt_S", _g(dt_S, " s")],
        ["fast step dt_D", _g(s.dt_D, " s")], *([["LP engine", str(s.engine)]] if s.engine is not None else []),
        ["forecast", forecast_words(s.forecast)],
        ["profile (the true loads)", str(_or(s.profile, "?"))], ["frequency band", band],
        ["strategies", "; ".join(strategy_label(k, mpc) for k in keys) or "none"]]
    for what in ("generators", "batteries"):
        if ids and ids.get(what):
            items.append([what, _listed(ids[what])])
    if len(intervals):
        counts = intervals.groupby("strategy", sort=False).size()
        items.append(["intervals in the dataset", ", ".join(f"{k} {int(counts.get(k, 0))}" for k in keys)
                      or ", ".join(f"{k} {n}" for k, n in counts.items())])
    else:
        items.append(["intervals in the dataset", "none"])
    rebuilds = pd.Series([str(r) for r in mpc.rebuilds], dtype=object).value_counts(sort=False)
    items.append(["LP rebuilds", "; ".join(r if n == 1 else f"{r} (x{n})" for r, n in rebuilds.items()) or "none"])
    notes = list(mpc.notes)
    items += [["note", n] for n in notes[:MAX_NOTES]]
    note = f"{len(notes) - MAX_NOTES} more notes in summary.json." if len(notes) > MAX_NOTES else ""
    return Table("run", "Settings and progress", [Col("item"), Col("value")], items, note=note)


def _band_label(mpc: MpcSummary) -> str:
    return f"time outside ±{_g(mpc.settings.f_band_mhz)} mHz [s]"


def whole_run_table(mpc: MpcSummary) -> Table:
    cols = [Col("strategy"), Col("cost [$]", ".4f"), Col("of it batteries [$]", ".4f"), Col("energy [MWh]", ".4f"),
            Col("load energy [MWh]", ".4f"), Col("lowest nadir [Hz]", ".4f"), Col("at t [s]", ".3f"),
            Col("highest frequency [Hz]", ".4f"), Col(_band_label(mpc), ".3f"),
            Col("largest |RoCoF| [Hz/s]", ".4f"), Col("failed solves", ".0f")]
    rows = []
    for k in strategy_keys(mpc):
        s = mpc.strategies[k]
        rows.append([strategy_label(k, mpc), s.cost_usd, s.storage_cost_usd, s.energy_MWh, s.load_energy_MWh,
                     s.nadir_hz, s.nadir_t_s, s.peak_hz, s.time_outside_band_s, s.rocof_max_hz_s, s.failed_solves])
    note = ("Cost: the quadratic cost of the simulated P_m plus the batteries' throughput cost, summed over the "
            "intervals; energy: the generators' mechanical energy; load energy: the true loads'. Nadir, highest "
            "frequency and RoCoF: over every machine and the whole run (the simulator's own steps).")
    return Table("whole_run", "Whole run", cols, rows, note=note)


def savings_table(mpc: MpcSummary) -> Table | None:
    """The MPC's cost against each baseline's (None without the MPC or a baseline)."""
    st = mpc.strategies
    if "mpc" not in st:
        return None
    ours = st["mpc"].cost_usd
    rows = []
    for k in strategy_keys(mpc):
        if k == "mpc":
            continue
        theirs = st[k].cost_usd
        diff = ours - theirs if is_number(ours) and is_number(theirs) else None
        pct = 100.0 * diff / theirs if diff is not None and theirs else None
        rows.append([strategy_label(k, mpc), theirs, ours, diff, pct])
    if not rows:
        return None
    cols = [Col("baseline"), Col("baseline cost [$]", ".4f"), Col("MPC cost [$]", ".4f"),
            Col("MPC minus baseline [$]", "+.4f"), Col("MPC minus baseline [%]", "+.3f")]
    return Table("mpc_vs_baselines", "The MPC against the baselines", cols, rows,
                 note="Negative: the MPC is cheaper. Per cent of the baseline's cost.")


def _solver_rows(mpc: MpcSummary) -> list[tuple[str, str, SolveStats]]:
    """(solver, strategies, solve_s block): the MPC's dynamics-aware LP; the baselines' standard OPF once
    when they share their solves (identical blocks), else once per baseline."""
    st = mpc.strategies
    out = []
    if "mpc" in st:
        out.append(("dynamics-aware OPF over the window", "mpc", st["mpc"].solve_s))
    base = [k for k in strategy_keys(mpc) if k != "mpc"]
    blocks = [st[k].solve_s for k in base]
    if base and all(b == blocks[0] for b in blocks):
        out.append(("standard OPF (one solve per interval, shared)", ", ".join(base), blocks[0]))
    else:
        out += [("standard OPF", k, b) for k, b in zip(base, blocks)]
    return out


def solve_table(mpc: MpcSummary) -> Table:
    budget = mpc.real_time.budget_s
    cols = [Col("solver"), Col("strategies"), Col("median [s]", ".4f"), Col("p95 [s]", ".4f"), Col("max [s]", ".4f"),
            Col("solves", ".0f"), Col(f"over the budget ({_g(budget)} s)", ".0f"), Col("over the budget [%]", ".2f")]
    rows = []
    for solver, keys, b in _solver_rows(mpc):
        n, over = b.n, b.over_budget
        share = 100.0 * over / n if is_number(n) and n and is_number(over) else None
        rows.append([solver, keys, b.median, b.p95, b.max, n, over, share])
    note = (f"Budget: the set-point interval dt_S = {_g(budget)} s (a decision has to be ready before its interval "
            "starts). p95: the 95th percentile, nearest rank. The baselines (primary control, and primary control "
            "with the AGC) re-dispatch from the same standard OPF: one solve per interval serves both. Interval 0's "
            "decision (the steady state at t0) is counted.")
    return Table("solve_times", "Solve times", cols, rows, note=note)


def real_time_table(mpc: MpcSummary) -> Table:
    rt = mpc.real_time
    cols = [Col("budget dt_S [s]", ".4g"), Col("simulated [s]", ".6g"), Col("wall [s]", ".3f"),
            Col("real-time factor [-]", ".4f")]
    rows = [[rt.budget_s, mpc.simulated_s, rt.wall_s, rt.real_time_factor]]
    return Table("real_time", "Real time", cols, rows,
                 note="Real-time factor: simulated seconds per wall second of the whole loop (every strategy's "
                      "solves and simulations, in one process); above 1 the loop runs faster than real time.")


def failed_table(intervals: pd.DataFrame, mpc: MpcSummary) -> Table | None:
    if not len(intervals) or "status" not in intervals:
        return None
    bad = intervals[intervals["status"] != "ok"]
    if not len(bad):
        return None
    cols = [Col("strategy"), Col("interval", ".0f"), Col("t [s]", ".4g"), Col("solve [s]", ".4f"), Col("message")]
    rows = [[strategy_label(str(r["strategy"]), mpc), r["interval"], r["t_s"], r.get("solve_s"), str(r["message"])]
            for _, r in bad.head(MAX_FAILED_ROWS).iterrows()]
    note = (f"{len(bad)} interval{'' if len(bad) == 1 else 's'} whose solve failed: the previous set-points were "
            "held over them (a failed shared solve of the baselines is listed once per baseline).")
    if len(bad) > MAX_FAILED_ROWS:
        note += f" The first {MAX_FAILED_ROWS} are shown, {len(bad) - MAX_FAILED_ROWS} left out."
    return Table("failed", "Failed solves", cols, rows, note=note)


# ----------------------------------------------------------------------------- downsampling


def envelope(t: np.ndarray, y: np.ndarray, buckets: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` cut to at most ``2 buckets + 2`` points: per bucket of consecutive samples its lowest
    and its highest (at their own instants, in time order), and the first and last sample.  A line
    through them looks like the whole series at the figure's resolution, and its minimum and maximum
    are the series' own, at the same instants (a single-sample dip is kept).  NaN samples are skipped
    (a bucket of NaN only gives NaN: a gap).  A series of up to ``2 buckets`` points is returned whole."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    n = len(y)
    if n <= 2 * max(int(buckets), 1):
        return t, y
    k = -(-n // int(buckets))  # samples per bucket
    m = -(-n // k)
    yy = np.concatenate([y, np.full(m * k - n, np.nan)]).reshape(m, k)
    nan = np.isnan(yy)
    lo = np.argmin(np.where(nan, np.inf, yy), axis=1)
    hi = np.argmax(np.where(nan, -np.inf, yy), axis=1)
    base = np.arange(m) * k
    idx = np.concatenate([[0], np.minimum(base + lo, n - 1), np.minimum(base + hi, n - 1), [n - 1]])
    idx = np.unique(idx)
    return t[idx], y[idx]


def stride(steps: int, points: int = MAX_POINTS) -> int:
    """Every how many rows a series of ``steps`` rows is read to draw about ``points``."""
    return max(1, math.ceil(steps / max(points, 1)))


def _time_axis(t_end: float) -> tuple[float, str]:
    """(divisor, axis label) of the time axis: seconds, minutes past 2 h... hours past 10 h."""
    if t_end > 10 * 3600:
        return 3600.0, "time t [h]"
    if t_end > 2 * 3600:
        return 60.0, "time t [min]"
    return 1.0, "time t [s]"


def _gen_ids(columns, prefix: str) -> list[str]:
    """The ids in columns ``<prefix>[<id>]``, in column order (the id is everything between the first
    ``[`` and the last ``]``: brackets inside an id stay)."""
    head = prefix + "["
    return [c[len(head):-1] for c in columns if isinstance(c, str) and c.startswith(head) and c.endswith("]")]


def _sorted(df: pd.DataFrame) -> pd.DataFrame:
    return df.sort_values("t", kind="stable").reset_index(drop=True) if len(df) else df


def frequency_series(out: Path, keys: list[str], points: int = MAX_POINTS) -> dict[str, dict[str, np.ndarray]]:
    """Per strategy the lowest machine frequency and the COI frequency over time, each as its
    :func:`envelope` (read one strategy at a time, every row, three columns)."""
    series = {}
    for k in keys:
        df = _sorted(read_trajectories(out, strategy=k, columns=["t", "f_min_hz", "f_coi_hz"]))
        if not len(df):
            continue
        t = df["t"].to_numpy(float)
        t_min, f_min = envelope(t, df["f_min_hz"].to_numpy(float), points)
        t_coi, f_coi = envelope(t, df["f_coi_hz"].to_numpy(float), points)
        series[k] = {"t_min": t_min, "f_min": f_min, "t_coi": t_coi, "f_coi": f_coi}
    return series


def load_series(out: Path, keys: list[str], points: int = MAX_POINTS) -> dict[str, Any]:
    """The true total load (the first strategy's rows: the same truth for all) and the forecasts of it
    with their error (forecast - truth), each as its :func:`envelope`; strategies whose forecasts are
    the same (the baselines': the load measured at each interval's start) share one entry, keyed by
    their names joined with ", "; ``thinned``: whether the series were downsampled."""
    out_series: dict[str, Any] = {"forecast": {}, "error": {}, "thinned": False}
    seen: list[tuple[str, np.ndarray]] = []
    for k in keys:
        df = _sorted(read_trajectories(out, strategy=k, columns=["t", "P_load_MW", "P_forecast_MW"]))
        if not len(df):
            continue
        t = df["t"].to_numpy(float)
        truth, fc = df["P_load_MW"].to_numpy(float), df["P_forecast_MW"].to_numpy(float)
        if "truth" not in out_series:
            out_series["truth"] = envelope(t, truth, points)
            out_series["thinned"] = len(out_series["truth"][0]) < len(t)
        same = next((j for j, (_, other) in enumerate(seen) if other.shape == fc.shape and np.array_equal(other, fc)),
                    None)
        if same is not None:
            old = seen[same][0]
            new = f"{old}, {k}"
            seen[same] = (new, seen[same][1])
            for part in ("forecast", "error"):
                out_series[part] = {new if key == old else key: v for key, v in out_series[part].items()}
            continue
        seen.append((k, fc))
        out_series["forecast"][k] = envelope(t, fc, points)
        out_series["error"][k] = envelope(t, fc - truth, points)
    return out_series


# ----------------------------------------------------------------------------- figures


def _band(ax, f_nom: float | None, band_hz: float | None) -> None:
    if f_nom is None:
        return
    if band_hz:
        ax.axhspan(f_nom - band_hz, f_nom + band_hz, color="tab:blue", alpha=0.08, lw=0)
        for y in (f_nom - band_hz, f_nom + band_hz):
            ax.axhline(y, color="tab:blue", lw=0.7, ls="--", alpha=0.6)
    ax.axhline(f_nom, color="0.4", lw=0.8, ls=":")


def frequency_limits(lo: float, hi: float, f_nom: float | None, band: float | None) -> tuple[float, float, bool]:
    """The frequency axis [Hz] of data from ``lo`` to ``hi``: with the band's edges (f_nom -+ ``band``)
    when the data reaches a quarter of the band or more, else the data alone (no less than
    :data:`MIN_SPAN_HZ`: steady noise is not blown up); and whether the band is off the axis."""
    off_scale = False
    if f_nom is not None and band:
        if max(abs(lo - f_nom), abs(hi - f_nom)) >= 0.25 * band:
            lo, hi = min(lo, f_nom - band), max(hi, f_nom + band)
        else:
            off_scale = True
    if hi - lo < MIN_SPAN_HZ:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - MIN_SPAN_HZ / 2, mid + MIN_SPAN_HZ / 2
    pad = 0.08 * (hi - lo)
    return lo - pad, hi + pad, off_scale


def fig_frequency(series: dict, mpc: MpcSummary, f_nom: float | None):
    """One panel per strategy (shared axes): the lowest machine frequency and, thinner, the COI's;
    the band shaded (when in view: :func:`frequency_limits`); the run's nadir (summary.json) marked."""
    keys = [k for k in strategy_keys(mpc) if k in series] + [k for k in series if k not in mpc.strategies]
    band_mhz = mpc.settings.f_band_mhz
    band = float(band_mhz) * 1e-3 if is_number(band_mhz) else None
    t_end = max(float(np.nanmax(s["t_min"])) for s in series.values())
    div, xlabel = _time_axis(t_end)
    nadirs = {k: mpc.strategies[k] for k in keys if k in mpc.strategies}
    nadirs = {k: (float(v.nadir_t_s), float(v.nadir_hz)) for k, v in nadirs.items()
              if is_number(v.nadir_hz) and is_number(v.nadir_t_s)}
    lo = min([float(np.nanmin(s["f_min"])) for s in series.values()] + [f for _, f in nadirs.values()])
    hi = max(max(float(np.nanmax(s["f_min"])), float(np.nanmax(s["f_coi"]))) for s in series.values())
    lo, hi, off_scale = frequency_limits(lo, hi, f_nom, band)
    fig = new_figure(10, 2.5 * len(keys) + 0.9)
    axes = fig.subplots(len(keys), 1, sharex=True, sharey=True, squeeze=False).ravel()
    for i, (ax, k) in enumerate(zip(axes, keys)):
        s = series[k]
        _band(ax, f_nom, None if off_scale else band)
        ax.plot(s["t_min"] / div, s["f_min"], color=color(k, i), lw=1.1, label="lowest machine frequency")
        ax.plot(s["t_coi"] / div, s["f_coi"], color="black", lw=0.5, alpha=0.7, label="centre of inertia")
        if k in nadirs:
            t, f = nadirs[k]
            ax.plot([t / div], [f], marker="v", ms=7, color="tab:red", ls="none",
                    label=f"nadir {f:.4f} Hz at t = {t:.2f} s")
        if off_scale:
            ax.text(0.01, 0.96, f"band ±{band_mhz:g} mHz: beyond this axis", transform=ax.transAxes, fontsize=7,
                    va="top", color="tab:blue")
        ax.set_title(plain_text(strategy_label(k, mpc)), fontsize=9)
        ax.set_ylabel("frequency [Hz]", fontsize=9)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right", fontsize=7, ncols=3)
    axes[0].set_ylim(lo, hi)
    axes[-1].set_xlabel(xlabel)
    axes[-1].set_xlim(0.0, t_end / div)
    fig.suptitle("Frequency per strategy (closed loop)", fontsize=10)
    return fig


def power_frame(out: Path, strategy: str, steps: int, points: int = MAX_POINTS) -> pd.DataFrame:
    """A strategy's trajectory rows, every :func:`stride`-th (all columns: P_m, P_r, P_b, SoC, loads)."""
    return _sorted(read_trajectories(out, strategy=strategy, every=stride(steps, points)))


def fig_setpoints(df: pd.DataFrame, mpc: MpcSummary):
    """The MPC's P_m per generator (one panel each) with its set-points P_r as steps [MW]."""
    gens = _gen_ids(df.columns, "P_m")
    shown = gens[:MAX_GEN_PANELS]
    t = df["t"].to_numpy(float)
    div, xlabel = _time_axis(float(t.max()))
    ncols = 2 if len(shown) > 1 else 1
    nrows = math.ceil(len(shown) / ncols)
    fig = new_figure(10, 2.6 * nrows + 0.8)
    axes = fig.subplots(nrows, ncols, sharex=True, squeeze=False).ravel()
    for j, g in enumerate(shown):
        ax = axes[j]
        ax.plot(t / div, df[f"P_m[{g}]"].to_numpy(float), color=color("mpc"), lw=1.3, label="P_m (plant)")
        if f"P_r[{g}]" in df:
            ax.step(t / div, df[f"P_r[{g}]"].to_numpy(float), where="post", color="black", ls="--", lw=1.0,
                    label="set-point P_r")
        ax.set_title(plain_text(f"({j + 1}) generator {short_title(g)}"), fontsize=9)
        ax.set_ylabel("power [MW]", fontsize=9)
        ax.grid(True, alpha=0.3)
    for ax in axes[len(shown):]:
        ax.set_visible(False)
    for j, ax in enumerate(axes[:len(shown)]):
        if j + ncols >= len(shown):
            ax.set_xlabel(xlabel, fontsize=9)
            ax.xaxis.set_tick_params(labelbottom=True)
    axes[0].legend(loc="best", fontsize=8)
    more = f" (the first {len(shown)} of {len(gens)} generators)" if len(gens) > len(shown) else ""
    fig.suptitle(plain_text(f"MPC: mechanical power and set-points per generator{more}"), fontsize=10)
    return fig


def fig_load(series: dict, mpc: MpcSummary):
    """(a) the true total load and each strategy's forecast of it; (b) the forecast error [MW]."""
    fig = new_figure(10, 5.6)
    ax_p, ax_e = fig.subplots(2, 1, sharex=True)
    t_true, p_true = series["truth"]
    div, xlabel = _time_axis(float(np.nanmax(t_true)))
    ax_p.plot(t_true / div, p_true, color="black", lw=1.6, label="true load (plant)")
    # dashes only where every sample is drawn: on an envelope's zigzag they would be noise
    dashes = {"mpc": dict(ls="--", lw=1.2), "opf_agc": dict(ls=":", lw=1.4), "opf_primary": dict(ls="-.", lw=1.0)}
    for i, (k, (t, p)) in enumerate(series["forecast"].items()):
        first = k.split(", ")[0]
        style = dict(lw=0.8, alpha=0.85) if series.get("thinned") else dashes.get(first, dict(lw=1.0))
        label = "MPC's forecast" if k == "mpc" else f"{k}: load measured at each interval's start, held"
        ax_p.plot(t / div, p, color=color(first, i), label=plain_text(label), **style)
        te, e = series["error"][k]
        ax_e.plot(te / div, e, color=color(first, i), label=plain_text(k), **style)
    ax_e.axhline(0.0, color="0.4", lw=0.8)
    ax_p.set(ylabel="total load [MW]", title="(a) the true load and what each controller assumed")
    ax_e.set(ylabel="forecast - truth [MW]", xlabel=xlabel, title="(b) forecast error",
             xlim=(0.0, float(np.nanmax(t_true)) / div))
    for ax in (ax_p, ax_e):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    return fig


def fig_solve_times(intervals: pd.DataFrame, mpc: MpcSummary):
    """(a) each interval's solve time against its start, per solver, the budget dashed red, failed solves
    crossed; (b) the empirical CDF of the solve times with the budget."""
    budget = mpc.real_time.budget_s
    fig = new_figure(10, 4.0)
    ax_t, ax_c = fig.subplots(1, 2, width_ratios=(1.6, 1.0))
    t_end = float(intervals["t_s"].max())
    div, xlabel = _time_axis(t_end)
    positive, crossed = True, False
    for i, (solver, keys, _) in enumerate(_solver_rows(mpc)):
        first = keys.split(", ")[0]
        rows = intervals[intervals["strategy"] == first].sort_values("t_s")
        if not len(rows):
            continue
        x, y = rows["t_s"].to_numpy(float) / div, rows["solve_s"].to_numpy(float)
        positive &= bool(np.all(y > 0))
        label = plain_text(f"{keys}: {solver}")
        c = color(first, i)
        ax_t.plot(x, y, marker=".", ms=3, lw=0.6, color=c, label=label)
        bad = (rows["status"] != "ok").to_numpy()
        if bad.any():
            ax_t.plot(x[bad], y[bad], marker="x", ms=7, color="tab:red", ls="none",
                      label=None if crossed else "failed solve")
            crossed = True
        ax_c.ecdf(y, color=c, lw=1.5, label=label)
    if is_number(budget):
        ax_t.axhline(budget, color="tab:red", ls="--", lw=1.2, label=f"budget dt_S = {budget:g} s")
        ax_c.axvline(budget, color="tab:red", ls="--", lw=1.2)
    if positive:
        ax_t.set_yscale("log")
        ax_c.set_xscale("log")
    ax_t.set(xlabel=xlabel, ylabel="solve time [s]", title="(a) per interval")
    ax_c.set(xlabel="solve time [s]", ylabel="share of solves at or below", title="(b) empirical CDF", ylim=(0, 1.02))
    for ax in (ax_t, ax_c):
        ax.grid(True, alpha=0.3, which="both")
    ax_t.legend(loc="best", fontsize=7)
    return fig


def fig_batteries(frames: dict[str, pd.DataFrame], mpc: MpcSummary):
    """(a) each battery's injection P_b [MW] under each strategy (the MPC solid), (b) its state of charge."""
    fig = new_figure(10, 5.8)
    ax_p, ax_s = fig.subplots(2, 1, sharex=True)
    styles = {"mpc": dict(ls="-", lw=1.4), "opf_agc": dict(ls=":", lw=1.2), "opf_primary": dict(ls="-.", lw=1.0)}
    t_end = 0.0
    for k, df in frames.items():
        t = df["t"].to_numpy(float)
        t_end = max(t_end, float(t.max()))
    div, xlabel = _time_axis(t_end)
    palette = ("tab:blue", "tab:red", "tab:brown", "tab:cyan", "tab:olive", "tab:pink", "tab:gray")
    for k, df in frames.items():
        t = df["t"].to_numpy(float) / div
        for j, b in enumerate(_gen_ids(df.columns, "P_b")):
            c, st = palette[j % len(palette)], styles.get(k, dict(lw=1.0))
            ax_p.plot(t, df[f"P_b[{b}]"].to_numpy(float), color=c, label=plain_text(f"{short_title(b)}, {k}"), **st)
            if f"SoC[{b}]" in df:
                ax_s.plot(t, df[f"SoC[{b}]"].to_numpy(float), color=c, label=plain_text(f"{short_title(b)}, {k}"), **st)
    ax_p.axhline(0.0, color="0.4", lw=0.8)
    ax_p.set(ylabel="injection P_b [MW]", title="(a) battery injection (positive: discharging into the grid)")
    ax_s.set(ylabel="state of charge [-]", xlabel=xlabel, title="(b) state of charge", xlim=(0.0, t_end / div))
    for ax in (ax_p, ax_s):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7, ncols=2)
    return fig


def _every(k: int) -> str:
    return "every fast step drawn" if k <= 1 else f"one fast step in {k} drawn"


def _steps(mpc: MpcSummary) -> int:
    dt_D, sim = mpc.settings.dt_D, mpc.simulated_s
    return int(round(sim / dt_D)) if is_number(dt_D) and dt_D and is_number(sim) else 0


def build_figures(out: Path, summary: RunSummary, intervals: pd.DataFrame,
                  points: int = MAX_POINTS) -> tuple[list[tuple[str, str, str, Any]], dict[str, list[str]]]:
    """(file name, section, caption, Figure) of every figure the folder has data for, in report order;
    and the generator and battery ids of the trajectories (``{"generators": [...], "batteries": [...]}``)."""
    mpc = summary.mpc
    keys = strategy_keys(mpc)
    figs: list[tuple[str, str, str, Any]] = []
    ids: dict[str, list[str]] = {"generators": [], "batteries": []}
    series = frequency_series(out, keys, points)
    if not series:
        return figs, ids
    f_nom, assumed = nominal_hz(summary, intervals)
    band = _g(mpc.settings.f_band_mhz)
    cap = ("Frequency per strategy, one panel each: the lowest frequency of any machine (coloured) and the "
           "centre-of-inertia frequency (thin black) [Hz]; shaded between dashed lines: the band "
           f"±{band} mHz around {_g(f_nom)} Hz{' (nominal assumed)' if assumed else ''} (off the axis when the "
           "frequency stays within a quarter of it: the axis then fits the frequency); red triangle: the run's "
           "nadir (summary.json; the simulator's own steps, so it may lie below the line on the fast grid). "
           "Long runs are drawn as the minimum and maximum per pixel column, so no dip is lost.")
    figs.append((f"{PREFIX}frequency.png", FIGURES[f"{PREFIX}frequency.png"], cap, fig_frequency(series, mpc, f_nom)))
    steps = _steps(mpc)
    main = "mpc" if "mpc" in series else next(iter(series))
    df = power_frame(out, main, steps, points)
    ids = {"generators": _gen_ids(df.columns, "P_m"), "batteries": _gen_ids(df.columns, "P_b")}
    if len(df) and _gen_ids(df.columns, "P_m"):
        n_gen = len(_gen_ids(df.columns, "P_m"))
        more = f" The first {MAX_GEN_PANELS} of {n_gen} generators." if n_gen > MAX_GEN_PANELS else ""
        cap = (f"{strategy_label(main, mpc)}: per generator the plant's mechanical power P_m (solid) and the "
               f"set-point P_r the controller applied (dashed steps) [MW]; {_every(stride(steps, points))}.{more}")
        figs.append((f"{PREFIX}setpoints.png", FIGURES[f"{PREFIX}setpoints.png"], cap, fig_setpoints(df, mpc)))
    loads = load_series(out, keys, points)
    if "truth" in loads:
        cap = ("(a) The true total load the plant saw (black) and what each controller assumed for it [MW]: the "
               "MPC's window forecast over the interval it applied (made at the interval's start, whose load it "
               "measures), the baselines' the load measured at the interval's start, held (one line for strategies "
               "that assumed the same); (b) the forecast error, assumed minus true [MW].")
        figs.append((f"{PREFIX}load.png", FIGURES[f"{PREFIX}load.png"], cap, fig_load(loads, mpc)))
    if len(df) and _gen_ids(df.columns, "P_b"):
        frames = {main: df}
        for k in keys:
            if k != main:
                other = power_frame(out, k, steps, points)
                if len(other):
                    frames[k] = other
        cap = ("Batteries, every strategy: (a) each battery's injection P_b [MW] and (b) its state of charge [-]; "
               "the MPC solid (it dispatches the batteries), the baselines dotted and dash-dotted (set-point 0: droop "
               f"and virtual inertia only); {_every(stride(steps, points))}.")
        figs.append((f"{PREFIX}batteries.png", FIGURES[f"{PREFIX}batteries.png"], cap, fig_batteries(frames, mpc)))
    if len(intervals) and "solve_s" in intervals:
        cap = ("Solve time of each interval's decision [s] against the interval's start: (a) per interval, with the "
               "real-time budget dt_S (dashed red) and failed solves (red crosses); (b) the empirical CDF. The "
               "baselines share one standard-OPF solve per interval, drawn once.")
        figs.append((f"{PREFIX}solve_times.png", FIGURES[f"{PREFIX}solve_times.png"], cap,
                     fig_solve_times(intervals, mpc)))
    return figs, ids


# ----------------------------------------------------------------------------- rendering


def _sections(summary: RunSummary, intervals: pd.DataFrame, figs, ids=None) -> tuple[Section, ...]:
    mpc = summary.mpc
    by: dict[str, list[Figure]] = {}
    for name, head, cap, _ in figs:
        by.setdefault(head, []).append(Figure(name, cap))
    whole = [whole_run_table(mpc)] + [t for t in [savings_table(mpc)] if t is not None]
    failed = failed_table(intervals, mpc)
    heads = ("Frequency", "Set-points and loads", "Batteries")
    return (Section("Run", (run_table(summary, intervals, ids),)), Section("Results", tuple(whole)),
            *(Section(h, (), tuple(by.get(h, ()))) for h in heads),
            Section(SOLVE_HEAD, (solve_table(mpc), real_time_table(mpc)), tuple(by.get(SOLVE_HEAD, ()))),
            Section("Failed solves", (failed,) if failed is not None else ()))


def _title(summary: RunSummary, case_title: str | None) -> str:
    return f"mgdispatch MPC report: {case_title or Path(str(_or(summary.workbook, ''))).name}"


def build_page(out: Path, case_title: str | None = None, points: int = MAX_POINTS) -> tuple[Page, dict[str, bytes]]:
    """The report :class:`~.render.Page` of run folder ``out`` and its PNGs, writing nothing."""
    out = Path(out)
    summary = read_summary(out)
    intervals = read_intervals(out)
    figs, ids = build_figures(out, summary, intervals, points)
    pngs = {name: figure_png(fig) for name, _, _, fig in figs}
    page = Page(_title(summary, case_title), intro_text(summary), _sections(summary, intervals, figs, ids),
                "mgdispatch mpc", ("report.md", "summary.json", "intervals/", "trajectories/"),
                banner=stopped_text(summary.mpc))
    return page, pngs


def build_mpc_report(out: Path, case_title: str | None = None,
                     points: int = MAX_POINTS) -> tuple[str, str, dict[str, bytes]]:
    """(report.html text, report.md text, {png file name: bytes}) of run folder ``out``, writing nothing."""
    page, pngs = build_page(out, case_title, points)
    return page_html(page, pngs), page_markdown(page), pngs


def write_mpc_report(out: Path, case_title: str | None = None) -> Path:
    """Write out/report.html, out/report.md and out/figures/mpc_*.png (each atomically; mpc_*.png files of an
    earlier report that this one has not are removed); return the report.html path."""
    page, pngs = build_page(out, case_title)
    return write_page(Path(out), page, pngs, PREFIX)[-1]
