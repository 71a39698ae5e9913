"""The commitment sheets as engineers meet them (issue 28): the bundled day read back after a real
spreadsheet program saved it, and the template's empty sheets."""
from __future__ import annotations

import pandas as pd
import pytest

from conftest import DATA, libreoffice_copy, needs_soffice
from mgdispatch.data.commit_input import read_commitment
from mgdispatch.errors import WorkbookError

DAY = DATA / "shipboard18_day.xlsx"


@needs_soffice
def test_the_day_saved_by_libreoffice_reads_the_same(tmp_path):
    book, case = read_commitment(DAY)
    book2, case2 = read_commitment(libreoffice_copy(DAY, tmp_path))
    assert book2.settings == book.settings
    pd.testing.assert_frame_equal(book2.periods, book.periods)
    pd.testing.assert_frame_equal(book2.units, book.units)
    pd.testing.assert_frame_equal(case2.generators, case.generators)
    assert book2.issues == book.issues == []


def test_the_day_has_every_value_sourced():
    _, case = read_commitment(DAY)
    prov = case.provenance
    for sheet in ("periods", "units"):
        assert ((prov["sheet"] == sheet) & prov["source"].str.startswith("reconstructed: ")).any(), sheet


def test_the_commit_template_is_refused_for_its_empty_periods(tmp_path):
    """`mgdispatch template --commit`: every sheet present, the periods sheet empty, which a commitment
    refuses at the sheet (a day needs periods), not with a crash."""
    from mgdispatch.data.records import write_commit_template

    path = write_commit_template(tmp_path / "t.xlsx")
    with pytest.raises(WorkbookError) as err:
        read_commitment(path)
    assert any(i.sheet == "periods" and "no period" in i.message for i in err.value.issues)
