"""Exact frequency extrema of a simulation: nadir, RoCoF over a window, largest deviation.

The stored samples (every ``output_dt``, 10 ms by default) miss the true nadir of a swing by up
to ``f'' h^2 / 8`` (h the spacing): a few 1e-5 Hz on a 1 Hz dip.  With ``simulate(...,
dense=True)`` the result keeps each segment's continuous extension (``SimResult.dense``: the
integrator's interpolant between its steps, 4th order for RK45), and the functions here locate
each extremum on it: they take the best stored sample, bracket it by its neighbours, split the
bracket at the restart instants (where the derivative of the frequency jumps) and refine every
piece with a bounded scalar minimization (``scipy.optimize.minimize_scalar``, method
``"bounded"``, ``xatol`` = :data:`XATOL`), keeping the best of the refined points and the piece
ends.  "Exact" therefore means: exact on the integrator's own trajectory, whose error against
the true solution is set by ``rtol``/``atol`` (1e-8 / 1e-10 by default: ~1e-8 Hz), not by the
output spacing.

Without dense output (``sim.dense`` empty, e.g. the result of :meth:`SimResult.on_grid`) the
functions fall back to the stored samples, linearly interpolated between them where an instant
off the grid is needed (a window's start, ``t_from``): then they are only as accurate as the
sampling.  A second dip whose sampled value lies within the sampling error of the lowest sample
is not refined; the result can then be off by at most that sampling error.

Frequencies: ``f = f_nom (1 + dw)`` per generator.  A machine counts only while it is online
(``SimResult.online``, up to and including its trip instant, where its state is the one it
tripped with); each function returns NaN for a machine not online at any instant of the range.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import minimize_scalar

from ._arrays import TIME_TOL

XATOL = 1e-9
"""Absolute tolerance [s] of the bounded scalar minimization on the dense output."""


def _online_until(sim) -> np.ndarray:
    """Per generator, the last instant it is online: its trip time (the time of its first row with
    ``online == 0``, the right-hand row of the trip instant), else the end of the run."""
    off = sim.online <= 0
    first = np.argmax(off, axis=0)
    return np.where(off.any(axis=0), sim.t[first], sim.t[-1])


def _dense_dw(sim, g):
    """``dw_g(t)`` on the dense output: at a restart instant the segment starting there (the
    right value); a tripped machine's state is frozen, so at its trip instant this is the state
    it tripped with."""
    starts = np.array([a for a, _, _ in sim.dense])
    k = len(sim.gen_ids) + g                       # state layout (delta, dw, P_m[, z])

    def dw(q):
        q = np.atleast_1d(np.asarray(q, dtype=float))
        seg = np.clip(np.searchsorted(starts, q + TIME_TOL, side="right") - 1, 0, starts.size - 1)
        out = np.empty(q.size)
        for s in np.unique(seg):
            a, b, sol = sim.dense[s]
            m = seg == s
            out[m] = np.atleast_2d(sol(np.clip(q[m], a, b)))[k]
        return out

    return dw


def _sampled_dw(sim, g):
    """``dw_g(t)`` from the stored online samples, linear between them (the fallback)."""
    up = sim.online[:, g] > 0
    t, v = sim.t[up], sim.dw[up, g]
    last = np.append(np.diff(t) > TIME_TOL, True)   # one value per instant (the later row)
    t, v = t[last], v[last]

    def dw(q):
        return np.interp(np.atleast_1d(np.asarray(q, dtype=float)), t, v)

    return dw


def _evaluator(sim, g):
    return _dense_dw(sim, g) if sim.dense else _sampled_dw(sim, g)


def _restarts(sim) -> np.ndarray:
    """The restart instants (segment boundaries) of the run."""
    if sim.dense:
        return np.array([a for a, _, _ in sim.dense[1:]])
    return np.asarray(sim.restart_times, dtype=float)


def _within(x, lo, hi) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    return x[(x >= lo - TIME_TOL) & (x <= hi + TIME_TOL)].clip(lo, hi)


def _lowest(fun, cands, kinks, refine):
    """``(t, fun(t))`` at the minimum of ``fun`` over the sorted candidate instants, refined (if
    ``refine``) by a bounded minimization on each smooth piece of the bracket around the best
    candidate; ``kinks`` are the instants where ``fun`` may not be smooth."""
    vals = fun(cands)
    i = int(np.nanargmin(vals))
    best_t, best_v = float(cands[i]), float(vals[i])
    if not refine:
        return best_t, best_v
    lo, hi = cands[max(i - 1, 0)], cands[min(i + 1, cands.size - 1)]
    edges = np.unique(np.concatenate([[lo, hi], kinks[(kinks > lo) & (kinks < hi)]]))
    for p, q in zip(edges[:-1], edges[1:]):
        if q - p <= TIME_TOL:
            continue
        r = minimize_scalar(lambda s: float(fun(s)[0]), bounds=(p, q), method="bounded",
                            options={"xatol": XATOL})
        if r.fun < best_v:
            best_t, best_v = float(r.x), float(r.fun)
    return best_t, best_v


def _candidates(sim, lo, hi, extra=()):
    """Sorted unique instants in [lo, hi]: the stored rows, the range ends and ``extra``."""
    return np.unique(np.concatenate([_within(sim.t, lo, hi), [lo, hi], _within(extra, lo, hi)]))


def _per_gen(sim, run):
    """Apply ``run(g, until_g) -> (value, t)`` to every generator; two arrays (value, t)."""
    until = _online_until(sim)
    out = np.array([run(g, float(until[g])) for g in range(len(sim.gen_ids))], dtype=float)
    return out[:, 0], out[:, 1]


def nadir(sim, t_from: float | None = None):
    """Per generator, the lowest frequency ``f_nom (1 + dw)`` over the run (from ``t_from`` on, e.g.
    a contingency's event) while online and when: ``(f_hz, t_s)``, two arrays over ``sim.gen_ids``.
    Exact on the dense output (module docstring); from the stored samples if ``sim.dense`` is empty."""
    kinks, refine = _restarts(sim), bool(sim.dense)
    lo = float(sim.t[0]) if t_from is None else max(float(t_from), float(sim.t[0]))

    def run(g, until):
        if lo > until + TIME_TOL:
            return np.nan, np.nan
        dw = _evaluator(sim, g)
        t, v = _lowest(dw, _candidates(sim, lo, until, kinks), kinks, refine)
        return sim.f_nom * (1.0 + v), t

    return _per_gen(sim, run)


def rocof(sim, window: float, t_from: float | None = None):
    """Per generator, the largest ``|f(t) - f(t - window)| / window`` over ``t`` in
    ``[max(window, t_from), t_end]`` (windows ending at or after ``t_from``) for windows in which the machine is online throughout, and the end ``t``
    of that window: ``(hz_per_s, t_s)``.  A window may straddle restarts: ``f`` is taken from the
    segment in force at each instant (right value at a restart).  The function of ``t`` has kinks
    where ``t`` or ``t - window`` is a restart (e.g. its maximum right after a load step sits at
    ``t_step + window``); those instants are candidates and bracket ends.  Exact on the dense
    output, from the stored samples (linear between them) if ``sim.dense`` is empty."""
    window = float(window)
    if not (np.isfinite(window) and window > 0):
        raise ValueError(f"rocof: window must be a finite number > 0 s, got {window}")
    r = _restarts(sim)
    kinks, refine = np.concatenate([r, r + window]), bool(sim.dense)

    def run(g, until):
        if window > until + TIME_TOL:
            return np.nan, np.nan
        dw = _evaluator(sim, g)
        lo = window if t_from is None else max(window, float(t_from))
        if lo > until + TIME_TOL:
            return np.nan, np.nan

        def neg_rate(t):
            t = np.atleast_1d(t)
            return -np.abs(dw(t) - dw(t - window)) / window

        t, v = _lowest(neg_rate, _candidates(sim, lo, until, kinks), kinks, refine)
        return -sim.f_nom * v, t

    return _per_gen(sim, run)


def max_deviation(sim, t_from: float):
    """Per generator, the largest ``|f - f_nom|`` in mHz over ``[t_from, t_end]`` while online, and
    when: ``(mhz, t_s)``.  Exact on the dense output, from the stored samples if ``sim.dense`` is
    empty."""
    t_from = float(t_from)
    if not np.isfinite(t_from):
        raise ValueError(f"max_deviation: t_from must be finite, got {t_from}")
    kinks, refine = _restarts(sim), bool(sim.dense)
    lo = max(t_from, float(sim.t[0]))

    def run(g, until):
        if lo > until + TIME_TOL:
            return np.nan, np.nan
        dw = _evaluator(sim, g)
        t, v = _lowest(lambda s: -np.abs(dw(s)), _candidates(sim, lo, until, kinks), kinks,
                       refine)
        return -1e3 * sim.f_nom * v, t

    return _per_gen(sim, run)
