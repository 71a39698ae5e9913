"""The paper's three case studies (Section IV), each checked in the nonlinear simulation.

* Case 0: the dynamics-aware OPF (Case 0 LP); its set-points P_r, piecewise constant over
  T^S, drive the simulation (``dynopf`` mode).
* Case 1: the standard OPF's set-points, primary governor control and an AGC (``agc`` mode).
* Case 2: the standard OPF's set-points and primary control only (``primary`` mode).

The cost of a case is ``sum_k sum_g C_g(P_m,g(t_k)) dt^D / 3600`` with Table II's quadratic
cost and the simulated P_m in MW on the fast grid T^D; for Case 0 the LP-predicted cost is
reported beside it.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from .case import Case
from .dispatch import Dispatch, solve_opf
from .profiles import event_times, fast_times
from .progress import silent
from .results import quadratic_cost_rate
from .simdata import agc_settings, initial_state, load_profile, machines, network
from .simulate import SetpointSchedule, SimResult, simulate

log = logging.getLogger(__name__)

NAMES = {"0": "dynamics-aware OPF", "1": "standard OPF + primary control + AGC", "2": "standard OPF + primary control"}
MODES = {"0": "dynopf", "1": "agc", "2": "primary"}


@dataclass
class CaseResult:
    """One case study: the simulation, its cost and frequency metrics, and the LP behind it."""

    key: str
    sim: SimResult
    grid: SimResult
    cost_usd: float
    metrics: pd.DataFrame
    dispatch: Dispatch
    setpoints: SetpointSchedule | None = None
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return NAMES[self.key]

    def summary(self) -> dict[str, Any]:
        m = self.metrics
        out: dict[str, Any] = {
            "name": self.name,
            "mode": MODES[self.key],
            "cost_usd": self.cost_usd,
            "nadir_hz": m["nadir_hz"].to_dict(),
            "nadir_t_s": m["nadir_t_s"].to_dict(),
            "rocof_max_hz_s": m["rocof_max_hz_s"].to_dict(),
            "df_T_mhz": m["df_T_mhz"].to_dict(),
            "settling_s": {g: (None if np.isnan(v) else v) for g, v in m["settling_s"].items()},
            "timings_s": self.timings_s,
        }
        if self.key == "0":
            s = self.dispatch.results.summary
            out.update(cost_lp_usd=s["cost_usd"], objective=s["objective"], status=s["status"], solver=s["solver"],
                       variables=s["variables"], constraints=s["constraints"], warnings=s["warnings"],
                       lp_formulation=s["lp_formulation"])
        else:
            out["opf_status"] = self.dispatch.results.summary["status"]
        return out


def trajectory_cost(case: Case, P_m_pu: np.ndarray) -> float:
    """sum_k sum_g C_g(P_m[k, g]) dt^D / 3600 in $, P_m on the fast grid (time x gen, pu)."""
    rate = quadratic_cost_rate(case, P_m_pu, list(case.generators.index))
    return float(rate.sum() * case.settings["dt_D"] / 3600.0)


def frequency_metrics(case: Case, sim: SimResult) -> pd.DataFrame:
    """Per generator: nadir (Hz) and its time, largest |RoCoF| (Hz/s), deviation at T (mHz),
    settling time (s after the first event) into +- settle_band (NaN if it never settles)."""
    f_nom = case.settings["f_nom"]
    band = case.settings["settle_band"] * 1e-3
    M = case.generators["M"].to_numpy()
    D = case.generators["D"].to_numpy()
    # d(dw)/dt from the swing equation (19): exact at every stored instant, including right after a step
    rocof = f_nom * (sim.P_m - sim.P_e - D * sim.dw) / M
    events = event_times(case)
    t_event = events[0] if events else 0.0
    rows = {}
    for j, g in enumerate(case.generators.index):
        f = sim.f_hz[:, j]
        i = int(np.argmin(f))
        outside = np.abs(f - f_nom) > band
        if outside[-1]:
            settle = np.nan
        elif outside.any():
            settle = float(sim.t[np.nonzero(outside)[0][-1]] - t_event)
        else:
            settle = 0.0
        rows[g] = dict(nadir_hz=float(f[i]), nadir_t_s=float(sim.t[i]), rocof_max_hz_s=float(np.max(np.abs(rocof[:, j]))),
                       df_T_mhz=float((f[-1] - f_nom) * 1e3), settling_s=settle)
    return pd.DataFrame.from_dict(rows, orient="index").rename_axis("gen")


def _simulate(case: Case, key: str, dispatch: Dispatch, schedule_from_lp: bool, progress=None) -> CaseResult:
    progress = progress or silent()
    progress.start("simulate", f"Case {key}: {NAMES[key]} ({MODES[key]} mode)")
    t0 = time.perf_counter()
    net, mach = network(case), machines(case)
    init = initial_state(case, dispatch.results, net, mach)
    gens = list(case.generators.index)
    slack = gens.index(case.ref_gen)
    setpoints = None
    if schedule_from_lp:
        P_r = dispatch.results.gen["P_r"].unstack("gen")[gens]
        per = int(round(case.settings["dt_S"] / case.settings["dt_D"]))
        P_r = P_r.to_numpy()[::per].copy()
        # the reference unit absorbs the AC-vs-linearized loss difference at t0 in every interval
        P_r[:, slack] += init.slack_mismatch
        times = np.arange(len(P_r)) * case.settings["dt_S"]
        setpoints = SetpointSchedule(times=times, P_r=P_r)
    mode = MODES[key]
    grid_t = fast_times(case)
    sim = simulate(net, mach, load_profile(case), init, mode, setpoints=setpoints,
                   agc=agc_settings(case) if mode == "agc" else None, t_end=float(case.settings["T"]),
                   f_nom=float(case.settings["f_nom"]), output_times=grid_t)
    grid = sim.on_grid(grid_t)
    cost = trajectory_cost(case, grid.P_m)
    timings = {"simulate": time.perf_counter() - t0}
    progress.done("simulate", timings["simulate"], f"Case {key}: ${cost:.4f}")
    return CaseResult(key, sim, grid, cost, frequency_metrics(case, sim), dispatch, setpoints, timings)


def case0(case: Case, dispatch: Dispatch | None = None, progress=None, **solve_kw) -> CaseResult:
    """Case 0: the dynamics-aware OPF's set-points applied in the simulation."""
    dispatch = dispatch or solve_opf(case, progress=progress, **solve_kw)
    return _simulate(case, "0", dispatch, schedule_from_lp=True, progress=progress)


