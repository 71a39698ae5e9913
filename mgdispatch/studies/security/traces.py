"""Every security scenario's trajectories as tables, the LP's and the simulation's side by side
(``run`` and ``report`` with ``--case security``: the ``sec_traces`` and ``sec_system`` sheets of
results.xlsx and the files ``security_traces.parquet``, ``security_system.parquet``).

``sec_traces``, one row per (strategy, scenario, generator, fast step t): the secured dispatch's on the
security LP's grid (system.security_lp; half of dt_D by default), the baselines' on Case 0's;

* ``f_Hz_sim``, ``P_m_MW_sim``, ``P_e_MW_sim``, ``online_sim``: the nonlinear simulation sampled at t
  (at an event instant the value just after it, :meth:`mgdispatch.sim.SimResult.on_grid`); a tripped
  machine has f NaN, P 0 and online 0 from its trip on;
* ``f_Hz_lp``, ``P_m_MW_lp``, ``P_e_MW_lp``: the security LP's own trajectory of the scenario (its base
  trajectory before the event), for the strategy ``secure`` only (the others are the paper's cases
  without the limits, judged by the simulation alone); empty where the LP has no value (a machine after
  its trip); ``f_mid_Hz_lp`` the frequency in the middle of the step from t (discretization = exact
  only, Eq. (X2)), which the LP's nadir reads too.

``sec_system``, one row per (strategy, scenario, t): ``f_coi_Hz_sim`` (the frequency of the centre of
inertia of the machines online), ``V_min_pu_sim`` and ``V_max_pu_sim`` (over the buses) and ``shed_MW``
(the load shed in force at t: the LP's preferential trip from the event plus ufls_delay on, which the
simulation applies as it is).

The nadirs of summary.json and the report are the exact ones (the simulation's dense output,
:mod:`mgdispatch.sim.extrema`); a table's minimum over the fast steps is at or above it.
"""
from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from ...data.profiles import fast_times

log = logging.getLogger(__name__)

TRACES, SYSTEM = "sec_traces", "sec_system"
#: The Parquet files of the run folder, by table.
PARQUET = {TRACES: "security_traces.parquet", SYSTEM: "security_system.parquet"}
#: A worksheet's rows below its header (Excel's limit, 2^20 - 1).
SHEET_ROWS = 1_048_575
KEYS = ["strategy", "scenario", "gen", "t"]


def _t(values) -> np.ndarray:
    """Instants on the fast grid, rounded so that the LP's and the simulation's meet exactly."""
    return np.round(np.asarray(values, dtype=float), 9)


def traces(study, case) -> dict[str, pd.DataFrame]:
    """``{"sec_traces": ..., "sec_system": ...}`` of a SecurityStudy (module docstring)."""
    s = case.settings
    S, f_nom = float(s["S_base"]), float(s["f_nom"])
    events = {c.id: c for c in study.contingencies}
    gens, systems = [], []
    for strategy, outcomes in study.outcomes.items():
        # the secured dispatch on its LP's grid (security_lp), the baselines on Case 0's
        times = fast_times(study.lp_case if strategy == "secure" and study.lp_case is not None else case)
        t = _t(times)
        for o in outcomes:
            g = o.sim.on_grid(times)
            n = len(t)
            for j, gen in enumerate(g.gen_ids):
                gens.append(pd.DataFrame({
                    "strategy": strategy, "scenario": o.scenario, "gen": str(gen), "t": t,
                    "f_Hz_sim": g.f_hz[:, j], "P_m_MW_sim": g.P_m[:, j] * S, "P_e_MW_sim": g.P_e[:, j] * S,
                    "online_sim": g.online[:, j]}))
            c = events.get(o.scenario)
            shed_on = np.zeros(n, dtype=bool) if c is None else t >= c.t + float(s["ufls_delay"]) - 1e-9
            systems.append(pd.DataFrame({
                "strategy": strategy, "scenario": o.scenario, "t": t,
                "f_coi_Hz_sim": f_nom * (1.0 + g.dw_coi), "V_min_pu_sim": g.V.min(axis=1),
                "V_max_pu_sim": g.V.max(axis=1), "shed_MW": np.where(shed_on, o.shed_mw, 0.0)}))
    table = pd.concat(gens, ignore_index=True)
    lp = [_lp_rows(o, S) for o in study.outcomes.get("secure", []) if o.lp_gen is not None]
    if lp:
        table = table.merge(pd.concat(lp, ignore_index=True), on=KEYS, how="left")
    else:
        table = table.assign(f_Hz_lp=np.nan, f_mid_Hz_lp=np.nan, P_m_MW_lp=np.nan, P_e_MW_lp=np.nan)
    cols = KEYS + ["f_Hz_lp", "f_mid_Hz_lp", "f_Hz_sim", "P_m_MW_lp", "P_m_MW_sim", "P_e_MW_lp", "P_e_MW_sim", "online_sim"]
    return {TRACES: table[cols], SYSTEM: pd.concat(systems, ignore_index=True)}


def _lp_rows(o, S: float) -> pd.DataFrame:
    gen = o.lp_gen.reset_index()
    level = gen.columns[0]  # the generator level of the LP's gen x t table
    return pd.DataFrame({"strategy": "secure", "scenario": o.scenario, "gen": gen[level].astype(str),
                         "t": _t(gen["t"]), "f_Hz_lp": gen["f_Hz"],
                         "f_mid_Hz_lp": gen["f_mid_Hz"] if "f_mid_Hz" in gen else np.nan,
                         "P_m_MW_lp": gen["P_m"] * S, "P_e_MW_lp": gen["P_e"] * S})


def sheets(tables: dict[str, pd.DataFrame]) -> dict[str, pd.DataFrame]:
    """The tables as results.xlsx sheets (no index column).  A table longer than a worksheet holds
    keeps the strategy ``secure`` only (the LP beside the simulation), and says so in the log; the
    Parquet files hold every row."""
    out = {}
    for name, df in tables.items():
        if len(df) > SHEET_ROWS:
            df = df[df["strategy"] == "secure"]
            log.warning("results.xlsx sheet %s: more rows than a worksheet holds; it keeps the secured dispatch's "
                        "scenarios only (%s has every strategy)", name, PARQUET[name])
        if len(df) > SHEET_ROWS:
            df = df.iloc[:SHEET_ROWS]
            log.warning("results.xlsx sheet %s: cut at %d rows (%s has them all)", name, SHEET_ROWS, PARQUET[name])
        out[name] = df.set_index(KEYS if "gen" in df.columns else KEYS[:2] + ["t"])
    return out
