"""Every check of `mgdispatch validate` on a workbook broken on purpose, located at the right cell."""
from __future__ import annotations

import io
import zipfile

import pytest

from conftest import SHIP, TINY, find_row, header_col
from mgdispatch.cli import main
from mgdispatch.errors import WorkbookError
from mgdispatch.data.validate import read_case
from mgdispatch.data.validate import validate_workbook


def errors_of(path):
    return [str(i) for i in validate_workbook(path) if i.severity == "error"]


def warnings_of(path):
    return [str(i) for i in validate_workbook(path) if i.severity == "warning"]


def set_cell(sheet, key_col, key, col, value):
    def edit(wb):
        ws = wb[sheet]
        ws.cell(find_row(ws, key_col, key), header_col(ws, col)).value = value
    return edit


def setting_cell(name):
    """B<row> of a setting as written by write_case (schema order, header in row 1)."""
    from mgdispatch.data.schema import SHEETS

    return f"system!B{2 + SHEETS['system'].column_names.index(name)}"


def set_setting(name, value):
    def edit(wb):
        ws = wb["system"]
        ws.cell(find_row(ws, "name", name), 2).value = value
    return edit


# (edit, expected "sheet!CELL: ..." prefix, expected words in the message)
# Rows of tiny2.xlsx: generators 2 -> row 2, 3 -> row 3; columns in schema order.
CASES = {
    "wrong type": (set_cell("generators", "gen", "2", "M", "heavy"), "generators!H2", "not a number"),
    "empty required": (set_cell("generators", "gen", "3", "tau", None), "generators!J3", "empty value"),
    "M must be > 0": (set_cell("generators", "gen", "2", "M", 0), "generators!H2", "M must be > 0"),
    "tau must be > 0": (set_cell("generators", "gen", "2", "tau", -0.1), "generators!J2", "tau must be > 0"),
    "inv_R must be >= 0": (set_cell("generators", "gen", "3", "inv_R", -1), "generators!K3", "inv_R must be >= 0"),
    "P_g_max must be >= 0": (set_cell("generators", "gen", "3", "P_g_max", -5), "generators!D3", "P_g_max must be >= 0"),
    # a unit without active range (P_g_min = P_g_max, a synchronous condenser) has no governor (issue 26)
    "governor without range": (set_cell("generators", "gen", "3", "P_g_max", 0), "generators!K3", "give inv_R = 0"),
    "no unit with a range": (lambda wb: [set_cell("generators", "gen", g, c, v)(wb) for g in ("2", "3")
                                         for c, v in (("P_g_max", 0), ("inv_R", 0))],
                             "generators!D:D", "no generator has an active range"),
    "X_g must be > 0": (set_cell("generators", "gen", "3", "X_g", 0), "generators!G3", "X_g must be > 0"),
    "r >= 0": (set_cell("lines", "line", "L1", "r", -0.01), "lines!D2", "r must be >= 0"),
    "P_min > P_max": (set_cell("generators", "gen", "2", "P_g_min", 25.0), "generators!C2", "greater than P_g_max"),
    "V_min > V_max": (set_cell("buses", "bus", "1", "V_min", 1.2), "buses!B2", "greater than V_max"),
    "duplicate key": (set_cell("generators", "gen", "3", "gen", "2"), "generators!A3", "duplicate gen '2'"),
    "dangling bus": (set_cell("lines", "line", "L1", "to_bus", "9"), "lines!C2", "to_bus '9' is not a bus"),
    "line to itself": (set_cell("lines", "line", "L1", "to_bus", "1"), "lines!C2", "starts and ends at bus"),
    "dangling load in event": (set_cell("events", "event", "step", "load_id", "D7"), "events!C2", "not a load_id"),
    "event outside horizon": (set_cell("events", "event", "step", "t", 7.5), "events!B2", "outside the horizon"),
    "event off the grid": (set_cell("events", "event", "step", "t", 2.51), "events!B2", "not on the fast grid"),
    "dt_S not a multiple": (set_setting("dt_S", 0.12), setting_cell("dt_S"), "not a whole multiple of dt_D"),
    "T not a multiple": (set_setting("T", 7.0), setting_cell("T"), "not a whole multiple of dt_S"),
    "non-integer segments": (set_setting("S", 2.5), setting_cell("S"), "whole number"),
    "unknown ref_gen": (set_setting("ref_gen", "G9"), setting_cell("ref_gen"), "not a gen"),
    "bad solver method": (set_setting("solver_method", "barrier"), setting_cell("solver_method"), "not one of"),
    "excel error value": (set_cell("loads", "load_id", "D1", "P_d", "#DIV/0!"), "loads!C2", "Excel error #DIV/0!"),
    "boolean": (set_cell("loads", "load_id", "D1", "Q_d", True), "loads!D2", "TRUE/FALSE"),
    "formula without cache": (set_cell("loads", "load_id", "D1", "P_d", "=2*5"), "loads!C2", "formula with no stored result"),
    "agc factors": (set_cell("agc", "gen", "2", "alpha", 0.7), "agc!B2:B3", "sum to 1.2"),
    # transformers, ratings and shunts (issue 17); lines columns: ..., S_ij_max I, tap J, shift K
    "tap must be > 0": (set_cell("lines", "line", "L1", "tap", 0), "lines!J2", "tap must be > 0"),
    "tap not a number": (set_cell("lines", "line", "L1", "tap", "1:0.97"), "lines!J2", "not a number"),
    "shift beyond 90 deg": (set_cell("lines", "line", "L1", "shift", 120), "lines!K2", "shift must be <= 90"),
    "S_ij_max must be > 0": (set_cell("lines", "line", "L1", "S_ij_max", -5), "lines!I2", "S_ij_max must be > 0"),
    "shunt not a number": (set_cell("buses", "bus", "2", "B_s", "19 MVAr"), "buses!E3", "not a number"),
    "shunt not finite": (set_cell("buses", "bus", "1", "G_s", "inf"), "buses!D2", "finite"),
    "polygon sides": (set_setting("S_sides", 3), setting_cell("S_sides"), "S_sides must be >= 4"),
    "loss terms": (set_setting("loss_terms", "theta+V"), setting_cell("loss_terms"), "not one of"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_each_check_names_the_cell(name, broken):
    edit, where, words = CASES[name]
    errs = errors_of(broken(TINY, edit))
    assert any(e.startswith(where + ":") and words in e for e in errs), errs


def test_missing_sheet_and_column(broken):
    def edit(wb):
        del wb["loads"]
        ws = wb["generators"]
        ws.delete_cols(header_col(ws, "X_g"))
    errs = errors_of(broken(TINY, edit))
    assert any(e.startswith("loads: missing sheet 'loads'") for e in errs), errs
    assert any(e.startswith("generators!1:1: missing column 'X_g'") for e in errs), errs


def test_unknown_sheet_and_column_are_warnings_with_suggestion(broken):
    def edit(wb):
        wb.create_sheet("lods")
        ws = wb["lines"]
        ws.cell(1, ws.max_column + 1).value = "lenght_km"
    path = broken(TINY, edit)
    assert errors_of(path) == []
    warns = warnings_of(path)
    assert any("lods" in w and "did you mean 'loads'" in w for w in warns), warns
    assert any("'lenght_km'" in w and "did you mean 'length_km'" in w for w in warns), warns
    assert main(["validate", str(path)]) == 0


def test_missing_generator(broken):
    def edit(wb):
        ws = wb["generators"]
        ws.delete_rows(2, ws.max_row)
        wb["agc"].delete_rows(2, wb["agc"].max_row)
    errs = errors_of(broken(TINY, edit))
    assert any(e.startswith("generators: sheet 'generators' has no rows") for e in errs), errs


def test_disconnected_network(broken):
    def edit(wb):
        wb["buses"].append(["3", 0.95, 1.05, "C", ""])
    errs = errors_of(broken(TINY, edit))
    assert any(e.startswith("buses!4:4: the network is not connected") and "'3'" in e for e in errs), errs


def test_single_bus_without_lines_is_connected(broken):
    def edit(wb):
        wb["lines"].delete_rows(2, 1)
        ws = wb["buses"]
        ws.delete_rows(find_row(ws, "bus", "2"), 1)
        for sheet, col in (("generators", "bus"), ("loads", "bus")):
            w = wb[sheet]
            for r in range(2, w.max_row + 1):
                w.cell(r, header_col(w, col)).value = "1"
    assert errors_of(broken(TINY, edit)) == []


def test_many_faults_are_all_listed(broken, capsys):
    edits = [CASES[k][0] for k in ("wrong type", "r >= 0", "dangling bus", "T not a multiple", "empty required",
                                   "duplicate key")]

    def edit(wb):
        for e in edits:
            e(wb)
    path = broken(TINY, edit)
    errs = errors_of(path)
    for k in ("r >= 0", "dangling bus", "T not a multiple", "empty required", "duplicate key"):
        where = CASES[k][1]
        assert any(e.startswith(where + ":") for e in errs), (k, errs)
    assert main(["validate", str(path)]) == 1
    out = capsys.readouterr().out
    assert out.count("\n") >= 5
    with pytest.raises(WorkbookError) as info:
        read_case(path)
    assert len(info.value.errors) >= 5


def test_duplicate_setting(broken):
    def edit(wb):
        wb["system"].append(["kappa", 5.0, "", ""])
    errs = errors_of(broken(TINY, edit))
    assert any("setting 'kappa' is given twice" in e for e in errs), errs


def test_text_number_is_read_with_warning(broken):
    path = broken(TINY, set_cell("loads", "load_id", "D1", "P_d", "10.0"))
    assert errors_of(path) == []
    assert any(w.startswith("loads!C2:") and "stored as text" in w for w in warnings_of(path))
    assert read_case(path).loads.loc["D1", "P_d"] == 10.0


# --- files that are not workbooks at all: one clear message, no traceback ---------------------

def _write(tmp_path, name, data: bytes):
    p = tmp_path / name
    p.write_bytes(data)
    return p


def not_workbooks(tmp_path):
    good = TINY.read_bytes()
    ole = b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1" + b"\x00" * 512
    docx = io.BytesIO()
    with zipfile.ZipFile(docx, "w") as z:
        z.writestr("word/document.xml", "<w/>")
    return {
        "csv": (_write(tmp_path, "case.xlsx", b"bus,V_min\n1,0.95\n"), "text file"),
        "truncated": (_write(tmp_path, "trunc.xlsx", good[: len(good) // 2]), "truncated or corrupt"),
        "xls": (_write(tmp_path, "old.xls", ole), "legacy Excel 97-2003"),
        "encrypted": (_write(tmp_path, "secret.xlsx", ole + "EncryptionInfo".encode("utf-16-le")), "password-protected"),
        "empty": (_write(tmp_path, "empty.xlsx", b""), "empty"),
        "docx": (_write(tmp_path, "doc.xlsx", docx.getvalue()), "no xl/workbook.xml"),
        "missing": (tmp_path / "nope.xlsx", "file not found"),
        "folder": (tmp_path, "folder"),
    }


@pytest.mark.parametrize("kind", ["csv", "truncated", "xls", "encrypted", "empty", "docx", "missing", "folder"])
def test_not_a_workbook_gets_one_clear_message(kind, tmp_path, capsys):
    path, words = not_workbooks(tmp_path)[kind]
    issues = validate_workbook(path)
    assert len(issues) == 1 and words in issues[0].message, issues
    assert main(["validate", str(path)]) == 1
    captured = capsys.readouterr()
    assert "Traceback" not in captured.out + captured.err
    assert words in captured.out


def test_input_file_is_never_modified(broken):
    for path in (TINY, SHIP):
        before = path.read_bytes()
        validate_workbook(path)
        read_case(path)
        assert path.read_bytes() == before


def test_bundled_workbooks_validate_clean():
    for path in (TINY, SHIP):
        assert errors_of(path) == [], path
        assert warnings_of(path) == [], path
        assert main(["validate", str(path)]) == 0
