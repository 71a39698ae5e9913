"""The simulator as a plant stepped interval by interval (mgdispatch.sim.plant): the same integration
as simulate(), so a run stepped through a schedule's rows is simulate() with that schedule, sample
for sample (an independent computation: the one-piece run)."""
from __future__ import annotations

import numpy as np
import pytest

from mgdispatch.data.validate import read_case
from mgdispatch.opf.solve import solve_opf
from mgdispatch.sim import simulate
from mgdispatch.sim.from_case import (agc_settings, initial_state, load_profile, lp_schedule, machines, network,
                                      storage, storage_schedule)
from mgdispatch.sim.plant import Plant

from conftest import DATA


def _stepped(plant, lp, times, P_r, t_end, P_b_r=None, reset_agc=False):
    """Advance ``plant`` through the rows of a schedule, the loads of ``lp`` (a LoadProfile)."""
    edges = list(times) + [t_end]
    outs = []
    for k, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        at = [a] + [t for t, _, _ in lp.events if a < t < b]
        outs.append(plant.advance(b, P_r[k], at, [lp.at(t)[0] for t in at], [lp.at(t)[1] for t in at],
                                  P_b_r=None if P_b_r is None else P_b_r[k], reset_agc=reset_agc))
    return outs


def _joined(outs, name):
    return np.concatenate([getattr(o, name) for o in outs])


@pytest.fixture(scope="module")
def ship():
    case = read_case(DATA / "shipboard18.xlsx")
    d = solve_opf(case)
    net, mach = network(case), machines(case)
    init = initial_state(case, d.results, net, mach)
    return case, d, net, mach, init


def test_stepped_run_is_simulate_bit_for_bit(ship):
    case, d, net, mach, init = ship
    sch, lp = lp_schedule(case, d.results.gen, init), load_profile(case)
    ref = simulate(net, mach, lp, init, "dynopf", setpoints=sch, t_end=7.5)
    outs = _stepped(Plant(net, mach, init), lp, sch.times, sch.P_r, 7.5)
    assert np.array_equal(_joined(outs, "t"), ref.t)
    for name in ("f_hz", "P_m", "P_e", "Q_e", "delta", "P_r", "V", "dw_coi"):
        assert np.array_equal(_joined(outs, name), getattr(ref, name)), name


def test_stepped_agc_run_is_simulate_with_the_same_base_points(ship):
    """AGC mode: the schedule's rows as the AGC's base points, the integrator carried across
    intervals (no reset), is simulate()'s agc mode with that schedule."""
    case, d, net, mach, init = ship
    sch, lp = lp_schedule(case, d.results.gen, init), load_profile(case)
    agc = agc_settings(case)
    ref = simulate(net, mach, lp, init, "agc", setpoints=sch, agc=agc, t_end=7.5)
    outs = _stepped(Plant(net, mach, init, "agc", agc=agc), lp, sch.times, sch.P_r, 7.5)
    for name in ("t", "f_hz", "P_m", "P_r", "z"):
        assert np.array_equal(_joined(outs, name), getattr(ref, name)), name


def test_reset_agc_restarts_the_integrator_from_zero(ship):
    case, d, net, mach, init = ship
    sch, lp = lp_schedule(case, d.results.gen, init), load_profile(case)
    outs = _stepped(Plant(net, mach, init, "agc", agc=agc_settings(case)), lp, sch.times, sch.P_r, 7.5, reset_agc=True)
    # z at the start of every interval is 0 (the step at 2.5 s makes it move within the intervals after it)
    assert [float(o.z[0]) for o in outs] == [0.0, 0.0, 0.0]
    assert abs(outs[1].z[-1]) > 1e-4


