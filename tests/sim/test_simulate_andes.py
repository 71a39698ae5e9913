"""Cross-check of mgdispatch.sim against ANDES (optional; skipped without ``andes``).

ANDES is GPL-3: it is only *called* here, never copied or vendored.  The mapping follows
docs/simulation.md: GENCLS (M, D, xd1 = X_g on Sn = system base),
TGOV1N (T1 = tau, T2 = T3, Dt = 0, VMAX/VMIN = the valve limits P_max/P_min, R = 1/inv_R on Tn =
system base),
PQ loads at constant power in the time domain (p2p = q2q = 1), load steps as Alter on
Ppf/Qpf with method '*', a small fixed step; transformers as Line ``tap``/``phi`` (the same
branch model as MATPOWER's and ours), bus shunts as ``Shunt`` (g, b on the system base),
generator trips as ``Toggle`` on the GENCLS (see :func:`build_andes_system`), a first-order AVR as
SEXS with TA = TB (GENCLS's EMF is the exciter's output vf).

:func:`build_andes_system` is meant to be reused (e.g. for the 18-bus workbook).
"""
import logging

import numpy as np
import pytest

from mgdispatch.sim import LoadProfile, initialize, simulate
from conftest import ROOT

andes = pytest.importorskip("andes")

pytestmark = pytest.mark.optional

S_BASE = 100.0   # MVA; every ANDES device gets Sn = S_BASE, so its per-unit data = system base
V_N = 110.0      # kV, nominal voltage of all buses (irrelevant in per-unit, must only agree)


