"""Schema, template, reading and writing of workbooks."""
from __future__ import annotations

import shutil
from pathlib import Path

import openpyxl
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import ROOT, SHIP, TINY
from mgdispatch.cli import main
from mgdispatch.errors import MgdispatchError
from mgdispatch.data.records import case_from_records, records_of, write_case, write_template
from mgdispatch.data.parse import parse
from mgdispatch.errors import WorkbookError
from mgdispatch.data.validate import read_case
from mgdispatch.data.xlsx import read_raw
from mgdispatch.data.schema import PYOMO_RESERVED, SCHEMA_SHEET, SHEETS, all_column_names, render_markdown


def test_schema_names_avoid_pyomo_reserved_names():
    import pyomo.environ as pyo

    m = pyo.ConcreteModel()
    taken = {n for n in dir(m) if not n.startswith("_")}
    names = set(all_column_names())
    assert not names & PYOMO_RESERVED
    assert not names & taken, names & taken


def test_every_column_is_documented():
    for sheet in SHEETS.values():
        for c in sheet.columns:
            assert c.doc and c.unit and c.dtype in ("str", "float", "int"), (sheet.name, c.name)


def test_data_format_doc_is_generated_from_the_schema():
    doc = (ROOT / "docs" / "data_format.md").read_text()
    assert doc == render_markdown(), "docs/data_format.md drifted: run python -m mgdispatch.schema > docs/data_format.md"


def test_template_lists_every_column(tmp_path):
    path = write_template(tmp_path / "t.xlsx")
    wb = openpyxl.load_workbook(path)
    assert wb.sheetnames == list(SHEETS) + [SCHEMA_SHEET]
    documented = {(r[0], r[1]) for r in wb[SCHEMA_SHEET].iter_rows(min_row=2, values_only=True)}
    assert documented == {(s.name, c.name) for s in SHEETS.values() for c in s.columns}
    for s in SHEETS.values():
        if s.kind == "table":
            assert [c.value for c in wb[s.name][1]] == s.column_names


def _parsed(path):
    """The Case typed from a workbook without the checks (a template's empty tables do not validate)."""
    case, _ = parse(read_raw(path))
    return case


def test_template_read_write_read_round_trips(tmp_path):
    template = write_template(tmp_path / "t.xlsx")
    with pytest.raises(WorkbookError, match="no rows"):  # read_case returns only valid cases
        read_case(template)
    case = _parsed(template)
    write_case(case, tmp_path / "t2.xlsx")
    again = _parsed(tmp_path / "t2.xlsx")
    assert again.settings == case.settings
    for k in case.tables:
        assert list(again.tables[k].columns) == list(case.tables[k].columns)
        assert len(again.tables[k]) == 0


@pytest.mark.parametrize("src", [TINY, SHIP], ids=["tiny2", "shipboard18"])
def test_case_round_trips(src, tmp_path):
    case = read_case(src)
    out = write_case(case, tmp_path / "copy.xlsx")
    again = read_case(out)
    assert again.settings == case.settings
    for k, df in case.tables.items():
        pd.testing.assert_frame_equal(again.tables[k], df, check_dtype=False)


def test_write_case_never_overwrites_by_default(tmp_path):
    dst = tmp_path / "c.xlsx"
    shutil.copy(TINY, dst)
    before = dst.read_bytes()
    with pytest.raises(FileExistsError):
        write_case(read_case(TINY), dst)
    assert dst.read_bytes() == before
    assert main(["template", str(dst)]) == 1
    assert dst.read_bytes() == before


def test_case_from_records_goes_through_the_same_checks():
    recs = records_of(read_case(TINY))
    recs["lines"][0]["to_bus"] = "7"
    with pytest.raises(MgdispatchError, match=r"lines!C2: to_bus '7' is not a bus"):
        case_from_records(recs)


