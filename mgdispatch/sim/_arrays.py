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

