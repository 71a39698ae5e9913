"""mgdispatch.report.compare: two workbooks or run folders, what changed and what it did.

The shipboard case is solved twice in this file (about 20 s each): once for the base report folder
(module fixture ``base``, the bundled workbook through make_report) and once for the README's D4 edit
(module fixture ``d4``, the edited copy run by compare itself against the base folder).  Every other
comparison reads those back, or runs the 2-bus data_xlsx/tiny2.xlsx (about 3 s a run).
"""
from __future__ import annotations

import html
import json
import re
import shutil
import zipfile
from pathlib import Path

import openpyxl
import pytest
from conftest import SHIP, TINY, find_row

import mgdispatch.report.compare as cmp
from mgdispatch.data.diff import RUN_FOLDER, WORKBOOK
from mgdispatch.errors import WorkbookError
from mgdispatch.report.compare import (SAVINGS_CASE, SECURED, Findings, compare, compare_findings,
                                       default_compare_out)
from mgdispatch.report.render import md_text
from mgdispatch.report.write import ReportError, make_report

#: README.md, "A 5-minute tour", step 4: the costs of Cases 0, 1, 2 and Case 0's savings before the
#: D4 edit (the README's table: $1.3212 / $1.4350 / $1.2490, 7.93 %) and after it ("about $1.415 /
#: $1.535 / $1.335", 7.80 %).  "About": each is asserted to the decimals the README states.
README_BEFORE = {"0": 1.3212, "1": 1.4350, "2": 1.2490}
README_AFTER = {"0": 1.415, "1": 1.535, "2": 1.335}
README_SAVINGS = (7.93, 7.80)
#: The tolerance of a value the README gives to 3 decimals (the brief of issue 29: 0.0006), to 4
#: decimals (half a unit of the 4th) and a percentage to 2 decimals (half a unit of the 2nd).
TOL_3, TOL_4, TOL_PCT = 0.0006, 0.00005, 0.005


def readme_d4_edit(wb):
    """README.md, "A 5-minute tour", step 2, verbatim: load D4's P_d (column C) from 4.0 to 5.0 MW."""
    for row in wb["loads"].iter_rows(min_row=2):
        if row[0].value == "D4":
            row[2].value = 5.0  # column C: P_d [MW]


def edited(src: Path, dst: Path, edit) -> Path:
    shutil.copy(src, dst)
    wb = openpyxl.load_workbook(dst)
    edit(wb)
    wb.save(dst)
    return dst


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """The bundled workbook's report folder (a run folder with the echoed inputs): solve 1 of 2."""
    return make_report(SHIP, tmp_path_factory.mktemp("base") / "shipboard18")


@pytest.fixture(scope="module")
def d4(base, tmp_path_factory):
    """compare(base folder, the README's D4 copy): solve 2 of 2, run_cases watched (only B is run)."""
    folder = tmp_path_factory.mktemp("d4")
    workbook = edited(SHIP, folder / "my_ship.xlsx", readme_d4_edit)
    calls = []
    real = cmp.run_cases
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cmp, "run_cases", lambda wb, **kw: calls.append(Path(wb)) or real(wb, **kw))
        c = compare(base.out, workbook, out=folder / "cmp")
    return c, workbook, calls


def no_solving(monkeypatch):
    def refuse(*a, **kw):
        raise AssertionError("run_cases called for a run folder")
    monkeypatch.setattr(cmp, "run_cases", refuse)


