"""The sweep report (mgdispatch.report.sweep_report) from synthetic sweep rows: the largest load step
against its analytic value, the Wilson interval against a hand computation, the Monte Carlo
breach probability against the count (and its upper bound counting the not-ok samples as
breaches), grids with parts (NaN axes of the other part), no heatmap of zipped axes, escaping of
untrusted text, the files written, the report of a real tiny sweep, and the page in a real
headless browser."""
from __future__ import annotations

import dataclasses
import hashlib
import html
import math
import re
import shutil

import numpy as np
import pandas as pd
import pytest

from conftest import TINY
from mgdispatch import __version__
from mgdispatch.report import sweep_report as sr
from mgdispatch.studies.sweep.definition import METRICS, SweepInfo  # METRICS: the rows' value columns, as the sweep writes them
from test_write import CSP, PNG_MAGIC, find_browser, html_tables, probe_in_browser

NAN = float("nan")
STEPS = [round(1.1 + 0.05 * i, 2) for i in range(15)]  # 1.1, 1.15, ..., 1.8 (rounded: 1.5 is exactly 1.5)


def frame(records: list[dict], axes: list[str]) -> pd.DataFrame:
    """Rows of the sweep contract: each record gives the study, its axis values and what differs from
    an ok row; the metrics of a row not ok are NaN; a scenario's id is a hash of its axis values."""
    out = []
    for r in records:
        values = {a: float(r.get(a, NAN)) for a in axes}
        sid = hashlib.sha256(repr(sorted(values.items())).encode()).hexdigest()[:16]
        row = {"scenario_id": sid, "study": "0", **values, "status": "ok", "message": "", "cost_usd": 1.0,
               "nadir_hz": 59.9, "nadir_t_s": 1.2, "rocof_max_hz_s": 0.4, "settling_s": 12.0, "df_T_mhz": -3.0,
               "shed_mw": NAN, "solve_s": 0.1, "simulate_s": 0.2, "total_s": 0.3, "worker": "w1",
               "mgdispatch": __version__, **{k: v for k, v in r.items() if k not in axes}}
        if row["status"] != "ok":
            row.update({k: NAN for k in METRICS})
        out.append(row)
    columns = ["scenario_id", "study", *axes, "status", "message", *METRICS, "worker", "mgdispatch"]
    df = pd.DataFrame(out, columns=columns).astype({c: "float64" for c in [*axes, *METRICS]})
    df["secure"] = pd.array([pd.NA] * len(df), dtype="boolean")
    return df


def values_axis(name: str, values, load_step: bool = False, part: str = "a", combine: str = "grid",
                chain: int | None = None) -> dict:
    axis = {"name": name, "target": f"system!{name}", "mode": "set", "part": part, "combine": combine,
            "kind": "values", "values": list(values), "load_step": load_step}
    return axis if chain is None else {**axis, "chain": chain}


def dist_axis(name: str, samples: int, part: str = "mc") -> dict:
    return {"name": name, "target": "system!load_scale", "mode": "scale", "part": part, "kind": "distribution",
            "distribution": {"name": "normal", "mean": 1.0, "std": 0.05, "low": None, "high": None,
                             "samples": samples, "seed": 7}, "load_step": False}


def make_info(axes: list[dict], studies, f_min=59.5, sets=None, name="test_sweep", scenarios=0,
              workbook="shipboard18.xlsx") -> SweepInfo:
    info = {"name": name, "workbook": workbook, "studies": list(studies), "f_min_hz": f_min,
            "scenarios": scenarios, "axes": axes}
    if sets is not None:
        info["sets"] = sets
    return SweepInfo.from_json(info)


def table(tables, key: str) -> sr.Table:
    return next(t for t in tables if t.key == key)


# ----------------------------------------------------------------------------- the largest load step

#: nadir = 60 - slope * (step - 1): with f_min = 59.5 a study holds up to step 1 + 0.5 / slope.
SLOPES = {"0": 0.5, "1": 0.8, "2": 1.0, "security": 0.2}
FAILS_AT = ("security", 1.35)  # the security study's run fails at this step (its nadir would be fine)


@pytest.fixture(scope="module")
def step_sweep():
    records = []
    for s in STEPS:
        for study, k in SLOPES.items():
            r = {"study": study, "step": s, "nadir_hz": 60.0 - k * (s - 1.0), "cost_usd": 1.0 + 0.1 * s}
            if (study, s) == FAILS_AT:
                r.update(status="failed", message="solver: infeasible")
            records.append(r)
    rows = frame(records, ["step"])
    info = make_info([values_axis("step", STEPS, load_step=True)], SLOPES, scenarios=len(STEPS))
    return rows, info, *sr.build_sweep_report(rows, info)


