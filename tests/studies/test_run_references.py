"""The published values a report compares with are data of the workbook (sheet ``references``).

Nothing in the package knows a published number: a comparison (a column, a row, a bar, a sentence,
an entry of summary.json, a calibration target) appears only for the quantities a workbook names,
labelled with the workbook's own ``source`` text, escaped like every other workbook text.  The
shipboard workbook's references (the paper's) are checked in tests/studies/paper/test_cases.py and
tests/report/test_write.py; here the 2-bus data_xlsx/tiny2.xlsx (~3 s a report), which names none.
"""
from __future__ import annotations

import html
import json
import re

import openpyxl
import pytest

from conftest import ROOT, SHIP, TINY
from mgdispatch.cli import main
from mgdispatch.data.case import Reference
from mgdispatch.data.records import case_from_records, records_of, write_case
from mgdispatch.data.validate import read_case
from mgdispatch.report import figures
from mgdispatch.report.render import md_text
from mgdispatch.report.write import make_report
from mgdispatch.studies.paper.calibrate import Calibrated, calibrate
from mgdispatch.studies.run import REFERENCE_QUANTITIES, run_cases
from mgdispatch.data.schema import SHEETS
from mgdispatch.errors import WorkbookError

#: A source that is markup in Markdown and HTML and mathtext in a figure.
HOSTILE = "=1+1 <img src=x onerror=alert(1)> [a](javascript:b) | *x* $\\undefined$ & Co"
OTHER = "MATPOWER case9 AC OPF"


def with_references(path, refs, *, events=True, name="refs"):
    """A copy of tiny2 at ``path`` whose references sheet holds ``refs`` (quantity -> (value, source))."""
    rec = records_of(read_case(TINY))
    rec["references"] = [dict(quantity=q, value=v, source=s) for q, (v, s) in refs.items()]
    if not events:
        rec["events"] = []
        rec["provenance"] = [p for p in rec["provenance"] if p["sheet"] != "events"]
    return write_case(case_from_records(rec, name), path)


