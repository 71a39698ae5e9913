"""Tests of mgdispatch.simulate: power flow, initialization, dynamics, AGC, failure modes.

Every number is either data of a tiny case built here or has its source written next to it
(analytic derivation + tolerance).  Paper equations: (1)-(2) Pi-model line flows,
(18)-(20) swing and governor.
"""
import numpy as np
import pytest
from scipy.linalg import expm

from mgdispatch.sim import (AGCSettings, LoadProfile, SetpointSchedule, SimMachines,
                                 SimNetwork, SimulationError, ac_power_flow, initialize,
                                 line_flows, simulate)


# ---------------------------------------------------------------------------------------------
# tiny cases (data only)
# ---------------------------------------------------------------------------------------------
def two_bus(x=0.2, r=0.0, b_sh=0.0):
    return SimNetwork(["1", "2"], [0], [1], [r], [x], [b_sh])


def single_machine(M=8.0, D=2.0, tau=0.5, inv_R=20.0, X=0.25, P_max=5.0, P_min=0.0):
    """One bus, no lines: the machine behind j X feeds a constant-power load at its bus, so
    P_e = P_load exactly and Eqs. (19)-(20) are linear in (dw, P_m) (while P_m is inside its limits)."""
    net = SimNetwork(["1"], [], [], [], [], [])
    mach = SimMachines(["G"], [0], [X], [M], [D], [tau], [inv_R], [P_min], [P_max])
    return net, mach


def three_bus():
    """Meshed 3-bus, 2-machine case: G1 (slack) at A with a local load, G2 at B, load at C."""
    net = SimNetwork(["A", "B", "C"], [0, 1, 0], [1, 2, 2], [0.02, 0.03, 0.025],
                     [0.10, 0.12, 0.10], [0.010, 0.015, 0.010])
    mach = SimMachines(["G1", "G2"], [0, 1], [0.20, 0.25], [6.0, 4.0], [2.0, 1.5], [0.15, 0.10],
                       [25.0, 20.0], [0.0, 0.0], [3.0, 3.0])
    PL = np.array([0.2, 0.3, 0.8])
    QL = 0.3 * PL
    init = initialize(net, mach, PL, QL, [0.70, 0.62], [1.02, 1.01], "G1")
    return net, mach, PL, QL, init


def step_loads(PL, QL, t=1.0, k=1.3):
    return LoadProfile(PL, QL, [(t, k * PL, k * QL)])


# ---------------------------------------------------------------------------------------------
# power flow
# ---------------------------------------------------------------------------------------------
def test_ybus_is_the_pi_model():
    net = two_bus(x=0.2, r=0.05, b_sh=0.03)
    Y = net.Ybus()
    y = 1 / (0.05 + 0.2j)                       # series admittance of Eqs. (1)-(2)
    assert Y[0, 0] == pytest.approx(y + 0.03j, abs=1e-15)   # y + j b_sh at each end
    assert Y[1, 1] == pytest.approx(y + 0.03j, abs=1e-15)
    assert Y[0, 1] == pytest.approx(-y, abs=1e-15)


def test_power_flow_two_bus_lossless_pv():
    """Lossless line, both ends at |V| = 1: P = V1 V2 sin(theta)/x, so theta_2 = -asin(P x);
    Q_1 = (V1^2 - V1 V2 cos theta)/x - b_sh V1^2 (Eq. (2) with g = 0, b = -1/x)."""
    P, x, bsh = 0.5, 0.2, 0.02
    pf = ac_power_flow(two_bus(x=x, b_sh=bsh), [0, -P], [0, 0], [1.0, 1.0], ["slack", "PV"])
    th = -np.arcsin(P * x / (1.0 * 1.0))
    assert np.angle(pf.V[1]) == pytest.approx(th, abs=1e-9)             # hand solution
    assert pf.P[0] == pytest.approx(P, abs=1e-9)                         # lossless: P_1 = -P_2
    assert pf.Q[0] == pytest.approx((1 - np.cos(th)) / x - bsh, abs=1e-9)
    assert pf.converged and pf.max_mismatch < 1e-10                      # 1e-10 criterion


