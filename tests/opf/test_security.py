"""Frequency security (mgdispatch.opf.security, mgdispatch.studies.security.study): contingency scenarios
in the LP, checked against closed forms, against Case 0, and in the simulation.

The single-machine case is tiny2 without unit "3" (unit "2" at bus 1 feeds the load at bus 2 over
the lossless line, so P_e = P_d at every step, in the LP and in the simulation): after a load step
dP its frequency follows the linear second-order system

    M x' = y - dP - D x,   tau y' = -y - inv_R x     (x = dw, y = P_m - P_m(0), P_r held),

whose solution from rest is z(t) = A^-1 (e^{A t} - I) b, z = (x, y), b = (-dP / M, 0): exact (the
matrix exponential), its nadir where x'(t) = [1 0] e^{A t} b = 0.
"""
import copy
import json

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import brentq

from mgdispatch.cli import main
from mgdispatch.data.records import case_from_records, records_of, write_case
from mgdispatch.data.validate import read_case
from mgdispatch.errors import WorkbookError
from mgdispatch.opf import security as sec
from mgdispatch.opf.params import to_pyomo_data
from mgdispatch.opf.solve import solve_opf
from mgdispatch.studies.security.study import TOLERANCE, run_security_study

from conftest import ROOT

TINY = ROOT / "data_xlsx" / "tiny2.xlsx"
SHIP = ROOT / "data_xlsx" / "shipboard18.xlsx"
STEP = 1.4  # the load after the step, x base (the paper's +40 %)


def contingency(cid, kind, element, t, **kw):
    row = dict(contingency=cid, kind=kind, element=element, t=t, scale_P=1.0, considered="yes")
    row.update(kw)
    return row


def single_machine(**system):
    """tiny2 with unit "2" alone, no scheduled event (the step is a contingency), ``system`` settings."""
    r = records_of(read_case(TINY))
    r["generators"] = [g for g in r["generators"] if g["gen"] == "2"]
    r["agc"] = [dict(gen="2", alpha=1.0)]
    r["events"] = []
    r["provenance"] = [p for p in r["provenance"] if p["sheet"] != "events"]
    r["system"].update(system)
    return r


def closed_form(gen: dict, dP: float, f_nom: float):
    """Nadir [Hz] and its time [s after the step] of the second-order system (module docstring)."""
    M, D, tau, r = gen["M"], gen["D"], gen["tau"], gen["inv_R"]
    A = np.array([[-D / M, 1.0 / M], [-r / tau, -1.0 / tau]])
    b = np.array([-dP / M, 0.0])
    rate = lambda t: (expm(A * t) @ b)[0]  # noqa: E731  x'(t)
    # underdamped: x' < 0 from the step until the first zero, within half a damped period
    lam = np.linalg.eigvals(A)
    assert np.all(np.abs(lam.imag) > 0), "the test case must be underdamped"
    t_star = brentq(rate, 1e-9, np.pi / abs(lam[0].imag))
    x = (np.linalg.solve(A, (expm(A * t_star) - np.eye(2)) @ b))[0]
    return f_nom * (1.0 + x), t_star


@pytest.fixture(scope="module")
def step_records():
    r = single_machine()
    r["contingencies"] = [contingency("step", "load_step", "*", 2.5, scale_P=STEP, scale_Q=1.0)]
    return r


def test_single_machine_nadir_closed_form_lp_converges_first_order(step_records):
    """The LP's scenario trajectory is backward Euler (docs/decisions.md) of the second-order system:
    its nadir approaches the closed form as dt^D shrinks, the error halving with dt (first order;
    0.0125 s vs 0.025 s, a ratio within 2 +- 0.3: the asymptotic regime, omega_n dt = 0.13-0.27)."""
    gen = step_records["generators"][0]
    dP = (STEP - 1.0) * step_records["loads"][0]["P_d"] / step_records["system"]["S_base"]
    exact, t_star = closed_form(gen, dP, 60.0)
    errors = {}
    for dt in (0.025, 0.0125):
        r = copy.deepcopy(step_records)
        r["system"]["dt_D"] = dt
        case = case_from_records(r, name=f"single-{dt}")
        d = sec.solve_security(case, solver="highs")
        f = d.extension.scenarios[0].gen["f_Hz"]
        errors[dt] = float(f.min()) - exact
        t_lp = float(f.idxmin()[1]) - 2.5
        assert abs(t_lp - t_star) <= 2 * dt  # the discrete nadir lies within two steps of the exact time
    assert all(e > 0 for e in errors.values())  # backward Euler damps: its nadir is shallower
    assert 1.7 <= errors[0.025] / errors[0.0125] <= 2.3, errors


