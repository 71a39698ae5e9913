"""The report of an ``mgdispatch mpc`` run folder (mgdispatch.report.mpc_report) from a synthetic
folder written with the run's own writer (MpcWriter): every table number against the summary or
the interval rows it comes from, an interrupted run said first, escaping of workbook ids and solver
messages (HTML, Markdown, figures), the frequency envelope keeping a single-sample dip, a run
without baselines, the files written, and the page in a real headless browser."""
from __future__ import annotations

import html
import re

import numpy as np
import pandas as pd
import pytest

from mgdispatch.report import mpc_report as mr
from mgdispatch.report.write import ReportError
from mgdispatch.studies.mpc.loop import STRATEGIES, solve_stats
from mgdispatch.studies.mpc.summary import MpcSummary
from mgdispatch.studies.mpc.output import MpcWriter, read_intervals
from test_write import CSP, PNG_MAGIC, find_browser, html_tables, md_tables, probe_in_browser, shown

DT_D, DT_S, PER, N = 0.05, 2.5, 50, 40  # 40 intervals of 50 fast steps: 100 s
GENS = ['G<1>&"x"', "G2 $\\frac$ [a]"]  # markup, a mathtext command, brackets inside the column name
BATTERY = "B|1*_<i>"
MESSAGE = '<script>alert(1)</script> | *not bold* `code`\nsecond line & "quotes"'
PROFILE = "<b>profile</b>.csv"
WORKBOOK = "ship <img src=x onerror=alert(2)>.xlsx"
FAILED = ("mpc", 13)
OVER_BUDGET = {("mpc", 5): 3.1, ("mpc", 30): 2.6, ("base", 9): 4.0}
DIP = ("mpc", 1234, 59.123456789)  # strategy, global fast step, the lowest f_min of the run
BAND_MHZ = 20.0


def trajectory(key: str, n: int, batteries: bool) -> pd.DataFrame:
    t = n * DT_S + np.arange(PER) * DT_D
    depth = {"mpc": 0.010, "opf_agc": 0.030, "opf_primary": 0.045}[key]
    f_min = 60.0 - depth * np.sin(np.pi * (t % 25.0) / 25.0) ** 2
    if key == DIP[0] and n == DIP[1] // PER:
        f_min[DIP[1] % PER] = DIP[2]
    load = 10.0 + 2.0 * (t >= 30.0) + 0.5 * np.sin(t / 7.0)
    fc = load * 1.02 if key == "mpc" else np.repeat(load[0], PER)
    traj = {"strategy": key, "t": t, "f_coi_hz": f_min + 0.004, "f_min_hz": f_min, "f_max_hz": f_min + 0.008,
            "P_load_MW": load, "P_forecast_MW": fc}
    for j, g in enumerate(GENS):
        share = 0.6 if j == 0 else 0.4
        traj[f"P_m[{g}]"] = share * load + 0.1 * np.cos(t)
        traj[f"P_r[{g}]"] = np.repeat(share * load[0], PER)
    if batteries:
        traj[f"P_b[{BATTERY}]"] = 0.3 * np.sin(t / 5.0) if key == "mpc" else 0.02 * np.sin(t)
        traj[f"SoC[{BATTERY}]"] = 0.5 - 0.001 * t
    return pd.DataFrame(traj)


def row_of(key: str, n: int, traj: pd.DataFrame) -> dict:
    f = traj["f_min_hz"].to_numpy()
    i = int(np.argmin(f))
    solve = OVER_BUDGET.get((key if key == "mpc" else "base", n), 0.05 + 0.001 * n if key == "mpc" else 0.01)
    failed = (key, n) == FAILED
    return {"strategy": key, "interval": n, "t_s": n * DT_S, "status": "failed" if failed else "ok",
            "message": MESSAGE if failed else "", "solve_s": solve, "cost_usd": 1.5 + 0.01 * n + len(key) * 0.1,
            "storage_cost_usd": 0.001 * n, "energy_MWh": float(traj["P_load_MW"].sum()) * DT_D / 3600 * 1.01,
            "load_energy_MWh": float(traj["P_load_MW"].sum()) * DT_D / 3600, "nadir_hz": float(f[i]),
            "nadir_t_s": float(traj["t"].iloc[i]), "peak_hz": float(traj["f_max_hz"].max()),
            "rocof_max_hz_s": 0.1 + 0.002 * n, "time_outside_band_s": 0.05 * (n % 3),
            "f_end_hz": float(traj["f_coi_hz"].iloc[-1])}


