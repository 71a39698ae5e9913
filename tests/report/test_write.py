"""``mgdispatch report``: the files, their numbers read back, the figures, the atomic write,
and the HTML in a real headless browser.

One shipboard report (~20 s) is shared by the module; tests that need a fresh report
(atomic write, failures) use the 2-bus data_xlsx/tiny2.xlsx (~3 s).  The numbers a report
shows are compared with the case results they come from (``Report.results``: the
CaseResult objects of mgdispatch.cases) and, for the costs per interval, recomputed here
from the simulated P_m and Table II's coefficients.
"""
from __future__ import annotations

import base64
import dataclasses
import hashlib
import html
import io
import json
import math
import os
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import ROOT, SHIP, TINY
from mgdispatch import __version__, _fs
from mgdispatch.report import figures, tables
from mgdispatch.report import write as report
from mgdispatch.data.validate import read_case
from mgdispatch.stages import STAGES, Progress
from mgdispatch.studies.run import run_cases

FIGURES = ["fig2a_frequency_case0.png", "fig2b_frequency_case1.png", "fig2c_frequency_case2.png",
           "fig3_case0_power_setpoints.png", "fig4_case_comparison.png"]
_PUB = json.loads((ROOT / "tests" / "expected" / "shipboard18.json").read_text())["published"]
PUBLISHED = {k: _PUB[f"case{k}_cost_usd"]["value"] for k in "012"}  # paper Sec. IV-B, operation costs in $
PUBLISHED_SAVINGS = _PUB["savings_pct"]["value"]  # paper Sec. IV-B, % of Case 1's cost
#: The shipboard workbook's references sheet names its source; the report heads the column with it.
PAPER = _PUB["case0_cost_usd"]["source"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): sha256(p) for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def ship(tmp_path_factory):
    """(Report, Case, workbook sha256 and mtime before the run) of one shipboard report."""
    before = (sha256(SHIP), os.stat(SHIP).st_mtime_ns)
    out = tmp_path_factory.mktemp("ship") / "shipboard18"
    progress = Progress(io.StringIO())
    rep = report.make_report(SHIP, out, progress=progress)
    return rep, read_case(SHIP), before, progress


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny") / "tiny2"
    return report.make_report(TINY, out)


# ----------------------------------------------------------------------------- parsing helpers