def test_the_largest_load_step_is_the_analytic_one(step_sweep):
    *_, tables = step_sweep
    got = {r[1]: r for r in table(tables, "load_step").rows}
    # (largest ok, first failing, why): 0 holds everywhere (59.6 Hz at 1.8); 1 up to 1 + 0.5/0.8 = 1.625;
    # 2 exactly at 1.5 (59.5 Hz, >= f_min passes); security stops at its failed run
    expected = {"0": (1.8, None, None), "1": (1.6, 1.65, "nadir below f_min"), "2": (1.5, 1.55, "nadir below f_min"),
                "security": (1.3, 1.35, "status failed")}
    for study, (best, fail, why) in expected.items():
        row = got[sr.study_label(study)]
        axis, _, largest, pct, nadir, first, first_pct, first_nadir, reason = row
        assert axis == "step" and largest == best and reason == why
        assert pct == pytest.approx(100 * (best - 1), abs=1e-9)
        assert nadir == pytest.approx(60.0 - SLOPES[study] * (best - 1.0), abs=1e-12)
        assert first == fail
        if fail is None:
            assert first_pct is None and first_nadir is None
        elif why == "status failed":
            assert math.isnan(first_nadir)  # a failed run has no nadir
        else:
            assert first_nadir == pytest.approx(60.0 - SLOPES[study] * (fail - 1.0), abs=1e-12)
            assert first_nadir < 59.5
    assert got[sr.study_label("2")][4] == 59.5


def test_a_step_sweep_has_its_sections_and_figures(step_sweep):
    rows, info, page, pngs, tables = step_sweep
    assert sorted(pngs) == ["sweep_axis_0.png", "sweep_load_step.png"]
    assert all(png.startswith(PNG_MAGIC) for png in pngs.values())
    heads = re.findall(r"<h2>(.*?)</h2>", page)
    assert heads == ["Overview", "Against each axis", "Largest load step", "Failed scenarios"]
    assert [t.key for t in tables] == ["overview", "overview_status", "axes", "load_step", "failed"]
    status = {r[0]: r[1:] for r in table(tables, "overview_status").rows}
    assert status[sr.study_label("security")] == [14, 1, 0, 15] and status[sr.study_label("0")] == [15, 0, 0, 15]
    parsed, images = html_tables(page)
    assert len(images) == 2 and set(parsed) == {t.key for t in tables}
    assert parsed["failed"][0]["message"][0] == "solver: infeasible"
    assert f"mgdispatch {__version__}" in page
    assert 'id="sweep_axis_0"' in page and 'id="sweep_load_step"' in page


def test_without_f_min_no_largest_step_and_no_breach_probability(step_sweep):
    rows, info, *_ = step_sweep
    _, pngs, tables = sr.build_sweep_report(rows, dataclasses.replace(info, f_min_hz=None))
    assert "load_step" not in [t.key for t in tables] and "sweep_load_step.png" not in pngs
    assert "not given" in dict((r[0], r[1]) for r in table(tables, "overview").rows)["f_min [Hz]"]


# ----------------------------------------------------------------------------- Monte Carlo


def test_wilson_interval_of_3_breaches_in_20():
    # p = 3/20 = 0.15, n = 20, z = 1.959963984540054, z^2 = 3.841458820694125...
    # denominator 1 + z^2/n = 1.19207294103470625...; centre (p + z^2/2n) / den = 0.246036470517353126 / den
    #   = 0.20639380531848677...;
    # half width z sqrt(p(1-p)/n + z^2/4n^2) / den = z sqrt(0.006375 + 0.00240091176293383) / den
    #   = 0.15402505942227016...
    # interval: 0.20639380531848677 -+ 0.15402505942227016 = [0.05236874589621661, 0.36041886474075694]
    low, high = sr.wilson_interval(3, 20)
    assert low == pytest.approx(0.05236874589621661, abs=1e-12)
    assert high == pytest.approx(0.36041886474075694, abs=1e-12)
    assert sr.wilson_interval(0, 20)[0] == 0.0 and sr.wilson_interval(20, 20)[1] == 1.0


