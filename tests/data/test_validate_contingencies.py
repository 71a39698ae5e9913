"""The data of the frequency-security study: sheet ``contingencies``, the system's security settings
and the loads' shedding columns, read, checked (every bad value at its ``sheet!CELL``) and round-tripped.

Cells of data_xlsx/shipboard18.xlsx as data_xlsx/make_workbooks.py writes them (schema column order,
header in row 1): contingencies A contingency, B kind, C element, D t, E scale_P, F scale_Q, G duration,
H period, I detection_delay, J considered; rows trip_1..trip_4 = 2..5, step_40 = 6, pulse_D13 = 7.
loads A load_id, ..., E shed_max, F voll; load D2 in row 3 (D1..D14 in order).
"""
from __future__ import annotations


import pandas as pd
import pytest

from conftest import SHIP, TINY, find_row, header_col, libreoffice_copy, needs_soffice
from mgdispatch.data.case import empty_table
from mgdispatch.data.records import case_from_records, records_of, write_case
from mgdispatch.data.schema import SHEETS
from mgdispatch.data.validate import read_case, validate_workbook
from mgdispatch.errors import WorkbookError

#: The shipboard workbook's grid: T = 7.5 s, dt_D = 0.05 s (paper Sec. IV; its system sheet), so the
#: last time a contingency may take place is T - dt_D = 7.45 s.
T, DT_D = 7.5, 0.05
#: The contingencies of data_xlsx/shipboard18_data.py (CONTINGENCIES: trip of each of the 4 units,
#: the second 40 % step, the pulsed sensor load D13; all at t = 5.0 s, a reconstruction).
SHIP_CONTINGENCIES = {"trip_1": ("gen_trip", "1"), "trip_2": ("gen_trip", "2"), "trip_3": ("gen_trip", "3"),
                      "trip_4": ("gen_trip", "4"), "step_40": ("load_step", "*"), "pulse_D13": ("load_pulse", "D13")}


def errors_of(path):
    return [str(i) for i in validate_workbook(path) if i.severity == "error"]


def warnings_of(path):
    return [str(i) for i in validate_workbook(path) if i.severity == "warning"]


def setting_cell(name):
    """B<row> of a setting as write_case lays it out (schema order, header in row 1)."""
    return f"system!B{2 + SHEETS['system'].column_names.index(name)}"


def set_cell(sheet, key_col, key, col, value):
    def edit(wb):
        ws = wb[sheet]
        ws.cell(find_row(ws, key_col, key), header_col(ws, col)).value = value
    return edit


def contingency(key, col, value):
    return set_cell("contingencies", "contingency", key, col, value)


def set_setting(name, value):
    def edit(wb):
        ws = wb["system"]
        ws.cell(find_row(ws, "name", name), 2).value = value
    return edit


def both(*edits):
    def edit(wb):
        for e in edits:
            e(wb)
    return edit


