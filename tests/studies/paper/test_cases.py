"""The paper's case studies on the bundled shipboard workbook: published costs, calibrated
values and the qualitative findings of Sec. IV-B (one simulation run shared by all tests)."""
from __future__ import annotations

import json

import pytest

from conftest import ROOT, SHIP, TINY
from mgdispatch.data.validate import read_case
from mgdispatch.studies.paper import names as paper
from mgdispatch.studies.run import run_cases

EXPECTED = ROOT / "tests" / "expected" / "shipboard18.json"


@pytest.fixture(scope="module")
def expected():
    assert EXPECTED.exists(), f"{EXPECTED} is missing: it holds the published numbers and is never generated"
    return json.loads(EXPECTED.read_text())


@pytest.fixture(scope="module")
def case():
    return read_case(SHIP)


@pytest.fixture(scope="module")
def studies(case):
    """The three case studies as summary.json holds them (the run contract)."""
    return run_cases(SHIP, cases="all", case=case).to_json()


def test_the_workbooks_references_are_the_papers_published_numbers(case, expected):
    """The bundled workbook's references sheet is the one place the product reads published numbers
    from (Case.reference); this file cites the same section independently."""
    pub = expected["published"]
    assert sorted(case.references.index) == sorted(pub)
    for quantity, spec in pub.items():
        assert case.reference(quantity) == (spec["value"], spec["source"]), quantity
        assert case.source_of("references", quantity, "value") == spec["source"]
    assert case.reference("opf_cost_usd_per_h") is None
    assert read_case(TINY).references.empty  # not the paper's case: it names nothing to compare with
    assert not any(name.startswith("PUBLISHED") or name == "SOURCE" for name in vars(paper))


def test_calibrated_values_are_in_the_workbook_with_provenance(case, expected):
    for name, spec in expected["calibrated"].items():
        assert case.settings[name] == pytest.approx(spec["value"], abs=spec["abs_tol"]), name
        source = case.source_of("system", name, "value")
        assert source.startswith(spec["provenance"]), (name, source)


@pytest.mark.parametrize("key", ["0", "1", "2"])
def test_costs_match_the_published_table(studies, expected, key):
    spec = expected["published"][f"case{key}_cost_usd"]
    cost = studies["cases"][key]["cost_usd"]
    assert cost == pytest.approx(spec["value"], rel=spec["rel_tol"]), (key, cost)


def test_savings_match_the_published_value(studies, expected):
    spec = expected["published"]["savings_pct"]
    assert studies["savings_pct"] == pytest.approx(spec["value"], abs=spec["abs_tol"])


def test_case2_cheapest_case1_dearest(studies):
    c = {k: v["cost_usd"] for k, v in studies["cases"].items()}
    assert c["2"] < c["0"] < c["1"], c


def test_case2_keeps_the_droop_deviation(case, studies):
    # Analytic: with primary control only, the steady state after a step dP is
    # df = -dP / sum(D + 1/R) * f_nom (Eqs. (19)-(20) at rest); dP = 0.4 x total load (pu).
    # The network losses change a little with the load, hence 0.5 % tolerance.
    g = case.generators
    dP = 0.4 * case.loads["P_d"].sum() * case.settings["load_scale"] / case.settings["S_base"]
    df_mhz = -dP / (g["D"] + g["inv_R"]).sum() * case.settings["f_nom"] * 1e3
    for gen, v in studies["cases"]["2"]["df_T_mhz"].items():
        assert v == pytest.approx(df_mhz, rel=5e-3), (gen, v, df_mhz)
        assert studies["cases"]["2"]["settling_s"][gen] is None  # never back inside the band


@pytest.mark.parametrize("key", ["0", "1"])
def test_cases_0_and_1_return_to_synchronous_speed(studies, expected, key):
    tol = expected["requirements"]["synchronous_df_T_mhz"]["value"]
    for gen, v in studies["cases"][key]["df_T_mhz"].items():
        assert abs(v) < tol, (key, gen, v)


def test_case0_nadir_shallower_than_case1(studies):
    n0 = min(studies["cases"]["0"]["nadir_hz"].values())
    n1 = min(studies["cases"]["1"]["nadir_hz"].values())
    assert n0 > n1, (n0, n1)


def test_case0_lp_matches_simulation_in_steady_state(studies, expected):
    tol = expected["requirements"]["lp_vs_sim_steady_state_P_m_pct"]["value"]
    diffs = studies["lp_vs_simulation"]["steady_state_P_m_diff_pct"]
    assert all(abs(v) < tol for v in diffs.values()), diffs


def test_case0_lp_cost_close_to_simulated(studies):
    # The LP's own (quadratic) cost of its P_m against the simulated one: the transient
    # differences of the linearized model are small (measured 0.1 %); 1 % bound.
    c0 = studies["cases"]["0"]
    assert c0["cost_lp_usd"] == pytest.approx(c0["cost_usd"], rel=0.01)


def test_tiny_case_runs_end_to_end():
    out = run_cases(TINY, cases="all").to_json()
    assert set(out["cases"]) == {"0", "1", "2"}
    assert out["cases"]["2"]["cost_usd"] < out["cases"]["1"]["cost_usd"]
