"""Tests of the batteries with fast frequency response in the simulator (mgdispatch.sim.storage).

The law (module docstring of :mod:`mgdispatch.sim.storage`)::

    tau_b dP_b/dt = P_b_r - K_b dw_coi - M_b d(dw_coi)/dt - P_b,   P_inj = clip(P_b, lo, hi),
    dSoC/dt = -(max(P_inj, 0) / eta_dis + min(P_inj, 0) * eta_ch) / E_max.

Every number is data of a tiny case built here or has its source next to it: the exact solution of
the linear copper-plate system (``scipy.linalg.expm``, an independent computation), textbook limits
derived in the docstrings, an independent quadrature of the delivered power, or ANDES (optional).
"""
import logging
import warnings
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import cumulative_trapezoid
from scipy.linalg import expm

from mgdispatch.sim import (AGCSettings, LoadProfile, SimMachines, SimNetwork, SimStorage,
                            StorageSchedule, initialize, simulate)
from mgdispatch.sim import from_case as simdata
from mgdispatch.sim.simulate import _SERIES
from test_simulate_trips import three_machines  # the meshed 3-bus case (G1 slack at A), a load at every bus
from conftest import ROOT

F_NOM = 60.0
TINY = ROOT / "data_xlsx" / "tiny2.xlsx"

# ---------------------------------------------------------------------------------------------
# the single machine on a copper plate (as tests/sim/test_simulate_trips.py) with one battery at its bus
# ---------------------------------------------------------------------------------------------
M, D, TAU, INV_R, X_G = 8.0, 2.0, 0.5, 20.0, 0.25   # system base
P0, Q0, DP, T_STEP = 0.6, 0.2, 0.15, 1.0           # load, its step at T_STEP [pu, s]


def battery(bus=0, P_dis_max=1.0, P_ch_max=1.0, E_max=1e4, SoC_min=0.1, SoC_max=0.9, SoC_0=0.5,
            eta_ch=0.95, eta_dis=0.9, tau_b=0.05, K_b=10.0, M_b=4.0, ids=("B",)):
    return SimStorage(list(ids), [bus], [P_dis_max], [P_ch_max], [E_max], [SoC_min], [SoC_max],
                      [SoC_0], [eta_ch], [eta_dis], [tau_b], [K_b], [M_b])


def copper_plate(st, sched=None, load_events=((T_STEP, P0 + DP),), t_end=10.0, **kw):
    """One bus, no lines, the machine and the battery at it: ``P_e = P_load - P_inj`` exactly, so
    the system is linear in ``(dw, P_m, P_b)`` while the battery is within its limits.  The
    machine's set-point is ``P_r = P0 - P_b(0)`` (the equilibrium with the battery's t0 injection,
    ``initialize(..., P_inj0=...)``)."""
    net = SimNetwork(["1"], [], [], [], [], [])
    mach = SimMachines(["G"], [0], [X_G], [M], [D], [TAU], [INV_R], [0.0], [5.0])
    Pb0 = 0.0 if sched is None else float(st.injection(sched.P_b_r[0], st.SoC_0)[0])
    init = initialize(net, mach, [P0], [Q0], [P0 - Pb0], [1.0], "G", P_inj0=[Pb0])
    loads = LoadProfile([P0], [Q0], [(t, [p], [Q0]) for t, p in load_events])
    res = simulate(net, mach, loads, init, "primary", t_end=t_end, storage=st,
                   storage_setpoints=sched, **kw)
    return res, init


def linear_system(K_b, M_b, tau_b):
    """``x' = A x + c(P_L, P_b_r)`` for ``x = (dw, P_m, P_b)`` on the copper plate, from Eq. (19)
    with ``P_e = P_L - P_b``, Eq. (20) with ``P_r`` held and the battery law with
    ``d(dw)/dt`` substituted from Eq. (19) (single machine: ``dw_coi = dw``)::

        dw'  = (P_m - P_L + P_b - D dw) / M
        P_m' = (P_r - P_m - inv_R dw) / tau
        P_b' = (P_b_r - K_b dw - M_b dw' - P_b) / tau_b"""
    A = np.zeros((3, 3))
    A[0] = [-D / M, 1 / M, 1 / M]
    A[1] = [-INV_R / TAU, -1 / TAU, 0.0]
    A[2] = -M_b / tau_b * A[0] + np.array([-K_b / tau_b, 0.0, -1 / tau_b])

    def c(P_L, P_r, P_b_r):
        return np.array([-P_L / M, P_r / TAU, P_b_r / tau_b + M_b / tau_b * P_L / M])

    return A, c


def linear_solution(ts, K_b, M_b, tau_b, P_r, P_b_r_steps, load_steps=((T_STEP, P0 + DP),)):
    """The exact solution ``x(t)`` (rows of ``ts``) and ``x'(t)``, piecewise with the matrix
    exponential of the augmented system ``[[A, c], [0, 0]]``; inputs ``P_b_r_steps`` =
    ``((0, v0), (t1, v1), ...)`` and ``load_steps`` (right-continuous, like the simulator)."""
    A, c = linear_system(K_b, M_b, tau_b)
    events = sorted([(t, "L", v) for t, v in load_steps] + [(t, "B", v) for t, v in P_b_r_steps[1:]])
    P_L, P_b_r = P0, P_b_r_steps[0][1]

    def aug():
        B = np.zeros((4, 4))
        B[:3, :3], B[:3, 3] = A, c(P_L, P_r, P_b_r)
        return B

    x, now = np.array([0.0, P_r, P_b_r, 1.0]), 0.0
    out, der = np.zeros((len(ts), 3)), np.zeros((len(ts), 3))
    for k in np.argsort(ts, kind="stable"):
        while events and events[0][0] <= ts[k]:
            te, kind, v = events.pop(0)
            x, now = expm(aug() * (te - now)) @ x, te
            P_L, P_b_r = (v, P_b_r) if kind == "L" else (P_L, v)
        x, now = expm(aug() * (ts[k] - now)) @ x, ts[k]
        out[k], der[k] = x[:3], A @ x[:3] + c(P_L, P_r, P_b_r)
    return out, der





