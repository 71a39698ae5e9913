"""``mgdispatch mpc``: the dynamics-aware OPF as a receding-horizon controller, in closed loop with
the nonlinear simulator as the plant (docs/mpc.md).

Every set-point interval ``dt_S`` the controller measures the plant's state (frequency deviations,
rotor angles, mechanical powers, the batteries' injections and states of charge), re-solves the
dynamics-aware OPF over a window from that state with the forecast loads
(:class:`mgdispatch.opf.persistent.Dispatcher`, built once), applies the first interval's
set-points, and the plant (:class:`mgdispatch.sim.plant.Plant`) runs the interval with the true
loads.  The first decision is the paper's LP: the steady state at t0 chosen by the LP itself, from
which the plant starts (as Case 0 does).

The baselines run the same loop: the standard OPF re-dispatched every interval for the loads
forecast at its start, with primary control (``opf_primary``) and with primary control and the
AGC (``opf_agc``; the AGC integrator restarts from 0 at each re-dispatch: the new base points carry
what it had integrated).  Both start from the standard OPF's steady state at t0, as Cases 1 and 2;
batteries are idle there (set-point 0, droop and inertia only), as in Cases 1 and 2.

What each strategy's interval gives (cost, energy, frequency extremes, time outside the band,
RoCoF, solve time) goes to :class:`mgdispatch.studies.mpc.output.MpcWriter` interval by interval,
so memory stays flat over the run and an interrupted run leaves its results readable.
"""
from __future__ import annotations

import logging
import statistics
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import pandas as pd

from ...data.case import Case
from ...data.load_model import Profile
from ...data.profiles import fast_times
from ... import interrupts
from ...data.size import Counts, check_size, lp_size_issue
from ...errors import Issue, SolveError, WorkbookError
from ...limits import Limits, how_to_raise
from ...opf.params import MeasuredState
from ...opf.persistent import Dispatcher
from ...sim.from_case import agc_settings, initial_state, machines, network, storage
from ...sim.plant import Plant
from .forecast import Forecast
from ..metrics import throughput_cost, trajectory_cost
from .summary import MpcRunSettings, MpcSummary, RealTime, SolveStats, StrategySummary

log = logging.getLogger(__name__)

#: The strategies of a run, in report order, with their names.
STRATEGIES = {
    "mpc": "dynamics-aware OPF, receding horizon",
    "opf_agc": "standard OPF re-dispatched + primary control + AGC",
    "opf_primary": "standard OPF re-dispatched + primary control",
}


@dataclass
class MpcSettings:
    """A run: its window and duration [s] (multiples of dt_S), the forecast, the half-width of the
    frequency band [mHz] whose exits are counted, and whether the baselines run too.  The controller
    re-solves with Clarabel (HiGHS's warm-started dual simplex, the Dispatcher's other engine, ends
    "Not Set" on this LP: docs/mpc.md)."""

    window: float
    duration: float
    forecast: Forecast
    f_band_mhz: float = 100.0
    baselines: bool = True
    solver_options: dict[str, Any] = field(default_factory=dict)


def window_case(case: Case, window: float, truth: Profile, duration: float, forecast: Forecast | None = None) -> Case:
    """The case the window's LP is built from: horizon T = window, and the events sheet replaced by
    one event at t = 0 per load setting it to its largest value over the run (of the truth, and of
    what the forecast can believe: Forecast.peak_MW), so that the loss domains sized from the
    horizon's peak load (docs/decisions.md) cover the whole run.  The LP's loads are set from the
    forecast before every solve."""
    w = case.copy()
    w.settings["T"] = float(window)
    dt = float(case.settings["dt_D"])
    times = np.arange(int(round((duration + window) / dt))) * dt
    peak = np.zeros(len(case.loads))
    for k in range(0, len(times), 20_000):  # in chunks: the run may be hours of fast steps
        P, _ = truth.loads(case, times[k:k + 20_000])
        peak = np.maximum(peak, P.max(axis=0))
        if forecast is not None:
            peak = np.maximum(peak, forecast.peak_MW(times[k:k + 20_000], P.max(axis=0)))
    base = case.loads["P_d"].to_numpy(float) * float(case.settings["load_scale"])
    rows = [{"event": f"peak_{n}", "t": 0.0, "load_id": lid, "scale_P": float(peak[n] / base[n]),
             "scale_Q": float(peak[n] / base[n]), "notes": ""}
            for n, lid in enumerate(case.loads.index) if base[n] > 0 and peak[n] > base[n]]
    ev = case.events.iloc[0:0]
    if rows:
        ev = pd.DataFrame(rows).set_index("event")[list(case.events.columns)]
    w.tables["events"] = ev
    return w


