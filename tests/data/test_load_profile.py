"""Load profiles (mgdispatch.data.load_profile) and the input of a receding-horizon run
(mgdispatch.data.mpc_input): evaluation in closed form, the three readers alike, every bad row at its
row, the size limits, the bare-name rule, the mpc settings' cross-checks, and a LibreOffice round trip.

tiny2 (data_xlsx/make_workbooks.py tiny2_records): one load D1 on bus 2, P_d = 10 MW, Q_d = 3 MVAr,
load_scale 1, dt_D = 0.05 s, dt_S = 2.5 s, T = 7.5 s.  A test's mpc sheet is written by write_mpc, one
row per setting in schema order from row 2: window B2, duration B3, profile_file B4, forecast B5,
forecast_profile_file B6, forecast_sigma B7, forecast_bias B8, forecast_delay B9, forecast_seed B10."""
from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest
from conftest import DATA, SHIP, TINY, libreoffice_copy, needs_soffice

from mgdispatch.data import profiles
from mgdispatch.data.load_model import ROW_COLUMNS
from mgdispatch.data.load_profile import MAX_MESSAGES, read_profile, read_profile_sheet
from mgdispatch.data.mpc_input import read_mpc
from mgdispatch.data.profiles import profile_from_events
from mgdispatch.data.records import case_from_records, records_of, write_mpc
from mgdispatch.data.validate import read_case
from mgdispatch.data.xlsx import read_raw
from mgdispatch.errors import WorkbookError
from mgdispatch.limits import Limits

SHIP_MPC = DATA / "shipboard18_mpc.xlsx"
DT = 0.05  # tiny2's dt_D [s]


@pytest.fixture(scope="module")
def tiny():
    return read_case(TINY)


@pytest.fixture(scope="module")
def two(tiny):
    """tiny2 with a second load D2 on bus 1: P_d = 4 MW, Q_d = 1 MVAr."""
    rec = records_of(tiny)
    rec["loads"].append(dict(load_id="D2", bus="1", P_d=4.0, Q_d=1.0))
    return case_from_records(rec, name="two")


def write_csv(path, text: str):
    path.write_text(text)
    return path


def problems(exc) -> list[str]:
    return [str(i) for i in exc.value.issues]


def has(lines: list[str], start: str) -> bool:
    return any(line.startswith(start) for line in lines)


# ----------------------------------------------------------------------------- evaluation, closed forms


def test_level_ramp_and_pulse_in_closed_form(tmp_path, tiny):
    p = read_profile(write_csv(tmp_path / "p.csv", "t,load_id,kind,scale_P,scale_Q,P_d,duration,period,until\n"
                                                   "1,D1,level,1.2,,,,,\n"         # P 12, Q 3.6 (scale_Q = scale_P)
                                                   "5,D1,ramp,1.6,1.0,,,,\n"       # to P 16, Q 3 at t = 5
                                                   "6,D1,level,,,8,,,\n"           # 8 MW, Q at the base pf
                                                   "6.5,D1,pulse,,,1,0.25,0.5,7.4\n"), tiny)
    k = np.arange(151)  # the fast grid t = k dt_D over [0, 7.5]
    P, Q = p.loads(tiny, k * DT)
    at = lambda t: int(round(t / DT))  # noqa: E731 - index of instant t on the grid
    assert P.shape == Q.shape == (151, 1)
    assert (P[at(0.0), 0], Q[at(0.0), 0]) == (10.0, 3.0)  # before the first row: the base
    assert P[at(0.95), 0] == 10.0
    assert (P[at(1.0), 0], Q[at(1.0), 0]) == (12.0, pytest.approx(3.6, rel=1e-15))  # level from t on: 1.2 x 10, x 3
    # ramp midpoint t = 3 of [1, 5]: 12 + (16 - 12) / 2 = 14 MW, 3.6 + (3.0 - 3.6) / 2 = 3.3 MVAr
    assert P[at(3.0), 0] == pytest.approx(14.0, rel=1e-12) and Q[at(3.0), 0] == pytest.approx(3.3, rel=1e-12)
    assert (P[at(5.0), 0], Q[at(5.0), 0]) == (16.0, 3.0)  # reached at t = 5, held
    assert P[at(5.95), 0] == 16.0
    assert (P[at(6.0), 0], Q[at(6.0), 0]) == (8.0, 2.4)  # 8 MW at the base pf: 8 x 3 / 10 = 2.4 MVAr
    # pulses: +1 MW (Q_d blank = 0) on [6.5, 6.75) and [7.0, 7.25); the start 7.5 is not before until = 7.4
    on = {6.5: 9.0, 6.7: 9.0, 6.75: 8.0, 6.95: 8.0, 7.0: 9.0, 7.2: 9.0, 7.25: 8.0, 7.5: 8.0}
    assert {t: P[at(t), 0] for t in on} == on
    assert Q[at(6.5), 0] == 2.4
    assert p.end_s == 7.4  # the train's until