# ---------------------------------------------------------------------------------------------
# 1. without storage nothing changes
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["primary", "agc"])
def test_no_storage_is_bit_identical(mode):
    """``storage=None`` (and a SimStorage of no battery) is the call without the keywords, array
    for array, with a trip and under AGC; the battery series are empty (n_t x 0), also after
    ``on_grid``.  (During development the same runs were also compared with the simulator before
    storage was added: bit-identical.)"""
    net, mach, PL, QL, init = three_machines()
    loads = LoadProfile(PL, QL, [(0.5, 1.2 * PL, 1.2 * QL)])
    kw = dict(t_end=3.0, trips=[(2.0, "G3")], agc=AGCSettings(alpha=[0.5, 0.3, 0.2], K_I=1.0))
    base = simulate(net, mach, loads, init, mode, **kw)
    none = simulate(net, mach, loads, init, mode, storage=None, storage_setpoints=None, **kw)
    empty = SimStorage([], [], [], [], [], [], [], [], [], [], [], [], [])
    zero_n = simulate(net, mach, loads, init, mode, storage=empty, **kw)
    for other in (none, zero_n):
        for name in ("t",) + _SERIES:
            assert np.array_equal(getattr(base, name), getattr(other, name), equal_nan=True), name
    assert base.storage_ids == [] and base.P_b.shape == base.SoC.shape == (base.t.size, 0)
    g = base.on_grid([0.25, 2.0])
    assert g.P_b.shape == g.P_b_r.shape == g.SoC.shape == (2, 0) and g.storage_ids == []


def test_inert_battery_changes_nothing_but_the_step_sizes():
    """A battery with K_b = M_b = 0, set-point 0 and P_dis_max = P_ch_max = 0 injects exactly 0
    and keeps SoC_0 exactly; the machines' trajectories equal the run without it to the
    integrator's step control only: ``solve_ivp``'s error norm is an RMS over all components, so
    the two extra components (with zero error) shrink it by sqrt(9/11) and the steps differ
    slightly.  Seen: 3.4e-13 pu of dw, 1.0e-11 rad of delta, 2.2e-11 pu of P_e; asserted 1e-11 on
    dw and 1e-10 on the rest (far below the integration error itself, ~1e-10 pu at rtol 1e-8)."""
    net, mach, PL, QL, init = three_machines()
    loads = LoadProfile(PL, QL, [(0.5, 1.2 * PL, 1.2 * QL)])
    st = SimStorage(["Z"], [2], [0.0], [0.0], [10.0], [0.1], [0.9], [0.5], [0.95], [0.95], [0.05],
                    [0.0], [0.0])
    kw = dict(t_end=3.0, trips=[(2.0, "G3")])
    a = simulate(net, mach, loads, init, "primary", **kw)
    b = simulate(net, mach, loads, init, "primary", storage=st, **kw)
    assert np.array_equal(a.t, b.t) and b.storage_ids == ["Z"]
    assert np.all(b.P_b == 0.0) and np.all(b.P_b_r == 0.0) and np.all(b.SoC == 0.5)
    np.testing.assert_allclose(b.dw, a.dw, rtol=0, atol=1e-11)
    np.testing.assert_allclose(b.dw_coi, a.dw_coi, rtol=0, atol=1e-11)
    for name in ("P_m", "P_e", "Q_e", "delta", "V", "theta"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=1e-10,
                                   err_msg=name)


# ---------------------------------------------------------------------------------------------
# 2. closed forms on the copper plate
# ---------------------------------------------------------------------------------------------
def test_copper_plate_matches_the_exact_linear_solution():
    """Battery (K_b 10, M_b 4, tau_b 0.05 s) with set-point steps 0.05 -> -0.1 -> 0 pu at 3 s and
    6 s (restart instants, like the generators') and the load step at 1 s: dw, P_m and the
    delivered P_b equal the exact solution of the linear ODE (expm, :func:`linear_solution`) on
    the 10 ms grid.  RK45 at rtol 1e-8 / atol 1e-10 keeps them to ~1e-10; seen 1.7e-12 pu (dw),
    2.8e-12 pu (P_m), 3.9e-10 pu (P_b); asserted 1e-8.  Before the load step the start is an
    equilibrium with the battery's t0 injection (dw = 0 to 1e-12 pu: the network solve's
    tolerance)."""
    K_b, M_b, tau_b = 10.0, 4.0, 0.05
    steps = ((0.0, 0.05), (3.0, -0.1), (6.0, 0.0))
    sched = StorageSchedule([t for t, _ in steps], [[v] for _, v in steps])
    res, init = copper_plate(battery(K_b=K_b, M_b=M_b, tau_b=tau_b), sched)
    assert [3.0, 6.0] == [t for t in res.restart_times if t in (3.0, 6.0)]
    assert init.P_r0[0] == pytest.approx(P0 - 0.05, abs=1e-12)
    grid = np.arange(0, 1001) * 0.01
    g = res.on_grid(grid)
    x, _ = linear_solution(grid, K_b, M_b, tau_b, P0 - 0.05, steps)
    assert np.max(np.abs(g.dw[grid < T_STEP])) < 1e-12
    for name, col in (("dw", 0), ("P_m", 1), ("P_b", 2)):
        err = np.max(np.abs(getattr(g, name)[:, 0] - x[:, col]))
        print(f"{name}: max |sim - expm| = {err:.2e}")
        assert err < 1e-8, name
    np.testing.assert_array_equal(g.P_b_r[:, 0], np.select([grid >= 6, grid >= 3], [0.0, -0.1], 0.05))


