"""Parsing against the schema, and the checks of a workbook.

:func:`parse` converts raw cells to typed values column by column (type,
blank, finiteness, bounds, duplicate keys); the small ``check_*`` functions
then look across sheets (references, limits, connectivity, time grid...).
Every function returns :class:`~mgdispatch.errors.Issue` objects located at an
Excel cell; nothing stops at the first problem.
"""
from __future__ import annotations

import difflib
import math
from collections import defaultdict
from typing import Any, Callable

import pandas as pd
from openpyxl.utils import get_column_letter

from .case import Case, Locator, empty_table
from .errors import Issue
from .io import RawSheet, RawWorkbook, read_case
from .schema import BLANK, SCHEMA_SHEET, SHEETS, Column, Sheet

EXCEL_ERRORS = ("#DIV/0!", "#N/A", "#NAME?", "#NULL!", "#NUM!", "#REF!", "#VALUE!", "#SPILL!", "#CALC!")


def _did_you_mean(name: str, options: list[str]) -> str:
    close = difflib.get_close_matches(name, options, n=1, cutoff=0.6)
    if not close:
        close = [o for o in options if o.lower() == name.lower()]
    return f" (did you mean {close[0]!r}?)" if close else ""


def _describe(c: Column) -> str:
    return f"column {c.name!r}" + (f" [{c.unit}]" if c.unit and c.unit != "-" else "")


def convert(value: Any, col: Column) -> tuple[Any, str | None, str | None]:
    """Convert one stored value to the column's type.

    Returns ``(value, error, warning)``; ``value`` is None for a blank cell.
    """
    if value is None or (isinstance(value, str) and not value.strip()):
        return None, None, None
    if isinstance(value, str):
        value = value.strip()
        if value in EXCEL_ERRORS:
            return None, f"the cell holds the Excel error {value}; fix the formula", None
    if col.dtype == "str":
        if isinstance(value, bool):
            return None, f"{value} is a TRUE/FALSE value, expected text for {_describe(col)}", None
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, (int, float)):
            return str(value), None, None
        if not isinstance(value, str):
            return None, f"{value!r} ({type(value).__name__}) is not text for {_describe(col)}", None
        if col.choices and value not in col.choices:
            return None, f"{value!r} is not one of {', '.join(col.choices)}{_did_you_mean(value, list(col.choices))}", None
        return value, None, None
    # numbers
    warn = None
    if isinstance(value, bool):
        return None, f"{value} is a TRUE/FALSE value, expected a number for {_describe(col)}", None
    if isinstance(value, str):
        try:
            num = float(value.replace(",", ".") if value.count(",") == 1 and "." not in value else value)
        except ValueError:
            return None, f"{value!r} is not a number ({_describe(col)})", None
        warn = f"the number {value!r} is stored as text; it was read as {num:g}"
        value = num
    if not isinstance(value, (int, float)):
        return None, f"{value!r} ({type(value).__name__}) is not a number ({_describe(col)})", None
    value = float(value)
    if not math.isfinite(value):
        return None, f"{value} is not a finite number ({_describe(col)})", None
    if col.dtype == "int":
        if not value.is_integer():
            return None, f"{value:g} must be a whole number ({_describe(col)})", None
        value = int(value)
    why = col.bound_violation(value)
    if why:
        return None, f"{value:g} is out of bounds: {col.name} {why}", warn
    return value, None, warn


def _blank_issue(sheet: RawSheet, row: int, j: int, col: Column) -> str:
    if (row, j) in sheet.uncached_formulas:
        return ("the cell holds a formula with no stored result (the file was not saved by a spreadsheet "
                "program, so openpyxl cannot evaluate it); open and save it in Excel or LibreOffice, "
                "or type the value")
    return f"empty value: {_describe(col)} is required"