def test_star_megawatts_and_load_scale(tmp_path, two):
    case = two.copy()
    case.settings["load_scale"] = 2.0
    p = read_profile(write_csv(tmp_path / "p.csv", "t,load_id,kind,scale_P,P_d,duration\n"
                                                   "0,*,level,1.5,,\n"   # D1 1.5 x 10 x 2 = 30, D2 1.5 x 4 x 2 = 12
                                                   "2,D2,level,,5,\n"    # D2 5 MW, load_scale not applied
                                                   "4,*,ramp,1.0,,\n"    # each load from its own previous value
                                                   "5,*,pulse,,1,1\n"), case)
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    P, Q = p.loads(case, t)
    assert list(P[:, 0]) == [30.0, 27.5, 25.0, 22.5, 20.0, 21.0, 20.0]  # D1: 30 (t 0) -> 20 (t 4), +1 in [5, 6)
    assert list(P[:, 1]) == [12.0, 12.0, 5.0, 6.5, 8.0, 9.0, 8.0]  # D2: 5 (t 2) -> 1.0 x 4 x 2 = 8 (t 4)
    assert Q[0, 0] == 9.0 and Q[0, 1] == 3.0  # scale_Q blank = scale_P: 1.5 x 3 x 2, 1.5 x 1 x 2
    assert Q[2, 1] == 1.25  # 5 MW at D2's base pf: 5 x 1 / 4
    Pb, Qb = p.bus_loads(case, t)
    assert list(case.buses.index) == ["1", "2"]  # D2 is on bus 1, D1 on bus 2
    assert list(Pb[5]) == [9.0, 21.0] and np.array_equal(Pb, P[:, ::-1]) and np.array_equal(Qb, Q[:, ::-1])
    empty = read_profile(write_csv(tmp_path / "e.csv", "t,load_id\n"), case)
    assert list(empty.loads(case, t[:1])[0][0]) == [20.0, 8.0]  # the base x load_scale: 10 x 2, 4 x 2
    assert any("no rows" in i.message for i in empty.issues)


def test_a_pulse_train_of_more_pulses_than_instants_gives_the_same_values(tmp_path, tiny):
    # 0.1 s on every 0.25 s from t = 0.5 until 7 s (26 pulses): on the 151 instants of the fast grid each pulse is
    # a box; on 5 of those instants the train has more pulses than instants and is evaluated by its phase
    p = read_profile(write_csv(tmp_path / "p.csv", "t,load_id,kind,P_d,Q_d,duration,period,until\n"
                                                   "0.5,D1,pulse,2,0.5,0.1,0.25,7\n"), tiny)
    dense = np.arange(151) * DT
    pick = [10, 11, 12, 135, 140]  # t = 0.5 (on), 0.55 (on), 0.6 (off: the pulse ends), 6.75 (on), 7.0 (off: until)
    P, Q = p.loads(tiny, dense)
    Ps, Qs = p.loads(tiny, dense[pick])
    assert np.array_equal(Ps, P[pick]) and np.array_equal(Qs, Q[pick])
    assert list(Ps[:, 0]) == [12.0, 12.0, 10.0, 12.0, 10.0]  # base 10 MW + 2 MW while on
    assert list(Qs[:, 0]) == [3.5, 3.5, 3.0, 3.5, 3.0]  # base 3 MVAr + 0.5 MVAr while on