def build_andes_system(net, machines, loads, init, *, t_end=7.5, tstep=0.002, f_nom=60.0,
                       trips=()):
    """An ANDES ``System`` (set up, power flow solved, TDS configured, not run) equivalent to
    the mgdispatch model (SimNetwork, SimMachines, LoadProfile, InitialState), primary control.

    ``trips``: ``[(t, gen id)]`` as for ``simulate(..., trips=)``, each a ``Toggle`` on the
    GENCLS at ``t``.  The GENCLS then injects nothing and its states are frozen (ANDES multiplies
    its equations by its status ``ue``); ANDES 2.0 passes the status on to its TGOV1N (``syn`` is
    a status parent: ``ue`` = 0, output 0), so the governor needs no Toggle of its own; the static
    PV/Slack behind it is already off in the time domain (replaced by the GENCLS at TDS set-up,
    ``u`` = 0).  ANDES's rotor-angle stability criterion is turned off with a trip: the frozen
    angle drifts away from the others' and would stop the run after 180 degrees.

    Limitations: one generator per bus (ANDES would need one static generator each); load
    events must scale an existing non-zero load (they become ``Alter`` with method '*',
    factor = new/previous value)."""
    andes.config_logger(stream_level=logging.ERROR)
    if len(set(machines.bus_idx.tolist())) != machines.n_gen:
        raise NotImplementedError("build_andes_system: one generator per bus only")
    ss = andes.System(no_output=True, default_config=True)
    for k, v in dict(p2p=1.0, p2i=0.0, p2z=0.0, q2q=1.0, q2i=0.0, q2z=0.0, pq2z=0).items():
        setattr(ss.PQ.config, k, v)             # constant-power loads in TDS, no pq2z in PF
    bus = list(net.bus_ids)
    for i, b in enumerate(bus):
        ss.add("Bus", dict(idx=b, name=str(b), Vn=V_N, v0=abs(init.V[i]), a0=np.angle(init.V[i])))
    for k in range(net.from_idx.size):
        # ANDES's Line is MATPOWER's branch: tap and phi (rad) at bus1, b1 on the line side
        ss.add("Line", dict(idx=f"L{k}", bus1=bus[net.from_idx[k]], bus2=bus[net.to_idx[k]],
                            r=net.r[k], x=net.x[k], b=0.0, b1=net.b_sh[k], b2=net.b_sh[k],
                            tap=net.tap[k], phi=net.shift[k],
                            trans=int(net.tap[k] != 1.0 or net.shift[k] != 0.0),
                            Vn1=V_N, Vn2=V_N, Sn=S_BASE))
    for i, b in enumerate(bus):
        if net.y_sh[i] != 0:               # Shunt draws v^2 g, injects v^2 b (capacitive > 0)
            ss.add("Shunt", dict(idx=f"SH_{b}", bus=b, Sn=S_BASE, Vn=V_N,
                                 g=net.y_sh[i].real, b=net.y_sh[i].imag))
    for g, gid in enumerate(machines.gen_ids):
        i = machines.bus_idx[g]
        static = dict(idx=f"SG_{gid}", bus=bus[i], Sn=S_BASE, Vn=V_N, v0=abs(init.V[i]),
                      p0=init.P_e[g], pmax=1e3, pmin=-1e3, qmax=1e3, qmin=-1e3)
        if g == init.slack_gen:
            ss.add("Slack", dict(static, a0=0.0))
        else:
            ss.add("PV", static)
        ss.add("GENCLS", dict(idx=gid, bus=bus[i], gen=f"SG_{gid}", Sn=S_BASE, Vn=V_N, fn=f_nom,
                              M=machines.M[g], D=machines.D[g], ra=0.0, xd1=machines.X_g[g]))
        # the valve limits: LagAntiWindup on T1's output (ours: mgdispatch.sim.simulate's docstring), the
        # range widened to a t0 point outside it as ours is
        gov = dict(idx=f"TG_{gid}", syn=gid, Tn=S_BASE, R=1.0 / machines.inv_R[g], T1=machines.tau[g], T2=1.0,
                   T3=1.0, Dt=0.0, VMAX=max(machines.P_max[g], init.P_m[g]), VMIN=min(machines.P_min[g], init.P_m[g]))
        if machines.deadband[g] > 0:  # TGOV1NDB: TGOV1N behind a no-jump deadband on the speed deviation
            ss.add("TGOV1NDB", dict(gov, dbL=-machines.deadband[g], dbU=machines.deadband[g]))
        else:
            ss.add("TGOV1N", gov)
        if machines.has_avr[g]:  # SEXS with TA = TB (its lead-lag passes its input through): our first-order AVR
            ss.add("SEXS", dict(idx=f"AVR_{gid}", syn=gid, TATB=1.0, TB=1.0, K=machines.avr_K[g],
                                TE=machines.avr_T[g], EMIN=min(machines.E_min[g], init.E_mag[g]),
                                EMAX=max(machines.E_max[g], init.E_mag[g])))
    for i, b in enumerate(bus):
        if loads.P0[i] == 0 and loads.Q0[i] == 0:
            continue
        ss.add("PQ", dict(idx=f"PQ_{b}", bus=b, Vn=V_N, p0=loads.P0[i], q0=loads.Q0[i],
                          vmax=10.0, vmin=0.01))   # vmin = 0 gives NaN
        for src, base, col in (("Ppf", loads.P0[i], 1), ("Qpf", loads.Q0[i], 2)):
            prev = base
            for n, ev in enumerate(loads.events):
                new = ev[col][i]
                if new == prev:
                    continue
                if prev == 0:
                    raise NotImplementedError("load event on a zero load")
                ss.add("Alter", dict(idx=f"A{src}_{b}_{n}", t=ev[0], model="PQ", dev=f"PQ_{b}",
                                     src=src, attr="v", method="*", amount=new / prev))
                prev = new
    for n, (t, gid) in enumerate(trips):
        ss.add("Toggle", dict(idx=f"TRIP_{n}", model="GENCLS", dev=str(gid), t=float(t)))
    ss.setup()
    ss.PFlow.run()
    ss.TDS.config.tf = t_end
    ss.TDS.config.tstep = tstep
    ss.TDS.config.no_tqdm = 1
    if trips:
        ss.TDS.config.criteria = 0
    return ss