def test_info_summary(capsys):
    assert main(["info", str(TINY), "--json"]) == 0
    out = capsys.readouterr().out
    assert '"P_d_total_MW": 10.0' in out


# --- hypothesis: random corruptions of the shipboard workbook only ever raise our own error ----

SHIP_WB = openpyxl.load_workbook(SHIP if SHIP.exists() else TINY)
CELLS = [(ws.title, r, c) for ws in SHIP_WB.worksheets for r in range(1, ws.max_row + 1)
         for c in range(1, ws.max_column + 1)]
VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(alphabet=st.characters(blacklist_categories=("Cs", "Cc")), max_size=12),
    st.sampled_from(["*", "#N/A", "=A1+1", "1", "G1", "", "nan", "inf", "-0"]),
)
EDIT = st.tuples(st.sampled_from(CELLS), VALUES)
STRUCT = st.sampled_from(["none", "drop_sheet", "drop_row", "drop_col", "rename_sheet"])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=st.lists(EDIT, min_size=1, max_size=6), struct=STRUCT, which=st.integers(0, 7))
def test_corruptions_raise_only_our_error(edits, struct, which, tmp_path):
    wb = openpyxl.load_workbook(SHIP if SHIP.exists() else TINY)
    for (sheet, r, c), v in edits:
        wb[sheet].cell(r, c).value = v
    ws = wb.worksheets[which % len(wb.worksheets)]
    if struct == "drop_sheet":
        wb.remove(ws)
    elif struct == "drop_row":
        ws.delete_rows(2, 1)
    elif struct == "drop_col":
        ws.delete_cols(1, 1)
    elif struct == "rename_sheet":
        ws.title = ws.title + "_x"
    path = Path(tmp_path) / "fuzz.xlsx"
    wb.save(path)
    try:
        read_case(path)
    except MgdispatchError:
        pass


@pytest.mark.parametrize("src", [TINY, SHIP], ids=["tiny2", "shipboard18"])
def test_every_bundled_value_has_a_provenance(src):
    table = read_case(src).provenance_table()
    missing = table[table["kind"].isin(["undocumented", "other"])]
    assert missing.empty, missing.to_string()


def test_shipboard_uses_tables_I_and_II_verbatim():
    # Source: the paper, Table I (M, D, tau, 1/R) and Table II (a, b, c = 0); exact.
    table_i = {"1": (3.64, 20, 0.150, 102.46), "2": (6.4, 20, 0.100, 54), "3": (3.01, 20, 0.083, 25),
               "4": (3.64, 20, 0.150, 102.46)}
    table_ii = {"1": (2.200, 30, 0), "2": (0.850, 20, 0), "3": (1.225, 10, 0), "4": (1.725, 13, 0)}
    g = read_case(SHIP).generators
    for k in table_i:
        assert tuple(g.loc[k, ["M", "D", "tau", "inv_R"]]) == table_i[k]
        assert tuple(g.loc[k, ["a", "b", "c"]]) == table_ii[k]
    case = read_case(SHIP)
    assert case.source_of("generators", "2", "M") == "paper Table I"
    assert case.summary()["buses"] == 18 and case.summary()["generators"] == 4
    pf = case.loads["P_d"] / (case.loads["P_d"] ** 2 + case.loads["Q_d"] ** 2) ** 0.5
    assert pf.between(0.8 - 1e-9, 0.9 + 1e-9).all()  # issue 2: load power factors 0.8-0.9


def test_results_to_dir_writes_every_table(tmp_path):
    from mgdispatch.opf.solve import solve_opf

    res = solve_opf(read_case(TINY), dynamics=False).results
    out = res.to_dir(tmp_path / "res")
    for name in ("res_gen.csv", "res_bus.csv", "res_line.csv", "res_summary.json"):
        assert (out / name).stat().st_size > 0
    back = pd.read_csv(out / "res_gen.csv", index_col=[0, 1])
    assert list(back.columns) == list(res.gen.columns)
