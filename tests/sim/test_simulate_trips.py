"""Tests of generator trips, dense output and the exact frequency extrema (mgdispatch.sim).

Every number is data of a tiny case built here or has its source next to it: a closed-form
solution of the linear single-machine response (derived in the test's docstring), the network's
own power balance (line flows of Eqs. (1)-(2)), or an independent evaluation on a fine grid.
"""
import numpy as np
import pytest

from mgdispatch.sim import (AGCSettings, LoadProfile, SimMachines, SimNetwork, extrema,
                            initialize, line_flows, simulate)
from mgdispatch.sim.simulate import _SERIES

F_NOM = 60.0


# ---------------------------------------------------------------------------------------------
# the single machine on a copper plate and its closed form
# ---------------------------------------------------------------------------------------------
M, D, TAU, INV_R = 8.0, 2.0, 0.5, 20.0     # system base; underdamped (zeta = 0.48, see below)
P0, DP = 0.6, 0.15                          # load before the step and the step [pu]


def closed_form(M=M, D=D, tau=TAU, inv_R=INV_R, dP=DP):
    """The load-step response of Eqs. (19)-(20) on a copper plate, in closed form.

    One bus, no lines, a constant-power load: ``P_e = P_load`` exactly.  With ``x = P_m - P0``
    and ``s`` the time since a step ``dP`` at rest (P_r = P0 held)::

        M dw' = x - dP - D dw,     tau x' = -x - inv_R dw.

    Eliminating ``x``: ``M tau dw'' + (M + D tau) dw' + (D + inv_R) dw = -dP``, so the poles are
    ``-sigma +- j omega_d`` with ``sigma = (M + D tau)/(2 M tau)``,
    ``omega_n^2 = (D + inv_R)/(M tau)``, ``omega_d = sqrt(omega_n^2 - sigma^2)`` (underdamped
    when ``omega_n > sigma``; here sigma = 1.125 1/s, omega_n = 2.345 rad/s).  Then::

        dw(s) = dw_ss + e^{-sigma s} (A cos(omega_d s) + B sin(omega_d s)),  dw_ss = -dP/(D + inv_R),

    with ``dw(0) = 0`` -> ``A = -dw_ss`` and ``dw'(0) = -dP/M`` (Eq. (19) at the step,
    ``x = 0``) -> ``B = (-dP/M + sigma A)/omega_d``.  Its derivative is
    ``dw'(s) = e^{-sigma s} (C1 cos + C2 sin)(omega_d s)`` with ``C1 = -dP/M``,
    ``C2 = -sigma B - omega_d A``, zero where ``tan(omega_d s) = -C1/C2``: the first root,
    ``omega_d s* = atan2(-C1, C2)`` in (0, pi) because ``-C1 > 0``, is the nadir (the response is
    a decaying oscillation, so the first minimum is the lowest); the later extrema follow every
    ``pi/omega_d``, minima at ``s* + 2k pi/omega_d``."""
    sigma = (M + D * tau) / (2 * M * tau)
    wn2 = (D + inv_R) / (M * tau)
    assert wn2 > sigma ** 2, "parameters must give an underdamped response"
    wd = np.sqrt(wn2 - sigma ** 2)
    dw_ss = -dP / (D + inv_R)
    A = -dw_ss
    C1 = -dP / M
    B = (C1 + sigma * A) / wd
    C2 = -sigma * B - wd * A

    def dw(s):
        s = np.asarray(s, dtype=float)
        return np.where(s > 0, dw_ss + np.exp(-sigma * s) * (A * np.cos(wd * s) + B * np.sin(wd * s)),
                        0.0)

    def ddw(s):                      # second derivative: d/ds of e^{-sigma s}(C1 cos + C2 sin)
        return np.exp(-sigma * s) * ((-sigma * C1 + wd * C2) * np.cos(wd * s)
                                     + (-sigma * C2 - wd * C1) * np.sin(wd * s))

    s_star = np.arctan2(-C1, C2) / wd
    return dict(dw=dw, ddw=ddw, s_star=s_star, half_period=np.pi / wd, dw_ss=dw_ss)


def copper_plate_step(t1, dense=True, t_end=10.0):
    """Run the single machine on one bus (no lines) with the load step ``DP`` at ``t1``."""
    net = SimNetwork(["1"], [], [], [], [], [])
    mach = SimMachines(["G"], [0], [0.25], [M], [D], [TAU], [INV_R], [0.0], [5.0])
    init = initialize(net, mach, [P0], [0.2], [P0], [1.0], "G")
    loads = LoadProfile([P0], [0.2], [(t1, [P0 + DP], [0.2])])
    return simulate(net, mach, loads, init, "primary", t_end=t_end, dense=dense)