def test_single_machine_simulated_nadir_is_the_closed_form(step_records):
    """The simulation of the same scenario (exact extrema on the dense output) against the closed form:
    within 1e-6 Hz and 1e-5 s (the integrator's rtol 1e-8 on a 0.3 Hz dip).  And the security LP of the
    default settings (security_lp = fine: the exact step at dt_D / 2 = 0.025 s, read at its steps and
    middles): its nadir within issue 27's 1 mHz of the closed form (measured +0.077 mHz)."""
    gen = step_records["generators"][0]
    dP = (STEP - 1.0) * step_records["loads"][0]["P_d"] / step_records["system"]["S_base"]
    exact, t_star = closed_form(gen, dP, 60.0)
    case = case_from_records(step_records, name="single")
    study = run_security_study(case, solver="highs")
    o = study.outcomes["secure"][1]
    assert o.nadir_hz == pytest.approx(exact, abs=1e-6)
    assert o.nadir_t_s - 2.5 == pytest.approx(t_star, abs=1e-5)
    assert study.summary().lp_grid["dt_D_s"] == 0.025 and study.summary().lp_grid["discretization"] == "exact"
    assert abs(o.lp.nadir_hz - exact) <= 1e-3


def test_f_min_just_above_the_nadir_moves_the_dispatch_and_holds_in_simulation(step_records):
    """With a detection delay of 0 the scenario has its own set-points from the step on (corrective):
    without f_min the LP leaves its nadir where the tie-breaker puts it; with f_min 20 mHz above it the
    corrective set-point rises, the LP meets f_min with no violation, and the simulation, replaying the
    new set-points, has a shallower nadir than before and meets f_min within TOLERANCE."""
    r = copy.deepcopy(step_records)
    r["contingencies"][0]["detection_delay"] = 0.0
    free = run_security_study(case_from_records(r, name="free"), solver="highs")
    nadir0 = float(free.dispatch.extension.scenarios[0].gen["f_Hz"].min())
    r["system"]["f_min"] = round(nadir0 + 0.02, 4)
    study = run_security_study(case_from_records(r, name="limited"), solver="highs")
    d = study.dispatch
    assert float(d.extension.scenarios[0].gen["f_Hz"].min()) >= r["system"]["f_min"] - 1e-6
    assert d.extension.violations[1].get("nadir_hz", 0.0) == 0.0 and d.report.soft_limits is False
    P_r_free = free.dispatch.extension.scenarios[0].gen["P_r"].xs(2.5, level="t")
    P_r_sec = d.extension.scenarios[0].gen["P_r"].xs(2.5, level="t")
    assert float(P_r_sec.iloc[0]) > float(P_r_free.iloc[0]) + 1e-3  # the corrective set-point moved
    o, o0 = study.outcomes["secure"][1], free.outcomes["secure"][1]
    assert o.nadir_hz > o0.nadir_hz + 0.005  # the move helps in the nonlinear plant too
    assert o.nadir_hz >= r["system"]["f_min"] - TOLERANCE["nadir_hz"] and o.secure


@pytest.mark.parametrize("src", [TINY, SHIP])
def test_without_contingencies_and_limits_the_security_lp_is_case0(src):
    """K empty and no limit: the security LP is the base instance alone, Case 0's LP: the same optimum
    (to 1e-9 relative) and the same trajectory."""
    r = records_of(read_case(src))
    r["contingencies"] = [dict(c, considered="no") for c in r.get("contingencies", [])]
    r["system"]["f_min"] = None
    case = case_from_records(r, name="no-contingencies")
    d0 = solve_opf(case)
    d = sec.solve_security(case)
    assert d.report.objective == pytest.approx(d0.summary.objective, rel=1e-9)
    assert np.allclose(d.results.gen["P_r"], d0.results.gen["P_r"], atol=1e-7)


def trip_records(P_max_left: float, shed_max: float, f_min=None):
    """tiny2 (units "2" at bus 1 and "3" at the load's bus 2, load 10 MW, the paper's step at 2.5 s to
    14 MW) with unit "2" tripping at 5.0 s and unit "3" limited to ``P_max_left``.  (Tripping unit "3"
    instead collapses the voltage in the simulation: unit "2" runs at E = 0.78 pu, absorbing reactive
    power, and cannot carry the load over X_g + x alone with a constant EMF.)"""
    r = records_of(read_case(TINY))
    for g in r["generators"]:
        if g["gen"] == "3":
            g["P_g_max"] = P_max_left
    r["loads"][0].update(shed_max=shed_max, voll=10000.0 if shed_max else None)
    r["contingencies"] = [contingency("trip_2", "gen_trip", "2", 5.0)]
    r["system"]["f_min"] = f_min
    return r


