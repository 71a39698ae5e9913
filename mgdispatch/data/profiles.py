"""The time grids T^D and T^S and the load profiles the workbook's events produce.

One place computes, for a Case, the fast grid, the map from a fast step to its
set-point interval, and every bus's load on the grid; the model data and the
simulator both read them from here.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from .case import Case


def fast_times(case: Case) -> np.ndarray:
    """T^D = {t0, t0 + dt^D, ..., t0 + T - dt^D} with t0 = 0 (seconds)."""
    return np.arange(case.n_fast) * case.settings["dt_D"]


def slow_times(case: Case) -> np.ndarray:
    """T^S = {t0, t0 + dt^S, ..., t0 + T - dt^S} (seconds)."""
    return np.arange(case.n_slow) * case.settings["dt_S"]


def slow_of_fast(case: Case) -> np.ndarray:
    """For each fast step k, the index of the set-point interval of T^S that contains it."""
    per = int(round(case.settings["dt_S"] / case.settings["dt_D"]))
    return np.arange(case.n_fast) // per


def load_scales(case: Case, times: np.ndarray) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Scale factors of P and Q per load (columns) at each time (rows).

    An event sets, from its time on, the load's P (Q) to scale_P (scale_Q) x base;
    events are applied in time order (rows in sheet order at equal times), later
    ones replacing earlier ones; ``load_id = "*"`` addresses every load.
    """
    loads = list(case.loads.index)
    sp = pd.DataFrame(1.0, index=pd.Index(times, name="t"), columns=loads)
    sq = sp.copy()
    ev = case.events.reset_index().sort_values("t", kind="stable")
    eps = 1e-9 * max(1.0, float(case.settings["T"]))
    for _, e in ev.iterrows():
        targets = loads if e["load_id"] == "*" else [e["load_id"]]
        on = times >= e["t"] - eps
        sp.loc[on, targets] = e["scale_P"]
        sq.loc[on, targets] = e["scale_Q"]
    return sp, sq


def bus_loads(case: Case, times: np.ndarray) -> tuple[pd.DataFrame, pd.DataFrame]:
    """P^d_i(t), Q^d_i(t) in MW / MVAr: rows = times, columns = buses (all of N),
    including ``load_scale`` and the events."""
    sp, sq = load_scales(case, times)
    scale = case.settings["load_scale"]
    loads = case.loads
    P = sp.mul(loads["P_d"] * scale, axis=1)
    Q = sq.mul(loads["Q_d"] * scale, axis=1)
    buses = list(case.buses.index)
    Pb = P.T.groupby(loads["bus"]).sum().T.reindex(columns=buses, fill_value=0.0)
    Qb = Q.T.groupby(loads["bus"]).sum().T.reindex(columns=buses, fill_value=0.0)
    return Pb, Qb


def event_times(case: Case) -> list[float]:
    """Distinct event times inside the horizon, sorted."""
    return sorted({float(t) for t in case.events["t"]})
