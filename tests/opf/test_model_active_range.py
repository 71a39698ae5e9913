"""Units without active range or governor (issue 26 item 2): a synchronous condenser is P_g_min =
P_g_max = 0 with inv_R = 0, no placeholder range; a unit with inv_R = 0 has no droop.  Checked on
tiny2 (data_xlsx/tiny2.xlsx: units 2 and 3 of the paper, every load +40 % at 2.5 s, the implicit
discretization) against the model's equations solved by hand."""
from __future__ import annotations

import copy

import numpy as np
import pytest

from conftest import TINY
from mgdispatch.data.records import case_from_records, records_of
from mgdispatch.data.validate import read_case
from mgdispatch.opf.solve import build_instance, solve_opf
from mgdispatch.sim.from_case import machines as sim_machines

#: The condenser added at the load's bus: tiny2's unit 3 row with no range, no governor, no cost,
#: its own inertia and reactance.
CONDENSER = dict(gen="C", bus="2", P_g_min=0.0, P_g_max=0.0, inv_R=0.0, M=4.0, D=0.0, X_g=0.5, a=0.0, b=0.0,
                 c=0.0, notes="synchronous condenser")


@pytest.fixture(scope="module")
def records():
    return records_of(read_case(TINY))


def with_condenser(records):
    r = copy.deepcopy(records)
    r["generators"].append({**r["generators"][1], **CONDENSER})
    return case_from_records(r, name="tiny2 + condenser")


def test_a_condenser_gives_inertia_and_no_power(records):
    """P_m and P_r of the condenser are 0 at every step (no power: Eq. (23) with no segment) and so is
    its P^e before the event (the steady state, P^e = P_m); after the step its rotor answers, P^e up
    to 6.8 % of the step (measured 0.027 pu of 0.4 pu; > 1e-3 pu asserted: Eq. (17) would pin it to 0),
    from its kinetic energy: M (dw[k+1] - dw[k]) = -dt P^e[k+1] (Eq. (21c) with P_m = D = 0, solved for
    every step, 1e-7 pu).  Its inertia makes the frequency fall less: the lowest dw of unit 2 is
    -0.00113 pu with it against -0.00162 pu without (measured, all three backends agree to 1e-8)."""
    case = with_condenser(records)
    d = solve_opf(case)
    assert d.report.status == "optimal"
    c = d.results.gen.xs("C", level=0)
    t = c.index.to_numpy()
    assert np.abs(c["P_m"]).max() < 1e-7 and np.abs(c["P_r"]).max() < 1e-7
    assert np.abs(c["P_e"][t < 2.5]).max() < 1e-6
    assert np.abs(c["P_e"][t >= 2.5]).max() > 1e-3
    dt = float(case.settings["dt_D"])
    dw, pe = c["dw"].to_numpy(), c["P_e"].to_numpy()
    np.testing.assert_allclose(CONDENSER["M"] * np.diff(dw), -dt * pe[1:], atol=1e-7)
    without = solve_opf(read_case(TINY)).results.gen.xs("2", level=0)["dw"].min()
    with_ = d.results.gen.xs("2", level=0)["dw"].min()
    assert with_ > without + 1e-4


def test_a_unit_without_range_has_no_cost_segment_and_no_output_limit(records):
    """Its (24) segments of zero width are not variables, and Eq. (17) bounds the other units' P^e only;
    the simulator takes the row as it is (its governor clips P_r to [0, 0])."""
    case = with_condenser(records)
    m = build_instance(case)
    H = int(case.settings["H"])
    assert [g for g in m.G_P] == ["2", "3"]
    assert len(m.GH) == 2 * H and not any(g == "C" for g, _ in m.GH)
    assert all(m.P_e["C", k].lb is None and m.P_e["C", k].ub is None for k in m.TD)
    assert all(m.P_e["2", k].ub == pytest.approx(20.0 / 10.0) for k in m.TD)  # P_g_max / S_base
    sm = sim_machines(case)
    assert sm.P_max[-1] == 0.0 and sm.inv_R[-1] == 0.0


