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
import re
import stat
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import Issue, WorkbookError
from ..limits import Limits, how_to_raise

OLE2_MAGIC = b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1"
ZIP_MAGIC = b"PK\x03\x04"
MIB = 1024 * 1024

#: Markup no spreadsheet program writes and no workbook needs: a DTD can declare entities that
#: expand to gigabytes or read local files.  Refused in every part before any XML is parsed (and
#: openpyxl parses through defusedxml, which refuses them too).  UTF-8 and UTF-16 spellings.
_DTD_MARKS = tuple(m.encode(enc) for m in ("<!DOCTYPE", "<!ENTITY") for enc in ("utf-8", "utf-16-le", "utf-16-be"))
#: Parts openpyxl never parses as XML (pictures, binaries): not scanned for a DTD.
_BINARY_SUFFIXES = (".png", ".jpg", ".jpeg", ".gif", ".bmp", ".tif", ".tiff", ".emf", ".wmf", ".bin", ".svg")
_MERGE = re.compile(rb'<(?:[A-Za-z_][\w.-]*:)?mergeCell\b[^>]*?\bref\s*=\s*["\']'
                    rb'([A-Za-z]{1,3}[0-9]{1,7}(?::[A-Za-z]{1,3}[0-9]{1,7})?)["\']')
_ROW = re.compile(rb'<(?:[A-Za-z_][\w.-]*:)?row\b([^>]{0,900})>')  # a whole start tag (a cut one never matches)
_FORMULA = re.compile(rb'<(?:[A-Za-z_][\w.-]*:)?f[\s>/]')
_ROW_R = re.compile(rb'\br\s*=\s*["\']\s*([0-9]{1,12})\s*["\']')
#: A spreadsheet's rows (Excel, LibreOffice): a sheet holding more row elements is refused.
SHEET_ROWS = 1_048_576
_CHUNK = 1 << 20


@dataclass
class RawSheet:
    """Cell values of one sheet as stored (cached values for formulas)."""

    name: str
    header: dict[str, int]  # column name -> 1-based column index (first occurrence)
    rows: list[tuple[int, dict[str, Any]]]  # (Excel row, {column name: value})
    uncached_formulas: set[tuple[int, int]] = field(default_factory=set)  # (row, column index)
    duplicate_headers: list[tuple[str, int]] = field(default_factory=list)
    merged: list[str] = field(default_factory=list)  # merged ranges of the sheet ("B4:B6")
    stray: list[tuple[int, int]] = field(default_factory=list)  # (row, column) of values outside the table
    stray_count: int = 0


@dataclass
class RawWorkbook:
    path: str
    sheets: dict[str, RawSheet]
    notes: list[Issue] = field(default_factory=list)  # about the file itself (macros, external links)


def _not_a_workbook(path: str, why: str) -> WorkbookError:
    return WorkbookError([Issue(None, None, why)], path=path)


def _mib(n: float) -> str:
    return f"{n / MIB:.1f} MiB"


