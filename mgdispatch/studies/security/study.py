"""The security study: the base case and every considered contingency, for the security-constrained
dynamics-aware OPF and for the paper's strategies without security constraints, each replayed in
the nonlinear simulation (docs/model.md, "Frequency security").

Strategies (:data:`STRATEGIES`):

* ``secure``: the security-constrained LP (:func:`mgdispatch.opf.security.solve_security`), built on
  the security LP's own grid (:func:`mgdispatch.opf.security.security_case`, system.security_lp); its
  base set-points, each scenario's corrective set-points and its load shedding (a preferential trip
  of the sheddable loads, ufls_delay after the event) drive the simulation;
* ``0``: Case 0's set-points (the dynamics-aware OPF without the limits), no shedding;
* ``1``, ``2``: the standard OPF's set-points with primary control and AGC (Case 1) or primary
  control only (Case 2), no shedding.

Every scenario is judged by the simulation: its nadir (exact, on the integrator's dense output,
:mod:`mgdispatch.sim.extrema`), RoCoF over rocof_window, and the largest deviation from
t + qss_time on, against the limits of the system sheet, each with the tolerance
:data:`TOLERANCE` (the verdict's margin; docs/validation.md for how close the LP comes).  The cost of a scenario
is Table II's cost of its simulated P_m plus its shed energy at the value of lost load.  The cost of
security is the secured base case's cost minus Case 0's, both simulated and counted on Case 0's fast grid.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ...data.case import Case
from ...data.profiles import fast_times
from ...opf.problem import Solution
from ...opf.security import (BASE_ID, Contingency, Limits, base_event_time, limits_of,
                            reactive_share, security_case, solve_security)
from ...sim import LoadProfile, SimResult, extrema, simulate
from ...sim.from_case import (agc_settings, initial_state, load_profile, lp_schedule, machines, network, storage,
                             storage_schedule, ufls_stages)
from ...stages import Stages
from . import traces as security_traces
from ..metrics import storage_cost, trajectory_cost, ufls_cost, ufls_operations
from ..paper.names import CASE_MODES, CASE_NAMES
from ..paper.cases import CaseResult, run_case_studies

log = logging.getLogger(__name__)

#: The strategies every scenario is simulated under (module docstring).
STRATEGIES = {"secure": "dynamics-aware OPF with security limits", "0": CASE_NAMES["0"], "1": CASE_NAMES["1"],
              "2": CASE_NAMES["2"]}

#: A limit counts as met in the simulation within these (Hz for the nadir, mHz for the quasi-steady
#: band, Hz/s for RoCoF): the margin of the simulated verdict for the integrator's and the network
#: solve's tolerances and the exact-extremum search.  Not the LP's accuracy: on the default security_lp =
#: fine its nadirs come within 5 mHz of the simulation on the bundled ship, on the paper's backward-Euler
#: grid (security_lp = case0) up to 80 mHz optimistic right after an unannounced event (docs/validation.md).
TOLERANCE = {"nadir_hz": 0.005, "qss_mhz": 5.0, "rocof_hz_s": 0.02}
#: How close [Hz] the LP's nadir sits to its limit when the limit binds (SecuritySummary.binding): the
#: solvers' feasibility tolerance on the (F1) rows is 1e-7 pu of frequency (6e-6 Hz); 0.1 mHz is above it
#: and far below any slack the optimum would leave
BINDS_HZ = 1e-4

#: The security loop (run_security_study): where the simulation breaks a limit the LP held, the LP's
#: limit of that scenario is tightened by the gap seen (LP minus simulation) plus TIGHTEN_EXTRA_BY in
#: the limit's unit, and the LP solved again, at most MAX_TIGHTENINGS times (so at most 1 +
#: MAX_TIGHTENINGS rounds of solve and simulate).  The extras are 40 % of each limit's verdict tolerance
#: (TOLERANCE: 5 mHz, 0.02 Hz/s, 5 mHz), so a tightened scenario lands inside the verdict's band.
MAX_TIGHTENINGS = 3
TIGHTEN_EXTRA_BY = {"nadir": 0.4 * TOLERANCE["nadir_hz"], "rocof": 0.4 * TOLERANCE["rocof_hz_s"],
                    "qss": 0.4 * TOLERANCE["qss_mhz"]}  # 2 mHz, 0.008 Hz/s, 2 mHz


@dataclass
class Outcome:
    """One scenario under one strategy: the simulation and what it is judged by."""

    scenario: str  # BASE_ID or a contingency id
    strategy: str
    sim: SimResult = field(repr=False)
    nadir_hz: float
    nadir_t_s: float
    rocof_hz_s: float | None
    qss_mhz: float | None
    shed_mw: float
    cost_usd: float
    secure: bool
    lp: LPJudgement | None = None  # the LP's own values (strategy "secure")
    #: the LP's own trajectory of the scenario (strategy "secure"): gen x t over the horizon, the base
    #: case's rows before the event (merged_gen); what studies.security.traces sets beside the simulation
    lp_gen: pd.DataFrame | None = field(default=None, repr=False)
    #: the under-frequency load-shedding stages that operated in the simulation (metrics.ufls_operations;
    #: None: the case has no stage in service); their shed energy is inside cost_usd
    ufls: list[dict[str, Any]] | None = None
    #: the lowest and highest bus voltage [pu] in the simulation from the event on, where the case has an
    #: AVR (voltage_range; None without one)
    voltage_pu: tuple[float, float] | None = None

    def to_json(self) -> dict[str, Any]:
        out = {"id": self.scenario, "nadir_hz": self.nadir_hz, "nadir_t_s": self.nadir_t_s,
               "rocof_hz_s": self.rocof_hz_s, "qss_mhz": self.qss_mhz, "shed_mw": self.shed_mw,
               "secure": self.secure, "cost_usd": self.cost_usd}
        if self.ufls is not None:
            out["ufls"] = self.ufls
        if self.voltage_pu is not None:
            out["v_min_pu"], out["v_max_pu"] = self.voltage_pu
        if self.lp is not None:
            out["lp"] = self.lp.to_json()
        return out


@dataclass
class SecurityStudy:
    """The security study's results (module docstring)."""

    limits: Limits
    contingencies: list[Contingency]
    dispatch: Solution  # the security LP's: its extension holds the scenarios (opf.security.ScenarioResults)
    cases: dict[str, CaseResult]
    outcomes: dict[str, list[Outcome]]  # strategy -> [base, contingencies...]
    timings_s: dict[str, float] = field(default_factory=dict)
    nadir_margin_hz: dict[str, float] = field(default_factory=dict)  # scenario -> the LP's f_min raised by
    rocof_margin_hz_s: dict[str, float] = field(default_factory=dict)  # scenario -> the LP's rocof_max lowered by
    qss_margin_mhz: dict[str, float] = field(default_factory=dict)  # scenario -> the LP's band narrowed by
    rounds: int = 1  # LP solves, each followed by the simulation of every scenario
    remaining_violation: dict[str, float | None] = field(default_factory=dict)  # limit -> beyond it, simulated
    #: every scenario's trajectories, the LP's beside the simulation's (studies.security.traces: table -> frame)
    traces: dict[str, pd.DataFrame] = field(default_factory=dict, repr=False)
    #: the case the security LP was built on and its scenarios judged on (opf.security.security_case)
    lp_case: Case | None = field(default=None, repr=False)

    @property
    def cost_of_security_usd(self) -> float:
        return self.outcomes["secure"][0].cost_usd - self.cases["0"].cost_usd

    def summary(self) -> "SecuritySummary":
        """The ``security`` block of summary.json."""
        r = self.dispatch.report
        return SecuritySummary(self.limits, dict(TOLERANCE), list(self.contingencies), list(self.outcomes["secure"]),
                               {k: list(v) for k, v in self.outcomes.items() if k != "secure"},
                               self.cost_of_security_usd, dict(self.nadir_margin_hz), r.objective, r.status, r.solver,
                               r.variables, r.constraints, r.soft_limits, r.solver_stats.get("iterations"),
                               dict(self.timings_s), list(r.warnings), dict(self.rocof_margin_hz_s),
                               dict(self.qss_margin_mhz), self.rounds, dict(self.remaining_violation),
                               lp_grid(self.lp_case) if self.lp_case is not None else {})