@pytest.fixture(scope="module")
def mc_sweep():
    rng = np.random.default_rng(1)
    records = []
    for i, load in enumerate(rng.normal(1.0, 0.05, 20)):
        records.append({"study": "0", "load": load, "nadir_hz": 59.4 if i in (2, 5, 11) else 59.7 + 0.01 * i,
                        "cost_usd": 2.0 + load})
        records.append({"study": "2", "load": load, "nadir_hz": 59.5 - 0.3 * (load - 1.0), "cost_usd": 1.9 + load})
    records.append({"study": "2", "load": 1.3, "status": "failed", "message": "no convergence"})
    rows = frame(records, ["load"])
    info = make_info([dist_axis("load", 20)], ["0", "2"])
    return rows, info, *sr.build_sweep_report(rows, info)


def test_monte_carlo_breach_probability_is_the_share_below_f_min(mc_sweep):
    rows, _, page, pngs, tables = mc_sweep
    assert "<h2>Monte Carlo</h2>" in page and list(pngs) == ["sweep_montecarlo.png"]
    mc = {r[1]: r for r in table(tables, "montecarlo").rows}
    ok = rows[rows["status"] == "ok"]
    for study in ("0", "2"):
        nadir = ok.loc[ok["study"] == study, "nadir_hz"].to_numpy()
        (axes, _, n_ok, n_bad, mean, std, lo, p5, cost_mean, cost_std,
         k, p, w_low, w_high, p_all, w_all) = mc[sr.study_label(study)]
        assert axes == "load" and n_ok == 20 and n_bad == (1 if study == "2" else 0)
        assert k == int((nadir < 59.5).sum()) and p == k / 20
        assert (mean, lo) == (pytest.approx(nadir.mean()), nadir.min())
        assert std == pytest.approx(nadir.std(ddof=1)) and p5 == pytest.approx(np.percentile(nadir, 5))
        assert (w_low, w_high) == sr.wilson_interval(k, 20)
        # the upper bound counts the failed sample as a breach, over all samples
        assert p_all == (k + n_bad) / (20 + n_bad) and w_all == sr.wilson_interval(k + n_bad, 20 + n_bad)[1]
    row0 = mc[sr.study_label("0")]
    assert row0[10:12] == [3, 0.15]
    assert row0[12] == pytest.approx(0.05236874589621661, abs=1e-12)  # the hand-computed interval above
    assert row0[13] == pytest.approx(0.36041886474075694, abs=1e-12)
    # the sampled axis has no figure against it (only axes of listed values have)
    assert "sweep_axis_0.png" not in pngs


def test_monte_carlo_upper_bound_counts_the_failed_samples_as_breaches():
    # 10 samples of the load: 8 ok (two of them below f_min = 59.5 Hz), the 2 highest loads failed (an
    # infeasible LP: the likely breaches, which the share over the ok samples leaves out)
    loads = [0.92, 0.95, 0.97, 0.99, 1.0, 1.01, 1.03, 1.05, 1.12, 1.15]
    nadirs = [59.8, 59.75, 59.7, 59.66, 59.62, 59.58, 59.45, 59.4]
    records = [{"study": "0", "load": v, "nadir_hz": f} for v, f in zip(loads, nadirs)]
    records += [{"study": "0", "load": v, "status": "failed", "message": "LP infeasible"} for v in loads[8:]]
    rows = frame(records, ["load"])
    _, _, tables = sr.build_sweep_report(rows, make_info([dist_axis("load", 10)], ["0"]))
    mc = table(tables, "montecarlo")
    labels = [c.label for c in mc.columns]
    assert labels[-2:] == [sr.BREACH_OR_NOT_OK, "95 % upper limit, not-ok counted as breaches"]
    (row,) = mc.rows
    got = dict(zip(labels, row))
    # today's columns: over the 8 ok samples, 2 breaches: 2/8 = 0.25, Wilson interval [0.0715, 0.5907]
    assert (got["samples ok"], got["not ok"], got["nadir < f_min"], got["P(nadir < f_min)"]) == (8, 2, 2, 0.25)
    assert got["95 % interval, low"] == pytest.approx(0.0714792127521090, abs=1e-12)
    assert got["95 % interval, high"] == pytest.approx(0.5907245696898311, abs=1e-12)
    # the upper bound: (2 breaches + 2 not ok) / 10 samples = 0.4; its Wilson upper limit, by hand:
    # p = 0.4, n = 10, z^2 = 3.841458820694125; den = 1 + z^2/n = 1.3841458820694125;
    # centre (0.4 + 0.19207294103470625) / den = 0.42775327998628892;
    # half z sqrt(0.024 + 0.0096036470517353) / den = 0.25957295028005278; high 0.68732623026634170
    assert got[sr.BREACH_OR_NOT_OK] == 0.4
    assert got["95 % upper limit, not-ok counted as breaches"] == pytest.approx(0.6873262302663417, abs=1e-12)
    assert "counts every not-ok sample as a breach" in mc.note and "(breaches + not ok) / all samples" in mc.note


