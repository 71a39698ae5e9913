"""mgdispatch.studies.security.traces and its files in a run folder (the trajectories themselves are
checked against the study in tests/report/test_tables_security.py, on the shipboard security report)."""
from __future__ import annotations

import pandas as pd

from conftest import TINY
from mgdispatch.studies.run import run_cases
from mgdispatch.studies.security.traces import PARQUET, SHEET_ROWS, sheets


def test_a_run_without_the_study_removes_an_earlier_runs_traces(tmp_path):
    """summary.json, results.xlsx and the two Parquet files of a security run belong together: a later
    run into the same folder without the study writes no traces and leaves none of the earlier ones
    behind (they would not be its summary's); a link of that name, not the product's file, is left."""
    out = tmp_path / "run"
    out.mkdir()
    (out / PARQUET["sec_traces"]).write_bytes(b"an earlier security run's")
    (tmp_path / "elsewhere.parquet").write_bytes(b"the user's")
    (out / PARQUET["sec_system"]).symlink_to(tmp_path / "elsewhere.parquet")
    run_cases(TINY, cases="0", out=out)
    assert not (out / PARQUET["sec_traces"]).exists()
    assert (out / PARQUET["sec_system"]).is_symlink() and (tmp_path / "elsewhere.parquet").read_bytes() == b"the user's"
    assert {"summary.json", "results.xlsx"} <= {p.name for p in out.iterdir()}


def test_a_table_longer_than_a_worksheet_keeps_the_secured_scenarios_in_the_sheet():
    """A worksheet holds 1,048,575 rows below its header: a longer table keeps the strategy ``secure``
    in results.xlsx (the Parquet file keeps every row); the keys become the sheet's index."""
    n = SHEET_ROWS // 2 + 1
    df = pd.DataFrame({"strategy": ["secure"] * n + ["0"] * n, "scenario": "base", "gen": "1",
                       "t": 0.0, "f_Hz_sim": 60.0})
    out = sheets({"sec_traces": df})["sec_traces"]
    assert len(out) == n and set(out.index.get_level_values("strategy")) == {"secure"}
    assert list(out.index.names) == ["strategy", "scenario", "gen", "t"]