def test_steady_state_with_droop():
    """Governor set-point held, droop battery at set-point 0: at rest ``dw' = 0``, ``P_m = P_r -
    inv_R dw``, ``P_b = -K_b dw``, so ``0 = -dP - (D + inv_R + K_b) dw`` and
    ``dw_ss = -dP / (D + 1/R + K_b)`` (the virtual inertia does not enter).  The slowest mode
    decays at 1.54 1/s (eigenvalues of :func:`linear_system`), so after 15 s the transient is
    ~e^-23 of the step's effect; seen 9e-14 pu (dw), 2e-12 (P_b), 8e-12 (P_m), asserted 1e-6."""
    K_b = 10.0
    res, _ = copper_plate(battery(K_b=K_b, M_b=4.0), t_end=16.0)
    dw_ss = -DP / (D + INV_R + K_b)
    assert abs(res.dw[-1, 0] - dw_ss) < 1e-6
    assert abs(res.P_b[-1, 0] - (-K_b * dw_ss)) < 1e-6
    assert abs(res.P_m[-1, 0] - (P0 - INV_R * dw_ss)) < 1e-6


def test_initial_rocof_with_virtual_inertia():
    """RoCoF ``dw' = (P_m - P_e - D dw) / M`` (Eq. (19), from the outputs) after the load step,
    tau_b = 1e-3 s, K_b = 5, M_b = 4.

    Exact for the model: at the step's right row ``dw' = -dP/M`` because P_b is a state and
    cannot jump (to 1e-9: P_e from the network solve); at every instant the RoCoF equals the
    expm solution's derivative (seen 3.5e-10 relative, asserted 1e-8).

    The textbook limit ``-dP/(M + M_b)`` holds only as tau_b -> 0 and right after the step: the
    fast mode (eigenvalue -(1 + M_b/M)/tau_b = -1500 1/s) has died out by t_e + 10 tau_b
    (e^-15), and substituting the quasi-steady ``P_b = -K_b dw - M_b dw'`` into Eq. (19) gives
    ``(M + M_b) dw' = -dP - (D + K_b) dw + (P_m - P_r)``, whose drift terms are 0.6 % of dP
    10 ms after the step.  So: within 1 % of -dP/(M + M_b) (seen 0.60 %), and within 1e-3 of the
    corrected quasi-steady slope (seen 2.1e-4: the neglected lag, O(tau_b K_b / (M + M_b)))."""
    K_b, M_b, tau_b = 5.0, 4.0, 1e-3
    s = T_STEP + 10 * tau_b
    res, init = copper_plate(battery(K_b=K_b, M_b=M_b, tau_b=tau_b), t_end=2.0,
                             output_times=[s])
    rocof = (res.P_m[:, 0] - res.P_e[:, 0] - D * res.dw[:, 0]) / M
    at_step = np.flatnonzero(np.abs(res.t - T_STEP) < 1e-12)
    assert abs(rocof[at_step[0]]) < 1e-9 and abs(rocof[at_step[1]] - (-DP / M)) < 1e-9
    k = int(np.flatnonzero(np.abs(res.t - s) < 1e-12)[0])
    _, der = linear_solution(np.array([s]), K_b, M_b, tau_b, P0, ((0.0, 0.0),))
    assert abs(rocof[k] / der[0, 0] - 1) < 1e-8
    textbook = -DP / (M + M_b)
    print(f"RoCoF at t_e + 10 tau_b: {rocof[k]:.6f} pu/s, -dP/(M + M_b) = {textbook:.6f}, "
          f"off by {abs(rocof[k] / textbook - 1):.2%}")
    assert abs(rocof[k] / textbook - 1) < 0.01
    qs = (-DP - (D + K_b) * res.dw[k, 0] + (res.P_m[k, 0] - init.P_r0[0])) / (M + M_b)
    assert abs(rocof[k] / qs - 1) < 1e-3


# ---------------------------------------------------------------------------------------------
# 3. state of charge and limits
# ---------------------------------------------------------------------------------------------
def test_soc_is_the_integral_of_the_delivered_power():
    """Set-points 0.1 / -0.15 / 0.05 / 0 pu (discharge, charge, discharge, idle) with droop and
    the load step, E_max = 20 pu s: SoC(t) = SoC_0 - int (max(P,0)/eta_dis + min(P,0) eta_ch) / E_max
    by the trapezoid rule on the 1 ms output grid of the delivered P_b.  The rule's error is
    ~h^2/12 |P''| T / E_max ~ 1e-8 here (P'' <= ~40 pu/s^2 after a set-point step); seen 2.0e-8,
    asserted 1e-6.  SoC stays in [SoC_min, SoC_max] (no limit is reached)."""
    st = battery(E_max=20.0)
    sched = StorageSchedule([0.0, 2.0, 4.0, 7.0], [[0.1], [-0.15], [0.05], [0.0]])
    res, _ = copper_plate(st, sched, output_dt=1e-3)
    P = res.P_b[:, 0]
    rate = np.maximum(P, 0) / st.eta_dis[0] + np.minimum(P, 0) * st.eta_ch[0]
    soc = st.SoC_0[0] - cumulative_trapezoid(rate, res.t, initial=0.0) / st.E_max[0]
    err = np.max(np.abs(soc - res.SoC[:, 0]))
    print(f"SoC vs trapezoid: {err:.2e}; SoC in [{res.SoC.min():.4f}, {res.SoC.max():.4f}]")
    assert err < 1e-6
    assert np.all((res.SoC >= st.SoC_min[0]) & (res.SoC <= st.SoC_max[0]))
    assert res.SoC[-1, 0] < st.SoC_0[0] - 1e-3          # a net discharge happened