def _parse_table(raw: RawSheet, spec: Sheet, loc: Locator, issues: list[Issue]) -> pd.DataFrame:
    name = spec.name
    loc.letters[name] = {c: get_column_letter(j) for c, j in raw.header.items()}
    loc.rows[name] = {}
    for hdr, j in raw.duplicate_headers:
        issues.append(Issue(name, f"{get_column_letter(j)}1", f"duplicate column {hdr!r}; only the first is read"))
    known = spec.column_names
    for hdr, j in raw.header.items():
        if hdr not in known:
            issues.append(Issue(name, f"{get_column_letter(j)}1",
                                f"unknown column {hdr!r} is ignored{_did_you_mean(hdr, known)}", "warning"))
    present = [c for c in spec.columns if c.name in raw.header]
    for c in spec.columns:
        if c.name not in raw.header and c.required:
            issues.append(Issue(name, "1:1", f"missing column {c.name!r} ({c.doc})"))
    records: list[dict[str, Any]] = []
    first_row: dict[str, int] = {}
    for row, values in raw.rows:
        rec: dict[str, Any] = {c.name: None for c in spec.columns}
        for c in spec.columns:
            if c not in present:
                rec[c.name] = c.default if not c.required else None
                continue
            j = raw.header[c.name]
            cell = f"{get_column_letter(j)}{row}"
            val, err, warn = convert(values.get(c.name), c)
            if warn:
                issues.append(Issue(name, cell, warn, "warning"))
            if err:
                issues.append(Issue(name, cell, err))
                continue
            if val is None:
                if c.required or (row, j) in raw.uncached_formulas:
                    issues.append(Issue(name, cell, _blank_issue(raw, row, j, c)))
                    continue
                val = c.default
            if c.name == spec.key and val == "*":
                issues.append(Issue(name, cell, '"*" is reserved (it means "every row") and cannot be a key'))
                continue
            rec[c.name] = val
        if spec.key:
            key = rec.get(spec.key)
            if key is None:
                continue  # already reported
            if key in first_row:
                letter = loc.letters[name].get(spec.key, "A")
                issues.append(Issue(name, f"{letter}{row}",
                                    f"duplicate {spec.key} {key!r} (first defined in row {first_row[key]})"))
                continue
            first_row[key] = row
            loc.rows[name][key] = row
        else:
            loc.rows[name][str(len(records))] = row
        records.append(rec)
    cols = [c.name for c in spec.columns]
    df = pd.DataFrame.from_records([{k: r[k] for k in cols} for r in records], columns=cols)
    for c in spec.columns:
        if c.dtype == "float":
            df[c.name] = pd.to_numeric(df[c.name], errors="coerce").astype(float)
        elif c.dtype == "int":
            df[c.name] = pd.to_numeric(df[c.name], errors="coerce")
        else:
            df[c.name] = df[c.name].astype(object)
    if spec.key:
        df = df.set_index(spec.key)
        df.index = df.index.astype(object)
    return df


def _parse_settings(raw: RawSheet, spec: Sheet, loc: Locator, issues: list[Issue]) -> dict[str, Any]:
    name = spec.name
    for need in ("name", "value"):
        if need not in raw.header:
            issues.append(Issue(name, "1:1", f"missing column {need!r}: a settings sheet has columns "
                                             "name | value | unit | doc"))
    if "name" not in raw.header or "value" not in raw.header:
        return {c.name: (None if c.required else c.default) for c in spec.columns}
    jv = raw.header["value"]
    jn = raw.header["name"]
    letter = get_column_letter(jv)
    loc.letters[name] = {"value": letter}
    loc.rows[name] = {}
    known = spec.column_names
    given: dict[str, tuple[int, Any]] = {}
    for row, values in raw.rows:
        key = values.get("name")
        key = None if key is None else str(key).strip()
        if not key:
            issues.append(Issue(name, f"{get_column_letter(jn)}{row}", "a setting value without a name"))
            continue
        if key not in known:
            issues.append(Issue(name, f"{get_column_letter(jn)}{row}",
                                f"unknown setting {key!r} is ignored{_did_you_mean(key, known)}", "warning"))
            continue
        if key in given:
            issues.append(Issue(name, f"{get_column_letter(jn)}{row}",
                                f"setting {key!r} is given twice (first in row {given[key][0]})"))
            continue
        given[key] = (row, values.get("value"))
        loc.rows[name][key] = row
    out: dict[str, Any] = {}
    for c in spec.columns:
        if c.name not in given:
            if c.required:
                issues.append(Issue(name, None, f"missing setting {c.name!r} [{c.unit}] ({c.doc})"))
            out[c.name] = None if c.required else c.default
            continue
        row, v = given[c.name]
        val, err, warn = convert(v, c)
        cell = f"{letter}{row}"
        if warn:
            issues.append(Issue(name, cell, warn, "warning"))
        if err:
            issues.append(Issue(name, cell, f"{c.name}: {err}"))
            val = None
        elif val is None:
            if c.required or (row, jv) in raw.uncached_formulas:
                issues.append(Issue(name, cell, f"{c.name}: {_blank_issue(raw, row, jv, c)}"))
            else:
                val = c.default
        out[c.name] = val
    return out