def test_later_rows_win_at_equal_times(tmp_path, tiny):
    p = read_profile(write_csv(tmp_path / "p.csv", "t,load_id,scale_P\n1,D1,1.2\n1,D1,1.3\n"), tiny)
    assert p.loads(tiny, [1.0])[0][0, 0] == 13.0  # the second row: 1.3 x 10


def crowded(tiny, extra: int):
    """tiny2 with ``extra`` more loads on bus 2 (awkward values, so the order of a sum shows) and an event on
    the second one."""
    rec = records_of(tiny)
    rec["loads"] += [dict(load_id=f"X{i}", bus="2", P_d=0.1 * (i + 1), Q_d=0.7 / (i + 3)) for i in range(extra)]
    rec["events"].append(dict(event="drop", t=5.0, load_id="X0", scale_P=0.3, scale_Q=0.35))
    return case_from_records(rec, name=f"crowded{extra}")


def test_the_events_sheet_as_a_profile_gives_bus_loads_exactly(tiny):
    # the shipboard case (one load per bus), two loads on a bus (the numpy sum), three (pandas' groupby)
    for case in (read_case(SHIP), crowded(tiny, 1), crowded(tiny, 2), tiny):
        times = profiles.fast_times(case)
        prof = profile_from_events(case)
        P, Q = prof.bus_loads(case, times)
        ref_P, ref_Q = profiles.bus_loads(case, times)
        assert np.array_equal(P, ref_P.to_numpy()) and np.array_equal(Q, ref_Q.to_numpy())
        assert prof.source == "events sheet" and list(prof.rows.columns) == list(ROW_COLUMNS)
    assert list(prof.rows["row"]) == [2]  # tiny2's one event, events!2


# ----------------------------------------------------------------------------- the three readers alike

ROWS = [dict(t=0.0, load_id="D1", kind="level", scale_P=1.1),
        dict(t=1.0, load_id="*", kind="ramp", scale_P=1.3, scale_Q=0.9),
        dict(t=2.0, load_id="D2", kind="level", P_d=3.5, Q_d=0.5),
        dict(t=2.5, load_id="D1", kind="pulse", P_d=0.7, Q_d=0.1, duration=0.2, period=0.6, until=6.0),
        dict(t=3.05, load_id="D2", kind="level", P_d=2.25)]


def test_csv_parquet_and_the_profile_sheet_read_the_same(tmp_path, two):
    df = pd.DataFrame(ROWS)
    df.to_csv(tmp_path / "p.csv", index=False)
    df.to_parquet(tmp_path / "p.parquet", index=False)
    book = write_mpc({"profile": ROWS}, tmp_path / "book.xlsx", with_case=records_of(two))
    read = [read_profile(tmp_path / "p.csv", two), read_profile(tmp_path / "p.parquet", two),
            read_mpc(book)[0].truth, read_profile_sheet(read_raw(book).sheets["profile"], two)]
    assert [p.source for p in read] == ["p.csv", "p.parquet", "profile sheet", "profile sheet"]
    times = np.arange(151) * DT
    ref = read[0].loads(two, times)
    for p in read[1:]:
        pd.testing.assert_frame_equal(p.rows, read[0].rows)
        got = p.loads(two, times)
        assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])
    assert list(read[0].rows["row"]) == [2, 3, 4, 5, 6]  # header row 1, the records from row 2