@pytest.mark.parametrize("direction", ["empty", "full"])
def test_an_empty_battery_stops_discharging_a_full_one_charging(direction):
    """Set-point +0.2 pu (discharge) from SoC_0 = 0.5 with E_max = 2 pu s would reach SoC_min = 0.1
    after 0.4 * 2 * eta_dis / 0.2 = 3.6 s, sooner as the droop adds to the discharge after the
    load step (seen 3.05 s); a set-point -0.2 would reach SoC_max = 0.9 after
    0.4 * 2 / (0.2 eta_ch) = 4.2 s, later as the droop lessens the charge (seen 5.29 s).  From
    then on the delivered injection has no component in that direction (P_b <= 0 once empty,
    >= 0 once full: here exactly 0) and SoC stays at the limit (seen within 3.1e-8 / 5.3e-9,
    asserted 1e-6).  The limit is a discontinuity of the right-hand side located by the step
    control only (no event function): SoC passes it by at most 1e-7 (seen 3.1e-8, 5.3e-9)."""
    sign = 1.0 if direction == "empty" else -1.0
    st = battery(E_max=2.0)
    sched = StorageSchedule([0.0], [[0.2 * sign]])
    res, _ = copper_plate(st, sched, t_end=10.0, dense=True)
    S, P = res.SoC[:, 0], res.P_b[:, 0]
    limit = st.SoC_min[0] if sign > 0 else st.SoC_max[0]
    hit = int(np.argmax(sign * (S - limit) <= 1e-6))
    assert 0 < hit and res.t[hit] < 6.0
    print(f"{direction}: limit reached at {res.t[hit]:.2f} s, passed by "
          f"{np.max(sign * (limit - S)):.1e}")
    assert np.all(sign * (S - limit) >= -1e-7)
    assert np.all(np.abs(S[hit:] - limit) < 1e-6)
    assert np.all(sign * P[hit:] <= 0.0)
    assert np.all(sign * P[:hit] > 0.1)                    # it was delivering before
    # anti-windup: the frequency now pushes the state P_b further out, so it is held where it was
    # when the limit fell to 0 (dense output after the hit; seen exactly constant, at 0.246 pu
    # empty and -0.153 pu full)
    after = np.concatenate([sol(np.linspace(max(a, res.t[hit] + 0.05), b, 50))[3]
                            for a, b, sol in res.dense if b > res.t[hit] + 0.05])
    assert np.ptp(after) < 1e-6 and np.all(sign * after > 0.1)


def test_power_saturation_and_anti_windup():
    """Set-point 0.2 pu, P_dis_max 0.25, strong droop K_b = 50 and the load step: the droop asks
    for 0.2 + 50 |dw| > 0.25, so the delivered P_b saturates at exactly 0.25 (the clip) and the
    frequency settles where the saturated battery no longer helps:
    ``dw_ss = (P_r + P_dis_max - P_L) / (D + inv_R)`` (Eqs. (19)-(20) at rest; seen 6.9e-8 at
    8.99 s, 8 s after the step: the machine's own decay, 1.125 1/s; asserted 1e-6).
    Anti-windup: the state P_b stays at the limit (on the dense output at most 1e-6 above it,
    seen 3.3e-8) instead of integrating on to 0.2 + 50 |dw_ss| = 0.43, so once the load steps
    back at 9 s the battery leaves the limit within 0.5 s (seen 0.20 s)."""
    st = battery(P_dis_max=0.25, K_b=50.0, M_b=0.0, E_max=100.0)
    sched = StorageSchedule([0.0], [[0.2]])
    res, init = copper_plate(st, sched, load_events=((T_STEP, P0 + DP), (9.0, P0)), t_end=12.0,
                             dense=True, output_times=[8.99])
    P = res.P_b[:, 0]
    assert P.max() == 0.25 and np.sum(P == 0.25) > 100
    k = int(np.flatnonzero(np.abs(res.t - 8.99) < 1e-12)[0])
    dw_ss = (init.P_r0[0] + 0.25 - (P0 + DP)) / (D + INV_R)
    assert abs(res.dw[k, 0] - dw_ss) < 1e-6
    assert 0.2 - 50.0 * dw_ss > 0.4                        # the unclipped demand
    states = np.concatenate([sol(np.linspace(a, b, 200))[3] for a, b, sol in res.dense])
    assert states.max() - 0.25 < 1e-6
    left = res.t[(res.t > 9.0) & (P < 0.25)]
    assert left.size and left[0] < 9.5


def test_storage_input_checks():
    """SimStorage validates shapes and ranges naming the battery; the schedule must fit."""
    with pytest.raises(ValueError, match="battery 'B': tau_b"):
        battery(tau_b=0.0)
    with pytest.raises(ValueError, match="battery 'B': SoC_0"):
        battery(SoC_0=0.95)
    with pytest.raises(ValueError, match="battery 'B': eta_ch"):
        battery(eta_ch=1.2)
    with pytest.raises(ValueError, match="expected 1 entries"):
        SimStorage(["B"], [0], [1.0, 2.0], [1.0], [1.0], [0.1], [0.9], [0.5], [1], [1], [0.1],
                   [0], [0])
    with pytest.raises(ValueError, match="start at 0"):
        StorageSchedule([1.0], [[0.0]])
    with pytest.raises(ValueError, match="2 columns"):
        copper_plate(SimStorage(["a", "b"], [0, 0], [1, 1], [1, 1], [9, 9], [0, 0], [1, 1],
                                [.5, .5], [1, 1], [1, 1], [.1, .1], [0, 0], [0, 0]),
                     StorageSchedule([0.0], [[0.0]]), t_end=0.1)
    with pytest.raises(ValueError, match="out of range"):
        copper_plate(battery(bus=3), t_end=0.1)
    np.testing.assert_array_equal(StorageSchedule([0, 2], [[1.0], [2.0]]).at(2.0), [2.0])


# ---------------------------------------------------------------------------------------------
# 4. a multi-machine workbook case with a battery and a trip
# ---------------------------------------------------------------------------------------------
BESS = dict(storage="BESS", bus="2", P_dis_max=3.0, P_ch_max=2.0, E_max=0.5, SoC_min=0.1,
            SoC_max=0.9, SoC_0=0.6, eta_ch=0.95, eta_dis=0.9, tau_b=0.05, K_b=10.0, M_b=2.0)