def parse(raw: RawWorkbook) -> tuple[Case, list[Issue]]:
    """Typed parsing of every sheet; returns the Case (possibly partial) and all issues found."""
    issues: list[Issue] = []
    loc = Locator()
    tables: dict[str, pd.DataFrame] = {}
    settings: dict[str, Any] = {}
    for spec in SHEETS.values():
        sheet = raw.sheets.get(spec.name)
        if sheet is None:
            if spec.required:
                close = _did_you_mean(spec.name, list(raw.sheets))
                issues.append(Issue(spec.name, None, f"missing sheet {spec.name!r}{close}"))
            if spec.kind == "settings":
                settings = {c.name: (None if c.required else c.default) for c in spec.columns}
            else:
                tables[spec.name] = empty_table(spec.name)
            continue
        if spec.kind == "settings":
            settings = _parse_settings(sheet, spec, loc, issues)
        else:
            tables[spec.name] = _parse_table(sheet, spec, loc, issues)
    for title in raw.sheets:
        if title not in SHEETS and title != SCHEMA_SHEET:
            issues.append(Issue(title, None, f"unknown sheet {title!r} is ignored"
                                             f"{_did_you_mean(title, list(SHEETS))}", "warning"))
    return Case(settings, tables, source=raw.path, locator=loc), issues


# ----------------------------------------------------------------------------- cross-sheet checks


def _good(case: Case, sheet: str) -> pd.DataFrame:
    """The sheet's records; values that failed to parse are None/NaN and each check skips them,
    so one bad cell does not hide the other problems of its row."""
    return case.tables[sheet]


def _given(*values) -> bool:
    return all(v is not None and not (isinstance(v, float) and math.isnan(v)) for v in values)


def _rows_of(case: Case, sheet: str) -> dict[str, int]:
    return case.locator.rows.get(sheet, {})


def check_foreign_keys(case: Case) -> list[Issue]:
    """Every foreign-key column names an existing row of the referenced sheet."""
    out = []
    for spec in SHEETS.values():
        if spec.kind != "table":
            continue
        df = _good(case, spec.name)
        for c in spec.columns:
            if not c.fk:
                continue
            targets = list(case.tables[c.fk].index)
            for key, v in df[c.name].items() if c.name != spec.key else zip(df.index, df.index):
                if not _given(v) or (c.wildcard and v == "*"):
                    continue
                if v not in targets:
                    cell = case.locator.cell(spec.name, key, c.name)
                    what = SHEETS[c.fk].key
                    out.append(Issue(spec.name, cell, f"{c.name} {v!r} is not a {what} of sheet {c.fk!r}"
                                                      f"{_did_you_mean(str(v), [str(t) for t in targets])}"))
    # settings referencing tables
    sysspec = SHEETS["system"]
    for c in sysspec.columns:
        v = case.settings.get(c.name)
        if c.fk and v:
            if v not in case.tables[c.fk].index:
                out.append(Issue("system", case.locator.cell("system", c.name, "value"),
                                 f"{c.name} {v!r} is not a {SHEETS[c.fk].key} of sheet {c.fk!r}"))
    return out


