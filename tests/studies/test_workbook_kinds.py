"""`mgdispatch validate` and `info` tell a workbook's kind from its sheets (data.schema.WORKBOOK_KINDS)
and check it as the command that runs it does (studies.workbook_kinds.CHECKS): every workbook the
product ships validates, a study's case workbook is checked with it, an mpc workbook's settings are
checked, and a workbook of no kind is told which sheets would make it one (issue 30)."""
from __future__ import annotations

import json
import shutil

import openpyxl
import pytest

from conftest import DATA, find_row, header_col
from mgdispatch.cli import main
from mgdispatch.data.schema import KINDS, SHEETS, WORKBOOK_KINDS, kinds_of
from mgdispatch.studies.workbook_kinds import CHECKS

BUNDLED = sorted(DATA.glob("*.xlsx"))


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    return code, out, err


def test_there_are_bundled_workbooks_of_every_kind():
    """So the test below runs every kind's check on a real workbook: a new kind ships an example."""
    from mgdispatch.data.xlsx import sheet_names

    seen = {k.name for p in BUNDLED for k in kinds_of(sheet_names(p))}
    assert seen == set(KINDS), seen


@pytest.mark.parametrize("path", BUNDLED, ids=[p.name for p in BUNDLED])
def test_every_bundled_workbook_validates_and_informs(path, capsys):
    """Before issue 30 shipboard18_sweep.xlsx failed both: 7 errors, "missing sheet 'system'"..."""
    code, out, err = run(["validate", path], capsys)
    assert code == 0, out + err
    assert "ok (0 warning(s))" in out
    code, out, err = run(["info", path, "--json"], capsys)
    assert code == 0, out + err
    info = json.loads(out)
    assert info["buses"] > 0 and info["kinds"]


def test_every_kind_has_its_check():
    assert set(CHECKS) == set(KINDS)
    assert {"case", "study", "mpc"} <= set(KINDS)


def test_kinds_are_told_by_the_sheets():
    assert [k.name for k in kinds_of(["study", "sweep"])] == ["study"]
    assert [k.name for k in kinds_of([*SHEETS, "mpc", "profile"])] == ["mpc"]
    assert [k.name for k in kinds_of([*SHEETS, "sweep", "mpc"])] == ["study", "mpc"]
    assert [k.name for k in kinds_of(["buses"])] == ["case"]  # then "missing sheet 'system'" etc.
    assert kinds_of(["Sheet1"]) == []


def test_the_bundled_study_is_checked_as_sweep_check_checks_it(capsys):
    """35 scenarios: the sweep sheet's 15 step values (1.1:1.8:0.05) + 20 Monte Carlo samples, in two
    parts (data_xlsx/shipboard18_sweep.xlsx; `mgdispatch sweep --check` prints the same count)."""
    path = DATA / "shipboard18_sweep.xlsx"
    code, out, _ = run(["validate", path], capsys)
    assert code == 0 and "a study workbook (mgdispatch sweep)" in out
    code, out, _ = run(["info", path, "--json"], capsys)
    info = json.loads(out)
    assert info["kinds"] == ["study"] and info["study"]["scenarios"] == 35 and info["study"]["invalid"] == 0
    assert info["study"]["case_workbook"] == "shipboard18.xlsx" and info["generators"] == 4  # the case's
    code, out, _ = run(["info", path], capsys)
    assert code == 0 and out.splitlines()[0] == f"case {DATA / 'shipboard18.xlsx'}"
    assert "study workbook" in out and "scenarios" in out


def test_a_study_whose_case_workbook_is_broken_names_the_cell_in_that_workbook(tmp_path, capsys):
    shutil.copy(DATA / "shipboard18_sweep.xlsx", tmp_path / "study.xlsx")
    wb = openpyxl.load_workbook(DATA / "shipboard18.xlsx")
    ws = wb["generators"]
    ws.cell(find_row(ws, "gen", "1"), header_col(ws, "M")).value = "heavy"  # generators!H2
    wb.save(tmp_path / "shipboard18.xlsx")
    for cmd in ("validate", "info"):
        code, out, err = run([cmd, tmp_path / "study.xlsx"], capsys)
        assert code == 1
        assert "[shipboard18.xlsx]generators!H2: 'heavy' is not a number" in out + err
        assert "missing sheet" not in out + err


def _with_setting(src, dst, sheet, name, value):
    wb = openpyxl.load_workbook(src)
    ws = wb[sheet]
    ws.cell(find_row(ws, "name", name), header_col(ws, "value")).value = value
    wb.save(dst)
    return dst


def test_an_mpc_workbook_is_checked_as_mpc_checks_it(tmp_path, capsys):
    """window = 7 s is no multiple of dt_S = 2.5 s: the case alone is valid (read_case passes over the
    mpc sheet), so validate said ok before issue 30; `mgdispatch mpc` refuses it at mpc!B2."""
    bad = _with_setting(DATA / "shipboard18_mpc.xlsx", tmp_path / "m.xlsx", "mpc", "window", 7.0)
    code, out, err = run(["validate", bad], capsys)
    assert code == 1 and "mpc!B2: window = 7 s is not a whole multiple of dt_S = 2.5 s" in out
    code, out, err = run(["mpc", bad, "--out", tmp_path / "run"], capsys)
    assert code == 1 and "mpc!B2: window = 7 s" in err and not (tmp_path / "run").exists()


def test_a_case_workbook_with_a_study_and_an_mpc_run_is_checked_as_both(tmp_path, capsys):
    path = tmp_path / "both.xlsx"
    wb = openpyxl.load_workbook(DATA / "shipboard18_mpc.xlsx")
    study = wb.create_sheet("study")
    for row in (["name", "value"], ["case_workbook", None], ["studies", "0"]):
        study.append(row)
    sweep = wb.create_sheet("sweep")
    for row in (["axis", "sheet", "key", "column", "values"], ["load", "system", None, "load_scale", "1.0, 1.05"]):
        sweep.append(row)
    wb.save(path)
    code, out, _ = run(["validate", path], capsys)
    assert code == 0 and "a study workbook (mgdispatch sweep) and a receding-horizon workbook" in out, out
    code, out, _ = run(["info", path, "--json"], capsys)
    info = json.loads(out)
    assert info["kinds"] == ["study", "mpc"] and info["study"]["scenarios"] == 2  # the axis' two values
    assert info["mpc"]["setpoint_intervals"] == 240  # duration 600 s / dt_S 2.5 s (the mpc sheet)
    bad = _with_setting(path, tmp_path / "both_bad.xlsx", "mpc", "window", 7.0)
    code, out, _ = run(["validate", bad], capsys)
    assert code == 1 and "mpc!B2: window = 7 s" in out


@pytest.mark.parametrize("cmd", ["validate", "info"])
def test_a_workbook_of_no_kind_is_told_which_sheets_make_one(cmd, tmp_path, capsys):
    path = tmp_path / "odd.xlsx"
    wb = openpyxl.Workbook()
    wb.active.title = "Sweep "
    wb.save(path)
    code, out, err = run([cmd, path], capsys)
    assert code == 1
    text = out + err
    assert "no sheet tells what this workbook is (its sheets: 'Sweep ')" in text
    for k in WORKBOOK_KINDS:
        assert f"a {k.title} needs {k.needs} (`{k.template}` writes one)" in text
    assert "did you mean 'sweep'?" in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["odd.xlsx"]
