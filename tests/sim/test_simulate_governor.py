"""The governor's deadband and the prime mover's ramp rate (issue 27 item 2), on the single machine on a
copper plate of tests/sim/test_simulate_trips.py (M = 8, D = 2, tau = 0.5, 1/R = 20, load 0.6 pu, step
+0.15 pu at T1; P_e = the load exactly), against closed forms.

With x = P_m - P0 and s the time since the step::

    M dw' = x - dP - D dw,    tau x' = -x - inv_R db(dw),  |x'| <= ramp.

* Deadband b: db(dw) = dw + b below -b, so the steady state is D dw + inv_R (dw + b) = -dP:
  dw_ss = -(dP + inv_R b) / (D + inv_R).
* Ramp r: from the unlimited closed form until s0, where its rate -(x + inv_R dw) / tau reaches r;
  from there x = x(s0) + r (s - s0), and M dw' + D dw = x(s) - dP has the solution
  dw(s) = p(s) + (dw(s0) - p(s0)) e^{-D (s - s0) / M} with p(s) = (x(s) - dP) / D - r M / D^2
  (M p' + D p = x - dP), until the governor's own rate falls below r again.
Tolerances: the integrator keeps dw to ~1e-10 pu (rtol 1e-8); the clipped rate is not smooth at s0,
which costs accuracy at one step only: 1e-7 pu of dw (6e-6 Hz) is ample.
"""
import numpy as np
import pytest
from scipy.optimize import brentq

from mgdispatch.sim import LoadProfile, SimMachines, SimNetwork, initialize, simulate
from test_simulate_trips import D, DP, INV_R, M, P0, TAU, closed_form

T1 = 1.0


def run(t_end=8.0, **limits):
    net = SimNetwork(["1"], [], [], [], [], [])
    mach = SimMachines(["G"], [0], [0.25], [M], [D], [TAU], [INV_R], [0.0], [5.0], **limits)
    init = initialize(net, mach, [P0], [0.2], [P0], [1.0], "G")
    loads = LoadProfile([P0], [0.2], [(T1, [P0 + DP], [0.2])])
    return simulate(net, mach, loads, init, "primary", t_end=t_end, dense=True)


def test_the_deadband_moves_the_steady_state_by_inv_R_times_its_width():
    """b = 1e-3 pu (60 mHz): dw_ss = -(0.15 + 20e-3) / 22 = -7.727e-3 pu, against -6.818e-3 without it
    (at 20 s the oscillation has decayed to about 1e-10 pu: e^{-1.125 x 19} x 7e-3); the nadir is deeper too."""
    b = 1e-3
    res, free = run(t_end=20.0, deadband=[b]), run(t_end=20.0)
    expected = -(DP + INV_R * b) / (D + INV_R)
    assert res.dw[-1, 0] == pytest.approx(expected, abs=2e-7)
    assert free.dw[-1, 0] == pytest.approx(-DP / (D + INV_R), abs=2e-7)
    assert res.f_hz.min() < free.f_hz.min() - 0.01


def test_a_ramp_limit_follows_its_closed_form():
    """r = 0.06 pu/s (the unlimited governor's rate peaks at about 0.175 pu/s, 0.5 s after the step): the simulated speed on the
    limited stretch (from s0 to where the governor's own rate falls below r, both from the closed
    forms) within 1e-7 pu of the piecewise closed form, P_m rising at r exactly there."""
    r = 0.06
    cf = closed_form()
    dw1 = cf["dw"]

    def x1(s):  # P_m - P0 of the unlimited response: M dw' = x - dP - D dw
        h = 1e-6
        return M * (float(dw1(s + h)) - float(dw1(s - h))) / (2 * h) + DP + D * float(dw1(s))

    rate1 = lambda s: -(x1(s) + INV_R * float(dw1(s))) / TAU  # noqa: E731
    s0 = brentq(lambda s: rate1(s) - r, 1e-4, cf["s_star"])
    xs0, ws0 = x1(s0), float(dw1(s0))

    def x2(s):
        return xs0 + r * (s - s0)

    def dw2(s):
        p = lambda u: (x2(u) - DP) / D - r * M / D ** 2  # noqa: E731
        return p(s) + (ws0 - p(s0)) * np.exp(-D * (s - s0) / M)

    gov2 = lambda s: -(x2(s) + INV_R * dw2(s)) / TAU - r  # noqa: E731  (> 0 while the ramp binds)
    grid = np.linspace(s0 + 1e-3, 6.0, 6000)
    k = int(np.argmax(np.array([gov2(v) for v in grid]) < 0))
    assert k > 0  # the stretch ends inside the run
    s1 = brentq(gov2, grid[k - 1], grid[k])
    res = run(ramp=[r])
    s = res.t - T1
    on = (s > s0 + 0.02) & (s < s1 - 0.02)
    assert on.sum() > 50
    err = np.abs(res.dw[on, 0] - np.array([dw2(v) for v in s[on]]))
    print(f"ramp: s0 {s0:.4f} s, s1 {s1:.4f} s, max |dw - closed form| {err.max():.2e} pu")
    assert err.max() < 1e-7
    slope = np.diff(res.P_m[on, 0]) / np.diff(res.t[on])
    np.testing.assert_allclose(slope, r, rtol=0, atol=1e-6)
    assert np.all(np.diff(res.P_m[:, 0]) / np.maximum(np.diff(res.t), 1e-12) <= r + 1e-6)