def _pair_check(case: Case, sheet: str, lo: str, hi: str) -> list[Issue]:
    out = []
    df = _good(case, sheet)
    for key, row in df.iterrows():
        if _given(row[lo], row[hi]) and row[lo] > row[hi]:
            out.append(Issue(sheet, case.locator.cell(sheet, key, lo),
                             f"{lo} = {row[lo]:g} is greater than {hi} = {row[hi]:g} for {SHEETS[sheet].key} {key!r}"))
    return out


def check_limits(case: Case) -> list[Issue]:
    """Lower limits do not exceed upper limits."""
    return (_pair_check(case, "generators", "P_g_min", "P_g_max")
            + _pair_check(case, "generators", "Q_g_min", "Q_g_max")
            + _pair_check(case, "buses", "V_min", "V_max"))


def check_lines(case: Case) -> list[Issue]:
    """A line joins two different buses."""
    out = []
    for key, row in _good(case, "lines").iterrows():
        if _given(row["from_bus"]) and row["from_bus"] == row["to_bus"]:
            out.append(Issue("lines", case.locator.cell("lines", key, "to_bus"),
                             f"line {key!r} starts and ends at bus {row['from_bus']!r}"))
    return out


def check_connected(case: Case) -> list[Issue]:
    """All buses form one island (a single bus with no lines is a copper-plate case)."""
    buses = list(case.buses.index)
    if len(buses) <= 1:
        return []
    adj: dict[str, set[str]] = defaultdict(set)
    for _, row in case.lines.iterrows():
        f, t = row["from_bus"], row["to_bus"]
        if f in case.buses.index and t in case.buses.index:
            adj[f].add(t)
            adj[t].add(f)
    seen = {buses[0]}
    stack = [buses[0]]
    while stack:
        b = stack.pop()
        for n in adj[b] - seen:
            seen.add(n)
            stack.append(n)
    cut = [b for b in buses if b not in seen]
    if not cut:
        return []
    shown = ", ".join(repr(b) for b in cut[:10]) + (" ..." if len(cut) > 10 else "")
    rows = _rows_of(case, "buses")
    cell = f"{rows[cut[0]]}:{rows[cut[0]]}" if cut[0] in rows else None
    return [Issue("buses", cell, f"the network is not connected: {len(cut)} bus(es) cannot be reached from bus "
                                 f"{buses[0]!r} through the lines: {shown}")]


def check_generators(case: Case) -> list[Issue]:
    """At least one generator and one bus (the system cannot be balanced otherwise)."""
    out = []
    for sheet in ("buses", "generators"):
        spec = SHEETS[sheet]
        if len(case.tables[sheet]) < spec.min_rows:
            out.append(Issue(sheet, None, f"sheet {sheet!r} has no rows: at least {spec.min_rows} "
                                          f"{spec.key} is needed"))
    return out


def _multiple(a: float, b: float) -> bool:
    n = a / b
    return abs(n - round(n)) < 1e-9 * max(1.0, abs(n)) and round(n) >= 1


def check_time_grid(case: Case) -> list[Issue]:
    """dt^S is a multiple of dt^D and T a multiple of dt^S (Sec. III)."""
    s = case.settings
    T, dD, dS = s.get("T"), s.get("dt_D"), s.get("dt_S")
    if None in (T, dD, dS):
        return []
    cell = lambda k: case.locator.cell("system", k, "value")  # noqa: E731
    out = []
    if not _multiple(dS, dD):
        out.append(Issue("system", cell("dt_S"), f"dt_S = {dS:g} s is not a whole multiple of dt_D = {dD:g} s"))
    if not _multiple(T, dS):
        out.append(Issue("system", cell("T"), f"T = {T:g} s is not a whole multiple of dt_S = {dS:g} s"))
    return out