# ----------------------------------------------------------------------------- a grid beside a Monte Carlo part

KAPPAS = [20.0, 10.0, 5.0]  # the first value is not the smallest: the largest step is taken at kappa = 20
GRID_STEPS = [1.1, 1.2, 1.3, 1.4]


def grid_nadir(step: float, kappa: float, study: str) -> float:
    return 60.0 - (0.5 + 0.01 * kappa + (0.3 if study == "2" else 0.0)) * (step - 1.0)


@pytest.fixture(scope="module")
def grid_sweep():
    records = [{"study": st, "step": s, "kappa": k, "nadir_hz": grid_nadir(s, k, st), "cost_usd": s + k / 100}
               for s in GRID_STEPS for k in KAPPAS for st in ("0", "2")]
    records += [{"study": st, "load": 1.0 + 0.01 * i, "nadir_hz": 59.6 - 0.01 * i, "cost_usd": 1.0 + 0.01 * i}
                for i in range(10) for st in ("0", "2")]
    axes = [values_axis("step", GRID_STEPS, load_step=True, part="grid"), values_axis("kappa", KAPPAS, part="grid"),
            dist_axis("load", 10)]
    rows = frame(records, ["step", "kappa", "load"])
    info = make_info(axes, ["0", "2"], sets=[["step", "kappa"], ["load"]])
    return rows, info, *sr.build_sweep_report(rows, info)


def test_a_grid_makes_a_heatmap_and_the_other_parts_nan_axes_are_ignored(grid_sweep):
    rows, info, page, pngs, tables = grid_sweep
    assert sorted(pngs) == ["sweep_axis_0.png", "sweep_axis_1.png", "sweep_heatmap_0.png", "sweep_load_step.png",
                            "sweep_montecarlo.png"]
    assert "step (4 values) x kappa (3 values)" in page
    assert "kappa varies in the same rows" in page and "step varies in the same rows" in page
    both = rows.dropna(subset=["step", "kappa"])
    xs, ys = np.array(GRID_STEPS), np.array(sorted(KAPPAS))
    z = sr.nadir_grid(both[both["study"] == "2"], "step", "kappa", xs, ys)
    assert z.shape == (3, 4) and np.allclose(z, [[grid_nadir(s, k, "2") for s in xs] for k in ys], atol=1e-12)
    assert sr.grid_pairs(rows, info) == [("step", "kappa")]
    # the Monte Carlo population is the load part only: 10 samples per study, none of the grid's rows
    assert [r[:3] for r in table(tables, "montecarlo").rows] == [["load", sr.study_label("0"), 10],
                                                                 ["load", sr.study_label("2"), 10]]
    # the largest step over the grid: at kappa's first value (20): slope 0.7 (study 0) holds up to 1.7 > 1.4
    ls = table(tables, "load_step")
    assert "kappa = 20" in ls.note
    got = {r[1]: r for r in ls.rows}
    assert got[sr.study_label("0")][2] == 1.4 and got[sr.study_label("0")][5] is None
    # study 2 at kappa = 20: slope 1.0, f_min 59.5 reached at step 1.5: 1.4 still holds
    assert got[sr.study_label("2")][4] == pytest.approx(grid_nadir(1.4, 20.0, "2"))
    assert "Failed scenarios" not in page


# ----------------------------------------------------------------------------- zipped axes

ZIPPED = [(1.1, 20.0), (1.2, 10.0), (1.3, 5.0)]  # step and kappa side by side: one pair per scenario
LAGS = [0.1, 0.2, 0.4]  # a grid with them


@pytest.fixture(scope="module")
def zip_rows():
    records = [{"study": st, "step": s, "kappa": k, "lag": g, "nadir_hz": 60.0 - 0.5 * (s - 1.0) - 0.1 * g}
               for s, k in ZIPPED for g in LAGS for st in ("0", "2")]
    return frame(records, ["step", "kappa", "lag"])


