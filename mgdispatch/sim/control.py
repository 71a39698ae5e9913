"""The set-point laws of the simulation: the LP's schedule, primary control, and the AGC.

:class:`SetpointSchedule` holds piecewise-constant set-points (Case 0's, from the LP);
:class:`AGCSettings` the single-area AGC of Case 1; :class:`SetpointLaw` gives P_r per mode
(``dynopf``, ``primary``, ``agc``) on each segment between restarts.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ._arrays import TIME_TOL, coi_weights, piecewise_at, piecewise_rows, vec as _vec

logger = logging.getLogger(__name__)


@dataclass
class AGCSettings:
    """Single-area AGC: ``ACE = beta*dw_COI``, ``dz/dt = -K_I*ACE``,
    ``P_r = P_r0 + alpha*(z - K_P*ACE)`` clipped to ``[P_min, P_max]`` (docs/simulation.md)."""

    alpha: np.ndarray
    K_I: float
    K_P: float = 0.0
    beta: float | None = None
    T_sample: float = 0.0
    z0: float = 0.0

    def __post_init__(self):
        self.alpha = _vec(self.alpha, None, "alpha")
        if np.any(self.alpha < 0) or abs(self.alpha.sum() - 1.0) > 1e-9:
            raise ValueError("AGCSettings.alpha must be >= 0 and sum to 1")
        if self.K_I < 0 or self.T_sample < 0:
            raise ValueError("AGCSettings: K_I and T_sample must be >= 0")



@dataclass
class SetpointSchedule:
    """Piecewise-constant set-points: row k of ``P_r`` (n_intervals x n_gen) applies on
    ``[times[k], times[k+1])``; the last row applies to the end."""

    times: np.ndarray
    P_r: np.ndarray

    def __post_init__(self):
        self.times, self.P_r = piecewise_rows("SetpointSchedule", self.times, self.P_r)

    def at(self, t: float) -> np.ndarray:
        return piecewise_at(self.times, self.P_r, t)



class SetpointLaw:
    """P_r per mode.  AGC: ``ACE = beta*dw_COI``, ``u = z - K_P*ACE``,
    ``P_r = clip(P_base + alpha*u, P_min, P_max)``; z integrates ``-K_I*ACE`` continuously (a
    state) or is updated at samples ``t_k = k*T_sample`` and held (sampled).  Anti-windup
    (conditional integration): z does not move up once every participating unit
    (alpha > 0) is at P_max (z >= z_hi), nor down once all are at P_min (z <= z_lo).

    After a generator trip (:meth:`set_online`) the ACE uses the centre-of-inertia speed of the
    machines still online, and the tripped unit no longer counts as a participant: its share
    ``alpha_g`` is simply lost (the survivors keep their own ``alpha``, so in steady state they
    pick up the whole imbalance through z, in the ratio of their ``alpha``).  The bias ``beta`` is
    a setting and stays as configured.  With no participating unit left online z holds."""

    def __init__(self, mode, machines, init, setpoints, agc):
        self.mode, self.sched, self.agc = mode, setpoints, agc
        self.P_min, self.P_max = machines.P_min, machines.P_max
        self.continuous = mode == "agc" and agc.T_sample == 0
        self.sampled = mode == "agc" and agc.T_sample > 0
        if mode == "primary":
            self.const = setpoints.P_r[0].copy() if setpoints is not None else init.P_r0.copy()
        else:
            self.const = init.P_r0.copy()
        self.z, self.u = 0.0, 0.0
        if agc is not None and mode == "agc":
            self.alpha = agc.alpha
            self.beta = (agc.beta if agc.beta is not None
                         else float(np.sum(machines.D + machines.inv_R)))
            self.M = machines.M
            self.wM = machines.M / machines.M.sum()
            self.z = float(agc.z0)
            self.part = self.alpha > 0
            if np.any((init.P_r0 < self.P_min - 1e-9) | (init.P_r0 > self.P_max + 1e-9)):
                logger.warning("AGC: initial set-points outside [P_min, P_max]; clipping them "
                               "moves the start off equilibrium")
        self.base = self.const
        self.Pr = self.const

    def set_online(self, mask):
        """Machines still connected (``mask`` true) after a trip: the AGC's centre of inertia
        and its participants are those machines (see the class docstring).  Other modes hold
        their set-points; a tripped unit's P_r is zeroed by the simulator's output."""
        if self.mode != "agc":
            return
        on = np.asarray(mask, dtype=bool)
        self.wM = coi_weights(self.M, on)
        self.part = (self.alpha > 0) & on

    def begin_segment(self, t, dw):
        """Set the values held on the segment starting at ``t`` (after the jump at ``t``)."""
        if self.mode == "dynopf" or (self.mode == "agc" and self.sched is not None):
            self.base = self.sched.at(t).copy()
        if self.mode != "agc":
            self.Pr = self.base
            return
        self._integrator_limits()
        if self.sampled:
            ace = self.ace(dw)
            if _is_multiple(t, self.agc.T_sample):
                self.z = self._clamped(self.z, -self.agc.K_I * ace * self.agc.T_sample)
                self.u = self.z - self.agc.K_P * ace
            self.Pr = np.clip(self.base + self.alpha * self.u, self.P_min, self.P_max)

    def _integrator_limits(self):
        """``z_hi`` / ``z_lo``: z at which every participating unit reaches P_max / P_min on this
        segment; with no participant online, ``z_hi = -inf`` and ``z_lo = +inf`` so z holds."""
        if not self.part.any():
            self.z_hi, self.z_lo = -np.inf, np.inf
            return
        a = self.alpha[self.part]
        self.z_hi = float(np.max((self.P_max - self.base)[self.part] / a))
        self.z_lo = float(np.min((self.P_min - self.base)[self.part] / a))

    def ace(self, dw):
        return self.beta * float(self.wM @ dw)

    def _clamped(self, z, dz):
        """Conditional integration: no move past z_hi upwards / z_lo downwards."""
        if dz > 0 and z + dz > self.z_hi:
            return max(z, self.z_hi)
        if dz < 0 and z + dz < self.z_lo:
            return min(z, self.z_lo)
        return z + dz

    def continuous_rate(self, dw, z):
        """(P_r, dz/dt) of the continuous AGC at state (dw, z)."""
        ace = self.ace(dw)
        Pr = np.clip(self.base + self.alpha * (z - self.agc.K_P * ace), self.P_min, self.P_max)
        dz = -self.agc.K_I * ace
        if (dz > 0 and z >= self.z_hi) or (dz < 0 and z <= self.z_lo):
            dz = 0.0
        return Pr, dz


def _is_multiple(t, T):
    k = round(t / T)
    return abs(t - k * T) <= TIME_TOL