def test_state_is_where_the_last_interval_ended(ship):
    case, d, net, mach, init = ship
    sch, lp = lp_schedule(case, d.results.gen, init), load_profile(case)
    plant = Plant(net, mach, init)
    x0 = plant.state()
    assert x0.t == 0.0 and np.array_equal(x0.delta, init.delta) and np.array_equal(x0.P_m, init.P_m)
    out = _stepped(plant, lp, sch.times[:2], sch.P_r[:2], 5.0)[-1]
    x = plant.state()
    assert x.t == 5.0
    assert np.array_equal(x.dw, out.dw[-1]) and np.array_equal(x.P_m, out.P_m[-1])
    assert np.array_equal(x.delta, out.delta[-1]) and np.array_equal(x.P_e, out.P_e[-1])


def test_stepped_run_with_a_battery_is_simulate(ship):
    case = read_case(DATA / "shipboard18_bess.xlsx")
    d = solve_opf(case)
    net, mach = network(case), machines(case)
    init = initial_state(case, d.results, net, mach)
    sch, lp = lp_schedule(case, d.results.gen, init), load_profile(case)
    bat, bsch = storage(case, net), storage_schedule(case, d.results.storage)
    ref = simulate(net, mach, lp, init, "dynopf", setpoints=sch, t_end=7.5, storage=bat, storage_setpoints=bsch)
    plant = Plant(net, mach, init, storage=bat, P_b_r0=bsch.P_b_r[0])
    outs = _stepped(plant, lp, sch.times, sch.P_r, 7.5, P_b_r=bsch.P_b_r)
    for name in ("t", "f_hz", "P_m", "P_b", "SoC"):
        assert np.array_equal(_joined(outs, name), getattr(ref, name)), name
    x = plant.state()
    assert np.array_equal(x.SoC, ref.SoC[-1])


def test_advance_checks_its_inputs(ship):
    case, d, net, mach, init = ship
    plant = Plant(net, mach, init)
    P, Q = init.loads_P0, init.loads_Q0
    with pytest.raises(ValueError, match="start at the plant's time"):
        plant.advance(2.5, init.P_r0, [1.0], [P], [Q])
    with pytest.raises(ValueError, match="rows x"):
        plant.advance(2.5, init.P_r0, [0.0], [P[:-1]], [Q[:-1]])
    with pytest.raises(ValueError, match="not after"):
        plant.advance(0.0, init.P_r0, [0.0], [P], [Q])
    with pytest.raises(ValueError, match="mode"):
        Plant(net, mach, init, "primary")


def test_load_changes_inside_intervals_and_a_sampled_agc(ship):
    """Loads that change inside intervals (1.3, 3.7 s) and at and just after a boundary (5.0, 5.05 s),
    with a sampled AGC (T_sample 0.3 s: samples inside the intervals, none on their boundaries): the
    stepped run is simulate's, bit for bit (the same restarts, in the same order)."""
    from dataclasses import replace

    from mgdispatch.sim import LoadProfile

    case, d, net, mach, init = ship
    sch = lp_schedule(case, d.results.gen, init)
    P0, Q0 = init.loads_P0, init.loads_Q0
    lp = LoadProfile(P0=P0, Q0=Q0, events=[(t, P0 * f, Q0) for t, f in ((1.3, 1.1), (3.7, 1.25), (5.0, 1.3),
                                                                         (5.05, 1.2))])
    agc = replace(agc_settings(case), T_sample=0.3)
    ref = simulate(net, mach, lp, init, "agc", setpoints=sch, agc=agc, t_end=7.5)
    outs = _stepped(Plant(net, mach, init, "agc", agc=agc), lp, sch.times, sch.P_r, 7.5)
    for name in ("t", "f_hz", "P_m", "P_e", "P_r", "z", "theta"):
        got = _joined(outs, name)
        if name == "theta":  # unwrapped per interval: equal modulo 2 pi
            got, want = np.angle(np.exp(1j * got)), np.angle(np.exp(1j * ref.theta))
        else:
            want = getattr(ref, name)
        assert np.array_equal(got, want), name
