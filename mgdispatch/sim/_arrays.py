"""Helpers shared by the simulator's modules (no physics here)."""
from __future__ import annotations

import numpy as np

TIME_TOL = 1e-9
"""Two instants closer than this [s] are the same instant (events, grid points, queries)."""


def vec(x, n=None, name="array", dtype=float):
    a = np.asarray(x, dtype=dtype).reshape(-1).copy()
    if n is not None and a.size != n:
        raise ValueError(f"{name}: expected {n} entries, got {a.size}")
    return a


def piecewise_rows(name: str, times, values) -> tuple[np.ndarray, np.ndarray]:
    """A piecewise-constant schedule's start ``times`` (from 0, increasing) and its ``values``
    (one row per start), checked (ValueError naming ``name``)."""
    times = vec(times, None, "times")
    values = np.atleast_2d(np.asarray(values, dtype=float))
    if values.ndim != 2 or values.shape[0] != times.size:
        raise ValueError(f"{name}: the values need one row per start time (shape n_intervals x n)")
    if times.size == 0 or abs(times[0]) > TIME_TOL or np.any(np.diff(times) <= 0):
        raise ValueError(f"{name}.times must start at 0 and increase")
    return times, values


def piecewise_at(times: np.ndarray, values: np.ndarray, t: float) -> np.ndarray:
    """The row of a piecewise-constant schedule in force at ``t`` (a boundary at ``t_k`` applies
    for t >= t_k; the last row to the end)."""
    k = int(np.searchsorted(times, t + TIME_TOL, side="right")) - 1
    return values[max(k, 0)]


def coi_weights(M, on):
    """Centre-of-inertia weights ``M_g / sum(M)`` over the machines with ``on`` true (exactly
    ``M / M.sum()`` while all are online): the simulator's frame and the AGC's ACE after a trip."""
    if on.all():
        return M / M.sum()
    Mon = np.where(on, M, 0.0)
    return Mon / Mon.sum()