def strategy_block(key: str, rows: list[dict]) -> dict:
    """What MpcRun's _Strategy.summary gives from these rows."""
    nadir = min(rows, key=lambda r: r["nadir_hz"])
    return {"name": STRATEGIES[key], "cost_usd": sum(r["cost_usd"] for r in rows),
            "storage_cost_usd": sum(r["storage_cost_usd"] for r in rows),
            "energy_MWh": sum(r["energy_MWh"] for r in rows),
            "load_energy_MWh": sum(r["load_energy_MWh"] for r in rows),
            "time_outside_band_s": sum(r["time_outside_band_s"] for r in rows),
            "nadir_hz": nadir["nadir_hz"], "nadir_t_s": nadir["nadir_t_s"], "peak_hz": max(r["peak_hz"] for r in rows),
            "rocof_max_hz_s": max(r["rocof_max_hz_s"] for r in rows),
            "failed_solves": sum(r["status"] == "failed" for r in rows),
            "solve_s": solve_stats([r["solve_s"] for r in rows], DT_S).to_json()}


def make_run(out, keys=("mpc", "opf_agc", "opf_primary"), stop_after: int | None = None, batteries: bool = True,
             case_info: dict | None = None) -> dict:
    """A run folder as MpcRun + run_mpc leave it; returns summary.json's contents."""
    writer = MpcWriter(out)
    done = N if stop_after is None else stop_after
    rows: dict[str, list[dict]] = {k: [] for k in keys}
    for n in range(done):
        for k in keys:
            traj = trajectory(k, n, batteries)
            row = row_of(k, n, traj)
            rows[k].append(row)
            writer.add(row, traj)
        if n % 10 == 9:
            writer.flush()  # several parts, as a long run writes them
    writer.flush()
    wall = 37.5
    mpc = {"status": "complete" if stop_after is None else "interrupted", "simulated_s": done * DT_S,
           "stopped_at_s": done * DT_S, "intervals": done, "intervals_planned": N,
           "settings": {"window_s": 10.0, "duration_s": N * DT_S, "dt_S": DT_S, "dt_D": DT_D, "f_band_mhz": BAND_MHZ,
                        "baselines": len(keys) > 1,
                        "forecast": {"kind": "noise", "sigma": 0.02, "bias": 0.01, "delay_s": 5.0, "seed": 7},
                        "profile": PROFILE, "engine": "clarabel"},
           "strategies": {k: strategy_block(k, rows[k]) for k in keys},
           "real_time": {"budget_s": DT_S, "wall_s": wall, "real_time_factor": done * DT_S / wall},
           "rebuilds": ["kappa changed <x>", "kappa changed <x>", "loss domains widened"],
           "notes": ["a note with | pipes and <tags>"]}
    summary = {"workbook": WORKBOOK, "mgdispatch": "test", "cases": {},
               "case_info": case_info if case_info is not None else {"buses": 3, "lines": 2, "generators": 2,
                                                                     "loads": 1, "batteries": int(batteries)},
               "timings_s": {"mpc": wall}, "mpc": mpc}
    writer.write_summary(summary)
    return summary


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    out = tmp_path_factory.mktemp("mpc") / "run"
    summary = make_run(out)
    page, md, pngs = mr.build_mpc_report(out)
    return out, summary, page, md, pngs


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("mpc_stop") / "run"
    summary = make_run(out, stop_after=24)
    return out, summary, *mr.build_mpc_report(out)


@pytest.fixture(scope="module")
def alone(tmp_path_factory):
    out = tmp_path_factory.mktemp("mpc_alone") / "run"
    summary = make_run(out, keys=("mpc",), batteries=False, case_info={"f_nom_Hz": 60.0})
    return out, summary, *mr.build_mpc_report(out, case_title="Only the MPC")


def cells(parsed, key: str) -> list[dict]:
    return parsed[key]


def value(cell) -> float:
    text, raw = cell
    assert raw not in (None, ""), cell
    return float(raw)


# ----------------------------------------------------------------------------- the tables


