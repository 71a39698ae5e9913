"""The typed results (issue 25 item 2): a run's cases, the security study's, mpc's and a sweep's
summaries are dataclasses whose fields the readers use, and whose ``to_json()`` is the file
(tests/contracts/test_summary_contract.py and tests/contracts/test_result_files_contract.py compare the files with the
stored ones; here: the fields are the file's values, and the lenient readers of files from disk)."""
from __future__ import annotations

import dataclasses
import json
import math

import pytest

from contract_results import EXPECTED
from mgdispatch.studies.case_summary import CaseSummary, LPCaseSummary, OPFSummary
from mgdispatch.studies.mpc.summary import MpcRunSettings, MpcSummary, RealTime, SolveStats, StrategySummary
from mgdispatch.studies.run import Comparison, RunSummary, run_cases
from mgdispatch.studies.security.study import LPJudgement
from mgdispatch.studies.sweep.definition import KEY_COLUMNS, METRICS, ROW_COLUMNS, SweepInfo
from mgdispatch.studies.sweep.rows import SweepRow, empty_row

STORED = json.loads(EXPECTED.read_text())


def test_a_runs_cases_are_typed_and_are_the_file(tiny_path, tmp_path):
    s = run_cases(tiny_path, cases="all", out=tmp_path)
    data = json.loads((tmp_path / "summary.json").read_text())
    assert json.loads(json.dumps(s.to_json())) == data  # the file is to_json(), nothing added on the way
    c0, c1 = s.cases["0"], s.cases["1"]
    assert isinstance(c0, CaseSummary) and isinstance(c1, CaseSummary)
    assert c0.lp.objective == data["cases"]["0"]["objective"] and c0.cost_lp_usd == data["cases"]["0"]["cost_lp_usd"]
    assert c1.lp is None and c1.opf_status == data["cases"]["1"]["opf_status"]
    assert c0.metrics.lowest_nadir_hz == min(data["cases"]["0"]["nadir_hz"].values())
    assert s.savings_pct == pytest.approx(100 * (c1.cost_usd - c0.cost_usd) / c1.cost_usd, rel=1e-12)
    lv = s.lp_vs_simulation
    assert lv.max_transient_diff_gen in c0.metrics.nadir_hz and lv.to_json() == data["lp_vs_simulation"]


def test_the_lp_judgement_writes_qss_only_where_it_is_judged():
    """summary.json's security.scenarios[i].lp: qss_mhz only when the limit is set (then possibly null)."""
    j = LPJudgement(59.6, {"f_min": 0.0}, 0.0, 0.4, 1.5, True)
    assert list(j.to_json()) == ["nadir_hz", "violations", "shed_mw", "rocof_hz_s", "cost_usd", "secure"]
    j = dataclasses.replace(j, qss_judged=True)
    assert list(j.to_json()) == ["nadir_hz", "violations", "shed_mw", "rocof_hz_s", "qss_mhz", "cost_usd", "secure"]
    assert j.to_json()["qss_mhz"] is None


def test_the_lp_only_and_opf_cases_are_typed(tiny_path):
    lp = run_cases(tiny_path, cases="0", simulate=False).cases["0"]
    assert isinstance(lp, LPCaseSummary) and lp.metrics is None and lp.cost_source.startswith("LP P_m")
    assert list(lp.to_json())[:4] == ["cost_usd", "cost_lp_usd", "penalty_usd", "discretization"]
    opf = run_cases(tiny_path, cases="opf").cases["opf"]
    assert isinstance(opf, OPFSummary) and opf.lp.variables > 0
    assert opf.to_json()["cost_usd_per_h"] == opf.cost_usd_per_h


def test_a_comparison_is_the_references_entry():
    c = Comparison(2.0, "paper", 2.5, 0.5, 25.0)
    assert c.to_json() == {"value": 2.0, "source": "paper", "ours": 2.5, "difference": 0.5, "difference_pct": 25.0}


def _mpc() -> MpcSummary:
    st = StrategySummary("dynamics-aware OPF, receding horizon", 1.25, 0.0, 0.05, 0.05, 0.0, 59.99, 5.2, 60.01, 0.1,
                         0, SolveStats.of([0.2, 0.1, 0.4], budget=0.3))
    return MpcSummary("complete", 10.0, 10.0, 4, 4, MpcRunSettings(7.5, 10.0, 2.5, 0.05, 25.0, True,
                                                                  {"kind": "perfect"}, "workbook", "clarabel"),
                      {"mpc": st}, RealTime(2.5, 5.0, 2.0), ["r"], 0.28, ["a note"])


def test_an_mpc_summary_reads_back_from_its_json():
    s = _mpc()
    assert MpcSummary.from_json(json.loads(json.dumps(s.to_json()))) == s
    # SolveStats.of: median of (0.1, 0.2, 0.4) = 0.2, nearest-rank p95 = the 3rd of 3, one above 0.3
    assert s.strategies["mpc"].solve_s == SolveStats(0.2, 0.4, 0.4, 3, 1)


def test_the_mpc_file_is_read_leniently():
    """A block an earlier mgdispatch or a killed run left: what it lacks is None, not a KeyError."""
    s = RunSummary.of_mpc_file({"mpc": {"status": "interrupted", "settings": {"f_nom_Hz": 50.0},
                                        "strategies": {"x": None}, "notes": "not a list"}})
    assert s.workbook is None and s.version is None and s.case_info == {}
    assert s.mpc.status == "interrupted" and s.mpc.simulated_s is None and s.mpc.notes == []
    assert s.mpc.settings.f_nom_hz == 50.0 and s.mpc.strategies["x"].cost_usd is None
    assert s.mpc.strategies["x"].solve_s.n is None and s.mpc.real_time.budget_s is None


def test_the_stored_mpc_file_reads_into_the_same_block():
    """The contract's file (before the typed results) read and written again is itself."""
    block = STORED["mpc"]["mpc"]
    back = MpcSummary.from_json(block).to_json()
    assert list(back) == list(block)
    assert {k: v for k, v in back.items() if k != "strategies"} == {k: v for k, v in block.items() if k != "strategies"}
    for k, v in block["strategies"].items():
        assert back["strategies"][k] == v


def test_sweep_info_reads_back_from_the_stored_sweep_json():
    stored = STORED["sweep"]
    info = SweepInfo.from_json(stored)
    assert info.axes[0].load_step and info.axes_of("values") == info.axes and info.axes[0].chain == 1
    fields = info.to_json()
    fields["workbook"] = stored["workbook"]  # blanked in the stored file (volatile)
    fields["case_fingerprint"] = stored["case_fingerprint"]
    assert fields == {k: stored[k] for k in fields}


def test_a_sweep_rows_fields_are_the_datasets_columns():
    assert [f.name for f in dataclasses.fields(SweepRow)] == [*KEY_COLUMNS, "values", *ROW_COLUMNS]
    row = empty_row("0123456789abcdef", "0", {"step": 1.2})
    assert list(row.to_json()) == [*KEY_COLUMNS, "step", *ROW_COLUMNS]
    assert row.ok and all(math.isnan(row.to_json()[m]) for m in METRICS) and row.secure is None
    row.failed(ValueError("x" * 3000))
    assert row.status == "failed" and not row.ok and len(row.message) == 2000