def andes_trajectories(ss, machines):
    """(t, f_hz per GENCLS in machine order, P_m per TGOV1N) after ``ss.TDS.run()``."""
    t = np.asarray(ss.dae.ts.t)
    order = [ss.GENCLS.idx.v.index(g) for g in machines.gen_ids]
    omega = ss.dae.ts.x[:, np.asarray(ss.GENCLS.omega.a)[order]]
    pm = ss.dae.ts.y[:, np.asarray(ss.TGOV1N.pout.a)[order]]
    return t, ss.GENCLS.fn.v[order] * omega, pm


def four_bus_two_machines():
    from mgdispatch.sim import SimMachines, SimNetwork
    net = SimNetwork(["1", "2", "3", "4"], [0, 1, 2, 0, 1], [1, 2, 3, 3, 3],
                     [0.01, 0.015, 0.02, 0.012, 0.01], [0.05, 0.06, 0.08, 0.06, 0.05],
                     [0.005, 0.005, 0.004, 0.006, 0.005])
    # Table I style data (system base): M, D, tau, 1/R of generators 1 and 2
    mach = SimMachines(["G1", "G2"], [0, 2], [0.15, 0.2], [3.64, 6.4], [20.0, 20.0],
                       [0.150, 0.100], [102.46, 54.0], [0.0, 0.0], [3.0, 3.0])
    PL = np.array([0.25, 0.5, 0.3, 0.6])
    QL = 0.4 * PL
    init = initialize(net, mach, PL, QL, [0.8, 0.85], [1.0, 1.0], "G1")
    loads = LoadProfile(PL, QL, [(1.0, 1.4 * PL, 1.4 * QL)])    # step x1.4, as asked
    return net, mach, loads, init


def test_frequency_matches_andes_within_5_mhz():
    net, mach, loads, init = four_bus_two_machines()
    ss = build_andes_system(net, mach, loads, init, t_end=7.5, tstep=0.005)
    # same power flow (ANDES adds 1e-8 to r and x, hence 1e-6 rather than 1e-10)
    np.testing.assert_allclose(ss.Bus.v.v, np.abs(init.V), atol=1e-6)
    np.testing.assert_allclose(ss.Bus.a.v, np.angle(init.V), atol=1e-6)
    assert ss.TDS.run(), "ANDES time-domain simulation failed"
    t, f_andes, pm_andes = andes_trajectories(ss, mach)
    # output_times=t: our values AT ANDES' instants (linear interpolation between 10 ms
    # samples would itself be off by ~1 mHz right after the step)
    res = simulate(net, mach, loads, init, "primary", t_end=7.5, output_times=t).on_grid(t)
    assert res.f_hz.min() < 59.9                           # the step moves frequency (> 0.1 Hz)
    # asked: 5 mHz (seen here: 0.43 mHz at 5 ms, 0.31 mHz at 1-2 ms; the design notes saw ~2.5 mHz
    # at 5 ms on 18 buses)
    assert np.max(np.abs(res.f_hz - f_andes)) < 5e-3
    # mechanical power: same model, so it agrees to the same relative accuracy (1e-3 pu)
    assert np.max(np.abs(res.P_m - pm_andes)) < 1e-3


def test_a_governor_at_its_valve_limit_matches_andes():
    """Issue 27 item 2: G2's prime mover limited to 0.1 pu above its t0 power, so that it saturates
    about 0.3 s after the x1.4 step (its unlimited response would be about +0.23 pu): the frequency
    within 1 mHz of ANDES's TGOV1N with VMAX = P_max (the issue's tolerance; 1 ms step, ANDES's
    implicit trapezoid at 5 ms is ~0.4 mHz off even without a limit, the test above), P_m held at
    the limit in both."""
    net, mach, loads, init = four_bus_two_machines()
    mach.P_max[1] = init.P_m[1] + 0.1
    ss = build_andes_system(net, mach, loads, init, t_end=7.5, tstep=0.001)
    assert ss.TDS.run(), "ANDES time-domain simulation failed"
    t, f_andes, pm_andes = andes_trajectories(ss, mach)
    res = simulate(net, mach, loads, init, "primary", t_end=7.5, output_times=t).on_grid(t)
    free = simulate(net, four_bus_two_machines()[1], loads, init, "primary", t_end=7.5, output_times=t).on_grid(t)
    assert free.P_m[:, 1].max() > mach.P_max[1] + 0.05        # the limit binds
    assert res.P_m[:, 1].max() <= mach.P_max[1] + 1e-12 and pm_andes[:, 1].max() <= mach.P_max[1] + 1e-9
    assert res.f_hz.min() < free.f_hz.min() - 5e-3             # and costs frequency
    df = np.abs(res.f_hz - f_andes)
    print(f"valve limit: max |df| {1e3 * df.max():.3f} mHz, nadir {res.f_hz.min():.5f} Hz "
          f"(unlimited {free.f_hz.min():.5f} Hz)")
    assert df.max() < 1e-3, f"max |f_mgdispatch - f_andes| = {1e3 * df.max():.3f} mHz"
    assert np.max(np.abs(res.P_m - pm_andes)) < 1e-3