def test_the_whole_run_table_is_the_summary(full):
    _, summary, page, md, _ = full
    parsed, _ = html_tables(page)
    mpc = summary["mpc"]
    rows = cells(parsed, "whole_run")
    assert [r["strategy"][0] for r in rows] == [mr.strategy_label(k, MpcSummary.from_json(mpc)) for k in ("mpc", "opf_agc", "opf_primary")]
    band = f"time outside ±{BAND_MHZ:g} mHz [s]"
    keys = {"cost [$]": "cost_usd", "of it batteries [$]": "storage_cost_usd", "energy [MWh]": "energy_MWh",
            "load energy [MWh]": "load_energy_MWh", "lowest nadir [Hz]": "nadir_hz", "at t [s]": "nadir_t_s",
            "highest frequency [Hz]": "peak_hz", band: "time_outside_band_s",
            "largest |RoCoF| [Hz/s]": "rocof_max_hz_s", "failed solves": "failed_solves"}
    md_rows = md_tables(md)["Whole run"]
    for r, m, k in zip(rows, md_rows, ("mpc", "opf_agc", "opf_primary")):
        s = mpc["strategies"][k]
        for label, field in keys.items():
            assert value(r[label]) == s[field], (k, label)  # the exact number in data-value
            decimals = len(r[label][0].split(".")[1]) if "." in r[label][0] else 0
            assert shown(m[label], s[field], decimals) and m[label] == r[label][0], (k, label)
    assert mpc["strategies"]["mpc"]["nadir_hz"] == DIP[2] and mpc["strategies"]["mpc"]["failed_solves"] == 1


def test_the_mpc_against_each_baseline(full):
    _, summary, page, md, _ = full
    parsed, _ = html_tables(page)
    st = summary["mpc"]["strategies"]
    rows = cells(parsed, "mpc_vs_baselines")
    baselines = ("opf_agc", "opf_primary")
    assert [r["baseline"][0] for r in rows] == [mr.strategy_label(k, MpcSummary.from_json(summary["mpc"])) for k in baselines]
    for r, k in zip(rows, ("opf_agc", "opf_primary")):
        ours, theirs = st["mpc"]["cost_usd"], st[k]["cost_usd"]
        assert value(r["baseline cost [$]"]) == theirs and value(r["MPC cost [$]"]) == ours
        assert value(r["MPC minus baseline [$]"]) == pytest.approx(ours - theirs, rel=1e-15)
        assert value(r["MPC minus baseline [%]"]) == pytest.approx(100 * (ours - theirs) / theirs, rel=1e-15)
        assert r["MPC minus baseline [$]"][0].startswith("-")  # cheaper here (a shorter key costs less)
    assert len(md_tables(md)["The MPC against the baselines"]) == 2


def test_the_solve_times_against_the_budget(full):
    _, summary, page, md, _ = full
    parsed, _ = html_tables(page)
    mpc = summary["mpc"]
    rows = cells(parsed, "solve_times")
    over = f"over the budget ({DT_S:g} s)"
    # the baselines share one solve per interval: one row for both
    assert [(r["solver"][0], r["strategies"][0]) for r in rows] == [
        ("dynamics-aware OPF over the window", "mpc"),
        ("standard OPF (one solve per interval, shared)", "opf_agc, opf_primary")]
    for r, k in zip(rows, ("mpc", "opf_agc")):
        b = mpc["strategies"][k]["solve_s"]
        for label, field in (("median [s]", "median"), ("p95 [s]", "p95"), ("max [s]", "max"), ("solves", "n"),
                             (over, "over_budget")):
            assert value(r[label]) == b[field], (k, label)
        assert value(r["over the budget [%]"]) == pytest.approx(100 * b["over_budget"] / b["n"])
    assert [value(r[over]) for r in rows] == [2, 1] and value(rows[0]["max [s]"]) == 3.1
    (rt,) = cells(parsed, "real_time")
    assert value(rt["budget dt_S [s]"]) == DT_S and value(rt["simulated [s]"]) == N * DT_S
    assert value(rt["wall [s]"]) == 37.5 and value(rt["real-time factor [-]"]) == mpc["real_time"]["real_time_factor"]
    assert "one solve per interval serves both" in page
    assert md_tables(md)["Solve times"][1]["strategies"] == "opf_agc, opf_primary"  # inside a word: no escape


