"""Typed parsing of a raw workbook against the schema, column by column.

:func:`parse` converts every stored value to its column's type (type, blank, finiteness,
bounds, duplicate keys, unknown sheets and columns) and returns the Case it could build with
every :class:`~mgdispatch.errors.Issue` found, each located at an Excel cell; nothing stops at
the first problem.  The checks across sheets are :mod:`mgdispatch.data.validate`.
"""
from __future__ import annotations

import difflib
import math
from typing import Any

import pandas as pd
from openpyxl.utils import get_column_letter, range_boundaries

from ..errors import Issue
from .case import Case, Locator, empty_table
from .schema import BLANK, MAGNITUDE_MAX, MAGNITUDE_MIN, SCHEMA_SHEET, SHEETS, SIDE_SHEETS, Column, Sheet
from .xlsx import RawSheet, RawWorkbook

EXCEL_ERRORS = ("#DIV/0!", "#N/A", "#NAME?", "#NULL!", "#NUM!", "#REF!", "#VALUE!", "#SPILL!", "#CALC!")


def did_you_mean(name: str, options: list[str]) -> str:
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
            return None, f"{value!r} is not one of {', '.join(col.choices)}{did_you_mean(value, list(col.choices))}", None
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
    try:
        value = float(value)
    except OverflowError:  # an integer of hundreds of digits
        return None, f"{str(value)[:20]}... is too large a number ({_describe(col)})", None
    if not math.isfinite(value):
        return None, f"{value} is not a finite number ({_describe(col)})", None
    if value != 0 and not MAGNITUDE_MIN <= abs(value) <= MAGNITUDE_MAX:
        blank = " (leave the cell blank for no limit)" if col.default is BLANK and abs(value) > 1 else ""
        return None, (f"{value:g} is outside the magnitudes mgdispatch accepts for {_describe(col)}: 0 or "
                      f"{MAGNITUDE_MIN:g} to {MAGNITUDE_MAX:g} in absolute value{blank}"), None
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


def sheet_notes(raw: RawSheet) -> list[Issue]:
    """Warnings on what reading a sheet skipped: merged ranges that hide table cells (read as blank,
    so a default or an "empty value" error), and values outside the table's columns (ignored)."""
    out = []
    columns = set(raw.header.values())
    data_rows = {r for r, _ in raw.rows} | {1}
    for ref in raw.merged:
        try:
            c0, r0, c1, r1 = range_boundaries(ref)
        except ValueError:
            continue
        cols = [c for c in columns if c0 <= c <= c1]
        rows = [r for r in data_rows if r0 <= r <= r1]
        hidden = len(cols) * len(rows) - (1 if c0 in cols and r0 in rows else 0)
        if hidden > 0:
            top = f"{get_column_letter(c0)}{r0}"
            out.append(Issue(raw.name, ref, f"cells {ref} are merged: only {top} holds a value, so {hidden} table "
                                            "cell(s) under it read as blank (the column's default, or an empty-value "
                                            "error); unmerge the cells and type the value in each", "warning"))
    if raw.stray_count:
        r, j = raw.stray[0]
        out.append(Issue(raw.name, f"{get_column_letter(j)}{r}",
                         f"{raw.stray_count} value(s) outside the table (in a column without a header in row 1) "
                         "are ignored", "warning"))
    return out


def _parse_table(raw: RawSheet, spec: Sheet, loc: Locator, issues: list[Issue]) -> pd.DataFrame:
    name = spec.name
    issues += sheet_notes(raw)
    loc.letters[name] = {c: get_column_letter(j) for c, j in raw.header.items()}
    loc.rows[name] = {}
    for hdr, j in raw.duplicate_headers:
        issues.append(Issue(name, f"{get_column_letter(j)}1", f"duplicate column {hdr!r}; only the first is read"))
    known = spec.column_names
    for hdr, j in raw.header.items():
        if hdr not in known:
            issues.append(Issue(name, f"{get_column_letter(j)}1",
                                f"unknown column {hdr!r} is ignored{did_you_mean(hdr, known)}", "warning"))
    present = [c for c in spec.columns if c.name in raw.header]
    for c in spec.columns:
        if c.name not in raw.header and c.required:
            issues.append(Issue(name, "1:1", f"missing column {c.name!r} ({c.doc})"))
    records: list[dict[str, Any]] = []
    first_row: dict[str, int] = {}
    for row, values in raw.rows:
        rec: dict[str, Any] = {c.name: None for c in spec.columns}
        failed = []  # columns whose value is reported here (so None in the record, but not blank)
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
                failed.append(c.name)
                continue
            if val is None:
                if c.required or (row, j) in raw.uncached_formulas:
                    issues.append(Issue(name, cell, _blank_issue(raw, row, j, c)))
                    failed.append(c.name)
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
            key = str(len(records))
            loc.rows[name][key] = row
        loc.failed.update((name, key, c) for c in failed)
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
    issues += sheet_notes(raw)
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
                                f"unknown setting {key!r} is ignored{did_you_mean(key, known)}", "warning"))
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
            loc.failed.add((name, c.name, "value"))
            val = None
        elif val is None:
            if c.required or (row, jv) in raw.uncached_formulas:
                issues.append(Issue(name, cell, f"{c.name}: {_blank_issue(raw, row, jv, c)}"))
                loc.failed.add((name, c.name, "value"))
            else:
                val = c.default
        out[c.name] = val
    return out


def parse_sheet(raw: RawSheet, spec: Sheet, loc: Locator, issues: list[Issue]):
    """One sheet by its spec: a settings dict or a table DataFrame (issues appended, cells in ``loc``)."""
    return (_parse_settings if spec.kind == "settings" else _parse_table)(raw, spec, loc, issues)


def side_settings(raw: RawWorkbook, spec: Sheet, loc: Locator, issues: list[Issue]) -> dict[str, Any]:
    """A command's optional settings sheet (mpc, commitment) parsed by cell, or the schema's defaults
    where the workbook has none."""
    if spec.name not in raw.sheets:
        return {c.name: c.default for c in spec.columns}
    return _parse_settings(raw.sheets[spec.name], spec, loc, issues)


def parse(raw: RawWorkbook) -> tuple[Case, list[Issue]]:
    """Typed parsing of every sheet; returns the Case (possibly partial) and all issues found."""
    issues: list[Issue] = list(raw.notes)
    loc = Locator()
    tables: dict[str, pd.DataFrame] = {}
    settings: dict[str, Any] = {}
    for spec in SHEETS.values():
        sheet = raw.sheets.get(spec.name)
        if sheet is None:
            if spec.required:
                close = did_you_mean(spec.name, list(raw.sheets))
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
        if title not in SHEETS and title not in SIDE_SHEETS and title != SCHEMA_SHEET:
            issues.append(Issue(title, None, f"unknown sheet {title!r} is ignored"
                                             f"{did_you_mean(title, [*SHEETS, *SIDE_SHEETS])}", "warning"))
    return Case(settings, tables, source=raw.path, locator=loc), issues