def check_events(case: Case) -> list[Issue]:
    """Events lie inside the horizon, on the fast grid."""
    s = case.settings
    T, dD = s.get("T"), s.get("dt_D")
    if T is None or dD is None:
        return []
    out = []
    for key, row in _good(case, "events").iterrows():
        t = row["t"]
        cell = case.locator.cell("events", key, "t")
        if not _given(t):
            continue
        if t >= T:
            out.append(Issue("events", cell, f"event {key!r} at t = {t:g} s is outside the horizon [0, {T:g}) s"))
        elif abs(t / dD - round(t / dD)) > 1e-9 * max(1.0, t / dD):
            out.append(Issue("events", cell, f"event {key!r} at t = {t:g} s is not on the fast grid "
                                             f"(a multiple of dt_D = {dD:g} s)"))
    return out


def check_agc(case: Case) -> list[Issue]:
    """Participation factors sum to 1 (when the agc sheet has rows)."""
    df = _good(case, "agc")
    if not len(df):
        return []
    if df["alpha"].isna().any():
        return []
    total = float(df["alpha"].sum())
    if abs(total - 1.0) > 1e-6:
        rows = _rows_of(case, "agc")
        last = max(rows.values()) if rows else None
        letter = case.locator.letters.get("agc", {}).get("alpha")
        cell = f"{letter}2:{letter}{last}" if letter and last else None
        return [Issue("agc", cell, f"participation factors alpha sum to {total:g}, not 1")]
    return []


def check_provenance(case: Case) -> list[Issue]:
    """Provenance rows name existing sheets, keys and columns (warnings: provenance is documentation)."""
    out = []
    df = case.tables.get("provenance")
    if df is None or not len(df):
        return out
    rows = _rows_of(case, "provenance")
    for i, (_, row) in enumerate(df.iterrows()):
        cell = f"{rows[str(i)]}:{rows[str(i)]}" if str(i) in rows else None
        sheet, key, col = row["sheet"], row["key"], row["column"]
        if sheet not in SHEETS or sheet == "provenance":
            out.append(Issue("provenance", cell, f"unknown sheet {sheet!r}", "warning"))
            continue
        spec = SHEETS[sheet]
        if spec.kind == "settings":
            if key != "*" and key not in spec.column_names:
                out.append(Issue("provenance", cell, f"unknown setting {key!r}", "warning"))
            continue
        if key != "*" and spec.key and key not in case.tables[sheet].index:
            out.append(Issue("provenance", cell, f"sheet {sheet!r} has no row {key!r}", "warning"))
        if col != "*" and col not in spec.column_names:
            out.append(Issue("provenance", cell, f"sheet {sheet!r} has no column {col!r}", "warning"))
    return out


CHECKS: tuple[Callable[[Case], list[Issue]], ...] = (
    check_generators,
    check_foreign_keys,
    check_limits,
    check_lines,
    check_connected,
    check_time_grid,
    check_events,
    check_agc,
    check_provenance,
)


def check_case(case: Case) -> list[Issue]:
    """Run every cross-sheet check; return all issues."""
    out: list[Issue] = []
    for check in CHECKS:
        out += check(case)
    return out


def validate_case(case: Case, path=None) -> Case:
    """The checks ``read_case(validate=True)`` runs, for a case read with ``validate=False`` (so
    reading and checking can be timed apart): every cross-sheet check is added to ``case.issues``
    and a WorkbookError listing them is raised if any is an error."""
    from .errors import WorkbookError

    case.issues = list(case.issues) + check_case(case)
    if any(i.severity == "error" for i in case.issues):
        raise WorkbookError(case.issues, path=None if path is None else str(path))
    return case


def validate_workbook(path) -> list[Issue]:
    """All problems of a workbook (errors and warnings), without raising for workbook faults."""
    from .errors import WorkbookError

    try:
        case = read_case(path)
    except WorkbookError as exc:
        return exc.issues
    return list(case.warnings)
