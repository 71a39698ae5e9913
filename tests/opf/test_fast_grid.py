"""The reduced fast grid (mgdispatch.opf.fast_grid, Eq. (R1); docs/model.md "The reduced fast grid").

The sensitivities against the two-machine network solved by hand, the steps it keeps, and the LP
against the paper's formulation: on a lossless network whose limits do not bind between network
steps, (R1) is the network's own linear response, so both LPs have the same optimum (the difference is
the solvers' tolerance); on the shipboard case (losses of 0.1 kW) the issue's bar is the cost within
0.1 % and the frequency within 1 mHz.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest

from conftest import SHIP, TINY
from mgdispatch.data.records import case_from_records, records_of
from mgdispatch.data.validate import read_case
from mgdispatch.opf import security as sec
from mgdispatch.opf.fast_grid import anchors, network_steps, reduce_fast_grid, sensitivities
from mgdispatch.opf.params import to_pyomo_data
from mgdispatch.opf.solve import solve_opf


def _plain(data: dict) -> dict:
    return {k: (v[None] if isinstance(v, dict) and set(v) == {None} else v) for k, v in data[None].items()}


def test_two_machine_sensitivities_are_the_series_reactances():
    """tiny2: unit 2 at bus 1, unit 3 at bus 2 (X_g = 0.25 each), a lossless line x = 0.05 between, the
    load at bus 2.  The internal nodes see one series path X_2 + x + X_3 = 0.55, so dP^e_2/d(delta_2)
    = 1/0.55 = -dP^e_2/d(delta_3); an injection at bus 2 divides against the paths' reactances:
    unit 2 takes -X_3/0.55, unit 3 -(X_2 + x)/0.55 (together the whole -1).  With g = 0 and no shunts
    the reactive side does not reach P^e."""
    d = _plain(to_pyomo_data(read_case(TINY)))
    K, LP, LQ = sensitivities(d, ["2", "3"], ["1", "2"], ["2"], ["2"])
    total = 0.25 + 0.05 + 0.25
    np.testing.assert_allclose(K, np.array([[1, -1], [-1, 1]]) / total, rtol=1e-12)
    np.testing.assert_allclose(LP[:, 0], [-0.25 / total, -0.30 / total], rtol=1e-12)
    np.testing.assert_allclose(LQ, 0.0, atol=1e-12)


def test_single_bus_machine_takes_the_whole_injection():
    """One machine at the load's bus (tiny2's unit 3 alone): K = 0 (no other machine to swing against),
    dP^e/dP^inj = -1 (it serves every change of the load)."""
    r = records_of(read_case(TINY))
    r["generators"] = [g for g in r["generators"] if g["gen"] == "3"]
    r["agc"] = [dict(gen="3", alpha=1.0)]
    r["provenance"] = [p for p in r["provenance"] if p["sheet"] != "agc"]
    d = _plain(to_pyomo_data(case_from_records(r)))
    K, LP, _ = sensitivities(d, ["3"], ["1", "2"], ["2"], [])
    assert K[0, 0] == pytest.approx(0.0, abs=1e-12) and LP[0, 0] == pytest.approx(-1.0, rel=1e-12)


def test_network_steps_are_the_start_the_load_changes_and_each_interval_end():
    """The shipboard horizon: 150 steps of 0.05 s, intervals of 2.5 s (50 steps), the +40 % step at
    2.5 s (step 50): T^N = {0, 49, 50, 99, 149}; every other step anchors on the next of them."""
    data = reduce_fast_grid(to_pyomo_data(read_case(SHIP)))
    d = _plain(data)
    assert d["TN"] == [0, 49, 50, 99, 149]
    assert d["anchor"][1] == 49 and d["anchor"][51] == 99 and d["anchor"][148] == 149
    assert sorted(d["TR"] + d["TN"]) == d["TD"]
    assert sum(d["net_weight"].values()) == len(d["TD"])  # the losses of every fast step stand somewhere
    assert network_steps([0, 1, 2], {0: 0, 1: 0, 2: 0}, {}, {}, []) == [0, 2]
    assert anchors([0, 1, 2, 3], [0, 3]) == {1: 3, 2: 3}


@pytest.mark.parametrize("solver", ["highs", "clarabel"])
def test_lossless_reduced_lp_is_the_papers(solver):
    """tiny2 (r = 0): the same optimum to 1e-6 relative (measured 5e-8 with HiGHS, 3e-8 with Clarabel),
    the same frequency to 0.01 mHz (measured 0.0003 mHz) and P_m to 1e-5 pu; far fewer rows."""
    out = {}
    for fg in ("network", "reduced"):
        case = read_case(TINY)
        case.settings["fast_grid"] = fg
        out[fg] = solve_opf(case, solver=solver)
    a, b = out["network"], out["reduced"]
    assert b.summary.objective == pytest.approx(a.summary.objective, rel=1e-6)
    assert (a.results.gen["f_Hz"] - b.results.gen["f_Hz"]).abs().max() < 1e-5
    assert (a.results.gen["P_m"] - b.results.gen["P_m"]).abs().max() < 1e-5
    assert b.summary.constraints < 0.6 * a.summary.constraints
    # the network's quantities are on the network steps only
    assert b.results.bus.index.get_level_values("t").nunique() == 5 and b.results.gen["Q_e"].isna().any()


def test_shipboard_reduced_case0_is_within_the_issues_bar():
    """The bundled ship, Case 0 (Clarabel): cost within 0.1 % and frequency within 1 mHz of the paper's
    formulation (issue 26's bar; measured 2e-8 relative and 0.0003 mHz: its losses are 0.1 kW, so
    freezing them between network steps changes next to nothing), at a tenth of the rows."""
    out = {}
    for fg in ("network", "reduced"):
        case = read_case(SHIP)
        case.settings["fast_grid"] = fg
        out[fg] = solve_opf(case)
    a, b = out["network"], out["reduced"]
    assert b.summary.cost_usd == pytest.approx(a.summary.cost_usd, rel=1e-3)
    assert (a.results.gen["f_Hz"] - b.results.gen["f_Hz"]).abs().max() < 1e-3
    assert b.summary.constraints < 0.15 * a.summary.constraints
    assert not b.report.warnings


def test_security_lp_on_the_reduced_grid_is_the_papers_on_a_lossless_network():
    """tiny2 with a load step and the trip of unit 2 as contingencies: each scenario gets its own
    network steps and sensitivities (the trip leaves one machine: K = 0, LP = -1); lossless, so the
    security LP's optimum and each scenario's nadir are the paper formulation's (1e-6 relative; 0.01 mHz)."""
    r = records_of(read_case(TINY))
    base = dict(scale_P=1.0, considered="yes")
    r["contingencies"] = [dict(base, contingency="step", kind="load_step", element="*", t=2.5, scale_P=1.2, scale_Q=1.0),
                          dict(base, contingency="trip2", kind="gen_trip", element="2", t=2.5)]
    out = {}
    for fg in ("network", "reduced"):
        rr = copy.deepcopy(r)
        rr["system"]["fast_grid"] = fg
        out[fg] = sec.solve_security(case_from_records(rr), solver="highs")
    a, b = out["network"], out["reduced"]
    assert b.report.objective == pytest.approx(a.report.objective, rel=1e-6)
    for sa, sb in zip(a.extension.scenarios, b.extension.scenarios):
        assert abs(sa.gen["f_Hz"].min() - sb.gen["f_Hz"].min()) < 1e-5
    assert b.report.constraints < a.report.constraints


