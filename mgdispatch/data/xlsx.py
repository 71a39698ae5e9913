"""Workbook files in, as cells: reading raw sheet values, nothing more.

:func:`read_raw` opens a workbook (never modifying it) and returns every sheet's header and
stored values (cached values for formula cells) as a :class:`RawWorkbook`; a file that is not
a usable .xlsx raises :class:`~mgdispatch.errors.WorkbookError` saying why.  Writing workbooks
is :mod:`mgdispatch.data.xlsx_write`.

Typing the values is :mod:`mgdispatch.data.parse`; checking them, :mod:`mgdispatch.data.validate`.
"""
from __future__ import annotations

import io
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import Issue, WorkbookError

OLE2_MAGIC = b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1"
ZIP_MAGIC = b"PK\x03\x04"


@dataclass
class RawSheet:
    """Cell values of one sheet as stored (cached values for formulas)."""

    name: str
    header: dict[str, int]  # column name -> 1-based column index (first occurrence)
    rows: list[tuple[int, dict[str, Any]]]  # (Excel row, {column name: value})
    uncached_formulas: set[tuple[int, int]] = field(default_factory=set)  # (row, column index)
    duplicate_headers: list[tuple[str, int]] = field(default_factory=list)


@dataclass
class RawWorkbook:
    path: str
    sheets: dict[str, RawSheet]


def _not_a_workbook(path: str, why: str) -> WorkbookError:
    return WorkbookError([Issue(None, None, why)], path=path)


def load_bytes(path: str | os.PathLike) -> bytes:
    """Read the file once (it is never opened for writing)."""
    p = Path(path)
    if not p.exists():
        raise _not_a_workbook(str(p), f"file not found: {p}")
    if p.is_dir():
        raise _not_a_workbook(str(p), f"{p} is a folder, not a workbook file")
    try:
        return p.read_bytes()
    except OSError as exc:
        raise _not_a_workbook(str(p), f"cannot read {p}: {exc.strerror or exc}") from None


def _diagnose(path: str, data: bytes) -> str | None:
    """A message when ``data`` is clearly not an .xlsx workbook, else None."""
    if not data:
        return "the file is empty (0 bytes), not an Excel workbook"
    if data.startswith(OLE2_MAGIC):
        if "EncryptionInfo".encode("utf-16-le") in data:
            return ("the workbook is password-protected (encrypted); mgdispatch cannot read it: "
                    "open it in Excel and save it without a password")
        return ("this is a legacy Excel 97-2003 .xls file (or another OLE2 document); "
                "open it in Excel or LibreOffice and save it as .xlsx")
    if not data.startswith(ZIP_MAGIC):
        head = data[:64]
        kind = "a text file (CSV?)" if all(32 <= b < 127 or b in (9, 10, 13) for b in head) else "not a zip archive"
        return f"not an Excel .xlsx workbook: the file is {kind}; save it from Excel as .xlsx"
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            names = set(zf.namelist())
            bad = zf.testzip()
    except zipfile.BadZipFile:
        return "the workbook is truncated or corrupt (the zip container is damaged); re-save or re-copy it"
    except Exception as exc:  # noqa: BLE001 - any zip-level failure means the same to the user
        return f"the workbook is truncated or corrupt ({type(exc).__name__}); re-save or re-copy it"
    if bad is not None:
        return f"the workbook is corrupt (member {bad!r} fails its checksum); re-save or re-copy it"
    if "xl/workbook.xml" not in names:
        return "not an Excel workbook: the zip archive has no xl/workbook.xml (a .docx, .ods or other file?)"
    return None


def _open(path: str, data: bytes, data_only: bool):
    import openpyxl

    try:
        return openpyxl.load_workbook(io.BytesIO(data), read_only=True, data_only=data_only)
    except Exception as exc:  # noqa: BLE001 - one clear message instead of a traceback
        raise _not_a_workbook(path, f"cannot read the workbook ({type(exc).__name__}: {exc})") from None


def _norm_header(v: Any) -> str | None:
    if v is None:
        return None
    s = str(v).strip()
    return s or None


def read_raw(source: str | os.PathLike | bytes, name: str | None = None) -> RawWorkbook:
    """Read every sheet's header and values (cached values for formula cells).

    ``source`` is a path, or the bytes of a workbook (then ``name`` labels it in messages).
    """
    if isinstance(source, (bytes, bytearray)):
        path, data = name or "<workbook>", bytes(source)
    else:
        path = str(source)
        data = load_bytes(path)
    why = _diagnose(path, data)
    if why:
        raise _not_a_workbook(path, why)
    wb = _open(path, data, data_only=True)
    formulas = None  # opened only if a blank cell might be an uncached formula
    sheets: dict[str, RawSheet] = {}
    try:
        for ws in wb.worksheets:
            rows = list(ws.iter_rows(min_row=1, values_only=True))
            if not rows:
                sheets[ws.title] = RawSheet(ws.title, {}, [])
                continue
            header: dict[str, int] = {}
            dups: list[tuple[str, int]] = []
            for j, v in enumerate(rows[0], start=1):
                name = _norm_header(v)
                if name is None:
                    continue
                if name in header:
                    dups.append((name, j))
                else:
                    header[name] = j
            body: list[tuple[int, dict[str, Any]]] = []
            blanks: list[tuple[int, int]] = []
            for i, row in enumerate(rows[1:], start=2):
                if all(v is None or (isinstance(v, str) and not v.strip()) for v in row):
                    continue
                rec = {}
                for name, j in header.items():
                    v = row[j - 1] if j - 1 < len(row) else None
                    rec[name] = v
                    if v is None:
                        blanks.append((i, j))
                body.append((i, rec))
            sheet = RawSheet(ws.title, header, body, duplicate_headers=dups)
            if blanks:
                if formulas is None:
                    formulas = _open(path, data, data_only=False)
                sheet.uncached_formulas = _uncached(formulas[ws.title], blanks)
            sheets[ws.title] = sheet
    finally:
        wb.close()
        if formulas is not None:
            formulas.close()
    return RawWorkbook(path, sheets)


def _uncached(ws, blanks: list[tuple[int, int]]) -> set[tuple[int, int]]:
    wanted = set(blanks)
    max_row = max(r for r, _ in wanted)
    out = set()
    for i, row in enumerate(ws.iter_rows(min_row=1, max_row=max_row, values_only=True), start=1):
        for j, v in enumerate(row, start=1):
            if (i, j) in wanted and isinstance(v, str) and v.startswith("="):
                out.add((i, j))
    return out