def case1(case: Case, opf: Dispatch | None = None, progress=None, **solve_kw) -> CaseResult:
    """Case 1: standard OPF set-points, primary control and the workbook's AGC."""
    opf = opf or solve_opf(case, dynamics=False, progress=progress, **solve_kw)
    return _simulate(case, "1", opf, schedule_from_lp=False, progress=progress)


def case2(case: Case, opf: Dispatch | None = None, progress=None, **solve_kw) -> CaseResult:
    """Case 2: standard OPF set-points and primary control only."""
    opf = opf or solve_opf(case, dynamics=False, progress=progress, **solve_kw)
    return _simulate(case, "2", opf, schedule_from_lp=False, progress=progress)


def lp_vs_simulation(case: Case, c0: CaseResult) -> dict[str, Any]:
    """Case 0's P_m from the LP against the simulation (the paper's Fig. 3 claim): steady-state
    difference at T per generator (%), and the largest transient difference (MW, when)."""
    gens = list(case.generators.index)
    S_base = case.settings["S_base"]
    lp = c0.dispatch.results.gen["P_m"].unstack("gen")[gens].to_numpy() * S_base
    sim = c0.grid.P_m * S_base
    diff = lp - sim
    k, j = np.unravel_index(np.argmax(np.abs(diff)), diff.shape)
    return {
        "steady_state_P_m_diff_pct": {g: float(100 * diff[-1, i] / sim[-1, i]) if sim[-1, i] else 0.0
                                      for i, g in enumerate(gens)},
        "steady_state_P_m_lp_MW": {g: float(lp[-1, i]) for i, g in enumerate(gens)},
        "steady_state_P_m_sim_MW": {g: float(sim[-1, i]) for i, g in enumerate(gens)},
        "max_transient_diff_MW": float(abs(diff[k, j])),
        "max_transient_diff_gen": gens[j],
        "max_transient_diff_t_s": float(c0.grid.t[k]),
    }


def run_case_studies(case: Case, keys=("0", "1", "2"), solver=None, method=None, timings=None, tee: bool = False,
                     progress=None) -> dict[str, Any]:
    """Run the requested cases (sharing one standard OPF between Cases 1 and 2); ``progress``
    (see :mod:`mgdispatch.progress`) hears of every build, solve and simulation as it happens."""
    timings = timings if timings is not None else {}
    out: dict[str, Any] = {"cases": {}}
    results: dict[str, CaseResult] = {}
    kw = dict(solver=solver, method=method, tee=tee, progress=progress)
    if any(k in keys for k in ("1", "2")):
        opf = solve_opf(case, dynamics=False, **kw)
        timings["opf_solve"] = opf.timings_s["solve"]
    for k in keys:
        if k == "0":
            results[k] = case0(case, **kw)
            timings["case0_solve"] = results[k].dispatch.timings_s["solve"]
            timings["case0_build"] = results[k].dispatch.timings_s["build"]
        else:
            results[k] = (case1 if k == "1" else case2)(case, opf=opf, progress=progress)
        timings[f"case{k}_simulate"] = results[k].timings_s["simulate"]
        out["cases"][k] = results[k].summary()
    if "0" in results and "1" in results:
        c0, c1 = results["0"].cost_usd, results["1"].cost_usd
        out["savings_pct"] = 100.0 * (c1 - c0) / c1
    if "0" in results:
        out["lp_vs_simulation"] = lp_vs_simulation(case, results["0"])
    out["_results"] = results
    return out