@pytest.mark.parametrize("security_lp", ["case0", "fine"])
def test_a_trip_the_unit_left_cannot_cover_gets_shedding_and_a_verdict(tmp_path, capsys, security_lp):
    """Unit "3" alone can give 12 MW, the load after the step is 14 MW.  Without shedding the frequency
    settles where the damping covers the rest, D dw = P_m - P_e: 0.2 pu / D = 20 -> dw = -0.01 pu, 0.6 Hz
    low, below f_min = 59.5 Hz.  To hold 59.5 Hz in the steady state the load must fall to
    P_m + D x 0.5/60 = 1.2 + 0.1667 pu, so at least 0.2 - 0.1667 = 0.0333 pu = 0.333 MW is shed (S1);
    the command ends 0 and says so; in the simulation the shedding lifts the nadir above that of Case
    0's set-points (no shedding).

    security_lp = case0 (tiny2's backward Euler at 0.05 s): the LP's trajectory is optimistic right after
    the trip (docs/validation.md): the first simulation falls below 59.5 Hz, so the study raises that
    scenario's f_min in the LP by the gap seen and solves again, and the simulation then meets f_min.
    security_lp = fine (the default): the LP's nadir is within issue 27's 5 mHz of the simulated one, so
    no tightening is needed."""
    r = trip_records(12.0, 0.5, f_min=59.5)
    r["system"]["security_lp"] = security_lp
    path = write_case(case_from_records(r, name="insecure"), tmp_path / "ins.xlsx")
    code = main(["run", str(path), "--case", "security", "--out", str(tmp_path / "out")])
    out = capsys.readouterr().out
    assert code == 0
    line = next(s for s in out.splitlines() if s.startswith("security trip_2"))
    shed = float(line.split("shed ")[1].split(" MW")[0])
    assert shed >= 0.333 - 1e-3
    import json
    block = json.loads((tmp_path / "out" / "summary.json").read_text())["security"]
    trip = next(s for s in block["scenarios"] if s["id"] == "trip_2")
    assert trip["shed_mw"] == pytest.approx(shed, abs=1e-3)
    assert set(trip) >= {"id", "nadir_hz", "rocof_hz_s", "shed_mw", "secure", "cost_usd"}
    assert trip["nadir_hz"] >= 59.5 - TOLERANCE["nadir_hz"] and trip["secure"]
    assert block["lp_grid"]["setting"] == security_lp
    if security_lp == "case0":
        assert block["nadir_margin_hz"]["trip_2"] > 0 and "base" not in block["nadir_margin_hz"]
        assert trip["lp"]["nadir_hz"] >= 59.5 + block["nadir_margin_hz"]["trip_2"] - 1e-6
    else:
        assert block["nadir_margin_hz"] == {} and block["rounds"] == 1
        assert block["lp_grid"] == {"setting": "fine", "dt_D_s": 0.025, "discretization": "exact",
                                    "fast_grid": "reduced"}
        assert abs(trip["lp"]["nadir_hz"] - trip["nadir_hz"]) <= 0.005  # issue 27 item 1's bar
    unshed = next(s for s in block["baselines"]["0"] if s["id"] == "trip_2")
    assert trip["nadir_hz"] > unshed["nadir_hz"] + 0.01


def test_an_unmeetable_limit_is_a_verdict_not_a_solver_failure(step_records):
    """Right after a load step the frequency falls at dP / M whatever the set-points (Eq. (19)):
    0.4 pu / 6.4 s x 60 Hz = 3.75 Hz/s, averaged over 0.5 s still well above a 0.01 Hz/s limit.  The hard
    limits are infeasible, the priced ones give a dispatch with its violation, and the simulation
    says "not secure"."""
    r = copy.deepcopy(step_records)
    r["system"]["rocof_max"] = 0.01
    study = run_security_study(case_from_records(r, name="unmeetable"))
    assert study.dispatch.report.soft_limits is True
    assert study.dispatch.extension.violations[1]["rocof_hz_s"] > 0.1
    assert study.outcomes["secure"][1].secure is False
    assert any("priced" in w for w in study.dispatch.report.warnings)


def test_a_trip_no_shedding_can_cover_names_the_contingency_cell():
    """12 MW of machine left, 14 MW of load and no sheddable load: an error at the element cell,
    before anything is built."""
    case = case_from_records(trip_records(12.0, 0.0), name="uncoverable")
    with pytest.raises(WorkbookError) as exc:
        sec.solve_security(case)
    text = str(exc.value)
    assert "contingencies!" in text and "trip_2" in text and "shed" in text


