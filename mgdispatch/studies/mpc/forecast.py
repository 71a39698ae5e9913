"""What the receding-horizon controller believes the loads will be (docs/mpc.md, "Forecasts").

The plant always sees the truth (a :class:`~mgdispatch.data.load_model.Profile`); the controller
sees a forecast made at each decision instant ``t0`` for the instants of its window:

* ``perfect``: the truth itself;
* ``persistence``: the load measured at ``t0`` (the truth in force then) held over the window;
* ``noise``: the truth lagged by ``delay`` and scaled per load by ``max(0, 1 + bias + sigma e)``, with ``e``
  standard normal, one draw per load and set-point interval of the window, from a generator seeded
  by ``(seed, decision number)``: a rerun draws the same errors, and with ``sigma = bias = delay = 0``
  the forecast is the truth, bit for bit;
* ``profile``: a second profile given by the user.

Loads are per load [MW, MVAr] on the window's instants, summed per bus as the truth's are
(:func:`mgdispatch.data.load_model.loads_per_bus`: the LP's ``P_d``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...data.case import Case
from ...data.load_model import Profile, loads_per_bus

#: The forecast models (``mpc`` setting ``forecast``).
FORECASTS = ("perfect", "persistence", "noise", "profile")


@dataclass
class Forecast:
    """A forecast model of :data:`FORECASTS` over the truth (and, for ``profile``, the user's second
    profile).  ``sigma``, ``bias`` [share of the load] and ``delay`` [s] are the noise model's."""

    case: Case
    truth: Profile
    kind: str = "perfect"
    sigma: float = 0.0
    bias: float = 0.0
    delay: float = 0.0
    seed: int = 0
    other: Profile | None = None

    def __post_init__(self):
        if self.kind not in FORECASTS:
            raise ValueError(f"forecast must be one of {FORECASTS}, not {self.kind!r}")
        if self.kind == "profile" and self.other is None:
            raise ValueError("forecast 'profile' needs the second profile")
        self._per = int(round(self.case.settings["dt_S"] / self.case.settings["dt_D"]))

    def loads(self, n: int, t0: float, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bus loads [MW, MVAr] (len(times) x buses) believed at decision ``n`` (instant ``t0``)
        for ``times`` (the window's fast grid, from ``t0`` on)."""
        times = np.asarray(times, dtype=float)
        if self.kind == "perfect":
            return self.truth.bus_loads(self.case, times)
        if self.kind == "profile":
            return self.other.bus_loads(self.case, times)
        if self.kind == "persistence":
            P0, Q0 = self.truth.bus_loads(self.case, np.array([float(t0)]))
            return np.repeat(P0, len(times), axis=0), np.repeat(Q0, len(times), axis=0)
        lagged = np.maximum(times - self.delay, 0.0) if self.delay else times
        P, Q = self.truth.loads(self.case, lagged)
        f = self.factors(n, len(times), P.shape[1])
        return loads_per_bus(self.case, P * f, Q * f)

    def factors(self, n: int, steps: int, n_loads: int) -> np.ndarray:
        """The noise model's multipliers ``1 + bias + sigma e`` (steps x loads) of decision ``n``: one
        draw per load and set-point interval of the window, held over its fast steps."""
        intervals = -(-steps // self._per)
        e = np.random.default_rng([int(self.seed), int(n)]).standard_normal((intervals, n_loads))
        f = np.maximum(1.0 + self.bias + self.sigma * e, 0.0)  # a load is never forecast below 0
        return np.repeat(f, self._per, axis=0)[:steps]

    def peak_MW(self, times: np.ndarray, truth_peak: np.ndarray) -> np.ndarray:
        """Per load, an upper bound of what this forecast can believe over ``times`` [MW], given the
        truth's largest value there (``truth_peak``): the second profile's largest value, or the
        truth's times 1 + bias + 4 sigma (the noise model)."""
        if self.kind == "profile":
            return self.other.loads(self.case, times)[0].max(axis=0)
        return truth_peak * max(1.0, 1.0 + self.bias + 4.0 * self.sigma) if self.kind == "noise" else truth_peak

    def describe(self) -> dict:
        out = {"kind": self.kind}
        if self.kind == "noise":
            out.update(sigma=self.sigma, bias=self.bias, delay_s=self.delay, seed=self.seed)
        if self.kind == "profile":
            out["profile"] = self.other.source
        return out