@dataclass(frozen=True)
class SecuritySummary:
    """What the security study found (the ``security`` block of summary.json): the limits and the
    verdict's tolerance, the contingencies, every scenario under the secured dispatch and under the
    baselines (strategy -> [base, contingencies...]), the cost of security, where the LP's f_min
    was raised, and the security LP's solve and size (whether its limits were priced, the solver's
    iterations)."""

    limits: Limits
    tolerance: dict[str, float]
    contingencies: list[Contingency]
    scenarios: list[Outcome]
    baselines: dict[str, list[Outcome]]
    cost_of_security_usd: float
    nadir_margin_hz: dict[str, float]
    objective: float
    status: str
    solver: str
    variables: int
    constraints: int
    soft_limits: bool | None
    iterations: Any
    timings_s: dict[str, float]
    warnings: list[str]
    rocof_margin_hz_s: dict[str, float] = field(default_factory=dict)
    qss_margin_mhz: dict[str, float] = field(default_factory=dict)
    rounds: int = 1
    remaining_violation: dict[str, float | None] = field(default_factory=dict)
    #: the security LP's fast grid: dt_D_s, discretization, fast_grid (system.security_lp)
    lp_grid: dict[str, Any] = field(default_factory=dict)

    def binding(self) -> list[str]:
        """The scenarios whose nadir limit binds the secured dispatch: the LP's nadir at f_min (plus the
        scenario's margin) within BINDS_HZ.  Empty without f_min."""
        if self.limits.f_min is None:
            return []
        return [o.scenario for o in self.scenarios if o.lp is not None
                and o.lp.nadir_hz <= self.limits.f_min + self.nadir_margin_hz.get(o.scenario, 0.0) + BINDS_HZ]

    def insecure_under(self, strategy: str) -> list[str]:
        """The scenarios the simulation finds not secure under ``strategy``'s set-points ("0", "1", "2")."""
        return [o.scenario for o in self.baselines.get(strategy, []) if not o.secure]

    def to_json(self) -> dict[str, Any]:
        lim = self.limits
        return {
            "limits": {"f_min_hz": lim.f_min, "rocof_max_hz_s": lim.rocof_max, "rocof_window_s": lim.rocof_window,
                       "qss_band_mhz": lim.qss_band_mhz, "qss_time_s": lim.qss_time, "ufls_delay_s": lim.ufls_delay},
            "tolerance": dict(self.tolerance),
            "contingencies": [{"id": c.id, "kind": c.kind, "element": c.element, "t_s": c.t,
                               "corrective": c.corrective_from is not None} for c in self.contingencies],
            "scenarios": [o.to_json() for o in self.scenarios],
            "baselines": {k: [o.to_json() for o in v] for k, v in self.baselines.items()},
            "cost_of_security_usd": self.cost_of_security_usd,
            "nadir_margin_hz": dict(self.nadir_margin_hz),
            "objective": self.objective, "status": self.status, "solver": self.solver,
            "variables": self.variables, "constraints": self.constraints, "soft_limits": self.soft_limits,
            "iterations": self.iterations, "timings_s": dict(self.timings_s), "warnings": list(self.warnings),
            "rocof_margin_hz_s": dict(self.rocof_margin_hz_s), "qss_margin_mhz": dict(self.qss_margin_mhz),
            "rounds": self.rounds, "remaining_violation": dict(self.remaining_violation),
            "lp_grid": dict(self.lp_grid),
        }