def zip_info(chains: bool = True, combine: bool = True) -> SweepInfo:
    """step and kappa zipped (one chain), lag gridded with them, in one part; without ``chains`` (or
    also without ``combine``) as older info has them."""
    axes = [values_axis("step", [s for s, _ in ZIPPED], load_step=True, part="z", chain=1),
            values_axis("kappa", [k for _, k in ZIPPED], part="z", combine="zip", chain=1),
            values_axis("lag", LAGS, part="z", chain=2)]
    for a in axes:
        if not chains:
            a.pop("chain")
        if not combine:
            a.pop("combine")
    return make_info(axes, ["0", "2"])


def test_zipped_axes_get_no_heatmap(zip_rows):
    info = zip_info()
    # the data alone would pair step with kappa (three values each where both are set): the chain does not
    assert sr.grid_pairs(zip_rows, info) == [("step", "lag"), ("kappa", "lag")]
    page, pngs, _ = sr.build_sweep_report(zip_rows, info)
    assert sorted(n for n in pngs if "heatmap" in n) == ["sweep_heatmap_0.png", "sweep_heatmap_1.png"]
    assert "step (3 values) x lag (3 values)" in page and "kappa (3 values) x lag (3 values)" in page
    assert "step (3 values) x kappa" not in page


def test_without_chain_the_combine_column_says_which_axes_are_zipped(zip_rows):
    # the chains follow the definition: a zip axis joins the chain of the axis above it in its part
    derived = sr.chains(zip_info(chains=False))
    assert derived["step"] == derived["kappa"] != derived["lag"]
    assert sr.grid_pairs(zip_rows, zip_info(chains=False)) == [("step", "lag"), ("kappa", "lag")]
    # info with neither key: every axis its own chain (no guessing from the data)
    assert sr.grid_pairs(zip_rows, zip_info(chains=False, combine=False)) == [("step", "kappa"), ("step", "lag"),
                                                                             ("kappa", "lag")]


def test_a_chain_number_is_one_parts_own():
    info = make_info([values_axis("a", [1, 2], part="p", chain=1), values_axis("b", [1, 2], part="p", chain=1),
                      values_axis("c", [1, 2], part="q", chain=1), values_axis("d", [1, 2], part="q", chain=2)], ["0"])
    got = sr.chains(info)
    assert got["a"] == got["b"] != got["c"] != got["d"]
    # a zip first in its part has nothing above it to zip with: its own chain, not the previous part's
    info = make_info([values_axis("a", [1, 2], part="p"), values_axis("c", [1, 2], part="q", combine="zip"),
                      values_axis("d", [1, 2], part="q", combine="zip")], ["0"])
    got = sr.chains(info)
    assert got["a"] != got["c"] == got["d"]


def test_a_sweep_where_every_row_failed_lists_them_without_figures():
    records = [{"study": "0", "step": 1.0 + 0.001 * i, "status": "failed" if i % 2 else "invalid",
                "message": f"problem {i}"} for i in range(sr.MAX_FAILED_ROWS + 5)]
    rows = frame(records, ["step"])
    page, pngs, tables = sr.build_sweep_report(rows, make_info([values_axis("step", [], load_step=True)], ["0"]))
    assert pngs == {} and "<img" not in page
    failed = table(tables, "failed")
    assert len(failed.rows) == sr.MAX_FAILED_ROWS and "205 rows not ok" in failed.note and "5 left out" in failed.note
    (row,) = table(tables, "load_step").rows
    assert row[2] is None and row[5:7] == [1.0, 0.0] and math.isnan(row[7]) and row[8] == "status invalid"


# ----------------------------------------------------------------------------- untrusted text

MESSAGE = "<script>alert(1)</script> $x$ | a\nsecond line"
NAME = "<b>bold</b> & $\\frac$ sweep"
AXIS = "lo$\\frac$ad"  # a lone mathtext command: matplotlib fails on it unless the $ are escaped


def test_untrusted_text_is_escaped_and_the_figures_still_drawn():
    records = [{"study": st, AXIS: v, "nadir_hz": 59.8 - 0.1 * v, "cost_usd": v}
               for v in (1.0, 1.1, 1.2) for st in ("0", "1")]
    records.append({"study": "1", AXIS: 1.3, "status": "failed", "message": MESSAGE})
    rows = frame(records, [AXIS])
    info = make_info([values_axis(AXIS, [1.0, 1.1, 1.2, 1.3], load_step=True)], ["0", "1"], name=NAME,
                     workbook="<img src=x onerror=alert(2)>.xlsx")
    page, pngs, tables = sr.build_sweep_report(rows, info)
    assert "<script" not in page and "<b>" not in page and "<img src=x" not in page
    assert html.escape(MESSAGE) in page and html.escape(NAME) in page and html.escape(AXIS) in page
    assert sorted(pngs) == ["sweep_axis_0.png", "sweep_load_step.png"]
    assert all(png.startswith(PNG_MAGIC) for png in pngs.values())
    parsed, _ = html_tables(page)
    assert parsed["failed"][0]["message"][0] == MESSAGE  # the text as it was, shown literally
    assert parsed["failed"][0][AXIS][0] == "1.3"