def md_tables(text: str) -> dict[str, list[dict[str, str]]]:
    """### title -> rows (header -> cell text) of the pipe table under it."""
    out = {}
    for block in text.split("\n### ")[1:]:
        title, _, body = block.partition("\n")
        lines = [ln for ln in body.splitlines() if ln.startswith("|")]
        split = [[c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", ln)[1:-1]] for ln in lines]
        head, rows = split[0], split[2:]
        out[title.strip()] = [dict(zip(head, r)) for r in rows]
    return out


class _TableParser(HTMLParser):
    """Tables by id: rows of (text, data-value) per header; every <img> src."""

    def __init__(self):
        super().__init__()
        self.tables: dict[str, list[list[tuple[str, str | None]]]] = {}
        self.heads: dict[str, list[str]] = {}
        self.images: list[str] = []
        self._t = self._row = self._cell = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table":
            self._t = a.get("id")
            self.tables[self._t], self.heads[self._t] = [], []
        elif tag == "tr" and self._t:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = ["", a.get("data-value"), tag]
        elif tag == "img":
            self.images.append(a.get("src", ""))

    def handle_data(self, data):
        if self._cell is not None:
            self._cell[0] += data

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append(self._cell)
            self._cell = None
        elif tag == "tr" and self._row is not None:
            if self._row and self._row[0][2] == "th":
                self.heads[self._t] = [c[0] for c in self._row]
            else:
                self.tables[self._t].append([(c[0], c[1]) for c in self._row])
            self._row = None
        elif tag == "table":
            self._t = None


def html_tables(text: str) -> tuple[dict[str, list[dict[str, tuple[str, str | None]]]], list[str]]:
    p = _TableParser()
    p.feed(text)
    return {k: [dict(zip(p.heads[k], r)) for r in rows] for k, rows in p.tables.items()}, p.images


def shown(text: str, value: float, decimals: int) -> bool:
    """``text`` is ``value`` rounded to ``decimals`` (half a unit of the last digit, plus float noise)."""
    return abs(float(text) - value) <= 0.5 * 10.0 ** -decimals + 1e-9


# ----------------------------------------------------------------------------- the files


def test_every_file_is_written_and_the_workbook_untouched(ship):
    rep, _, before, _ = ship
    for name in ("report.html", "report.md", "summary.json", "results.xlsx"):
        assert (rep.out / name).is_file(), name
    assert sorted(p.name for p in (rep.out / "figures").iterdir()) == FIGURES
    for name in FIGURES:
        assert (rep.out / "figures" / name).read_bytes().startswith(PNG_MAGIC), name
    assert sorted(rep.files) == sorted([rep.out / n for n in ("report.html", "report.md", "summary.json",
                                                             "results.xlsx")] + [rep.out / "figures" / f for f in FIGURES])
    # nothing left next to the report: no staging or old folder
    assert [p.name for p in rep.out.parent.iterdir()] == [rep.out.name]
    assert (sha256(SHIP), os.stat(SHIP).st_mtime_ns) == before


def test_progress_shows_every_stage_in_order(ship):
    progress = ship[3]
    text = progress.stream.getvalue()
    finished = [stage for event, stage, *_ in progress.events if event == "done"]
    first = list(dict.fromkeys(finished))
    assert first == list(STAGES)  # read, validate, build, solve, extract, simulate, plot, write
    # reported live: two LPs built, solved and extracted (standard OPF, Case 0), three cases simulated
    assert [finished.count(s) for s in STAGES] == [1, 1, 2, 2, 2, 3, 1, 1]
    for i, stage in enumerate(STAGES, 1):
        assert f"[{i}/{len(STAGES)}] {stage}" in text


def test_summary_json_is_the_case_results(ship):
    rep, *_ = ship
    data = json.loads((rep.out / "summary.json").read_text())
    assert "_results" not in data
    for k, cr in rep.results.items():
        c = data["cases"][k]
        assert c["cost_usd"] == cr.cost_usd
        for g, row in cr.metrics.iterrows():
            assert c["nadir_hz"][g] == row["nadir_hz"] and c["nadir_t_s"][g] == row["nadir_t_s"]
            assert c["rocof_max_hz_s"][g] == row["rocof_max_hz_s"] and c["df_T_mhz"][g] == row["df_T_mhz"]
    s0 = rep.results["0"].dispatch.record()
    assert data["cases"]["0"]["cost_lp_usd"] == s0["cost_usd"] and data["cases"]["0"]["objective"] == s0["objective"]
    c0, c1 = rep.results["0"].cost_usd, rep.results["1"].cost_usd
    assert data["savings_pct"] == pytest.approx(100 * (c1 - c0) / c1, rel=1e-12)  # definition, paper Sec. IV-B


def _keys(d, prefix=""):
    """Every key path of a nested dict (values ignored)."""
    out = set()
    for k, v in d.items():
        out.add(prefix + k)
        if isinstance(v, dict):
            out |= _keys(v, prefix + k + ".")
    return out


def test_summary_json_has_exactly_the_run_commands_contract(tiny, tmp_path):
    run_cases(TINY, cases="all", out=tmp_path)  # what `mgdispatch run --case all --out DIR` writes
    ran = json.loads((tmp_path / "summary.json").read_text())
    ours = json.loads((tiny.out / "summary.json").read_text())
    assert _keys(ours) == _keys(ran)
    assert ours["cases"]["0"]["cost_usd"] == pytest.approx(ran["cases"]["0"]["cost_usd"], rel=1e-9)


# ----------------------------------------------------------------------------- the numbers, read back


def independent_interval_costs(case, cr) -> list[float]:
    """Paper Sec. II/Table II: C_g(P) = a P^2 + b P + c with P in MW, in $/h; a trajectory's cost is
    sum_k sum_g C_g(P_m[k, g]) dt^D / 3600.  Split by the 2.5 s set-point interval of each step."""
    G = case.generators
    P = cr.grid.P_m * case.settings["S_base"]
    rate = (G["a"].to_numpy() * P**2 + G["b"].to_numpy() * P + G["c"].to_numpy()).sum(axis=1)
    dt, dt_S = case.settings["dt_D"], case.settings["dt_S"]
    which = np.floor(cr.grid.t / dt_S + 1e-9).astype(int)
    return [float(rate[which == j].sum() * dt / 3600) for j in range(case.n_slow)]


def test_costs_per_interval_add_up_and_match_an_independent_sum(ship):
    rep, case, *_ = ship
    for k, cr in rep.results.items():
        spans = tables.interval_costs(case, cr)
        assert [(a, b) for a, b, _ in spans] == [(0.0, 2.5), (2.5, 5.0), (5.0, 7.5)]  # paper Sec. IV: T^S
        assert [c for *_, c in spans] == pytest.approx(independent_interval_costs(case, cr), rel=1e-12)
        assert sum(c for *_, c in spans) == pytest.approx(cr.cost_usd, rel=1e-12)


def test_markdown_tables_show_the_case_results(ship):
    rep, case, *_ = ship
    t = md_tables((rep.out / "report.md").read_text())
    costs = {r["case"]: r for r in t["Operation cost (Table II quadratic cost of the simulated P_m)"]}
    assert sorted(costs) == ["0", "1", "2"]
    for k, cr in rep.results.items():
        r = costs[k]
        assert shown(r["cost total [$]"], cr.cost_usd, 4)
        per = independent_interval_costs(case, cr)
        for label, value in zip(("cost 0-2.5 s [$]", "cost 2.5-5 s [$]", "cost 5-7.5 s [$]"), per):
            assert shown(r[label], value, 4), (k, label)
        assert float(r[f"{PAPER} [$]"]) == PUBLISHED[k]
        assert shown(r["difference [$]"], cr.cost_usd - PUBLISHED[k], 4)
        assert shown(r["difference [%]"], 100 * (cr.cost_usd - PUBLISHED[k]) / PUBLISHED[k], 2)
    # the bundled workbook's provenance: load_scale fitted to Case 2, agc_K_I to Case 1 (docs/validation.md)
    assert costs["0"]["ours is"] == "predicted"
    assert costs["1"]["ours is"] == "calibrated (agc_K_I)"
    assert costs["2"]["ours is"] == "calibrated (load_scale)"
    (sav,) = t["Savings of the dynamics-aware OPF"]
    c0, c1 = rep.results["0"].cost_usd, rep.results["1"].cost_usd
    assert shown(sav["ours [%]"], 100 * (c1 - c0) / c1, 2) and float(sav[f"{PAPER} [%]"]) == PUBLISHED_SAVINGS
    nadir = {(r["case"], r["generator"]): r for r in t["Frequency of every generator after the load step"]}
    assert len(nadir) == 3 * len(case.generators)
    for k, cr in rep.results.items():
        for g, m in cr.metrics.iterrows():
            r = nadir[(k, g)]
            assert shown(r["nadir [Hz]"], m["nadir_hz"], 3) and shown(r["nadir at [s]"], m["nadir_t_s"], 2)
            assert shown(r["largest |RoCoF| [Hz/s]"], m["rocof_max_hz_s"], 3)
            assert shown(r["deviation at T [mHz]"], m["df_T_mhz"], 2)
            if math.isnan(m["settling_s"]):
                assert r["settling time [s]"] == "not settled"
            else:
                assert shown(r["settling time [s]"], m["settling_s"], 2)
    # Case 2 has no secondary control: it never settles back (paper Sec. IV-B, Fig. 2c)
    assert all(nadir[("2", g)]["settling time [s]"] == "not settled" for g in case.generators.index)


def test_markdown_lp_vs_simulation_and_provenance(ship):
    rep, case, *_ = ship
    t = md_tables((rep.out / "report.md").read_text())
    gens = list(case.generators.index)
    cr0 = rep.results["0"]
    S = case.settings["S_base"]
    lp_T = cr0.dispatch.results.gen["P_m"].unstack("gen")[gens].to_numpy()[-1] * S
    sim_T = cr0.grid.P_m[-1] * S
    rows = {r["generator"]: r for r in t["Case 0: the LP against the simulation (the paper's Fig. 3 claim)"]}
    for j, g in enumerate(gens):
        assert shown(rows[g]["P_m at T, LP [MW]"], lp_T[j], 4)
        assert shown(rows[g]["P_m at T, simulation [MW]"], sim_T[j], 4)
        assert shown(rows[g]["difference [%]"], 100 * (lp_T[j] - sim_T[j]) / sim_T[j], 3)
    prov = case.provenance_table()["kind"].value_counts()
    total = {r["sheet"]: r for r in t["Data provenance: where the workbook's values come from"]}["all sheets"]
    for kind, n in prov.items():
        assert int(total[kind]) == n, kind
    assert int(total["values"]) == prov.sum()
    assert int(total["calibrated"]) == 2  # load_scale and agc_K_I (docs/validation.md)
    cal = {r["key"]: r for r in t["Calibrated values"]}
    assert sorted(cal) == ["agc_K_I", "load_scale"]
    assert shown(cal["load_scale"]["value"], case.settings["load_scale"], 5)


def test_markdown_metadata_names_the_versions(ship):
    import platform

    from importlib.metadata import version

    rep, *_ = ship
    meta = {r["item"]: r["value"] for r in md_tables((rep.out / "report.md").read_text())["Run metadata"]}
    assert meta["mgdispatch"] == __version__
    assert meta["pyomo"] == version("pyomo") and meta["highspy"] == version("highspy")
    assert meta["Python"].startswith(platform.python_version())
    st = rep.results["0"].dispatch.report
    assert meta["LP solver (Case 0)"].startswith(f"{st.solver} {st.solver_version}")
    assert meta["workbook sha256"] == sha256(SHIP)
    for stage in ("read", "validate", "plot"):
        assert float(meta[f"time {stage} [s]"]) >= 0


def test_html_tables_carry_the_exact_numbers_and_the_same_text(ship):
    rep, *_ = ship
    text = (rep.out / "report.html").read_text()
    tables, images = html_tables(text)
    assert set(tables) == {"costs", "savings", "nadir", "lp_vs_sim", "provenance", "calibrated", "metadata"}
    md = md_tables((rep.out / "report.md").read_text())
    for key, t in rep.tables.items():  # the same text as report.md, cell by cell
        assert [{h: c[0] for h, c in r.items()} for r in tables[key]] == md[t.title], key
    costs = {r["case"][0]: r for r in tables["costs"]}
    for k, cr in rep.results.items():
        assert float(costs[k]["cost total [$]"][1]) == cr.cost_usd  # data-value: full precision
    nadir = {(r["case"][0], r["generator"][0]): r for r in tables["nadir"]}
    for k, cr in rep.results.items():
        for g, m in cr.metrics.iterrows():
            assert float(nadir[(k, g)]["nadir [Hz]"][1]) == m["nadir_hz"]
    # figures embedded: the same PNG bytes as figures/*.png, nothing fetched from outside
    assert len(images) == len(FIGURES)
    embedded = {base64.b64decode(src.split(",", 1)[1]) for src in images}
    assert embedded == {(rep.out / "figures" / f).read_bytes() for f in FIGURES}
    assert all(src.startswith("data:image/png;base64,") for src in images)
    assert not re.search(r"""(src|href)\s*=\s*["'](?!data:)""", text)
    assert "<script" not in text and "<link" not in text and "@import" not in text and "url(" not in text


def test_results_xlsx_holds_inputs_results_and_trajectories(ship):
    rep, case, *_ = ship
    book = pd.read_excel(rep.out / "results.xlsx", sheet_name=None)
    names = set(book)
    assert {"res_gen", "res_bus", "res_line", "res_summary", "res_units"} <= names
    assert {f"input_{s}" for s in ("system", "buses", "lines", "loads", "generators", "events", "agc",
                                   "provenance")} <= names
    assert {"sim_case0", "sim_case1", "sim_case2"} <= names
    assert {f"report_{k}" for k in rep.tables} <= names
    costs = book["report_costs"].set_index("case")
    for k, cr in rep.results.items():
        assert costs.loc[int(k), "cost total [$]"] == pytest.approx(cr.cost_usd, rel=1e-15)
        assert costs.loc[int(k), f"{PAPER} [$]"] == PUBLISHED[k]
    gens = list(case.generators.index)
    for k, cr in rep.results.items():
        sim = book[f"sim_case{k}"]
        assert sim["t"].to_numpy() == pytest.approx(cr.grid.t, abs=1e-12)
        for j, g in enumerate(gens):
            assert sim[f"f_hz[{g}]"].to_numpy() == pytest.approx(cr.grid.f_hz[:, j], rel=1e-15)
            assert sim[f"P_m[{g}]"].to_numpy() == pytest.approx(cr.grid.P_m[:, j], rel=1e-15)
    res = rep.results["0"].dispatch.results.gen
    assert book["res_gen"]["P_m"].to_numpy() == pytest.approx(res["P_m"].to_numpy(), rel=1e-15)
    gen_in = book["input_generators"].set_index("gen")
    # Table II of the paper: a_g = 2.200, 0.850, 1.225, 1.725 $/(MWh)^2 for generators 1-4
    assert gen_in["a"].tolist() == [2.2, 0.85, 1.225, 1.725]
    system = book["input_system"].set_index("name")["value"]
    assert float(system["load_scale"]) == case.settings["load_scale"]
    assert float(system["dt_D"]) == 0.05 and float(system["dt_S"]) == 2.5  # paper Sec. IV


# ----------------------------------------------------------------------------- the workbook's references


def test_the_comparison_is_the_workbooks_references(ship):
    """The shipboard workbook names the paper's four values (sheet references, source "paper Sec. IV-B"):
    summary.json compares with exactly those, and the report says where they come from."""
    rep, *_ = ship
    data = json.loads((rep.out / "summary.json").read_text())
    refs = data["references"]
    assert sorted(refs) == sorted(_PUB)
    for q, spec in _PUB.items():
        assert (refs[q]["value"], refs[q]["source"]) == (spec["value"], spec["source"]), q
        assert refs[q]["difference"] == pytest.approx(refs[q]["ours"] - spec["value"], abs=1e-15)
    for k in "012":
        assert refs[f"case{k}_cost_usd"]["ours"] == data["cases"][k]["cost_usd"]
    assert refs["savings_pct"]["ours"] == data["savings_pct"]
    text = (rep.out / "report.md").read_text()
    assert f"100 (cost 1 - cost 0) / cost 1; {PAPER} reports {PUBLISHED_SAVINGS:g} %." in text


def test_a_workbook_without_references_is_compared_with_nothing(ship, tmp_path, monkeypatch):
    """The shipboard workbook with its references sheet emptied: no reference column, no published
    marker, no comparison sentence, no ``references`` in summary.json.  The shipboard run is reused
    (only the workbook's references differ, and they change no number)."""
    from mgdispatch.data.records import write_case
    from mgdispatch.studies.run import compare_references

    rep, *_ = ship
    bare = read_case(SHIP)
    bare.tables["references"] = bare.references.iloc[:0]
    bare.tables["provenance"] = bare.provenance[bare.provenance["sheet"] != "references"].reset_index(drop=True)
    workbook = write_case(bare, tmp_path / "shipboard18.xlsx")
    assert read_case(workbook).references.empty

    def reuse(path, cases="all", case=None, **kw):
        return dataclasses.replace(rep.summary, timings_s=dict(rep.summary.timings_s),
                                   references=compare_references(case, rep.summary))

    monkeypatch.setattr(report, "run_cases", reuse)
    out = report.make_report(workbook, tmp_path / "rep")
    data = json.loads((out.out / "summary.json").read_text())
    assert "references" not in data and data["cases"]["0"]["cost_usd"] == rep.results["0"].cost_usd
    text = (out.out / "report.md").read_text()
    t = md_tables(text)
    (cost_head, *_), (sav,) = t["Operation cost (Table II quadratic cost of the simulated P_m)"], \
        t["Savings of the dynamics-aware OPF"]
    assert list(cost_head) == ["case", "what", "cost 0-2.5 s [$]", "cost 2.5-5 s [$]", "cost 5-7.5 s [$]",
                               "cost total [$]", "ours is"]
    assert list(sav) == ["quantity", "ours [%]", "ours is"]
    results = text.split("## Frequency")[0]  # the cost section (the paths and timings below hold anything)
    assert "reports" not in results and "reference column" not in results and "off target" not in results
    assert f"{PUBLISHED['0']:g}" not in results and f"{PUBLISHED_SAVINGS:g}" not in results  # ours: 1.3212, 7.93
    html_t, _ = html_tables((out.out / "report.html").read_text())
    assert list(html_t["costs"][0]) == list(cost_head)
    fig = figures.fig_comparison(out.summary, out.case)
    assert legend_texts(fig.axes[0]) == ["ours (simulated)"] and len(fig.axes[0].containers) == 1


# ----------------------------------------------------------------------------- figures


def legend_texts(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_frequency_figures_have_one_line_per_generator(ship):
    rep, case, *_ = ship
    gens = list(case.generators.index)
    for k, cr in rep.results.items():
        fig = figures.fig_frequency(case, cr)
        (ax,) = fig.axes
        assert ax.get_xlabel() == "time t [s]" and ax.get_ylabel() == "frequency f [Hz]"
        assert ax.get_title().startswith(f"Fig. 2{'abc'[int(k)]}: Case {k}")
        assert len(ax.get_lines()) == len(gens) + 1  # every generator, and the 60 Hz reference
        assert legend_texts(ax) == [f"generator {g}" for g in gens] + ["nominal 60 Hz"]
        for j, line in enumerate(ax.get_lines()[:-1]):
            assert np.array_equal(line.get_ydata(), cr.sim.f_hz[:, j])


def test_setpoint_figure_has_lp_power_setpoints_and_simulation_per_generator(ship):
    rep, case, *_ = ship
    gens = list(case.generators.index)
    cr0 = rep.results["0"]
    fig = figures.fig_setpoints(case, cr0)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == len(gens) == 4  # Fig. 3 (a)-(d): the shipboard case has 4 generators
    lp = cr0.dispatch.results.gen
    S = case.settings["S_base"]
    for j, (ax, g) in enumerate(zip(axes, gens)):
        assert ax.get_title() == f"({'abcd'[j]}) generator {g}"
        assert ax.get_xlabel() == "time t [s]" and ax.get_ylabel() == "power [MW]"
        lines = ax.get_lines()
        assert len(lines) == 3
        assert legend_texts(ax) == ["P_m, LP", "set-point P_r, LP", "P_m, simulation"]
        assert np.allclose(lines[0].get_ydata(), lp.xs(g, level="gen")["P_m"].to_numpy() * S, rtol=1e-14)
        assert np.allclose(lines[1].get_ydata(), lp.xs(g, level="gen")["P_r"].to_numpy() * S, rtol=1e-14)
        assert np.allclose(lines[2].get_ydata(), cr0.sim.P_m[:, j] * S, rtol=1e-14)


def test_comparison_figure_shows_cost_and_nadir_of_the_three_cases(ship):
    rep, *_ = ship
    fig = figures.fig_comparison(rep.summary, rep.case)
    cost, nadir = fig.axes
    assert cost.get_ylabel() == "operation cost [$]" and nadir.get_ylabel() == "largest drop below 60 Hz [mHz]"
    assert legend_texts(cost) == ["ours (simulated)", PAPER]  # the workbook's references, labelled by their source
    ours, paper = (list(c) for c in cost.containers)
    assert [b.get_height() for b in ours] == pytest.approx([rep.results[k].cost_usd for k in "012"])
    assert [b.get_height() for b in paper] == [PUBLISHED[k] for k in "012"]
    (drops,) = nadir.containers
    lowest = [rep.results[k].metrics["nadir_hz"].min() for k in "012"]
    assert [b.get_height() for b in drops] == pytest.approx([1e3 * (60 - f) for f in lowest])
    assert [t.get_text() for t in cost.get_xticklabels()] == ["Case 0", "Case 1", "Case 2"]


def test_figures_use_the_object_api_not_pyplot(ship):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    rep, case, *_ = ship
    for fig in figures.build_figures(case, rep.summary).values():
        assert isinstance(fig.canvas, FigureCanvasAgg)
    for module in (figures, tables, report):  # no global figure state anywhere in the report
        assert "pyplot" not in Path(module.__file__).read_text()


# ----------------------------------------------------------------------------- atomic write


def _staging_leftovers(parent: Path) -> list[str]:
    return [p.name for p in parent.iterdir() if _fs.TMP_TAG in p.name or _fs.OLD_TAG in p.name]


@pytest.fixture
def previous(tiny, tmp_path):
    """A previous report in tmp_path/rep and its file hashes."""
    target = tmp_path / "rep"
    shutil.copytree(tiny.out, target)
    return target, snapshot(target)


def _raise(exc):
    def f(*a, **k):
        raise exc
    return f


@pytest.mark.parametrize("module, where, exc", [(figures, "fig_setpoints", RuntimeError("injected plot failure")),
                                                (report, "write_page", KeyboardInterrupt()),
                                                (report, "input_sheets", OSError(28, "No space left on device"))])
def test_a_failure_mid_report_keeps_the_previous_report(previous, monkeypatch, module, where, exc):
    target, before = previous
    monkeypatch.setattr(module, where, _raise(exc))
    with pytest.raises(type(exc)):
        report.make_report(TINY, target)
    assert snapshot(target) == before
    assert _staging_leftovers(target.parent) == []


def test_a_failed_final_rename_puts_the_previous_report_back(previous, monkeypatch):
    target, before = previous
    real = os.rename

    def rename(src, dst):
        if _fs.TMP_TAG in Path(src).name:  # the new report moving in
            raise OSError(13, "Permission denied (injected)")
        return real(src, dst)

    monkeypatch.setattr(os, "rename", rename)
    with pytest.raises(OSError, match="injected"):
        report.make_report(TINY, target)
    assert snapshot(target) == before
    assert _staging_leftovers(target.parent) == []


def test_a_new_report_replaces_the_previous_one(previous):
    target, before = previous
    (target / "summary.json").write_text("{}")  # a stale file of the previous report
    rep = report.make_report(TINY, target)
    assert json.loads((target / "summary.json").read_text())["cases"]["0"]["cost_usd"] == rep.results["0"].cost_usd
    assert set(snapshot(target)) == set(before)
    assert _staging_leftovers(target.parent) == []


def test_a_folder_with_other_files_is_never_replaced(tmp_path):
    target = tmp_path / "mine"
    target.mkdir()
    (target / "notes.txt").write_text("keep me")
    with pytest.raises(report.ReportError, match="notes.txt"):
        report.make_report(TINY, target)
    assert (target / "notes.txt").read_text() == "keep me" and sorted(os.listdir(target)) == ["notes.txt"]
    assert _staging_leftovers(tmp_path) == []


def test_an_unwritable_target_is_a_clear_error_before_the_run(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    progress = Progress(io.StringIO())
    with pytest.raises(report.ReportError, match="is a file, not a folder"):
        report.make_report(TINY, blocker / "rep", progress=progress)
    assert progress.events == []  # refused before reading or solving anything


def test_the_default_folder_is_reports_slash_the_workbook_stem():
    assert report.default_out(SHIP) == Path("reports") / "shipboard18"


# ----------------------------------------------------------------------------- a real browser


def find_browser() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


def headless(browser: str, url: str, profile: Path) -> subprocess.CompletedProcess:
    cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--disable-extensions", f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
           "--virtual-time-budget=10000", "--dump-dom", url]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180)


CONSOLE = re.compile(r'CONSOLE[^\]]*\] "(.*)", source:')
CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"
# Runs first in a COPY of the page (the report itself has no script): records errors and CSP
# violations, and on load writes what it found into the DOM, which --dump-dom prints.
HARNESS = """<script>
window.__errors = [];
window.addEventListener('error', e => __errors.push('error: ' + (e.message || (e.target && e.target.src) || e.type)), true);
document.addEventListener('securitypolicyviolation', e => __errors.push('csp: ' + e.blockedURI + ' ' + e.violatedDirective));
const _err = console.error; console.error = (...a) => { __errors.push('console: ' + a.join(' ')); _err(...a); };
window.addEventListener('load', () => {
  const r = {images: [...document.images].map(i => [i.complete, i.naturalWidth, i.naturalHeight]),
             tables: [...document.querySelectorAll('table')].map(t => [t.id, t.rows.length, t.getBoundingClientRect().height]),
             errors: __errors};
  const pre = document.createElement('pre'); pre.id = '__check'; pre.textContent = JSON.stringify(r);
  document.body.appendChild(pre);
});
</script>"""


def probe_in_browser(browser: str, page_path: Path, tmp_path: Path) -> tuple[str, dict]:
    """Open a report as written (it must log nothing: it has no script, so any message is an error),
    then a copy with HARNESS (the CSP relaxed for inline scripts only; images still data: only);
    return what the first printed of the DOM and what the harness found (images, tables, errors)."""
    page = page_path.read_text(encoding="utf-8")
    res = headless(browser, page_path.as_uri(), tmp_path / "profile1")
    assert res.returncode == 0, res.stderr[-2000:]
    assert CONSOLE.findall(res.stderr) == []
    dom = res.stdout
    assert CSP in page
    probe = page.replace(CSP, CSP + "; script-src 'unsafe-inline'").replace("<head>", "<head>" + HARNESS, 1)
    (tmp_path / "probe.html").write_text(probe, encoding="utf-8")
    res = headless(browser, (tmp_path / "probe.html").as_uri(), tmp_path / "profile2")
    assert res.returncode == 0, res.stderr[-2000:]
    m = re.search(r'<pre id="__check">(.*?)</pre>', res.stdout, flags=re.S)
    assert m, res.stdout[-2000:]
    found = json.loads(html.unescape(m.group(1)))
    assert found["errors"] == [] and CONSOLE.findall(res.stderr) == []
    return dom, found


@pytest.mark.optional
def test_the_html_renders_in_a_headless_browser_without_errors(ship, tmp_path):
    browser = find_browser()
    if browser is None:
        pytest.skip("no chromium/chrome on PATH (Debian: apt-get install chromium)")
    rep, case, *_ = ship
    dom, found = probe_in_browser(browser, rep.out / "report.html", tmp_path)
    assert "<table" in dom and dom.count("<img") == len(FIGURES)
    assert len(found["images"]) == len(FIGURES)
    for complete, w, h in found["images"]:
        assert complete and w > 0 and h > 0
    tables = {t[0]: t for t in found["tables"]}
    assert set(tables) == set(rep.tables)
    assert tables["nadir"][1] == 1 + 3 * len(case.generators)  # header + every (case, generator)
    assert all(height > 0 for _, _, height in found["tables"])


def test_the_readme_shows_a_picture_of_the_report():
    text = (ROOT / "README.md").read_text()
    assert "(docs/report_screenshot.png)" in text
    assert (ROOT / "docs" / "report_screenshot.png").read_bytes().startswith(PNG_MAGIC)


def test_a_report_that_follows_another_reuses_its_results_where_no_study_reads_the_change(tmp_path, monkeypatch):
    """make_report(reuse=...) (`report --watch`): a save that changed only a provenance source and a
    notes cell writes the report again from the previous results (no solve: run_cases may not be called),
    with the new text; a changed load is solved again."""
    import openpyxl

    import mgdispatch.report.write as write

    first = write.make_report(TINY, tmp_path / "rep")
    wb_path = tmp_path / "tiny.xlsx"
    shutil.copyfile(TINY, wb_path)
    wb = openpyxl.load_workbook(wb_path)
    wb["provenance"]["D2"] = "the engineer's <new> source"
    header = [c.value for c in wb["loads"][1]]
    wb["loads"].cell(row=2, column=header.index("notes") + 1, value="checked on board")
    wb.save(wb_path)
    calls = []
    real = write.run_cases
    monkeypatch.setattr(write, "run_cases", lambda *a, **k: calls.append(1) or real(*a, **k))
    again = write.make_report(wb_path, tmp_path / "rep", reuse=first)
    assert again.reused and calls == [] and again.summary is first.summary
    echoed = pd.read_excel(tmp_path / "rep" / "results.xlsx", sheet_name="input_provenance")
    assert "the engineer's <new> source" in set(echoed["source"])  # the report's inputs are the new ones
    wb = openpyxl.load_workbook(wb_path)
    wb["loads"].cell(row=2, column=header.index("P_d") + 1, value=11.0)
    wb.save(wb_path)
    third = write.make_report(wb_path, tmp_path / "rep", reuse=again)
    assert not third.reused and calls == [1]
    assert third.summary.cases["0"].cost_usd > first.summary.cases["0"].cost_usd  # 10 -> 11 MW of load


def test_rows_in_another_order_are_not_reused(tmp_path):
    """Swapping tiny2's two generator rows changes no value, but the first generator is the reference
    machine where system.ref_gen is blank: the studies run again (make_report's reuse says no)."""
    import openpyxl

    from mgdispatch.data.validate import read_case
    from mgdispatch.data.diff import cases_read_the_same

    path = tmp_path / "swapped.xlsx"
    shutil.copyfile(TINY, path)
    wb = openpyxl.load_workbook(path)
    ws = wb["generators"]
    first, second = ([c.value for c in ws[r]] for r in (2, 3))
    for col, (a, b) in enumerate(zip(first, second), start=1):
        ws.cell(row=2, column=col, value=b)
        ws.cell(row=3, column=col, value=a)
    wb.save(path)
    before, after = read_case(TINY), read_case(path)
    assert list(after.generators.index) == list(before.generators.index)[::-1]
    assert not cases_read_the_same(before, after) and cases_read_the_same(before, read_case(TINY))