# (edit of the shipboard workbook, expected "sheet!CELL" of the error, expected words in its message)
BAD = {
    "unknown generator": (contingency("trip_1", "element", "9"), "contingencies!C2",
                          "element '9' is not a gen of sheet 'generators' (kind gen_trip)"),
    "gen_trip of every generator": (contingency("trip_2", "element", "*"), "contingencies!C3",
                                    "a gen_trip trips one generator"),
    "unknown load": (contingency("pulse_D13", "element", "D99"), "contingencies!C7",
                     "element 'D99' is not a load_id of sheet 'loads'"),
    "a load kind on a generator": (contingency("step_40", "element", "1"), "contingencies!C6",
                                   "not a load_id of sheet 'loads' or \"*\" (kind load_step)"),
    "t = T": (contingency("trip_1", "t", T), "contingencies!D2", "outside the horizon"),
    "t beyond T - dt_D": (contingency("trip_1", "t", 7.46), "contingencies!D2", "outside the horizon"),
    "t = 0": (contingency("trip_1", "t", 0.0), "contingencies!D2", "t must be > 0"),
    "t off the fast grid": (contingency("trip_1", "t", 5.01), "contingencies!D2", "not on the fast grid"),
    "unknown kind": (contingency("trip_1", "kind", "gen_tripp"), "contingencies!B2", "did you mean 'gen_trip'"),
    "considered neither yes nor no": (contingency("trip_1", "considered", "maybe"), "contingencies!J2",
                                      "not one of yes, no"),
    "negative duration": (contingency("pulse_D13", "duration", -0.25), "contingencies!G7",
                          "duration must be > 0"),
    "load_pulse without duration": (contingency("pulse_D13", "duration", None), "contingencies!G7",
                                    "a load_pulse needs a duration"),
    "duration off the grid": (contingency("pulse_D13", "duration", 0.26), "contingencies!G7",
                              "not a whole multiple of dt_D"),
    "period = duration": (contingency("pulse_D13", "period", 0.25), "contingencies!H7",
                          "must be longer than duration = 0.25 s"),
    "period < duration": (contingency("pulse_D13", "period", 0.1), "contingencies!H7", "must be longer than duration"),
    "period off the grid": (contingency("pulse_D13", "period", 1.01), "contingencies!H7",
                            "not a whole multiple of dt_D"),
    "negative detection delay": (contingency("trip_1", "detection_delay", -1), "contingencies!I2",
                                 "detection_delay must be >= 0"),
    "voll missing where shed_max > 0": (set_cell("loads", "load_id", "D2", "voll", None), "loads!F3",
                                        "voll is required where shed_max > 0: load 'D2'"),
    "shed_max above 1": (set_cell("loads", "load_id", "D2", "shed_max", 1.5), "loads!E3", "shed_max must be <= 1"),
    "f_min = f_nom": (set_setting("f_min", 60.0), setting_cell("f_min"), "must be below f_nom = 60 Hz"),
    "f_min > f_nom": (set_setting("f_min", 61.0), setting_cell("f_min"), "must be below f_nom"),
    "qss_band without qss_time": (set_setting("qss_band", 50.0), setting_cell("qss_time"),
                                  f"qss_band ({setting_cell('qss_band')}) is given but qss_time "
                                  f"({setting_cell('qss_time')}) is blank"),
    "qss_time without qss_band": (set_setting("qss_time", 1.0), setting_cell("qss_band"),
                                  f"qss_time ({setting_cell('qss_time')}) is given but qss_band"),
    "rocof_window off the grid": (set_setting("rocof_window", 0.52), setting_cell("rocof_window"),
                                  "not a whole multiple of dt_D"),
    "rocof_window beyond T": (set_setting("rocof_window", 10.0), setting_cell("rocof_window"),
                              "longer than the horizon"),
    "ufls_delay off the grid": (set_setting("ufls_delay", 0.12), setting_cell("ufls_delay"),
                                "not on the fast grid"),
    "negative ufls_delay": (set_setting("ufls_delay", -0.1), setting_cell("ufls_delay"), "ufls_delay must be >= 0"),
}


@pytest.mark.parametrize("name", list(BAD))
def test_each_bad_value_is_an_error_at_its_cell(name, broken):
    edit, where, words = BAD[name]
    errs = errors_of(broken(SHIP, edit))
    assert any(e.startswith(where + ":") and words in e for e in errs), errs
    with pytest.raises(WorkbookError):
        read_case(broken(SHIP, edit))


@pytest.mark.parametrize("name", ["negative duration", "voll missing where shed_max > 0", "qss_band without qss_time"])
def test_one_bad_cell_is_one_error(name, broken):
    """A value the schema refuses is not reported a second time as missing by the cross-sheet checks."""
    edit, where, _ = BAD[name]
    errs = errors_of(broken(SHIP, edit))
    assert len(errs) == 1, errs


def test_a_refused_value_is_not_also_reported_missing(broken):
    # duration -0.25 (bounds: > 0) and voll -1 (bounds: >= 0): one error each, at their cells
    edit = both(contingency("pulse_D13", "duration", -0.25), set_cell("loads", "load_id", "D2", "voll", -1))
    errs = errors_of(broken(SHIP, edit))
    assert sorted(e.split(":")[0] for e in errs) == ["contingencies!G7", "loads!F3"], errs


def test_the_last_fast_step_is_inside_the_horizon(broken):
    # t = T - dt_D = 7.45 s (the shipboard grid above) is the last allowed time
    assert errors_of(broken(SHIP, contingency("trip_1", "t", T - DT_D))) == []


def test_many_bad_rows_are_all_listed(broken):
    edits = [BAD[k][0] for k in ("unknown generator", "t = T", "load_pulse without duration", "f_min = f_nom",
                                 "voll missing where shed_max > 0")]
    errs = errors_of(broken(SHIP, both(*edits)))
    for where in ("contingencies!C2", "contingencies!D2", "contingencies!G7", setting_cell("f_min"), "loads!F3"):
        assert any(e.startswith(where + ":") for e in errs), (where, errs)