def _meshed(r: dict) -> dict:
    """tiny2 grown to three buses: a transformer (tap 1.05, shift 0.1 rad), line charging, bus shunts
    drawing and injecting, a second load, an event that also steps Q (scale_Q 1.3)."""
    r = copy.deepcopy(r)
    b3 = dict(r["buses"][1], bus="3", G_s=0.2, B_s=0.3)
    r["buses"][0].update(B_s=-0.1, G_s=0.05)
    r["buses"].append(b3)
    line = r["lines"][0]
    line["b_sh"] = 0.02
    r["lines"] += [dict(line, line="T1", from_bus="2", to_bus="3", x=0.08, tap=1.05, shift=0.1, b_sh=0.0),
                   dict(line, line="L3", from_bus="1", to_bus="3", x=0.1, b_sh=0.01)]
    r["loads"].append(dict(r["loads"][0], load_id="D2", bus="3", P_d=4.0, Q_d=2.0))
    r["events"][0]["scale_Q"] = 1.3
    return r


def _both(r: dict) -> dict:
    out = {}
    for fg in ("network", "reduced"):
        rr = copy.deepcopy(r)
        rr["system"]["fast_grid"] = fg
        out[fg] = solve_opf(case_from_records(rr), solver="highs")
    return out


def test_transformers_and_shunts_are_in_the_linear_response():
    """The meshed variant, lossless (r = 0): (R1) carries the taps, the shift (a constant), b_sh and the
    shunts, so the optimum is the paper formulation's to 1e-6 relative (measured 3.5e-8) and the
    frequency to 0.01 mHz (measured 1.3e-4 mHz)."""
    out = _both(_meshed(records_of(read_case(TINY))))
    a, b = out["network"], out["reduced"]
    assert b.summary.objective == pytest.approx(a.summary.objective, rel=1e-6)
    assert (a.results.gen["f_Hz"] - b.results.gen["f_Hz"]).abs().max() < 1e-5


def test_a_lossy_event_inside_an_interval_keeps_its_own_losses():
    """Lossy lines (r = x / 2), the step at 3.0 s, inside the second interval: the steps on both sides of
    the change are network steps (59 and 60), so no step before the event anchors on the post-event
    losses.  Against the paper's formulation (loss_penalty blank: both LPs raise it to 0.278 $/(pu s)):
    the cost to 1e-5 relative and the frequency to 0.5 mHz (measured 6e-8 and 0.048 mHz; anchoring the
    steps before the change on the step after it gave 1.1e-4 and 1.75 mHz)."""
    r = _meshed(records_of(read_case(TINY)))
    for line in r["lines"]:
        line["r"] = 0.5 * line["x"]
    r["events"][0]["t"] = 3.0
    out = _both(r)
    a, b = out["network"], out["reduced"]
    assert {59, 60} <= set(_plain(reduce_fast_grid(to_pyomo_data(case_from_records(r))))["TN"])
    assert b.summary.cost_usd == pytest.approx(a.summary.cost_usd, rel=1e-5)
    assert (a.results.gen["f_Hz"] - b.results.gen["f_Hz"]).abs().max() < 5e-4
