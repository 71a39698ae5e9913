"""mgdispatch.data.diff: two workbooks compared sheet by sheet, rows by key, values by cell (no solving).

Every edit is made with openpyxl on a copy of a bundled workbook in tmp_path; the rows and cells
named below are where data_xlsx/shipboard18.xlsx holds them (found with conftest.find_row, not assumed).
"""
from __future__ import annotations

import json
import shutil

import openpyxl
import pytest
from openpyxl.utils import get_column_letter
from conftest import SHIP, TINY, find_row, header_col, libreoffice_copy, needs_soffice

from mgdispatch.data.diff import (RTOL, RUN_FOLDER, diff_inputs, diff_workbooks, inputs_of_results, read_inputs, same,
                                  side_kind)
from mgdispatch.data.xlsx import read_raw
from mgdispatch.errors import WorkbookError


def edited(src, tmp_path, edit, name="b.xlsx"):
    dst = tmp_path / name
    shutil.copy(src, dst)
    wb = openpyxl.load_workbook(dst)
    edit(wb)
    wb.save(dst)
    return dst


def readme_d4_edit(wb):
    """README.md, "A 5-minute tour", step 2, verbatim: load D4's P_d (column C) from 4.0 to 5.0 MW."""
    for row in wb["loads"].iter_rows(min_row=2):
        if row[0].value == "D4":
            row[2].value = 5.0  # column C: P_d [MW]


def test_a_workbook_against_itself_and_a_resaved_copy_reports_no_change(tmp_path):
    assert diff_workbooks(SHIP, SHIP).same
    d = diff_workbooks(SHIP, edited(SHIP, tmp_path, lambda wb: None))  # openpyxl re-saved it
    assert d.same and not d.changed and not d.added and not d.removed and d.only_a == d.only_b == ()


@needs_soffice
def test_a_copy_libreoffice_resaved_reports_no_change(tmp_path):
    d = diff_workbooks(SHIP, libreoffice_copy(SHIP, tmp_path))
    assert d.same, (d.changed[:5], d.added[:5], d.removed[:5], d.only_a, d.only_b)


def test_the_readme_d4_edit_is_that_one_cell(tmp_path):
    b = edited(SHIP, tmp_path, readme_d4_edit)
    wb = openpyxl.load_workbook(SHIP)
    row = find_row(wb["loads"], "load_id", "D4")
    assert header_col(wb["loads"], "P_d") == 3  # column C, as the README's edit says
    d = diff_workbooks(SHIP, b)
    (c,) = d.changed
    assert (c.sheet, c.key, c.column, c.unit, c.a, c.b) == ("loads", "D4", "P_d", "MW", 4.0, 5.0)  # README's edit
    assert c.cell == c.cell_a == f"loads!C{row}"
    assert c.difference == pytest.approx(1.0)
    assert not d.added and not d.removed and not d.same
    assert [s.sheet for s in d.sheets if not s.unchanged] == ["loads"]
    json.dumps(d.to_json())  # plain JSON


def test_rows_are_matched_by_key_not_by_row_number(tmp_path):
    """D2's row deleted (every row below moves up one) and a new load D99 put first (every row moves
    down one): one row removed, one added, nothing changed."""
    wb = openpyxl.load_workbook(SHIP)
    row_d2 = find_row(wb["loads"], "load_id", "D2")

    def edit(wb):
        ws = wb["loads"]
        ws.delete_rows(find_row(ws, "load_id", "D2"))
        ws.insert_rows(2)
        for name, v in {"load_id": "D99", "bus": "8", "P_d": 0.5, "Q_d": 0.1}.items():
            ws.cell(2, header_col(ws, name), v)

    d = diff_workbooks(SHIP, edited(SHIP, tmp_path, edit))
    assert not d.changed
    (added,), (removed,) = d.added, d.removed
    assert (added.sheet, added.key, added.change, added.cell) == ("loads", "D99", "added", "loads!2:2")
    assert added.values["P_d"] == 0.5 and added.values["bus"] == "8"  # the values written above
    assert (removed.key, removed.change, removed.cell) == ("D2", "removed", f"loads!{row_d2}:{row_d2}")
    loads = d.sheet("loads")
    assert loads.rows_b == loads.rows_a  # 14 - 1 + 1


def test_a_reordered_sheet_is_unchanged(tmp_path):
    def edit(wb):  # the loads' rows in reverse order
        ws = wb["loads"]
        rows = [[c.value for c in r] for r in ws.iter_rows(min_row=2)]
        for i, values in enumerate(reversed(rows)):
            for j, v in enumerate(values):
                ws.cell(2 + i, 1 + j).value = v  # (ws.cell(r, c, None) would keep the old value)

    assert diff_workbooks(SHIP, edited(SHIP, tmp_path, edit)).same


def test_a_setting_is_named_by_its_cell(tmp_path):
    wb = openpyxl.load_workbook(SHIP)
    row = find_row(wb["system"], "name", "kappa")

    def edit(wb):
        wb["system"].cell(row, header_col(wb["system"], "value"), 25.0)

    (c,) = diff_workbooks(SHIP, edited(SHIP, tmp_path, edit)).changed
    assert (c.sheet, c.key, c.column, c.a, c.b, c.cell) == ("system", "kappa", "value", 20.0, 25.0, f"system!B{row}")
    # 20.0: kappa of the bundled workbook (docs: "the kappa sweep behind kappa = 20"); 25.0 written above