def test_power_flow_two_bus_lossless_pq():
    """PQ load (P, Q=0) behind a lossless line from V1 = 1: Q balance at bus 2 gives
    V2 = cos(theta), then P = V2 sin(theta)/x gives sin(2 theta) = 2 P x."""
    P, x = 0.8, 0.25
    pf = ac_power_flow(two_bus(x=x), [0, -P], [0, 0], [1.0, 1.0], ["slack", "PQ"])
    th = 0.5 * np.arcsin(2 * P * x)
    assert np.abs(pf.V[1]) == pytest.approx(np.cos(th), abs=1e-9)
    assert np.angle(pf.V[1]) == pytest.approx(-th, abs=1e-9)
    assert pf.Q[0] == pytest.approx((1 - np.cos(th) ** 2) / x, abs=1e-9)


def test_power_balance_closes_and_matches_eqs_1_2():
    net, mach, PL, QL, init = three_bus()
    V = init.power_flow.V
    S_f, S_t = line_flows(net, V)
    S_inj = init.power_flow.P + 1j * init.power_flow.Q
    # sum of bus injections = sum of line losses (S_ij + S_ji), to 1e-9
    assert abs(S_inj.sum() - (S_f + S_t).sum()) < 1e-9
    # KCL: each bus injection = sum of flows leaving it, to 1e-9 (PF converged to 1e-10)
    leave = np.zeros(3, complex)
    np.add.at(leave, net.from_idx, S_f)
    np.add.at(leave, net.to_idx, S_t)
    np.testing.assert_allclose(leave, S_inj, atol=1e-9)
    # Eqs. (1)-(2) written out, from end of each line
    y = 1 / (net.r + 1j * net.x)
    g, b = y.real, y.imag
    Vi, Vj = np.abs(V[net.from_idx]), np.abs(V[net.to_idx])
    th = np.angle(V[net.from_idx]) - np.angle(V[net.to_idx])
    P1 = Vi**2 * g - Vi * Vj * (g * np.cos(th) + b * np.sin(th))
    Q2 = -Vi**2 * (b + net.b_sh) + Vi * Vj * (b * np.cos(th) - g * np.sin(th))
    np.testing.assert_allclose(S_f.real, P1, atol=1e-12)   # identities: rounding only
    np.testing.assert_allclose(S_f.imag, Q2, atol=1e-12)


def test_simulation_error_is_a_runtime_error_and_a_project_error():
    from mgdispatch.errors import MgdispatchError
    assert issubclass(SimulationError, RuntimeError) and issubclass(SimulationError, MgdispatchError)


def test_power_flow_nonconvergence_raises():
    # PQ transfer limit of a lossless line from 1 pu: P x <= 1/2, i.e. P <= 2 pu at x = 0.25
    with pytest.raises(SimulationError, match="did not converge"):
        ac_power_flow(two_bus(x=0.25), [0, -20.0], [0, 0], [1, 1], ["slack", "PQ"])


# ---------------------------------------------------------------------------------------------
# initialization
# ---------------------------------------------------------------------------------------------
def four_bus_shared():
    """4 buses; G1 (slack) at bus 0 which also has a load; G2 and G3 share bus 1; loads at
    1, 2, 3."""
    net = SimNetwork(["0", "1", "2", "3"], [0, 1, 2, 0], [1, 2, 3, 3], [0.02, 0.02, 0.03, 0.02],
                     [0.1, 0.1, 0.12, 0.08], [0.01, 0.01, 0.0, 0.02])
    mach = SimMachines(["G1", "G2", "G3"], [0, 1, 1], [0.2, 0.3, 0.4], [5.0, 3.0, 2.0],
                       [2.0, 1.0, 1.0], [0.1, 0.12, 0.15], [20.0, 15.0, 10.0], [0, 0, 0], [2, 2, 2])
    PL = np.array([0.3, 0.2, 0.5, 0.6])
    QL = np.array([0.1, 0.05, 0.15, 0.2])
    target = np.array([0.6, 0.4, 0.3])
    init = initialize(net, mach, PL, QL, target, [1.03, 1.01, 1.01], "G1")
    return net, mach, PL, QL, target, init


