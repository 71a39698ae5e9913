"""Measures of a simulated case: its operation cost, frequency metrics, and the LP against it.

Functions of a Case and a simulation result (and, for :func:`lp_vs_simulation`, the LP behind
it); every study reads them, and the report shows them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from ..data.case import Case
from ..data.profiles import event_times
from ..opf.params import quadratic_cost_rate
from ..sim import SimResult, extrema


def trajectory_cost(case: Case, P_m_pu: np.ndarray) -> float:
    """sum_k sum_g C_g(P_m[k, g]) dt^D / 3600 in $, P_m on the fast grid (time x gen, pu)."""
    rate = quadratic_cost_rate(case, P_m_pu, list(case.generators.index))
    return float(rate.sum() * case.settings["dt_D"] / 3600.0)


def storage_cost(case: Case, grid: SimResult) -> float:
    """The batteries' throughput cost of a simulation on the fast grid, as Eq. (B6) counts it:
    sum_k sum_b throughput_cost_b |P_b[k, b]| S_base dt^D / 3600 in $ (0 without batteries; the
    simulator never charges and discharges at once, so |P_b| = P_dis + P_ch)."""
    return throughput_cost(case, grid.P_b, grid.storage_ids)


def throughput_cost(case: Case, P_b_pu: np.ndarray, ids: list[str]) -> float:
    """sum_k sum_b throughput_cost_b |P_b[k, b]| S_base dt^D / 3600 in $, P_b on the fast grid (time x
    battery, pu; any slice of it)."""
    if not len(ids):
        return 0.0
    price = case.storage.loc[ids, "throughput_cost"].to_numpy(float)  # $/MWh
    S_base, dt = float(case.settings["S_base"]), float(case.settings["dt_D"])
    return float((np.abs(P_b_pu) * price).sum() * S_base * dt / 3600.0)


def ufls_operations(case: Case, sim: SimResult) -> list[dict[str, Any]] | None:
    """The under-frequency load-shedding stages that operated in a simulation (summary.json, the CLI):
    stage, instant [s], the load it removed [MW, MVAr]; None when the case has no stage in service."""
    if not len(case.ufls):
        return None
    S = float(case.settings["S_base"])
    return [{"stage": o.stage, "t_s": o.t, "P_MW": o.P * S, "Q_MVAr": o.Q * S} for o in sim.ufls]


def ufls_cost(case: Case, sim: SimResult, contingency=None, shed_mw: dict[str, float] | None = None,
              t_shed: float | None = None) -> float:
    """The energy the operated stages keep off the network, from each operation to the end of the horizon,
    at each load's value of lost load [$] (a load without voll is not priced: validation warns).  The
    loads are the scenario's (``contingency``, its row of the contingencies sheet; None: the base case)
    less the LP's preferential trip ``shed_mw`` from ``t_shed`` (sim.from_case.scheduled_loads),
    integrated exactly over their piecewise-constant schedule."""
    if not sim.ufls:
        return 0.0
    from ..data.profiles import change_times
    from ..sim.from_case import scheduled_loads, ufls_named

    at = scheduled_loads(case, contingency, shed_mw, t_shed)
    T = float(case.settings["T"])
    voll = np.nan_to_num(case.loads["voll"].to_numpy(dtype=float), nan=0.0)
    changes = set(change_times(case, contingency)) | ({t_shed} if t_shed is not None else set())
    total = 0.0
    for op in sim.ufls:
        row = case.ufls.loc[op.stage]
        weight = float(row["fraction"]) * ufls_named(case, row["loads"]) * voll
        edges = sorted({op.t, T, *(t for t in changes if op.t < t < T)})
        for t0, t1 in zip(edges[:-1], edges[1:]):
            total += float(weight @ at(t0)[0]) * (t1 - t0) / 3600.0
    return total


def storage_metrics(case: Case, grid: SimResult) -> dict[str, dict[str, float]]:
    """Per battery of a simulation on the fast grid: the largest discharge and charge [MW], the net
    energy given [MWh], the lowest and the final state of charge, and its throughput cost [$]."""
    S_base, dt = float(case.settings["S_base"]), float(case.settings["dt_D"])
    out = {}
    for j, b in enumerate(grid.storage_ids):
        P = grid.P_b[:, j] * S_base
        out[b] = {"P_dis_max_MW": float(max(P.max(), 0.0)), "P_ch_max_MW": float(max(-P.min(), 0.0)),
                  "energy_MWh": float(P.sum() * dt / 3600.0), "SoC_min": float(grid.SoC[:, j].min()),
                  "SoC_T": float(grid.SoC[-1, j]), "cost_usd": throughput_cost(case, grid.P_b[:, [j]], [b])}
    return out


def frequency_metrics(case: Case, sim: SimResult) -> pd.DataFrame:
    """Per generator: nadir (Hz) and its time, largest |RoCoF| (Hz/s), deviation at T (mHz),
    settling time (s after the first event) into +- settle_band (NaN if it never settles).

    The nadir is the exact one, as the security study's: the lowest frequency of the integrator's
    dense output (:func:`mgdispatch.sim.extrema.nadir`; from the stored samples when the simulation
    kept no dense output), at or below the lowest stored sample."""
    f_nom = case.settings["f_nom"]
    band = case.settings["settle_band"] * 1e-3
    M = case.generators["M"].to_numpy()
    D = case.generators["D"].to_numpy()
    # d(dw)/dt from the swing equation (19): exact at every stored instant, including right after a step
    rocof = f_nom * (sim.P_m - sim.P_e - D * sim.dw) / M
    events = event_times(case)
    t_event = events[0] if events else 0.0
    lowest, when = extrema.nadir(sim)
    at = {str(g): j for j, g in enumerate(sim.gen_ids)}
    rows = {}
    for j, g in enumerate(case.generators.index):
        f = sim.f_hz[:, j]
        outside = np.abs(f - f_nom) > band
        if outside[-1]:
            settle = np.nan
        elif outside.any():
            settle = float(sim.t[np.nonzero(outside)[0][-1]] - t_event)
        else:
            settle = 0.0
        rows[g] = dict(nadir_hz=float(lowest[at[str(g)]]), nadir_t_s=float(when[at[str(g)]]), rocof_max_hz_s=float(np.max(np.abs(rocof[:, j]))),
                       df_T_mhz=float((f[-1] - f_nom) * 1e3), settling_s=settle)
    return pd.DataFrame.from_dict(rows, orient="index").rename_axis("gen")


@dataclass(frozen=True)
class LPVersusSimulation:
    """Case 0's P_m from the LP against the simulation: per generator at T the difference [%] (0 where
    the simulated P_m is 0), the LP's and the simulation's P_m [MW]; the largest transient difference
    [MW], its generator and instant [s]."""

    steady_state_P_m_diff_pct: dict[str, float]
    steady_state_P_m_lp_MW: dict[str, float]
    steady_state_P_m_sim_MW: dict[str, float]
    max_transient_diff_MW: float
    max_transient_diff_gen: str
    max_transient_diff_t_s: float

    def to_json(self) -> dict[str, Any]:
        return {"steady_state_P_m_diff_pct": dict(self.steady_state_P_m_diff_pct),
                "steady_state_P_m_lp_MW": dict(self.steady_state_P_m_lp_MW),
                "steady_state_P_m_sim_MW": dict(self.steady_state_P_m_sim_MW),
                "max_transient_diff_MW": self.max_transient_diff_MW,
                "max_transient_diff_gen": self.max_transient_diff_gen,
                "max_transient_diff_t_s": self.max_transient_diff_t_s}


def lp_vs_simulation(case: Case, c0) -> LPVersusSimulation:
    """Case 0's P_m from the LP against the simulation (the paper's Fig. 3 claim): steady-state
    difference at T per generator (%), and the largest transient difference (MW, when)."""
    gens = list(case.generators.index)
    S_base = case.settings["S_base"]
    lp = c0.dispatch.results.gen["P_m"].unstack("gen")[gens].to_numpy() * S_base
    sim = c0.grid.P_m * S_base
    diff = lp - sim
    k, j = np.unravel_index(np.argmax(np.abs(diff)), diff.shape)
    return LPVersusSimulation({g: float(100 * diff[-1, i] / sim[-1, i]) if sim[-1, i] else 0.0
                               for i, g in enumerate(gens)},
                              {g: float(lp[-1, i]) for i, g in enumerate(gens)},
                              {g: float(sim[-1, i]) for i, g in enumerate(gens)},
                              float(abs(diff[k, j])), gens[j], float(c0.grid.t[k]))