def run_cli(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    return code, out, err


def test_reference_is_the_workbooks_row_or_none(tmp_path):
    tiny = read_case(TINY)
    assert tiny.references.empty and list(tiny.references.columns) == ["value", "source", "notes"]
    assert all(tiny.reference(q) is None for q in REFERENCE_QUANTITIES)
    case = read_case(with_references(tmp_path / "r.xlsx", {"case0_cost_usd": (0.5, OTHER)}))
    ref = case.reference("case0_cost_usd")
    assert isinstance(ref, Reference) and ref == (0.5, OTHER) and isinstance(ref.value, float)
    assert case.reference("case1_cost_usd") is None
    # every quantity the schema allows is one the run knows how to compare
    (col,) = [c for c in SHEETS["references"].columns if c.name == "quantity"]
    assert set(col.choices) == set(REFERENCE_QUANTITIES)


# ----------------------------------------------------------------------------- calibrate


@pytest.mark.parametrize("refs, missing", [({}, ["case2_cost_usd", "case1_cost_usd"]),
                                           ({"case2_cost_usd": (0.5, OTHER)}, ["case1_cost_usd"])])
def test_calibrate_without_the_target_rows_is_refused(refs, missing, tmp_path, capsys):
    src = with_references(tmp_path / "in.xlsx", refs) if refs else TINY
    out = tmp_path / "out.xlsx"
    code, _, err = run_cli(["calibrate", src, "-o", out], capsys)
    assert code == 1  # a workbook error (README: 1 bad input)
    assert "references" in err and "calibrate" in err
    for q in ("case2_cost_usd", "case1_cost_usd"):  # the missing rows named, and only those
        assert (f"`{q}`" in err) == (q in missing), err
    assert not out.exists()


def test_the_calibrated_provenance_names_the_references_source():
    """The text `mgdispatch calibrate` writes is the shipboard workbook's (tests/expected)."""
    expected = json.loads((ROOT / "tests" / "expected" / "shipboard18.json").read_text())["calibrated"]
    for setting, target in (("load_scale", 1.249), ("agc_K_I", 1.435)):
        c = Calibrated(setting, 1.0, target, target, 5, "paper Sec. IV-B")
        assert c.source.startswith(expected[setting]["provenance"]), c.source


def test_calibrate_refuses_the_shipboard_case_without_references_before_simulating(monkeypatch):
    from mgdispatch.studies.paper import calibrate as cal

    case = read_case(SHIP)
    case.tables["references"] = case.references.iloc[:0]
    monkeypatch.setattr(cal, "case2", lambda *a, **k: pytest.fail("simulated before checking the targets"))
    with pytest.raises(WorkbookError, match="case2_cost_usd.*case1_cost_usd"):
        calibrate(case)


# ----------------------------------------------------------------------------- the report


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    """tiny2 with references from two sources (one of them markup) and no events (no disturbance)."""
    folder = tmp_path_factory.mktemp("refs")
    wb = with_references(folder / "refs.xlsx", {"case0_cost_usd": (0.5, HOSTILE), "case1_cost_usd": (0.6, OTHER),
                                                "savings_pct": (5.0, HOSTILE)}, events=False)
    return make_report(wb, folder / "rep")


def md_unescape(text: str) -> str:
    return re.sub(r"\\([!-/:-@\[-`{-~])|&(#[0-9]+|[a-z]+);",
                  lambda m: m.group(1) if m.group(1) else html.unescape(m.group(0)), text)


def test_references_appear_for_the_named_quantities_only(hostile):
    data = json.loads((hostile.out / "summary.json").read_text())
    refs = data["references"]
    assert sorted(refs) == ["case0_cost_usd", "case1_cost_usd", "savings_pct"]  # case2 is not named
    assert refs["case0_cost_usd"]["source"] == HOSTILE and refs["case0_cost_usd"]["value"] == 0.5
    assert refs["case1_cost_usd"]["ours"] == data["cases"]["1"]["cost_usd"]
    costs = hostile.tables["costs"]
    labels = costs.labels
    assert f"{HOSTILE} [$]" in labels and f"{OTHER} [$]" in labels  # one column per source, headed by it
    by_case = {r[0]: dict(zip(labels, r)) for r in costs.rows}
    assert by_case["0"][f"{HOSTILE} [$]"] == 0.5 and by_case["0"][f"{OTHER} [$]"] is None
    assert by_case["1"][f"{OTHER} [$]"] == 0.6
    assert by_case["2"][f"{HOSTILE} [$]"] is None and by_case["2"]["difference [$]"] is None


def test_a_reference_source_is_escaped_in_markdown_html_and_figures(hostile):
    md = (hostile.out / "report.md").read_text()
    assert "<img" not in md and "](javascript:" not in md
    assert md_text(f"{HOSTILE} [$]") in md and md_text(f"{HOSTILE} reports 5 %.") in md
    assert md_unescape(md_text(f"{HOSTILE} [$]")) == f"{HOSTILE} [$]"
    page = (hostile.out / "report.html").read_text()
    assert "<img src=x" not in page and html.escape(f"{HOSTILE} [$]") in page
    fig = figures.fig_comparison(hostile.summary, hostile.case)
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == ["ours (simulated)", HOSTILE.replace("$", r"\$"), OTHER]
    figures.figure_png(fig)  # drawn: the $...$ is no mathtext
    assert (hostile.out / "figures" / "fig4_case_comparison.png").is_file()
    ws = openpyxl.load_workbook(hostile.out / "results.xlsx")["report_costs"]
    (head,) = [c for c in ws[1] if c.value == f"{HOSTILE} [$]"]
    assert head.data_type == "s"  # text, not a formula


def test_a_workbook_without_events_reports_a_flat_frequency(hostile):
    nadir = hostile.tables["nadir"]
    assert nadir.rows and all(r[2] == pytest.approx(60.0) for r in nadir.rows)


def test_the_cli_prints_a_comparison_only_for_named_references(hostile, tmp_path, capsys):
    code, out, _ = run_cli(["-q", "report", TINY, "--out", tmp_path / "rep"], capsys)
    assert code == 0 and "case 0: cost $" in out
    assert "paper" not in out and "(" not in out.split("wrote")[0]  # no reference, nothing beside our numbers
    code, out, _ = run_cli(["run", hostile.case.source, "--case", "0"], capsys)
    assert code == 0 and f"({HOSTILE} $0.5, " in out


# ----------------------------------------------------------------------------- the standard OPF alone


def test_report_case_opf_shows_the_standard_opf_and_no_frequency(tmp_path, capsys):
    code, out, err = run_cli(["report", TINY, "--case", "opf", "--out", tmp_path / "rep"], capsys)
    assert code == 0, err
    rep = tmp_path / "rep"
    data = json.loads((rep / "summary.json").read_text())
    assert list(data["cases"]) == ["opf"] and "references" not in data
    opf = data["cases"]["opf"]
    text = (rep / "report.md").read_text()
    assert "## Standard OPF" in text and f"| {opf['cost_usd_per_h']:.4f} |" in text
    for g, p in opf["P_g_MW"].items():
        assert re.search(rf"\| {g} \| [^|]+ \| {p:.4f} \| {opf['Q_g_MVAr'][g]:.4f} \|", text), g
    assert "## Frequency" not in text and "nadir" not in text and "## Operation cost" not in text
    assert "reference" not in text.split("## Data provenance")[0]
    assert not (rep / "figures").exists() and "<img" not in (rep / "report.html").read_text()
    assert f"standard OPF: cost {opf['cost_usd_per_h']:.4f} $/h, losses" in out
    assert "[7/8] plot" not in err  # nothing to plot


def test_report_case_opf_compares_with_an_opf_reference(tmp_path):
    wb = with_references(tmp_path / "opf.xlsx", {"opf_cost_usd_per_h": (200.0, OTHER), "case0_cost_usd": (1.0, OTHER)})
    rep = make_report(wb, tmp_path / "rep", cases="opf")
    ref = rep.summary.to_json()["references"]
    assert list(ref) == ["opf_cost_usd_per_h"]  # case0 is named but not run: not compared
    ours = rep.summary.cases["opf"].cost_usd_per_h
    assert ref["opf_cost_usd_per_h"]["difference"] == pytest.approx(ours - 200.0)
    (row,) = [dict(zip(rep.tables["opf"].labels, r)) for r in rep.tables["opf"].rows]
    assert row[f"{OTHER} [$/h]"] == 200.0 and row["difference [$/h]"] == pytest.approx(ours - 200.0)
    assert f"| {OTHER} [$/h] |" in (rep.out / "report.md").read_text()
    # the same comparison as `mgdispatch run --case opf`
    assert {q: c.to_json() for q, c in run_cases(wb, cases="opf").references.items()} == ref
