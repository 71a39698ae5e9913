"""Under-frequency load-shedding relay stages in the simulator (mgdispatch.sim.ufls).

The single machine on a copper plate of tests/sim/test_simulate_trips.py, whose load-step response
is known in closed form (its ``closed_form``): the instants the frequency crosses a stage's
threshold follow from it by root finding, so the instant a definite-time stage operates is the
downward crossing plus its delay, and a stage whose delay outlasts the time below the threshold
never operates.  Tolerances: the integrator keeps dw to ~1e-10 pu (RK45, rtol 1e-8, atol 1e-10), so
the event's crossing time is good to ~1e-10 pu / |dw'| ~ 1e-8 s; 1e-6 s is ample.
"""
import numpy as np
import pytest
from scipy.optimize import brentq

from mgdispatch.sim import LoadProfile, SimMachines, SimNetwork, initialize, simulate
from mgdispatch.sim.ufls import UFLSStage
from test_simulate_trips import D, DP, F_NOM, INV_R, M, P0, TAU, closed_form

T1 = 1.0  # the load step
SHED = 0.1  # pu the stage removes


def run(stages, t_end=6.0):
    net = SimNetwork(["1"], [], [], [], [], [])
    mach = SimMachines(["G"], [0], [0.25], [M], [D], [TAU], [INV_R], [0.0], [5.0])
    init = initialize(net, mach, [P0], [0.2], [P0], [1.0], "G")
    loads = LoadProfile([P0], [0.2], [(T1, [P0 + DP], [0.2])])
    return simulate(net, mach, loads, init, "primary", t_end=t_end, dense=True, ufls=stages)


def stage(f_hz, delay, sid="s1", shed=SHED):
    return UFLSStage(sid, f_hz, delay, lambda t: (np.array([shed]), np.array([0.0])), ("L",))


def crossings(f_hz):
    """The first downward and the next upward crossing of f_hz after the step [s after it]."""
    cf = closed_form()
    level = f_hz / F_NOM - 1.0
    g = lambda s: float(cf["dw"](s)) - level  # noqa: E731
    down = brentq(g, 1e-9, cf["s_star"])
    up = brentq(g, cf["s_star"], cf["s_star"] + cf["half_period"])
    return down, up, cf


def test_a_stage_operates_at_its_threshold_plus_its_delay():
    """f_threshold = 59.5 Hz (the closed form is below it from s_down ~ 0.6 s to s_up ~ 1.45 s, the
    nadir 59.435 Hz at 0.96 s between; steady state 59.59 Hz), delay 0.3 s < s_up - s_down: the stage operates at T1 + s_down + 0.3 and removes
    its 0.1 pu; up to that instant the run is the run without relays (the same steps: equal to
    1e-12 Hz), from it on the machine carries 0.1 pu less."""
    down, up, _ = crossings(59.5)
    assert up - down > 0.3 + 0.1  # the case holds what the test needs
    res = run([stage(59.5, 0.3)])
    plain = run(None)
    assert len(res.ufls) == 1
    op = res.ufls[0]
    assert op.stage == "s1" and op.P == pytest.approx(SHED) and op.Q == 0.0
    assert op.t == pytest.approx(T1 + down + 0.3, abs=1e-6)
    assert op.t in res.restart_times
    before = res.t < op.t - 1e-9
    np.testing.assert_allclose(res.f_hz[before], plain.f_hz[plain.t < op.t - 1e-9], rtol=0, atol=1e-12)
    # after the operation the electrical power is the load less the shed (copper plate: P_e = load)
    after = res.t > op.t + 1e-9
    np.testing.assert_allclose(res.P_e[after, 0], P0 + DP - SHED, atol=1e-9)
    assert res.f_hz[-1, 0] > plain.f_hz[-1, 0]  # the shed load lifts the frequency


def test_a_stage_resets_when_the_frequency_recovers_before_its_delay():
    """The same threshold (59.5 Hz) with a delay 0.05 s longer than the time below it: it picks up and resets,
    never operating; 0.05 s shorter: it operates at the downward crossing plus its delay."""
    down, up, _ = crossings(59.5)
    assert not run([stage(59.5, up - down + 0.05)]).ufls
    res = run([stage(59.5, up - down - 0.05)])
    assert [o.stage for o in res.ufls] == ["s1"]
    assert res.ufls[0].t == pytest.approx(T1 + down + (up - down - 0.05), abs=1e-6)


