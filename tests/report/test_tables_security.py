"""``mgdispatch report --case security``: the section "Frequency security" (its tables and the
figure of the frequency per contingency) shows what summary.json's ``security`` block holds.

One shipboard security report (~1 min: Cases 0-2, the security-constrained LP and every scenario
under every strategy in simulation) is shared by the module.  Every number shown is compared with
summary.json (to the precision shown; the HTML's data-value at full precision), every curve of the
figure with the simulation it comes from.
"""
from __future__ import annotations

import base64
import dataclasses
import json
import re

import numpy as np
import pytest

from conftest import SHIP, TINY
from mgdispatch.data.profiles import fast_times
from mgdispatch.data.validate import read_case
from mgdispatch.opf.security import BASE_ID, security_case
from mgdispatch.report import figures
from mgdispatch.report import write as report
from mgdispatch.studies.security.traces import PARQUET
from test_output_escaping import md_unescape
from test_write import PNG_MAGIC, find_browser, headless, html_tables, md_tables, shown

FIGURE = "fig5_frequency_per_contingency.png"
SECURITY_TABLES = ["security_limits", "security", "security_baselines", "security_cost", "security_lp"]


@pytest.fixture(scope="module")
def sec(tmp_path_factory):
    """(Report, summary.json, report.md's tables (the text shown), report.html's tables and images) of
    one shipboard security report."""
    rep = report.make_report(SHIP, tmp_path_factory.mktemp("security") / "shipboard18", cases="security")
    data = json.loads((rep.out / "summary.json").read_text())
    md = {t: [{h: md_unescape(c) for h, c in r.items()} for r in rows]  # the text each cell shows
          for t, rows in md_tables((rep.out / "report.md").read_text()).items()}
    page, images = html_tables((rep.out / "report.html").read_text())
    return rep, data, md, page, images


def title(rep, key: str) -> str:
    return rep.tables[key].title


def yes_no(flag: bool) -> str:
    return "yes" if flag else "no"


def scenario_heads(data, case) -> dict[str, tuple[str, str, float]]:
    """Scenario id -> (kind, element, t) as the summary and the workbook give them: the base case is
    judged from its first event."""
    heads = {"base": ("no contingency", "-", float(case.events["t"].min()))}
    heads.update({c["id"]: (c["kind"], c["element"], c["t_s"]) for c in data["security"]["contingencies"]})
    return heads


def _value(text: str, value, decimals: int) -> bool:
    """A cell shows ``value`` (None: the missing mark)."""
    return text == "-" if value is None else shown(text, value, decimals)


# ----------------------------------------------------------------------------- the tables


def test_the_section_follows_the_frequency_section(sec):
    rep, *_ = sec
    text = (rep.out / "report.md").read_text()
    heads = re.findall(r"^## (.+)$", text, flags=re.M)
    assert heads.index("Frequency security") == heads.index("Frequency") + 1
    keys = list(rep.tables)
    assert keys[keys.index("nadir") + 1:keys.index("nadir") + 1 + len(SECURITY_TABLES)] == SECURITY_TABLES
    section = text.split("## Frequency security", 1)[1].split("\n## ", 1)[0]
    assert [f"### {title(rep, k)}" in section for k in SECURITY_TABLES] == [True] * len(SECURITY_TABLES)


def test_every_scenario_of_the_secured_dispatch_is_shown_as_in_the_summary(sec):
    rep, data, md, *_ = sec
    s = data["security"]
    heads = scenario_heads(data, rep.case)
    rows = md[title(rep, "security")]
    assert [r["scenario"] for r in rows] == [sc["id"] for sc in s["scenarios"]]
    assert len(rows) == 1 + len(s["contingencies"])
    enforced = s["limits"]["qss_band_mhz"] is not None
    for r, sc in zip(rows, s["scenarios"]):
        kind, element, t = heads[sc["id"]]
        assert (r["kind"], r["element"]) == (kind, element)
        assert shown(r["t [s]"], t, 2)
        lp = sc["lp"]
        assert shown(r["nadir, LP [Hz]"], lp["nadir_hz"], 4) and shown(r["nadir, simulation [Hz]"], sc["nadir_hz"], 4)
        assert _value(r["RoCoF, LP [Hz/s]"], lp["rocof_hz_s"], 3)
        assert _value(r["RoCoF, simulation [Hz/s]"], sc["rocof_hz_s"], 3)
        if enforced:
            assert _value(r["quasi-steady deviation, LP [mHz]"], lp.get("qss_mhz"), 2)
            assert _value(r["quasi-steady deviation, simulation [mHz]"], sc["qss_mhz"], 2)
        else:
            assert not [h for h in r if h.startswith("quasi-steady")]
        assert shown(r["shed [MW]"], sc["shed_mw"], 4) and shown(r["cost, simulation [$]"], sc["cost_usd"], 6)
        assert r["secure (simulation)"] == yes_no(sc["secure"])
        assert (r["shed per load [MW]"] == "-") == (sc["shed_mw"] == 0)