def check_run_size(case: Case, settings: MpcSettings, limits: Limits | None = None) -> None:
    """WorkbookError before anything is built for a run of more set-point intervals than the limit
    ``mpc_intervals``, or whose window's LP would exceed the LP memory limit (the case's own T is
    checked when it is read; the window is the run's horizon)."""
    limits = limits or Limits.current()
    n = int(round(settings.duration / float(case.settings["dt_S"])))
    issues = []
    if n > limits.mpc_intervals:
        issues.append(Issue("mpc", None, f"a duration of {settings.duration:g} s is {n} set-point intervals, more "
                                         f"than the limit of {limits.mpc_intervals}; {how_to_raise('mpc_intervals')}"))
    w = case.copy()
    w.settings["T"] = float(settings.window)
    lp = lp_size_issue(w.settings, Counts.of(w), "case0", limits=limits)  # the window's LP is a Case 0 LP
    issues += [Issue("mpc", None, f"the window's LP (T = window = {settings.window:g} s): {i.message}")
               for i in check_size(w, limits) + ([lp] if lp else []) if i.severity == "error" and i.sheet == "system"]
    if issues:
        raise WorkbookError(issues, path=case.source)


def solve_stats(xs: list[float], budget: float) -> SolveStats:
    """Median, 95th percentile (nearest rank), largest, count, and how many exceed ``budget`` [s]."""
    return SolveStats.of(xs, budget)


class _Strategy:
    """One strategy's plant and its running totals."""

    def __init__(self, key: str, plant: Plant, slack: tuple[int, float]):
        self.key, self.plant = key, plant
        self.slack = slack  # (index of the reference unit, its t0 loss mismatch [pu]) added to its set-point
        self.totals = {"cost_usd": 0.0, "storage_cost_usd": 0.0, "energy_MWh": 0.0, "load_energy_MWh": 0.0,
                       "time_outside_band_s": 0.0, "nadir_hz": np.inf, "nadir_t_s": None, "peak_hz": -np.inf,
                       "rocof_max_hz_s": 0.0, "failed_solves": 0}
        self.solve_s: list[float] = []
        self.P_r = None  # the set-points held this interval [pu]
        self.P_b_r = None
        self.pending = None  # the decision for the coming interval (Results), None after a failed solve
        self.pending_s = 0.0  # its solve time [s]
        self.failure = ""  # the failed solve's message
        self.lp_P_e0 = None  # the decision's P^e at t0 [pu] (controller)
        self.P_e_gap = 0.0  # against the plant right after t0 [MW]
        self.projected_MW = 0.0  # how far a battery's measured state was moved into its limits
        self.last = None  # the interval just run: (row, trajectory), counted by commit

    def commit(self, row: dict[str, Any], traj: pd.DataFrame, writer) -> None:
        """Count an interval every strategy has run into the totals (and hand it to ``writer``): an
        interruption inside an interval leaves no strategy counting it."""
        tot = self.totals
        for k in ("cost_usd", "storage_cost_usd", "energy_MWh", "load_energy_MWh", "time_outside_band_s"):
            tot[k] += row[k]
        tot["rocof_max_hz_s"] = max(tot["rocof_max_hz_s"], row["rocof_max_hz_s"])
        tot["peak_hz"] = max(tot["peak_hz"], row["peak_hz"])
        if row["nadir_hz"] < tot["nadir_hz"]:
            tot["nadir_hz"], tot["nadir_t_s"] = row["nadir_hz"], row["nadir_t_s"]
        tot["failed_solves"] += row["status"] == "failed"
        self.solve_s.append(row["solve_s"])
        if writer is not None:
            writer.add(row, traj)

    def summary(self, budget: float) -> StrategySummary:
        tot = dict(self.totals)
        tot["nadir_hz"] = None if not np.isfinite(tot["nadir_hz"]) else tot["nadir_hz"]
        tot["peak_hz"] = None if not np.isfinite(tot["peak_hz"]) else tot["peak_hz"]
        return StrategySummary(STRATEGIES[self.key], **tot, solve_s=solve_stats(self.solve_s, budget))


