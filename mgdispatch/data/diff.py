"""What changed between two case workbooks, sheet by sheet and cell by cell (``mgdispatch compare``).

Each case sheet of the schema (:data:`mgdispatch.data.schema.SHEETS`) is compared as read
(:func:`mgdispatch.data.validate.read_case`: typed, defaults filled in), so what is compared is what
the model gets:

* a table sheet row by row, matched by its key (``loads`` by ``load_id``), never by row number:
  rows added, rows removed, and per row in both the columns whose value changed, old and new; a
  sheet without a key column is keyed by :data:`ROW_KEYS` (``provenance``: a source is named by
  its sheet, key and column), a key given twice there counted in order (``#2``);
* a settings sheet (``system``) setting by setting;
* numbers are equal within :data:`RTOL` (relative), blanks (None, NaN, "") equal each other and
  text is compared exactly, so a workbook a spreadsheet program re-saved compares equal.

Every change is named by its cell in B (``loads!C5``; A's for a removed row), from the case's
:class:`~mgdispatch.data.case.Locator`.  Sheets present in one file only are listed whatever their
names; other sheets both hold (``_schema``, a study's) are not compared.

A run folder stands in for a workbook (:func:`side_kind`): the results.xlsx of ``mgdispatch
report`` echoes the workbook as read in its ``input_<sheet>`` sheets
(:func:`mgdispatch.report.tables.input_sheets`), which are typed again by the schema
(:func:`mgdispatch.data.parse.convert`) and compared the same way, with no cell addresses (the row
key and column name the change).  The echo holds every case sheet (an optional sheet the workbook
lacks as an empty one), so which sheets the file had is not known there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import Issue, WorkbookError
from .case import Case, Locator
from .parse import convert
from .schema import SHEETS, Sheet
from .validate import read_case
from .xlsx import RawWorkbook, read_raw, sheet_names

#: Two numbers are the same value when they differ by at most this, relative to the larger (a value
#: written and read back, or re-saved by a spreadsheet program, is equal; 4.0 and 4.000001 are not).
RTOL = 1e-12
#: The columns that name a row of a sheet without a key column.
ROW_KEYS = {"provenance": ("sheet", "key", "column")}
#: What stands between the parts of a key of several columns, in its text.
KEY_JOIN = " / "
#: The sides of a comparison.
WORKBOOK, RUN_FOLDER = "workbook", "run folder"
#: The files a run folder holds (mgdispatch run and report), and the prefix of the echoed sheets.
SUMMARY, RESULTS, INPUT_PREFIX = "summary.json", "results.xlsx", "input_"
#: The column of a settings sheet's value (as the locator names it).
VALUE = "value"


def side_kind(path: str | Path) -> str:
    """:data:`WORKBOOK` for an .xlsx file, :data:`RUN_FOLDER` for a folder holding summary.json and
    results.xlsx; anything else is refused with a WorkbookError saying what it is."""
    p = Path(path)
    if p.is_dir():
        missing = [n for n in (SUMMARY, RESULTS) if not (p / n).is_file()]
        if missing:
            raise WorkbookError([Issue(None, None, f"a folder without {' and '.join(missing)}: not a run folder "
                                                   "(give a workbook .xlsx, or a folder mgdispatch run or report "
                                                   "wrote)")], path=str(p))
        return RUN_FOLDER
    if not p.exists():
        raise WorkbookError([Issue(None, None, "no such workbook or run folder")], path=str(p))
    if p.is_file() and p.suffix.lower() == ".xlsx":
        return WORKBOOK
    raise WorkbookError([Issue(None, None, "neither an .xlsx workbook nor a run folder (a folder holding "
                                           "summary.json and results.xlsx)")], path=str(p))


def plain(v: Any) -> Any:
    """A cell's value as plain Python: numpy scalars unwrapped, NaN and "" as None."""
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        v = v.item()
    if v is None or (isinstance(v, float) and math.isnan(v)) or (isinstance(v, str) and v == ""):
        return None
    return v


def is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def same(a: Any, b: Any) -> bool:
    """Whether two values as read are the same: blanks alike, numbers within :data:`RTOL`, else equal."""
    a, b = plain(a), plain(b)
    if a is None or b is None:
        return a is None and b is None
    if is_number(a) and is_number(b):
        return a == b or math.isclose(a, b, rel_tol=RTOL, abs_tol=0.0)
    return type(a) is type(b) and a == b