def test_avrs_match_andes_sexs():
    """Issue 27 item 2: both machines of the four-bus case with a first-order AVR (K_A = 50, T_A = 0.3 s
    and 0.5 s; illustrative values, not a plant's), G2's EMF capped 0.02 pu above its t0 value so that
    its field limit binds after the x1.4 step (P and Q): frequency within 1 mHz of ANDES (GENCLS + SEXS
    with TA = TB, 1 ms step; the issue's tolerance; measured 0.31 mHz), EMFs and bus voltages within
    1e-5 pu but in the 20 ms after the step, G2's EMF at its limit in both; the AVRs hold the voltage closer to its t0 value than the constant EMF."""
    net, mach, loads, init = four_bus_two_machines()
    mach.avr_K[:] = 50.0
    mach.avr_T[:] = [0.3, 0.5]
    mach.E_max[1] = init.E_mag[1] + 0.02
    ss = build_andes_system(net, mach, loads, init, t_end=5.0, tstep=0.001)
    assert ss.TDS.run(), "ANDES time-domain simulation failed"
    t, f_andes, _ = andes_trajectories(ss, mach)
    order = [ss.GENCLS.idx.v.index(g) for g in mach.gen_ids]
    vf = ss.dae.ts.y[:, np.asarray(ss.GENCLS.vf.a)[order]]
    v_andes = ss.dae.ts.y[:, np.asarray(ss.Bus.v.a)]
    res = simulate(net, mach, loads, init, "primary", t_end=5.0, output_times=t).on_grid(t)
    plain = simulate(net, four_bus_two_machines()[1], loads, init, "primary", t_end=5.0, output_times=t).on_grid(t)
    assert res.E[:, 1].max() == pytest.approx(mach.E_max[1], abs=1e-12) and vf[:, 1].max() <= mach.E_max[1] + 1e-6
    assert res.E[-1, 0] > init.E_mag[0] + 0.01  # G1's AVR raises its EMF after the step
    df = np.abs(res.f_hz - f_andes)
    print(f"AVR: max |df| {1e3 * df.max():.4f} mHz, |dE| {np.abs(res.E - vf).max():.2e} pu, "
          f"|dV| {np.abs(res.V - v_andes).max():.2e} pu")
    assert df.max() < 1e-3, f"max |f_mgdispatch - f_andes| = {1e3 * df.max():.3f} mHz"
    # EMF and voltage: within 1e-5 pu away from the step (measured 1.3e-6 and 4.5e-7 pu); in the 20 ms
    # after it up to 3e-4 pu, decaying (1.4e-5 pu after 10 ms): the fast AVR loop and ANDES's own
    # placing of the Alter on its 1 ms grid (its stored value at 1.0 s is the one before the step)
    far = (t < 1.0 - 1e-9) | (t > 1.0 + 0.02)
    assert np.abs(res.E - vf)[far].max() < 1e-5 and np.abs(res.V - v_andes)[far].max() < 1e-5
    V0 = np.abs(init.V)
    assert np.abs(res.V[-1] - V0).max() < np.abs(plain.V[-1] - V0).max()