@pytest.fixture(scope="module")
def tiny2_bess():
    """The bundled tiny2 workbook (2 buses, generators 2 and 3, load 10 MW at bus 2 x1.4 at
    2.5 s, S_base 10 MVA) plus the battery ``BESS`` at bus 2 and an out-of-service one."""
    from mgdispatch.data.records import case_from_records, records_of
    from mgdispatch.data.validate import read_case

    rec = records_of(read_case(TINY))
    rec["storage"] = [BESS, dict(BESS, storage="OFF", bus="1", in_service="no")]
    return case_from_records(rec)


def fake_results(case, P_e, storage_P_b=None):
    """A results object as from the LP (``gen`` and ``bus`` tables indexed by (id, t)); with a
    ``storage`` table when ``storage_P_b`` is given, without the attribute otherwise."""
    ts = [0.0, 0.05]
    gen = pd.DataFrame({"P_e": [p for p in P_e for _ in ts]},
                       index=pd.MultiIndex.from_product([list(case.generators.index), ts],
                                                        names=["gen", "t"]))
    bus = pd.DataFrame({"dV": 0.0}, index=pd.MultiIndex.from_product(
        [list(case.buses.index), ts], names=["bus", "t"]))
    out = SimpleNamespace(gen=gen, bus=bus)
    if storage_P_b is not None:
        out.storage = pd.DataFrame(
            {"P_b": storage_P_b, "P_dis": max(storage_P_b, 0), "P_ch": max(-storage_P_b, 0),
             "SoC": 0.6, "P_b_r": storage_P_b},
            index=pd.MultiIndex.from_product([["BESS"], ts], names=["storage", "t"]))
    return out


def test_from_case_storage_schedule_and_initial_state(tiny2_bess):
    """``from_case.storage``: in-service rows only, MW / S_base, MWh * 3600 / S_base; the bus as a
    network index.  ``storage_schedule``: P_b_r at every interval start (every dt_S / dt_D = 50
    fast steps).  ``initial_state``: the battery's t0 P_b enters the t0 power flow (the
    generators then supply the load minus it: on this lossless line sum(P_e) = 1 - 0.1 pu to the
    power flow's 1e-10), and results without a storage table (no attribute) or with an empty
    one give the power flow without storage, as before."""
    case = tiny2_bess
    net = simdata.network(case)
    st = simdata.storage(case, net)
    assert st.ids == ["BESS"] and st.bus.tolist() == [net.bus_ids.index("2")]
    np.testing.assert_allclose([st.P_dis_max[0], st.P_ch_max[0], st.E_max[0]],
                               [0.3, 0.2, 0.5 * 3600 / 10.0], rtol=1e-15)
    assert (st.K_b[0], st.M_b[0], st.tau_b[0], st.SoC_0[0]) == (10.0, 2.0, 0.05, 0.6)
    from mgdispatch.data.validate import read_case
    assert simdata.storage(read_case(TINY)) is None

    ts = np.round(np.arange(0, 151) * 0.05, 10)            # T = 7.5 s on the 50 ms grid
    val = np.select([ts >= 5.0, ts >= 2.5], [-0.05, 0.2], 0.1)
    table = pd.DataFrame({"P_b": val, "P_dis": 0.0, "P_ch": 0.0, "SoC": 0.6, "P_b_r": val},
                         index=pd.MultiIndex.from_product([["BESS"], ts], names=["storage", "t"]))
    sched = simdata.storage_schedule(case, table)
    np.testing.assert_allclose(sched.times, [0.0, 2.5, 5.0, 7.5])
    np.testing.assert_allclose(sched.P_b_r[:, 0], [0.1, 0.2, -0.05, -0.05])
    with pytest.raises(ValueError, match="BESS"):
        simdata.storage_schedule(case, table.rename(index={"BESS": "other"}, level="storage"))

    P_e = [0.5, 0.4]
    with_bess = simdata.initial_state(case, fake_results(case, P_e, storage_P_b=0.1), net)
    plain = simdata.initial_state(case, fake_results(case, [0.55, 0.45]), net)
    empty = fake_results(case, [0.55, 0.45])
    empty.storage = table.iloc[:0]
    assert plain.P_inj0 is None and simdata.initial_state(case, empty, net).P_inj0 is None
    np.testing.assert_allclose(with_bess.P_inj0, [0.0, 0.1])
    assert with_bess.P_e.sum() == pytest.approx(1.0 - 0.1, abs=1e-9)
    assert plain.P_e.sum() == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_array_equal(with_bess.loads_P0, plain.loads_P0)   # the loads themselves