def row_key_columns(spec: Sheet) -> tuple[str, ...]:
    """The columns whose values name a row: the key column, :data:`ROW_KEYS`, else the whole row."""
    if spec.key:
        return (spec.key,)
    return ROW_KEYS.get(spec.name, tuple(spec.column_names))


@dataclass(frozen=True)
class Inputs:
    """One side's case sheets as read: per sheet its rows by key (a settings sheet: per setting
    ``{"value": v}``), the sheets of its file (None: a run folder's echo, which holds them all),
    and where each row is (the locator and, per sheet and key, the locator's key of the row)."""

    label: str
    kind: str
    rows: dict[str, dict[str, dict[str, Any]]]
    sheets: tuple[str, ...] | None = None
    locator: Locator | None = None
    where: dict[str, dict[str, str]] | None = None

    def cell(self, sheet: str, key: str, column: str | None = None) -> str | None:
        """``sheet!C5`` of a value, ``sheet!5:5`` of a row (``column`` None), or None where the file
        has no such cell (a run folder; a column or setting the sheet lacks: its default)."""
        if self.locator is None or self.where is None:
            return None
        at = self.where.get(sheet, {}).get(key)
        if at is None or at not in self.locator.rows.get(sheet, {}):
            return None
        if column is not None and column not in self.locator.letters.get(sheet, {}):
            return None
        return f"{sheet}!{self.locator.cell(sheet, at, column)}"


def _keyed(spec: Sheet, records: list[tuple[str, dict[str, Any]]]) -> tuple[dict, dict]:
    """Rows by key text (a key given twice counted ``#2``, ...) and, per key, its locator key."""
    cols = row_key_columns(spec)
    rows: dict[str, dict[str, Any]] = {}
    where: dict[str, str] = {}
    for at, rec in records:
        base = KEY_JOIN.join("" if rec.get(c) is None else str(rec.get(c)) for c in cols)
        key, n = base, 1
        while key in rows:
            n += 1
            key = f"{base} #{n}"
        rows[key] = rec
        where[key] = at
    return rows, where


def inputs_of_case(case: Case, label: str, sheets: list[str] | tuple[str, ...] | None = None) -> Inputs:
    """A read Case's case sheets as :class:`Inputs` (``sheets``: every sheet name of its file)."""
    rows: dict[str, dict[str, dict[str, Any]]] = {}
    where: dict[str, dict[str, str]] = {}
    for name, spec in SHEETS.items():
        if spec.kind == "settings":
            rows[name] = {c.name: {VALUE: plain(case.settings.get(c.name))} for c in spec.columns}
            where[name] = {c.name: c.name for c in spec.columns}
            continue
        df = case.tables.get(name)
        records = []
        for k, r in (df.iterrows() if df is not None else ()):
            rec = {c: plain(v) for c, v in r.items()}
            if spec.key:
                rec[spec.key] = str(k)
            records.append((str(k), rec))
        rows[name], where[name] = _keyed(spec, records)
    return Inputs(label, WORKBOOK, rows, None if sheets is None else tuple(sheets), case.locator, where)


def _typed(v: Any, col) -> Any:
    """An echoed cell typed as the workbook reader types it (a blank: the column's default; a value
    the schema refuses: as stored, compared as it is)."""
    val, err, _ = convert(plain(v), col)
    if err:
        return plain(v)
    if val is None and not col.required:
        val = col.default
    return plain(val)


def inputs_of_results(raw: RawWorkbook, label: str) -> Inputs | None:
    """A run folder's echo (results.xlsx's ``input_<sheet>`` sheets, read by :func:`read_raw`) as
    :class:`Inputs`, or None when it holds none (a folder of ``mgdispatch run``, which echoes no
    inputs).  A case sheet the echo lacks counts as empty."""
    if not any(n.startswith(INPUT_PREFIX) for n in raw.sheets):
        return None
    rows: dict[str, dict[str, dict[str, Any]]] = {}
    for name, spec in SHEETS.items():
        sheet = raw.sheets.get(INPUT_PREFIX + name)
        cols = {c.name: c for c in spec.columns}
        if spec.kind == "settings":
            given = {}
            for _, vals in (sheet.rows if sheet is not None else ()):
                n = plain(vals.get("name"))
                if isinstance(n, str) and n.strip() in cols:
                    given[n.strip()] = vals.get(VALUE)
            rows[name] = {c.name: {VALUE: _typed(given.get(c.name), c)} for c in spec.columns}
            continue
        records = []
        for i, (_, vals) in enumerate(sheet.rows if sheet is not None else ()):
            rec = {c.name: _typed(vals.get(c.name), c) for c in spec.columns}
            records.append((str(i), rec))
        rows[name], _ = _keyed(spec, records)
    return Inputs(label, RUN_FOLDER, rows)