def test_a_governor_deadband_matches_andes():
    """Issue 27 item 2: both governors of the four-bus case behind a 50 mHz speed deadband (illustrative,
    wide enough to matter on the x1.4 step's ~0.3 Hz dip): the frequency within 1 mHz of ANDES's
    TGOV1NDB (dbL = -dbU, 1 ms step), P_m within 1e-3 pu, and the dip deeper than without the band."""
    net, mach, loads, init = four_bus_two_machines()
    mach.deadband[:] = 0.05 / 60.0
    ss = build_andes_system(net, mach, loads, init, t_end=7.5, tstep=0.001)
    assert ss.TDS.run(), "ANDES time-domain simulation failed"
    t = np.asarray(ss.dae.ts.t)
    order = [ss.GENCLS.idx.v.index(g) for g in mach.gen_ids]
    f_andes = ss.GENCLS.fn.v[order] * ss.dae.ts.x[:, np.asarray(ss.GENCLS.omega.a)[order]]
    pm_andes = ss.dae.ts.y[:, np.asarray(ss.TGOV1NDB.pout.a)[order]]
    res = simulate(net, mach, loads, init, "primary", t_end=7.5, output_times=t).on_grid(t)
    free = simulate(net, four_bus_two_machines()[1], loads, init, "primary", t_end=7.5, output_times=t).on_grid(t)
    assert res.f_hz.min() < free.f_hz.min() - 0.01
    df = np.abs(res.f_hz - f_andes)
    print(f"deadband: max |df| {1e3 * df.max():.4f} mHz, nadir {res.f_hz.min():.5f} Hz (no band {free.f_hz.min():.5f})")
    assert df.max() < 1e-3, f"max |f_mgdispatch - f_andes| = {1e3 * df.max():.3f} mHz"
    assert np.max(np.abs(res.P_m - pm_andes)) < 1e-3


def shipboard_inputs():
    """The bundled shipboard workbook as the simulator's inputs at the standard OPF's t0 point
    (Case 2's): ``(case, opf, T, f_nom, net, machines, loads, init)``."""
    from mgdispatch.sim import from_case as simdata
    from mgdispatch.opf.solve import solve_opf
    from mgdispatch.data.validate import read_case

    case = read_case(ROOT / "data_xlsx" / "shipboard18.xlsx")
    T, f_nom = float(case.settings["T"]), float(case.settings["f_nom"])
    opf = solve_opf(case, dynamics=False)
    net, mach = simdata.network(case), simdata.machines(case)
    loads = simdata.load_profile(case)
    init = simdata.initial_state(case, opf.results, net, mach)
    return case, opf, T, f_nom, net, mach, loads, init


