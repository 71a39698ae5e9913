"""First-order automatic voltage regulators (issue 27 item 2; docs/simulation.md).

A machine with an AVR (``SimMachines.avr_K`` > 0) has its EMF magnitude E as a state instead of the
classical model's constant::

    T_A dE/dt = K_A (V_ref - |V_t|) - E,      E_min <= E <= E_max (anti-windup: E stops at a limit),

|V_t| the magnitude of its bus voltage, V_ref = |V_t(0)| + E(0) / K_A so that t0 is an equilibrium
(a proportional regulator: the voltage settles K_A-fold closer to V_ref than without it).  It is
ANDES's SEXS on a GENCLS with TA = TB (the lead-lag then passes its input through): GENCLS's EMF
behind xd1 is the exciter's output vf, SEXS's LagAntiWindup is the lag above
(tests/sim/test_simulate_andes.py).  A t0 EMF outside [E_min, E_max] widens the range to it, as the
valve limits do.  A tripped machine's E is frozen with its other states.
"""
from __future__ import annotations

import numpy as np


class Exciters:
    """The AVRs of one run: which machines have one (``idx``), their place in the state vector
    (``iE``, after every other state), gains, time constants, limits and references."""

    def __init__(self, machines, init, k0: int):
        self.idx = np.flatnonzero(machines.has_avr)
        self.n = self.idx.size
        self.iE = slice(k0, k0 + self.n)
        self.K = machines.avr_K[self.idx]
        self.T = machines.avr_T[self.idx]
        E0 = init.E_mag[self.idx]
        self.lo = np.minimum(machines.E_min[self.idx], E0)
        self.hi = np.maximum(machines.E_max[self.idx], E0)
        self.bus = machines.bus_idx[self.idx]
        self.V_ref = np.abs(init.V[self.bus]) + E0 / self.K
        self.E0 = E0

    def y0(self) -> list[np.ndarray]:
        return [self.E0.copy()]

    def magnitudes(self, y: np.ndarray, E_const: np.ndarray) -> np.ndarray:
        """Every machine's EMF magnitude in the state ``y``: the AVR's E (within its limits) where it has
        one, the constant one elsewhere."""
        if not self.n:
            return E_const
        E = E_const.copy()
        E[self.idx] = np.clip(y[self.iE], self.lo, self.hi)
        return E

    def rates(self, y: np.ndarray, V: np.ndarray, on: np.ndarray) -> np.ndarray:
        """dE/dt of every AVR (0 at a limit it pushes against, and for a machine off line)."""
        E = np.clip(y[self.iE], self.lo, self.hi)
        rate = (self.K * (self.V_ref - np.abs(V[self.bus])) - E) / self.T
        rate = np.where(((E >= self.hi) & (rate > 0)) | ((E <= self.lo) & (rate < 0)), 0.0, rate)
        return np.where(on[self.idx], rate, 0.0)
