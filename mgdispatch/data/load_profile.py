"""Load profiles: what each load does over a run, as rows of level, ramp and pulse changes.

A profile is read from a workbook's ``profile`` sheet (:func:`read_profile_sheet`), from a ``.csv`` or
``.parquet`` file with the same columns (:func:`read_profile`), or made from the case's events sheet
(:func:`profile_from_events`).  Every row is checked at once (numpy masks over the columns, no loop
over rows) and every problem is an :class:`~mgdispatch.errors.Issue` at its row: ``profile!C7`` in a
sheet, ``ship.csv!C7`` in a file (header = row 1, first record = row 2, the column's letter from its
position in the file; Parquet numbered the same way).  At most :data:`MAX_MESSAGES` errors and as many
warnings are listed, then how many more there are, so a file with a million bad rows stays readable.

The file's size (``Limits.profile_mib``) and its rows (``Limits.profile_rows``) are checked before any
value is converted; nothing else is read, and nothing is written.

:meth:`Profile.loads_MW` evaluates the profile on any times, vectorized: per load one
``np.searchsorted`` over its level and ramp rows (linear between a ramp and the row before it), and
the pulses as boxes on the sorted times (or modular arithmetic for a train of more pulses than
times).  The semantics are those of the events sheet (:func:`mgdispatch.data.profiles.load_scales`):
a scale row is a multiple of the load's base times ``load_scale``, a change at t applies from t on
(an instant within 1e-9 x max(1, largest time) of t gets the new value), and the loads of a bus are
summed by :func:`mgdispatch.data.profiles.sum_per_bus`.
"""
from __future__ import annotations

import csv
import io
import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from openpyxl.utils import get_column_letter

from ..errors import Issue, WorkbookError
from ..limits import Limits, how_to_raise
from .case import Case, Locator
from .parse import EXCEL_ERRORS, did_you_mean, parse_sheet
from .profiles import pulse_on, sum_per_bus
from .schema import MAGNITUDE_MAX, MAGNITUDE_MIN, PROFILE, Column
from .xlsx import RawSheet

#: Columns of :attr:`Profile.rows`: the schema's (without ``notes``) and ``row``, where the row sits in
#: its sheet or file (spreadsheet numbering: header row 1; 0 for a row not read from one).
ROW_COLUMNS = ("t", "load_id", "kind", "scale_P", "scale_Q", "P_d", "Q_d", "duration", "period", "until", "row")
#: The suffixes a profile file may have, and what each is.
SUFFIXES = (".csv", ".parquet")
#: Errors (and, apart, warnings) listed per profile; the rest are counted in one closing message.
MAX_MESSAGES = 50
#: A pulse train of more pulses than this many times the instants evaluated is evaluated by modular
#: arithmetic on the instants rather than as boxes.
#: Pulse boxes made at once (memory: a few arrays of this length), whatever the number of pulse rows.
_BOX_CHUNK = 200_000
#: The longest text a profile cell may hold (a load id, a kind); longer is refused before it is converted,
#: and a message quotes at most the first :data:`QUOTED` characters of a value.
MAX_TEXT, QUOTED = 200, 60
_BOXES_PER_TIME = 1
_MIB = 1024 * 1024
_SPEC = {c.name: c for c in PROFILE.columns}
_FLOATS = [c.name for c in PROFILE.columns if c.dtype == "float"]
_TEXTS = [c.name for c in PROFILE.columns if c.dtype == "str"]