def test_the_readme_d4_edit_is_that_one_cell_with_the_readmes_costs(d4):
    c, workbook, calls = d4
    assert calls == [workbook]  # the run folder A was not solved again
    assert (c.a.kind, c.b.kind) == (RUN_FOLDER, WORKBOOK)
    row = find_row(openpyxl.load_workbook(SHIP)["loads"], "load_id", "D4")
    (cell,) = c.inputs.changed
    assert (cell.sheet, cell.key, cell.column, cell.a, cell.b) == ("loads", "D4", "P_d", 4.0, 5.0)  # README's edit
    assert cell.cell == f"loads!C{row}" and cell.cell_a is None  # a run folder has no cells
    assert not c.inputs.added and not c.inputs.removed
    for k in ("0", "1", "2"):
        q = c.quantity(k, "cost_usd")
        assert q.a == pytest.approx(README_BEFORE[k], abs=TOL_4), k
        assert q.b == pytest.approx(README_AFTER[k], abs=TOL_3), k
        assert q.difference == pytest.approx(q.b - q.a)
    s = c.quantity(SAVINGS_CASE, "savings_pct")
    assert (s.a, s.b) == (pytest.approx(README_SAVINGS[0], abs=TOL_PCT), pytest.approx(README_SAVINGS[1], abs=TOL_PCT))
    # 12 rows: the bundled ship's 4 generators x 3 set-point intervals (T = 7.5 s, dt_S = 2.5 s)
    assert len(c.dispatch) == 12 and {(d.start_s, d.end_s) for d in c.dispatch} == {(0, 2.5), (2.5, 5), (5, 7.5)}
    # more load, more generation: Case 0's total set-point rises in every interval after the first
    for t0 in (2.5, 5.0):
        rows = [d for d in c.dispatch if d.start_s == t0]
        assert sum(d.setpoint_b - d.setpoint_a for d in rows) > 0.9  # D4 +1 MW x load_scale 1.011, less losses
    assert not c.verdicts and not c.notes


def test_the_folder_holds_the_changes_and_differences_in_every_format(d4):
    c, _, _ = d4
    assert sorted(p.name for p in c.out.iterdir()) == ["report.html", "report.md", "results.xlsx", "summary.json"]
    data = json.loads((c.out / "summary.json").read_text())["compare"]
    (cell,) = [x for s in data["inputs"]["sheets"] for x in s["changed"]]
    assert cell["cell"] == c.inputs.changed[0].cell and (cell["a"], cell["b"]) == (4.0, 5.0)
    costs = {q["case"]: q for q in data["cases"] if q["quantity"] == "cost_usd"}
    assert costs["0"]["b"] == c.quantity("0", "cost_usd").b
    md = (c.out / "report.md").read_text()
    assert c.inputs.changed[0].cell in md and "P\\_d" not in md and "| P_d |" in md
    page = (c.out / "report.html").read_text()
    assert '<table id="cells">' in page and '<table id="dispatch">' in page
    wb = openpyxl.load_workbook(c.out / "results.xlsx")
    assert {"compare_cells", "compare_cases", "compare_dispatch"} <= set(wb.sheetnames)
    ws = wb["compare_cells"]
    assert [v.value for v in ws[2]][:3] == ["loads", "D4", "P_d"]


def test_a_run_folder_against_itself_reports_no_change(base, tmp_path, monkeypatch):
    no_solving(monkeypatch)
    c = compare(base.out, base.out, out=tmp_path / "self")
    assert c.inputs.same and not c.notes
    assert c.quantities and all(q.difference in (0.0, None) for q in c.quantities)
    assert all(q.a == q.b for q in c.quantities)
    assert c.dispatch and all(d.setpoint_a == d.setpoint_b and d.p_m_a == d.p_m_b for d in c.dispatch)


def test_a_run_folder_stands_in_for_its_workbook(base, d4, tmp_path, monkeypatch):
    """compare(workbook, B) and compare(its report folder, B) find the same: run_cases answers the
    workbooks from the two runs already made (the base report's and the D4 comparison's), so nothing
    is solved here; the folder side never asks."""
    c_d4, workbook, _ = d4
    runs = {SHIP: base.summary, workbook: c_d4.b.summary}
    asked = []
    monkeypatch.setattr(cmp, "run_cases", lambda wb, **kw: asked.append(Path(wb)) or runs[Path(wb)])
    by_workbook = compare(SHIP, workbook, out=tmp_path / "wb")
    by_folder = compare(base.out, workbook, out=tmp_path / "folder")
    assert asked == [SHIP, workbook, workbook]
    assert by_workbook.quantities == by_folder.quantities
    # the folder's trajectories as results.xlsx holds them: openpyxl writes 15-16 significant digits
    assert len(by_workbook.dispatch) == len(by_folder.dispatch) == 12  # 4 generators x 3 intervals
    for x, y in zip(by_workbook.dispatch, by_folder.dispatch):
        assert (x.generator, x.start_s) == (y.generator, y.start_s)
        assert (x.setpoint_a, x.setpoint_b, x.p_m_a, x.p_m_b) == pytest.approx((y.setpoint_a, y.setpoint_b, y.p_m_a,
                                                                                y.p_m_b), rel=1e-12)
    strip = [(x.sheet, x.key, x.column, x.a, x.b, x.cell) for x in by_workbook.inputs.changed]
    assert strip == [(x.sheet, x.key, x.column, x.a, x.b, x.cell) for x in by_folder.inputs.changed]
    assert by_workbook.inputs.changed[0].cell_a == by_workbook.inputs.changed[0].cell  # the workbook has cells
    assert not by_folder.inputs.added and not by_folder.inputs.removed