def lp_grid(lp_case: Case) -> dict[str, Any]:
    """The security LP's fast grid (summary.json ``security.lp_grid``)."""
    s = lp_case.settings
    return {"setting": str(s.get("security_lp", "fine")), "dt_D_s": float(s["dt_D"]),
            "discretization": str(s["discretization"]), "fast_grid": str(s["fast_grid"])}


def scenario_profile(case: Case, c: Contingency | None, shed_mw: dict[str, float] | None = None) -> LoadProfile:
    """The bus loads (pu) of a scenario as the simulator's LoadProfile: the base case's events
    (:func:`sim.from_case.load_profile` for the base case), the contingency's step or pulses, and the
    shed loads from the event plus ufls_delay on."""
    if c is None:
        return load_profile(case)
    if not shed_mw or not any(v > 0 for v in shed_mw.values()):
        return load_profile(case, c.row)
    S_base = float(case.settings["S_base"])
    t_shed = _t_shed(case, c)
    prof = load_profile(case, c.row, also=[t_shed])
    times = np.array([0.0] + [t for t, _, _ in prof.events])
    P, Q = np.vstack([prof.P0] + [p for _, p, _ in prof.events]), np.vstack([prof.Q0] + [q for _, _, q in prof.events])
    buses = list(case.buses.index)
    after = times >= t_shed - 1e-9
    for load, mw in shed_mw.items():
        j = buses.index(case.loads.at[load, "bus"])
        P[after, j] -= mw / S_base
        Q[after, j] -= reactive_share(case, load) * mw / S_base
    return LoadProfile(P0=P[0], Q0=Q[0], events=[(float(times[i]), P[i], Q[i]) for i in range(1, len(times))])


