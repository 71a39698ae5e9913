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
    return _per_bus(case, *load_scales(case, times))


def _per_bus(case: Case, sp: pd.DataFrame, sq: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Bus loads (MW, MVAr; time x bus, all of N) from per-load scale factors (time x load)."""
    scale = case.settings["load_scale"]
    loads = case.loads
    return sum_per_bus(case, sp.mul(loads["P_d"] * scale, axis=1), sq.mul(loads["Q_d"] * scale, axis=1))


def sum_per_bus(case: Case, P: pd.DataFrame, Q: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Bus loads (MW, MVAr; time x bus, all of N, in ``case.buses`` order) from per-load powers (time x
    load, columns the load ids): the loads of a bus summed.  The one aggregation of loads to buses."""
    bus = case.loads["bus"]
    buses = list(case.buses.index)
    return (P.T.groupby(bus).sum().T.reindex(columns=buses, fill_value=0.0),
            Q.T.groupby(bus).sum().T.reindex(columns=buses, fill_value=0.0))


def event_times(case: Case) -> list[float]:
    """Distinct event times inside the horizon, sorted."""
    return sorted({float(t) for t in case.events["t"]})


def given(v) -> bool:
    """A workbook value is given (not blank): not None and not NaN."""
    return v is not None and not (isinstance(v, float) and np.isnan(v))


def pulse_on(row, times: np.ndarray, eps: float) -> np.ndarray:
    """Where a ``load_pulse`` contingency (a row of the contingencies sheet) is on: during
    [t + n period, t + n period + duration) for n = 0, 1, ... (one pulse with period blank)."""
    start, width = float(row["t"]), float(row["duration"])
    since = times - start
    if given(row.get("period")):
        since = np.where(since >= -eps, np.mod(since + eps, float(row["period"])) - eps, since)
    return (since >= -eps) & (since < width - eps)


def contingency_loads(case: Case, row, times: np.ndarray) -> tuple[pd.DataFrame, pd.DataFrame]:
    """P^d_i(t), Q^d_i(t) in MW / MVAr of the scenario of one contingency (a row of the contingencies
    sheet), from :func:`contingency_scales`."""
    return _per_bus(case, *contingency_scales(case, row, times))


def contingency_scales(case: Case, row, times: np.ndarray) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Scale factors of P and Q per load (time x load) in the scenario of one contingency: the base
    case's (:func:`load_scales`), where a ``load_step`` sets the load (or every load, ``*``) to
    scale_P x base from t on and a ``load_pulse`` does so while a pulse is on (scale_Q blank =
    scale_P); a ``gen_trip`` leaves the loads as they are."""
    sp, sq = load_scales(case, times)
    if row["kind"] in ("load_step", "load_pulse"):
        eps = 1e-9 * max(1.0, float(case.settings["T"]))
        on = times >= float(row["t"]) - eps if row["kind"] == "load_step" else pulse_on(row, times, eps)
        targets = list(case.loads.index) if row["element"] == "*" else [row["element"]]
        scale_q = row["scale_Q"] if given(row.get("scale_Q")) else row["scale_P"]
        sp.loc[on, targets] = float(row["scale_P"])
        sq.loc[on, targets] = float(scale_q)
    return sp, sq
