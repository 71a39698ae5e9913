"""`mgdispatch bench --suite realtime` (issue 12): the JSON contract and the table, on tiny2 at x1 and
x10 with two re-solves of each kind (the real suite runs the workbook at x1, x2, x4, x10 and the
100-bus synthetic case with at least 10; its numbers are in docs/performance.md, never asserted as
times here: a noisy machine's seconds are not a test)."""
from __future__ import annotations

import json
import math

from conftest import TINY
from mgdispatch.tools import bench_realtime as rt


def test_the_realtime_suite_reports_the_contract_keys_and_a_table():
    out = rt.run(str(TINY), resolves=2, cases=("x1", "x10"))
    json.loads(json.dumps(out, default=float))  # serializable as the CLI writes it
    for key in ("case0_cold_s", "resolve_load_s", "resolve_state_s", "resolve_shift_s", "x10_over_x1",
                "resolve_load_s_highs", "resolve_shift_s_highs"):
        assert key in out and math.isfinite(out[key]) and out[key] > 0, key
    x1 = out["cases"]["x1"]
    assert "error" not in x1, x1
    assert x1["resolve_load_s"]["n"] == 2 and x1["resolve_load_s"]["p95"] >= x1["resolve_load_s"]["median"]
    # the Dispatcher's first solve is the cold path's LP: the same optimum (Clarabel's gap, 1e-7)
    assert math.isclose(x1["dispatcher_objective"], x1["cold_objective"], rel_tol=1e-6)
    assert out["cases"]["x10"]["T_s"] == 10 * x1["T_s"]
    text = rt.render_markdown(out)
    assert "| x1 (2 buses, T = 7.5 s), clarabel" in text and "| x10 (2 buses, T = 75 s), clarabel" in text
    assert "Targets (issue 12)" in text


def test_a_failed_case_is_a_row_not_a_crash(tmp_path):
    out = rt.run(str(tmp_path / "missing.xlsx"), resolves=2, cases=("x1",))
    assert "error" in out["cases"]["x1"] and "case0_cold_s" not in out
    assert "failed:" in rt.render_markdown(out)