class MpcRun:
    """The loop of a run (module docstring); :meth:`run` steps it to the end, or to an interruption,
    handing each interval to ``writer`` and calling ``progress`` about every 2 s of wall time."""

    def __init__(self, case: Case, truth: Profile, settings: MpcSettings, writer=None,
                 progress: Callable[[dict], None] | None = None, limits: Limits | None = None):
        self.case, self.truth, self.s = case, truth, settings
        self.writer, self.progress = writer, progress
        c = case.settings
        self.dt_D, self.dt_S, self.S_base = float(c["dt_D"]), float(c["dt_S"]), float(c["S_base"])
        self.per = int(round(self.dt_S / self.dt_D))
        self.n_intervals = int(round(settings.duration / self.dt_S))
        check_run_size(case, settings, limits)
        if len(case.ufls):  # sim.plant steps RunState.segment without relays (docs/simulation.md)
            log.warning("mgdispatch mpc: the plant does not simulate the ufls sheet's %d relay stage(s); "
                        "the cases and the security study do", len(case.ufls))
        self.wcase = window_case(case, settings.window, truth, settings.duration, settings.forecast)
        self.lp_times = fast_times(self.wcase)
        self.gens = list(case.generators.index)
        self.ref = self.gens.index(case.ref_gen)
        self.net, self.mach = network(case), machines(case)
        self.bat = storage(case, self.net)
        self.bat_ids = [] if self.bat is None else list(self.bat.ids)
        self.f_nom = float(c["f_nom"])
        self.band = settings.f_band_mhz * 1e-3
        self.strategies: dict[str, _Strategy] = {}
        self.n = 0
        self.wall_s = 0.0
        self.status = "not started"
        self.stopped_at_s = 0.0
        self.notes: list[str] = []

    # ------------------------------------------------------------------ the loads

    def _window_loads(self, n: int, t0: float) -> tuple[np.ndarray, np.ndarray]:
        """The forecast bus loads [MW] over the window from ``t0``; the first fast step is the load
        measured at t0 (the truth in force then), whatever the forecast model."""
        P, Q = self.s.forecast.loads(n, t0, t0 + self.lp_times)
        P0, Q0 = self.truth.bus_loads(self.case, np.array([t0]))
        P[0], Q[0] = P0[0], Q0[0]
        return P, Q

    def _truth(self, t0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        times = t0 + np.arange(self.per) * self.dt_D
        P, Q = self.truth.bus_loads(self.case, times)
        return times, P / self.S_base, Q / self.S_base

    # ------------------------------------------------------------------ set-up (decision 0)

    def _start(self, P: np.ndarray | None = None, Q: np.ndarray | None = None) -> None:
        """Decision 0 (the steady LP for the first window's loads ``P``, ``Q`` [MW]; computed when not
        given), the plants at its t0, the controller's measured-state Dispatcher and the baselines'."""
        opts = self.s.solver_options
        if P is None:
            P, Q = self._window_loads(0, 0.0)
        steady = Dispatcher(self.wcase, options=opts)
        steady.set_loads(P, Q)
        first = steady.solve()
        self.first_solve_s = first.report.total_s()
        res = first.results
        loads0 = (P[0] / self.S_base, Q[0] / self.S_base)
        init = initial_state(self.wcase, res, self.net, self.mach, loads0=loads0)
        P_b_r0 = self._battery_setpoints(res)
        plant = Plant(self.net, self.mach, init, "dynopf", storage=self.bat, f_nom=self.f_nom,
                      P_b_r0=P_b_r0)
        mpc = _Strategy("mpc", plant, (self.ref, init.slack_mismatch))
        mpc.pending = res  # decision 0 is made: apply it in interval 0
        mpc.pending_s = self.first_solve_s
        mpc.lp_P_e0 = res.gen.xs(0.0, level="t")["P_e"].reindex(self.gens).to_numpy(float)
        self.strategies["mpc"] = mpc
        # the angle frame: the LP's rotor angles at t0 against the plant's (a constant offset per unit:
        # the linearized network's angles differ from the AC ones at the same powers)
        lp_delta0 = res.gen.xs(0.0, level="t")["delta"].reindex(self.gens).to_numpy(float)
        self.delta_offset = lp_delta0 - init.delta
        self.delta_ref0 = float(init.delta[self.ref])
        self.dispatcher = Dispatcher(self.wcase, measured=MeasuredState.from_results(res, 0.0), options=opts,
                                     electrical_limits=False, prime_mover_band=True,
                                     keep_penalty=True)
        del steady
        if self.s.baselines:
            self.opf = Dispatcher(self.wcase, dynamics=False, options=opts)
            self.opf.set_loads(P[:1], Q[:1])
            t = time.perf_counter()
            ores = self.opf.solve().results
            opf_s = time.perf_counter() - t
            oinit = initial_state(self.wcase, ores, self.net, self.mach, loads0=loads0)
            for key, mode in (("opf_agc", "agc"), ("opf_primary", "dynopf")):
                p = Plant(self.net, self.mach, oinit, mode, agc=agc_settings(self.case) if mode == "agc" else None,
                          storage=self.bat, f_nom=self.f_nom)
                st = _Strategy(key, p, (self.ref, oinit.slack_mismatch))
                st.pending, st.pending_s = ores, opf_s
                self.strategies[key] = st

    def _battery_setpoints(self, res) -> np.ndarray | None:
        if self.bat is None:
            return None
        first = res.storage.xs(0.0, level="t")
        first.index = [str(b) for b in first.index]
        return first.loc[self.bat_ids, "P_b_r"].to_numpy(float)

    # ------------------------------------------------------------------ one decision

    def measured(self, st: _Strategy) -> MeasuredState:
        """The plant's state as the LP's initial state: dw and P_m as they are (a P_m outside its
        unit's range is Eq. (M1)'s); the rotor angles in the LP's frame (the t0 offset added, the
        reference unit's drift taken out); the batteries' injection and state of charge within their
        limits (the simulator clips at them; how far a value was moved, in MW, is ``st.projected_MW``)."""
        x = st.plant.state()
        delta = x.delta - x.delta[self.ref] + self.delta_offset + self.delta_ref0
        P_b, SoC, moved = x.P_b, x.SoC, 0.0
        if self.bat is not None:
            P_b = np.clip(x.P_b, -self.bat.P_ch_max, self.bat.P_dis_max)
            SoC = np.clip(x.SoC, self.bat.SoC_min, self.bat.SoC_max)
            moved = float(np.max(np.abs(P_b - x.P_b), initial=0.0) * self.S_base)
        st.projected_MW = moved
        g = self.gens
        return MeasuredState(dict(zip(g, x.dw.tolist())), dict(zip(g, delta.tolist())), dict(zip(g, x.P_m.tolist())),
                             dict(zip(self.bat_ids, P_b.tolist())), dict(zip(self.bat_ids, SoC.tolist())))

    def _decide_mpc(self, P: np.ndarray, Q: np.ndarray, st: _Strategy) -> None:
        """The controller's decision from the plant's state with the window's loads ``P``, ``Q`` [MW]."""
        self.dispatcher.set_loads(P, Q)
        self.dispatcher.set_state(self.measured(st))
        t = time.perf_counter()
        try:
            r = self.dispatcher.solve()
            st.pending, st.pending_s = r.results, time.perf_counter() - t
            st.lp_P_e0 = r.results.gen.xs(0.0, level="t")["P_e"].reindex(self.gens).to_numpy(float)
        except SolveError as exc:
            st.pending, st.pending_s = None, time.perf_counter() - t
            st.failure = str(exc)

    def _decide_opf(self, P: np.ndarray, Q: np.ndarray) -> None:
        """The baselines' re-dispatch for the load at the window's start (``P[0]``, ``Q[0]``, measured)."""
        self.opf.set_loads(P[:1], Q[:1])
        t = time.perf_counter()
        try:
            r, failure = self.opf.solve().results, ""
        except SolveError as exc:
            r, failure = None, str(exc)
        s = time.perf_counter() - t
        for key in ("opf_agc", "opf_primary"):
            st = self.strategies[key]
            st.pending, st.pending_s, st.failure = r, s, failure

    def _apply(self, st: _Strategy, forecast_total: np.ndarray) -> dict[str, Any]:
        """The pending decision's first-interval set-points (the previous ones held when its solve
        failed), and the interval on the plant; returns the interval's row."""
        res = st.pending
        status, message = "ok", ""
        if res is None:
            status, message = "failed", st.failure
        else:
            gen0 = res.gen.xs(0.0, level="t")
            P_r = gen0["P_r"].reindex(self.gens).to_numpy(float).copy()
            P_r[st.slack[0]] += st.slack[1]
            st.P_r = P_r
            st.P_b_r = self._battery_setpoints(res) if st.key == "mpc" else None
        t0 = self.n * self.dt_S
        t1 = (self.n + 1) * self.dt_S
        times, P, Q = self._truth(t0)
        # the AGC restarts from 0 only under new base points (a failed re-dispatch holds both)
        sim = st.plant.advance(t1, st.P_r, times, P, Q, P_b_r=st.P_b_r, reset_agc=st.key == "opf_agc" and res is not None)
        if st.key == "mpc":  # the LP's P^e at t0 against the plant's right after t0 (the loads of t0 in force)
            st.P_e_gap = (float(np.max(np.abs(st.lp_P_e0 - sim.P_e[0])) * self.S_base) if res is not None
                          else float("nan"))
        return self._account(st, sim, times, P, forecast_total, status, message)

    # ------------------------------------------------------------------ what an interval gives

    def _account(self, st, sim, times, P_pu, forecast_total, status, message) -> dict[str, Any]:
        case, f_nom = self.case, self.f_nom
        grid = sim.on_grid(times)
        cost = trajectory_cost(case, grid.P_m)
        bat_cost = throughput_cost(case, grid.P_b, grid.storage_ids) if grid.storage_ids else 0.0
        rocof = f_nom * (sim.P_m - sim.P_e - self.mach.D * sim.dw) / self.mach.M
        f = sim.f_hz
        i, j = np.unravel_index(int(np.argmin(f)), f.shape)
        dt = st.plant.output_dt
        a, b = times[0], times[0] + self.dt_S
        uni = sim.on_grid(np.arange(int(np.ceil(a / dt - 1e-9)), int(np.ceil(b / dt - 1e-9))) * dt)
        outside = float(np.any(np.abs(uni.f_hz - f_nom) > self.band, axis=1).sum() * dt)
        energy = float(grid.P_m.sum() * self.S_base * self.dt_D / 3600.0)
        load_energy = float(P_pu.sum() * self.S_base * self.dt_D / 3600.0)
        row = {"strategy": st.key, "interval": self.n, "t_s": float(a), "status": status, "message": message,
               "solve_s": float(st.pending_s), "cost_usd": cost + bat_cost, "storage_cost_usd": bat_cost,
               "energy_MWh": energy, "load_energy_MWh": load_energy, "nadir_hz": float(f[i, j]),
               "nadir_t_s": float(sim.t[i]), "peak_hz": float(np.max(f)),
               "rocof_max_hz_s": float(np.max(np.abs(rocof))), "time_outside_band_s": outside,
               "f_end_hz": float(f_nom * (1.0 + sim.dw_coi[-1])),
               "lp_P_e_gap_MW": float(st.P_e_gap), "state_projected_MW": float(st.projected_MW)}
        traj = {"strategy": st.key, "t": times, "f_coi_hz": f_nom * (1.0 + grid.dw_coi),
                "f_min_hz": grid.f_hz.min(axis=1), "f_max_hz": grid.f_hz.max(axis=1),
                "P_load_MW": P_pu.sum(axis=1) * self.S_base, "P_forecast_MW": forecast_total}
        for k, g in enumerate(self.gens):
            traj[f"P_m[{g}]"] = grid.P_m[:, k] * self.S_base
            traj[f"P_r[{g}]"] = grid.P_r[:, k] * self.S_base
        for k, bid in enumerate(grid.storage_ids):
            traj[f"P_b[{bid}]"] = grid.P_b[:, k] * self.S_base
            traj[f"SoC[{bid}]"] = grid.SoC[:, k]
        st.last = (row, pd.DataFrame(traj))
        return row

    # ------------------------------------------------------------------ the loop

    def run(self) -> "MpcRun":
        """Step to the end of the duration (or until interrupted: the KeyboardInterrupt propagates
        after :attr:`status` and :attr:`stopped_at_s` are set and the writer has what was done)."""
        wall0 = time.perf_counter()
        last_report = wall0
        self.status = "running"
        try:
            while self.n < self.n_intervals:
                P, Q = self._window_loads(self.n, self.n * self.dt_S)  # once per interval, for every decision
                if not self.strategies:
                    self._start(P, Q)
                elif self.n > 0:
                    self._decide_mpc(P, Q, self.strategies["mpc"])
                    if self.s.baselines:
                        self._decide_opf(P, Q)
                fc_mpc, fc_P = P[:self.per].sum(axis=1), P
                for st in self.strategies.values():
                    self._apply(st, fc_mpc if st.key == "mpc" else np.repeat(fc_P[:1].sum(axis=1), self.per))
                with interrupts.deferred():  # counted and written once every strategy has run it, all or none
                    for st in self.strategies.values():
                        st.commit(*st.last, self.writer)
                    self.n += 1
                self.stopped_at_s = self.n * self.dt_S
                now = time.perf_counter()
                self.wall_s = now - wall0
                if self.writer is not None:
                    self.writer.maybe_flush()
                if self.progress and (now - last_report >= 2.0 or self.n == self.n_intervals):
                    last_report = now
                    self.progress(self.progress_info())
            self.status = "complete"
        except KeyboardInterrupt:
            self.status = "interrupted"
            raise
        finally:
            self.wall_s = time.perf_counter() - wall0
        return self

    def progress_info(self) -> dict[str, Any]:
        sim_t = self.n * self.dt_S
        mpc = self.strategies.get("mpc")
        xs = mpc.solve_s if mpc else []
        return {"t_s": sim_t, "duration_s": self.s.duration, "interval": self.n, "intervals": self.n_intervals,
                "real_time_factor": sim_t / self.wall_s if self.wall_s > 0 else None,
                "solve_median_s": statistics.median(xs) if xs else None, "solve_max_s": max(xs) if xs else None}

    def summary(self) -> MpcSummary:
        """The ``mpc`` block of summary.json."""
        budget = self.dt_S
        sim_t = self.n * self.dt_S
        return MpcSummary(
            self.status, sim_t, self.stopped_at_s, self.n, self.n_intervals,
            MpcRunSettings(self.s.window, self.s.duration, self.dt_S, self.dt_D, self.s.f_band_mhz, self.s.baselines,
                           self.s.forecast.describe(), self.truth.source, "clarabel"),
            {k: st.summary(budget) for k, st in self.strategies.items()},
            RealTime(budget, self.wall_s, sim_t / self.wall_s if self.wall_s > 0 else None),
            list(getattr(getattr(self, "dispatcher", None), "rebuilds", [])),
            float(self.dispatcher.instance.loss_penalty.value) if hasattr(self, "dispatcher") else None,
            self.notes)
