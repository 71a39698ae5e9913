"""`mgdispatch bench --suite commit` (mgdispatch.tools.bench_commit): both commitment methods on synthetic
fleets, each run a row, a run not made or not finished a row with its reason.  No time is asserted
(benchmarks are not tests)."""
from __future__ import annotations

import pytest

from mgdispatch.data.commit_input import read_commitment
from mgdispatch.tools import bench_commit as bc


def test_the_fleet_is_a_valid_commitment_workbook(tmp_path):
    """Three units on six buses, each unit's trip, the day's periods, every value's provenance."""
    book, case = read_commitment(bc.write_fleet(3, tmp_path / "fleet.xlsx"))
    assert list(case.generators.index) == ["1", "2", "3"] and len(case.buses) == 6
    assert sorted(case.contingencies["element"]) == ["1", "2", "3"]
    assert list(book.periods["load_scale"]) == list(bc.DAY)
    assert (case.generators["c"] > 0).all()  # no-load costs: running a set fewer saves (else all-on wins)
    assert case.provenance["source"].str.startswith("reconstructed").all()


def test_both_methods_agree_on_a_two_unit_fleet(tmp_path):
    """Each method in its own interpreter: the same secured cost within 1e-6 relative (the issue's
    agreement); the 12-unit enumeration is a row that says why it was not run."""
    out = bc.run(units=(2,), workers=0, timeout=900)
    (row,) = out["fleets"]
    for m in bc.METHODS:
        assert "error" not in row[m], row[m]
        assert row[m]["judged"] > 0 and row[m]["lineups"] == [["1", "2"]] * len(bc.DAY)
    assert row["milp"]["secured_usd"] == pytest.approx(row["enumerate"]["secured_usd"], rel=1e-6)
    big = bc.run(units=(bc.ENUMERATE_UP_TO + 1,), methods=("enumerate",))  # refused before anything runs
    assert big["fleets"][0]["enumerate"] == {"error": f"not run: {2 ** (bc.ENUMERATE_UP_TO + 1) - 1:,} line-ups "
                                                      "per level"}
    out["fleets"] += [{"units": 12, "enumerate": {"error": "not run: 4,095 line-ups per level"},
                       "milp": {"error": "timed out after 1800 s", "wall_s": 1800.0}}]
    text = bc.render_markdown(out)
    assert "| 2 | enumerate | done |" in text and "| 2 | milp | done |" in text
    assert "| 12 | enumerate | not run: 4,095 line-ups per level |" in text
    assert "| 12 | milp | timed out after 1800 s | 1800 |" in text