def test_a_semicolon_csv_reads_decimal_commas(tmp_path, tiny):
    p = read_profile(write_csv(tmp_path / "p.csv", "t;load_id;scale_P\n0,5;D1;1,5\n"), tiny)
    assert p.loads(tiny, [1.0])[0][0, 0] == 15.0  # 1,5 x 10 MW


# ----------------------------------------------------------------------------- bad rows, each at its row

BAD = ("t,load_id,kind,scale_P,P_d,duration,period,until\n"  # row 1
       "0,D1,level,1.0,,,,\n"       # row 2: fine
       "2,D1,level,abc,,,,\n"       # row 3: scale_P not a number (D3)
       ",D1,level,1.0,,,,\n"        # row 4: t blank (A4)
       "1,D1,level,1.0,,,,\n"       # row 5: t = 1 after t = 2 of row 3 (A5)
       "3,D1x,level,1.0,,,,\n"      # row 6: unknown load (B6)
       "4,D1,level,1.0,5,,,\n"      # row 7: scale_P and P_d (D7)
       "5,D1,level,,,,,\n"          # row 8: neither (D8)
       "6,D1,pulse,,,,,\n"          # row 9: a pulse without duration (F9) and P_d (E9)
       "7,D1,pulse,,1,1,0.5,\n"     # row 10: period <= duration (G10)
       "8,D1,pulse,,1,1,2,8\n"      # row 11: until <= t (H11)
       "9,D1,level,-1,,,,\n"        # row 12: negative (D12)
       "10,D1,level,1e12,,,,\n"     # row 13: magnitude above 1e9 (D13)
       "11,D1,level,inf,,,,\n"      # row 14: not finite (D14)
       "12,D1,level,1.0,,2,,\n"     # row 15: a duration on a level row: a warning (F15)
       "nan,D1,level,1.0,,,,\n"     # row 16: t 'nan' (A16)
       "13,D1,jump,1.0,,,,\n")      # row 17: unknown kind (C17)


def test_every_bad_row_is_reported_at_its_row(tmp_path, tiny):
    with pytest.raises(WorkbookError) as exc:
        read_profile(write_csv(tmp_path / "ship.csv", BAD), tiny)
    got = problems(exc)
    expected = [
        "ship.csv!D3: 'abc' is not a number (column 'scale_P')",
        "ship.csv!A4: empty value: column 't' [s] is required",
        "ship.csv!A5: t = 1 s is before t = 2 s of row 3: the rows are a time series, in non-decreasing t",
        "ship.csv!B6: load_id 'D1x' is not a load_id of sheet 'loads' or \"*\" (did you mean 'D1'?)",
        "ship.csv!D7: a level row gives scale_P (a multiple of the load's base P_d) or P_d (MW), not both",
        "ship.csv!D8: a level row needs scale_P",
        "ship.csv!F9: a pulse needs a duration",
        "ship.csv!E9: a pulse needs P_d",
        "ship.csv!G10: period = 0.5 s must be longer than duration = 1 s",
        "ship.csv!H11: until = 8 s must be after t = 8 s",
        "ship.csv!D12: -1 is out of bounds: scale_P must be >= 0",
        "ship.csv!D13: 1e+12 is outside the magnitudes mgdispatch accepts",
        "ship.csv!D14: inf is not a finite number",
        "ship.csv!F15: warning: duration is ignored for a level row",
        "ship.csv!A16: 'nan' is not a number",
        "ship.csv!C17: 'jump' is not one of level, ramp, pulse",
    ]
    missing = [e for e in expected if not has(got, e)]
    assert not missing, (missing, got)
    assert len(exc.value.errors) == len(expected) - 1  # one error per bad cell (row 15 is a warning), no more