def test_a_security_lp_beyond_the_memory_limit_is_refused_before_it_is_built():
    """The estimate (data/size.py): Case 0's LP plus (|T^D| - k_c) / |T^D| of it per contingency; the
    shipboard list (six events at 5.0 s of 7.5 s) is 1 + 6/3 = 3 x Case 0's LP."""
    from mgdispatch.data.size import check_security_size, estimate
    from mgdispatch.limits import Limits

    case = read_case(SHIP)
    steps = [c.k for c in sec.contingencies(case)]
    assert len(steps) == 6 and all(k == 100 for k in steps)
    est = estimate(case)
    case0_gib = est.lp_memory_bytes / 1024**3
    assert check_security_size(case, steps, Limits(lp_memory_gib=3.5 * case0_gib)) == []
    issues = check_security_size(case, steps, Limits(lp_memory_gib=2.0 * case0_gib))
    assert len(issues) == 1 and "3 x the Case 0 LP" in issues[0].message


def test_a_slow_security_lp_is_warned_with_its_scenarios_share_of_the_work(monkeypatch):
    """The solve-time warning (data.size.slow_case0_issue) for the security LP: its fast grid is Case 0's
    plus each scenario's copy from its event on, so the shipboard list (six events at 5.0 s of 7.5 s) is
    1 + 6 x 1/3 = 3 x Case 0's work on its own grid (the fine grid: k = 200 of 300 steps); with the
    threshold lowered below it the warning names the security LP and stays in its report, with its dt_D
    told as the workbook's cell halved by security_lp = fine (the cell holds 0.05 s, the LP solves on
    0.025 s) and security_lp = case0 as one more way to shorten it."""
    import mgdispatch.data.size as size

    case = sec.security_case(read_case(SHIP))
    problem = sec.security_problem(case)
    steps = int(round(case.settings["T"] / case.settings["dt_D"]))
    assert steps == 300 and problem.extension.work_share(steps) == pytest.approx(3.0)
    est = size.case0_solve_s(case.settings, size.Counts.of(case))
    monkeypatch.setattr(size, "SLOW_CASE0_S", 2.9 * est)  # above Case 0's own estimate, below the LP's
    d = sec.solve_security(case)
    warned = [w for w in d.report.warnings if "the security LP (Case 0 and 6 contingencies) couples its 4 machines "
              "at each of its 300 fast steps" in w]
    assert warned, d.report.warnings
    cell = lambda k: read_case(SHIP).locator.cell("system", k, "value")  # noqa: E731
    assert f"dt_D = 0.025 s (system!{cell('dt_D')}'s 0.05 s / 2: security_lp = fine" in warned[0]
    assert f"or set security_lp = case0 (system!{cell('security_lp')})" in warned[0]
    monkeypatch.setattr(size, "SLOW_CASE0_S", 3.1 * est)
    assert not any("couples its" in w for w in sec.solve_security(case).report.warnings)


def test_the_security_bench_cycles_the_workbooks_contingencies_and_names_no_path():
    """bench --suite security: n contingencies from the workbook's own, cycled and moved 0.5 s earlier per
    round (new scenarios, never a duplicate id); the doc table names the workbook by file name only."""
    from mgdispatch.tools import bench_security as bs

    case = bs.with_contingencies(read_case(SHIP), 8)
    cons = sec.contingencies(case)
    assert len(cons) == 8 and len({c.id for c in cons}) == 8
    assert [c.t for c in cons] == [5.0] * 6 + [4.5] * 2
    assert read_case(SHIP).settings["fast_grid"] == "network"
    assert bs.with_contingencies(read_case(SHIP), 1, bs.LP_GRIDS["reduced"]).settings["fast_grid"] == "reduced"
    fine = sec.security_case(bs.with_contingencies(read_case(SHIP), 1, bs.LP_GRIDS["fine"])).settings
    assert (fine["dt_D"], fine["discretization"], fine["fast_grid"]) == (0.025, "exact", "reduced")
    text = bs.render_markdown({"workbook": str(SHIP), "repeat": 1, "rows": [dict(
        lp_grid="reduced", contingencies=0, variables=1, constraints=2, build_s=0.1, solve_s=0.2, objective=1.5,
        solver="clarabel", soft_limits=False)]})
    assert "`shipboard18.xlsx`" in text and str(ROOT) not in text
    assert "| reduced | 0 | 1 | 2 | 0.10 | 0.20 | 1.500000 | clarabel | hard |" in text


def test_base_is_no_contingency_id():
    """"base" names the base case among the scenarios (summary.json, the report): refused at its cell."""
    r = single_machine()
    r["contingencies"] = [contingency("base", "load_step", "*", 2.5, scale_P=STEP)]
    with pytest.raises(WorkbookError) as exc:
        case_from_records(r, name="base-id")
    assert "contingencies!" in str(exc.value) and '"base"' in str(exc.value)


