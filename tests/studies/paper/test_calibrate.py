"""`mgdispatch calibrate` reproduces the stored calibration and touches only its own cells."""
from __future__ import annotations

import json
import shutil

import openpyxl
import pytest

from conftest import ROOT, SHIP, TINY
from mgdispatch.studies.paper.calibrate import calibrate, write_settings
from mgdispatch.cli import main
from mgdispatch.data.validate import read_case

EXPECTED = json.loads((ROOT / "tests" / "expected" / "shipboard18.json").read_text())


def test_calibration_is_reproducible_from_uncalibrated_values():
    case = read_case(SHIP)
    case.settings.update(load_scale=1.0, agc_K_I=1.0)  # the values before calibration
    found = {c.setting: c for c in calibrate(case)}
    for name, spec in EXPECTED["calibrated"].items():
        assert found[name].value == pytest.approx(spec["value"], abs=1e-5), name
    # targets: paper Sec. IV-B, tolerances of issue 4 (0.1 % and 0.5 %)
    assert abs(found["load_scale"].rel_error) < 1e-3
    assert abs(found["agc_K_I"].rel_error) < 5e-3


def test_write_settings_changes_only_its_cells(tmp_path):
    dst = tmp_path / "c.xlsx"
    write_settings(SHIP, {"load_scale": 1.5}, {"load_scale": "calibrated: test"}, dst)
    a, b = openpyxl.load_workbook(SHIP), openpyxl.load_workbook(dst)
    changed = []
    for ws in a.worksheets:
        wb_ws = b[ws.title]
        for row in ws.iter_rows():
            for cell in row:
                if wb_ws[cell.coordinate].value != cell.value:
                    changed.append((ws.title, cell.coordinate))
    assert len(changed) == 2 and {s for s, _ in changed} == {"system", "provenance"}, changed
    case = read_case(dst)
    assert case.settings["load_scale"] == 1.5
    assert case.source_of("system", "load_scale", "value") == "calibrated: test"


def test_cli_refuses_to_overwrite_without_consent(tmp_path, capsys):
    dst = tmp_path / "ship.xlsx"
    shutil.copy(SHIP, dst)
    before = dst.read_bytes()
    assert main(["calibrate", str(dst)]) == 1  # neither -o nor --in-place
    other = tmp_path / "exists.xlsx"
    other.write_bytes(b"x")
    assert main(["calibrate", str(dst), "-o", str(other)]) == 1
    assert other.read_bytes() == b"x" and dst.read_bytes() == before


def test_kappa_sweep_trades_cost_for_frequency():
    """docs/validation.md's kappa sweep on tiny2 (two points): a larger penalty on |dw| (Eq. (21a))
    buys a shallower nadir and a smaller final deviation at a higher fuel cost, and each row is
    the Case 0 study run with that kappa (the same numbers as case0 on a copy with kappa set)."""
    from mgdispatch.studies.paper.kappa_sweep import kappa_sweep
    from mgdispatch.studies.paper.cases import case0

    tiny = read_case(TINY)
    lo, hi = kappa_sweep(tiny, (5.0, 1000.0))
    assert (lo["kappa"], hi["kappa"]) == (5.0, 1000.0)
    assert hi["cost_usd"] > lo["cost_usd"] and hi["nadir_hz"] > lo["nadir_hz"]
    assert abs(hi["df_T_mhz"]) <= abs(lo["df_T_mhz"])
    work = tiny.copy()
    work.settings["kappa"] = 1000.0
    assert hi["cost_usd"] == pytest.approx(case0(work).cost_usd, rel=1e-9)