@dataclass
class Profile:
    """A validated load profile."""

    source: str  # what it was read from, for messages: "profile sheet", "ship.csv", "events sheet"
    rows: pd.DataFrame  # validated rows, columns ROW_COLUMNS, in file order (non-decreasing t)
    issues: list[Issue] = field(default_factory=list)  # the warnings found reading it

    def loads_MW(self, case: Case, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """P and Q [MW, MVAr] per load at each time: arrays len(times) x len(case.loads), columns in
        case.loads.index order, load_scale included (on the scale rows and the base, not on MW rows)."""
        times = np.asarray(times, dtype=float).reshape(-1)
        loads = case.loads
        ids = tuple(str(k) for k in loads.index)
        n, L = times.size, len(ids)
        scale = float(case.settings["load_scale"])
        raw_P = loads["P_d"].to_numpy(dtype=float)
        raw_Q = loads["Q_d"].to_numpy(dtype=float)
        base_P, base_Q = raw_P * scale, raw_Q * scale  # as profiles._per_bus: (P_d x load_scale), then x scale
        a = self._arrays()
        code = self._codes(ids)
        t, sP, MW_P, MW_Q = a["t"], a["scale_P"], a["P_d"], a["Q_d"]
        sQ = np.where(np.isnan(a["scale_Q"]), sP, a["scale_Q"])
        eps = self._eps(times)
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
        pulses = np.flatnonzero(~steady)
        if pulses.size and n:
            dP, dQ = _pulse_values(times, t[pulses], a["duration"][pulses], a["period"][pulses], a["until"][pulses],
                                   MW_P[pulses], np.nan_to_num(MW_Q[pulses]), code[pulses], L, eps)
            P += dP
            Q += dQ
        return P, Q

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
            ends = np.concatenate([a["t"], (a["t"] + a["duration"])[pulse], a["until"][pulse]])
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

    def bus_loads(self, case: Case, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The same summed per bus: len(times) x len(case.buses), columns in case.buses.index order
        (MW, MVAr), by the aggregation :func:`mgdispatch.data.profiles.bus_loads` uses."""
        return loads_per_bus(case, *self.loads_MW(case, times))

    @property
    def end_s(self) -> float:
        """The last time any row sets something: the largest t, a single pulse's end, a pulse train's
        until where given (a train without until repeats for ever and counts with its first pulse)."""
        return float(self._arrays()["end"][0])

    def _eps(self, times: np.ndarray) -> float:
        """The tolerance of "from t on": 1e-9 x max(1, the largest time of the rows or asked for)."""
        top = float(np.max(np.abs(times))) if times.size else 0.0
        return 1e-9 * max(1.0, self.end_s, top)


def loads_per_bus(case: Case, P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-load powers (times x loads, in case.loads order; MW, MVAr) summed per bus (times x buses, in
    case.buses order), exactly as :func:`mgdispatch.data.profiles.sum_per_bus` sums them."""
    buses = list(case.buses.index)
    where = {b: i for i, b in enumerate(buses)}
    at = np.array([where.get(b, -1) for b in case.loads["bus"]], dtype=np.int64)
    if at.size and at.min() >= 0 and np.bincount(at, minlength=len(buses)).max() <= 2:
        # at most two loads per bus: a + b is what the pandas sum gives (its compensation starts at 0),
        # without the cost of a groupby on every call
        return _two_per_bus(P, at, len(buses)), _two_per_bus(Q, at, len(buses))
    ids = list(case.loads.index)
    Pb, Qb = sum_per_bus(case, pd.DataFrame(P, columns=ids), pd.DataFrame(Q, columns=ids))
    return Pb.to_numpy(dtype=float), Qb.to_numpy(dtype=float)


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
    ``v``): the last row at or before the instant (later rows win at equal t), or on the way to the next
    row when that is a ramp (from the value of the row before it, or the base at t = 0)."""
    if tr.size == 0:
        return np.full(times.size, base)
    k = np.searchsorted(tr, times + eps, side="right") - 1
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


def _pulse_values(times, t, width, period, until, dP, dQ, code, L, eps) -> tuple[np.ndarray, np.ndarray]:
    """What the pulse rows add (times x loads, MW and MVAr): each pulse n of a row is on during
    [t + n period, t + n period + width) (with the tolerance eps on both ends, as profiles.pulse_on),
    for the n whose start is before ``until``; only the pulses that overlap the times are made."""
    n = times.size
    order = np.argsort(times, kind="stable")
    ts = times[order]
    lo_t, hi_t = ts[0], ts[-1]
    train = ~np.isnan(period)
    p = np.where(train, period, 1.0)
    # first and last pulse that can touch [lo_t, hi_t] and start before until
    first = np.where(train, np.maximum(0.0, np.floor((lo_t + eps - t - width) / p)), 0.0)  # one early at most
    last = np.where(train, np.floor((hi_t + eps - t) / p), 0.0)
    last = np.where(~np.isnan(until) & train, np.minimum(last, np.ceil((until - eps - t) / p) - 1), last)
    count = np.maximum(last - first + 1, 0).astype(np.int64)
    modular = count > _BOXES_PER_TIME * n + 1
    boxes = np.where(modular, 0, count)
    P = np.zeros((n, L))
    Q = np.zeros((n, L))
    csum = np.cumsum(boxes)
    a = 0
    while a < t.size and csum[-1] > (csum[a - 1] if a else 0):  # rows in chunks of at most _BOX_CHUNK boxes
        done = csum[a - 1] if a else 0
        b = max(a + 1, int(np.searchsorted(csum, done + _BOX_CHUNK, side="right")))
        rows = np.arange(a, b)
        nb = boxes[rows]
        row = np.repeat(rows, nb)
        k = np.arange(row.size) - np.repeat(np.cumsum(nb) - nb, nb) + first[row].astype(np.int64)
        start = t[row] + np.where(train[row], k * p[row], 0.0)
        lo = np.searchsorted(ts, start - eps, side="left")
        hi = np.searchsorted(ts, start + width[row] - eps, side="left")
        _add_boxes(P, Q, lo, hi, dP[row], dQ[row], code[row], L)
        a = b
    for i in np.flatnonzero(modular):  # a train of more pulses than instants: each instant's pulse by its phase
        on = pulse_on({"t": t[i], "duration": width[i], "period": period[i]}, ts, eps)
        if not np.isnan(until[i]):
            since = np.floor((ts - t[i] + eps) / period[i])
            on &= t[i] + since * period[i] < until[i] - eps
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


# ----------------------------------------------------------------------------- the events sheet as a profile


def profile_from_events(case: Case) -> Profile:
    """The case's events sheet as level rows, in time order (sheet order at equal times), so the
    paper's 40 % step is one profile: its loads are those of :func:`mgdispatch.data.profiles.bus_loads`."""
    order = np.argsort(case.events["t"].to_numpy(dtype=float), kind="stable")
    ev = case.events.iloc[order]
    where = case.locator.rows.get("events", {})
    rows = pd.DataFrame({
        "t": ev["t"].to_numpy(dtype=float),
        "load_id": ev["load_id"].astype(object).to_numpy(dtype=object),
        "kind": np.full(len(ev), "level", dtype=object),
        "scale_P": ev["scale_P"].to_numpy(dtype=float),
        "scale_Q": ev["scale_Q"].to_numpy(dtype=float),
        **{c: np.full(len(ev), np.nan) for c in ("P_d", "Q_d", "duration", "period", "until")},
        "row": np.array([where.get(k, 0) for k in ev.index], dtype=np.int64),
    }, columns=list(ROW_COLUMNS))
    return Profile("events sheet", rows)


# ----------------------------------------------------------------------------- reading


def read_profile(path: str | os.PathLike, case: Case, limits: Limits | None = None) -> Profile:
    """A profile file (``.csv`` or ``.parquet``, by its suffix; anything else is an error), checked
    against ``case``; WorkbookError listing every problem (its warnings are on ``Profile.issues``)."""
    profile, issues = profile_file(path, case, limits)
    if profile is None:
        raise WorkbookError(issues, path=str(path))
    return profile


def read_profile_sheet(raw: RawSheet, case: Case, limits: Limits | None = None) -> Profile:
    """The ``profile`` table sheet of a workbook, checked against ``case``; WorkbookError listing
    every problem (its warnings are on ``Profile.issues``)."""
    profile, issues = profile_sheet(raw, case, limits)
    if profile is None:
        raise WorkbookError(issues, path=raw.name)
    return profile


def profile_file(path: str | os.PathLike, case: Case, limits: Limits | None = None
                 ) -> tuple[Profile | None, list[Issue]]:
    """:func:`read_profile` returning its issues: ``(profile, warnings)`` or ``(None, every issue)``."""
    limits = limits or Limits.current()
    p = Path(path)
    label = p.name
    suffix = p.suffix.lower()
    if suffix not in SUFFIXES:
        what = suffix or "a file without a suffix"
        return None, [Issue(label, None, f"a load profile is a .csv or .parquet file, not {what} ({p.name})")]
    why = _file_problem(p, limits)
    if why:
        return None, [Issue(label, None, why)]
    report = _Report(label)
    table = (_csv_table if suffix == ".csv" else _parquet_table)(p, limits, report)
    if table is None:
        return None, report.done()
    return _finish(table, case, report, label)


def profile_sheet(raw: RawSheet, case: Case, limits: Limits | None = None) -> tuple[Profile | None, list[Issue]]:
    """:func:`read_profile_sheet` returning its issues: ``(profile, warnings)`` or ``(None, every issue)``."""
    limits = limits or Limits.current()
    report = _Report(raw.name)
    if len(raw.rows) > limits.profile_rows:
        report.add(None, f"the profile has {len(raw.rows):,} rows, more than the limit of {limits.profile_rows:,} "
                         f"({how_to_raise('profile_rows')})")
        return None, report.done()
    loc, issues = Locator(), []
    df = parse_sheet(raw, PROFILE, loc, issues)
    for i in issues:
        report.put(i)
    if any(c not in raw.header for c in ("t", "load_id")):
        return None, report.done()  # reported by parse_sheet (missing column)
    n = len(df)
    rows = np.array([loc.rows[PROFILE.name][str(i)] for i in range(n)], dtype=np.int64)
    failed = {c: np.zeros(n, dtype=bool) for c in _SPEC}
    for sheet, key, col in loc.failed:
        if sheet == PROFILE.name and col in failed:
            failed[col][int(key)] = True
    values = {c: df[c].to_numpy(dtype=float) if c in _FLOATS else df[c].to_numpy(dtype=object) for c in _SPEC}
    return _finish(_Table(values, rows, dict(loc.letters.get(PROFILE.name, {})), failed), case, report, "profile sheet")


@dataclass
class _Table:
    """Typed columns of a profile (floats NaN where blank, texts None), where each row and column sits,
    and which values failed to convert (already reported: not blank, but no value)."""

    values: dict[str, np.ndarray]
    rows: np.ndarray
    letters: dict[str, str]
    failed: dict[str, np.ndarray]

    def cell(self, column: str, i: int) -> str:
        letter = self.letters.get(column)
        return f"{letter}{self.rows[i]}" if letter else f"{self.rows[i]}:{self.rows[i]}"


class _Report:
    """The issues of one profile, at most MAX_MESSAGES errors and as many warnings, then a count."""

    def __init__(self, source: str):
        self.source = source
        self.issues: list[Issue] = []
        self.count = {"error": 0, "warning": 0}

    def put(self, issue: Issue) -> None:
        self.count[issue.severity] += 1
        if self.count[issue.severity] <= MAX_MESSAGES:
            self.issues.append(issue)

    def add(self, cell: str | None, message: str, severity: str = "error") -> None:
        self.put(Issue(self.source, cell, message, severity))

    def each(self, mask: np.ndarray, where, message, severity: str = "error") -> None:
        """One issue per row of ``mask`` (``where(i)`` its cell, ``message(i)`` its text), the first ones."""
        idx = np.flatnonzero(mask)
        room = max(0, MAX_MESSAGES - self.count[severity])
        for i in idx[:room]:
            self.issues.append(Issue(self.source, where(i), message(i), severity))
        self.count[severity] += idx.size

    @property
    def errors(self) -> int:
        return self.count["error"]

    def done(self) -> list[Issue]:
        out = list(self.issues)
        for severity, what in (("error", "error(s)"), ("warning", "warning(s)")):
            more = self.count[severity] - MAX_MESSAGES
            if more > 0:
                out.append(Issue(self.source, None, f"and {more:,} more {what} (the first {MAX_MESSAGES} are listed)",
                                 severity))
        return out


def _file_problem(p: Path, limits: Limits) -> str | None:
    """Why the profile file cannot be read (missing, not a regular file, too large), or None."""
    try:
        st = p.stat()
    except FileNotFoundError:
        return f"file not found: {p}"
    except OSError as exc:
        return f"cannot read {p}: {exc.strerror or exc}"
    if not stat.S_ISREG(st.st_mode):
        return f"{p} is not a regular file (a folder, device, pipe or socket); give a .csv or .parquet file"
    cap = limits.profile_mib * _MIB
    if st.st_size > cap:
        return (f"the file is {st.st_size / _MIB:.1f} MiB, larger than the limit of {limits.profile_mib:g} MiB for a "
                f"load profile ({how_to_raise('profile_mib')})")
    return None


def _too_many_rows(n: int, limits: Limits, at_least: bool = False) -> str | None:
    if n > limits.profile_rows:
        return (f"the file holds {'at least ' if at_least else ''}{n:,} rows, more than the limit of "
                f"{limits.profile_rows:,} for a load profile ({how_to_raise('profile_rows')})")
    return None


def _isin(a: np.ndarray, values) -> np.ndarray:
    """Elementwise membership for an object array holding None (pandas: no sorting of mixed types)."""
    return pd.Series(a, dtype=object).isin(list(values)).to_numpy(dtype=bool)


def _count_lines(p: Path, stop: int) -> int:
    """Lines of a text file (a last line without a newline counts), read in chunks; stops counting
    once past ``stop``."""
    lines, last = 0, b"\n"
    with open(p, "rb") as f:
        while lines <= stop:
            chunk = f.read(_MIB)
            if not chunk:
                break
            lines += chunk.count(b"\n")
            last = chunk[-1:]
    return lines + (last != b"\n")


_RAGGED = re.compile(r"Expected (\d+) fields in line (\d+), saw (\d+)")


def _csv_table(p: Path, limits: Limits, report: _Report) -> _Table | None:
    """A CSV file's columns typed (all read as text, then converted column by column)."""
    with open(p, "rb") as f:
        head = f.read(64 * 1024)
    if head.startswith(b"PK\x03\x04"):
        report.add(None, "the file is a zip archive (an .xlsx workbook?), not a CSV text file")
        return None
    lines = _count_lines(p, limits.profile_rows + 1)
    why = _too_many_rows(lines - 1, limits, at_least=lines > limits.profile_rows + 1)
    if why:
        report.add(None, why)
        return None
    try:
        first = head.split(b"\n", 1)[0].decode("utf-8-sig").rstrip("\r")
    except UnicodeDecodeError:
        report.add(None, "the file is not UTF-8 text; save it as CSV UTF-8")
        return None
    if not first.strip():
        report.add("1:1", "the first line holds no column names: a profile file starts with a header row "
                          "(t, load_id, kind, ...)")
        return None
    sep = ";" if ";" in first and "," not in first else ","
    header = next(csv.reader(io.StringIO(first), delimiter=sep))
    try:
        data = pd.read_csv(p, sep=sep, header=None, names=list(range(len(header))), index_col=False, skiprows=1,
                           dtype=str, keep_default_na=False, na_filter=False, skip_blank_lines=False,
                           encoding="utf-8-sig", engine="c")
    except pd.errors.EmptyDataError:
        data = pd.DataFrame({j: pd.Series([], dtype=str) for j in range(len(header))})
    except UnicodeDecodeError:
        report.add(None, "the file is not UTF-8 text; save it as CSV UTF-8")
        return None
    except pd.errors.ParserError as exc:
        m = _RAGGED.search(str(exc))
        if m:
            want, line, saw = m.groups()
            report.add(f"{line}:{line}", f"row {line} has {saw} values, more than the {len(header)} columns of the "
                                         f"header (a value holding a {sep!r} must be quoted"
                                         + ("; a decimal comma?)" if sep == "," else ")"))
        else:
            report.add(None, f"cannot read the CSV file ({exc})")
        return None
    except (OSError, ValueError) as exc:
        report.add(None, f"cannot read the CSV file ({type(exc).__name__}: {exc})")
        return None
    positions = _header(report, [h.strip() for h in header])
    if positions is None:
        return None
    raw = {c: data.iloc[:, j].fillna("") for c, j in positions.items()}
    blank_row = np.ones(len(data), dtype=bool)
    for j in range(data.shape[1]):
        blank_row &= (data.iloc[:, j].fillna("").str.strip() == "").to_numpy()
    keep = ~blank_row
    rows = np.arange(len(data), dtype=np.int64)[keep] + 2
    raw = {c: s[keep].reset_index(drop=True) for c, s in raw.items()}
    return _typed(raw, rows, positions, report, decimal_comma=sep == ";")


def _parquet_table(p: Path, limits: Limits, report: _Report) -> _Table | None:
    """A Parquet file's columns typed; its row count, from the metadata, checked before any is read."""
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(p)
        n = pf.metadata.num_rows
        names = list(pf.schema_arrow.names)
    except Exception as exc:  # noqa: BLE001 - any failure to open means the same to the user
        report.add(None, f"cannot read the Parquet file ({type(exc).__name__}: {exc})")
        return None
    why = _too_many_rows(n, limits)
    if why:
        report.add(None, why)
        return None
    md = pf.metadata
    unpacked = sum(md.row_group(i).total_byte_size for i in range(md.num_row_groups))
    if unpacked > limits.profile_mib * 2**20:
        report.add(None, f"the Parquet file's data is {unpacked / 2**20:.0f} MiB uncompressed, more than the limit "
                         f"of {limits.profile_mib:g} MiB; {how_to_raise('profile_mib')}")
        return None
    positions = _header(report, names)
    if positions is None:
        return None
    text = [names[j] for c, j in positions.items() if c not in _FLOATS]
    try:  # text columns as dictionaries first: a long value repeated in every row is checked once
        table = pq.ParquetFile(p, read_dictionary=text).read(columns=[names[j] for j in positions.values()])
    except Exception as exc:  # noqa: BLE001
        report.add(None, f"cannot read the Parquet file ({type(exc).__name__}: {exc})")
        return None
    raw = {}
    for c, j in positions.items():
        col = table.column(names[j])
        if names[j] in text and _longest_text(col) > MAX_TEXT:
            report.add(f"{get_column_letter(j + 1)}1", f"column {c!r} holds a value longer than {MAX_TEXT} "
                                                         "characters (an id or a kind is a short name)")
            return None
        try:
            raw[c] = col.to_pandas()
        except Exception as exc:  # noqa: BLE001 - an Arrow type pandas cannot hold
            report.add(f"{get_column_letter(j + 1)}1", f"column {c!r} cannot be read ({type(exc).__name__}: {exc})")
            return None
        if not (pd.api.types.is_numeric_dtype(raw[c]) or pd.api.types.is_string_dtype(raw[c])
                or pd.api.types.is_object_dtype(raw[c])):
            report.add(f"{get_column_letter(j + 1)}1", f"column {c!r} holds {col.type} values, not "
                                                         f"{'numbers' if c in _FLOATS else 'text'}")
            return None
    rows = np.arange(n, dtype=np.int64) + 2
    return _typed(raw, rows, positions, report, decimal_comma=False)


def _q(v) -> str:
    """A cell's text quoted for a message: at most QUOTED characters of it."""
    text = str(v)
    return repr(text) if len(text) <= QUOTED else repr(text[:QUOTED]) + f"... ({len(text)} characters)"


def _longest_text(col) -> int:
    """The longest value (characters) of a text column read as a dictionary (0 for another type)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    longest = 0
    for chunk in col.chunks:
        values = chunk.dictionary if pa.types.is_dictionary(chunk.type) else chunk
        if pa.types.is_string(values.type) or pa.types.is_large_string(values.type):
            m = pc.max(pc.utf8_length(values)).as_py()
            longest = max(longest, m or 0)
    return longest


def _header(report: _Report, names: list[str]) -> dict[str, int] | None:
    """Position (0-based) of each known column; unknown ones are warnings, a missing t or load_id an error."""
    positions: dict[str, int] = {}
    known = PROFILE.column_names
    for j, name in enumerate(names):
        cell = f"{get_column_letter(j + 1)}1"
        if not name:
            continue
        if name in positions:
            report.add(cell, f"duplicate column {name!r}; only the first is read", "warning")
        elif name in known:
            positions[name] = j
        else:
            report.add(cell, f"unknown column {name!r} is ignored{did_you_mean(name, known)}", "warning")
    missing = [c for c in PROFILE.columns if c.required and c.name not in positions]
    for c in missing:
        report.add("1:1", f"missing column {c.name!r} ({c.doc})")
    return None if missing else positions


def _describe(c: Column) -> str:
    return f"column {c.name!r}" + (f" [{c.unit}]" if c.unit and c.unit != "-" else "")


def _typed(raw: dict[str, pd.Series], rows: np.ndarray, positions: dict[str, int], report: _Report,
           decimal_comma: bool) -> _Table:
    """Every column converted to its type at once; each bad cell reported at its row."""
    n = rows.size
    letters = {c: get_column_letter(j + 1) for c, j in positions.items()}
    table = _Table({}, rows, letters, {})
    for c in PROFILE.columns:
        if c.name not in raw:
            table.values[c.name] = (np.full(n, np.nan) if c.dtype == "float"
                                    else np.full(n, None if c.default in (None, "") else c.default, dtype=object))
            table.failed[c.name] = np.zeros(n, dtype=bool)
            continue
        s = raw[c.name]
        if c.dtype == "float":
            table.values[c.name], table.failed[c.name] = _floats(s, c, table, report, decimal_comma)
        else:
            table.values[c.name], table.failed[c.name] = _texts(s, c, table, report)
    return table


def _floats(s: pd.Series, c: Column, table: _Table, report: _Report, decimal_comma: bool):
    n = len(s)
    cell = lambda i: table.cell(c.name, i)  # noqa: E731
    bad = np.zeros(n, dtype=bool)
    if pd.api.types.is_bool_dtype(s):
        text = None
        v = np.full(n, np.nan)
        bad = s.notna().to_numpy()
        report.each(bad, cell, lambda i: f"a TRUE/FALSE value, expected a number for {_describe(c)}")
        blank = ~bad
    elif pd.api.types.is_numeric_dtype(s):
        text = None
        v = s.to_numpy(dtype=float, na_value=np.nan)
        blank = np.isnan(v)
    else:
        text = s.astype(object).where(s.notna(), "").astype(str).str.strip()
        blank = (text == "").to_numpy()
        number = text.str.replace(",", ".", regex=False) if decimal_comma else text
        v = pd.to_numeric(number, errors="coerce").to_numpy(dtype=float, na_value=np.nan)
        bad = ~blank & np.isnan(v)
        words = text.to_numpy(dtype=object)
        report.each(bad, cell, lambda i: (f"the cell holds the Excel error {words[i]}; fix the formula"
                                          if words[i] in EXCEL_ERRORS else
                                          f"{_q(words[i])} is not a number ({_describe(c)})"))
    with np.errstate(invalid="ignore"):
        infinite = ~blank & ~bad & ~np.isfinite(v)
        report.each(infinite, cell, lambda i: f"{v[i]} is not a finite number ({_describe(c)})")
        bad |= infinite
        size = np.abs(v)
        tiny_huge = ~blank & ~bad & (v != 0) & ((size < MAGNITUDE_MIN) | (size > MAGNITUDE_MAX))
        report.each(tiny_huge, cell, lambda i: (f"{v[i]:g} is outside the magnitudes mgdispatch accepts for "
                                                f"{_describe(c)}: 0 or {MAGNITUDE_MIN:g} to {MAGNITUDE_MAX:g} in "
                                                "absolute value"))
        bad |= tiny_huge
        ok = ~blank & ~bad
        out = np.zeros(n, dtype=bool)
        if c.gt is not None:
            out |= ok & ~(v > c.gt)
        if c.ge is not None:
            out |= ok & ~(v >= c.ge)
        if c.le is not None:
            out |= ok & ~(v <= c.le)
    report.each(out, cell, lambda i: f"{v[i]:g} is out of bounds: {c.name} {c.bound_violation(float(v[i]))}")
    bad |= out
    if c.required:
        report.each(blank & ~bad, cell, lambda i: f"empty value: {_describe(c)} is required")
        bad |= blank
    return np.where(bad | blank, np.nan, v), bad


def _texts(s: pd.Series, c: Column, table: _Table, report: _Report):
    cell = lambda i: table.cell(c.name, i)  # noqa: E731
    if pd.api.types.is_bool_dtype(s):
        bad = s.notna().to_numpy()
        report.each(bad, cell, lambda i: f"a TRUE/FALSE value, expected text for {_describe(c)}")
        return np.full(len(s), None, dtype=object), bad
    if pd.api.types.is_float_dtype(s):  # numbers as ids: 7.0 -> "7", as a workbook cell is read
        v = s.to_numpy(dtype=float, na_value=np.nan)
        whole = ~np.isnan(v) & (np.mod(v, 1) == 0)
        text = pd.Series(np.where(whole, np.nan_to_num(v).astype(np.int64).astype(str), v.astype(str)), dtype=object)
        text[np.isnan(v)] = ""
    else:
        text = s.astype(object).where(s.notna(), "").astype(str).str.strip()
    words = text.to_numpy(dtype=object)
    blank = words == ""
    bad = np.zeros(len(s), dtype=bool)
    excel = _isin(words, EXCEL_ERRORS)
    report.each(excel, cell, lambda i: f"the cell holds the Excel error {words[i]}; fix the formula")
    bad |= excel
    if c.choices:
        wrong = ~blank & ~bad & ~_isin(words, c.choices)
        report.each(wrong, cell, lambda i: (f"{_q(words[i])} is not one of {', '.join(c.choices)}"
                                            f"{did_you_mean(str(words[i]), list(c.choices)) if len(str(words[i])) <= MAX_TEXT else ''}"))
        bad |= wrong
    if c.required:
        report.each(blank, cell, lambda i: f"empty value: {_describe(c)} is required")
        bad |= blank
    default = None if c.default in (None, "") or c.required else c.default
    out = np.where(blank | bad, None, words).astype(object)
    if default is not None:
        out[blank] = default
    return out, bad


# ----------------------------------------------------------------------------- the checks across a row and rows


def _finish(table: _Table, case: Case, report: _Report, source: str) -> tuple[Profile | None, list[Issue]]:
    """The checks that look across a row's columns and down the rows; the Profile, or every issue."""
    _check_rows(table, case, report)
    if report.errors:
        return None, report.done()
    v = table.values
    rows = pd.DataFrame({c: v[c] for c in ROW_COLUMNS if c != "row"}, columns=list(ROW_COLUMNS))
    rows["row"] = table.rows
    for c in ("load_id", "kind"):
        rows[c] = rows[c].astype(object)
    if not len(rows):
        report.add(None, "the profile has no rows: every load stays at its base", "warning")
    issues = report.done()
    return Profile(source, rows, issues), issues


def _check_rows(table: _Table, case: Case, report: _Report) -> None:
    v, failed = table.values, table.failed
    n = table.rows.size
    cell = table.cell
    t = v["t"]
    # a time series: non-decreasing t (each row against the row above it with a valid t)
    have = np.flatnonzero(~np.isnan(t))
    if have.size > 1:
        drop = t[have[1:]] < t[have[:-1]]
        now, before = have[1:][drop], have[:-1][drop]
        prev = dict(zip(now.tolist(), before.tolist()))
        report.each(np.isin(np.arange(n), now), lambda i: cell("t", i),
                    lambda i: (f"t = {t[i]:g} s is before t = {t[prev[i]]:g} s of row {table.rows[prev[i]]}: the rows "
                               "are a time series, in non-decreasing t"))
    # loads
    lid = v["load_id"]
    names = [str(k) for k in case.loads.index]
    unknown = ~_isin(lid, names + ["*"]) & pd.notna(lid)
    shown = [0]

    def unknown_text(i):
        shown[0] += 1
        hint = did_you_mean(str(lid[i]), names) if shown[0] <= 10 and len(str(lid[i])) <= MAX_TEXT else ""
        return f"load_id {_q(lid[i])} is not a load_id of sheet 'loads' or \"*\"{hint}"

    report.each(unknown, lambda i: cell("load_id", i), unknown_text)
    # what each kind of row gives
    kind = v["kind"]
    steady = _isin(kind, ("level", "ramp"))
    pulse = kind == "pulse"
    given = {c: ~np.isnan(v[c]) | failed[c] for c in _FLOATS}
    at = lambda col: (lambda i: cell(col if col in table.letters else "t", i))  # noqa: E731
    report.each(steady & given["scale_P"] & given["P_d"], at("scale_P"),
                lambda i: f"a {kind[i]} row gives scale_P (a multiple of the load's base P_d) or P_d (MW), not both")
    report.each(steady & ~given["scale_P"] & ~given["P_d"], at("P_d" if "scale_P" not in table.letters else "scale_P"),
                lambda i: f"a {kind[i]} row needs scale_P (a multiple of the load's base P_d) or P_d (MW)")
    report.each(steady & given["scale_P"] & ~given["P_d"] & given["Q_d"], at("Q_d"),
                lambda i: "Q_d (MVAr) goes with P_d (MW): with scale_P give scale_Q, a multiple of the base Q_d "
                          "(blank = scale_P)")
    report.each(steady & given["P_d"] & ~given["scale_P"] & given["scale_Q"], at("scale_Q"),
                lambda i: "scale_Q goes with scale_P: with P_d (MW) give Q_d (MVAr), or leave it blank for the "
                          "load's base power factor")
    zero = {str(k) for k, p in case.loads["P_d"].items() if p == 0}
    if zero:
        by_pf = steady & ~np.isnan(v["P_d"]) & ~given["Q_d"] & ~given["scale_P"]
        hit = by_pf & _isin(lid, sorted(zero) + ["*"])
        report.each(hit, at("P_d"), lambda i: (
            f"load(s) {', '.join(sorted(zero)) if lid[i] == '*' else _q(lid[i])} have base P_d = 0, so Q_d blank "
            "(the load's base power factor) is undefined: give Q_d"))
    for col in ("duration", "period", "until"):
        report.each(steady & given[col], at(col),
                    lambda i, col=col: f"{col} is ignored for a {kind[i]} row (only a pulse has one)", "warning")
    report.each(pulse & ~given["duration"], at("duration"), lambda i: "a pulse needs a duration [s], the length of "
                                                                      "each pulse")
    report.each(pulse & ~given["P_d"], at("P_d"), lambda i: "a pulse needs P_d, the MW each pulse adds")
    for col in ("scale_P", "scale_Q"):
        report.each(pulse & given[col], at(col),
                    lambda i, col=col: f"a pulse adds P_d MW (and Q_d MVAr) on top of the load: {col} is not used by "
                                       "a pulse")
    d, p, u = v["duration"], v["period"], v["until"]
    with np.errstate(invalid="ignore"):
        report.each(pulse & (p <= d), at("period"),
                    lambda i: f"period = {p[i]:g} s must be longer than duration = {d[i]:g} s (blank = one pulse)")
        report.each(pulse & (u <= t), at("until"), lambda i: f"until = {u[i]:g} s must be after t = {t[i]:g} s")
