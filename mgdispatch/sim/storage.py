"""Battery energy storage behind a converter, with fast frequency response (numpy only).

Per battery ``b``, per-unit on the system base (``S_base`` MVA), time in seconds; the LP states
exactly the same law (docs/model.md, "Storage")::

    tau_b dP_b/dt = P_b_r(t) - K_b dw_coi - M_b d(dw_coi)/dt - P_b         (converter lag)
    P_inj         = clip(P_b, lo, hi)                                       (delivered)
                    hi = P_dis_max, or 0 once SoC <= SoC_min
                    lo = -P_ch_max, or 0 once SoC >= SoC_max
    dSoC/dt       = -(max(P_inj, 0) / eta_dis + min(P_inj, 0) * eta_ch) / E_max

- ``P_b`` is the converter's state, ``P_b_r`` its set-point, piecewise constant over the
  set-point intervals (:class:`StorageSchedule`, like the generators' ``P_r``), ``K_b`` [pu] the
  frequency droop (``-K_b`` pu of injection per pu of frequency deviation, like a governor's
  ``1/R``), ``M_b`` [pu s] the virtual inertia (like a machine's ``M``), ``tau_b`` [s] the lag of
  measurement and current control.
- Anti-windup: ``dP_b/dt = 0`` while ``P_b >= hi`` and the right-hand side pushes up, or
  ``P_b <= lo`` and it pushes down (conditional integration; ``P_b`` may sit beyond a limit that
  moved under it, e.g. ``hi`` falling to 0 at ``SoC_min``: it then delivers the limit and only
  moves back when the right-hand side turns).
- ``SoC`` is a share of ``E_max``; ``E_max`` here is in pu s (``E_max[MWh] * 3600 / S_base``), so
  ``dSoC/dt`` is in 1/s.  ``eta_ch`` is the energy stored per energy drawn, ``eta_dis`` the
  energy delivered per energy taken from the cells.
- The measured frequency is the centre-of-inertia speed of the machines online,
  ``dw_coi = sum_g M_g dw_g / sum_g M_g`` (the same weights as ``SimResult.dw_coi``), and
  ``d(dw_coi)/dt = sum_g (P_m,g - P_e,g - D_g dw_g) / sum_g M_g`` (Eq. (19)) from the same
  right-hand-side evaluation: ``P_b`` is a state, so there is no algebraic loop.  The LP has no
  bus frequency (one frequency per machine, and their COI), so neither has the battery here: no
  phase-locked loop, no bus-angle derivative.
- ``P_inj`` is a constant-power injection at the battery's bus at unity power factor: the
  network sees the bus's active load minus ``P_inj`` (several batteries at one bus add up).
- Initial state: ``P_b(0) = P_b_r(0)`` (at rest, ``dw = 0``) and ``SoC(0) = SoC_0``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._arrays import piecewise_at, piecewise_rows, vec as _vec

_PARAMS = ("P_dis_max", "P_ch_max", "E_max", "SoC_min", "SoC_max", "SoC_0", "eta_ch", "eta_dis",
           "tau_b", "K_b", "M_b")


@dataclass
class SimStorage:
    """Batteries on the system base (see the module docstring for the law).

    ``bus``: index into the network's buses (:class:`SimNetwork` order); ``P_dis_max``,
    ``P_ch_max`` [pu]; ``E_max`` [pu s] (= MWh * 3600 / S_base); ``SoC_min``, ``SoC_max``, ``SoC_0``
    shares of ``E_max``; ``eta_ch``, ``eta_dis`` in (0, 1]; ``tau_b`` [s] > 0; ``K_b`` [pu] and
    ``M_b`` [pu s] >= 0.  ValueError, naming the battery, for a wrong shape, a non-finite value or
    a value out of range (``0 <= SoC_min <= SoC_0 <= SoC_max <= 1``)."""

    ids: list
    bus: np.ndarray
    P_dis_max: np.ndarray
    P_ch_max: np.ndarray
    E_max: np.ndarray
    SoC_min: np.ndarray
    SoC_max: np.ndarray
    SoC_0: np.ndarray
    eta_ch: np.ndarray
    eta_dis: np.ndarray
    tau_b: np.ndarray
    K_b: np.ndarray
    M_b: np.ndarray

    def __post_init__(self):
        self.ids = [str(i) for i in self.ids]
        n = len(self.ids)
        if len(set(self.ids)) != n:
            raise ValueError(f"SimStorage: duplicate battery ids in {self.ids}")
        self.bus = _vec(self.bus, n, "SimStorage.bus", int)
        if np.any(self.bus < 0):
            raise ValueError(f"SimStorage: battery {self.ids[int(np.argmax(self.bus < 0))]!r}: "
                             "bus index must be >= 0")
        for name in _PARAMS:
            setattr(self, name, _vec(getattr(self, name), n, f"SimStorage.{name}"))
        checks = (
            ("P_dis_max", lambda x: x >= 0, ">= 0"), ("P_ch_max", lambda x: x >= 0, ">= 0"),
            ("E_max", lambda x: x > 0, "> 0"),
            ("SoC_min", lambda x: (x >= 0) & (x <= 1), "in [0, 1]"),
            ("SoC_max", lambda x: (x >= self.SoC_min) & (x <= 1), "in [SoC_min, 1]"),
            ("SoC_0", lambda x: (x >= self.SoC_min) & (x <= self.SoC_max),
             "in [SoC_min, SoC_max]"),
            ("eta_ch", lambda x: (x > 0) & (x <= 1), "in (0, 1]"),
            ("eta_dis", lambda x: (x > 0) & (x <= 1), "in (0, 1]"),
            ("tau_b", lambda x: x > 0, "> 0"), ("K_b", lambda x: x >= 0, ">= 0"),
            ("M_b", lambda x: x >= 0, ">= 0"),
        )
        for name, ok, what in checks:
            x = getattr(self, name)
            bad = ~(np.isfinite(x) & ok(x))
            if bad.any():
                k = int(np.argmax(bad))
                raise ValueError(f"SimStorage: battery {self.ids[k]!r}: {name} must be finite and "
                                 f"{what} (got {x[k]!r})")

    @property
    def n(self) -> int:
        return len(self.ids)

    def limits(self, SoC):
        """``(lo, hi)`` per battery at state of charge ``SoC``: ``hi = P_dis_max`` (0 once
        ``SoC <= SoC_min``), ``lo = -P_ch_max`` (0 once ``SoC >= SoC_max``)."""
        hi = np.where(SoC <= self.SoC_min, 0.0, self.P_dis_max)
        lo = np.where(SoC >= self.SoC_max, 0.0, -self.P_ch_max)
        return lo, hi

    def injection(self, P_b, SoC):
        """The delivered injection ``P_inj = clip(P_b, lo, hi)`` [pu]."""
        lo, hi = self.limits(SoC)
        return np.minimum(np.maximum(P_b, lo), hi)

    def soc_rate(self, P_inj):
        """``dSoC/dt`` [1/s] for the delivered injection ``P_inj``."""
        return -(np.maximum(P_inj, 0.0) / self.eta_dis
                 + np.minimum(P_inj, 0.0) * self.eta_ch) / self.E_max

    def rates(self, P_b, SoC, P_b_r, dw_coi, ddw_coi):
        """``(dP_b/dt, dSoC/dt, P_inj)`` at the state ``(P_b, SoC)``, set-points ``P_b_r`` and the
        measured ``dw_coi`` and ``d(dw_coi)/dt`` (module docstring; anti-windup included)."""
        lo, hi = self.limits(SoC)
        P_inj = np.minimum(np.maximum(P_b, lo), hi)
        dP = (P_b_r - self.K_b * dw_coi - self.M_b * ddw_coi - P_b) / self.tau_b
        dP = np.where(((P_b >= hi) & (dP > 0)) | ((P_b <= lo) & (dP < 0)), 0.0, dP)
        return dP, self.soc_rate(P_inj), P_inj

    def bus_injection(self, P_inj, n_bus: int) -> np.ndarray:
        """Per bus (length ``n_bus``) the sum of the injections ``P_inj`` of its batteries."""
        out = np.zeros(n_bus)
        np.add.at(out, self.bus, np.asarray(P_inj, dtype=float))
        return out


@dataclass
class StorageSchedule:
    """Piecewise-constant battery set-points: row k of ``P_b_r`` (n_intervals x n_b, pu) applies
    on ``[times[k], times[k+1])``; the last row applies to the end (like
    :class:`~mgdispatch.sim.control.SetpointSchedule`).  ``times`` [s] start at 0 and increase."""

    times: np.ndarray
    P_b_r: np.ndarray

    def __post_init__(self):
        self.times, self.P_b_r = piecewise_rows("StorageSchedule", self.times, self.P_b_r)
        if not np.all(np.isfinite(self.P_b_r)):
            raise ValueError("StorageSchedule.P_b_r must be finite")

    def at(self, t: float) -> np.ndarray:
        """The set-points in force at ``t`` (a boundary at ``t_k`` applies for t >= t_k)."""
        return piecewise_at(self.times, self.P_b_r, t)
