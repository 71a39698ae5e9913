"""mgdispatch.opf.exact_step: the exact step of one machine's linear dynamics (Eq. (X1)).

Checked against an independent integration of the same ODE (scipy's solve_ivp, DOP853 at rtol 1e-12)
with P^e moving linearly over the step and P^r held: the step is exact, so they agree to the
integrator's accuracy (1e-9)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mgdispatch.opf.exact_step import machine_step


@pytest.mark.parametrize("M,D,tau,inv_R", [(8.0, 2.0, 0.5, 20.0), (0.36, 0.0, 0.05, 0.0), (6.4, 20.0, 0.1, 54.0)])
def test_the_step_is_the_ode_over_one_step(M, D, tau, inv_R):
    omega_s, h = 2 * np.pi * 60, 0.05
    x0, Pe0, Pe1, Pr = np.array([0.1, -2e-3, 0.7]), 0.65, 0.8, 0.72
    c = machine_step(M, D, tau, inv_R, omega_s, h)

    def rhs(t, x):
        Pe = Pe0 + (Pe1 - Pe0) * t / h
        return [omega_s * x[1], (x[2] - D * x[1] - Pe) / M, (Pr - x[2] - inv_R * x[1]) / tau]

    ref = solve_ivp(rhs, (0.0, h), x0, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    ours = c.Phi @ x0 + c.a0 * Pe0 + c.a1 * Pe1 + c.r * Pr
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)


def test_the_steady_state_is_kept():
    """dw = 0, P_m = P^e = P^r is an equilibrium: the step leaves it where it is (delta too)."""
    c = machine_step(8.0, 2.0, 0.5, 20.0, 2 * np.pi * 60, 0.05)
    x = np.array([0.3, 0.0, 0.6])
    np.testing.assert_allclose(c.Phi @ x + (c.a0 + c.a1) * 0.6 + c.r * 0.6, x, atol=1e-15)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="M, tau, h > 0"):
        machine_step(0.0, 1.0, 0.5, 20.0, 377.0, 0.05)