def test_shedding_is_bounded_by_the_load_present_and_absent_after_the_horizon(step_records):
    """P_shed_max = shed_max x the smallest load of l from shed_from on (a step to 0.5 x base halves it);
    with the relay acting after the horizon (t + ufls_delay >= T) no load is sheddable at all."""
    r = copy.deepcopy(step_records)
    r["loads"][0].update(shed_max=0.5, voll=10000.0)
    r["contingencies"] = [contingency("drop", "load_step", "*", 2.5, scale_P=0.5)]
    case = case_from_records(r, name="drop")
    c = sec.contingencies(case)[0]
    d = sec.scenario_data(case, to_pyomo_data(case), c)[None]
    P_d = r["loads"][0]["P_d"] / r["system"]["S_base"]
    assert d["P_shed_max"]["D1"] == pytest.approx(0.5 * 0.5 * P_d, rel=1e-12)
    r["contingencies"] = [contingency("late", "load_step", "*", 7.45, scale_P=1.2)]
    case = case_from_records(r, name="late")
    d = sec.scenario_data(case, to_pyomo_data(case), sec.contingencies(case)[0])[None]
    assert d["L_shed"][None] == []


def test_scenario_domains_hold_any_dispatch_and_the_whole_voltage_range():
    """A scenario's theta_bar is at least DOMAIN_MARGIN x the largest DC flow of any dispatch / |b|
    (params.dc_flow_bound), never below the base's; with loss_terms = theta+dV its u_bar is the whole
    voltage difference the limits (7) allow (params.voltage_loss_domain without a cap from the flows)."""
    from mgdispatch.opf.params import dc_flow_bound, line_admittance, voltage_loss_domain

    r = records_of(read_case(SHIP))
    r["system"]["loss_terms"] = "theta+dV"
    case = case_from_records(r, name="dV")
    c = next(c for c in sec.contingencies(case) if c.id == "trip_2")
    base = to_pyomo_data(case)
    d = sec.scenario_data(case, base, c)[None]
    bound = dc_flow_bound(case, sec.contingency_loads(case, c.row, sec.fast_times(case)[c.k:])[0], "2")
    for e, row in case.lines.iterrows():
        _, b = line_admittance(row["r"], row["x"])
        assert d["theta_bar"][e] >= max(base[None]["theta_bar"][e], sec.DOMAIN_MARGIN * bound[e] / abs(b)) - 1e-15
    most = voltage_loss_domain(case, {e: float("inf") for e in case.lines.index})
    assert d["E_dV"][None] and all(d["u_bar"][e] == most[e] for e in d["E_dV"][None])


def test_a_tripped_reference_unit_hands_the_loss_mismatch_to_a_unit_left():
    """The t0 loss mismatch rides on the reference unit's set-point (paper_cases); after its trip the
    first unit left carries it in the intervals starting at or after the trip."""
    from types import SimpleNamespace

    import pandas as pd

    from mgdispatch.sim.from_case import lp_schedule

    case = read_case(SHIP)
    c = next(c for c in sec.contingencies(case) if c.tripped == case.ref_gen)
    idx = pd.MultiIndex.from_product([list(case.generators.index), list(sec.fast_times(case))], names=["gen", "t"])
    gen = pd.DataFrame({"P_r": 1.0}, index=idx)
    sched = lp_schedule(case, gen, SimpleNamespace(slack_mismatch=0.01), (c.t, c.tripped))
    gens = list(case.generators.index)
    ref, left = gens.index(case.ref_gen), next(j for j, g in enumerate(gens) if g != c.tripped)
    for n, start in enumerate(sched.times):
        took = (left if start >= c.t else ref)
        assert sched.P_r[n, took] == pytest.approx(1.01) and sched.P_r[n].sum() == pytest.approx(len(gens) + 0.01)


def test_single_machine_nadir_with_the_trapezoidal_rule(step_records):
    """discretization = trapezoidal (docs/decisions.md): the same closed-form step, the LP's nadir at the
    default 0.05 s within 4 mHz of the exact one (measured -3.3 mHz; backward Euler: +28.7 mHz) and
    0.5 mHz at 0.0125 s (measured -0.22; backward Euler +9.8): second order, where backward Euler is first."""
    gen = step_records["generators"][0]
    dP = (STEP - 1.0) * step_records["loads"][0]["P_d"] / step_records["system"]["S_base"]
    exact, _ = closed_form(gen, dP, 60.0)
    errors = {}
    for disc, dt in (("trapezoidal", 0.05), ("trapezoidal", 0.0125), ("implicit", 0.05)):
        r = copy.deepcopy(step_records)
        r["system"].update(dt_D=dt, discretization=disc)
        d = sec.solve_security(case_from_records(r, name=f"single-{disc}-{dt}"), solver="highs")
        errors[disc, dt] = float(d.extension.scenarios[0].gen["f_Hz"].min()) - exact
    assert abs(errors["trapezoidal", 0.05]) < 4e-3 and abs(errors["trapezoidal", 0.0125]) < 5e-4, errors
    assert errors["implicit", 0.05] > 5 * abs(errors["trapezoidal", 0.05])


