"""Build once, re-solve many (issue 12): a re-solve of the persistent Dispatcher after a data change
equals a cold solve of the changed workbook, to the solver's tolerance (Clarabel's relative gap is
1e-7, mgdispatch.opf.clarabel.CLARABEL_DEFAULTS: objectives are compared to 1e-6 relative, the
trajectories to 1e-5 pu).  tiny2's line is lossless, so it has no loss domain and the cold solve of a
changed load has the same structure (on a lossy case the cold path would size its domains from the
new loads); the kappa change is checked on the shipboard case."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import SHIP, TINY
from mgdispatch.data.validate import read_case
from mgdispatch.opf.params import MeasuredState
from mgdispatch.opf.persistent import Dispatcher
from mgdispatch.opf.solve import solve_opf

REL = 1e-6


@pytest.fixture(scope="module")
def tiny():
    return read_case(TINY)


@pytest.fixture(scope="module")
def tiny_case0(tiny):
    return solve_opf(tiny, solver="clarabel")


def same_trajectory(a, b, atol=1e-5):
    for col in ("P_m", "dw", "P_r"):
        np.testing.assert_allclose(a.gen[col].to_numpy(), b.gen[col].to_numpy(), atol=atol, err_msg=col)


def test_the_first_solve_is_the_cold_solve(tiny, tiny_case0):
    r = Dispatcher(tiny).solve()
    assert r.summary.objective == pytest.approx(tiny_case0.summary.objective, rel=REL)
    same_trajectory(r.results, tiny_case0.results)
    assert not r.report.warnings


def test_a_load_change_re_solved_equals_the_cold_solve_of_the_changed_workbook(tiny):
    d = Dispatcher(tiny)
    d.solve()
    changed = tiny.copy()
    changed.settings["load_scale"] = 1.02 * tiny.settings["load_scale"]  # +2 %, as the benchmark's
    d.set_loads_from(changed)
    r = d.solve()
    cold = solve_opf(changed, solver="clarabel")
    assert r.summary.objective == pytest.approx(cold.summary.objective, rel=REL)
    same_trajectory(r.results, cold.results)
    np.testing.assert_allclose(r.results.bus["P_d"].to_numpy(), cold.results.bus["P_d"].to_numpy(), rtol=1e-12)


def test_a_kappa_change_re_solved_equals_the_cold_solve_on_the_ship():
    """kappa 20 -> 40 on the shipboard case: at 40 the blank loss_penalty's default is not enough to
    keep the loss relaxation exact (13.5 kW of dump load), so both paths raise it (x10) and solve
    again; the re-solve and the cold solve agree (measured 1e-10 relative)."""
    ship = read_case(SHIP)
    d = Dispatcher(ship)
    d.solve()
    d.set_kappa(40.0)
    r = d.solve()
    changed = ship.copy()
    changed.settings["kappa"] = 40.0
    cold = solve_opf(changed)
    assert r.summary.objective == pytest.approx(cold.summary.objective, rel=REL)
    assert r.report.loss_penalty == pytest.approx(cold.report.loss_penalty, rel=1e-12)
    assert r.summary.loss_relaxation_gap_MW < 1e-5 and not r.report.warnings
    same_trajectory(r.results, cold.results, atol=1e-4)


def test_the_steady_state_as_measured_data_is_todays_case0(tiny, tiny_case0):
    """initial_state = "measured" with Case 0's own state at t0 as data: the same optimum (Case 0's
    solution is feasible there, and Case 0 is the steady-state LP's optimum over that state)."""
    state = MeasuredState.from_results(tiny_case0.results, 0.0)
    assert all(abs(v) < 1e-9 for v in state.dw.values())
    r = Dispatcher(tiny, measured=state).solve()
    assert r.summary.objective == pytest.approx(tiny_case0.summary.objective, rel=REL)
    cold = solve_opf(tiny, measured=state, solver="clarabel")
    assert cold.summary.objective == pytest.approx(tiny_case0.summary.objective, rel=REL)


def test_a_new_measured_state_re_solved_equals_the_cold_solve(tiny, tiny_case0):
    """The state Case 0 reaches 0.1 s after the load step (dw != 0, P_m != P_e: a plant mid-transient)
    as the new initial state, with the loads after the step: re-solve against a cold solve."""
    t = 2.6
    state = MeasuredState.from_results(tiny_case0.results, t)
    assert max(abs(v) for v in state.dw.values()) > 1e-4  # mid-transient
    stepped = tiny.copy()
    stepped.tables["events"] = stepped.events.assign(t=0.0)  # the step is in force from t0
    d = Dispatcher(stepped, measured=MeasuredState.from_results(tiny_case0.results, 0.0))
    d.solve()
    d.set_state(state)
    r = d.solve()
    cold = solve_opf(stepped, measured=state, solver="clarabel")
    assert r.summary.objective == pytest.approx(cold.summary.objective, rel=REL)
    same_trajectory(r.results, cold.results)
    g0 = r.results.gen.xs(0.0, level="t")
    for g in state.dw:  # the state at t0 is the data
        assert g0.loc[g, "dw"] == pytest.approx(state.dw[g], abs=1e-9)
        assert g0.loc[g, "P_m"] == pytest.approx(state.P_m[g], abs=1e-9)