def mid_grid_step(s_extremum):
    """A step time (about 1 s) that puts the instant ``s_extremum`` after it halfway between
    two 10 ms output samples: the worst case for the sampled value."""
    return 1.0 + ((0.005 - s_extremum) % 0.01)


def test_nadir_matches_closed_form_and_beats_the_samples():
    """``extrema.nadir`` against the closed form of :func:`closed_form` (nadir at ``t1 + s*``).
    Tolerances: RK45 at rtol 1e-8 / atol 1e-10 keeps dw (~1e-2 pu) to ~1e-10 pu, i.e. ~1e-8 Hz,
    so 1e-7 Hz is ample (seen 2.4e-12 Hz); the time of a minimum moves by (error slope) / f'',
    1e-6 s is ample (seen 7e-10 s).  The lowest 10 ms sample misses by f'' h^2 / 2 with h the
    5 ms offset of the nadir from the grid (predicted 1.07e-5 Hz)."""
    cf = closed_form()
    t1 = mid_grid_step(cf["s_star"])
    res = copper_plate_step(t1)
    f_exact = F_NOM * (1 + cf["dw"](cf["s_star"]))
    f, t = extrema.nadir(res)
    assert f.shape == t.shape == (1,)
    err = abs(f[0] - f_exact)
    print(f"nadir: exact {f_exact:.12f} Hz, dense {err:.2e} Hz / {abs(t[0] - t1 - cf['s_star']):.2e} s")
    assert err < 1e-7
    assert abs(t[0] - (t1 + cf["s_star"])) < 1e-6
    sampled_err = abs(res.f_hz.min() - f_exact)
    predicted = 0.5 * F_NOM * cf["ddw"](cf["s_star"]) * 0.005 ** 2     # Taylor, 2nd order
    print(f"nadir: lowest 10 ms sample off by {sampled_err:.3e} Hz (predicted {predicted:.3e})")
    assert sampled_err == pytest.approx(predicted, rel=0.02)          # 3rd-order term < 2 %
    assert sampled_err > 10 * err                                      # the refinement matters


def test_rocof_matches_closed_form_at_the_window_kink():
    """RoCoF over a 0.1 s window: ``max_t |f(t) - f(t - W)| / W``.  While the window holds the
    step (t in [t1, t1 + W]) it is ``-f_nom dw(t - t1) / W``, growing as long as dw falls
    (until s* = 0.96 s > W); afterwards its slope is ``|dw'(t)| - |dw'(t - W)|``, negative since
    the fall is steepest right after the step (dw'' > 0 at s = 0+: ``D dP / M^2``).  So the
    maximum sits at the kink ``t1 + W`` with value ``-f_nom dw(W) / W`` (checked here also by
    evaluating the closed form on a 10 us grid over the run).  The sampled estimate (windows
    between stored 10 ms samples) misses the kink by up to 10 ms on a slope of ~11 Hz/s^2."""
    cf = closed_form()
    W = 0.1
    t1 = mid_grid_step(cf["s_star"])
    res = copper_plate_step(t1)
    exact = -F_NOM * float(cf["dw"](W)) / W
    s = np.arange(0.0, 9.0, 1e-5)
    fine = F_NOM * np.abs(cf["dw"](s) - cf["dw"](s - W)) / W
    assert fine.max() <= exact * (1 + 1e-12) and s[fine.argmax()] == pytest.approx(W, abs=1e-5)
    r, t = extrema.rocof(res, W)
    err = abs(r[0] - exact)
    print(f"rocof: exact {exact:.9f} Hz/s, dense off by {err:.2e} Hz/s at {t[0] - t1 - W:.1e} s")
    assert err < 1e-6                  # dw to ~1e-10 pu over W = 0.1 s: 6e-8 Hz/s (seen 9e-12)
    assert abs(t[0] - (t1 + W)) < 1e-6
    grid = np.arange(10, 1001) * 0.01                     # stored 10 ms samples from W to t_end
    g, g0 = res.on_grid(grid), res.on_grid(grid - W)
    sampled = np.max(np.abs(g.f_hz[:, 0] - g0.f_hz[:, 0])) / W
    print(f"rocof: sampled windows off by {abs(sampled - exact):.3e} Hz/s")
    assert abs(sampled - exact) > 10 * err
    with pytest.raises(ValueError, match="window"):
        extrema.rocof(res, 0.0)