def test_stages_operate_in_order_and_each_once():
    """Two stages: "a" at 59.7 Hz after 0.1 s shedding 0.02 pu, "b" at 59.5 Hz after 0.1 s shedding
    0.1 pu.  "a" operates 0.1 s after the closed form's crossing; the trajectory after it is no longer
    the closed form's, and "b" operates where the simulation has been below 59.5 Hz for 0.1 s (the
    simulator's own event; its samples in that window are all below the threshold, the one 0.1 s
    before not); each once, the loads they removed adding up."""
    down = brentq(lambda x: float(closed_form()["dw"](x)) - (59.7 / F_NOM - 1.0), 1e-9, closed_form()["s_star"])
    res = run([stage(59.7, 0.1, "a", 0.02), stage(59.5, 0.1, "b", 0.1)])
    assert [o.stage for o in res.ufls] == ["a", "b"]
    a, b = res.ufls
    assert a.t == pytest.approx(T1 + down + 0.1, abs=1e-6) and b.t > a.t
    window = (res.t > b.t - 0.1 + 1e-6) & (res.t < b.t - 1e-6)
    assert window.any() and np.all(res.f_hz[window, 0] < 59.5)
    assert res.f_hz[np.searchsorted(res.t, b.t - 0.1 - 0.01), 0] > 59.5
    np.testing.assert_allclose(res.P_e[res.t > b.t + 1e-9, 0], P0 + DP - 0.12, atol=1e-9)


def test_bad_stages_are_refused():
    with pytest.raises(ValueError, match="threshold"):
        run([stage(60.5, 0.1)])
    with pytest.raises(ValueError, match="unique"):
        run([stage(59.8, 0.1), stage(59.7, 0.1)])
    with pytest.raises(ValueError, match="delay"):
        run([stage(59.8, -1.0)])


def test_a_stage_without_delay_due_at_a_trip_operates_there():
    """Two machines; G2 trips at 1.3 s while the frequencies differ, so the centre-of-inertia frequency
    jumps there (its weights change); a stage without delay whose threshold lies inside the jump is due at
    the trip instant itself: it operates there (before the next segment is integrated), once."""
    net = SimNetwork(["1", "2"], [0], [1], [0.01], [0.3], [0.0])
    mach = SimMachines(["G1", "G2"], [0, 1], [0.25, 0.25], [8.0, 2.0], [2.0, 1.0], [0.5, 0.5], [20.0, 10.0],
                       [0, 0], [5, 5])
    P0, Q0 = np.array([0.3, 0.3]), np.array([0.1, 0.1])
    init = initialize(net, mach, P0, Q0, [0.3, 0.3], [1.0, 1.0], "G1")
    loads = LoadProfile(P0, Q0, [(1.0, P0 + np.array([0.0, 0.2]), Q0)])
    trip = [(1.3, "G2")]
    plain = simulate(net, mach, loads, init, "primary", t_end=3.0, trips=trip)
    at = np.flatnonzero(np.abs(plain.t - 1.3) < 1e-9)
    lo, hi = sorted(60 * (1 + plain.dw_coi[at]))
    before = 60 * (1 + plain.dw_coi[plain.t < 1.3 - 1e-9])
    assert hi - lo > 1e-4 and before.min() > 0.5 * (lo + hi)  # above the threshold before; the jump crosses it
    s = UFLSStage("s", 0.5 * (lo + hi), 0.0, lambda t: (np.array([0.0, 0.05]), np.zeros(2)))
    res = simulate(net, mach, loads, init, "primary", t_end=3.0, trips=trip, ufls=[s])
    assert [(o.stage, o.t) for o in res.ufls] == [("s", pytest.approx(1.3, abs=1e-9))]


def test_the_shed_part_follows_the_loads_schedule():
    """The load steps to 0.75 pu at T1 and back to 0.6 pu at 4 s; a stage shedding half of it (its shed
    evaluated at every restart) takes 0.375 pu off after it operates and 0.3 pu after the load falls:
    P_e is the other half of the scheduled load, never a negative load."""
    net = SimNetwork(["1"], [], [], [], [], [])
    mach = SimMachines(["G"], [0], [0.25], [M], [D], [TAU], [INV_R], [0.0], [5.0])
    init = initialize(net, mach, [P0], [0.2], [P0], [1.0], "G")
    loads = LoadProfile([P0], [0.2], [(T1, [P0 + DP], [0.2]), (4.0, [P0], [0.2])])
    half = UFLSStage("h", 59.7, 0.1, lambda t: (0.5 * np.array([P0 + DP if T1 <= t < 4.0 else P0]), np.zeros(1)))
    res = simulate(net, mach, loads, init, "primary", t_end=6.0, ufls=[half])
    (op,) = res.ufls
    mid = (res.t > op.t + 1e-9) & (res.t < 4.0 - 1e-9)
    late = res.t > 4.0 + 1e-9
    np.testing.assert_allclose(res.P_e[mid, 0], 0.5 * (P0 + DP), atol=1e-9)
    np.testing.assert_allclose(res.P_e[late, 0], 0.5 * P0, atol=1e-9)