def test_mixing_scales_and_megawatts_and_a_zero_base(tmp_path, two):
    case = two.copy()
    case.tables["loads"] = case.loads.copy()
    case.tables["loads"].loc["D2", "P_d"] = 0.0  # base P_d 0: no base power factor
    with pytest.raises(WorkbookError) as exc:
        read_profile(write_csv(tmp_path / "m.csv", "t,load_id,kind,scale_P,scale_Q,P_d,Q_d,duration\n"
                                                   "0,D1,level,1.1,,,0.5,\n"    # row 2: Q_d with scale_P (G2)
                                                   "0,D1,level,,1.1,2,,\n"      # row 3: scale_Q with P_d (E3)
                                                   "0,D2,level,,,2,,\n"         # row 4: D2's base P_d is 0 (F4)
                                                   "0,D1,pulse,1.2,,1,,1\n"), case)  # row 5: scale_P on a pulse (D5)
    got = problems(exc)
    for e in ("m.csv!G2: Q_d (MVAr) goes with P_d (MW)", "m.csv!E3: scale_Q goes with scale_P",
              "m.csv!F4: load(s) 'D2' have base P_d = 0", "m.csv!D5: a pulse adds P_d MW"):
        assert has(got, e), (e, got)


def test_missing_and_unknown_columns_and_ragged_rows(tmp_path, tiny):
    with pytest.raises(WorkbookError, match=r"m.csv!1:1: missing column 'load_id'"):
        read_profile(write_csv(tmp_path / "m.csv", "t,scale_P\n0,1\n"), tiny)
    p = read_profile(write_csv(tmp_path / "u.csv", "t,load_id,scal_P,scale_P\n0,D1,1,1.2\n"), tiny)
    assert [str(i) for i in p.issues] == ["u.csv!C1: warning: unknown column 'scal_P' is ignored (did you mean "
                                          "'scale_P'?)"]
    with pytest.raises(WorkbookError, match=r"r.csv!3:3: row 3 has 4 values, more than the 3 columns of the header "
                                            r".*decimal comma"):
        read_profile(write_csv(tmp_path / "r.csv", "t,load_id,scale_P\n0,D1,1\n1,D1,1,5\n"), tiny)
    with pytest.raises(WorkbookError, match=r"a load profile is a .csv or .parquet file, not .txt"):
        read_profile(write_csv(tmp_path / "p.txt", "t,load_id\n"), tiny)


def test_rows_are_numbered_in_a_sheet_and_in_parquet(tmp_path, two):
    rows = [dict(t=1.0, load_id="D1", scale_P=1.0), dict(t=0.5, load_id="D1", scale_P=1.0),
            dict(t=2.0, load_id="D9", scale_P=1.0)]
    book = write_mpc({"profile": rows}, tmp_path / "book.xlsx", with_case=records_of(two))
    with pytest.raises(WorkbookError) as exc:
        read_mpc(book)
    got = problems(exc)  # sheet profile in schema column order: t = A, load_id = B (write_mpc)
    assert has(got, "profile!A3: t = 0.5 s is before t = 1 s of row 2") and has(got, "profile!B4: load_id 'D9'")
    pd.DataFrame(rows).to_parquet(tmp_path / "p.parquet", index=False)
    with pytest.raises(WorkbookError) as exc:
        read_profile(tmp_path / "p.parquet", two)
    got = problems(exc)  # record i is row i + 2; the columns in the file's order t, load_id, scale_P
    assert has(got, "p.parquet!A3: t = 0.5 s is before t = 1 s of row 2") and has(got, "p.parquet!B4: load_id 'D9'")


def test_many_bad_rows_are_listed_up_to_a_cap(tmp_path, tiny):
    n = 200
    text = "t,load_id,scale_P\n" + "".join(f"{i},DX,1\n" for i in range(n))  # every row an unknown load
    with pytest.raises(WorkbookError) as exc:
        read_profile(write_csv(tmp_path / "p.csv", text), tiny)
    assert len(exc.value.errors) == MAX_MESSAGES + 1
    assert str(exc.value.issues[-1]) == f"p.csv: and {n - MAX_MESSAGES} more error(s) (the first 50 are listed)"