@pytest.mark.parametrize("dip", [0, 1])
def test_max_deviation_matches_closed_form(dip):
    """Largest |f - f_nom| over [t_from, t_end]: from 0 it is the nadir's depth (first dip, at
    s*); from the first overshoot (``s* + pi/omega_d``, where |dw| is locally smallest) it is the
    second dip at ``s* + 2 pi/omega_d``, deeper than the steady state and than the later dips (the
    oscillation decays).  Tolerances as for the nadir, in mHz: 1e-4 mHz = 1e-7 Hz."""
    cf = closed_form()
    s_peak = cf["s_star"] + 2 * dip * cf["half_period"]
    t1 = mid_grid_step(s_peak)
    res = copper_plate_step(t1)
    t_from = 0.0 if dip == 0 else t1 + cf["s_star"] + cf["half_period"]
    exact = -1e3 * F_NOM * float(cf["dw"](s_peak))
    mhz, t = extrema.max_deviation(res, t_from)
    err = abs(mhz[0] - exact)
    print(f"max_deviation (dip {dip + 1}): {exact:.9f} mHz, dense off by {err:.2e} mHz")
    assert err < 1e-4
    assert abs(t[0] - (t1 + s_peak)) < 1e-6
    late = res.t >= t_from
    sampled = 1e3 * np.max(np.abs(res.f_hz[late, 0] - F_NOM))
    print(f"max_deviation (dip {dip + 1}): sampled off by {abs(sampled - exact):.3e} mHz")
    assert abs(sampled - exact) > 10 * err
    assert np.all(np.isnan(extrema.max_deviation(res, 11.0)))       # nothing after t_end


def test_extrema_fall_back_to_the_samples_without_dense_output():
    """Without ``dense=True`` the nadir is the lowest stored sample and its instant, exactly."""
    cf = closed_form()
    res = copper_plate_step(mid_grid_step(cf["s_star"]), dense=False)
    assert res.dense == []
    f, t = extrema.nadir(res)
    k = np.argmin(res.f_hz[:, 0])
    assert f[0] == res.f_hz[k, 0] and t[0] == res.t[k]
    assert res.on_grid([0.5, 1.5]).dense == []          # on_grid carries no dense output


# ---------------------------------------------------------------------------------------------
# generator trips on a small network
# ---------------------------------------------------------------------------------------------
def three_machines():
    """Meshed 3-bus case, one machine per bus (G1 slack at A), a load at every bus."""
    net = SimNetwork(["A", "B", "C"], [0, 1, 0], [1, 2, 2], [0.02, 0.03, 0.025],
                     [0.10, 0.12, 0.10], [0.010, 0.015, 0.010])
    mach = SimMachines(["G1", "G2", "G3"], [0, 1, 2], [0.20, 0.25, 0.30], [6.0, 4.0, 3.0],
                       [2.0, 1.5, 1.0], [0.15, 0.10, 0.20], [25.0, 20.0, 15.0], [0, 0, 0],
                       [3, 3, 3])
    PL = np.array([0.4, 0.3, 0.5])
    QL = 0.3 * PL
    init = initialize(net, mach, PL, QL, [0.5, 0.4, 0.3], [1.02, 1.01, 1.0], "G1")
    return net, mach, PL, QL, init


def losses(net, res):
    """Active AC line losses per output row: sum of S_ij + S_ji (Eqs. (1)-(2))."""
    V = res.V * np.exp(1j * res.theta)
    return np.array([sum(line_flows(net, v)).real.sum() for v in V])


