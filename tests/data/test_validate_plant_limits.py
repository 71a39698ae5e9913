"""The generators' plant-limit columns of the simulation (issue 27 item 2): deadband, ramp_rate and the
AVR's avr_K, avr_T, E_min, E_max; every bad value named at its generators!CELL, and the values as the
simulator's SimMachines (sim.from_case.machines: mHz and MW/s to pu).

tiny2 (data_xlsx/make_workbooks.py tiny2_records): generators "2" and "3" in rows 2 and 3, S_base 10 MVA,
f_nom 60 Hz.
"""
from __future__ import annotations

import numpy as np
import openpyxl

from conftest import TINY, header_col
from mgdispatch.data.records import records_of
from mgdispatch.data.validate import read_case, validate_workbook
from mgdispatch.data.xlsx_write import build_workbook
from mgdispatch.sim.from_case import machines


def book(tmp_path, **per_gen):
    r = records_of(read_case(TINY))
    for g in r["generators"]:
        g.update(per_gen.get(str(g["gen"]), {}))
    path = tmp_path / "g.xlsx"
    build_workbook(r).save(path)
    return path


def cell(path, column, row):
    ws = openpyxl.load_workbook(path, read_only=False)["generators"]
    return f"generators!{openpyxl.utils.get_column_letter(header_col(ws, column))}{row}"


def issues(path, severity):
    return [str(i) for i in validate_workbook(path) if i.severity == severity]


def test_bad_plant_limits_are_named_at_their_cells(tmp_path):
    path = book(tmp_path, **{"2": dict(avr_K=50.0, E_min=1.2, E_max=1.1), "3": dict(deadband=-5.0, ramp_rate=0.0)})
    errs = issues(path, "error")
    assert any(cell(path, "avr_T", 2) in e and "no avr_T" in e for e in errs), errs
    assert any(cell(path, "E_min", 2) in e and "above E_max" in e for e in errs), errs
    assert any(cell(path, "deadband", 3) in e for e in errs), errs
    assert any(cell(path, "ramp_rate", 3) in e for e in errs), errs


def test_avr_settings_without_a_gain_are_a_warning(tmp_path):
    path = book(tmp_path, **{"3": dict(avr_T=0.5)})
    assert not issues(path, "error")
    assert any(cell(path, "avr_K", 3) in w and "ignored" in w for w in issues(path, "warning"))


def test_the_simulator_gets_them_in_per_unit(tmp_path):
    """deadband 15 mHz -> 15e-3 / 60 pu of speed; ramp 2 MW/s -> 0.2 pu/s on 10 MVA; no AVR where avr_K is
    blank (NaN, has_avr False), limits infinite where blank."""
    path = book(tmp_path, **{"2": dict(deadband=15.0, ramp_rate=2.0, avr_K=40.0, avr_T=0.4, E_max=1.3)})
    m = machines(read_case(path))
    np.testing.assert_allclose(m.deadband, [15e-3 / 60.0, 0.0])
    np.testing.assert_allclose(m.ramp, [0.2, np.inf])
    assert m.has_avr.tolist() == [True, False]
    assert (m.avr_K[0], m.avr_T[0], m.E_max[0], m.E_min[0]) == (40.0, 0.4, 1.3, -np.inf)


def test_an_avr_too_fast_for_the_simulator_is_named_at_its_time_constant(tmp_path):
    """K_A = 200, T_A = 1 ms: its loop rate (1 + K_A) / T_A = 2e5 1/s, far above the simulator's fastest
    mode (data.size.check_stiffness, docs/untrusted_workbooks.md): an error at generators!avr_T with the
    stable range; T_A = 0.5 s passes."""
    errs = issues(book(tmp_path, **{"2": dict(avr_K=200.0, avr_T=0.001)}), "error")
    path = tmp_path / "g.xlsx"
    assert any(cell(path, "avr_T", 2) in e and "avr_T >= " in e for e in errs), errs
    assert not issues(book(tmp_path, **{"2": dict(avr_K=200.0, avr_T=0.5)}), "error")