def test_the_failed_solves_are_listed_with_their_message(full):
    out, _, page, md, _ = full
    parsed, _ = html_tables(page)
    (r,) = cells(parsed, "failed")
    assert r["strategy"][0] == mr.strategy_label("mpc") and value(r["interval"]) == FAILED[1]
    assert value(r["t [s]"]) == FAILED[1] * DT_S and r["message"][0] == MESSAGE  # shown as it was
    assert html.escape(MESSAGE) in page
    (m,) = md_tables(md)["Failed solves"]
    assert "&lt;script&gt;" in m["message"] and "\\*not bold\\*" in m["message"] and "\n" not in m["message"]
    assert m["message"].count("|") == 1 and "\\|" in md  # the pipe escaped: it does not split the cell
    bad = read_intervals(out).query("status != 'ok'")
    assert len(bad) == 1


def test_the_run_table_and_intro(full):
    _, summary, page, md, _ = full
    parsed, _ = html_tables(page)
    items = {}
    for r in cells(parsed, "run"):
        items.setdefault(r["item"][0], []).append(r["value"][0])
    assert items["status"] == ["complete"] and items["workbook"] == [WORKBOOK]
    assert items["simulated"] == [f"{N * DT_S:g} s of {N * DT_S:g} s ({N} of {N} intervals)"]
    assert items["window"] == ["10 s (4 set-point intervals)"] and items["set-point interval dt_S"] == ["2.5 s"]
    assert items["generators"] == [", ".join(GENS)] and items["batteries"] == [BATTERY]
    assert items["intervals in the dataset"] == [f"mpc {N}, opf_agc {N}, opf_primary {N}"]
    assert "sigma 0.02" in items["forecast"][0] and "lagged by 5 s" in items["forecast"][0]
    assert items["profile (the true loads)"] == [PROFILE] and items["LP engine"] == ["clarabel"]
    assert items["LP rebuilds"] == ["kappa changed <x> (x2); loss domains widened"]
    # summary.json from run_mpc has no nominal frequency: the nearest of 50 and 60 Hz, said to be assumed
    band = f"±{BAND_MHZ:g} mHz around 60 Hz (nominal assumed: summary.json does not give it)"
    assert items["frequency band"] == [band]
    assert items["note"] == ["a note with | pipes and <tags>"]
    intro = re.search(r"<h1>.*?</h1>\n<p>(.*?)</p>", page, flags=re.S).group(1)
    assert "ship &lt;img src=x onerror=alert(2)&gt;.xlsx" in intro and "100 s of 100 s simulated" in intro
    assert "Interrupted" not in page and 'id="banner"' not in page


def test_an_interrupted_run_says_where_it_stopped(interrupted):
    out, summary, page, md, pngs = interrupted
    banner = "Interrupted at t = 60 s of 100 s (24 of 40 intervals)"
    assert banner in page and md.split("\n")[2].startswith(f"**{banner}")
    assert page.index(banner) < page.index("<h2>")  # first thing after the intro
    parsed, _ = html_tables(page)
    items = {r["item"][0]: r["value"][0] for r in parsed["run"]}
    assert items["status"] == "interrupted at t = 60 s" and items["simulated"].startswith("60 s of 100 s")
    st = summary["mpc"]["strategies"]
    assert [value(r["cost [$]"]) for r in parsed["whole_run"]] == [st[k]["cost_usd"] for k in st]
    # the figures end where the run stopped
    series = mr.frequency_series(out, ["mpc"])
    assert series["mpc"]["t_min"].max() == pytest.approx(60.0 - DT_D)


# ----------------------------------------------------------------------------- untrusted text


def test_ids_and_messages_are_escaped_everywhere(full):
    _, _, page, md, pngs = full
    for raw in ("<script", "<b>profile", "<img src=x", "<1>", "<i>", "<tags>", "<x>"):
        assert raw not in page, raw
    assert html.escape(GENS[0]) in page and html.escape(BATTERY) in page and html.escape(PROFILE) in page
    assert "<script" not in md and "<b>" not in md and "<img src=x" not in md
    assert "G&lt;1&gt;&amp;\"x\"" in md and "B\\|1\\*\\_&lt;i&gt;" in md
    assert "<script" not in page.split("</style>", 1)[1]  # no script anywhere in the body either
    assert CSP in page
    # the figures were drawn with the ids in their labels (a lone $\frac$ would stop matplotlib)
    assert sorted(pngs) == sorted(mr.FIGURES) and all(p.startswith(PNG_MAGIC) for p in pngs.values())


