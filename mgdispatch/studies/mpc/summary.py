"""The typed ``mpc`` block of an mpc run's summary.json (docs/mpc.md, "Results"): the run's status
and counts, its settings, per strategy its totals and solve times, the real-time figures.
:class:`MpcSummary` is what :meth:`mgdispatch.studies.mpc.loop.MpcRun.summary` returns and what the CLI
and the report read; ``to_json()`` writes the block, key for key in its order, and
:meth:`MpcSummary.from_json` reads one back from a run folder's file, leniently (a block an earlier
mgdispatch, a killed run or a hand edit left: a field it lacks is None, its own fields are kept as
they are for the report to show or refuse)."""
from __future__ import annotations

import statistics
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def _get(d: Any, key: str, default: Any = None) -> Any:
    """``d[key]`` of a JSON object, ``default`` when ``d`` is not one or lacks the key (or holds null)."""
    v = d.get(key) if isinstance(d, dict) else None
    return default if v is None else v


@dataclass(frozen=True)
class SolveStats:
    """Solve times [s]: median, 95th percentile (nearest rank), largest, count, and how many exceed
    the budget (None where nothing was solved, or the file does not say)."""

    median: float | None = None
    p95: float | None = None
    max: float | None = None
    n: int | None = 0
    over_budget: int | None = 0

    @classmethod
    def of(cls, xs: list[float], budget: float) -> "SolveStats":
        if not xs:
            return cls()
        s = sorted(xs)
        p95 = s[min(len(s) - 1, max(0, int(np.ceil(0.95 * len(s))) - 1))]
        return cls(statistics.median(s), p95, s[-1], len(s), sum(x > budget for x in s))

    @classmethod
    def from_json(cls, d: Any) -> "SolveStats":
        return cls(*(_get(d, k) for k in ("median", "p95", "max", "n", "over_budget")))

    def to_json(self) -> dict[str, Any]:
        return {"median": self.median, "p95": self.p95, "max": self.max, "n": self.n, "over_budget": self.over_budget}


#: A strategy's totals (StrategySummary's fields between ``name`` and ``solve_s``), in the file's order.
TOTALS = ("cost_usd", "storage_cost_usd", "energy_MWh", "load_energy_MWh", "time_outside_band_s", "nadir_hz",
          "nadir_t_s", "peak_hz", "rocof_max_hz_s", "failed_solves")


@dataclass(frozen=True)
class StrategySummary:
    """One strategy over the run: its cost [$] (of it, the batteries' [$]), generated and load energy
    [MWh], time outside the frequency band [s], the lowest frequency (and when) and the highest [Hz]
    (None before any interval), the largest RoCoF [Hz/s], the failed solves and the solve times."""

    name: str | None = None
    cost_usd: float | None = None
    storage_cost_usd: float | None = None
    energy_MWh: float | None = None
    load_energy_MWh: float | None = None
    time_outside_band_s: float | None = None
    nadir_hz: float | None = None
    nadir_t_s: float | None = None
    peak_hz: float | None = None
    rocof_max_hz_s: float | None = None
    failed_solves: int | None = None
    solve_s: SolveStats = field(default_factory=SolveStats)

    @classmethod
    def from_json(cls, d: Any) -> "StrategySummary":
        return cls(_get(d, "name"), *(_get(d, k) for k in TOTALS), solve_s=SolveStats.from_json(_get(d, "solve_s")))

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, **{k: getattr(self, k) for k in TOTALS}, "solve_s": self.solve_s.to_json()}