def read_inputs(path: str | Path) -> Inputs:
    """A workbook's or a run folder's case sheets (:func:`side_kind`); a run folder without the echo
    (``mgdispatch run``'s) is refused, saying which folder would do."""
    p = Path(path)
    if side_kind(p) == WORKBOOK:
        return inputs_of_case(read_case(p), str(p), sheet_names(p))
    inputs = inputs_of_results(read_raw(p / RESULTS), str(p))
    if inputs is None:
        raise WorkbookError([Issue(None, None, no_echo(p))], path=str(p))
    return inputs


def no_echo(folder: Path) -> str:
    """Why a run folder's inputs cannot be compared."""
    return (f"{folder / RESULTS} echoes no inputs (no input_* sheets: a folder of mgdispatch run); compare "
            "the workbook itself or a folder of mgdispatch report")


@dataclass(frozen=True)
class CellChange:
    """One value that changed in a row both sides hold: A's and B's, the cell in B (None where B has
    no such cell) and in A."""

    sheet: str
    key: str
    column: str
    unit: str
    a: Any
    b: Any
    cell: str | None
    cell_a: str | None

    @property
    def difference(self) -> float | None:
        """B - A for two numbers, else None."""
        return self.b - self.a if is_number(self.a) and is_number(self.b) else None

    def to_json(self) -> dict[str, Any]:
        return {"sheet": self.sheet, "key": self.key, "column": self.column, "unit": self.unit, "a": self.a,
                "b": self.b, "difference": self.difference, "cell": self.cell, "cell_a": self.cell_a}


@dataclass(frozen=True)
class RowChange:
    """A row one side holds only: ``added`` (in B) or ``removed`` (in A), its row in that file and its
    values (blanks left out)."""

    sheet: str
    key: str
    change: str
    cell: str | None
    values: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        return {"sheet": self.sheet, "key": self.key, "change": self.change, "cell": self.cell,
                "values": dict(self.values)}


@dataclass(frozen=True)
class SheetDiff:
    """One case sheet compared: whether each file has it (None: not known, a run folder), its rows
    (None for a settings sheet), and the changes."""

    sheet: str
    kind: str
    in_a: bool | None
    in_b: bool | None
    rows_a: int | None
    rows_b: int | None
    changed: tuple[CellChange, ...]
    added: tuple[RowChange, ...]
    removed: tuple[RowChange, ...]

    @property
    def unchanged(self) -> bool:
        known = self.in_a is not None and self.in_b is not None
        return not (self.changed or self.added or self.removed) and (self.in_a == self.in_b or not known)

    def to_json(self) -> dict[str, Any]:
        return {"sheet": self.sheet, "kind": self.kind, "in_a": self.in_a, "in_b": self.in_b,
                "rows_a": self.rows_a, "rows_b": self.rows_b, "changed": [c.to_json() for c in self.changed],
                "added": [r.to_json() for r in self.added], "removed": [r.to_json() for r in self.removed]}


@dataclass(frozen=True)
class WorkbookDiff:
    """Two sides' case sheets compared (:func:`diff_inputs`): per case sheet a :class:`SheetDiff`, in
    schema order, and the sheets of any name one file holds only (empty when a side is a run folder)."""

    a: str
    b: str
    kind_a: str
    kind_b: str
    sheets: tuple[SheetDiff, ...]
    only_a: tuple[str, ...]
    only_b: tuple[str, ...]

    @property
    def changed(self) -> list[CellChange]:
        return [c for s in self.sheets for c in s.changed]

    @property
    def added(self) -> list[RowChange]:
        return [r for s in self.sheets for r in s.added]

    @property
    def removed(self) -> list[RowChange]:
        return [r for s in self.sheets for r in s.removed]

    @property
    def same(self) -> bool:
        """No value, row or sheet differs."""
        return all(s.unchanged for s in self.sheets) and not (self.only_a or self.only_b)

    @property
    def sheets_known(self) -> bool:
        """Whether both files' sheets are known (both are workbooks)."""
        return self.kind_a == WORKBOOK and self.kind_b == WORKBOOK

    def sheet(self, name: str) -> SheetDiff:
        return next(s for s in self.sheets if s.sheet == name)

    def to_json(self) -> dict[str, Any]:
        return {"a": self.a, "b": self.b, "kind_a": self.kind_a, "kind_b": self.kind_b, "rtol": RTOL,
                "same": self.same, "sheets_known": self.sheets_known, "only_a": list(self.only_a),
                "only_b": list(self.only_b), "sheets": [s.to_json() for s in self.sheets]}