def test_single_machine_nadir_with_the_exact_step(step_records):
    """discretization = exact (Eq. (X1), docs/decisions.md): on a single bus P^e is the load, constant
    after the step, so the exact step has no error of its own: the LP's nadir within 1 mHz of the closed
    form at the default 0.05 s (the issue's tolerance), read at the steps and in their middles (what is
    left is the LP's sampling of the trajectory, f'' (dt/2)^2 / 8 at most)."""
    gen = step_records["generators"][0]
    dP = (STEP - 1.0) * step_records["loads"][0]["P_d"] / step_records["system"]["S_base"]
    exact, _ = closed_form(gen, dP, 60.0)
    r = copy.deepcopy(step_records)
    r["system"].update(discretization="exact")
    d = sec.solve_security(case_from_records(r, name="single-exact"), solver="highs")
    gen = d.extension.scenarios[0].gen
    at_steps = float(gen["f_Hz"].min()) - exact
    # at the steps alone the LP is the closed form sampled every 0.05 s: 1.474 mHz above its nadir (the
    # closed form evaluated on the same grid, computed by hand: 1.4740 mHz); with the middle of each step
    # (Eq. (X2)) the sampling is twice as fine
    assert at_steps == pytest.approx(1.474e-3, abs=1e-5), at_steps
    error = min(float(gen["f_Hz"].min()), float(gen["f_mid_Hz"].min())) - exact
    assert abs(error) < 1e-3, error
    # the whole trajectory, at the steps and in their middles, is the closed form's (module docstring:
    # x(t) = A^-1 (exp(A t) - I) b after the step); the LP's own accuracy, 1e-7 Hz
    g0 = step_records["generators"][0]
    M, D, tau, inv_R = g0["M"], g0["D"], g0["tau"], g0["inv_R"]
    A = np.array([[-D / M, 1.0 / M], [-inv_R / tau, -1.0 / tau]])
    b = np.array([-dP / M, 0.0])
    x = lambda t: (np.linalg.solve(A, (expm(A * t) - np.eye(2)) @ b))[0]  # noqa: E731
    own = gen.xs(gen.index.get_level_values("gen")[0], level="gen")
    t = own.index.to_numpy(dtype=float) - 2.5
    dt = float(step_records["system"]["dt_D"])
    for col, shift in (("f_Hz", 0.0), ("f_mid_Hz", 0.5 * dt)):
        ok = np.isfinite(own[col].to_numpy())
        want = [60.0 * (1.0 + x(s + shift)) for s in t[ok]]
        np.testing.assert_allclose(own[col].to_numpy()[ok], want, rtol=0, atol=1e-7)


def test_with_one_unit_out_security_binds_and_costs(tmp_path, capsys):
    """Issue 27 item 5, the bundled data_xlsx/shipboard18_maintenance.xlsx (ATG 4 out for maintenance,
    data_xlsx/README.md): under Case 0's dispatch a trip of MTG 2 or MTG 3 takes the simulated frequency
    below f_min = 59.5 Hz; the secured dispatch holds every scenario in simulation, at a cost, and the
    trips that bind are named.  The numbers are the study's own (no stored value): insecure means below
    f_min - TOLERANCE in the simulation; binding, the LP's nadir at its limit (BINDS_HZ)."""
    from mgdispatch.cli import main

    book = SHIP.parent / "shipboard18_maintenance.xlsx"
    case = read_case(book)
    assert "4" not in case.generators.index and case.settings["f_min"] == 59.5
    code = main(["run", str(book), "--case", "security", "--out", str(tmp_path / "run")])
    out = capsys.readouterr().out
    assert code == 0, out
    s = json.loads((tmp_path / "run" / "summary.json").read_text())["security"]
    case0 = {o["id"]: o for o in s["baselines"]["0"]}
    assert {"trip_2", "trip_3"} <= {k for k, o in case0.items() if not o["secure"]}
    assert all(case0[k]["nadir_hz"] < 59.5 - 0.005 for k in ("trip_2", "trip_3"))
    assert all(o["secure"] and o["nadir_hz"] >= 59.5 - 0.005 for o in s["scenarios"])
    assert s["cost_of_security_usd"] > 0.01  # secured minus Case 0, both simulated: a real price
    line = next(l for l in out.splitlines() if l.startswith("nadir limit f_min = 59.5 Hz binds in:"))
    assert "trip_2" in line and "trip_3" in line
    assert "Case 0's dispatch in simulation: NOT secure under trip_2, trip_3" in out
    assert "cost of security: $0." in out and "$-" not in out
    # the security loop (issue 27 item 3): at most 3 rounds on a bundled case, nothing left beyond the limits
    assert 1 <= s["rounds"] <= 3 and s["remaining_violation"]["nadir_hz"] <= 0.005
    assert s["remaining_violation"]["rocof_hz_s"] is None and s["remaining_violation"]["qss_mhz"] is None
    assert f"security loop: {s['rounds']} round(s) of solve and simulate; every limit held" in out