def test_initialize_shared_bus_and_load_at_gen_bus():
    net, mach, PL, QL, target, init = four_bus_shared()
    pf = init.power_flow
    # non-slack generators deliver their targets (PF converged to 1e-10)
    np.testing.assert_allclose(init.P_e[1:], target[1:], atol=1e-9)
    assert init.slack_mismatch == pytest.approx(init.P_e[0] - target[0], abs=1e-15)
    # generation = load + losses (sum of S_ij + S_ji), to 1e-9
    S_f, S_t = line_flows(net, pf.V)
    assert init.P_e.sum() == pytest.approx(PL.sum() + (S_f + S_t).real.sum(), abs=1e-9)
    # the slack absorbs whatever the targets leave unbalanced: load + losses - sum(targets)
    assert init.slack_mismatch == pytest.approx(PL.sum() + (S_f + S_t).real.sum() - target.sum(),
                                                abs=1e-9)
    # shared bus 1: Q split equally (documented default); bus Q balance closes
    assert init.Q_e[1] == pytest.approx(init.Q_e[2], abs=1e-12)
    assert init.Q_e[1] + init.Q_e[2] == pytest.approx(pf.Q[1] + QL[1], abs=1e-12)
    # E = V + j X I, P_e = Re(E conj(I))  (constant EMF behind j X_g)
    I = np.conj((init.P_e + 1j * init.Q_e) / pf.V[mach.bus_idx])
    np.testing.assert_allclose(init.E, pf.V[mach.bus_idx] + 1j * mach.X_g * I, atol=1e-14)
    np.testing.assert_allclose((init.E * np.conj(I)).real, init.P_e, atol=1e-12)
    np.testing.assert_allclose(init.delta, np.angle(init.E), atol=0)
    assert np.abs(pf.V[[0, 1]]) == pytest.approx([1.03, 1.01], abs=1e-12)   # PV targets
    np.testing.assert_array_equal(init.P_r0, init.P_e)


def test_initialize_rejects_conflicting_voltage_targets():
    net, mach, PL, QL, target, _ = four_bus_shared()
    with pytest.raises(ValueError, match="different V targets"):
        initialize(net, mach, PL, QL, target, [1.03, 1.01, 1.02], "G1")


@pytest.mark.parametrize("case", ["three_bus", "four_bus_shared"])
def test_initial_state_is_equilibrium(case):
    if case == "three_bus":
        net, mach, PL, QL, init = three_bus()
    else:
        net, mach, PL, QL, _, init = four_bus_shared()
    res = simulate(net, mach, LoadProfile(PL, QL), init, "primary", t_end=2.0)
    # exact equilibrium: only rounding / network-solve residuals (1e-11) drive it
    assert np.max(np.abs(res.dw)) < 1e-9
    assert np.max(np.abs(res.P_m - init.P_m)) < 1e-9     # |dP_m/dt| ~ 0 over 2 s
    assert np.max(np.abs(res.P_e - init.P_e)) < 1e-9
    np.testing.assert_allclose(res.V[0], np.abs(init.V), atol=1e-10)