@pytest.mark.parametrize("col, value", [("duration", 0.25), ("period", 1.0)])
def test_pulse_columns_of_another_kind_are_ignored_with_a_warning(col, value, broken):
    path = broken(SHIP, contingency("trip_1", col, value))
    assert errors_of(path) == []
    warns = warnings_of(path)
    letter = {"duration": "G", "period": "H"}[col]
    assert any(w.startswith(f"contingencies!{letter}2:") and f"{col} is ignored for a gen_trip" in w
               for w in warns), warns


def test_scales_of_a_gen_trip_are_ignored_with_a_warning(broken):
    path = broken(SHIP, contingency("trip_1", "scale_P", 2.0))
    assert errors_of(path) == []
    assert any(w.startswith("contingencies!E2:") and "ignored for a gen_trip" in w for w in warnings_of(path))


def test_a_detection_delay_past_the_last_setpoint_interval_is_a_warning(broken):
    # t = 5.0 s + 2.6 s = 7.6 s: the last set-point interval starts at 5.0 s (dt_S = 2.5 s, paper Sec. IV)
    path = broken(SHIP, contingency("trip_1", "detection_delay", 2.6))
    assert errors_of(path) == []
    assert any(w.startswith("contingencies!I2:") and "preventive only" in w for w in warnings_of(path))
    # 0 s: corrective from the interval starting at 5.0 s, inside the horizon: no warning
    assert warnings_of(broken(SHIP, contingency("trip_1", "detection_delay", 0.0))) == []


def test_grid_settings_are_not_checked_without_contingencies(broken):
    """rocof_window and ufls_delay are read only by the security study: tiny2 (no contingencies) may hold
    values off its grid; f_min and the quasi-steady pair are checked whatever the sheet holds."""
    path = broken(TINY, both(set_setting("rocof_window", 0.52), set_setting("ufls_delay", 0.12)))
    assert errors_of(path) == []
    errs = errors_of(broken(TINY, set_setting("f_min", 60.0)))
    assert any(e.startswith(setting_cell("f_min") + ":") for e in errs), errs


def one_generator_records():
    """tiny2 with generator 3 removed: generator 2 (bus 1) alone carries the 10 MW load, AGC alpha 1."""
    rec = records_of(read_case(TINY))
    rec["generators"] = [g for g in rec["generators"] if g["gen"] == "2"]
    rec["agc"] = [dict(gen="2", alpha=1.0)]
    return rec


def test_trip_of_the_only_generator_is_an_error(tmp_path):
    rec = one_generator_records()
    case_from_records(rec)  # valid without the contingency
    rec["contingencies"] = [dict(contingency="trip_2", kind="gen_trip", element="2", t=5.0)]
    with pytest.raises(WorkbookError) as info:
        case_from_records(rec)
    errs = [str(i) for i in info.value.errors]
    assert any(e.startswith("contingencies!C2:") and "the only generator" in e for e in errs), errs


def test_tiny2_trips_one_of_two_generators(tmp_path):
    rec = records_of(read_case(TINY))
    rec["contingencies"] = [dict(contingency="trip_3", kind="gen_trip", element="3", t=5.0)]
    case = case_from_records(rec)
    assert list(case.contingencies.index) == ["trip_3"]


# ----------------------------------------------------------------------------- reading


def test_shipboard_reads_six_considered_contingencies():
    case = read_case(SHIP)
    c = case.contingencies
    assert {k: (r["kind"], r["element"]) for k, r in c.iterrows()} == SHIP_CONTINGENCIES
    assert (c["considered"] == "yes").all() and (c["t"] == 5.0).all()  # shipboard18_data.CONTINGENCY_TIME
    assert c["detection_delay"].isna().all()
    # step_40: scale_P = scale_Q = 1.8 (1.4 + 0.4, shipboard18_data.CONTINGENCIES)
    assert tuple(c.loc["step_40", ["scale_P", "scale_Q"]]) == (1.8, 1.8)
    # pulse_D13: 2 x base for 0.25 s every 1 s (shipboard18_data.PULSE)
    assert tuple(c.loc["pulse_D13", ["scale_P", "duration", "period"]]) == (2.0, 0.25, 1.0)
    assert pd.isna(c.loc["pulse_D13", "scale_Q"])  # blank = scale_P
    assert case.summary()["contingencies"] == 6
    # f_min 59.5 Hz (reconstructed, shipboard18_data.SECURITY); the other limits blank = not enforced
    s = case.settings
    assert s["f_min"] == 59.5 and s["rocof_max"] is None and s["qss_band"] is None and s["qss_time"] is None
    assert case.source_of("system", "f_min", "value").startswith("reconstructed: ")
    # the schema defaults: rocof_window 0.5 s, ufls_delay 0.1 s, security_penalty 10,000 $/Hz
    assert (s["rocof_window"], s["ufls_delay"], s["security_penalty"]) == (0.5, 0.1, 10000.0)