def voltage_range(mach, sim: SimResult, t_event: float) -> tuple[float, float] | None:
    """The lowest and highest bus voltage magnitude [pu] of a simulated scenario from its event on (its
    stored samples), where some machine of ``mach`` (the study's SimMachines) has an AVR (with constant
    EMFs the voltages only follow the network; the traces hold them either way); None otherwise."""
    if not mach.has_avr.any():
        return None
    V = sim.V[sim.t >= t_event - 1e-9]
    return float(V.min()), float(V.max())


def _judge(case: Case, lim: Limits, sim: SimResult, t_event: float) -> dict[str, Any]:
    """Nadir (and when), RoCoF and quasi-steady deviation of a simulated scenario from its event on,
    over the machines online, and the verdict against the limits within TOLERANCE."""
    f, t = extrema.nadir(sim, t_from=t_event)
    j = int(np.nanargmin(f))
    out = {"nadir_hz": float(f[j]), "nadir_t_s": float(t[j]), "rocof_hz_s": None, "qss_mhz": None}
    secure = lim.f_min is None or out["nadir_hz"] >= lim.f_min - TOLERANCE["nadir_hz"]
    r, _ = extrema.rocof(sim, lim.rocof_window, t_from=t_event)  # shown whether or not it is limited
    out["rocof_hz_s"] = float(np.nanmax(r))
    if lim.rocof_max is not None:
        secure &= out["rocof_hz_s"] <= lim.rocof_max + TOLERANCE["rocof_hz_s"]
    if lim.qss_band_mhz is not None and t_event + lim.qss_time < sim.t[-1]:  # else no instant to judge
        d, _ = extrema.max_deviation(sim, t_event + lim.qss_time)
        out["qss_mhz"] = float(np.nanmax(d))
        secure &= out["qss_mhz"] <= lim.qss_band_mhz + TOLERANCE["qss_mhz"]
    out["secure"] = bool(secure)
    return out


@dataclass(frozen=True)
class LPJudgement:
    """A scenario as the security LP sees it (its own linearized trajectory on the fast grid): the
    nadir [Hz], its priced violations per limit, the load it sheds [MW], RoCoF over rocof_window
    [Hz/s] (None: no window after the event), the quasi-steady deviation [mHz] (``qss_judged``: the
    limit is set; None: no instant after qss_time), the cost with the shed energy [$], and secure
    (no violation above 1e-6)."""

    nadir_hz: float
    violations: dict[str, float]
    shed_mw: float
    rocof_hz_s: float | None
    cost_usd: float
    secure: bool
    qss_mhz: float | None = None
    qss_judged: bool = False

    def to_json(self) -> dict[str, Any]:
        out = {"nadir_hz": self.nadir_hz, "violations": self.violations, "shed_mw": self.shed_mw,
               "rocof_hz_s": self.rocof_hz_s}
        if self.qss_judged:
            out["qss_mhz"] = self.qss_mhz
        out.update(cost_usd=self.cost_usd, secure=self.secure)
        return out