def test_tiny2_with_storage_and_a_trip(tiny2_bess):
    """tiny2 with the battery (set-point 0.1 pu, droop and virtual inertia), generator 3 tripped
    at 1 s, the workbook's load step at 2.5 s.  Before the trip the start is an equilibrium
    (|dw| < 1e-12).  After it the battery's measured frequency weighs only the machine online:
    along the dense output, ``dP_b/dt`` (central difference, h = 1e-5 s) equals the law with
    ``dw_coi = dw_2`` and ``d(dw_coi)/dt = (P_m - P_e - D dw)_2 / M_2`` (the online weights) to
    1e-5 pu/s (seen ~1e-8: the interpolant's derivative), while the law with both machines'
    weights (the tripped one's frozen speed) is off by more than 0.1 pu/s."""
    case = tiny2_bess
    net, mach = simdata.network(case), simdata.machines(case)
    st, prof = simdata.storage(case, net), simdata.load_profile(case)
    init = initialize(net, mach, prof.P0, prof.Q0, [0.5, 0.4], [1.0, 1.0], case.ref_gen,
                      P_inj0=st.bus_injection([0.1], net.n_bus))
    sched = StorageSchedule([0.0], [[0.1]])
    probe = [1.3, 1.8, 2.2, 3.0, 3.6]
    res = simulate(net, mach, prof, init, "primary", t_end=4.0, storage=st,
                   storage_setpoints=sched, trips=[(1.0, "3")], dense=True, output_times=probe)
    assert res.storage_ids == ["BESS"] and res.P_b.shape == (res.t.size, 1)
    assert np.max(np.abs(res.dw[res.t < 1.0])) < 1e-12
    assert np.max(np.abs(res.P_b[res.t < 1.0] - 0.1)) < 1e-12
    assert res.P_b[-1, 0] > 0.15 and res.SoC[-1, 0] < 0.6       # it helps, and drains

    g = mach.gen_ids.index("2")
    ng, h = mach.n_gen, 1e-5
    iP = 3 * ng                                                 # state order: delta, dw, P_m, P_b, SoC
    good, bad = [], []
    for s in probe:
        sol = next(sol for a, b, sol in res.dense if a < s < b)
        y = sol(s)
        dPb = (sol(s + h)[iP] - sol(s - h)[iP]) / (2 * h)
        k = int(np.flatnonzero(np.abs(res.t - s) < 1e-12)[0])
        dw = y[ng:2 * ng]
        ddw_on = (res.P_m[k, g] - res.P_e[k, g] - mach.D[g] * dw[g]) / mach.M[g]
        law_on = (0.1 - st.K_b[0] * dw[g] - st.M_b[0] * ddw_on - y[iP]) / st.tau_b[0]
        w_all = mach.M / mach.M.sum()                         # the tripped machine's dw frozen
        ddw_all = w_all[g] * ddw_on                           # its rate is 0 (frozen state)
        law_all = (0.1 - st.K_b[0] * (w_all @ dw) - st.M_b[0] * ddw_all - y[iP]) / st.tau_b[0]
        good.append(abs(dPb - law_on))
        bad.append(abs(dPb - law_all))
    print(f"law residual, online weights: {max(good):.1e} pu/s; all weights: {min(bad):.2f} pu/s")
    assert max(good) < 1e-5 and min(bad) > 0.1
    grid = res.on_grid([0.5, 1.0, 3.0])
    assert grid.storage_ids == ["BESS"] and grid.P_b.shape == grid.SoC.shape == (3, 1)
    assert abs(grid.P_b[0, 0] - 0.1) < 1e-12 and grid.P_b_r[2, 0] == 0.1


# ---------------------------------------------------------------------------------------------
# 5. ANDES (optional): REECA1E + REGCA1 (droop + virtual inertia) and ESD1 (droop, SoC)
# ---------------------------------------------------------------------------------------------
S_BASE, V_N, XD1 = 100.0, 110.0, 1e-5


def two_bus_with_battery(Pb0, dP):
    """Machine at bus 1, the battery (t0 injection Pb0) and the load (0.6 + j0.2 pu, stepped by dP
    at 1 s) at bus 2 behind x = 0.05: our inputs, the initial state also ANDES's."""
    net = SimNetwork(["1", "2"], [0], [1], [0.0], [0.05], [0.0])
    mach = SimMachines(["G"], [0], [X_G], [M], [D], [TAU], [INV_R], [0.0], [5.0])
    PL, QL = np.array([0.0, P0]), np.array([0.0, Q0])
    init = initialize(net, mach, PL, QL, [P0 - Pb0], [1.0], "G", P_inj0=[0.0, Pb0])
    loads = LoadProfile(PL, QL, [(T_STEP, [0.0, P0 + dP], [0.0, Q0])])
    sched = StorageSchedule([0.0], [[Pb0]])
    return net, mach, loads, init, sched


def andes_two_bus(init, dP, converter, t_end, tm):
    """The same system in ANDES.  The machine's reactance is a Line (x = X_g - xd1) from an
    internal bus ``1i`` to bus 1, the GENCLS at ``1i`` with a tiny xd1 = 1e-5: the angle of ``1i``
    is then the rotor angle (to xd1 |I| ~ 1e-5 rad), so a frequency measurement there sees the
    machine's speed, the COI of a single machine, which is what our battery measures (a
    measurement at the battery's own bus would see the bus angle jump at the load step, which
    the LP's model has no notion of).  ``converter(ss, tm)`` adds the battery's devices (with
    every parasitic time constant = ``tm``); TDS step ``tm``."""
    import andes
    andes.config_logger(stream_level=logging.ERROR)
    ss = andes.System(no_output=True, default_config=True,
                      config_option=[f"REECA1E.tpfilt={tm}"])
    for k, v in dict(p2p=1.0, p2i=0.0, p2z=0.0, q2q=1.0, q2i=0.0, q2z=0.0, pq2z=0).items():
        setattr(ss.PQ.config, k, v)
    E0 = init.E[0]
    ss.add("Bus", dict(idx="1i", name="1i", Vn=V_N, v0=abs(E0), a0=np.angle(E0)))
    for i, b in enumerate(["1", "2"]):
        ss.add("Bus", dict(idx=b, name=b, Vn=V_N, v0=abs(init.V[i]), a0=np.angle(init.V[i])))
    line = dict(r=0.0, b=0.0, b1=0.0, b2=0.0, Vn1=V_N, Vn2=V_N, Sn=S_BASE)
    ss.add("Line", dict(line, idx="LX", bus1="1i", bus2="1", x=X_G - XD1))
    ss.add("Line", dict(line, idx="L0", bus1="1", bus2="2", x=0.05))
    lim = dict(pmax=1e3, pmin=-1e3, qmax=1e3, qmin=-1e3, Sn=S_BASE, Vn=V_N)
    ss.add("Slack", dict(lim, idx="SG_G", bus="1i", v0=abs(E0), a0=np.angle(E0), p0=init.P_e[0]))
    ss.add("GENCLS", dict(idx="G", bus="1i", gen="SG_G", Sn=S_BASE, Vn=V_N, fn=F_NOM, M=M, D=D,
                          ra=0.0, xd1=XD1))
    ss.add("TGOV1N", dict(idx="TG_G", syn="G", Tn=S_BASE, R=1 / INV_R, T1=TAU, T2=1.0, T3=1.0,
                          Dt=0.0, VMAX=1e3, VMIN=-1e3))
    # the battery's static generator: its PF set-point is our t0 injection at |V_2| (Q ~ 0)
    ss.add("PV", dict(lim, idx="SG_B", bus="2", v0=abs(init.V[1]), p0=init.P_inj0[1]))
    converter(ss, tm)
    ss.add("PQ", dict(idx="PQ_2", bus="2", Vn=V_N, p0=P0, q0=Q0, vmax=10.0, vmin=0.01))
    ss.add("Alter", dict(idx="A1", t=T_STEP, model="PQ", dev="PQ_2", src="Ppf", attr="v",
                         method="*", amount=(P0 + dP) / P0))
    with warnings.catch_warnings():              # ANDES casts a complex start value of ESD1
        warnings.simplefilter("ignore", getattr(np, "exceptions", np).ComplexWarning)
        ss.setup()
        ss.PFlow.run()
        assert ss.PFlow.converged
        # the same t0 power flow (ANDES adds 1e-8 to r and x), the battery at unity power factor
        assert np.max(np.abs(ss.Bus.v.v[1:] - np.abs(init.V))) < 1e-6
        assert abs(ss.PV.q.v[0]) < 1e-4
        ss.TDS.config.tf, ss.TDS.config.tstep, ss.TDS.config.no_tqdm = t_end, tm, 1
        assert ss.TDS.run(), "ANDES time-domain simulation failed"
    t = np.asarray(ss.dae.ts.t)
    return ss, t, F_NOM * ss.dae.ts.x[:, ss.GENCLS.omega.a[0]]