def test_what_a_dispatcher_cannot_change_is_refused(tiny):
    d = Dispatcher(tiny, dynamics=False)
    with pytest.raises(ValueError, match="steady state"):
        d.set_state(MeasuredState({"2": 0.0, "3": 0.0}, {"2": 0.0, "3": 0.0}, {"2": 0.0, "3": 0.0}))
    with pytest.raises(ValueError, match="steps x"):
        d.set_loads(np.zeros((3, 2)))
    with pytest.raises(ValueError, match=">= 0"):
        d.set_kappa(-1.0)
    with pytest.raises(ValueError, match="no dw"):
        MeasuredState({}, {}, {}).check(["2"])


def test_the_highs_engine_re_solves_to_the_same_optimum(tiny):
    """engine="highs": HiGHS's dual simplex from the previous basis, after a load change and after a
    new measured state, against a cold HiGHS simplex of the changed case (both vertices within the
    simplex's 1e-7 feasibility tolerances: 1e-7 relative; measured 1e-8)."""
    d = Dispatcher(tiny, engine="highs")
    first = d.solve()
    assert first.report.solver == "highs"
    changed = tiny.copy()
    changed.settings["load_scale"] = 1.02 * tiny.settings["load_scale"]
    d.set_loads_from(changed)
    r = d.solve()
    cold = solve_opf(changed, solver="highs", method="simplex", formulation="compact")
    assert r.summary.objective == pytest.approx(cold.summary.objective, rel=1e-7)
    state = MeasuredState.from_results(solve_opf(tiny, solver="clarabel").results, 2.6)
    stepped = tiny.copy()
    stepped.tables["events"] = stepped.events.assign(t=0.0)
    dm = Dispatcher(stepped, measured=MeasuredState.from_results(first.results, 0.0), engine="highs")
    dm.solve()
    dm.set_state(state)
    warm = dm.solve()
    cold = solve_opf(stepped, measured=state, solver="highs", method="simplex", formulation="compact")
    assert warm.summary.objective == pytest.approx(cold.summary.objective, rel=1e-7)
    with pytest.raises(ValueError, match="engine"):
        Dispatcher(tiny, engine="gurobi")


def test_a_re_solve_the_loss_domains_make_infeasible_is_rebuilt_wider():
    """Two buses joined by a resistive cable, a unit at each: measured rotor angles swung 0.3 rad
    further apart than the steady state's (an inconsistent measurement: more flow than the load takes)
    need an angle across the cable beyond the loss domain sized for the steady flow, so its cap makes
    the re-solve infeasible.  The Dispatcher widens every domain x3 and rebuilds, as solve_opf widens
    a cold solve's, then (the surplus can only go into modelled losses) raises the loss_penalty with
    the same budget; both paths take the same repairs, reach the same optimum (1e-6) and warn."""
    from mgdispatch.data.records import case_from_records

    gen = dict(P_g_min=0.0, P_g_max=20.0, Q_g_min=-20.0, Q_g_max=20.0, X_g=0.25, M=6.4, D=20.0, tau=0.1,
               inv_R=54.0, c=0.0)
    rec = {"system": dict(S_base=10.0, V_base=13.8, T=1.0, dt_S=0.5, kappa=20.0),
           "buses": [dict(bus="1"), dict(bus="2")],
           "lines": [dict(line="L1", from_bus="1", to_bus="2", r=0.01, x=0.1)],
           "loads": [dict(load_id="D", bus="2", P_d=8.0, Q_d=0.0)],
           "generators": [dict(gen="A", bus="1", a=0.1, b=10.0, **gen), dict(gen="B", bus="2", a=0.1, b=40.0, **gen)]}
    case = case_from_records(rec, "two-bus")
    steady = MeasuredState.from_results(solve_opf(case, dynamics=False).results, 0.0)
    d = Dispatcher(case, measured=steady)
    d.solve()
    swung = MeasuredState(dict(steady.dw), {"A": steady.delta["A"] + 0.15, "B": steady.delta["B"] - 0.15},
                          dict(steady.P_m))
    d.set_state(swung)
    r = d.solve()
    assert r.report.rebuilds and "widened" in r.report.rebuilds[0]
    cold = solve_opf(case, measured=swung)
    assert any("infeasible" in x for x in cold.report.repairs)
    assert r.summary.objective == pytest.approx(cold.summary.objective, rel=1e-6)
    assert r.report.loss_penalty == cold.report.loss_penalty
    assert any("dump" in w or "exceed" in w for w in r.report.warnings) and cold.report.warnings


def test_a_load_change_re_solved_with_the_exact_step_equals_the_cold_solve(tiny):
    """discretization = exact (Eq. X1): its rows read the load jump of Eq. (R2), whose loads the
    re-solve changes; the re-solve after +2 % equals the cold solve of the changed workbook."""
    exact = tiny.copy()
    exact.settings["discretization"] = "exact"
    d = Dispatcher(exact)
    d.solve()
    changed = exact.copy()
    changed.settings["load_scale"] = 1.02 * exact.settings["load_scale"]
    d.set_loads_from(changed)
    r = d.solve()
    cold = solve_opf(changed, solver="clarabel")
    assert r.summary.objective == pytest.approx(cold.summary.objective, rel=REL)
    same_trajectory(r.results, cold.results)
