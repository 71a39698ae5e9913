"""Workbook files out: plain records laid out in the schema's sheets, saved atomically.

* :func:`build_workbook` lays plain records out in the schema's sheets (the template, written
  cases); :func:`save_workbook` writes it atomically.
* Every workbook mgdispatch writes (these, results.xlsx, ``mgdispatch calibrate``'s output) goes
  through :func:`write_xlsx`: serialised in memory (:func:`workbook_bytes`), then written in one
  go through :func:`mgdispatch._fs.atomic_write`, so a full disk or a file-size limit is one
  OSError and leaves nothing half-written.
* Workbooks come from untrusted senders, so every string the product writes into a cell is
  stored as text (:func:`as_text`, :func:`strings_as_text`): never a formula, never an error value.

Reading cells is :mod:`mgdispatch.data.xlsx`.
"""
from __future__ import annotations

import datetime
import functools
import io
import math
import os
import zipfile
from pathlib import Path
from typing import Any

from .._fs import atomic_write
from .schema import SCHEMA_SHEET, SETTINGS_HEADER, SHEETS


def cell_value(v: Any) -> Any:
    if v is None:
        return None
    if isinstance(v, float) and math.isnan(v):
        return None
    if hasattr(v, "item"):  # numpy scalar
        v = v.item()
    return v


#: First characters that make a spreadsheet program take typed text for a formula (OWASP's
#: "CSV injection" list); a text cell starting with one gets Excel's quote prefix.
FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def as_text(cell) -> None:
    """Store a str ``cell`` as text: openpyxl makes any str starting with "=" a formula and
    "#N/A"-like strings error values; this keeps them the string they are (inline string,
    ``data_type`` "s").  Text starting with a :data:`FORMULA_START` character also gets the
    quote prefix (Excel's leading apostrophe), so editing the cell keeps it text.  Other values
    (numbers, dates, None) are left alone."""
    v = cell.value
    if not isinstance(v, str):
        return
    cell.data_type = "s"
    if v.startswith(FORMULA_START):
        cell.quotePrefix = True


def strings_as_text(wb):
    """:func:`as_text` on every cell of every worksheet of ``wb`` (a workbook mgdispatch made
    itself: it never writes formulas); returns ``wb``."""
    for ws in wb.worksheets:
        for row in ws.iter_rows():
            for cell in row:
                if cell.data_type != "n":  # numbers and None: nothing to do (the common case, fast)
                    as_text(cell)
    return wb


def build_workbook(records: dict[str, Any] | None = None, schema_sheet: bool = False, sheets=None):
    """An openpyxl Workbook in the schema's layout from plain records (missing sheets empty,
    missing settings at their defaults).  ``sheets`` (default: the case sheets, SHEETS) are the
    sheets laid out, e.g. STUDY_SHEETS for a study workbook.  Used by write_case, write_template,
    write_study and case_from_records."""
    import openpyxl
    from openpyxl.styles import Font

    records = records or {}
    sheets = SHEETS if sheets is None else sheets
    unknown = set(records) - set(sheets)
    if unknown:
        raise ValueError(f"unknown sheet(s) {sorted(unknown)}; known: {list(sheets)}")
    wb = openpyxl.Workbook()
    wb.remove(wb.active)
    for sheet in sheets.values():
        ws = wb.create_sheet(sheet.name)
        if sheet.kind == "settings":
            ws.append(list(SETTINGS_HEADER))
            values = records.get(sheet.name, {})
            for c in sheet.columns:
                v = values.get(c.name, None if c.required else c.default)
                ws.append([c.name, cell_value(v), c.unit, c.doc])
        else:
            cols = sheet.column_names
            ws.append(cols)
            for rec in records.get(sheet.name, []):
                bad = set(rec) - set(cols)
                if bad:
                    raise ValueError(f"sheet {sheet.name!r} has no column(s) {sorted(bad)}")
                ws.append([cell_value(rec.get(c)) for c in cols])
        for cell in ws[1]:
            cell.font = Font(bold=True)
        ws.freeze_panes = "A2"
    if schema_sheet:
        ws = wb.create_sheet(SCHEMA_SHEET)
        ws.append(["sheet", "column", "type", "unit", "default", "bounds", "doc"])
        for sheet in sheets.values():
            for c in sheet.columns:
                ws.append([sheet.name, c.name, c.dtype, c.unit, c.default_text(), c.bounds_text(), c.doc])
        for cell in ws[1]:
            cell.font = Font(bold=True)
    return strings_as_text(wb)


@functools.lru_cache(maxsize=None)
def _memory_writer():
    """openpyxl's ExcelWriter with each worksheet's XML kept in memory (the stock one writes it
    to a temporary file first, whose failed close on a full disk prints "Exception ignored")."""
    from openpyxl.drawing.spreadsheet_drawing import SpreadsheetDrawing
    from openpyxl.worksheet._writer import WorksheetWriter
    from openpyxl.writer.excel import ExcelWriter

    class MemoryWriter(ExcelWriter):
        def write_worksheet(self, ws):  # openpyxl 3.1's, with a BytesIO in place of the temporary file
            if self.workbook.write_only:
                return super().write_worksheet(ws)
            ws._drawing = SpreadsheetDrawing()
            ws._drawing.charts = ws._charts
            ws._drawing.images = ws._images
            writer = WorksheetWriter(ws, out=io.BytesIO())
            writer.write()
            ws._rels = writer._rels
            self._archive.writestr(ws.path[1:], writer.read())
            self.manifest.append(ws)

    return MemoryWriter


def workbook_bytes(wb) -> bytes:
    """The .xlsx file of the openpyxl workbook ``wb``, made in memory (nothing touches the disk)."""
    if wb.read_only:
        raise TypeError("Workbook is read-only")
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
        wb.properties.modified = datetime.datetime.now(tz=datetime.timezone.utc).replace(tzinfo=None)
        _memory_writer()(wb, archive).save()
    return buf.getvalue()


def write_bytes(path: str | os.PathLike, data: bytes, suffix: str = ".tmp") -> Path:
    """``data`` into ``path`` atomically, in one unbuffered write loop: a failing write (disk full,
    file-size limit) is one OSError naming ``path``, and the temporary file is removed."""
    path = Path(path)

    def write(tmp: str) -> None:
        try:
            with open(tmp, "wb", buffering=0) as f:
                view = memoryview(data)
                while view:
                    view = view[f.write(view):]
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None

    return atomic_write(path, write, suffix=suffix)


def write_xlsx(path: str | os.PathLike, wb, suffix: str = ".xlsx") -> Path:
    """Write the openpyxl workbook ``wb`` to ``path``: serialised in memory first
    (:func:`workbook_bytes`), then :func:`write_bytes`.  Storing strings as text is the caller's
    part (:func:`strings_as_text` for its own workbooks, :func:`as_text` on the cells it wrote)."""
    return write_bytes(path, workbook_bytes(wb), suffix=suffix)


def save_workbook(wb, path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Save an openpyxl workbook atomically; never over an existing file unless ``overwrite``."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; refusing to overwrite it (pass overwrite=True / --force)")
    return write_xlsx(path, wb, suffix=".xlsx.tmp")