def reeca1e(K_b, M_b, tau_b):
    def add(ss, tm):
        ss.add("BusROCOF", dict(idx="ROC", bus="1i", Tf=tm, Tw=tm, Tr=tm, fn=F_NOM))
        ss.add("REGCA1", dict(idx="R_B", bus="2", gen="SG_B", Sn=S_BASE, Tg=tm, Rrpwr=999.0,
                              Lvplsw=0.0, Lvpnt0=0.01, Lvpnt1=0.02, Volim=5.0, Iolim=-999.0))
        ss.add("REECA1E", dict(idx="E_B", reg="R_B", busroc="ROC", PFFLAG=0, VFLAG=0, QFLAG=0,
                               PFLAG=0, PQFLAG=1, Kf=K_b, Kdf=M_b, Tpord=tau_b, Vdip=0.1, Vup=5.0,
                               Kqv=0.0, PMAX=999.0, PMIN=-999.0, Imax=999.0, dPmax=999.0,
                               dPmin=-999.0))
    return add


@pytest.mark.optional
def test_droop_and_virtual_inertia_match_andes_reeca1e():
    """ANDES's REECA1E (REECA1 "with inertia emulation") on a REGCA1 converter is our law plus
    parasitic lags (andes/models/renewable/reeca1e.py, reeca1.py, regca1.py;
    andes/models/measurement/busfreq.py, busrocof.py):

    - ``Pref = Pref0 - Kf df - Kdf dfdt`` (reeca1e.py: ``Pref.e_str += '- Kdf * dfdt - Kf * df'``),
      so K_b = Kf [pu/pu] and M_b = Kdf [pu s]; ``df = WO_y``, ``dfdt = Wf_y`` of a BusROCOF:
      ``df = s theta / omega_n / ((1 + s Tf)(1 + s Tw))``, ``dfdt = s f / (1 + s Tr)`` - the
      measured speed deviation and its rate, through lags Tf, Tw, Tr;
    - ``pfilt``: a lag ``config.tpfilt`` (rate limits dPmax/dPmin, wide here), then
      ``Pord = s5``: the lag ``Tpord`` = tau_b (limits PMIN/PMAX, wide; frozen in a voltage dip,
      none here) - the converter lag of our law;
    - ``Ipcmd = Pord / v``, REGCA1's lag ``Tg`` on the current and ``P = Ip v``: a current source,
      so P follows v for ~Tg after the step (0.7 % of 0.2 pu at the step, 1.3e-3 pu);
    - REECA1's ``Ipmin`` is 0 (no charging), so the battery discharges throughout (P_b > 0).

    With the measurement at the rotor (see :func:`andes_two_bus`) and every parasitic lag
    (Tf, Tw, Tr, tpfilt, Tg) = tm, ANDES's frequency approaches ours at first order in tm:
    seen 2.59 mHz at tm = 2 ms, 1.27 mHz at 1 ms (0.61 at 0.5 ms) - ratio 2.0, while the battery's
    response moves the frequency by 231 mHz (vs the same battery with K_b = M_b = 0).  Asserted:
    < 2 mHz at 1 ms, the ratio 2 ms / 1 ms within [1.7, 2.4], the delivered power within 5e-3 pu
    (seen 3.4e-3, ~8 ms after the step: M_b's jump in dw' lagged by ~4 ms) and 2e-4 pu after 1.5 s
    (seen 7e-5)."""
    pytest.importorskip("andes")
    K_b, M_b, tau_b, Pb0, t_end = 10.0, 4.0, 0.1, 0.2, 3.0
    st = SimStorage(["B"], [1], [5.0], [5.0], [1e5], [0.0], [1.0], [0.5], [1.0], [1.0], [tau_b],
                    [K_b], [M_b])
    idle = SimStorage(["B"], [1], [5.0], [5.0], [1e5], [0.0], [1.0], [0.5], [1.0], [1.0],
                      [tau_b], [0.0], [0.0])
    net, mach, loads, init, sched = two_bus_with_battery(Pb0, DP)
    diffs = {}
    for tm in (2e-3, 1e-3):
        ss, t, f_a = andes_two_bus(init, DP, reeca1e(K_b, M_b, tau_b), t_end, tm)
        kw = dict(t_end=t_end, output_times=t, storage_setpoints=sched)
        ours = simulate(net, mach, loads, init, "primary", storage=st, **kw).on_grid(t)
        diffs[tm] = np.max(np.abs(ours.f_hz[:, 0] - f_a))
        print(f"REECA1E, lags {1e3 * tm:g} ms: max |df| {1e3 * diffs[tm]:.3f} mHz")
    effect = np.max(np.abs(ours.f_hz - simulate(net, mach, loads, init, "primary", storage=idle,
                                                **kw).on_grid(t).f_hz))
    P_a = ss.dae.ts.y[:, ss.REGCA1.Pe.a[0]]
    dP_b = np.abs(ours.P_b[:, 0] - P_a)
    print(f"battery's effect {1e3 * effect:.1f} mHz; |dP_b| {dP_b.max():.2e} pu, after 1.5 s "
          f"{dP_b[t > 1.5].max():.2e} pu")
    assert effect > 0.1 and P_a.min() > 0.15
    assert diffs[1e-3] < 2e-3
    assert 1.7 < diffs[2e-3] / diffs[1e-3] < 2.4
    assert dP_b.max() < 5e-3 and dP_b[t > 1.5].max() < 2e-4