# ----------------------------------------------------------------------------- size limits


def test_profile_rows_refuses_a_file_before_reading_it(tmp_path, tiny, monkeypatch):
    path = write_csv(tmp_path / "p.csv", "t,load_id,scale_P\n" + "".join(f"{i},D1,1\n" for i in range(10)))
    df = pd.DataFrame({"t": np.arange(10.0), "load_id": "D1", "scale_P": 1.0})
    df.to_parquet(tmp_path / "p.parquet", index=False)
    import pyarrow.parquet as pq

    def never(*args, **kwargs):
        raise AssertionError("the file was parsed")

    monkeypatch.setattr(pd, "read_csv", never)
    monkeypatch.setattr(pq.ParquetFile, "read", never)
    small = Limits(profile_rows=5)
    with pytest.raises(WorkbookError, match=r"p.csv: the file holds at least \d+ rows, more than the limit of 5 "
                                            r".*--limit profile_rows=VALUE"):
        read_profile(path, tiny, small)
    with pytest.raises(WorkbookError, match=r"p.parquet: the file holds 10 rows, more than the limit of 5"):
        read_profile(tmp_path / "p.parquet", tiny, small)  # from the metadata: 10 records
    with pytest.raises(WorkbookError, match=r"larger than the limit of 1e-06 MiB .*profile_mib"):
        read_profile(path, tiny, Limits(profile_mib=1e-6))
    monkeypatch.undo()
    assert len(read_profile(path, tiny, Limits(profile_rows=10)).rows) == 10  # 10 records: at the limit


def test_profile_rows_bounds_the_sheet_too(tmp_path, tiny):
    book = write_mpc({"profile": ROWS[:1] * 3}, tmp_path / "book.xlsx", with_case=records_of(tiny))
    with pytest.raises(WorkbookError, match=r"profile: the profile has 3 rows, more than the limit of 2"):
        read_mpc(book, limits=Limits(profile_rows=2))


# ----------------------------------------------------------------------------- the mpc sheet


def mpc_book(tmp_path, case, settings, name="book.xlsx", profile=None):
    records = {"mpc": settings} | ({"profile": profile} if profile is not None else {})
    return write_mpc(records, tmp_path / name, overwrite=True, with_case=records_of(case))


def test_profile_files_are_bare_names_beside_the_workbook(tmp_path, tiny):
    (tmp_path / "sub").mkdir()
    for name in ("../p.csv", "sub/p.csv", ".p.csv", "p.txt", "sub\\p.csv"):
        with pytest.raises(WorkbookError) as exc:
            read_mpc(mpc_book(tmp_path, tiny, {"profile_file": name}))
        assert has(problems(exc), f"mpc!B4: profile_file {name!r} must be the file name of a .csv or .parquet file "
                                  "in the folder of this workbook (no folder, no ..)")
    with pytest.raises(WorkbookError, match=r"mpc!B4: profile_file 'gone.csv': no such file beside this workbook"):
        read_mpc(mpc_book(tmp_path, tiny, {"profile_file": "gone.csv"}))
    with pytest.raises(WorkbookError, match=r"mpc!B6: forecast_profile_file '../f.csv' must be the file name"):
        read_mpc(mpc_book(tmp_path, tiny, {"forecast": "profile", "forecast_profile_file": "../f.csv"}))
    with pytest.raises(WorkbookError, match=r"mpc!B6: forecast = profile needs forecast_profile_file"):
        read_mpc(mpc_book(tmp_path, tiny, {"forecast": "profile"}))
    write_csv(tmp_path / "p.csv", "t,load_id,scale_P\n1,D1,1.2\n")
    pd.DataFrame([dict(t=1.0, load_id="D1", scale_P=1.1)]).to_parquet(tmp_path / "f.parquet")
    book, _ = read_mpc(mpc_book(tmp_path, tiny, {"profile_file": "p.csv", "forecast": "profile",
                                                 "forecast_profile_file": "f.parquet"}))
    assert book.truth.source == "p.csv" and book.forecast_profile.source == "f.parquet"
    assert has([str(i) for i in book.issues], "events: warning: the events sheet's 1 event(s) are not used")