# ---------------------------------------------------------------------------------------------
# analytic single machine
# ---------------------------------------------------------------------------------------------
def test_single_machine_load_step_analytic():
    M, D, tau, inv_R = 8.0, 2.0, 0.5, 20.0
    P0, dP, t1 = 0.6, 0.15, 1.0
    net, mach = single_machine(M, D, tau, inv_R)
    init = initialize(net, mach, [P0], [0.2], [P0], [1.0], "G")
    loads = LoadProfile([P0], [0.2], [(t1, [P0 + dP], [0.25])])
    res = simulate(net, mach, loads, init, "primary", t_end=60.0, max_step=0.05)
    # the event instant appears twice: left limit (old load) then right value (new load)
    k = np.flatnonzero(np.abs(res.t - t1) < 1e-12)
    assert k.size == 2
    assert res.P_e[k[0], 0] == pytest.approx(P0, abs=1e-10)
    assert res.P_e[k[1], 0] == pytest.approx(P0 + dP, abs=1e-10)   # single bus: P_e = P_load
    # RoCoF at t1+: Eq. (19) with P_m = P0, dw = 0  ->  -dP/M (1 %, as asked)
    rocof = (res.P_m[k[1], 0] - res.P_e[k[1], 0] - D * res.dw[k[1], 0]) / M
    assert rocof == pytest.approx(-dP / M, rel=1e-2)
    # forward difference over 0.01 s: error ~ h/2 * d2w/dt2 / (dP/M) ~ 0.005*D/M = 0.1 %
    fd = (res.dw[k[1] + 1, 0] - res.dw[k[1], 0]) / (res.t[k[1] + 1] - res.t[k[1]])
    assert fd == pytest.approx(-dP / M, rel=1e-2)
    # steady state of (19)-(20): dw_ss = -dP/(D + 1/R), P_m,ss = P0 + (1/R)(-dw_ss)
    dw_ss = -dP / (D + inv_R)
    assert res.dw[-1, 0] == pytest.approx(dw_ss, rel=1e-4)
    assert res.P_m[-1, 0] == pytest.approx(P0 - inv_R * dw_ss, rel=1e-4)
    # whole trajectory: the linear ODE x' = A x + b, x = (dw, P_m): x(t) = x_ss +
    # expm(A (t - t1)) (x(t1) - x_ss), via the eigen-decomposition (checked against expm)
    A = np.array([[-D / M, 1 / M], [-inv_R / tau, -1 / tau]])
    x_ss = np.array([dw_ss, P0 - inv_R * dw_ss])
    lam, W = np.linalg.eig(A)
    c = np.linalg.solve(W, np.array([0.0, P0]) - x_ss)
    after = res.t > t1 + 1e-12
    x = x_ss + ((W * c) @ np.exp(np.outer(lam, res.t[after] - t1))).real.T
    np.testing.assert_allclose(x[7], x_ss + expm(A * (res.t[after][7] - t1))
                               @ (np.array([0.0, P0]) - x_ss), atol=1e-14)
    # integrator rtol 1e-8 / atol 1e-10 on states of size 1e-2..1: 1e-8 absolute is ample
    np.testing.assert_allclose(res.dw[after, 0], x[:, 0], atol=1e-8)
    np.testing.assert_allclose(res.P_m[after, 0], x[:, 1], atol=1e-8)
    np.testing.assert_allclose(res.f_hz, 60.0 * (1 + res.dw), atol=0)


