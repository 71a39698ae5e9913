"""The time grids T^D and T^S, and the workbook's loads over time as the one load model.

One place computes, for a Case, the fast grid, the map from a fast step to its set-point interval,
and every bus's load at any instants: the events sheet (and a contingency's load step or pulses on
top) lowered to the rows of a :class:`~mgdispatch.data.load_model.Profile` and evaluated by it, with
the case's tolerance ``time_tol(T)``.  The model data, the security scenarios and the simulator's
input (``sim.from_case``) read them from here.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from .case import Case
from .load_model import ROW_COLUMNS, Profile, time_tol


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


def given(v) -> bool:
    """A workbook value is given (not blank): not None and not NaN."""
    return v is not None and not (isinstance(v, float) and np.isnan(v))


def event_times(case: Case) -> list[float]:
    """Distinct event times inside the horizon, sorted."""
    return sorted({float(t) for t in case.events["t"]})


def profile_from_events(case: Case, row=None) -> Profile:
    """The case's events sheet as level rows, in time order (sheet order at equal times): an event sets,
    from its time on, the load's P (Q) to scale_P (scale_Q) x base, later ones replacing earlier ones;
    ``load_id = "*"`` addresses every load.  With ``row`` (a row of the contingencies sheet), the loads
    of its scenario: a ``load_step`` after them as a pulse that sets the load (or every load, ``*``) to
    scale_P x base from t on for ever, a ``load_pulse`` as one that does so while it is on (scale_Q
    blank = scale_P); a ``gen_trip`` leaves the loads as they are."""
    return Profile("events sheet" if row is None else "events sheet and a contingency", _rows(case, row))


def bus_loads(case: Case, times: np.ndarray) -> tuple[pd.DataFrame, pd.DataFrame]:
    """P^d_i(t), Q^d_i(t) in MW / MVAr: rows = times, columns = buses (all of N),
    including ``load_scale`` and the events."""
    return contingency_loads(case, None, times)


def contingency_loads(case: Case, row, times: np.ndarray) -> tuple[pd.DataFrame, pd.DataFrame]:
    """P^d_i(t), Q^d_i(t) in MW / MVAr of the scenario of one contingency (a row of the contingencies
    sheet, :func:`profile_from_events`; None: the base case's), rows = times, columns = buses (all of N)."""
    return _frames(times, pd.Index(list(case.buses.index), name="bus"),
                   *profile_from_events(case, row).bus_loads(case, times, tol(case)))


def contingency_scales(case: Case, row, times: np.ndarray) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Scale factors of P and Q per load (rows = times, columns = the loads) in the scenario of one
    contingency (:func:`profile_from_events`): multiples of the load's base."""
    return _frames(times, list(case.loads.index),
                   *profile_from_events(case, row).loads(case, times, tol(case), scales=True))


def change_times(case: Case, row=None) -> list[float]:
    """The instants inside the horizon at which the loads of a scenario (:func:`profile_from_events`) may
    change, sorted: t0, every event, the contingency's t (of any kind) and, for a load_pulse, every
    instant of the fast grid at which a pulse turns on or off (where the LP's loads change)."""
    times = {0.0, *event_times(case)}
    if row is not None:
        times.add(float(row["t"]))
    if row is not None and row["kind"] == "load_pulse":
        times.update(float(t) for t in profile_from_events(case, row).pulse_edges(fast_times(case), tol(case)))
    T = float(case.settings["T"])
    return sorted(t for t in times if t < T)


def tol(case: Case) -> float:
    """The tolerance of "from t on" for the case's events and contingencies: ``time_tol(T)``."""
    return time_tol(float(case.settings["T"]))


def _frames(times, columns, P: np.ndarray, Q: np.ndarray) -> tuple[pd.DataFrame, pd.DataFrame]:
    """P and Q (rows = times) as DataFrames indexed by ``t``."""
    index = pd.Index(times, name="t")
    return pd.DataFrame(P, index=index, columns=columns), pd.DataFrame(Q, index=index, columns=columns)


def _rows(case: Case, row) -> pd.DataFrame:
    """The rows (ROW_COLUMNS) of the events sheet in time order, and of a contingency's load step or
    pulse after them."""
    order = np.argsort(case.events["t"].to_numpy(dtype=float), kind="stable")
    ev = case.events.iloc[order]
    where = case.locator.rows.get("events", {})
    n = len(ev)
    rows = pd.DataFrame({
        "t": ev["t"].to_numpy(dtype=float),
        "load_id": ev["load_id"].astype(object).to_numpy(dtype=object),
        "kind": np.full(n, "level", dtype=object),
        "scale_P": ev["scale_P"].to_numpy(dtype=float),
        "scale_Q": ev["scale_Q"].to_numpy(dtype=float),
        **{c: np.full(n, np.nan) for c in ("P_d", "Q_d", "duration", "period", "until")},
        "row": np.array([where.get(k, 0) for k in ev.index], dtype=np.int64),
    }, columns=list(ROW_COLUMNS))
    if row is None or row["kind"] not in ("load_step", "load_pulse"):
        return rows
    pulse = row["kind"] == "load_pulse"
    step = {"t": float(row["t"]), "load_id": str(row["element"]), "kind": "pulse",
            "scale_P": float(row["scale_P"]), "scale_Q": float(row["scale_Q"]) if given(row.get("scale_Q")) else np.nan,
            "P_d": np.nan, "Q_d": np.nan, "duration": float(row["duration"]) if pulse else np.inf,
            "period": float(row["period"]) if pulse and given(row.get("period")) else np.nan, "until": np.nan, "row": 0}
    return pd.concat([rows, pd.DataFrame([step], columns=list(ROW_COLUMNS))], ignore_index=True)
