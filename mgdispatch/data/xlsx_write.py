"""Workbook files out: plain records laid out in the schema's sheets, saved atomically.

* :func:`build_workbook` lays plain records out in the schema's sheets (the template, written
  cases); :func:`save_workbook` writes it atomically.

Reading cells is :mod:`mgdispatch.data.xlsx`.
"""
from __future__ import annotations

import math
import os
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


def build_workbook(records: dict[str, Any] | None = None, schema_sheet: bool = False):
    """An openpyxl Workbook in the schema's layout from plain records (missing sheets empty,
    missing settings at their defaults).  Used by write_case, write_template and case_from_records."""
    import openpyxl
    from openpyxl.styles import Font

    records = records or {}
    unknown = set(records) - set(SHEETS)
    if unknown:
        raise ValueError(f"unknown sheet(s) {sorted(unknown)}; known: {list(SHEETS)}")
    wb = openpyxl.Workbook()
    wb.remove(wb.active)
    for sheet in SHEETS.values():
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
        for sheet in SHEETS.values():
            for c in sheet.columns:
                ws.append([sheet.name, c.name, c.dtype, c.unit, c.default_text(), c.bounds_text(), c.doc])
        for cell in ws[1]:
            cell.font = Font(bold=True)
    return wb


def save_workbook(wb, path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Save an openpyxl workbook atomically; never over an existing file unless ``overwrite``."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; refusing to overwrite it (pass overwrite=True / --force)")
    return atomic_write(path, wb.save, suffix=".xlsx.tmp")
