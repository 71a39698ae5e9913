"""The exact step of one machine's linear dynamics (discretization = exact; docs/model.md, Eq. (X1)).

Per machine, Eqs. (18)-(20) are linear in the state x = (delta, dw, P_m) with the inputs P^e and P^r:

    dx/dt = A x + b_e P^e + b_r P^r,
    A = [[0, omega_s, 0], [0, -D/M, 1/M], [0, -inv_R/tau, -1/tau]],  b_e = (0, -1/M, 0),  b_r = (0, 0, 1/tau).

Over one fast step of length h, with P^r held (a set-point is constant over its interval) and P^e
linear between its values at the step's ends (a first-order hold: exact where P^e moves linearly,
as after a load step on a single bus, where it is constant), the solution is exactly

    x(t + h) = Phi x(t) + a0 P^e(t) + a1 P^e(t + h) + r P^r,

with Phi = exp(A h) and a0, a1, r read off the exponential of an augmented matrix (C. F. Van Loan,
"Computing integrals involving the matrix exponential", IEEE Trans. Automatic Control 23(3), 1978):
the state (x, v, w, p) with v = P^e, v' = w (the slope, constant over the step), w' = 0 and the
constant p = P^r.  Unlike backward Euler or the trapezoidal rule it has no error of its own on the
machine's own modes (swing, governor): what is left is how far P^e, which the network ties to every
machine's angle, departs from a line within the step."""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import expm


@dataclass(frozen=True)
class ExactStep:
    """x(t + h) = Phi x(t) + a0 P^e(t) + a1 P^e(t + h) + r P^r, x = (delta, dw, P_m)."""

    Phi: np.ndarray  # 3 x 3
    a0: np.ndarray   # 3
    a1: np.ndarray   # 3
    r: np.ndarray    # 3


@lru_cache(maxsize=4096)
def machine_step(M: float, D: float, tau: float, inv_R: float, omega_s: float, h: float,
                 within: float = 1.0) -> ExactStep:
    """The exact step of length ``h`` of one machine (module docstring); M, tau, h > 0.  ``within`` in
    (0, 1]: the state at t + within h instead (P^e on the same line between its values at t and
    t + h: ``a1`` still multiplies P^e(t + h)), what the LP's nadir reads inside a step (Eq. (X2)).
    Memoized: the LP asks for it once per row with the same numbers (the arrays are read-only)."""
    if not (M > 0 and tau > 0 and h > 0):
        raise ValueError(f"machine_step needs M, tau, h > 0 (M = {M}, tau = {tau}, h = {h})")
    if not 0.0 < within <= 1.0:
        raise ValueError(f"machine_step: within must be in (0, 1], not {within}")
    aug = np.zeros((6, 6))
    aug[:3, :3] = [[0.0, omega_s, 0.0], [0.0, -D / M, 1.0 / M], [0.0, -inv_R / tau, -1.0 / tau]]
    aug[1, 3] = -1.0 / M   # b_e: P^e = v
    aug[3, 4] = 1.0        # v' = w
    aug[2, 5] = 1.0 / tau  # b_r: P^r = p, constant
    E = expm(aug * (within * h))
    slope = E[:3, 4] / h   # w = (P^e(t + h) - P^e(t)) / h
    out = ExactStep(Phi=E[:3, :3].copy(), a0=E[:3, 3] - slope, a1=slope.copy(), r=E[:3, 5].copy())
    for a in (out.Phi, out.a0, out.a1, out.r):
        a.setflags(write=False)
    return out