def test_the_same_scenarios_under_cases_0_1_2_are_shown_as_in_the_summary(sec):
    rep, data, md, *_ = sec
    base = data["security"]["baselines"]
    assert sorted(base) == ["0", "1", "2"]
    rows = md[title(rep, "security_baselines")]
    assert [r["scenario"] for r in rows] == [sc["id"] for sc in data["security"]["scenarios"]]
    for k, outcomes in base.items():
        assert [o["id"] for o in outcomes] == [r["scenario"] for r in rows]
        for r, o in zip(rows, outcomes):
            assert shown(r[f"Case {k} nadir [Hz]"], o["nadir_hz"], 4), (k, o["id"])
            assert _value(r[f"Case {k} RoCoF [Hz/s]"], o["rocof_hz_s"], 3), (k, o["id"])
            assert r[f"Case {k} secure"] == yes_no(o["secure"]), (k, o["id"])
    note = rep.tables["security_baselines"].note
    for k, outcomes in base.items():
        assert f"Case {k} {sum(o['secure'] for o in outcomes)} of {len(outcomes)}" in note


def test_the_limits_and_the_tolerance_are_the_summarys(sec):
    rep, data, md, *_ = sec
    lim, tol = data["security"]["limits"], data["security"]["tolerance"]
    rows = {r["setting"]: r for r in md[title(rep, "security_limits")]}
    for setting, key, tol_key in (("f_min", "f_min_hz", "nadir_hz"), ("rocof_max", "rocof_max_hz_s", "rocof_hz_s"),
                                  ("qss_band", "qss_band_mhz", "qss_mhz"), ("rocof_window", "rocof_window_s", None),
                                  ("qss_time", "qss_time_s", None), ("ufls_delay", "ufls_delay_s", None)):
        r, v = rows[setting], lim[key]
        assert r["value"] == "not enforced" if v is None else float(r["value"]) == pytest.approx(v, rel=1e-6), setting
        if tol_key is not None and v is not None:
            assert float(r["tolerance of the verdict"]) == tol[tol_key], setting
        else:
            assert r["tolerance of the verdict"] == "-", setting
    assert float(rows["security_penalty"]["value"]) == rep.case.settings["security_penalty"]


def test_the_cost_of_security_is_the_summarys(sec):
    rep, data, md, page, _ = sec
    s = data["security"]
    (r,) = md[title(rep, "security_cost")]
    secured, c0 = s["scenarios"][0]["cost_usd"], data["cases"]["0"]["cost_usd"]
    assert s["cost_of_security_usd"] == pytest.approx(secured - c0, abs=1e-12)  # its definition
    assert shown(r["cost of security [$]"], s["cost_of_security_usd"], 6)
    assert shown(r["secured base case [$]"], secured, 6) and shown(r["Case 0 [$]"], c0, 6)
    assert shown(r["cost of security [% of Case 0]"], 100 * s["cost_of_security_usd"] / c0, 4)
    (h,) = page["security_cost"]
    assert float(h["cost of security [$]"][1]) == s["cost_of_security_usd"]  # data-value: full precision


def test_the_lp_line_is_the_summarys(sec):
    rep, data, md, *_ = sec
    s = data["security"]
    items = {}
    for r in md[title(rep, "security_lp")]:
        items.setdefault(r["item"], []).append(r["value"])
    assert items["status"] == [s["status"]]
    assert items["solver"][0].split()[0] == s["solver"]
    assert items["size"] == [f"{s['variables']} variables, {s['constraints']} constraints"]
    assert shown(items["objective [$]"][0], s["objective"], 6)
    assert items.get("warning", []) == s["warnings"] and ("warnings" in items) == (not s["warnings"])
    for stage, seconds in s["timings_s"].items():
        assert shown(items[f"time {stage} [s]"][0], seconds, 3)


def test_html_shows_the_same_text_and_carries_the_summarys_numbers(sec):
    rep, data, md, page, _ = sec
    for key in SECURITY_TABLES:
        assert [{h: c[0] for h, c in r.items()} for r in page[key]] == md[title(rep, key)], key
    for r, sc in zip(page["security"], data["security"]["scenarios"]):
        assert float(r["nadir, simulation [Hz]"][1]) == sc["nadir_hz"]
        assert float(r["nadir, LP [Hz]"][1]) == sc["lp"]["nadir_hz"]
        assert float(r["cost, simulation [$]"][1]) == sc["cost_usd"]
    for k, outcomes in data["security"]["baselines"].items():
        for r, o in zip(page["security_baselines"], outcomes):
            assert float(r[f"Case {k} nadir [Hz]"][1]) == o["nadir_hz"]