def test_trip_outputs_power_balance_and_frequency():
    """Trip G3 (0.3 pu) at 1 s, primary control.  After it: G3's outputs are P_e = Q_e = P_m =
    P_r = 0, dw = f = NaN, delta frozen, online = 0 (two rows at 1 s: online, then not);
    G1 + G2 deliver the load plus the AC losses of the line flows (network solved to 1e-11:
    1e-9); the frequency falls to the steady state of the two survivors,
    ``dw_ss = (P_r0,1 + P_r0,2 - P_L - losses) / sum(D + 1/R over G1, G2)`` (Eqs. (19)-(20) at
    rest, the losses of the final flow)."""
    net, mach, PL, QL, init = three_machines()
    t_trip = 1.0
    res = simulate(net, mach, LoadProfile(PL, QL), init, "primary", t_end=15.0,
                   trips=[(t_trip, "G3")])
    k = np.flatnonzero(np.abs(res.t - t_trip) < 1e-12)
    assert k.size == 2
    np.testing.assert_array_equal(res.online[k], [[1, 1, 1], [1, 1, 0]])
    assert res.P_e[k[0], 2] == pytest.approx(0.3, abs=1e-9)           # still delivering its share
    after = res.t > t_trip - 1e-12
    after[k[0]] = False                                               # the right row on
    assert np.all(res.online[after, 2] == 0) and np.all(res.online[~after] == 1)
    for name in ("P_e", "Q_e", "P_m", "P_r"):
        assert np.all(getattr(res, name)[after, 2] == 0.0), name
    assert np.all(np.isnan(res.dw[after, 2])) and np.all(np.isnan(res.f_hz[after, 2]))
    assert np.all(res.delta[after, 2] == res.delta[k[0], 2])         # frozen
    assert np.all(np.isfinite(res.dw[:, :2]))
    loss = losses(net, res)
    np.testing.assert_allclose(res.P_e[after, :2].sum(axis=1), PL.sum() + loss[after], atol=1e-9)
    # dw_coi over the online machines only (weights M of G1, G2), computed independently
    w = mach.M[:2] / mach.M[:2].sum()
    np.testing.assert_allclose(res.dw_coi[after], res.dw[after, :2] @ w, rtol=0, atol=1e-15)
    assert res.dw_coi[-1] < -5e-3                                    # 0.3 pu lost: f falls
    dw_ss = (init.P_r0[:2].sum() - PL.sum() - loss[-1]) / (mach.D[:2] + mach.inv_R[:2]).sum()
    np.testing.assert_allclose(res.dw[-1, :2], dw_ss, atol=1e-7)     # seen 7e-9 at 15 s
    g = res.on_grid([t_trip - 0.005, t_trip])                        # right value at the trip
    np.testing.assert_array_equal(g.online, [[1, 1, 1], [1, 1, 0]])


def test_before_the_trip_the_run_is_bit_for_bit_the_run_without_it():
    """A load step at 0.5 s, G2 trips at 2 s.  Before 2 s (and at the left row of 2 s) every
    output equals the run without the trip, bit for bit.  The trip instant is a restart, where
    ``solve_ivp`` shortens its last step to end at 2 s; for both runs to take the same steps the
    reference restarts there too, through a load event at 2 s that repeats the loads in force
    (the two load profiles are identical).  Without that restart the reference differs only by
    the integrator's error (rtol 1e-8 on dw ~1e-3 pu: < 1e-9 pu)."""
    net, mach, PL, QL, init = three_machines()
    t_trip = 2.0
    loads = LoadProfile(PL, QL, [(0.5, 1.2 * PL, 1.2 * QL), (t_trip, 1.2 * PL, 1.2 * QL)])
    kw = dict(t_end=4.0, dense=True)
    tripped = simulate(net, mach, loads, init, "primary", trips=[(t_trip, 1)], **kw)
    plain = simulate(net, mach, loads, init, "primary", **kw)
    np.testing.assert_array_equal(tripped.t, plain.t)
    before = np.arange(np.flatnonzero(np.abs(plain.t - t_trip) < 1e-12)[0] + 1)
    for name in _SERIES:
        a, b = getattr(tripped, name), getattr(plain, name)
        assert np.array_equal(a[before], b[before]), name
    for name in ("online", "P_e", "dw_coi", "V"):                  # and then they differ
        assert not np.array_equal(getattr(tripped, name)[before[-1] + 1:],
                                  getattr(plain, name)[before[-1] + 1:]), name
    # G2's nadir happens before the trip, so it is the reference run's exact nadir
    assert extrema.nadir(plain)[1][1] < t_trip
    assert extrema.nadir(tripped)[0][1] == extrema.nadir(plain)[0][1]
    no_restart = simulate(net, mach, LoadProfile(PL, QL, loads.events[:1]), init, "primary",
                          t_end=t_trip)
    np.testing.assert_allclose(no_restart.dw, plain.dw[before], rtol=0, atol=1e-9)