def _values(rec: dict[str, Any], spec: Sheet) -> dict[str, Any]:
    return {c: rec.get(c) for c in spec.column_names if rec.get(c) is not None}


def _sheet_diff(a: Inputs, b: Inputs, spec: Sheet) -> SheetDiff:
    name = spec.name
    ra, rb = a.rows.get(name, {}), b.rows.get(name, {})
    skip = set(row_key_columns(spec)) if spec.kind == "table" else set()
    columns = [c for c in spec.columns if c.name not in skip]
    changed, added, removed = [], [], []
    for key, rec_b in rb.items():
        rec_a = ra.get(key)
        if rec_a is None:
            added.append(RowChange(name, key, "added", b.cell(name, key), _values(rec_b, spec)))
            continue
        for c in ([VALUE] if spec.kind == "settings" else [c.name for c in columns]):
            if not same(rec_a.get(c), rec_b.get(c)):
                unit = next(col.unit for col in spec.columns if col.name == (key if spec.kind == "settings" else c))
                changed.append(CellChange(name, key, c, unit, plain(rec_a.get(c)), plain(rec_b.get(c)),
                                          b.cell(name, key, c), a.cell(name, key, c)))
    removed = [RowChange(name, key, "removed", a.cell(name, key), _values(rec, spec))
               for key, rec in ra.items() if key not in rb]
    table = spec.kind == "table"
    return SheetDiff(name, spec.kind, None if a.sheets is None else name in a.sheets,
                     None if b.sheets is None else name in b.sheets,
                     len(ra) if table else None, len(rb) if table else None,
                     tuple(changed), tuple(added), tuple(removed))


def diff_inputs(a: Inputs, b: Inputs) -> WorkbookDiff:
    """What changed from A to B in every case sheet, and which sheets one file holds only."""
    sheets = tuple(_sheet_diff(a, b, spec) for spec in SHEETS.values())
    known = a.sheets is not None and b.sheets is not None
    only_a = tuple(s for s in a.sheets if s not in b.sheets) if known else ()
    only_b = tuple(s for s in b.sheets if s not in a.sheets) if known else ()
    return WorkbookDiff(a.label, b.label, a.kind, b.kind, sheets, only_a, only_b)


def diff_workbooks(a: str | Path, b: str | Path) -> WorkbookDiff:
    """:func:`diff_inputs` of two workbooks or run folders (each read by :func:`read_inputs`)."""
    return diff_inputs(read_inputs(a), read_inputs(b))


#: What no study reads: whole sheets (the values' sources; the published values, which the run compares
#: with after solving) and columns of any sheet (the engineer's notes).
NOT_READ_SHEETS = ("provenance", "references")
NOT_READ_COLUMNS = ("notes",)


def studies_read_the_same(d: WorkbookDiff) -> bool:
    """Whether the two sides differ only in what no study reads (:data:`NOT_READ_SHEETS`,
    :data:`NOT_READ_COLUMNS`): every solve and simulation of one is then the other's (``report --watch``
    reuses them)."""
    for sd in d.sheets:
        if sd.sheet in NOT_READ_SHEETS:
            continue
        if sd.added or sd.removed or any(c.column not in NOT_READ_COLUMNS for c in sd.changed):
            return False
    return True


def cases_read_the_same(before: Case, after: Case) -> bool:
    """Whether every study of ``before`` is ``after``'s (make_report's reuse, ``report --watch``): the rows
    of each sheet a study reads in the same order (where system.ref_gen is blank the first generator is
    the reference machine; the order is also the tables' and the warnings'), and the values different
    only where no study reads them (:func:`studies_read_the_same`)."""
    for name, table in after.tables.items():
        if name not in NOT_READ_SHEETS and hasattr(table, "index"):
            other = before.tables.get(name)
            if other is None or list(other.index) != list(table.index):
                return False
    return studies_read_the_same(diff_inputs(inputs_of_case(before, "before"), inputs_of_case(after, "after")))
