"""The one load model: what each load does over time, as rows of level, ramp and pulse changes.

Every load over time in mgdispatch is a :class:`Profile`: the events sheet and a contingency's load step
or pulses are lowered to its rows (:mod:`mgdispatch.data.profiles`), a profile sheet or file is read into
them (:mod:`mgdispatch.data.load_profile`).  One evaluator (:meth:`Profile.loads`) gives every load's P
and Q at any instants, one aggregation (:func:`loads_per_bus`) sums them per bus: the OPF's ``P_d``, the
simulator's input (``sim.from_case``), the receding-horizon forecasts and the plant all read them.

The rows (:data:`ROW_COLUMNS`), in non-decreasing t; ``load_id`` a load or ``"*"`` (every load):

* ``level``: from t on the load is scale_P x base (scale_Q x base Q, blank = scale_P) or P_d MW (Q_d
  MVAr, blank = the load's base power factor); base = the loads sheet's P_d (Q_d) x ``load_scale``;
* ``ramp``: the same value, reached at t on a straight line from the row before it (the base at t = 0);
* ``pulse``: on during [t + n period, t + n period + duration) for n = 0, 1, ... (one pulse with period
  blank; no pulse starts at or after ``until``).  A pulse with P_d adds P_d MW (Q_d MVAr) on top of the
  load; a pulse with scale_P sets the load to scale_P x base while it is on, over every other row (a
  contingency's load_pulse; its load_step is such a pulse with duration = inf, on from t for ever).

A change at t applies from t on: an instant x gets it where x >= t - eps, ``eps`` = :func:`time_tol` of
the spans involved.  Level and ramp rows are evaluated per load by one ``np.searchsorted`` (later rows
win at equal t), the pulses as boxes on the sorted instants (or by their phase for a train of more
pulses than instants), all vectorized over the instants.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..errors import Issue
from .case import Case

#: Columns of :attr:`Profile.rows`: the profile schema's (without ``notes``) and ``row``, where the row
#: sits in its sheet or file (spreadsheet numbering: header row 1; 0 for a row not read from one).
ROW_COLUMNS = ("t", "load_id", "kind", "scale_P", "scale_Q", "P_d", "Q_d", "duration", "period", "until", "row")
#: Pulse boxes made at once (memory: a few arrays of this length), whatever the number of pulse rows.
_BOX_CHUNK = 200_000
#: A pulse train of more pulses than this many times the instants evaluated is evaluated by its phase
#: at each instant rather than as boxes.
_BOXES_PER_TIME = 1


def time_tol(*spans: float) -> float:
    """The tolerance of "from t on" [s]: 1e-9 x max(1, the spans) (the case's horizon T for its events and
    contingencies; a profile's last row and the instants asked for)."""
    return 1e-9 * max(1.0, *spans)


@dataclass
class Profile:
    """What the loads do over time (module docstring)."""

    source: str  # what it was made from, for messages: "profile sheet", "ship.csv", "events sheet"
    rows: pd.DataFrame  # columns ROW_COLUMNS, in non-decreasing t (file order)
    issues: list[Issue] = field(default_factory=list)  # the warnings found reading it

    def loads(self, case: Case, times: np.ndarray, eps: float | None = None,
              scales: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """P and Q [MW, MVAr] per load at each time: arrays len(times) x len(case.loads), columns in
        case.loads.index order, load_scale included (on the scale rows and the base, not on MW rows).
        ``scales``: the multiples of the base instead (1 where no row applies; rows in scale_P only).
        ``eps`` (default :meth:`tol`): the tolerance of "from t on"."""
        times = np.asarray(times, dtype=float).reshape(-1)
        loads = case.loads
        ids = tuple(str(k) for k in loads.index)
        n, L = times.size, len(ids)
        raw_P = loads["P_d"].to_numpy(dtype=float)
        raw_Q = loads["Q_d"].to_numpy(dtype=float)
        if scales:
            base_P = base_Q = np.ones(L)
        else:
            scale = float(case.settings["load_scale"])
            base_P, base_Q = raw_P * scale, raw_Q * scale  # a scale row's value: scale x (P_d x load_scale)
        a = self._arrays()
        code = self._codes(ids)
        t, sP, MW_P, MW_Q = a["t"], a["scale_P"], a["P_d"], a["Q_d"]
        sQ = np.where(np.isnan(a["scale_Q"]), sP, a["scale_Q"])
        eps = self.tol(times) if eps is None else eps
        P = np.empty((n, L))
        Q = np.empty((n, L))
        steady, ramp = a["steady"], a["ramp"]
        by_scale = ~np.isnan(sP)
        for j in range(L):  # the loads (a few dozen), never the times
            m = steady & ((code == j) | (code == -1))
            tj = t[m]
            with np.errstate(divide="ignore", invalid="ignore"):  # a base P_d of 0 only on rows that give Q_d
                q_pf = np.where(np.isnan(MW_Q[m]), MW_P[m] * raw_Q[j] / raw_P[j], MW_Q[m])
            vP = np.where(by_scale[m], sP[m] * base_P[j], MW_P[m])
            vQ = np.where(by_scale[m], sQ[m] * base_Q[j], q_pf)
            P[:, j] = _steady_values(times, tj, vP, ramp[m], base_P[j], eps)
            Q[:, j] = _steady_values(times, tj, vQ, ramp[m], base_Q[j], eps)
        adds = np.flatnonzero(~steady & ~by_scale)
        if adds.size and n:
            dP, dQ = _pulse_values(times, t[adds], a["duration"][adds], a["period"][adds], a["until"][adds],
                                   MW_P[adds], np.nan_to_num(MW_Q[adds]), code[adds], L, eps)
            P += dP
            Q += dQ
        for i in np.flatnonzero(~steady & by_scale):  # the pulses that set the load, in row order
            on = self._on(i, times, eps)
            cols = slice(None) if code[i] < 0 else code[i]
            P[on, cols] = sP[i] * base_P[cols]
            Q[on, cols] = sQ[i] * base_Q[cols]
        return P, Q

    def bus_loads(self, case: Case, times: np.ndarray, eps: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The same summed per bus (:func:`loads_per_bus`): len(times) x len(case.buses), columns in
        case.buses.index order (MW, MVAr)."""
        return loads_per_bus(case, *self.loads(case, times, eps))

    def pulse_edges(self, times: np.ndarray, eps: float) -> np.ndarray:
        """The instants of ``times`` (sorted, e.g. the fast grid) at which a pulse of finite duration turns
        on or off: where its on-state differs from the instant before (each row on its own)."""
        times = np.asarray(times, dtype=float).reshape(-1)
        a = self._arrays()
        edge = np.zeros(times.size, dtype=bool)
        for i in np.flatnonzero(~a["steady"] & np.isfinite(a["duration"])):
            on = self._on(i, times, eps)
            edge[1:] |= on[1:] != on[:-1]
        return times[edge]

    def _on(self, i: int, times: np.ndarray, eps: float) -> np.ndarray:
        """Where pulse row ``i`` is on at ``times`` (any order)."""
        if not times.size:
            return np.zeros(0, dtype=bool)
        a = self._arrays()
        order = np.argsort(times, kind="stable")
        ts = times[order]
        boxes, phased = _boxes(ts, a["t"][i:i + 1], a["duration"][i:i + 1], a["period"][i:i + 1],
                               a["until"][i:i + 1], eps)
        if phased.size:
            on_sorted = _phase_on(ts, a["t"][i], a["duration"][i], a["period"][i], a["until"][i], eps)
        else:
            count = np.zeros(ts.size + 1, dtype=np.int64)
            for _, lo, hi in boxes:
                np.add.at(count, lo, 1)
                np.add.at(count, hi, -1)
            on_sorted = np.cumsum(count[:-1]) > 0
        on = np.empty(times.size, dtype=bool)
        on[order] = on_sorted
        return on

    def _arrays(self) -> dict[str, np.ndarray]:
        """The rows as numpy arrays (made once per rows frame: treat ``rows`` as read-only)."""
        cache = self.__dict__.get("_cache")
        if cache is None or cache[0] is not self.rows:
            r = self.rows
            a = {c: r[c].to_numpy(dtype=float) for c in ("t", "scale_P", "scale_Q", "P_d", "Q_d", "duration",
                                                         "period", "until")}
            kind = r["kind"].to_numpy(dtype=object)
            a["steady"], a["ramp"] = kind != "pulse", kind == "ramp"
            pulse = ~a["steady"]
            d = a["duration"][pulse]
            ends = np.concatenate([a["t"], (a["t"][pulse] + np.where(np.isfinite(d), d, 0.0)), a["until"][pulse]])
            a["end"] = np.array([float(np.nanmax(ends)) if ends.size else 0.0])
            cache = (r, a, {})
            self.__dict__["_cache"] = cache
        return cache[1]

    def _codes(self, ids: tuple[str, ...]) -> np.ndarray:
        """Index of each row's load in ``ids``, -1 for "*" (ValueError for a load the case does not have:
        a profile evaluated against another case than the one it was checked against)."""
        self._arrays()
        known = self.__dict__["_cache"][2]
        if ids not in known:
            lookup = {k: j for j, k in enumerate(ids)}
            lookup["*"] = -1
            load_ids = self.rows["load_id"].to_numpy(dtype=object)
            codes = np.fromiter((lookup.get(str(x), -2) for x in load_ids), dtype=np.int64, count=load_ids.size)
            if (codes == -2).any():
                bad = sorted({str(x) for x, c in zip(load_ids, codes) if c == -2})
                raise ValueError(f"{self.source}: load(s) {', '.join(bad[:5])} are not loads of this case")
            known[ids] = codes
        return known[ids]

    @property
    def end_s(self) -> float:
        """The last time any row sets something: the largest t, a single pulse's end, a pulse train's
        until where given (a train without until repeats for ever and counts with its first pulse; a
        pulse on for ever, with its t)."""
        return float(self._arrays()["end"][0])

    def tol(self, times: np.ndarray) -> float:
        """The profile's own tolerance of "from t on": :func:`time_tol` of its last row (:attr:`end_s`)
        and the largest time asked for."""
        top = float(np.max(np.abs(times))) if times.size else 0.0
        return time_tol(self.end_s, top)


def loads_per_bus(case: Case, P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-load powers (times x loads, in case.loads order; MW, MVAr) summed per bus (times x buses, in
    case.buses order): the one aggregation of loads to buses.  A bus's loads are added in load order
    (a pandas group sum where a bus has more than two)."""
    buses = list(case.buses.index)
    where = {b: i for i, b in enumerate(buses)}
    at = np.array([where.get(b, -1) for b in case.loads["bus"]], dtype=np.int64)
    if at.size and at.min() >= 0 and np.bincount(at, minlength=len(buses)).max() <= 2:
        # at most two loads per bus: a + b is what the pandas sum gives (its compensation starts at 0),
        # without the cost of a groupby on every call
        return _two_per_bus(P, at, len(buses)), _two_per_bus(Q, at, len(buses))
    ids = list(case.loads.index)
    bus = case.loads["bus"]
    return tuple(pd.DataFrame(X, columns=ids).T.groupby(bus).sum().T.reindex(columns=buses, fill_value=0.0)
                 .to_numpy(dtype=float) for X in (P, Q))


def _two_per_bus(X: np.ndarray, at: np.ndarray, n_buses: int) -> np.ndarray:
    """Per-load columns summed per bus, in load order, where no bus has more than two loads."""
    out = np.zeros((X.shape[0], n_buses))
    first = np.ones(at.size, dtype=bool)
    seen: set[int] = set()
    for j, b in enumerate(at.tolist()):
        first[j] = b not in seen
        seen.add(b)
    out[:, at[first]] = X[:, first]
    out[:, at[~first]] += X[:, ~first]
    return out


def _steady_values(times: np.ndarray, tr: np.ndarray, v: np.ndarray, is_ramp: np.ndarray, base: float,
                   eps: float) -> np.ndarray:
    """One load's value at ``times`` from its level and ramp rows (times ``tr``, non-decreasing, values
    ``v``): the last row with ``times >= tr - eps`` (later rows win at equal t), or on the way to the next
    row when that is a ramp (from the value of the row before it, or the base at t = 0)."""
    if tr.size == 0:
        return np.full(times.size, base)
    k = np.searchsorted(tr - eps, times, side="right") - 1
    have = k >= 0
    kc = np.maximum(k, 0)
    out = np.where(have, v[kc], base)
    nxt = np.minimum(k + 1, tr.size - 1)
    toward = (k + 1 < tr.size) & is_ramp[nxt]
    if toward.any():
        t0 = np.where(have, tr[kc], 0.0)
        t1 = tr[nxt]
        span = t1 - t0
        frac = np.clip((times - t0) / np.where(span > 0, span, 1.0), 0.0, 1.0)
        out = np.where(toward, out + frac * (v[nxt] - out), out)
    return out


def _boxes(ts: np.ndarray, t, width, period, until, eps):
    """The pulses of pulse rows (arrays ``t``, ``width``, ``period``, ``until``) as boxes on the sorted
    instants ``ts``: an iterator of ``(rows, lo, hi)``, pulse by pulse in chunks of at most _BOX_CHUNK,
    each on ``ts[lo:hi]`` (``ts >= start - eps`` and ``ts < start + width - eps``, start = t + n period),
    only the pulses that can touch the instants and start before ``until``; and the rows of trains of
    more pulses than instants, left to :func:`_phase_on`."""
    n = ts.size
    lo_t, hi_t = ts[0], ts[-1]
    train = ~np.isnan(period)
    p = np.where(train, period, 1.0)
    # first and last pulse that can touch [lo_t, hi_t] and start before until
    first = np.where(train, np.maximum(0.0, np.floor((lo_t + eps - t - width) / p)), 0.0)  # one early at most
    last = np.where(train, np.floor((hi_t + eps - t) / p), 0.0)
    last = np.where(~np.isnan(until) & train, np.minimum(last, np.ceil((until - eps - t) / p) - 1), last)
    count = np.maximum(last - first + 1, 0).astype(np.int64)
    phased = count > _BOXES_PER_TIME * n + 1
    boxes = np.where(phased, 0, count)

    def chunks():
        csum = np.cumsum(boxes)
        a = 0
        while a < t.size and csum[-1] > (csum[a - 1] if a else 0):
            done = csum[a - 1] if a else 0
            b = max(a + 1, int(np.searchsorted(csum, done + _BOX_CHUNK, side="right")))
            rows = np.arange(a, b)
            nb = boxes[rows]
            row = np.repeat(rows, nb)
            k = np.arange(row.size) - np.repeat(np.cumsum(nb) - nb, nb) + first[row].astype(np.int64)
            start = t[row] + np.where(train[row], k * p[row], 0.0)
            yield row, np.searchsorted(ts, start - eps, side="left"), np.searchsorted(ts, start + width[row] - eps,
                                                                                       side="left")
            a = b

    return chunks(), np.flatnonzero(phased)


def _phase_on(ts: np.ndarray, t: float, width: float, period: float, until: float, eps: float) -> np.ndarray:
    """Where a pulse train is on at the instants ``ts``, by each instant's phase in the train: during
    [t + n period, t + n period + width) (tolerance eps at both ends) for the n that start before until."""
    since = ts - t
    since = np.where(since >= -eps, np.mod(since + eps, period) - eps, since)
    on = (since >= -eps) & (since < width - eps)
    if not np.isnan(until):
        on &= t + np.floor((ts - t + eps) / period) * period < until - eps
    return on


def _pulse_values(times, t, width, period, until, dP, dQ, code, L, eps) -> tuple[np.ndarray, np.ndarray]:
    """What the pulse rows that add MW add (times x loads, MW and MVAr): the boxes of :func:`_boxes` (and
    the long trains by :func:`_phase_on`) on the sorted times."""
    n = times.size
    order = np.argsort(times, kind="stable")
    ts = times[order]
    P = np.zeros((n, L))
    Q = np.zeros((n, L))
    boxes, phased = _boxes(ts, t, width, period, until, eps)
    for row, lo, hi in boxes:
        _add_boxes(P, Q, lo, hi, dP[row], dQ[row], code[row], L)
    for i in phased:
        on = _phase_on(ts, t[i], width[i], period[i], until[i], eps)
        cols = slice(None) if code[i] < 0 else code[i]
        P[on, cols] += dP[i]
        Q[on, cols] += dQ[i]
    out_P, out_Q = np.empty_like(P), np.empty_like(Q)
    out_P[order], out_Q[order] = P, Q
    return out_P, out_Q


def _add_boxes(P, Q, lo, hi, dP, dQ, code, L) -> None:
    """Add boxes [lo, hi) of the sorted instants to P, Q (in place): a difference array per load summed
    up, reset to exactly 0 wherever no box is on (so rounding cannot build up across pulses)."""
    n = P.shape[0]
    keep = hi > lo
    lo, hi, dP, dQ, code = lo[keep], hi[keep], dP[keep], dQ[keep], code[keep]
    every = code < 0
    cols = np.where(every, L, code)  # column L collects the "*" rows, added to every load below
    diff_P = np.zeros((n + 1, L + 1))
    diff_Q = np.zeros((n + 1, L + 1))
    on = np.zeros((n + 1, L + 1), dtype=np.int64)
    np.add.at(diff_P, (lo, cols), dP)
    np.add.at(diff_P, (hi, cols), -dP)
    np.add.at(diff_Q, (lo, cols), dQ)
    np.add.at(diff_Q, (hi, cols), -dQ)
    np.add.at(on, (lo, cols), 1)
    np.add.at(on, (hi, cols), -1)
    diff_P, diff_Q, on = diff_P[:n], diff_Q[:n], on[:n]
    diff_P[:, :L] += diff_P[:, L:]
    diff_Q[:, :L] += diff_Q[:, L:]
    on[:, :L] += on[:, L:]
    P += _settled(np.cumsum(diff_P[:, :L], axis=0), np.cumsum(on[:, :L], axis=0))
    Q += _settled(np.cumsum(diff_Q[:, :L], axis=0), np.cumsum(on[:, :L], axis=0))


def _settled(total: np.ndarray, count: np.ndarray) -> np.ndarray:
    """``total`` (a running sum of box steps) measured from its value at the last instant no box was
    on, and exactly 0 there."""
    off = count == 0
    idx = np.where(off, np.arange(total.shape[0])[:, None], -1)
    idx = np.maximum.accumulate(idx, axis=0)
    base = np.where(idx >= 0, np.take_along_axis(total, np.maximum(idx, 0), axis=0), 0.0)
    return np.where(off, 0.0, total - base)

