"""Load profiles read: a profile sheet or file checked, row by row, into the one load model.

A profile is read from a workbook's ``profile`` sheet (:func:`read_profile_sheet`) or from a ``.csv`` or
``.parquet`` file with the same columns (:func:`read_profile`) into a
:class:`~mgdispatch.data.load_model.Profile`: rows of level, ramp and pulse changes, evaluated there
(the events sheet becomes the same rows, :func:`mgdispatch.data.profiles.profile_from_events`).  Every
row is checked at once (numpy masks over the columns, no loop over rows) and every problem is an
:class:`~mgdispatch.errors.Issue` at its row: ``profile!C7`` in a sheet, ``ship.csv!C7`` in a file
(header = row 1, first record = row 2, the column's letter from its position in the file; Parquet
numbered the same way).  At most :data:`MAX_MESSAGES` errors and as many warnings are listed, then how
many more there are, so a file with a million bad rows stays readable.

The file's size (``Limits.profile_mib``) and its rows (``Limits.profile_rows``) are checked before any
value is converted; nothing else is read, and nothing is written.
"""
from __future__ import annotations

import csv
import io
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from openpyxl.utils import get_column_letter

from ..errors import Issue, WorkbookError
from ..limits import Limits, how_to_raise
from .case import Case, Locator
from .load_model import ROW_COLUMNS, Profile
from .parse import EXCEL_ERRORS, did_you_mean, parse_sheet
from .schema import MAGNITUDE_MAX, MAGNITUDE_MIN, PROFILE, Column
from .xlsx import RawSheet

#: The suffixes a profile file may have, and what each is.
SUFFIXES = (".csv", ".parquet")
#: Errors (and, apart, warnings) listed per profile; the rest are counted in one closing message.
MAX_MESSAGES = 50
#: The longest text a profile cell may hold (a load id, a kind); longer is refused before it is converted,
#: and a message quotes at most the first :data:`QUOTED` characters of a value.
MAX_TEXT, QUOTED = 200, 60
_MIB = 1024 * 1024
_SPEC = {c.name: c for c in PROFILE.columns}
_FLOATS = [c.name for c in PROFILE.columns if c.dtype == "float"]
_TEXTS = [c.name for c in PROFILE.columns if c.dtype == "str"]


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