@pytest.mark.optional
def test_droop_charge_and_soc_match_andes_esd1():
    """ANDES's ESD1 (andes/models/distributed/esd1.py on pvd1.py) has frequency droop but no
    virtual inertia, and only ABOVE nominal frequency: ``DB = DeadBand1(u=Fdev, lower=fdbd,
    upper=999.0, gain=ddn)`` with ``Fdev = fn - fHz`` (pvd1.py), so a deviation responds only when
    ``Fdev < fdbd <= 0`` (the upper edge is fixed at 999 Hz).  With fdbd = 0 its droop is
    ``-ddn fn dw``: K_b = ddn * fn.  Its lag is on the current (``Ipout = Lag(Ipcmd_y, tip)``,
    ``Ipcmd = Psum / v``, ``P = Ipout v``) - ours is on the power; its SoC is our law exactly
    (esd1.py: ``pIG = Integrator(u='-LTN_z1*(v*Ipout_y)*EtaC - LTN_z0*(v*Ipout_y)/EtaD',
    T=Tf, K='sys_mva / 3600 / En')`` with Tf = 1).

    So: a load DROP (over-frequency) with the battery idle at t0: it charges, with eta_ch = 0.9,
    SoC rising 0.3 -> 0.77.  Its frequency from a BusFreq at the rotor (:func:`andes_two_bus`,
    busf), lags Tf = Tw = tm.  Seen at tm = 1 ms: frequency within 0.50 mHz (1.01 at 2 ms: first
    order in the measurement lags) of a battery effect of 220 mHz, power within 3.0e-4 pu, SoC
    within 2.3e-4.  Asserted: 1 mHz, ratio 2 ms / 1 ms in [1.7, 2.4], 1e-3 pu, 5e-4; and the
    frequency stays above nominal after the drop (else ESD1's one-sided droop would switch off)."""
    pytest.importorskip("andes")
    K_b, tau_b, En, eta_ch, eta_dis, SoC0, dP, t_end = 10.0, 0.05, 0.01, 0.9, 0.95, 0.3, -0.15, 5.0
    E_pu_s = En * 3600 / S_BASE

    def esd1(ss, tm):
        ss.add("BusFreq", dict(idx="BF", bus="1i", Tf=tm, Tw=tm, fn=F_NOM))
        ss.add("ESD1", dict(idx="ESD", bus="2", gen="SG_B", busf="BF", Sn=S_BASE, fn=F_NOM,
                            pqflag=1, fdbd=0.0, ddn=K_b / F_NOM, tip=tau_b, tiq=tau_b, ialim=10.0,
                            recflag=0, pmx=5.0, qmx=5.0, qmn=-5.0, Tf=1.0, SOCmin=0.0,
                            SOCmax=1.0, SOCinit=SoC0, En=En, EtaC=eta_ch, EtaD=eta_dis))

    def bess(k):
        return SimStorage(["B"], [1], [5.0], [5.0], [E_pu_s], [0.0], [1.0], [SoC0], [eta_ch],
                          [eta_dis], [tau_b], [k], [0.0])

    net, mach, loads, init, _ = two_bus_with_battery(0.0, dP)
    diffs = {}
    for tm in (2e-3, 1e-3):
        ss, t, f_a = andes_two_bus(init, dP, esd1, t_end, tm)
        kw = dict(t_end=t_end, output_times=t)
        ours = simulate(net, mach, loads, init, "primary", storage=bess(K_b), **kw).on_grid(t)
        diffs[tm] = np.max(np.abs(ours.f_hz[:, 0] - f_a))
        print(f"ESD1, lags {1e3 * tm:g} ms: max |df| {1e3 * diffs[tm]:.3f} mHz")
    effect = np.max(np.abs(ours.f_hz - simulate(net, mach, loads, init, "primary",
                                                storage=bess(0.0), **kw).on_grid(t).f_hz))
    v2 = ss.dae.ts.y[:, ss.Bus.v.a[ss.Bus.idx.v.index("2")]]
    P_a = ss.dae.ts.x[:, ss.ESD1.Ipout_y.a[0]] * v2
    soc_a = ss.dae.ts.x[:, ss.ESD1.pIG_y.a[0]]
    dP_b, dsoc = np.abs(ours.P_b[:, 0] - P_a), np.abs(ours.SoC[:, 0] - soc_a)
    print(f"battery's effect {1e3 * effect:.1f} mHz; |dP_b| {dP_b.max():.2e} pu, |dSoC| "
          f"{dsoc.max():.2e}, SoC {ours.SoC[-1, 0]:.4f} (ANDES {soc_a[-1]:.4f})")
    assert np.all(f_a[t > T_STEP] > F_NOM) and np.all(ours.f_hz[ours.t > T_STEP] > F_NOM)
    assert effect > 0.1 and ours.SoC[-1, 0] > 0.7 and P_a.min() < -0.05
    assert diffs[1e-3] < 1e-3
    assert 1.7 < diffs[2e-3] / diffs[1e-3] < 2.4
    assert dP_b.max() < 1e-3 and dsoc.max() < 5e-4