def test_shipboard_primary_matches_andes():
    """Case 2 of the bundled shipboard workbook (standard OPF set-points, primary control only,
    all active loads x1.4 at t = 2.5 s) against the same system in ANDES at a 5 ms step:
    every generator's frequency within 5 mHz over the whole horizon (the issue's tolerance);
    seen: 0.27-0.51 mHz, P_m within 1.6e-4 pu (docs/validation_andes.md)."""
    from mgdispatch.studies.paper.cases import case2

    case, opf, T, f_nom, net, mach, loads, init = shipboard_inputs()
    assert (net.n_bus, mach.n_gen) == (18, 4)
    assert [ev[0] for ev in loads.events] == [2.5]

    ss = build_andes_system(net, mach, loads, init, t_end=T, tstep=0.005, f_nom=f_nom)
    # same t0 power flow (slack = the reference generator's bus, PV set-points from the LP)
    np.testing.assert_allclose(ss.Bus.v.v, np.abs(init.V), atol=1e-6)
    np.testing.assert_allclose(ss.Bus.a.v, np.angle(init.V), atol=1e-6)
    # zero-load buses (the 4 switchboards) carry no PQ; the 14 load buses step in P only
    assert ss.PQ.n == 14 and ss.Alter.n == 14
    assert set(ss.Alter.src.v) == {"Ppf"} and np.allclose(ss.Alter.amount.v, 1.4)
    assert ss.TDS.run(), "ANDES time-domain simulation failed"
    t, f_andes, pm_andes = andes_trajectories(ss, mach)
    assert abs(t[-1] - T) < 1e-9

    # Case 2 as the case studies run it, and the same simulation sampled at ANDES' instants
    c2 = case2(case, opf=opf)
    assert c2.sim.mode == "primary"
    res = simulate(net, mach, loads, init, "primary", t_end=T, f_nom=f_nom, output_times=t)
    grid = np.unique(c2.sim.t)
    np.testing.assert_allclose(res.on_grid(grid).f_hz, c2.sim.on_grid(grid).f_hz, atol=1e-9)
    np.testing.assert_allclose(res.on_grid(grid).P_m, c2.sim.on_grid(grid).P_m, atol=1e-9)
    ours = res.on_grid(t)
    assert ours.f_hz.min() < 59.9                          # the step moves frequency (> 0.1 Hz)

    df = np.abs(ours.f_hz - f_andes)                       # Hz, time x gen
    dpm = np.abs(ours.P_m - pm_andes)                      # pu (system base), time x gen
    kf, kp = df.argmax(axis=0), dpm.argmax(axis=0)
    for j, g in enumerate(mach.gen_ids):
        print(f"gen {g}: max |df| {1e3 * df[kf[j], j]:.3f} mHz at t = {t[kf[j]]:.3f} s, "
              f"max |dP_m| {dpm[kp[j], j]:.2e} pu at t = {t[kp[j]]:.3f} s")
    assert df.max() < 5e-3, f"max |f_mgdispatch - f_andes| = {1e3 * df.max():.3f} mHz"
    # same model, so P_m agrees to the integrators' accuracy (seen 1.5e-4 pu = 1.5 kW here)
    assert dpm.max() < 1e-3, f"max |P_m difference| = {dpm.max():.2e} pu"


def test_transformer_and_shunt_match_andes():
    """The 4-bus, 2-machine case with one off-nominal transformer (tap 0.96, shift -6 deg, r = 0)
    in place of line 2-3 and a shunt (capacitor with losses) at bus 4: same t0 power flow as
    ANDES's PFlow (1e-6: ANDES adds 1e-8 to r and x), then the same load step x1.4 at 1 s in
    both simulators, frequency within 5 mHz (the tolerance of the tests above)."""
    from mgdispatch.sim import SimMachines, SimNetwork
    net = SimNetwork(["1", "2", "3", "4"], [0, 1, 2, 0, 1], [1, 2, 3, 3, 3],
                     [0.01, 0.0, 0.02, 0.012, 0.01], [0.05, 0.08, 0.08, 0.06, 0.05],
                     [0.005, 0.0, 0.004, 0.006, 0.005],
                     tap=[1.0, 0.96, 1.0, 1.0, 1.0], shift=np.deg2rad([0.0, -6.0, 0.0, 0.0, 0.0]),
                     y_sh=[0.0, 0.0, 0.0, 0.02 + 0.25j])
    mach = SimMachines(["G1", "G2"], [0, 2], [0.15, 0.2], [3.64, 6.4], [20.0, 20.0],
                       [0.150, 0.100], [102.46, 54.0], [0.0, 0.0], [3.0, 3.0])
    PL = np.array([0.25, 0.5, 0.3, 0.6])
    QL = 0.4 * PL
    init = initialize(net, mach, PL, QL, [0.8, 0.85], [1.0, 1.0], "G1")
    loads = LoadProfile(PL, QL, [(1.0, 1.4 * PL, 1.4 * QL)])
    ss = build_andes_system(net, mach, loads, init, t_end=5.0, tstep=0.005)
    assert ss.Shunt.n == 1 and list(ss.Line.tap.v).count(0.96) == 1
    assert ss.PFlow.converged
    dv = np.abs(ss.Bus.v.v - np.abs(init.V)).max()
    da = np.abs(ss.Bus.a.v - np.angle(init.V)).max()
    print(f"power flow vs ANDES: |dV| {dv:.2e} pu, |dtheta| {da:.2e} rad")
    assert dv < 1e-6 and da < 1e-6
    assert ss.TDS.run(), "ANDES time-domain simulation failed"
    t, f_andes, pm_andes = andes_trajectories(ss, mach)
    res = simulate(net, mach, loads, init, "primary", t_end=5.0, output_times=t).on_grid(t)
    assert res.f_hz.min() < 59.9                           # the step moves frequency (> 0.1 Hz)
    df = np.max(np.abs(res.f_hz - f_andes))
    print(f"frequency vs ANDES: max |df| {1e3 * df:.3f} mHz")
    assert df < 5e-3
    assert np.max(np.abs(res.P_m - pm_andes)) < 1e-3