def test_a_folder_without_a_study_is_said_so(base, tmp_path, monkeypatch):
    """--case security against folders of Cases 0-2, and a mgdispatch run folder (no echoed inputs)."""
    no_solving(monkeypatch)
    c = compare(base.out, base.out, out=tmp_path / "sec", cases="security")
    assert [n for n in c.notes if "no security study" in n] and len(c.notes) == 2  # A and B
    assert "no security study" in (c.out / "report.md").read_text()
    run = tmp_path / "run"
    shutil.copytree(base.out, run)
    wb = openpyxl.load_workbook(run / "results.xlsx")
    for name in [n for n in wb.sheetnames if n.startswith("input_") or n.startswith("report_")]:
        del wb[name]  # what mgdispatch run writes: res_*, sim_case*
    wb.save(run / "results.xlsx")
    for extra in ("report.html", "report.md", "figures"):
        shutil.rmtree(run / extra) if (run / extra).is_dir() else (run / extra).unlink()
    c = compare(base.out, run, out=tmp_path / "noecho")
    assert c.inputs is None and any("echoes no inputs" in n for n in c.notes)
    assert all(q.difference in (0.0, None) for q in c.quantities) and c.dispatch


def test_security_verdicts_side_by_side():
    """Two security blocks of the shape studies.security.study.SecuritySummary.to_json writes (the
    numbers are made up here): a verdict that changes, one that holds, a scenario one side lacks."""
    def summary(trip_secure: bool, nadir: float, extra: bool) -> dict:
        scen = [{"id": "base", "secure": True, "nadir_hz": 59.9, "shed_mw": 0.0},
                {"id": "trip_2", "secure": trip_secure, "nadir_hz": nadir, "shed_mw": 0.0}]
        return {"cases": {}, "security": {"scenarios": scen + ([{"id": "x", "secure": True}] if extra else []),
                                          "baselines": {"0": [{"id": "trip_2", "secure": False, "nadir_hz": 59.3,
                                                               "shed_mw": 1.5}]},
                                          "cost_of_security_usd": 0.1 if trip_secure else 0.0}}

    a, b = Findings.from_json(summary(False, 59.45, True)), Findings.from_json(summary(True, 59.51, False))
    qs, _, vs, notes = compare_findings(a, b)
    by = {(v.strategy, v.scenario): v for v in vs}
    assert by[(SECURED, "trip_2")].changed and by[(SECURED, "trip_2")].b.nadir_hz == 59.51
    assert not by[(SECURED, "base")].changed and not by[("0", "trip_2")].changed
    assert by[(SECURED, "x")].changed and by[(SECURED, "x")].b is None
    (cost,) = [q for q in qs if q.quantity == "cost_of_security_usd"]
    assert (cost.a, cost.b) == (0.0, 0.1) and not notes
    _, _, vs, notes = compare_findings(a, Findings.from_json({"cases": {}}))
    assert not vs and notes == ["B holds no security study: the security verdicts are not compared "
                                "(a run folder of --case security would hold one)."]