@pytest.mark.parametrize("dP,P_min,P_max", [(0.15, 0.0, 0.7), (-0.15, 0.55, 5.0)], ids=["P_max", "P_min"])
def test_single_machine_valve_limit_analytic(dP, P_min, P_max):
    """Issue 27 item 2: the governor's valve limit, closed form.  Until P_m reaches its limit, (19)-(20)
    are the linear ODE of the test above (x(t) = x_ss + expm(A t)(x0 - x_ss)); the limit is reached at
    the first root t_s of P_m(t) = limit (brentq); from then on P_m = limit, since (20)'s input keeps
    pushing outward (checked below), and (19) alone is M dw/dt = limit - P_load - D dw:
    dw(t) = dw_inf + (dw(t_s) - dw_inf) exp(-D (t - t_s) / M), dw_inf = (limit - P_load) / D.
    Without the limit (the test above) P_m would settle at P0 - inv_R dw_ss beyond it."""
    from scipy.optimize import brentq

    M, D, tau, inv_R, P0, t1 = 8.0, 2.0, 0.5, 20.0, 0.6, 1.0
    limit = P_max if dP > 0 else P_min
    net, mach = single_machine(M, D, tau, inv_R, P_max=P_max, P_min=P_min)
    init = initialize(net, mach, [P0], [0.2], [P0], [1.0], "G")
    loads = LoadProfile([P0], [0.2], [(t1, [P0 + dP], [0.2])])
    res = simulate(net, mach, loads, init, "primary", t_end=20.0, max_step=0.05)
    A = np.array([[-D / M, 1 / M], [-inv_R / tau, -1 / tau]])
    dw_ss = -dP / (D + inv_R)
    x_ss = np.array([dw_ss, P0 - inv_R * dw_ss])
    assert abs(x_ss[1] - P0) > abs(limit - P0)  # the unlimited governor would pass the limit
    x0 = np.array([0.0, P0])
    lin = lambda s: x_ss + expm(A * s) @ (x0 - x_ss)  # noqa: E731
    grid = np.linspace(0.0, 10.0, 10_001)
    first = next(i for i, s in enumerate(grid) if (lin(s)[1] - limit) * np.sign(dP) >= 0)
    t_s = brentq(lambda s: lin(s)[1] - limit, grid[first - 1], grid[first], xtol=1e-13)
    dw_s, dw_inf = lin(t_s)[0], (limit - P0 - dP) / D
    rel = res.t - t1
    before = (rel > 1e-12) & (rel < t_s - 1e-3)
    after = rel > t_s + 1e-3
    exact_before = np.array([lin(s) for s in rel[before]])
    exact_dw_after = dw_inf + (dw_s - dw_inf) * np.exp(-D * (rel[after] - t_s) / M)
    # rtol 1e-8 / atol 1e-10 on states of size 1e-2..1; the limit is located by the step control
    # (P_m passes it by ~rtol): 1e-7 absolute
    np.testing.assert_allclose(res.dw[before, 0], exact_before[:, 0], atol=1e-7)
    np.testing.assert_allclose(res.P_m[before, 0], exact_before[:, 1], atol=1e-7)
    np.testing.assert_allclose(res.dw[after, 0], exact_dw_after, atol=1e-7)
    np.testing.assert_allclose(res.P_m[after, 0], limit, atol=1e-7)
    # (20)'s input pushes outward all along the saturated stretch: P_r - limit - inv_R dw has dP's sign
    assert np.all(np.sign(dP) * (P0 - limit - inv_R * res.dw[after, 0]) > 0)


