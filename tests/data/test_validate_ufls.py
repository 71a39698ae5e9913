"""The ``ufls`` sheet (under-frequency load-shedding stages): read, checked (every bad value at its
``sheet!CELL``, data.validate.check_ufls), turned into the simulator's stages (sim.from_case.ufls_stages)
and round-tripped through LibreOffice.

Cells as write_case lays the sheet out (schema column order, header in row 1): A stage, B f_threshold,
C delay, D loads, E fraction, F in_service, G notes; the rows in the order given, from row 2.
tiny2 (data_xlsx/make_workbooks.py tiny2_records): one load D1 of 10 MW (3 MVAr) at bus 2, S_base 10 MVA,
f_nom 60 Hz, the paper's step to 1.4 x at 2.5 s.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from conftest import TINY, libreoffice_copy, needs_soffice
from mgdispatch.data.records import case_from_records, records_of, write_case
from mgdispatch.data.validate import read_case, validate_workbook
from mgdispatch.sim.from_case import ufls_stages


def stage(**kw):
    row = dict(stage="UF1", f_threshold=59.3, delay=0.2, loads="D1", fraction=0.5)
    row.update(kw)
    return row


def book(tmp_path, *stages, **system):
    r = records_of(read_case(TINY))
    r["ufls"] = list(stages)
    r["system"].update(system)
    from mgdispatch.data.xlsx_write import build_workbook

    path = tmp_path / "uf.xlsx"
    build_workbook(r).save(path)
    return path


def messages(path, severity="error"):
    return [str(i) for i in validate_workbook(path) if i.severity == severity]


def test_bad_stages_are_named_at_their_cells(tmp_path):
    path = book(tmp_path, stage(stage="hi", f_threshold=60.0), stage(stage="ghost", loads="D1; D9"),
                stage(stage="none", loads=" ; "), stage(stage="neg", delay=-0.1), stage(stage="big", fraction=1.5))
    errs = messages(path)
    assert any("ufls!B2" in e and "below f_nom = 60 Hz" in e for e in errs), errs
    assert any("ufls!D3" in e and "'D9'" in e and "not in sheet loads" in e for e in errs), errs
    assert any("ufls!D4" in e and "name the loads" in e for e in errs), errs
    assert any("ufls!C5" in e for e in errs), errs
    assert any("ufls!E6" in e for e in errs), errs


def test_a_load_shed_more_than_whole_is_refused_and_one_out_of_service_row_does_not_count(tmp_path):
    """0.6 + 0.5 of D1 over two stages in service: more than the load; the same with the second stage
    out of service: fine."""
    errs = messages(book(tmp_path, stage(fraction=0.6), stage(stage="UF2", fraction=0.5, loads="*")))
    assert any("more than the whole of load(s) 'D1' (1.1)" in e for e in errs), errs
    assert not messages(book(tmp_path, stage(fraction=0.6), stage(stage="UF2", fraction=0.5, in_service="no")))


def test_unpriced_loads_and_f_min_below_a_threshold_are_warnings(tmp_path):
    """tiny2's D1 has no voll: its shed energy is not priced; f_min 59.2 Hz below the 59.3 Hz stage: the
    security LP does not see the relay."""
    warns = messages(book(tmp_path, stage(), f_min=59.2), "warning")
    assert any("'D1'" in w and "not priced" in w for w in warns), warns
    assert any("system!" in w and "f_min = 59.2 Hz is below" in w and "59.3 Hz" in w for w in warns), warns
    assert not any("f_min" in w for w in messages(book(tmp_path, stage(), f_min=59.5), "warning"))


def test_the_stages_shed_the_named_loads_as_scheduled_when_they_operate():
    """One stage at half of D1: before the step (t = 1 s) 0.5 x 10 MW / 10 MVA = 0.5 pu and 0.15 pu at bus
    2 (index 1), after it (t = 3 s) 0.5 x 14 MW = 0.7 pu, Q unchanged (the step's scale_Q is 1); a
    stage out of service is left out."""
    r = records_of(read_case(TINY))
    r["ufls"] = [stage(), stage(stage="off", in_service="no")]
    (s,) = ufls_stages(case_from_records(r, name="uf"))
    assert (s.id, s.f_hz, s.delay, s.load_ids) == ("UF1", 59.3, 0.2, ("D1",))
    P, Q = s.shed(1.0)
    np.testing.assert_allclose(P, [0.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(Q, [0.0, 0.15], atol=1e-12)
    P, Q = s.shed(3.0)
    np.testing.assert_allclose(P, [0.0, 0.7], atol=1e-12)
    np.testing.assert_allclose(Q, [0.0, 0.15], atol=1e-12)


def test_no_sheet_means_no_relays():
    assert ufls_stages(read_case(TINY)) == []


@needs_soffice
def test_libreoffice_round_trip_reads_the_same_stages(tmp_path):
    r = records_of(read_case(TINY))
    r["ufls"] = [stage(), stage(stage="UF2", f_threshold=59.0, delay=0.0, loads="*", fraction=0.25, notes="=1+1")]
    case = case_from_records(r, name="uf")
    again = read_case(libreoffice_copy(write_case(case, tmp_path / "uf.xlsx"), tmp_path))
    pd.testing.assert_frame_equal(again.tables["ufls"], case.tables["ufls"], check_dtype=False)
    assert again.tables["ufls"].at["UF2", "notes"] == "=1+1"  # text, never a formula