# ----------------------------------------------------------------------------- the files


def test_write_writes_the_page_and_pngs_and_removes_only_its_own_stale_figures(step_sweep, tmp_path):
    rows, info, *_ = step_sweep
    folder = tmp_path / "out"
    path = sr.write_sweep_report(rows, info, folder)
    assert path == folder / "report.html" and path.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    figs = folder / "figures"
    assert sorted(p.name for p in figs.iterdir()) == ["sweep_axis_0.png", "sweep_load_step.png"]
    assert all(p.read_bytes().startswith(PNG_MAGIC) for p in figs.iterdir())
    (figs / "sweep_old.png").write_bytes(PNG_MAGIC)
    (figs / "mine.png").write_bytes(PNG_MAGIC)
    (figs / "sweep_notes.txt").write_text("keep")
    sr.write_sweep_report(rows, info, folder)
    assert sorted(p.name for p in figs.iterdir()) == ["mine.png", "sweep_axis_0.png", "sweep_load_step.png",
                                                      "sweep_notes.txt"]
    assert sorted(p.name for p in folder.iterdir()) == ["figures", "report.html", "report.md"]  # no temporaries left


# ----------------------------------------------------------------------------- a real sweep


def test_the_report_of_a_real_sweep_shows_its_axis_and_counts(tmp_path):
    """The contract end to end: the rows and info a real (tiny) sweep writes are what the report reads."""
    from mgdispatch.data.records import write_study
    from mgdispatch.data.study import read_study
    from mgdispatch.studies.sweep.definition import define_sweep
    from mgdispatch.studies.sweep.run import run_sweep

    shutil.copy(TINY, tmp_path / "tiny2.xlsx")
    path = write_study({"study": {"case_workbook": "tiny2.xlsx", "studies": "0,2"},
                        "sweep": [{"axis": "step", "sheet": "events", "key": "*", "column": "scale_P",
                                   "values": "1.1, 1.3"}]}, tmp_path / "study.xlsx")
    book, case = read_study(path)
    s = run_sweep(define_sweep(book, case), tmp_path / "out", workers=0)
    page_path = sr.write_sweep_report(s.rows, s.info, tmp_path / "out")
    page = page_path.read_text(encoding="utf-8")
    assert (tmp_path / "out" / "figures" / "sweep_axis_0.png").read_bytes().startswith(PNG_MAGIC)
    assert 'id="sweep_axis_0"' in page and "against step" in page
    assert re.findall(r"<h2>(.*?)</h2>", page)[:2] == ["Overview", "Against each axis"]
    parsed, images = html_tables(page)
    assert len(images) == 1
    overview = {r["item"][0]: r["value"][0] for r in parsed["overview"]}
    assert (overview["scenarios"], overview["scenarios with results"], overview["case workbook"]) == ("2", "2",
                                                                                                     "tiny2.xlsx")
    status = {r["study"][0]: [r[k][0] for k in (*sr.STATUSES, "rows")] for r in parsed["overview_status"]}
    assert status == {sr.study_label("0"): ["2", "0", "0", "2"], sr.study_label("2"): ["2", "0", "0", "2"]}
    (axis,) = parsed["axes"]
    assert (axis["axis"][0], axis["target"][0], axis["values tested"][0], axis["load step"][0]) == (
        "step", "events!*!scale_P", "1.1, 1.3", "yes")
    assert "Failed scenarios" not in page and CSP in page


@pytest.mark.optional
def test_the_sweep_report_renders_in_a_headless_browser_without_errors(grid_sweep, tmp_path):
    browser = find_browser()
    if browser is None:
        pytest.skip("no chromium/chrome on PATH (Debian: apt-get install chromium)")
    rows, info, _, pngs, tables = grid_sweep
    page_path = sr.write_sweep_report(rows, info, tmp_path / "report")
    _, found = probe_in_browser(browser, page_path, tmp_path)
    assert len(found["images"]) == len(pngs)
    assert all(complete and w > 0 and h > 0 for complete, w, h in found["images"])
    assert {t[0] for t in found["tables"]} == {t.key for t in tables}
    assert all(height > 0 for _, _, height in found["tables"])