def load_bytes(path: str | os.PathLike, limits: Limits | None = None) -> bytes:
    """Read the file once (it is never opened for writing); only a regular file within the size limit."""
    limits = limits or Limits.current()
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise _not_a_workbook(str(p), f"file not found: {p}") from None
    except OSError as exc:
        raise _not_a_workbook(str(p), f"cannot read {p}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise _not_a_workbook(str(p), f"{p} is a folder, not a workbook file")
    if not stat.S_ISREG(st.st_mode):  # a device such as /dev/zero, a FIFO (would block), a socket
        raise _not_a_workbook(str(p), f"{p} is not a regular file (a device, pipe or socket); give an .xlsx file")
    cap = int(limits.workbook_mib * MIB)
    _check_file_size(str(p), st.st_size, cap)
    try:
        with open(p, "rb") as f:
            data = f.read(cap + 1)
    except OSError as exc:
        raise _not_a_workbook(str(p), f"cannot read {p}: {exc.strerror or exc}") from None
    _check_file_size(str(p), len(data), cap)  # it may have grown while being read
    return data


def file_beside(book_path: str | os.PathLike, name: str, suffixes: tuple[str, ...], what: str, sheet: str,
                setting: str, cell: str | None) -> tuple[str | None, Issue | None]:
    """The file a workbook's setting names: a bare file name (no folder, no ``..``, no leading dot) ending
    in one of ``suffixes``, in the folder of the workbook ``book_path``, and existing there.  Returns
    ``(path, None)``, or ``(None, Issue)`` at ``sheet!cell`` saying why (``what`` names the kind of file
    in the message, e.g. "an .xlsx workbook").  A workbook from someone else never makes mgdispatch
    read outside the folder the user pointed at: the one rule for every file a workbook names."""
    bad = (not name.lower().endswith(tuple(s.lower() for s in suffixes)) or os.path.basename(name) != name
           or "/" in name or "\\" in name or name in (".", "..") or name.startswith("."))
    if bad:
        return None, Issue(sheet, cell, f"{setting} {name!r} must be the file name of {what} in the folder of "
                                        "this workbook (no folder, no ..)")
    path = os.path.join(os.path.dirname(os.path.abspath(book_path)), name)
    if not os.path.isfile(path):
        return None, Issue(sheet, cell, f"{setting} {name!r}: no such file beside this workbook")
    return path, None


def _check_file_size(path: str, size: int, cap: int) -> None:
    if size > cap:
        raise _not_a_workbook(path, f"the file is {_mib(size)}, larger than the limit of {_mib(cap)} for a "
                                    f"workbook ({how_to_raise('workbook_mib')})")


def _diagnose(data: bytes) -> str | None:
    """A message when ``data`` is clearly not an .xlsx workbook (by its first bytes), else None."""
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
    return None


def _scan_part(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> tuple[list[str], bool]:
    """Read one part to its end (zipfile checks its CRC and never returns more than the declared
    size); refuse a DTD, rows out of order or more rows than a sheet holds; return the merged
    ranges it declares and whether it holds a formula."""
    scan = not info.filename.lower().endswith(_BINARY_SUFFIXES)
    merged: set[bytes] = set()
    tail = b""
    rows, last = 0, 0
    formulas = False
    with zf.open(info) as f:
        while True:
            chunk = f.read(_CHUNK)
            if not chunk:
                break
            if scan:
                window = tail + chunk
                if any(m in window for m in _DTD_MARKS):
                    raise ValueError(f"part {info.filename!r} holds a DTD or entity declaration, which no "
                                     "spreadsheet program writes (entities can expand to gigabytes or read "
                                     "local files); the workbook is refused. Re-save it from Excel or LibreOffice")
                if b"mergeCell" in window:
                    merged.update(_MERGE.findall(window))
                formulas = formulas or _FORMULA.search(window) is not None
                for m in _ROW.finditer(window):
                    if m.end() <= len(tail):  # wholly inside the previous window: counted there
                        continue
                    rows += 1
                    number = _ROW_R.search(m.group(1))
                    if number is not None:
                        r = int(number.group(1))
                        if r <= last:  # openpyxl skips such a row without a word
                            raise ValueError(f"part {info.filename!r} stores row {r} after row {last}: rows out of "
                                             "order or repeated, which a spreadsheet program never writes and which "
                                             "would be read wrongly; re-save the workbook from Excel or LibreOffice")
                        last = r
                    else:
                        last += 1
                if rows > SHEET_ROWS or last > SHEET_ROWS:
                    raise ValueError(f"part {info.filename!r} holds more than the {SHEET_ROWS:,} rows a sheet can "
                                     "have; the workbook is refused")
                tail = window[-1024:]
    return sorted(r.decode("ascii").upper() for r in merged), formulas


def _check_container(path: str, data: bytes, limits: Limits) -> tuple[dict[str, list[str]], set[str], list[Issue]]:
    """Check the zip container before openpyxl parses anything: the number of parts and each part's
    uncompressed size within the limits, every part intact, no DTD anywhere.  Returns the merged
    ranges per part, the parts holding formulas, and notes on macros and external links (never
    run or followed)."""
    why = _diagnose(data)
    if why:
        raise _not_a_workbook(path, why)
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except Exception as exc:  # noqa: BLE001 - any zip-level failure means the same to the user
        what = "the zip container is damaged" if isinstance(exc, zipfile.BadZipFile) else type(exc).__name__
        raise _not_a_workbook(path, f"the workbook is truncated or corrupt ({what}); re-save or re-copy it") from None
    merged: dict[str, list[str]] = {}
    with_formulas: set[str] = set()
    notes: list[Issue] = []
    with zf:
        infos = zf.infolist()
        if len(infos) > limits.zip_entries:
            raise _not_a_workbook(path, f"the .xlsx holds {len(infos)} parts, more than the limit of "
                                        f"{limits.zip_entries} (Excel writes a few dozen; "
                                        f"{how_to_raise('zip_entries')})")
        names = {i.filename for i in infos}
        if "xl/workbook.xml" not in names:
            raise _not_a_workbook(path, "not an Excel workbook: the zip archive has no xl/workbook.xml "
                                        "(a .docx, .ods or other file?)")
        part_cap, total_cap = limits.part_mib * MIB, limits.unzipped_mib * MIB
        for i in infos:
            if i.file_size > part_cap:
                raise _not_a_workbook(path, f"part {i.filename!r} of the .xlsx unpacks to {_mib(i.file_size)}, more "
                                            f"than the limit of {_mib(part_cap)} per part "
                                            f"({how_to_raise('part_mib')})")
        total = sum(i.file_size for i in infos)
        if total > total_cap:
            raise _not_a_workbook(path, f"the .xlsx unpacks to {_mib(total)}, more than the limit of "
                                        f"{_mib(total_cap)} ({how_to_raise('unzipped_mib')})")
        for i in infos:
            if i.is_dir():
                continue
            try:
                found, formulas = _scan_part(zf, i)
            except ValueError as exc:
                raise _not_a_workbook(path, str(exc)) from None
            except zipfile.BadZipFile:
                raise _not_a_workbook(path, f"the workbook is corrupt (member {i.filename!r} fails its checksum); "
                                            "re-save or re-copy it") from None
            except Exception as exc:  # noqa: BLE001 - zlib errors, unsupported compression, encrypted members
                raise _not_a_workbook(path, f"the workbook is corrupt (member {i.filename!r}: "
                                            f"{type(exc).__name__}); re-save or re-copy it") from None
            if found:
                merged[i.filename] = found
            if formulas:
                with_formulas.add(i.filename)
    if any(n.lower().endswith("vbaproject.bin") for n in names):
        notes.append(Issue(None, None, "the workbook contains macros (VBA); mgdispatch never runs them and "
                                       "reads only the stored cell values", "warning"))
    if any(n.startswith("xl/externalLinks/") for n in names):
        notes.append(Issue(None, None, "the workbook links to other workbooks; mgdispatch never follows the "
                                       "links and reads the values stored in this file", "warning"))
    return merged, with_formulas, notes


def _open(path: str, data: bytes, data_only: bool):
    import openpyxl

    try:
        return openpyxl.load_workbook(io.BytesIO(data), read_only=True, data_only=data_only, keep_links=False)
    except Exception as exc:  # noqa: BLE001 - one clear message instead of a traceback
        raise _not_a_workbook(path, f"cannot read the workbook ({_why(exc)})") from None


def _why(exc: Exception) -> str:
    name = type(exc).__name__
    if name in ("EntitiesForbidden", "ExternalReferenceForbidden", "DTDForbidden"):
        return "its XML declares entities or external references, which no spreadsheet program writes; refused"
    return f"{name}: {exc}"


def _norm_header(v: Any) -> str | None:
    if v is None:
        return None
    s = str(v).strip()
    return s or None


def _blank(v: Any) -> bool:
    return v is None or (isinstance(v, str) and not v.strip())


def read_raw(source: str | os.PathLike | bytes, name: str | None = None, limits: Limits | None = None) -> RawWorkbook:
    """Read every sheet's header and values (cached values for formula cells).

    ``source`` is a path, or the bytes of a workbook (then ``name`` labels it in messages).  The
    file and its parts are checked against ``limits`` (default :meth:`Limits.current`) first.
    Every stored row is read whatever the sheet's dimension tag claims, and only the cells below
    a header: values elsewhere are counted (``RawSheet.stray``), merged ranges are kept."""
    limits = limits or Limits.current()
    if isinstance(source, (bytes, bytearray)):
        path, data = name or "<workbook>", bytes(source)
        _check_file_size(path, len(data), int(limits.workbook_mib * MIB))
    else:
        path = str(source)
        data = load_bytes(path, limits)
    merged, with_formulas, notes = _check_container(path, data, limits)
    wb = _open(path, data, data_only=True)
    formulas = None  # opened only if a blank cell might be an uncached formula
    sheets: dict[str, RawSheet] = {}
    title = None
    try:
        for ws in wb.worksheets:
            title = ws.title
            sheet, blanks = _read_sheet(ws)
            part = getattr(ws, "_worksheet_path", None)
            sheet.merged = merged.get(part, [])
            if blanks and (part is None or part in with_formulas):  # a blank may be a formula without a value
                if formulas is None:
                    formulas = _open(path, data, data_only=False)
                sheet.uncached_formulas = _uncached(formulas[ws.title], blanks)
            sheets[ws.title] = sheet
    except WorkbookError:
        raise
    except Exception as exc:  # noqa: BLE001 - malformed sheet XML: one message naming the sheet
        raise _not_a_workbook(path, f"cannot read sheet {title!r} ({_why(exc)}); re-save the workbook "
                                    "from Excel or LibreOffice") from None
    finally:
        wb.close()
        if formulas is not None:
            formulas.close()
    return RawWorkbook(path, sheets, notes)


def sheet_names(path: str | os.PathLike, limits: Limits | None = None) -> list[str]:
    """The names of the workbook's sheets, in order, with the file checked as :func:`read_raw` checks it
    (size, parts, no DTD) but no cell read: what tells the kind of a workbook."""
    limits = limits or Limits.current()
    path = str(path)
    data = load_bytes(path, limits)
    _check_container(path, data, limits)
    wb = _open(path, data, data_only=True)
    try:
        return list(wb.sheetnames)
    finally:
        wb.close()


def _read_sheet(ws) -> tuple[RawSheet, list[tuple[int, int]]]:
    """One sheet, streamed row by row: the header of row 1 and, below it, the header's columns."""
    ws.reset_dimensions()  # the stored dimension tag may be wrong (too small: rows lost; XFD1048576: padding)
    first = next(ws.iter_rows(min_row=1, max_row=1, values_only=True), None) or ()
    header: dict[str, int] = {}
    dups: list[tuple[str, int]] = []
    for j, v in enumerate(first, start=1):
        name = _norm_header(v)
        if name is None:
            continue
        if name in header:
            dups.append((name, j))
        else:
            header[name] = j
    columns = set(header.values()) | {j for _, j in dups}
    sheet = RawSheet(ws.title, header, [], duplicate_headers=dups)
    blanks: list[tuple[int, int]] = []
    if not columns:
        return sheet, blanks
    # Only the header's width is read (each cell placed by its column, whatever its order in the
    # file): a value beyond the last header column is never read, one inside without a header is stray.
    rows = ws.iter_rows(min_row=2, max_col=max(columns), values_only=True)
    for i, row in enumerate(rows, start=2):
        if not row:
            continue
        rec = {name: (row[j - 1] if j - 1 < len(row) else None) for name, j in header.items()}
        for j, v in enumerate(row, start=1):
            if j not in columns and not _blank(v):
                sheet.stray_count += 1
                if len(sheet.stray) < 5:
                    sheet.stray.append((i, j))
        if all(_blank(v) for v in rec.values()):
            continue
        for name, j in header.items():
            if rec[name] is None:
                blanks.append((i, j))
        sheet.rows.append((i, rec))
    return sheet, blanks


def _uncached(ws, blanks: list[tuple[int, int]]) -> set[tuple[int, int]]:
    wanted = set(blanks)
    max_row = max(r for r, _ in wanted)
    out = set()
    ws.reset_dimensions()
    for i, row in enumerate(ws.iter_rows(min_row=1, max_row=max_row, values_only=True), start=1):
        for j, v in enumerate(row, start=1):
            if (i, j) in wanted and isinstance(v, str) and v.startswith("="):
                out.add((i, j))
    return out