def test_figure_labels_escape_mathtext(full):
    out, summary, *_ = full
    df = mr.power_frame(out, "mpc", 2000)
    fig = mr.fig_setpoints(df, MpcSummary.from_json(summary["mpc"]))
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert titles == ["(1) generator " + GENS[0], "(2) generator " + GENS[1].replace("$", r"\$")]
    fig = mr.fig_batteries({"mpc": df}, MpcSummary.from_json(summary["mpc"]))
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert labels == [f"{BATTERY}, mpc"]


# ----------------------------------------------------------------------------- downsampling


def test_the_envelope_keeps_a_single_sample_dip_and_peak():
    rng = np.random.default_rng(3)
    n = 72_000
    t = np.arange(n) * DT_D
    y = 60.0 + 0.01 * rng.standard_normal(n)
    y[45_677], y[123] = 59.2, 60.5
    te, ye = mr.envelope(t, y, 500)
    assert len(te) <= 2 * 500 + 2 and np.all(np.diff(te) > 0)  # chronological, no duplicates
    assert ye.min() == 59.2 and te[np.argmin(ye)] == t[45_677]
    assert ye.max() == 60.5 and te[np.argmax(ye)] == t[123]
    assert (te[0], te[-1]) == (t[0], t[-1])
    # every point drawn is a sample of the series
    assert np.array_equal(y[np.searchsorted(t, te)], ye)
    short_t, short_y = mr.envelope(t[:900], y[:900], 500)
    assert np.array_equal(short_y, y[:900])  # short series come back whole
    y[1000:2000] = np.nan
    te, ye = mr.envelope(t, y, 500)
    assert ye[np.isfinite(ye)].min() == 59.2


def test_the_frequency_figure_draws_the_exact_lowest_frequency(full):
    out, summary, *_ = full
    series = mr.frequency_series(out, ["mpc", "opf_agc"], points=100)
    s = series["mpc"]
    assert len(s["f_min"]) <= 202 and len(s["f_min"]) < N * PER
    assert s["f_min"].min() == DIP[2] and s["t_min"][np.argmin(s["f_min"])] == pytest.approx(DIP[1] * DT_D)
    fig = mr.fig_frequency(series, MpcSummary.from_json(summary["mpc"]), 60.0)
    ax = fig.axes[0]
    line = next(ln for ln in ax.lines if ln.get_label() == "lowest machine frequency")
    assert np.min(line.get_ydata()) == DIP[2]
    lo, hi = ax.get_ylim()
    assert lo < DIP[2] and lo < 60.0 - BAND_MHZ * 1e-3 and hi > 60.0 + BAND_MHZ * 1e-3  # band and dip in view
    assert mr.stride(72_000) == 36 and mr.stride(100) == 1


def test_the_frequency_axis_shows_the_band_only_when_the_frequency_nears_it():
    band = 0.1
    lo, hi, off = mr.frequency_limits(59.97, 60.01, 60.0, band)  # 30 mHz: within reach of the band
    assert not off and lo < 59.9 and hi > 60.1
    lo, hi, off = mr.frequency_limits(59.999, 60.002, 60.0, band)  # a few mHz: the axis fits them
    assert off and 59.99 < lo < 59.999 and 60.002 < hi < 60.01
    lo, hi, off = mr.frequency_limits(60.0, 60.0, 60.0, band)  # flat: no less than MIN_SPAN_HZ
    assert hi - lo >= mr.MIN_SPAN_HZ and lo < 60.0 < hi
    lo, hi, off = mr.frequency_limits(59.5, 60.2, None, band)  # no nominal: the data alone
    assert not off and lo < 59.5 and hi > 60.2


def test_long_series_are_read_thinned(full):
    out, summary, *_ = full
    df = mr.power_frame(out, "mpc", N * PER, points=100)
    assert len(df) == N * PER // mr.stride(N * PER, 100) == 100  # every 20th row of the MPC's only
    assert np.all(np.diff(df["t"].to_numpy()) > 0) and df["t"].iloc[0] == 0.0
    first = trajectory("mpc", 0, True)[f"P_m[{GENS[0]}]"].to_numpy()[::20]  # rows 0, 20, 40 of interval 0
    assert np.array_equal(df[f"P_m[{GENS[0]}]"].to_numpy()[:3], first)


