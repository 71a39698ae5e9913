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



def coi_weights(M, on):
    """Centre-of-inertia weights ``M_g / sum(M)`` over the machines with ``on`` true (exactly
    ``M / M.sum()`` while all are online): the simulator's frame and the AGC's ACE after a trip."""
    if on.all():
        return M / M.sum()
    Mon = np.where(on, M, 0.0)
    return Mon / Mon.sum()