def test_the_security_loop_cuts_each_limit_the_simulation_breaks_by_the_gap_it_sees():
    """shortfalls (studies.security.study): where the simulation breaks a limit beyond its tolerance and the LP
    held it (its value the better), the cut is the gap LP - simulation; nowhere else.  remaining_violation:
    the largest excess per limit, 0 where held, None where not enforced."""
    from types import SimpleNamespace

    from mgdispatch.studies.security import study

    lim = SimpleNamespace(f_min=59.5, rocof_max=0.5, qss_band_mhz=50.0)

    def outcome(nadir, rocof, qss, lp):
        return SimpleNamespace(nadir_hz=nadir, rocof_hz_s=rocof, qss_mhz=qss,
                               lp=SimpleNamespace(nadir_hz=lp[0], rocof_hz_s=lp[1], qss_mhz=lp[2]))

    secured = [outcome(59.52, 0.40, 30.0, (59.53, 0.38, 28.0)),   # holds everything: no cut
               outcome(59.48, 0.40, 30.0, (59.51, 0.38, 28.0)),   # nadir 20 mHz below f_min, LP 30 mHz above it
               outcome(59.4975, 0.55, 60.0, (59.50, 0.49, 45.0)),  # nadir within tolerance; RoCoF, band broken
               outcome(59.40, 0.60, 30.0, (59.39, 0.70, 28.0))]   # LP already worse than the simulation: no cut
    gaps = study.shortfalls(lim, secured)
    assert gaps["nadir"] == {1: pytest.approx(0.03)}
    assert gaps["rocof"] == {2: pytest.approx(0.06)} and gaps["qss"] == {2: pytest.approx(15.0)}
    left = study.remaining_violation(lim, secured)
    assert left == {"nadir_hz": pytest.approx(0.10), "rocof_hz_s": pytest.approx(0.10), "qss_mhz": pytest.approx(10.0)}
    assert study.remaining_violation(SimpleNamespace(f_min=None, rocof_max=None, qss_band_mhz=None), secured) == {
        "nadir_hz": None, "rocof_hz_s": None, "qss_mhz": None}


def test_a_later_cut_replaces_an_earlier_one_where_the_gap_grew():
    """tightened (studies.security.study): round 1 saw the LP 30 mHz above the simulation: f_min + 32 mHz.
    Round 2, with that cut, saw 42 mHz: the cut is 44 mHz, not 32 + 44 (the round-2 gap is measured
    against the LP that already had the first cut); a smaller gap never loosens a cut."""
    from mgdispatch.studies.security import study

    first = study.tightened({"nadir": {}, "rocof": {}, "qss": {}}, {"nadir": {2: 0.030}, "rocof": {}, "qss": {}})
    assert first["nadir"] == {2: pytest.approx(0.032)}
    second = study.tightened(first, {"nadir": {2: 0.042, 3: 0.010}, "rocof": {1: 0.05}, "qss": {}})
    assert second["nadir"] == {2: pytest.approx(0.044), 3: pytest.approx(0.012)}
    assert second["rocof"] == {1: pytest.approx(0.058)} and first["nadir"] == {2: pytest.approx(0.032)}
    assert study.tightened(second, {"nadir": {2: 0.001}, "rocof": {}, "qss": {}})["nadir"][2] == pytest.approx(0.044)