def test_refusals_name_the_path(base, tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(WorkbookError, match="neither an .xlsx workbook nor a run folder"):
        compare(tmp_path / "notes.txt", SHIP, out=tmp_path / "o1")
    (tmp_path / "other").mkdir()
    with pytest.raises(WorkbookError, match="not a run folder"):
        compare(SHIP, tmp_path / "other", out=tmp_path / "o2")
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "mine.txt").write_text("keep me")
    with pytest.raises(ReportError, match="mine.txt"):
        compare(base.out, base.out, out=busy)
    assert (busy / "mine.txt").read_text() == "keep me"
    with pytest.raises(ReportError, match="is the run folder compared"):
        compare(base.out, base.out, out=base.out)  # the run folder itself is never replaced
    with pytest.raises(ReportError, match="inside the run folder"):
        compare(base.out, base.out, out=base.out / "cmp")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "summary.json").write_text("{not json")
    shutil.copy(base.out / "results.xlsx", bad / "results.xlsx")
    with pytest.raises(WorkbookError, match=re.escape(str(bad / "summary.json")) + "(?s:.*)not a JSON summary"):
        compare(bad, base.out, out=tmp_path / "o3")
    assert not (tmp_path / "o3").exists()
    assert default_compare_out("a/x.xlsx", base.out) == Path("reports") / f"compare_x_vs_{base.out.name}"


# ----------------------------------------------------------------------------- hostile names

SCRIPT = "<script>alert(1)</script>"
HYPERLINK = '=HYPERLINK("x")'
PIPE = "| pipe"
MDLINK = "[link](x)"
#: Sheet names a workbook may have (Excel forbids \\ / ? * [ ] : and more than 31 characters).
SHEET_NAMES = ("<script>", HYPERLINK, PIPE)


def hostile_edit(wb):
    """tiny2 with workbook text that is markup in HTML, Markdown or a spreadsheet: the load id, the line
    id, a bus's notes, a provenance source and three extra sheets."""
    wb["loads"]["A2"] = SCRIPT  # tiny2's one load, D1 (its events name "*", no load by id)
    wb["lines"]["A2"] = PIPE + " " + MDLINK  # tiny2's one line, L1
    ws = wb["buses"]
    ws.cell(2, [c.value for c in ws[1]].index("notes") + 1).value = HYPERLINK
    ws = wb["provenance"]
    ws.cell(2, [c.value for c in ws[1]].index("source") + 1).value = "reconstructed: " + MDLINK
    for name in SHEET_NAMES:
        wb.create_sheet(name)
    for ws in wb.worksheets:  # every str a text cell (openpyxl would make "=..." a formula)
        for row in ws.iter_rows():
            for c in row:
                if isinstance(c.value, str):
                    c.data_type = "s"


def test_hostile_sheet_and_key_names_are_escaped_in_every_format(tmp_path):
    a = shutil.copy(TINY, tmp_path / "tiny2.xlsx")
    b = edited(TINY, tmp_path / "hostile.xlsx", hostile_edit)
    c = compare(a, b, out=tmp_path / "cmp")
    assert set(SHEET_NAMES) <= set(c.inputs.only_b)
    assert {r.key for r in c.inputs.added} >= {SCRIPT, PIPE + " " + MDLINK}
    assert HYPERLINK in {x.b for x in c.inputs.changed}
    page = (c.out / "report.html").read_text()
    assert "<script" not in page.lower() and html.escape(SCRIPT) in page and html.escape(HYPERLINK) in page
    md = (c.out / "report.md").read_text()
    for text in (SCRIPT, HYPERLINK, PIPE + " " + MDLINK, "<script>"):
        assert md_text(text) in md, text
    assert "<script" not in md and not re.search(r"(?<!\\)\]\(", md) and "\n| pipe" not in md  # no tag, link, row
    with zipfile.ZipFile(c.out / "results.xlsx") as zf:
        sheets = [zf.read(n).decode() for n in zf.namelist() if n.startswith("xl/worksheets/sheet")]
    assert all("<f>" not in x and "<f " not in x for x in sheets)  # no formula anywhere
    cells = {}
    for ws in openpyxl.load_workbook(c.out / "results.xlsx").worksheets:
        for row in ws.iter_rows():
            for x in row:
                if isinstance(x.value, str):
                    cells.setdefault(x.value, set()).add(x.data_type)
    for text in (SCRIPT, HYPERLINK, *SHEET_NAMES):
        assert cells.get(text) == {"s"}, text