def _lp_judgement(case: Case, lim: Limits, gen: pd.DataFrame, t_event: float, viol: dict, shed: float,
                  shed_cost: float) -> LPJudgement:
    """The LP's own nadir, RoCoF and quasi-steady deviation of a scenario (merged fast-grid table)."""
    f = gen["f_Hz"].unstack("gen")
    after = f.loc[f.index >= t_event - 1e-9]
    nadir = float(np.nanmin(after.to_numpy()))
    if "f_mid_Hz" in gen:  # the exact step: the middle of every step from the event on (X2)
        mid = gen["f_mid_Hz"].unstack("gen")
        t = mid.index.to_numpy(dtype=float)
        nadir = min(nadir, float(np.nanmin(mid.loc[t >= t_event - 1e-9].to_numpy(), initial=np.inf)))
    dt = float(case.settings["dt_D"])
    w = int(round(lim.rocof_window / dt))
    arr = f.to_numpy()
    k0 = max(w, int(round(t_event / dt)))
    rates = np.abs(arr[k0:] - arr[k0 - w:arr.shape[0] - w]) / lim.rocof_window if arr.shape[0] > k0 else np.zeros((0, 1))
    rocof = float(np.nanmax(rates)) if rates.size else None
    qss = None
    if lim.qss_band_mhz is not None:
        late = f.loc[f.index >= t_event + lim.qss_time - 1e-9].to_numpy()
        qss = float(np.nanmax(np.abs(late - lim.f_nom)) * 1e3) if late.size else None
    S = case.settings
    cost = gen["cost"].groupby(level="t").sum().sum() * float(S["dt_D"]) / 3600.0
    return LPJudgement(nadir, viol, shed, rocof, float(cost + shed_cost), not any(v > 1e-6 for v in viol.values()),
                       qss, lim.qss_band_mhz is not None)


def merged_gen(base: pd.DataFrame, scen: pd.DataFrame, t_event: float) -> pd.DataFrame:
    """A scenario's gen x t (or storage x t) table over the whole horizon: the base's rows before its
    event, its own from the event on (a tripped machine has no rows after its trip)."""
    before = base[base.index.get_level_values("t") < t_event - 1e-9]
    return pd.concat([before, scen]).sort_index()


def _t_shed(case: Case, c: Contingency | None) -> float | None:
    """When a scenario's preferential trip (the LP's shedding) acts: ufls_delay after its event."""
    return None if c is None else c.t + float(case.settings["ufls_delay"])


def _shed_cost(case: Case, c: Contingency, shed_mw: dict[str, float]) -> float:
    """The shed energy of a scenario at the loads' value of lost load [$]."""
    s = case.settings
    t_shed = _t_shed(case, c)
    hours = max(0.0, float(s["T"]) - t_shed) / 3600.0
    return float(sum(float(case.loads.at[l, "voll"]) * mw * hours for l, mw in shed_mw.items() if mw > 0))


def _simulate(case, net, mach, bat, mode, init, loads, setpoints, c: Contingency | None,
              bat_setpoints=None, shed_mw: dict[str, float] | None = None) -> SimResult:
    """One scenario in the simulation, with its trip, on the fast grid and with the dense output the
    exact extrema need; the batteries ``bat`` follow ``bat_setpoints`` (from an LP's storage table),
    or are idle at set-point 0 without them (the standard OPF's cases)."""
    s = case.settings
    trips = [(c.t, c.tripped)] if c is not None and c.tripped is not None else None
    return simulate(net, mach, loads, init, mode, setpoints=setpoints,
                    agc=agc_settings(case) if mode == "agc" else None, t_end=float(s["T"]),
                    f_nom=float(s["f_nom"]), output_times=fast_times(case), trips=trips, dense=True,
                    storage=bat, storage_setpoints=bat_setpoints,
                    ufls=ufls_stages(case, None if c is None else c.row, shed_mw, _t_shed(case, c)))