def test_a_ufls_stage_operates_under_the_dispatch_that_needs_it(tmp_path, capsys):
    """The trip that unit "3" alone cannot cover (trip_records: the frequency settles about 0.6 Hz low
    without shedding, below 59.5 Hz) with one relay stage at 59.6 Hz after 0.2 s, shedding half of D1
    (voll 10,000 $/MWh).  Under Case 0's set-points (no preferential trip) the stage operates in the
    simulation of trip_2: the simulated centre-of-inertia frequency (the sec_system trace on the fast
    grid) is below 59.6 Hz over the 0.2 s before it (the instant itself is the relay's event,
    tests/sim/test_ufls.py checks it against a closed form), it sheds half of D1's 14 MW and its cost holds that energy at
    voll to the end of the horizon; the base case and the paper's cases (no trip) leave it armed."""
    r = trip_records(12.0, 0.5, f_min=59.5)
    r["ufls"] = [dict(stage="UF1", f_threshold=59.6, delay=0.2, loads="D1", fraction=0.5)]
    path = write_case(case_from_records(r, name="relays"), tmp_path / "uf.xlsx")
    assert main(["run", str(path), "--case", "security", "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    data = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert all(c["ufls"] == [] and c["ufls_cost_usd"] == 0.0 for c in data["cases"].values())
    block = data["security"]
    zero = {s["id"]: s for s in block["baselines"]["0"]}
    assert zero["base"]["ufls"] == []
    (op,) = zero["trip_2"]["ufls"]
    assert op["stage"] == "UF1" and op["P_MW"] == pytest.approx(0.5 * 14.0, rel=1e-9)  # D1 after the step: 14 MW
    assert 5.0 + 0.2 <= op["t_s"] < 7.5
    import pandas as pd
    sy = pd.read_parquet(tmp_path / "out" / "security_system.parquet")
    f = sy[(sy["strategy"] == "0") & (sy["scenario"] == "trip_2")].set_index("t")["f_coi_Hz_sim"]
    window = f[(f.index > op["t_s"] - 0.2 + 1e-6) & (f.index < op["t_s"] - 1e-6)]
    assert len(window) >= 3 and (window < 59.6).all()  # below the threshold for the delay before it operates
    assert f[f.index < op["t_s"] - 0.2 - 1e-6].iloc[-1] >= 59.6  # above it before the pickup
    study_out = next(line for line in out.splitlines() if line.startswith("under-frequency relays operate under Case 0"))
    assert "trip_2, UFLS UF1 at" in study_out and "(7.000 MW)" in study_out
    # the voll cost of the shed energy: 7 MW x 10,000 $/MWh x (7.5 s - t) / 3600 s/h, inside the cost
    assert zero["trip_2"]["cost_usd"] > 7.0 * 10000.0 * (7.5 - op["t_s"]) / 3600.0
    # the report's security tables say it too (the column only where the workbook has stages)
    from mgdispatch.report.tables import security_baselines_table, security_table
    from mgdispatch.studies.run import run_cases
    summary = run_cases(path, cases="security")
    case = read_case(path)
    base = security_baselines_table(case, summary)
    col = [c.label for c in base.columns].index("Case 0 under-frequency relays")
    texts = {row[0]: row[col] for row in base.rows}
    assert texts["base"] == "none" and texts["trip_2"].startswith("UF1 at ") and texts["trip_2"].endswith(": 7.0000 MW")
    assert "under-frequency relays (simulation)" in [c.label for c in security_table(case, summary).columns]


def test_with_an_avr_the_scenarios_report_their_bus_voltage_range(tmp_path, capsys):
    """tiny2's step contingency with AVRs on both units (K_A = 50, T_A = 0.5 s; illustrative): every
    scenario and strategy reports the lowest and highest bus voltage from its event on (the simulation's
    samples: within [min, max] of the trace of its buses), and the CLI prints it; without an AVR there is
    no such key (tests/contracts keep the file as it was)."""
    r = records_of(read_case(TINY))
    r["contingencies"] = [contingency("step", "load_step", "*", 5.0, scale_P=1.2, scale_Q=1.0)]
    for g in r["generators"]:
        g.update(avr_K=50.0, avr_T=0.5)
    path = write_case(case_from_records(r, name="avr"), tmp_path / "avr.xlsx")
    assert main(["run", str(path), "--case", "security", "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    block = json.loads((tmp_path / "out" / "summary.json").read_text())["security"]
    step = next(s for s in block["scenarios"] if s["id"] == "step")
    assert 0.8 < step["v_min_pu"] <= step["v_max_pu"] < 1.2
    assert all("v_min_pu" in s for strategy in block["baselines"].values() for s in strategy)
    assert f"V {step['v_min_pu']:.3f}-{step['v_max_pu']:.3f} pu" in out
    import pandas as pd
    sy = pd.read_parquet(tmp_path / "out" / "security_system.parquet")
    mine = sy[(sy["strategy"] == "secure") & (sy["scenario"] == "step") & (sy["t"] >= 5.0)]
    assert step["v_min_pu"] <= mine["V_min_pu_sim"].min() + 1e-12 and step["v_max_pu"] >= mine["V_max_pu_sim"].max() - 1e-12