def test_tolerance_convergence():
    net, mach, PL, QL, init = three_bus()
    loads = step_loads(PL, QL)
    loose = simulate(net, mach, loads, init, "primary", t_end=5.0, rtol=1e-6, atol=1e-9)
    tight = simulate(net, mach, loads, init, "primary", t_end=5.0, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(loose.t, tight.t)          # same output grid
    assert np.max(np.abs(loose.dw - tight.dw)) < 1e-6        # asked: < 1e-6 pu
    assert np.min(tight.dw) < -1e-3                          # the step really moves frequency


# ---------------------------------------------------------------------------------------------
# AGC
# ---------------------------------------------------------------------------------------------
def test_agc_continuous_two_machines():
    net, mach, PL, QL, init = three_bus()
    alpha = np.array([0.25, 0.75])
    agc = AGCSettings(alpha=alpha, K_I=1.0)
    res = simulate(net, mach, step_loads(PL, QL), init, "agc", agc=agc, t_end=40.0,
                   max_step=0.05)
    # slowest AGC pole ~ K_I * beta/(D + 1/R) = 1 /s  ->  e^-39 after 39 s: |dw| < 1e-6
    assert np.max(np.abs(res.dw[-1])) < 1e-6
    inc = res.P_r[-1] - init.P_r0
    np.testing.assert_allclose(inc / inc.sum(), alpha, atol=1e-9)   # by P_r = P_r0 + alpha z
    assert inc.sum() == pytest.approx(res.z[-1], abs=1e-12)
    # steady state: P_m = P_r, and generation = new load + losses of the final flow
    np.testing.assert_allclose(res.P_m[-1], res.P_r[-1], atol=1e-6)
    V = res.V[-1] * np.exp(1j * res.theta[-1])
    S_f, S_t = line_flows(net, V)
    assert res.P_e[-1].sum() == pytest.approx(1.3 * PL.sum() + (S_f + S_t).real.sum(), abs=1e-9)


def test_agc_sampled_single_machine():
    M, D, tau, inv_R, P0, dP, Ts, KI = 8.0, 2.0, 0.5, 20.0, 0.6, 0.15, 1.0, 0.3
    net, mach = single_machine(M, D, tau, inv_R)
    init = initialize(net, mach, [P0], [0.2], [P0], [1.0], "G")
    loads = LoadProfile([P0], [0.2], [(0.5, [P0 + dP], [0.2])])
    agc = AGCSettings(alpha=[1.0], K_I=KI, T_sample=Ts)
    res = simulate(net, mach, loads, init, "agc", agc=agc, t_end=60.0, max_step=0.05)
    # loop gain per sample ~ K_I*T_s = 0.3 (plant dc gain 1/(D+1/R) times beta): error shrinks
    # ~0.7 per sample -> 0.7^59 ~ 1e-9 relative after 59 samples
    assert abs(res.dw[-1, 0]) < 1e-6
    assert res.P_r[-1, 0] == pytest.approx(P0 + dP, abs=1e-6)   # takes the whole step
    beta = D + inv_R                                            # default bias
    for tk in (1.0, 2.0, 5.0):
        k = np.flatnonzero(np.abs(res.t - tk) < 1e-12)
        assert k.size == 2                                      # left and right of the sample
        jump = res.P_r[k[1], 0] - res.P_r[k[0], 0]
        assert jump == pytest.approx(-KI * beta * res.dw_coi[k[1]] * Ts, rel=1e-9, abs=1e-15)
        held = (res.t > tk + 1e-9) & (res.t < tk + Ts - 1e-9)    # held between samples
        assert np.ptp(res.P_r[held, 0]) == 0.0


def test_agc_saturation_stops_integrator():
    M, D, tau, inv_R, P0, dP = 8.0, 2.0, 0.5, 20.0, 0.6, 0.15
    P_max = P0 + 0.5 * dP
    net, mach = single_machine(M, D, tau, inv_R, P_max=P_max)
    init = initialize(net, mach, [P0], [0.2], [P0], [1.0], "G")
    loads = LoadProfile([P0], [0.2], [(0.5, [P0 + dP], [0.2])])
    # 60 s: with P_m at its valve limit only the damping restores, time constant M / D = 4 s
    res = simulate(net, mach, loads, init, "agc", agc=AGCSettings([1.0], K_I=1.0), t_end=60.0,
                   max_step=0.05)
    assert res.P_r.max() <= P_max + 1e-15                      # clipped
    assert res.P_r[-1, 0] == pytest.approx(P_max, abs=1e-12)
    z_hi = (P_max - P0) / 1.0                                  # (P_max - P_r0)/alpha
    assert z_hi <= res.z[-1] <= z_hi * (1 + 1e-3)              # stops at the limit (1 step)
    late = res.t > 20.0
    assert np.ptp(res.z[late]) == 0.0                          # no further winding
    # (exp(-59.5 / 4) = 3e-7 of the transient left at 60 s)
    # steady state with P_r = P_max: the governor would raise P_m beyond P_max (P_r - inv_R dw > P_max),
    # so the valve holds P_m = P_max (issue 27 item 2) and the load's damping alone carries the rest
    # of the step: 0 = P_max - (P0 + dP) - D dw_ss
    dw_ss = -(dP - (P_max - P0)) / D
    assert res.dw[-1, 0] == pytest.approx(dw_ss, rel=1e-4)
    assert res.P_m[-1, 0] == pytest.approx(P_max, abs=1e-7)


def test_agc_one_unit_saturated_other_takes_rest():
    net, mach, PL, QL, init = three_bus()
    mach.P_max[0] = init.P_r0[0] + 0.05          # G1 may rise by 0.05 pu only
    agc = AGCSettings(alpha=[0.5, 0.5], K_I=1.0)
    res = simulate(net, mach, step_loads(PL, QL), init, "agc", agc=agc, t_end=30.0,
                   max_step=0.05)
    assert res.P_r[-1, 0] == pytest.approx(mach.P_max[0], abs=1e-12)
    assert np.max(np.abs(res.dw[-1])) < 1e-6     # G2 has headroom, so z keeps integrating


# ---------------------------------------------------------------------------------------------
# dynopf mode, output grid, failure
# ---------------------------------------------------------------------------------------------
def test_dynopf_follows_schedule_and_on_grid():
    net, mach, PL, QL, init = three_bus()
    times = np.array([0.0, 2.5, 5.0])
    P_r = np.array(init.P_r0) + np.array([[0.0, 0.0], [0.2, 0.19], [0.25, 0.14]])
    sched = SetpointSchedule(times, P_r)
    res = simulate(net, mach, step_loads(PL, QL, t=0.0), init, "dynopf", setpoints=sched,
                   t_end=7.5)
    for k, (a, b) in enumerate([(0, 2.5), (2.5, 5.0), (5.0, 7.5)]):
        on = (res.t > a + 1e-9) & (res.t < b - 1e-9)
        assert np.all(res.P_r[on] == P_r[k])                  # exactly the schedule
    fast = np.arange(150) * 0.05                              # LP fast grid 0, 0.05, ..., 7.45
    g = res.on_grid(fast)
    assert g.dw.shape == (150, 2) and g.V.shape == (150, 3)
    np.testing.assert_array_equal(g.P_r[fast == 2.5][0], P_r[1])   # right value at a boundary
    np.testing.assert_array_equal(g.P_r[np.isclose(fast, 5.0)][0], P_r[2])
    i = np.flatnonzero(np.isclose(res.t, 1.0))                 # grid point: the stored sample
    assert res.on_grid([1.0]).dw[0] == pytest.approx(res.dw[i[0]], abs=0)
    # between samples: linear interpolation
    mid = res.on_grid([1.005]).P_m[0]
    np.testing.assert_allclose(mid, 0.5 * (res.P_m[i[0]] + res.P_m[i[0] + 1]), atol=1e-15)
    assert res.rhs_evals > 0 and res.wall_time > 0
    with pytest.raises(ValueError):
        res.on_grid([8.0])


def test_primary_mode_uses_first_schedule_row():
    net, mach, PL, QL, init = three_bus()
    sched = SetpointSchedule([0.0, 1.0], [init.P_r0, init.P_r0 + 0.1])
    res = simulate(net, mach, LoadProfile(PL, QL), init, "primary", setpoints=sched, t_end=2.0)
    assert np.all(res.P_r == init.P_r0)                       # constant = row 0
    assert np.max(np.abs(res.dw)) < 1e-9


def test_voltage_collapse_raises_simulation_error():
    net = two_bus(x=0.25)
    mach = SimMachines(["G"], [0], [0.2], [5.0], [1.0], [0.1], [20.0], [0.0], [50.0])
    PL, QL = np.array([0.0, 0.5]), np.array([0.0, 0.1])
    init = initialize(net, mach, PL, QL, [0.5], [1.0], "G")
    # transfer limit behind X_g + x = 0.45 pu is ~1/(2*0.45) ~ 1.1 pu: 20 pu cannot be served
    loads = LoadProfile(PL, QL, [(0.2, np.array([0.0, 20.0]), QL)])
    with pytest.raises(SimulationError, match="network solve did not converge"):
        simulate(net, mach, loads, init, "primary", t_end=1.0)


def test_input_checks():
    net, mach, PL, QL, init = three_bus()
    with pytest.raises(ValueError, match="mode"):
        simulate(net, mach, LoadProfile(PL, QL), init, "bogus")
    with pytest.raises(ValueError, match="SetpointSchedule"):
        simulate(net, mach, LoadProfile(PL, QL), init, "dynopf")
    with pytest.raises(ValueError, match="AGCSettings"):
        simulate(net, mach, LoadProfile(PL, QL), init, "agc")
    with pytest.raises(ValueError):
        AGCSettings(alpha=[0.5, 0.6], K_I=1.0)                # sum must be 1


def test_load_profile_and_schedule_semantics():
    lp = LoadProfile([1.0], [0.0], [(2.0, [3.0], [0.0]), (1.0, [2.0], [0.0])])   # unsorted in
    assert [lp.at(t)[0][0] for t in (0.0, 0.999, 1.0, 1.5, 2.0, 9.0)] == [1, 1, 2, 2, 3, 3]
    s = SetpointSchedule([0.0, 2.5], [[1.0], [2.0]])
    assert [s.at(t)[0] for t in (0.0, 2.4999, 2.5, 7.0)] == [1, 1, 2, 2]