def _secured(case: Case, lp_case: Case, lim: Limits, disp: Solution, first_event: float, net, mach,
             bats) -> list[Outcome]:
    """The base case and every scenario of a solved security LP, replayed in the simulation (``bats``:
    the batteries, sim.from_case.storage, or None).  ``lp_case`` is the case the LP was built on
    (opf.security.security_case): its fast grid is the simulation's output grid and the LP's judgement's;
    the cost is counted on ``case``'s grid, as the baselines' (a subset of the LP's instants)."""
    init = initial_state(lp_case, disp.results, net, mach)
    base, sc = disp.results.gen, disp.extension
    out = []
    for p, c in enumerate([None, *sc.contingencies]):
        t_event = first_event if c is None else c.t
        shed = {} if c is None else sc.shed_MW[p - 1]
        shed_total = float(sum(shed.values()))
        shed_cost = 0.0 if c is None else _shed_cost(case, c, shed)
        gen = base if c is None else merged_gen(base, sc.scenarios[p - 1].gen, c.t)
        table = disp.results.storage if c is None else merged_gen(disp.results.storage,
                                                                  sc.scenarios[p - 1].storage, c.t)
        trip = (c.t, c.tripped) if c is not None and c.tripped is not None else None
        sim = _simulate(lp_case, net, mach, bats, "dynopf", init, scenario_profile(lp_case, c, shed),
                        lp_schedule(lp_case, gen, init, trip), c, storage_schedule(lp_case, table) if bats else None,
                        shed)
        grid = sim.on_grid(fast_times(case))
        j = _judge(lp_case, lim, sim, t_event)
        lp = _lp_judgement(lp_case, lim, gen, t_event, sc.violations[p], shed_total, shed_cost)
        out.append(Outcome(BASE_ID if c is None else c.id, "secure", sim, j["nadir_hz"], j["nadir_t_s"],
                           j["rocof_hz_s"], j["qss_mhz"], shed_total,
                           trajectory_cost(case, grid.P_m) + storage_cost(case, grid) + shed_cost
                           + ufls_cost(case, sim, None if c is None else c.row, shed, _t_shed(case, c)),
                           j["secure"], lp, gen, ufls_operations(case, sim), voltage_range(mach, sim, t_event)))
    return out


def shortfalls(lim: Limits, secured: list[Outcome]) -> dict[str, dict[int, float]]:
    """Per limit ("nadir", "rocof", "qss"), position -> the gap between the LP's value and the simulated
    one, where the simulation breaks the limit (beyond TOLERANCE) and the LP's value is the better: the
    cut the next solve adds there (its limit tightened by that gap, run_security_study)."""
    out: dict[str, dict[int, float]] = {"nadir": {}, "rocof": {}, "qss": {}}
    for p, o in enumerate(secured):
        lp = o.lp
        if lp is None:
            continue
        if lim.f_min is not None and o.nadir_hz < lim.f_min - TOLERANCE["nadir_hz"] and lp.nadir_hz > o.nadir_hz:
            out["nadir"][p] = lp.nadir_hz - o.nadir_hz
        if (lim.rocof_max is not None and o.rocof_hz_s is not None and lp.rocof_hz_s is not None
                and o.rocof_hz_s > lim.rocof_max + TOLERANCE["rocof_hz_s"] and lp.rocof_hz_s < o.rocof_hz_s):
            out["rocof"][p] = o.rocof_hz_s - lp.rocof_hz_s
        if (lim.qss_band_mhz is not None and o.qss_mhz is not None and lp.qss_mhz is not None
                and o.qss_mhz > lim.qss_band_mhz + TOLERANCE["qss_mhz"] and lp.qss_mhz < o.qss_mhz):
            out["qss"][p] = o.qss_mhz - lp.qss_mhz
    return out


def tightened(margins: dict[str, dict[int, float]], gaps: dict[str, dict[int, float]]) -> dict[str, dict[int, float]]:
    """The cuts after a round: where :func:`shortfalls` found a gap, the limit tightened by that gap plus
    TIGHTEN_EXTRA_BY, never less than before.  The gap is measured against the LP of the round, which
    already had the earlier cut: taking the gap as locally constant, the new cut replaces the old one
    (adding them would count the earlier gap twice)."""
    out = {k: dict(v) for k, v in margins.items()}
    for limit, found in gaps.items():
        for p, gap in found.items():
            out.setdefault(limit, {})[p] = max(out.get(limit, {}).get(p, 0.0), gap + TIGHTEN_EXTRA_BY[limit])
    return out


def remaining_violation(lim: Limits, secured: list[Outcome]) -> dict[str, float | None]:
    """Per limit, how far the simulated scenarios go beyond it at most (0: held everywhere; None: not
    enforced): Hz below f_min, Hz/s above rocof_max, mHz outside the quasi-steady band."""
    def worst(values):
        return max([0.0, *[v for v in values if v is not None]])
    return {"nadir_hz": None if lim.f_min is None else worst(lim.f_min - o.nadir_hz for o in secured),
            "rocof_hz_s": None if lim.rocof_max is None else worst(
                None if o.rocof_hz_s is None else o.rocof_hz_s - lim.rocof_max for o in secured),
            "qss_mhz": None if lim.qss_band_mhz is None else worst(
                None if o.qss_mhz is None else o.qss_mhz - lim.qss_band_mhz for o in secured)}