def test_shipboard_sheds_only_non_vital_loads():
    loads = read_case(SHIP).loads
    sheddable = loads[loads["shed_max"] > 0]
    # shipboard18_data.SHEDDABLE: the hotel and ship-service loads, shed_max 0.5, voll 10,000 $/MWh
    assert sorted(sheddable.index) == ["D2", "D5", "D7", "D9"]
    assert (sheddable["shed_max"] == 0.5).all() and (sheddable["voll"] == 10000.0).all()
    vital = loads[loads["shed_max"] == 0]
    assert vital["voll"].isna().all() and len(vital) == 10


def test_tiny2_has_no_contingencies():
    case = read_case(TINY)
    assert case.contingencies.empty
    assert list(case.contingencies.columns) == [c for c in SHEETS["contingencies"].column_names if c != "contingency"]
    assert (case.loads["shed_max"] == 0).all()


def test_a_workbook_without_the_sheet_has_no_contingencies(broken):
    def edit(wb):
        del wb["contingencies"]
    assert read_case(broken(TINY, edit)).issues == []  # an optional sheet: no warning either
    case = read_case(broken(SHIP, edit))  # only its provenance rows of the contingencies are left dangling
    assert {(i.severity, i.sheet) for i in case.issues} == {("warning", "provenance")}
    cont = case.contingencies
    assert cont.empty and cont.index.name == "contingency"
    assert list(cont.columns) == [c for c in SHEETS["contingencies"].column_names if c != "contingency"]
    pd.testing.assert_frame_equal(cont, empty_table("contingencies"))


def test_old_workbooks_without_the_new_columns_read_with_defaults(broken):
    """A workbook written before the security study (no shed_max/voll columns, no security settings)."""
    def edit(wb):
        ws = wb["loads"]
        for col in ("voll", "shed_max"):
            ws.delete_cols(header_col(ws, col))
        ws = wb["system"]
        for name in ("security_penalty", "ufls_delay", "qss_time", "qss_band", "rocof_window", "rocof_max", "f_min"):
            ws.delete_rows(find_row(ws, "name", name))
        del wb["contingencies"]
    case = read_case(broken(TINY, edit))
    assert (case.loads["shed_max"] == 0.0).all() and case.loads["voll"].isna().all()
    assert case.settings["f_min"] is None and case.settings["rocof_window"] == 0.5  # the schema's defaults


def test_a_case_without_the_table_copies_and_summarises():
    case = read_case(TINY)
    del case.tables["contingencies"]  # as a Case built in code without the optional sheet
    assert case.contingencies.empty
    copy = case.copy()
    assert copy.contingencies.empty and copy.summary()["contingencies"] == 0
    assert not case.provenance_table().empty
    ship = read_case(SHIP).copy()
    assert len(ship.contingencies) == 6


def test_template_has_the_sheet_and_the_columns(tmp_path):
    import openpyxl

    from mgdispatch.data.records import write_template

    wb = openpyxl.load_workbook(write_template(tmp_path / "t.xlsx"))
    names = wb.sheetnames
    assert names.index("contingencies") == names.index("events") + 1
    assert [c.value for c in wb["contingencies"][1]] == SHEETS["contingencies"].column_names
    assert {"shed_max", "voll"} <= {c.value for c in wb["loads"][1]}
    settings = {r[0] for r in wb["system"].iter_rows(min_row=2, values_only=True)}
    assert {"f_min", "rocof_max", "rocof_window", "qss_band", "qss_time", "ufls_delay", "security_penalty"} <= settings


def test_written_workbook_round_trips(tmp_path):
    case = read_case(SHIP)
    again = read_case(write_case(case, tmp_path / "copy.xlsx"))
    pd.testing.assert_frame_equal(again.contingencies, case.contingencies)
    pd.testing.assert_frame_equal(again.loads, case.loads)


@needs_soffice
def test_libreoffice_round_trip_reads_the_same_contingencies(tmp_path):
    case = read_case(SHIP)
    again = read_case(libreoffice_copy(write_case(case, tmp_path / "ship.xlsx"), tmp_path))
    pd.testing.assert_frame_equal(again.contingencies, case.contingencies, check_dtype=False)
    pd.testing.assert_frame_equal(again.loads, case.loads, check_dtype=False)
    for k in ("f_min", "rocof_max", "rocof_window", "qss_band", "qss_time", "ufls_delay", "security_penalty"):
        assert again.settings[k] == case.settings[k], k