def test_the_simulated_condenser_makes_no_power_and_swings(records):
    """Case 0 simulated (the nonlinear simulator, independent of the LP): the condenser's P_m stays 0
    (no set-point, no droop: tau dP_m/dt = -P_m from 0; 1e-9 pu) while its P^e moves after the step
    (its rotor's kinetic energy: > 1e-3 pu), and its frequency falls with the system's."""
    from mgdispatch.studies.paper.cases import case0

    res = case0(with_condenser(records))
    sim = res.sim
    c = sim.gen_ids.index("C")
    assert np.abs(sim.P_m[:, c]).max() < 1e-9
    assert np.abs(sim.P_e[:, c][sim.t > 2.5]).max() > 1e-3
    assert sim.dw[:, c].min() < -1e-4


def test_a_unit_with_inv_R_0_holds_P_m_to_its_set_point(records):
    """inv_R = 0 (no droop): Eq. (21d), implicit, tau (P_m[k+1] - P_m[k]) = dt (P_r - P_m[k+1]), so
    P_m[k+1] = (tau P_m[k] + dt P_r) / (tau + dt) whatever the frequency (1e-7 pu); by the end of each
    2.5 s interval P_m = P_r to (tau / (tau + dt))^49 = 1e-10 of the change (tau 0.083 s, dt 0.05 s).
    Unit 2, with its droop, leaves that recursion by more than 1e-3 pu after the step."""
    r = copy.deepcopy(records)
    for g in r["generators"]:
        if g["gen"] == "3":
            g["inv_R"] = 0.0
    case = case_from_records(r, name="tiny2, unit 3 without droop")
    d = solve_opf(case)
    dt = float(case.settings["dt_D"])

    def residual(gen):
        x = d.results.gen.xs(gen, level=0)
        tau = float(case.generators.at[gen, "tau"])
        pm, pr = x["P_m"].to_numpy(), x["P_r"].to_numpy()
        return pm[1:] - (tau * pm[:-1] + dt * pr[:-1]) / (tau + dt), x

    res3, x3 = residual("3")
    assert np.abs(res3).max() < 1e-7
    end = np.isclose(x3.index.to_numpy(), 4.95)  # the last step of the interval the step opens
    assert abs(x3["P_m"][end].iloc[0] - x3["P_r"][end].iloc[0]) < 1e-6
    res2, _ = residual("2")
    assert np.abs(res2).max() > 1e-3


def test_an_lp_the_interior_point_does_not_finish_says_what_to_change(records, tmp_path):
    """The old condenser placeholder (1 kW of range, inv_R = 1e-3 pu) and Clarabel stopped by its
    iteration limit (max_iter = 5 here, so that it stops for sure): the error names the placeholder's
    cells and the limit to raise, and suggests no other solver."""
    from mgdispatch.data.records import write_case
    from mgdispatch.errors import SolveError

    r = copy.deepcopy(records)
    r["generators"].append({**r["generators"][1], **CONDENSER, "P_g_max": 0.001, "inv_R": 1e-3})
    r["system"].update(solver="clarabel", solver_options="max_iter=5")
    path = write_case(case_from_records(r, name="placeholder"), tmp_path / "placeholder.xlsx")
    with pytest.raises(SolveError) as exc:
        solve_opf(read_case(path))
    msg = str(exc.value)
    # generators sheet: row 4 is the third unit; P_g_max is column D, inv_R column K (schema order)
    assert "what to change" in msg and "generators!D4" in msg and "P_g_max = P_g_min" in msg
    assert "generators!K4" in msg and "inv_R = 0" in msg
    assert 'max_iter=1000' in msg and "--solver" not in msg


def test_a_condenser_does_not_set_the_default_loss_penalty(records):
    """A blank loss_penalty is the lowest marginal cost b + 2 a P_g_min of the units with a range
    (params.default_loss_penalty): a condenser's b = 0 is no marginal cost, so adding one leaves the
    penalty at tiny2's own (before, its 0 $/MWh set the 1 $/MWh floor: PGLib's case14 then needed a
    third penalty repair)."""
    from mgdispatch.opf.params import default_loss_penalty

    case = read_case(TINY)
    G = case.generators
    own = float((G["b"] + 2.0 * G["a"] * G["P_g_min"]).min()) * float(case.settings["S_base"]) / 3600.0
    assert own > 1.0 * float(case.settings["S_base"]) / 3600.0  # tiny2's units cost more than the floor
    assert default_loss_penalty(with_condenser(records)) == pytest.approx(own, rel=1e-12)