def simulated_plant(case: Case):
    """The simulator's network, machines and batteries (None without) of ``case``."""
    net = network(case)
    return net, machines(case), storage(case, net)


@dataclass
class SecuredLoop:
    """What the security loop (:func:`secured_loop`) settled on: the security LP's last kept solve, its
    scenarios in simulation, the cuts (limit -> position -> margin), the rounds made minus one
    (``attempt``) and the time spent simulating."""

    dispatch: Solution
    secured: list[Outcome]
    margins: dict[str, dict[int, float]]
    attempt: int
    simulate_s: float

    @property
    def secure(self) -> bool:
        """Every scenario holds every limit in simulation, with the limits as the LP's hard rows."""
        return not self.dispatch.report.soft_limits and all(o.secure for o in self.secured)


def secured_loop(case: Case, lp_case: Case, lim: Limits, solver=None, method=None, tee: bool = False,
                 stages: Stages | None = None, loss_penalty: float | None = None, plant=None,
                 priced: bool = True) -> SecuredLoop:
    """The security loop of :func:`run_security_study` on ``lp_case`` (security_case of ``case``): solve,
    simulate every scenario under the secured dispatch, cut where the simulation breaks a limit the LP
    held, solve again (at most MAX_TIGHTENINGS cuts).  Warnings go to the dispatch's report.  ``plant``:
    the simulator's (network, machines, batteries) of ``case`` when the caller has built them; ``priced``:
    solve_security's (False: SolveError where the limits cannot hold as hard rows)."""
    stages = stages if stages is not None else Stages()
    first_event = base_event_time(case)
    net, mach, bats = plant if plant is not None else simulated_plant(case)
    margins: dict[str, dict[int, float]] = {"nadir": {}, "rocof": {}, "qss": {}}
    simulate_s = 0.0
    kept = None  # the last round with hard limits: (dispatch, outcomes, cuts, shortfalls, round)
    for attempt in range(1 + MAX_TIGHTENINGS):
        disp = solve_security(lp_case, solver=solver, method=method, tee=tee, stages=stages,
                              loss_penalty=loss_penalty, nadir_margin=margins["nadir"],
                              rocof_margin=margins["rocof"], qss_margin=margins["qss"], priced=priced)
        with stages("simulate", f"security: {len(disp.extension.contingencies) + 1} scenarios, the secured dispatch") as st:
            secured = _secured(case, lp_case, lim, disp, first_event, net, mach, bats)
        simulate_s += st.seconds
        gaps = shortfalls(lim, secured)
        short = {p for g in gaps.values() for p in g}
        if disp.report.soft_limits and kept is not None:
            # the cuts left no dispatch that meets the limits: the last round that met them as hard rows
            # stands (its simulated shortfalls stay reported), not a priced dispatch of tightened limits
            disp, secured, margins, gaps, attempt = kept
            short = {p for g in gaps.values() for p in g}
            disp.report.warnings.append("the LP with the tightened limits had to price them; the dispatch of the "
                                        "round before, with the limits as hard rows, is kept")
            break
        if not short or disp.report.soft_limits or attempt == MAX_TIGHTENINGS:
            break
        kept = (disp, secured, {k: dict(v) for k, v in margins.items()}, gaps, attempt)
        margins = tightened(margins, gaps)
        log.info("security: the LP's limits tightened: %s", {k: {p: round(m, 4) for p, m in v.items()}
                                                            for k, v in margins.items() if v})
    if short:
        disp.report.warnings.append("the simulation still breaks a limit the LP holds in "
                                    + ", ".join(secured[p].scenario for p in sorted(short))
                                    + f" after {attempt} tightening(s) of the LP's limits")
    return SecuredLoop(disp, secured, margins, attempt, simulate_s)