def test_the_truth_by_precedence(tmp_path, tiny):
    write_csv(tmp_path / "p.csv", "t,load_id,scale_P\n1,D1,1.2\n")
    write_csv(tmp_path / "q.csv", "t,load_id,scale_P\n1,D1,1.3\n")
    sheet = [dict(t=1.0, load_id="D1", scale_P=1.4)]
    assert read_mpc(mpc_book(tmp_path, tiny, {}))[0].truth.source == "events sheet"  # no profile at all
    assert read_mpc(mpc_book(tmp_path, tiny, {}, profile=sheet))[0].truth.source == "profile sheet"
    book, _ = read_mpc(mpc_book(tmp_path, tiny, {"profile_file": "p.csv"}, profile=sheet))
    assert book.truth.source == "p.csv" and has([str(i) for i in book.issues], "profile: warning: the profile sheet "
                                                                               "is not read")
    book, _ = read_mpc(mpc_book(tmp_path, tiny, {"profile_file": "p.csv"}), profile_path=tmp_path / "q.csv")
    assert book.truth.source == "q.csv" and has([str(i) for i in book.issues], "mpc!B4: warning: profile_file 'p.csv' "
                                                                               "is not read")


def test_the_mpc_settings_cross_checks_at_their_cells(tmp_path, tiny):
    bad = {"window": 7.4, "duration": 8.0, "forecast": "noise", "forecast_bias": -1.0, "forecast_delay": 0.07}
    with pytest.raises(WorkbookError) as exc:
        read_mpc(mpc_book(tmp_path, tiny, bad))
    got = problems(exc)
    for e in ("mpc!B2: window = 7.4 s is not a whole multiple of dt_S = 2.5 s",
              "mpc!B3: duration = 8 s is not a whole multiple of dt_S = 2.5 s",
              "mpc!B8: forecast_bias = -1 must be > -1",
              "mpc!B9: forecast_delay = 0.07 s is not a whole multiple of dt_D = 0.05 s"):
        assert has(got, e), (e, got)
    assert len(exc.value.errors) == 4
    book, _ = read_mpc(mpc_book(tmp_path, tiny, {"window": 5.0, "forecast": "perfect", "forecast_sigma": 0.1,
                                                 "forecast_profile_file": "f.csv"}))
    warned = [str(i) for i in book.issues]
    assert has(warned, "mpc!B7: warning: forecast_sigma = 0.1 is ignored: forecast is 'perfect'")
    assert has(warned, "mpc!B6: warning: forecast_profile_file 'f.csv' is ignored")
    assert book.settings["window"] == 5.0 and book.settings["duration"] == 7.5  # blank duration = tiny2's T
    assert book.cell("window") == "B2"


def test_a_case_reader_passes_over_the_mpc_sheets():
    case = read_case(SHIP_MPC)
    assert not case.warnings  # no "unknown sheet", and the provenance rows of mpc and profile are known


# ----------------------------------------------------------------------------- the bundled example


def test_the_bundled_example_reads_clean_and_stays_within_capacity():
    book, case = read_mpc(SHIP_MPC)
    assert book.issues == [] and book.forecast_profile is None
    want = {"window": 7.5, "duration": 600.0, "forecast": "noise", "forecast_sigma": 0.02, "forecast_bias": 0.0,
            "forecast_delay": 0.0, "forecast_seed": 2026, "baselines": "yes"}  # make_workbooks.py MPC_SETTINGS
    assert {k: book.settings[k] for k in want} == want
    assert len(case.events) == 0 and len(book.truth.rows) == 26  # data_xlsx/README.md: 26 profile rows
    P, _ = book.truth.loads(case, np.arange(12000) * DT)  # 600 s on the fast grid
    total = P.sum(axis=1)
    # data_xlsx/README.md: 20.22 MW at the start, peak 25.66 MW at t = 300 s, within 70 MW of P_g_max
    assert round(total[0], 2) == 20.22 and round(total.max(), 2) == 25.66 and total.argmax() == 6000
    assert case.generators["P_g_max"].sum() == 70.0