@dataclass(frozen=True)
class MpcRunSettings:
    """What the run was: window and duration [s], the set-point and fast steps [s], the half-width of
    the counted frequency band [mHz], whether the baselines ran, the forecast (its describe()), the
    true profile's source, the LP engine; ``f_nom_hz`` only from a file that has it."""

    window_s: float | None = None
    duration_s: float | None = None
    dt_S: float | None = None
    dt_D: float | None = None
    f_band_mhz: float | None = None
    baselines: bool | None = None
    forecast: dict[str, Any] = field(default_factory=dict)
    profile: str | None = None
    engine: str | None = None
    f_nom_hz: float | None = None  # not written (case_info.f_nom_Hz is); read from a file that holds it

    @classmethod
    def from_json(cls, d: Any) -> "MpcRunSettings":
        fc = _get(d, "forecast", {})
        return cls(_get(d, "window_s"), _get(d, "duration_s"), _get(d, "dt_S"), _get(d, "dt_D"), _get(d, "f_band_mhz"),
                   _get(d, "baselines"), fc if isinstance(fc, dict) else {}, _get(d, "profile"), _get(d, "engine"),
                   _get(d, "f_nom_hz", _get(d, "f_nom_Hz")))

    def to_json(self) -> dict[str, Any]:
        out = {"window_s": self.window_s, "duration_s": self.duration_s, "dt_S": self.dt_S, "dt_D": self.dt_D,
               "f_band_mhz": self.f_band_mhz, "baselines": self.baselines, "forecast": dict(self.forecast),
               "profile": self.profile, "engine": self.engine}
        if self.f_nom_hz is not None:
            out["f_nom_hz"] = self.f_nom_hz
        return out


@dataclass(frozen=True)
class RealTime:
    """The real-time figures: the budget of a decision (one set-point interval) [s], the run's wall
    time [s] and the simulated time over it (None before any wall time)."""

    budget_s: float | None = None
    wall_s: float | None = None
    real_time_factor: float | None = None

    @classmethod
    def from_json(cls, d: Any) -> "RealTime":
        return cls(_get(d, "budget_s"), _get(d, "wall_s"), _get(d, "real_time_factor"))

    def to_json(self) -> dict[str, Any]:
        return {"budget_s": self.budget_s, "wall_s": self.wall_s, "real_time_factor": self.real_time_factor}


@dataclass(frozen=True)
class MpcSummary:
    """The ``mpc`` block: the run's status (complete, interrupted, failed, not started), the simulated
    time and where it stopped [s], intervals run and planned, the settings, the strategies (key ->
    StrategySummary, in the run's order), the real-time figures, the re-solve engine's rebuilds, its
    loss penalty, the notes."""

    status: str | None = None
    simulated_s: float | None = None
    stopped_at_s: float | None = None
    intervals: int | None = None
    intervals_planned: int | None = None
    settings: MpcRunSettings = field(default_factory=MpcRunSettings)
    strategies: dict[str, StrategySummary] = field(default_factory=dict)
    real_time: RealTime = field(default_factory=RealTime)
    rebuilds: list[Any] = field(default_factory=list)
    loss_penalty: float | None = None
    notes: list[str] = field(default_factory=list)

    @classmethod
    def from_json(cls, d: Any) -> "MpcSummary":
        st = _get(d, "strategies", {})
        rebuilds, notes = _get(d, "rebuilds", []), _get(d, "notes", [])
        return cls(_get(d, "status"), _get(d, "simulated_s"), _get(d, "stopped_at_s"), _get(d, "intervals"),
                   _get(d, "intervals_planned"), MpcRunSettings.from_json(_get(d, "settings")),
                   {str(k): StrategySummary.from_json(v) for k, v in st.items()} if isinstance(st, dict) else {},
                   RealTime.from_json(_get(d, "real_time")), list(rebuilds) if isinstance(rebuilds, list) else [],
                   _get(d, "loss_penalty"), [str(n) for n in notes] if isinstance(notes, list) else [])

    def to_json(self) -> dict[str, Any]:
        return {"status": self.status, "simulated_s": self.simulated_s, "stopped_at_s": self.stopped_at_s,
                "intervals": self.intervals, "intervals_planned": self.intervals_planned,
                "settings": self.settings.to_json(),
                "strategies": {k: s.to_json() for k, s in self.strategies.items()},
                "real_time": self.real_time.to_json(), "rebuilds": list(self.rebuilds),
                "loss_penalty": self.loss_penalty, "notes": list(self.notes)}