def test_extrema_use_only_online_instants():
    """After a trip the machine has no frequency: its RoCoF windows end by its trip, a window
    longer than its online time and a deviation range after it give NaN; the survivors' exact
    nadir (after the trip) is the minimum of their dense output on a 10 us grid to within that
    grid's own sampling error (f'' (5 us)^2 / 2 < 1e-9 Hz)."""
    net, mach, PL, QL, init = three_machines()
    t_trip = 1.0
    res = simulate(net, mach, LoadProfile(PL, QL, [(0.3, 1.1 * PL, 1.1 * QL)]), init,
                   "primary", t_end=4.0, trips=[(t_trip, "G3")], dense=True)
    f, t = extrema.nadir(res)
    assert t[2] <= t_trip and np.all(t[:2] > t_trip) and np.all(f < F_NOM - 0.1)
    r, tr = extrema.rocof(res, 0.5)
    assert np.all(np.isfinite(r)) and tr[2] <= t_trip
    r, tr = extrema.rocof(res, 1.5)                                  # longer than G3 was online
    assert np.isnan(r[2]) and np.isnan(tr[2]) and np.all(np.isfinite(r[:2]))
    mhz, tm = extrema.max_deviation(res, 2.0)
    assert np.isnan(mhz[2]) and np.isnan(tm[2]) and np.all(mhz[:2] > 100.0)
    ng = mach.n_gen
    s = np.arange(t_trip, 2.0, 1e-5)
    fine = np.concatenate([sol(s[(s >= a) & (s < b)])[ng:ng + 2].T
                           for a, b, sol in res.dense if np.any((s >= a) & (s < b))])
    fine = F_NOM * (1 + fine.min(axis=0))
    assert np.all(f[:2] <= fine + 1e-12) and np.all(fine - f[:2] < 1e-9)


def test_agc_keeps_working_after_a_trip():
    """Continuous AGC (alpha 0.5 / 0.3 / 0.2) and G3 trips at 1 s: its share is lost, the
    survivors restore the frequency (slowest AGC pole ~ K_I beta (alpha_1 + alpha_2) /
    sum(D + 1/R of G1, G2) = 1.06 1/s: e^-31 after 29 s, so |dw| < 1e-6) and take the whole
    imbalance in the ratio of their alpha, 0.5 : 0.3 (P_r = P_r0 + alpha z); G3's P_r is 0."""
    net, mach, PL, QL, init = three_machines()
    agc = AGCSettings(alpha=[0.5, 0.3, 0.2], K_I=1.0)
    res = simulate(net, mach, LoadProfile(PL, QL), init, "agc", agc=agc, t_end=30.0,
                   max_step=0.05, trips=[(1.0, "G3")])
    assert np.max(np.abs(res.dw[-1, :2])) < 1e-6 and abs(res.dw_coi[-1]) < 1e-6
    assert np.all(res.P_r[res.online[:, 2] == 0, 2] == 0.0)
    inc = res.P_r[-1, :2] - init.P_r0[:2]
    np.testing.assert_allclose(inc / inc.sum(), [0.625, 0.375], atol=1e-9)
    loss = losses(net, res)[-1]
    assert res.P_e[-1].sum() == pytest.approx(PL.sum() + loss, abs=1e-9)


# ---------------------------------------------------------------------------------------------
# input checks and the unchanged default
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("trips, match", [
    ([(1.0, "G9")], "unknown generator 'G9'"),
    ([(1.0, 7)], "unknown generator 7"),
    ([(0.0, "G1")], "not inside the horizon"),
    ([(-1.0, "G1")], "not inside the horizon"),
    ([(2.0, "G1")], "not inside the horizon"),               # t_end = 2
    ([(float("nan"), "G1")], "not inside the horizon"),
    ([(0.5, "G1"), (1.0, "G1")], "tripped twice"),
    ([(0.5, "G1"), (1.0, "G2"), (1.5, 2)], "every machine"),
    ([(1.0,)], "pair"),
])
def test_trip_input_errors(trips, match):
    net, mach, PL, QL, init = three_machines()
    with pytest.raises(ValueError, match=match):
        simulate(net, mach, LoadProfile(PL, QL), init, "primary", t_end=2.0, trips=trips)


def test_default_keywords_change_nothing():
    """``trips=None, dense=False`` is the call without them, array for array; ``dense=True``
    keeps one continuous extension per segment and does not change any stored sample."""
    net, mach, PL, QL, init = three_machines()
    loads = LoadProfile(PL, QL, [(0.5, 1.2 * PL, 1.2 * QL)])
    base = simulate(net, mach, loads, init, "primary", t_end=2.0)
    same = simulate(net, mach, loads, init, "primary", t_end=2.0, trips=None, dense=False)
    dense = simulate(net, mach, loads, init, "primary", t_end=2.0, dense=True)
    for other in (same, dense):
        for name in ("t",) + _SERIES:
            assert np.array_equal(getattr(base, name), getattr(other, name)), name
    assert base.dense == [] and np.all(base.online == 1.0)
    assert [(a, b) for a, b, _ in dense.dense] == [(0.0, 0.5), (0.5, 2.0)]