def test_shipboard_generator_trip_matches_andes():
    """The shipboard case of :func:`test_shipboard_primary_matches_andes` (primary control, loads
    x1.4 at 2.5 s) with generator 2 (MTG 2, 0.62 pu) tripped at 1 s, in both simulators (ANDES:
    a ``Toggle`` on its GENCLS, see :func:`build_andes_system`), 5 ms ANDES step: the three
    remaining generators' frequencies within 5 mHz over the whole horizon (the tolerance of the
    other comparisons; seen 0.31-0.52 mHz), their P_m within 1e-3 pu.  The tripped unit: no
    frequency in ours (NaN), its governor output and electrical power 0 in both."""
    _, _, T, f_nom, net, mach, loads, init = shipboard_inputs()
    t_trip, gid = 1.0, "2"
    g = mach.gen_ids.index(gid)
    ss = build_andes_system(net, mach, loads, init, t_end=T, tstep=0.005, f_nom=f_nom,
                            trips=[(t_trip, gid)])
    assert ss.Toggle.n == 1
    assert ss.TDS.run(), "ANDES time-domain simulation failed"
    # what ANDES did with the tripped unit: GENCLS off, its TGOV1N off through the status
    # propagation (its own u still 1), every static generator off in the time domain
    tg = ss.TGOV1N.idx.v.index(f"TG_{gid}")
    assert ss.GENCLS.ue.v[ss.GENCLS.idx.v.index(gid)] == 0
    assert ss.TGOV1N.ue.v[tg] == 0 and ss.TGOV1N.u.v[tg] == 1
    assert np.all(ss.PV.u.v == 0) and np.all(ss.Slack.u.v == 0)
    t, f_andes, pm_andes = andes_trajectories(ss, mach)
    assert abs(t[-1] - T) < 1e-9
    res = simulate(net, mach, loads, init, "primary", t_end=T, f_nom=f_nom, output_times=t,
                   trips=[(t_trip, gid)]).on_grid(t)
    assert res.f_hz[:, [0, 2, 3]].min() < 59.7              # trip + step: > 0.3 Hz down
    after = t > t_trip + 1e-9
    pe_andes = ss.dae.ts.y[:, np.asarray(ss.GENCLS.Pe.a)[ss.GENCLS.idx.v.index(gid)]]
    assert np.max(np.abs(pm_andes[after, g])) < 1e-12 and np.all(res.P_m[after, g] == 0)
    assert np.max(np.abs(pe_andes[after])) < 1e-12 and np.all(res.P_e[after, g] == 0)
    assert np.all(np.isnan(res.f_hz[after, g]))
    keep = [j for j in range(mach.n_gen) if j != g]
    df = np.abs(res.f_hz[:, keep] - f_andes[:, keep])
    dpm = np.abs(res.P_m[:, keep] - pm_andes[:, keep])
    for c, j in enumerate(keep):
        k = df[:, c].argmax()
        print(f"trip of gen {gid}: gen {mach.gen_ids[j]} max |df| {1e3 * df[k, c]:.3f} mHz at "
              f"t = {t[k]:.3f} s, max |dP_m| {dpm[:, c].max():.2e} pu")
    assert df.max() < 5e-3, f"max |f_mgdispatch - f_andes| = {1e3 * df.max():.3f} mHz"
    assert dpm.max() < 1e-3, f"max |P_m difference| = {dpm.max():.2e} pu"
