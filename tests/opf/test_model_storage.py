"""Batteries in the LP (Eqs. (B1)-(B6)), against closed forms and the simulation; the storage sheet.

The simulator's battery model has its own closed-form and ANDES checks (tests/sim/test_storage.py).
Here: the LP without batteries is today's LP bit for bit; a battery without power is Case 0; on a
single bus with the set-points held the LP's trajectory is the backward-Euler recursion of the
linear system (an independent numpy computation) and its steady state the closed form
-dP / (D + 1/R + K_b); the LP and the simulation agree on the battery's power and state of charge;
bad storage rows are errors at their cells.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pyomo.environ as pyo
import pytest
from conftest import ROOT, libreoffice_copy, needs_soffice

from mgdispatch.data.records import case_from_records, records_of
from mgdispatch.data.validate import read_case
from mgdispatch.errors import WorkbookError
from mgdispatch.opf.backends import solve
from mgdispatch.opf.model import ModelOptions, build_model
from mgdispatch.opf.params import to_pyomo_data
from mgdispatch.opf.solve import solve_opf
from mgdispatch.studies.paper.cases import run_case_studies

TINY = ROOT / "data_xlsx" / "tiny2.xlsx"
SHIP = ROOT / "data_xlsx" / "shipboard18.xlsx"
SHIP_BESS = ROOT / "data_xlsx" / "shipboard18_bess.xlsx"
BESS = dict(storage="B1", bus="2", P_dis_max=4.0, P_ch_max=4.0, E_max=1.0, K_b=20.0, M_b=2.0, tau_b=0.05,
            throughput_cost=5.0)


def with_storage(path: Path, **row):
    r = records_of(read_case(path))
    r["storage"] = [{**BESS, **row}]
    return case_from_records(r)


def test_no_battery_in_service_is_todays_lp_bit_for_bit():
    plain = solve_opf(read_case(TINY)).results
    off = solve_opf(with_storage(TINY, in_service="no")).results
    assert off.summary.objective == plain.summary.objective  # the same LP: no storage row in the model
    assert off.summary.constraints == plain.summary.constraints and len(off.storage) == 0
    ship = read_case(SHIP)
    assert len(ship.tables["storage"]) == 1 and not len(ship.storage)  # the bundled battery is off by default


def test_a_battery_without_power_is_case_0():
    case = with_storage(TINY, P_dis_max=0.0, P_ch_max=0.0)
    assert not len(case.storage)  # its output is clipped to 0: it is not in the plant (a warning says so)
    assert any("can neither charge nor discharge" in w.message for w in case.warnings)
    plain = run_case_studies(read_case(TINY), ["0"])["0"]
    zero = run_case_studies(case, ["0"])["0"]
    assert zero.dispatch.summary.objective == plain.dispatch.summary.objective
    assert zero.cost_usd == plain.cost_usd  # LP and simulation exactly Case 0's


def test_a_droop_that_asks_for_the_rating_inside_the_nadir_band_is_a_warning():
    r = records_of(read_case(TINY))
    r["system"]["f_min"] = 59.5
    r["storage"] = [dict(BESS, P_dis_max=1.0, K_b=40.0)]  # 1 MW at (0.1 pu / 40) x 60 Hz = 150 mHz < 500 mHz
    case = case_from_records(r)
    assert any("storage!L2" in str(w) and "at 150 mHz below nominal" in w.message for w in case.warnings)


def single_bus_case(**bess):
    """One machine (Table I unit 2) and one battery on one bus, a 20 % step at 1 s, the set-point
    held (one interval T^S of the whole 10 s horizon: (21f) makes it the t0 steady state)."""
    r = records_of(read_case(TINY))
    r["system"].update(T=10.0, dt_S=10.0)
    r["buses"] = [r["buses"][0]]
    r["lines"] = []
    r["loads"] = [dict(r["loads"][0], bus="1")]
    r["generators"] = [g for g in r["generators"] if g["gen"] == "2"]
    r["agc"] = [dict(gen="2", alpha=1.0)]
    r["events"] = [dict(event="step", t=1.0, load_id="*", scale_P=1.2, scale_Q=1.0)]
    r["storage"] = [{**BESS, "bus": "1", "SoC_T_rule": "free", **bess}]
    r["provenance"] = [p for p in r["provenance"] if p["sheet"] not in ("lines",)]
    return case_from_records(r)


def solve_with_battery_set_point_held(case):
    inst = build_model(ModelOptions()).create_instance(to_pyomo_data(case))
    for b in inst.B:
        for n in inst.TS:
            inst.P_b_r[b, n].fix(0.0)
    status = solve(inst, "highs", method="ipm")
    assert status.termination == "optimal"
    return inst


@pytest.mark.parametrize("K_b, M_b, tau_b", [(20.0, 0.0, 0.05), (20.0, 2.0, 0.05), (0.0, 3.0, 0.2)])
def test_single_bus_lp_is_the_backward_euler_recursion_and_its_closed_form_steady_state(K_b, M_b, tau_b):
    case = single_bus_case(K_b=K_b, M_b=M_b, tau_b=tau_b)
    inst = solve_with_battery_set_point_held(case)
    g, b = "2", "B1"
    M, D, tau, inv_R = (float(case.generators.at[g, c]) for c in ("M", "D", "tau", "inv_R"))
    dt, S_base = float(case.settings["dt_D"]), float(case.settings["S_base"])
    K = list(inst.TD)
    P_d = np.array([pyo.value(inst.P_d["1", k]) for k in K])
    dw_lp = np.array([inst.dw[g, k].value for k in K])
    P_m_lp = np.array([inst.P_m[g, k].value for k in K])
    P_b_lp = np.array([inst.P_b[b, k].value for k in K])
    # the independent computation: per step, the 3x3 linear system of (21c), (21d), (B2) with the single
    # bus's balance P_e = P_d - P_b (no network), backward Euler as the LP states it, set-points held
    P_r = P_m_lp[0]
    x = np.array([0.0, P_m_lp[0], 0.0])
    dw, P_m, P_b = [x[0]], [x[1]], [x[2]]
    for k in range(1, len(K)):
        A = np.array([[M + dt * D, -dt, -dt],  # M (dw+ - dw) = dt (P_m+ - D dw+ - (P_d+ - P_b+))
                      [dt * inv_R, tau + dt, 0.0],  # tau (P_m+ - P_m) = dt (P_r - P_m+ - inv_R dw+)
                      [dt * K_b + M_b, 0.0, tau_b + dt]])  # tau_b (P_b+ - P_b) = dt (0 - K_b dw+ - P_b+) - M_b (dw+ - dw)
        rhs = np.array([M * x[0] - dt * P_d[k], tau * x[1] + dt * P_r, tau_b * x[2] + M_b * x[0]])
        x = np.linalg.solve(A, rhs)
        dw.append(x[0]), P_m.append(x[1]), P_b.append(x[2])
    assert np.abs(dw_lp - dw).max() < 1e-7  # pu of omega_s: the solver's tolerance, ~1e-8 relative
    assert np.abs(P_m_lp - P_m).max() < 1e-6 and np.abs(P_b_lp - P_b).max() < 1e-6
    # the closed form: after the step dP the deviation settles at -dP / (D + 1/R + K_b) (the LP's backward
    # Euler has the continuous system's equilibrium exactly); 9 s after the step the slowest mode, time
    # constant about M / (D + 1/R + K_b) <= 0.1 s, has died out
    dP = float(P_d[-1] - P_d[0])
    assert dw_lp[-1] == pytest.approx(-dP / (D + inv_R + K_b), rel=1e-6)
    assert P_b_lp[-1] == pytest.approx(K_b * dP / (D + inv_R + K_b), rel=1e-6, abs=1e-9)
    # the state of charge is (B3) of the LP's own powers (energy given back = integral of P_b / eta)
    soc = np.array([inst.SoC[b, k].value for k in K])
    E_max = float(case.storage.at[b, "E_max"]) * 3600.0 / S_base
    P_dis = np.array([inst.P_dis[b, k].value for k in K])
    P_ch = np.array([inst.P_ch[b, k].value for k in K])
    expect = 0.5 - np.concatenate([[0.0], np.cumsum(dt * (P_dis[1:] / 0.95 - 0.95 * P_ch[1:]))]) / E_max
    assert np.abs(soc - expect).max() < 1e-9
    assert np.minimum(P_dis, P_ch).max() < 1e-7  # no simultaneous charge and discharge at the optimum


@pytest.fixture(scope="module")
def ship_bess():
    case = read_case(SHIP_BESS)
    return case, run_case_studies(case)


def test_lp_and_simulation_agree_on_the_battery(ship_bess):
    case, res = ship_bess
    r0 = res["0"]
    lp = r0.dispatch.results.storage
    S_base = float(case.settings["S_base"])
    rating = float(case.storage.at["BESS1", "P_dis_max"])
    P_lp, P_sim = lp["P_b"].to_numpy() * S_base, r0.grid.P_b[:, 0] * S_base
    # today's LP-vs-simulation tolerance (issue 4: steady-state P_m within 1 %), here of the battery's rating
    assert abs(P_lp[-1] - P_sim[-1]) < 0.01 * rating
    # the transient: the LP's backward Euler answers one 0.05 s step early after the load step (its (21c)
    # and (B2) read the new frequency within that step), a shift in time: the difference stays within the
    # LP's own excursion, and the two agree again within 0.5 s of the step (1 % of the rating)
    assert np.abs(P_lp - P_sim).max() <= 1.05 * np.abs(P_lp).max()
    late = lp.index.get_level_values("t") >= 3.0
    assert np.abs(P_lp[late] - P_sim[late]).max() < 0.01 * rating
    # the state of charge: at most one 0.05 s step at the full rating apart, 8 MW x 0.05 s / 3600 s/h over
    # E_max and eta_dis = 2.9e-5 of SoC for the 4 MWh battery
    E_max = float(case.storage.at["BESS1", "E_max"])
    bound = rating * float(case.settings["dt_D"]) / 3600.0 / E_max / 0.95
    assert np.abs(lp["SoC"].to_numpy() - r0.grid.SoC[:, 0]).max() < bound
    for k, r in res.items():  # the state of charge stays within its limits in the LP and the simulation
        lo, hi = (float(case.storage.at["BESS1", c]) for c in ("SoC_min", "SoC_max"))
        assert lo <= r.grid.SoC.min() and r.grid.SoC.max() <= hi, k
    assert lp["SoC"].between(0.2 - 1e-9, 0.9 + 1e-9).all()
    assert r0.dispatch.summary.storage_simultaneous_MW < 1e-6
    # Cases 1 and 2: the same battery idle at set-point 0, answering by droop and virtual inertia only
    for k in ("1", "2"):  # their dip, about 0.21 Hz, asks K_b |dw| = 40 x 0.21 / 60 = 0.14 pu (1.4 MW) of droop
        assert res[k].grid.P_b_r.max() == 0.0 and res[k].grid.P_b.max() > 0.05
    assert res["2"].storage["BESS1"]["cost_usd"] > 0


def test_the_battery_raises_the_nadir_of_every_case(ship_bess):
    _, res = ship_bess
    plain = run_case_studies(read_case(SHIP))
    for k in ("0", "1", "2"):  # fast frequency response: a shallower dip in every strategy
        assert res[k].metrics["nadir_hz"].min() > plain[k].metrics["nadir_hz"].min() + 0.005, k


def test_bad_storage_rows_are_errors_at_their_cells(tmp_path):
    r = records_of(read_case(TINY))
    r["storage"] = [dict(BESS, storage="a", SoC_0=0.95),  # above SoC_max 0.9
                    dict(BESS, storage="b", eta_ch=1.2),  # an efficiency above 1
                    dict(BESS, storage="c", bus="nope"),  # no such bus
                    dict(BESS, storage="d", SoC_min=0.8, SoC_max=0.3)]
    with pytest.raises(WorkbookError) as exc:
        case_from_records(r)
    text = str(exc.value)
    assert "storage!H2: SoC_0 = 0.95 is outside [SoC_min, SoC_max] = [0.1, 0.9] for storage 'a'" in text
    assert "storage!I3: 1.2 is out of bounds: eta_ch must be <= 1" in text
    assert "storage!B4: bus 'nope' is not a bus of sheet 'buses'" in text
    assert "storage!F5: SoC_min = 0.8 is greater than SoC_max = 0.3 for storage 'd'" in text


def test_the_battery_serves_the_contingencies_of_the_security_study():
    """tiny2's unit 2 alone with a +40 % step as a contingency at 2.5 s (as tests/opf/test_security.py):
    the scenario's battery continues from the base's state (K1: its P_b and SoC across the event step
    are the base's rows (B2), (B3)), and its droop and inertia lift the scenario's nadir in the LP
    and in the simulation of the secured dispatch."""
    from mgdispatch.opf import security as sec
    from mgdispatch.studies.security.study import run_security_study

    r = records_of(read_case(TINY))
    r["generators"] = [g for g in r["generators"] if g["gen"] == "2"]
    r["agc"] = [dict(gen="2", alpha=1.0)]
    r["events"] = []
    r["provenance"] = [p for p in r["provenance"] if p["sheet"] != "events"]
    r["contingencies"] = [dict(contingency="step", kind="load_step", element="*", t=2.5, scale_P=1.4, scale_Q=1.0)]
    plain = case_from_records(r)
    r["storage"] = [dict(BESS, bus="1", SoC_T_rule="free")]
    bess = case_from_records(r)
    lp = {}
    for name, case in (("plain", plain), ("bess", bess)):
        d = sec.solve_security(case, solver="highs")
        lp[name] = d
    scen, base = lp["bess"].extension.scenarios[0].storage, lp["bess"].results.storage
    k = 2.5
    before = base.xs("B1", level="storage")
    after = scen.xs("B1", level="storage")
    assert after.index.min() == pytest.approx(k)  # the scenario's own trajectory from the event step on
    # (B3) across the event step, from the base's SoC at k - dt to the scenario's at k
    dt, E_max = 0.05, 1.0 * 3600.0 / 10.0
    soc_prev = float(before.loc[before.index < k - 1e-9, "SoC"].iloc[-1])
    row = after.iloc[0]
    assert row["SoC"] == pytest.approx(soc_prev - dt * (row["P_dis"] / 0.95 - 0.95 * row["P_ch"]) / E_max, abs=1e-9)
    assert after["P_b"].max() > 0.05  # it discharges into the step (pu; K_b |dw| = 20 x 0.005 = 0.1 pu)
    nadir = {n: float(d.extension.scenarios[0].gen["f_Hz"].min()) for n, d in lp.items()}
    assert nadir["bess"] > nadir["plain"] + 0.01, nadir  # Hz: the battery's share of the 0.4 pu step
    sims = {n: run_security_study(c, solver="highs").outcomes["secure"][1].nadir_hz
            for n, c in (("plain", plain), ("bess", bess))}
    assert sims["bess"] > sims["plain"] + 0.01, sims


def test_a_measured_state_carries_the_batteries(ship_bess):
    """A re-solve from a measured state (the receding horizon: opf.persistent) starts each battery
    where the plant is (Eq. (B4): P_b_0 and SoC_0 from MeasuredState), and the terminal rule
    follows the measured SoC."""
    from mgdispatch.opf.params import MeasuredState
    from mgdispatch.opf.persistent import Dispatcher

    case, res = ship_bess
    state = MeasuredState.from_results(res["0"].dispatch.results, 3.0)
    assert set(state.P_b) == set(state.SoC) == {"BESS1"}
    disp = Dispatcher(case, measured=state)
    first = disp.solve()
    st = first.results.storage.xs(0.0, level="t")
    assert st.at["BESS1", "P_b"] == pytest.approx(state.P_b["BESS1"], abs=1e-7)
    assert st.at["BESS1", "SoC"] == pytest.approx(state.SoC["BESS1"], abs=1e-9)
    low = MeasuredState(state.dw, state.delta, state.P_m, state.P_b, {"BESS1": 0.3})
    disp.set_state(low)
    again = disp.solve().results.storage
    assert again.xs(0.0, level="t").at["BESS1", "SoC"] == pytest.approx(0.3, abs=1e-9)
    assert again["SoC"].iloc[-1] >= 0.3 - 1e-9  # at_least_initial against the measured SoC, not the workbook's
    with pytest.raises(ValueError, match=r"measured state: no SoC for battery\(s\) BESS1"):
        disp.set_state(MeasuredState(state.dw, state.delta, state.P_m, state.P_b, {}))


def test_battery_rows_the_lp_could_not_follow_are_errors_at_their_cells():
    r = records_of(read_case(TINY))
    r["storage"] = [dict(BESS, storage="a", P_ch_max=0.0),  # cannot recharge to SoC_0 after its droop discharges
                    dict(BESS, storage="b", SoC_min=0.5, SoC_max=0.5),  # no energy window, but droop
                    dict(BESS, storage="c", P_ch_max=0.0, SoC_T_rule="free"),  # fine: the rule lets it end lower
                    dict(BESS, storage="d", P_dis_max=0.0, P_ch_max=0.0, in_service="no")]  # off: no warning
    with pytest.raises(WorkbookError) as exc:
        case_from_records(r)
    errors = {i.where: i.message for i in exc.value.errors}
    assert "cannot return to SoC_0 as at_least_initial asks" in errors["storage!O2"]
    assert "has no energy window (SoC_min = SoC_max = 0.5)" in errors["storage!G3"]
    assert not any(w.endswith(("4", "5")) for w in errors)
    assert not any("'d'" in str(i) for i in exc.value.issues)


@needs_soffice
def test_libreoffice_round_trip_reads_the_same_storage(tmp_path):
    import pandas as pd

    from mgdispatch.data.records import write_case

    case = read_case(SHIP_BESS)
    again = read_case(libreoffice_copy(write_case(case, tmp_path / "bess.xlsx"), tmp_path))
    pd.testing.assert_frame_equal(again.tables["storage"], case.tables["storage"], check_dtype=False)
    assert list(again.storage.index) == ["BESS1"]