def test_results_xlsx_holds_the_security_tables(sec):
    import pandas as pd

    rep, data, *_ = sec
    book = pd.read_excel(rep.out / "results.xlsx", sheet_name=[f"report_{k}" for k in SECURITY_TABLES])
    table = book["report_security"]
    assert table["scenario"].tolist() == [sc["id"] for sc in data["security"]["scenarios"]]
    assert table["nadir, simulation [Hz]"].tolist() == pytest.approx(
        [sc["nadir_hz"] for sc in data["security"]["scenarios"]], rel=1e-15)


# ----------------------------------------------------------------------------- the figure


def lowest_online(sim) -> np.ndarray:
    """Per instant the lowest frequency of the machines still connected (the verdict's nadir)."""
    f = np.asarray(sim.f_hz, dtype=float).copy()
    f[np.asarray(sim.online) == 0] = np.inf
    return f.min(axis=1)


def test_the_figure_is_written_and_embedded(sec):
    rep, _, _, _, images = sec
    png = (rep.out / "figures" / FIGURE).read_bytes()
    assert png.startswith(PNG_MAGIC) and rep.out / "figures" / FIGURE in rep.files
    assert png in {base64.b64decode(src.split(",", 1)[1]) for src in images}
    text = (rep.out / "report.md").read_text()
    section = text.split("## Frequency security", 1)[1].split("\n## ", 1)[0]
    assert f"](figures/{FIGURE})" in section
    assert 'id="fig5"' in (rep.out / "report.html").read_text()


def test_the_figure_has_a_panel_per_scenario_with_every_strategy(sec):
    rep, data, *_ = sec
    study = rep.summary.security
    fig = figures.fig_security(rep.case, study)
    panels = [ax for ax in fig.axes if ax.get_visible()]
    ids = [sc["id"] for sc in data["security"]["scenarios"]]
    assert len(panels) == len(ids) == 7  # the base case and the shipboard workbook's six contingencies
    f_min = data["security"]["limits"]["f_min_hz"]
    for p, (ax, sid) in enumerate(zip(panels, ids)):
        assert ax.get_title().split("\n")[0] == sid
        lines = ax.get_lines()
        for line, key in zip(lines, study.outcomes):
            sim = study.outcomes[key][p].sim
            assert np.allclose(line.get_ydata(), lowest_online(sim), equal_nan=True), (sid, key)
            assert np.array_equal(line.get_xdata(), sim.t)
        limits = [ln for ln in lines if ln.get_linestyle() == "--" and np.ptp(ln.get_ydata()) == 0
                  and ln.get_color() == "tab:red"]
        assert [ln.get_ydata()[0] for ln in limits] == [f_min]
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert len(legend) == len(study.outcomes) + 1 and legend[-1] == f"f_min = {f_min:g} Hz"


# ----------------------------------------------------------------------------- without the study


def _no_security_section(rep) -> None:
    text = (rep.out / "report.md").read_text()
    assert "## Frequency security" not in text and "Frequency security" not in (rep.out / "report.html").read_text()
    assert not set(SECURITY_TABLES) & set(rep.tables)
    assert not (rep.out / "figures" / FIGURE).exists()
    assert "security" not in json.loads((rep.out / "summary.json").read_text())


def test_a_report_without_case_security_has_no_security_section(tmp_path):
    _no_security_section(report.make_report(TINY, tmp_path / "rep"))


def test_the_shipboard_report_without_the_study_has_no_security_section(sec, tmp_path, monkeypatch):
    """The shipboard workbook names contingencies; a run that did not study them shows none (the
    security run reused without its study: only the section depends on it)."""
    rep, *_ = sec
    assert not read_case(SHIP).contingencies.empty

    def reuse(path, cases="all", case=None, **kw):
        assert cases == "all"
        return dataclasses.replace(rep.summary, security=None, timings_s=dict(rep.summary.timings_s))

    monkeypatch.setattr(report, "run_cases", reuse)
    _no_security_section(report.make_report(SHIP, tmp_path / "rep"))


# ----------------------------------------------------------------------------- a real browser


@pytest.mark.optional
def test_the_security_report_renders_in_a_headless_browser(sec, tmp_path):
    browser = find_browser()
    if browser is None:
        pytest.skip("no chromium/chrome on PATH (Debian: apt-get install chromium)")
    rep, *_ = sec
    res = headless(browser, (rep.out / "report.html").as_uri(), tmp_path / "profile")
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.count("<img") == len(list((rep.out / "figures").iterdir()))
    for key in SECURITY_TABLES:
        assert f'<table id="{key}">' in res.stdout, key