# ----------------------------------------------------------------------------- a run without baselines


def test_a_run_of_the_mpc_alone(alone):
    out, summary, page, md, pngs = alone
    assert "<title>mgdispatch MPC report: Only the MPC</title>" in page
    parsed, images = html_tables(page)
    assert "mpc_vs_baselines" not in parsed and "The MPC against the baselines" not in md
    assert [r["strategy"][0] for r in parsed["whole_run"]] == [mr.strategy_label("mpc")]
    assert [r["strategies"][0] for r in parsed["solve_times"]] == ["mpc"]
    assert sorted(pngs) == sorted(n for n in mr.FIGURES if n != "mpc_batteries.png") and len(images) == len(pngs)
    items = {r["item"][0]: r["value"][0] for r in parsed["run"]}
    assert items["frequency band"] == f"±{BAND_MHZ:g} mHz around 60 Hz" and "batteries" not in items
    assert "(no baselines)" in page and "Band: ±20 mHz around 60 Hz." in page


def test_a_folder_without_a_summary_is_refused(tmp_path):
    with pytest.raises(ReportError, match="no summary.json"):
        mr.build_mpc_report(tmp_path)
    (tmp_path / "summary.json").write_text('{"workbook": "x"}')
    with pytest.raises(ReportError, match="no mpc block"):
        mr.build_mpc_report(tmp_path)


def test_a_run_stopped_before_its_first_interval(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    MpcWriter(out).write_summary({"workbook": "w.xlsx", "mgdispatch": "test", "cases": {}, "case_info": {},
                                  "timings_s": {}, "mpc": {"status": "interrupted", "simulated_s": 0.0,
                                                           "stopped_at_s": 0.0, "intervals": 0,
                                                           "intervals_planned": 4, "settings": {"duration_s": 10.0},
                                                           "strategies": {}, "real_time": {}, "rebuilds": [],
                                                           "notes": []}})
    page, md, pngs = mr.build_mpc_report(out)
    assert pngs == {} and "Interrupted at t = 0 s of 10 s" in page and "<img" not in page


# ----------------------------------------------------------------------------- the files


def test_write_writes_the_pages_and_pngs_atomically(full, tmp_path):
    out = tmp_path / "run"
    make_run(out)
    figs = out / "figures"
    figs.mkdir()
    (figs / "mpc_old.png").write_bytes(PNG_MAGIC)
    (figs / "fig2a_frequency_case0.png").write_bytes(PNG_MAGIC)  # not ours: left alone
    path = mr.write_mpc_report(out)
    assert path == out / "report.html" and path.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    assert sorted(p.name for p in figs.iterdir()) == sorted([*mr.FIGURES, "fig2a_frequency_case0.png"])
    assert all(p.read_bytes().startswith(PNG_MAGIC) for p in figs.iterdir())
    assert sorted(p.name for p in out.iterdir()) == ["figures", "intervals", "report.html", "report.md",
                                                     "summary.json", "trajectories"]  # no temporaries left
    md = (out / "report.md").read_text(encoding="utf-8")
    linked = re.findall(r"\]\(figures/(mpc_[a-z_]+\.png)\)", md)
    assert sorted(linked) == sorted(mr.FIGURES) and all((figs / n).is_file() for n in linked)


@pytest.mark.optional
def test_the_mpc_report_renders_in_a_headless_browser_without_errors(tmp_path):
    browser = find_browser()
    if browser is None:
        pytest.skip("no chromium/chrome on PATH (Debian: apt-get install chromium)")
    out = tmp_path / "run"
    make_run(out, stop_after=30)
    page_path = mr.write_mpc_report(out)
    _, found = probe_in_browser(browser, page_path, tmp_path)
    assert len(found["images"]) == len(mr.FIGURES)
    assert all(complete and w > 0 and h > 0 for complete, w, h in found["images"])
    assert {t[0] for t in found["tables"]} == {"run", "whole_run", "mpc_vs_baselines", "solve_times", "real_time",
                                              "failed"}
    assert all(height > 0 for _, _, height in found["tables"])