def run_security_study(case: Case, solver=None, method=None, tee: bool = False,
                       stages: Stages | None = None, cases: dict[str, CaseResult] | None = None) -> SecurityStudy:
    """Cases 0, 1, 2 (or ``cases`` already run), the security-constrained LP, and every scenario under
    every strategy in simulation (module docstring).

    The security loop: solve, simulate every scenario under the secured dispatch, and where the
    simulation breaks a limit that the LP held (its nadir, RoCoF or quasi-steady band: the LP's
    linearized trajectory is optimistic there), add the cut the simulation implies: that scenario's
    limit in the LP tightened by the gap between the LP's value and the simulated one (plus
    TIGHTEN_EXTRA_BY), the gap taken as locally constant (a later cut replaces an earlier one where it
    is larger: the gap is measured against the tightened LP); then solve again.  It stops when every
    scenario holds every limit in simulation, when the LP had to price its limits (no dispatch meets
    them; after a cut, the round before stands), or after MAX_TIGHTENINGS cuts; the summary reports the rounds, the cuts per scenario
    (``nadir_margin_hz``, ``rocof_margin_hz_s``, ``qss_margin_mhz``) and what the simulation still
    breaks (``remaining_violation``)."""
    stages = stages if stages is not None else Stages()
    cases = cases or run_case_studies(case, solver=solver, method=method, tee=tee, stages=stages)
    lim = limits_of(case)
    lp_case = security_case(case)
    c0 = cases["0"].dispatch.report
    first_event = base_event_time(case)
    net, mach, bats = simulated_plant(case)
    sub = stages.sub("security")
    loop = secured_loop(case, lp_case, lim, solver=solver, method=method, tee=tee, stages=sub,
                        loss_penalty=c0.loss_penalty, plant=(net, mach, bats))
    disp, secured, margins, attempt, simulate_s = loop.dispatch, loop.secured, loop.margins, loop.attempt, loop.simulate_s
    if c0.repairs:  # its widened loss domains are not carried over (only its loss_penalty)
        disp.report.warnings.append("Case 0's LP needed loss repairs (" + "; ".join(c0.repairs) + "); the security "
                             "LP starts from the workbook's loss domains, so its base case may differ from Case 0's")
    cons = disp.extension.contingencies
    outcomes: dict[str, list[Outcome]] = {"secure": secured, **{k: [] for k in ("0", "1", "2")}}
    with sub("simulate", f"security: {len(cons) + 1} scenarios under Cases 0, 1, 2") as st:
        inits = {key: initial_state(case, cases[key].dispatch.results, net, mach) for key in ("0", "1", "2")}
        # Case 0's batteries follow its LP; Cases 1 and 2 keep them idle (the standard OPF has none)
        bat_sched = {"0": storage_schedule(case, cases["0"].dispatch.results.storage) if bats else None}
        for c in [None, *cons]:
            t_event = first_event if c is None else c.t
            for key in ("0", "1", "2"):
                sched = cases[key].setpoints if key == "0" else None
                sim = _simulate(case, net, mach, bats, CASE_MODES[key], inits[key], scenario_profile(case, c), sched, c,
                                bat_sched.get(key))
                grid = sim.on_grid(fast_times(case))
                j = _judge(case, lim, sim, t_event)
                outcomes[key].append(Outcome(BASE_ID if c is None else c.id, key, sim, j["nadir_hz"], j["nadir_t_s"],
                                             j["rocof_hz_s"], j["qss_mhz"], 0.0,
                                             trajectory_cost(case, grid.P_m) + storage_cost(case, grid)
                                             + ufls_cost(case, sim, None if c is None else c.row),
                                             j["secure"], ufls=ufls_operations(case, sim),
                                             voltage_pu=voltage_range(mach, sim, t_event)))
        st.detail = f"security: {sum(o.secure for o in secured)} of {len(secured)} scenarios secure"
    timings = {**disp.report.timings_s, "simulate": simulate_s + st.seconds}
    names = [BASE_ID, *(c.id for c in cons)]
    study = SecurityStudy(lim, cons, disp, cases, outcomes, timings,
                          nadir_margin_hz={names[p]: m for p, m in margins["nadir"].items()},
                          rocof_margin_hz_s={names[p]: m for p, m in margins["rocof"].items()},
                          qss_margin_mhz={names[p]: m for p, m in margins["qss"].items()},
                          rounds=attempt + 1, remaining_violation=remaining_violation(lim, secured),
                          lp_case=lp_case)
    study.traces = security_traces.traces(study, case)
    return study