@pytest.mark.parametrize("value,spec,text", [
    (-3e-7, ".4f", "0.0000"), (-3e-7, "+.6f", "+0.000000"), (-4e-5, ".4f", "0.0000"),
    (-6e-5, ".4f", "-0.0001"), (-0.0, ".2f", "0.00"), (2e-7, "+.4f", "+0.0000"), (-1e-12, ".3g", "-1e-12"),
    (-1234.5, ",.1f", "-1,234.5"), (float("-inf"), ".4f", "-inf"), (-0.004, ".2%", "-0.40%"), (-1e-6, ".2%", "0.00%")])
def test_a_number_that_rounds_to_zero_is_printed_without_a_sign(value, spec, text):
    """Issue 27 item 4: the bundled ship's cost of security, a solver's -3e-7 $, printed "$-0.0000"."""
    from mgdispatch.report.tables import Col, number

    assert number(value, spec) == text
    assert Col("x", spec).text(value) == text


# ----------------------------------------------------------------------------- every scenario's trajectories


def test_every_scenario_trajectory_is_in_results_xlsx_and_parquet(sec):
    """sec_traces and sec_system (results.xlsx) and their Parquet files hold every strategy x scenario x
    machine x fast step: the simulation's columns are the study's simulations sampled on the fast grid,
    the LP's columns (strategy secure) the security LP's own scenario trajectories, on its own grid (half of
    dt_D with security_lp = fine, the baselines on Case 0's); the workbook and the Parquet files hold the
    same values (1e-12: both written from one frame)."""
    import pandas as pd

    rep, data, *_ = sec
    study = rep.summary.security
    case = rep.case
    n_t = len(fast_times(case))  # Case 0's fast grid, t0 to T - dt^D: the baselines'
    n_lp = len(fast_times(security_case(case)))  # the security LP's: the secured dispatch's
    assert n_lp == 2 * n_t  # security_lp = fine: dt_D / 2
    gens = list(case.generators.index)
    scen = [BASE_ID] + [c["id"] for c in data["security"]["contingencies"]]
    xl = pd.read_excel(rep.out / "results.xlsx", sheet_name=["sec_traces", "sec_system"])
    pq = {k: pd.read_parquet(rep.out / f) for k, f in PARQUET.items()}
    tr, sy = pq["sec_traces"], pq["sec_system"]
    assert len(tr) == (3 * n_t + n_lp) * len(scen) * len(gens) and len(sy) == (3 * n_t + n_lp) * len(scen)
    for name, df in pq.items():
        sheet = xl[name]
        assert list(sheet.columns) == list(df.columns)
        assert (sheet.select_dtypes("number").fillna(-1e9) - df.select_dtypes("number").fillna(-1e9)).abs().max().max() < 1e-12
        assert (sheet["scenario"].astype(str) == df["scenario"]).all()
    S = float(case.settings["S_base"])
    for strategy, outcomes in study.outcomes.items():
        assert [o.scenario for o in outcomes] == scen
        for o in outcomes:
            rows = tr[(tr["strategy"] == strategy) & (tr["scenario"] == o.scenario)]
            grid = o.sim.on_grid(rows["t"].unique())
            for j, g in enumerate(grid.gen_ids):
                mine = rows[rows["gen"] == str(g)]
                np.testing.assert_allclose(mine["f_Hz_sim"], grid.f_hz[:, j], rtol=0, atol=1e-12)
                np.testing.assert_allclose(mine["P_m_MW_sim"], grid.P_m[:, j] * S, rtol=0, atol=1e-12)
            # the exact nadir (dense output) is at or below the sampled minimum (on the ship up to 5 mHz
            # below: a machine's own frequency dips between two 0.05 s samples right after the step)
            t_event = study.contingencies[scen.index(o.scenario) - 1].t if o.scenario != BASE_ID else \
                float(case.events["t"].min())
            sampled = rows[rows["t"] >= t_event - 1e-9]["f_Hz_sim"].min()
            assert o.nadir_hz - 1e-9 <= sampled, (strategy, o.scenario, sampled, o.nadir_hz)
            if strategy == "secure":  # the LP's own nadir is the minimum of its columns from the event on
                after = rows[rows["t"] >= t_event - 1e-9]  # (the exact step: its steps' middles too, X2)
                lp = min(after["f_Hz_lp"].min(), after["f_mid_Hz_lp"].min())
                assert lp == pytest.approx(o.lp.nadir_hz, abs=1e-9)
                lp_table = o.lp_gen.reset_index()
                assert rows["f_Hz_lp"].notna().sum() == len(lp_table)
            else:
                assert rows["f_Hz_lp"].isna().all()
            shed = sy[(sy["strategy"] == strategy) & (sy["scenario"] == o.scenario)]["shed_MW"]
            assert shed.max() == pytest.approx(o.shed_mw, abs=1e-12) and shed.min() == 0.0