@needs_soffice
def test_libreoffice_round_trip_reads_the_same_profile_and_settings(tmp_path):
    book, case = read_mpc(SHIP_MPC)
    src = tmp_path / "shipboard18_mpc.xlsx"
    shutil.copy(SHIP_MPC, src)
    again, case_again = read_mpc(libreoffice_copy(src, tmp_path))
    pd.testing.assert_frame_equal(again.truth.rows, book.truth.rows)
    assert again.settings == book.settings and again.issues == book.issues
    times = np.arange(12000) * DT  # LibreOffice keeps 15 significant digits of the loads sheet's Q_d
    assert np.allclose(again.truth.loads(case_again, times)[1], book.truth.loads(case, times)[1], rtol=1e-13)


# ----------------------------------------------------------------------------- hostile profiles (review of issue 16)


def test_many_pulse_rows_are_made_in_bounded_chunks_with_the_same_result(tmp_path, tiny, monkeypatch):
    """1,000 pulse rows, each 0.05 s every 0.1 s, over 1,000 instants: 500,000 boxes.  Made in
    chunks of _BOX_CHUNK boxes (memory a few arrays of that length); the chunking changes nothing:
    each instant at k * 0.05 s is on for even k (t mod 0.1 < 0.05), so the added load there is
    1,000 x 1e-3 MW = 1 MW (up to the rounding of 1,000 additions) and 0 for odd k."""
    import mgdispatch.data.load_model as lp

    rows = ["t,load_id,kind,P_d,duration,period"] + ["0,D1,pulse,0.001,0.05,0.1"] * 1000
    prof = read_profile(write_csv(tmp_path / "p.csv", "\n".join(rows) + "\n"), tiny)
    times = np.arange(1000) * DT
    P_whole, _ = prof.loads(tiny, times)
    monkeypatch.setattr(lp, "_BOX_CHUNK", 777)
    P_chunked, _ = prof.loads(tiny, times)
    np.testing.assert_allclose(P_chunked, P_whole, rtol=0, atol=1e-12)
    np.testing.assert_allclose(P_whole[::2, 0], 11.0, rtol=1e-12)  # base 10 MW + 1 MW of pulses
    np.testing.assert_array_equal(P_whole[1::2, 0], 10.0)


def test_a_parquet_file_of_long_text_is_refused_before_it_is_converted(tmp_path, tiny):
    """A 1 MiB load_id repeated in 300 rows is a file of about 1 KiB (dictionary-encoded): refused at
    its column from the dictionary, never expanded; a long text in a CSV is quoted short."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from mgdispatch.data.load_profile import MAX_TEXT, QUOTED

    big = "x" * 2**20
    pq.write_table(pa.table({"t": [0.0] * 300, "load_id": pa.array([big] * 300).dictionary_encode(),
                             "scale_P": [1.0] * 300}), tmp_path / "big.parquet", compression="zstd")
    with pytest.raises(WorkbookError) as exc:
        read_profile(tmp_path / "big.parquet", tiny)
    assert problems(exc) == [f"big.parquet!B1: column 'load_id' holds a value longer than {MAX_TEXT} characters "
                             "(an id or a kind is a short name)"]
    with pytest.raises(WorkbookError) as exc:
        read_profile(write_csv(tmp_path / "long.csv", "t,load_id,scale_P\n0," + "y" * 5000 + ",1\n"), tiny)
    (msg,) = problems(exc)
    assert msg.startswith(f"long.csv!B2: load_id {'y' * QUOTED!r}... (5000 characters) is not a load_id")
    assert len(msg) < 200