def test_numbers_are_equal_within_the_relative_tolerance(tmp_path):
    assert same(4.0, 4.0 * (1 + RTOL / 2)) and not same(4.0, 4.0 * (1 + 1e-9))
    assert same(None, float("nan")) and same("", None) and same(3, 3.0) and not same("3", 3)
    assert not same(0.0, 1e-300)  # no absolute tolerance: a limit of 0 is not a tiny one

    def nudge(factor):
        def edit(wb):
            ws = wb["loads"]
            r, c = find_row(ws, "load_id", "D4"), header_col(ws, "P_d")
            ws.cell(r, c, ws.cell(r, c).value * factor)
        return edit

    assert diff_workbooks(SHIP, edited(SHIP, tmp_path, nudge(1 + 1e-14), "tiny.xlsx")).same
    (c,) = diff_workbooks(SHIP, edited(SHIP, tmp_path, nudge(1 + 1e-9), "small.xlsx")).changed
    assert c.key == "D4"


def test_sheets_in_one_workbook_only(tmp_path):
    """A sheet that is not a case sheet added, the optional (empty) ufls sheet removed."""
    def edit(wb):
        wb.create_sheet("my notes")
        del wb["ufls"]

    d = diff_workbooks(SHIP, edited(SHIP, tmp_path, edit))
    assert d.only_a == ("ufls",) and d.only_b == ("my notes",) and not d.same
    ufls = d.sheet("ufls")
    assert (ufls.in_a, ufls.in_b) == (True, False) and not ufls.removed  # it held no rows


def test_a_sheet_without_key_column_is_keyed_by_sheet_key_column(tmp_path):
    """provenance: its first row deleted and the source of another changed: one row removed and one
    value changed, not a cascade of changes down the sheet."""
    wb = openpyxl.load_workbook(SHIP)
    ws = wb["provenance"]
    first = [c.value for c in ws[2]][:3]
    r_src = 10
    key10 = " / ".join(str(ws.cell(r_src, header_col(ws, n)).value) for n in ("sheet", "key", "column"))

    def edit(wb):
        ws = wb["provenance"]
        ws.cell(r_src, header_col(ws, "source"), "assumed: changed for the test")
        ws.delete_rows(2)

    d = diff_workbooks(SHIP, edited(SHIP, tmp_path, edit)).sheet("provenance")
    (removed,), (changed,) = d.removed, d.changed
    assert removed.key == " / ".join(first) and removed.cell == "provenance!2:2"
    assert changed.key == key10 and changed.column == "source" and changed.b == "assumed: changed for the test"
    letter = get_column_letter(header_col(ws, "source"))
    assert changed.cell == f"provenance!{letter}{r_src - 1}"  # one row up in B
    assert changed.cell_a == f"provenance!{letter}{r_src}"


def test_paths_that_are_neither_are_refused(tmp_path):
    (tmp_path / "notes.csv").write_text("a,b\n")
    (tmp_path / "empty").mkdir()
    for path, says in ((tmp_path / "notes.csv", "neither an .xlsx workbook nor a run folder"),
                       (tmp_path / "missing.xlsx", "no such workbook or run folder"),
                       (tmp_path / "empty", "without summary.json and results.xlsx")):
        with pytest.raises(WorkbookError, match=says) as e:
            side_kind(path)
        assert str(path) in str(e.value)


def test_a_run_folder_without_the_echo_is_refused_by_name(tmp_path):
    """A folder as mgdispatch run writes it (summary.json, results.xlsx without input_* sheets)."""
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "summary.json").write_text("{}")
    wb = openpyxl.Workbook()
    wb.active.title = "res_gen"
    wb.save(folder / "results.xlsx")
    assert side_kind(folder) == RUN_FOLDER
    assert inputs_of_results(read_raw(folder / "results.xlsx"), str(folder)) is None
    with pytest.raises(WorkbookError, match="echoes no inputs.*mgdispatch report"):
        read_inputs(folder)


def test_different_cases_differ_everywhere_they_should(tmp_path):
    """tiny2 against shipboard18: rows of other keys are added and removed, shared keys' values change."""
    d = diff_inputs(read_inputs(TINY), read_inputs(SHIP))
    assert not d.same
    loads = d.sheet("loads")
    assert not loads.removed and len(loads.added) == 13  # shipboard18's loads D1-D14; tiny2's only is D1
    assert {c.key for c in loads.changed} == {"D1"}
    buses = d.sheet("buses")
    assert buses.rows_a == 2 and buses.rows_b == 18  # tiny2's 2 buses, shipboard18's 18
    assert len(buses.added) == 16 and not buses.removed  # buses 1 and 2 are in both


def test_what_no_study_reads_is_told_apart(tmp_path):
    """studies_read_the_same (report --watch's reuse): a provenance source, a provenance row added, a notes
    cell and a reference's value leave every study's input as it was; a load's P_d, an AGC row removed
    and a setting do not."""
    from mgdispatch.data.diff import studies_read_the_same

    def notes(wb):
        ws = wb["loads"]
        ws.cell(row=2, column=header_col(ws, "notes"), value="checked on board")

    def provenance(wb):
        wb["provenance"]["D2"] = "assumed: the engineer's guess"
        wb["provenance"].append(["loads", "D1", "Q_d", "assumed: a new row"])

    def reference(wb):
        ws = wb["references"]
        ws.cell(row=2, column=header_col(ws, "value"), value=9.99)

    def load(wb):
        ws = wb["loads"]
        ws.cell(row=2, column=header_col(ws, "P_d"), value=10.5)

    def agc(wb):
        wb["agc"].delete_rows(3)

    def setting(wb):
        ws = wb["system"]
        ws.cell(row=find_row(ws, "name", "kappa"), column=2, value=21.0)

    for edit, same_input in ((notes, True), (provenance, True), (reference, True), (load, False), (agc, False),
                             (setting, False)):
        d = diff_workbooks(SHIP, edited(SHIP, tmp_path, edit, name=f"{edit.__name__}.xlsx"))
        assert not d.same and studies_read_the_same(d) == same_input, edit.__name__
