"""The paper's three case studies (Section IV), each checked in the nonlinear simulation.

* Case 0: the dynamics-aware OPF (Case 0 LP); its set-points P_r, piecewise constant over
  T^S, drive the simulation (``dynopf`` mode).
* Case 1: the standard OPF's set-points, primary governor control and an AGC (``agc`` mode).
* Case 2: the standard OPF's set-points and primary control only (``primary`` mode).

The cost of a case is ``sum_k sum_g C_g(P_m,g(t_k)) dt^D / 3600`` with Table II's quadratic
cost and the simulated P_m in MW on the fast grid T^D, plus the batteries' throughput cost (Eq.
(B6), 0 without batteries); for Case 0 the LP-predicted cost is reported beside it.

Batteries in service (the ``storage`` sheet) are in every case's simulation: Case 0 replays the
LP's battery set-points; Cases 1 and 2 (the standard OPF has no batteries) keep them idle at
set-point 0, answering the frequency with their droop and virtual inertia only.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from ...data.case import Case
from ...data.profiles import fast_times
from ...opf.problem import Solution
from ...opf.solve import solve_opf
from ...sim import SetpointSchedule, SimResult, simulate
from ...sim.from_case import (agc_settings, initial_state, load_profile, lp_schedule, machines, network, storage,
                             storage_schedule, ufls_stages)
from ...stages import Stages
from ..case_summary import CaseSummary, FrequencyMetrics, LPFields
from ..metrics import (frequency_metrics, storage_cost, storage_metrics, trajectory_cost, ufls_cost,
                       ufls_operations)
from .names import CASE_KEYS, CASE_MODES, CASE_NAMES

log = logging.getLogger(__name__)


@dataclass
class CaseResult:
    """One case study: the simulation, its cost and frequency metrics, and the LP behind it."""

    key: str
    sim: SimResult
    grid: SimResult
    cost_usd: float
    metrics: pd.DataFrame
    dispatch: Solution
    setpoints: SetpointSchedule | None = None
    timings_s: dict[str, float] = field(default_factory=dict)
    storage: dict[str, dict[str, float]] = field(default_factory=dict)  # battery -> metrics.storage_metrics
    ufls: list[dict[str, Any]] | None = None  # metrics.ufls_operations
    ufls_cost_usd: float | None = None  # inside cost_usd

    @property
    def name(self) -> str:
        return CASE_NAMES[self.key]

    @property
    def storage_cost_usd(self) -> float:
        """The batteries' throughput cost inside ``cost_usd`` (0 without batteries)."""
        return float(sum(v["cost_usd"] for v in self.storage.values()))

    def summary(self) -> CaseSummary:
        """The case's summary (``cases.<k>`` of summary.json)."""
        batteries = bool(len(self.grid.storage_ids))
        lp = LPFields.of(self.dispatch) if self.key == "0" else None
        return CaseSummary(self.key, self.name, CASE_MODES[self.key], self.cost_usd, FrequencyMetrics.of(self.metrics),
                           self.timings_s, storage=self.storage if batteries else None,
                           storage_cost_usd=self.storage_cost_usd if batteries else None,
                           cost_lp_usd=self.dispatch.summary.cost_usd if lp is not None else None, lp=lp,
                           opf_status=None if lp is not None else self.dispatch.report.status,
                           ufls=self.ufls, ufls_cost_usd=self.ufls_cost_usd)


def _simulate(case: Case, key: str, dispatch: Solution, schedule_from_lp: bool,
              stages: Stages | None = None) -> CaseResult:
    stages = stages if stages is not None else Stages()
    mode = CASE_MODES[key]
    with stages("simulate", f"Case {key}: {CASE_NAMES[key]} ({mode} mode)") as st:
        net, mach = network(case), machines(case)
        init = initial_state(case, dispatch.results, net, mach)
        setpoints = lp_schedule(case, dispatch.results.gen, init) if schedule_from_lp else None
        bat = storage(case, net)
        bat_setpoints = storage_schedule(case, dispatch.results.storage) if bat and schedule_from_lp else None
        grid_t = fast_times(case)
        sim = simulate(net, mach, load_profile(case), init, mode, setpoints=setpoints,
                       agc=agc_settings(case) if mode == "agc" else None, t_end=float(case.settings["T"]),
                       f_nom=float(case.settings["f_nom"]), output_times=grid_t, storage=bat,
                       storage_setpoints=bat_setpoints, dense=True,  # the exact nadir (frequency_metrics)
                       ufls=ufls_stages(case))
        grid = sim.on_grid(grid_t)
        relays = ufls_cost(case, sim)
        cost = trajectory_cost(case, grid.P_m) + storage_cost(case, grid) + relays
        st.detail = f"Case {key}: ${cost:.4f}"
    timings = {**(dispatch.report.timings_s if schedule_from_lp else {}), "simulate": st.seconds}
    ops = ufls_operations(case, sim)
    return CaseResult(key, sim, grid, cost, frequency_metrics(case, sim), dispatch, setpoints, timings,
                      storage_metrics(case, grid), ops, None if ops is None else relays)


def case0(case: Case, dispatch: Solution | None = None, stages: Stages | None = None, **solve_kw) -> CaseResult:
    """Case 0: the dynamics-aware OPF's set-points applied in the simulation."""
    dispatch = dispatch or solve_opf(case, stages=stages, **solve_kw)
    return _simulate(case, "0", dispatch, schedule_from_lp=True, stages=stages)


def case1(case: Case, opf: Solution | None = None, stages: Stages | None = None, **solve_kw) -> CaseResult:
    """Case 1: standard OPF set-points, primary control and the workbook's AGC."""
    opf = opf or solve_opf(case, dynamics=False, stages=stages, **solve_kw)
    return _simulate(case, "1", opf, schedule_from_lp=False, stages=stages)


def case2(case: Case, opf: Solution | None = None, stages: Stages | None = None, **solve_kw) -> CaseResult:
    """Case 2: standard OPF set-points and primary control only."""
    opf = opf or solve_opf(case, dynamics=False, stages=stages, **solve_kw)
    return _simulate(case, "2", opf, schedule_from_lp=False, stages=stages)


def run_case_studies(case: Case, keys=CASE_KEYS, solver=None, method=None, tee: bool = False,
                     stages: Stages | None = None) -> dict[str, CaseResult]:
    """Run the requested cases (sharing one standard OPF between Cases 1 and 2).  ``stages``
    (see :mod:`mgdispatch.stages`) times and announces every build, solve and simulation, under
    the subjects ``opf`` (the standard OPF) and ``case0``, ``case1``, ``case2``."""
    stages = stages if stages is not None else Stages()
    kw = dict(solver=solver, method=method, tee=tee)
    results: dict[str, CaseResult] = {}
    opf = None
    if any(k in keys for k in ("1", "2")):
        opf = solve_opf(case, dynamics=False, stages=stages.sub("opf"), **kw)
    for k in keys:
        st = stages.sub(f"case{k}")
        if k == "0":
            results[k] = case0(case, stages=st, **kw)
        else:
            results[k] = (case1 if k == "1" else case2)(case, opf=opf, stages=st)
    return results
