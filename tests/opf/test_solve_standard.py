"""``mgdispatch run --case opf``: the standard OPF alone, against the classic economic dispatch.

tiny2 is a lossless 2-bus case (data_xlsx/make_workbooks.py), so at t0 the standard OPF is the
economic dispatch of Table II-type quadratic costs, min sum a P^2 + b P + c with sum P = load:
equal incremental cost lambda = 2 a_i P_i + b_i, computed here in closed form (an independent
computation). The LP's cost is piecewise linear with |H| segments of width w_i per generator, which
overestimates a quadratic by at most a_i (w_i / 2)^2 between breakpoints: that is the tolerance.
"""
from __future__ import annotations

import json

import pytest

from mgdispatch.cli import main
from mgdispatch.data.records import case_from_records, records_of
from mgdispatch.data.validate import read_case
from mgdispatch.studies.run import run_cases

from conftest import TINY


def economic_dispatch(case) -> tuple[dict[str, float], float]:
    """Equal incremental cost with the generator limits (lossless network): (P_g in MW, cost in $/h)."""
    G = case.generators
    load = float(case.loads["P_d"].sum()) * case.settings["load_scale"]
    free, fixed = set(G.index), {}
    while True:
        inv = sum(1 / (2 * G.at[g, "a"]) for g in free)
        lam = (load - sum(fixed.values()) + sum(G.at[g, "b"] / (2 * G.at[g, "a"]) for g in free)) / inv
        P = {g: (lam - G.at[g, "b"]) / (2 * G.at[g, "a"]) for g in free}
        out = {g: p for g, p in P.items() if not G.at[g, "P_g_min"] <= p <= G.at[g, "P_g_max"]}
        if not out:
            break
        for g, p in out.items():
            fixed[g] = min(max(p, G.at[g, "P_g_min"]), G.at[g, "P_g_max"])
            free.discard(g)
    P.update(fixed)
    cost = sum(G.at[g, "a"] * p**2 + G.at[g, "b"] * p + G.at[g, "c"] for g, p in P.items())
    return P, cost


def test_standard_opf_alone_is_the_economic_dispatch_within_the_segment_error(tmp_path):
    case = read_case(TINY)
    P, cost = economic_dispatch(case)  # tiny2: lambda = 25.94 $/MWh, P = 3.494 / 6.506 MW, 197.17 $/h
    summary = run_cases(TINY, cases="opf", out=tmp_path)
    got = summary.cases["opf"]
    G = case.generators
    chord = sum(G.at[g, "a"] * ((G.at[g, "P_g_max"] - G.at[g, "P_g_min"]) / case.settings["H"] / 2) ** 2 for g in G.index)
    assert cost - 1e-6 <= got.cost_usd_per_h <= cost + chord + 1e-6
    assert sum(got.P_g_MW.values()) == pytest.approx(sum(P.values()), abs=1e-5)  # lossless: generation = load
    assert got.losses_MW == pytest.approx(0.0, abs=1e-9)
    assert json.loads((tmp_path / "summary.json").read_text())["cases"]["opf"]["cost_usd_per_h"] == got.cost_usd_per_h
    assert (tmp_path / "results.xlsx").exists() and not summary.results  # nothing simulated


def test_with_fine_segments_the_standard_opf_converges_to_the_economic_dispatch():
    """H = 200 segments (w = 0.1 MW): the chord error is below 0.01 $/h and the dispatch within a segment."""
    rec = records_of(read_case(TINY))
    rec["system"]["H"] = 200
    case = case_from_records(rec, "fine")
    P, cost = economic_dispatch(case)
    got = run_cases(TINY, cases="opf", case=case).cases["opf"]
    assert got.cost_usd_per_h == pytest.approx(cost, abs=0.01)
    for g, p in P.items():
        assert got.P_g_MW[g] == pytest.approx(p, abs=0.1 + 1e-6)


def test_cli_run_case_opf(capsys):
    assert main(["run", str(TINY), "--case", "opf"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("standard OPF: cost ") and "$/h" in out
    assert main(["run", str(TINY), "--case", "opf,0"]) == 1


@pytest.mark.parametrize("formulation", ["paper", "compact"])
def test_a_lossless_line_has_no_loss_domain_to_cap_its_flow(formulation):
    """tiny2's one line is lossless (r = 0). A loss domain of 1e-4 rad (system.theta_bar) capped its
    angle, hence its flow (|b| theta <= 1e-4 |b|), and moved the dispatch; with no loss to model the
    domain must not bind: the optimum equals the one with the default domain (same LP otherwise)."""
    from mgdispatch.opf.solve import solve_opf

    base = read_case(TINY)
    assert (base.lines["r"] == 0).all()
    rec = records_of(base)
    rec["system"]["theta_bar"] = 1e-4
    tight = case_from_records(rec, "tight")
    a = solve_opf(base, formulation=formulation, solver="highs")
    b = solve_opf(tight, formulation=formulation, solver="highs")
    assert b.report.solve_status.objective == pytest.approx(a.report.solve_status.objective, rel=1e-7)
    assert run_cases(TINY, cases="opf", case=tight).cases["opf"].cost_usd_per_h == pytest.approx(
        run_cases(TINY, cases="opf", case=base).cases["opf"].cost_usd_per_h, rel=1e-7)


def test_an_opf_infeasible_through_its_voltage_limits_names_the_buses():
    """tiny2 with 5 pu of charging on its line and no reactive absorption in its units (Q_g_min = 0): no
    dispatch meets the reactive balance inside 0.95-1.05 pu.  The error says the voltage limits are why,
    the least widening that solves (bisection to 0.5 / 2^6 pu), and the buses beyond their limits then,
    at their cells; a load beyond the units (infeasible for another reason) keeps the solver's message."""
    from conftest import TINY
    from mgdispatch.data.records import case_from_records, records_of
    from mgdispatch.data.validate import read_case
    from mgdispatch.errors import SolveError
    from mgdispatch.opf.solve import WIDEN_MAX_PU, WIDEN_STEPS, solve_opf

    r = records_of(read_case(TINY))
    charged = {**r, "lines": [{**ln, "b_sh": 5.0} for ln in r["lines"]],
               "generators": [{**g, "Q_g_min": 0.0} for g in r["generators"]]}
    with pytest.raises(SolveError) as exc:
        solve_opf(case_from_records(charged), dynamics=False, solver="highs")
    text = str(exc.value)
    assert text.startswith("the standard OPF is infeasible through its voltage limits"), text
    assert "bus 1 at" in text and "bus 2 at" in text and "buses!B2" in text and "buses!B3" in text
    widening = float(text.split("widened by ")[1].split(" pu")[0])
    assert 0 < widening <= WIDEN_MAX_PU and "infeasible" in str(exc.value.status).lower()
    below = float(text.split("(not by ")[1].split(")")[0])
    assert 0 < widening - below <= WIDEN_MAX_PU / 2 ** WIDEN_STEPS * 1.001  # the bisection's resolution
    heavy = {**r, "loads": [{**ld, "P_d": 1000.0} for ld in r["loads"]]}
    with pytest.raises(SolveError) as exc:
        solve_opf(case_from_records(heavy), dynamics=False, solver="highs")
    assert not str(exc.value).startswith("the standard OPF is infeasible through its voltage limits")
