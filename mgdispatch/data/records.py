"""A Case as plain records and back: ``{"system": {name: value}, sheet: [row dicts]}``.

Records are how code builds cases (the synthetic cases, tests, the bundled workbooks' script):
:func:`case_from_records` lays them out as a workbook and reads it back through the same reader
and checks a file from an engineer goes through; :func:`write_case` and :func:`write_template`
write workbooks, :func:`write_study` and :func:`write_mpc` the side sheets of a study or a
receding-horizon run (with the case's sheets, or alone).
"""
from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

from .case import Case
from .schema import COMMIT_SHEETS, MPC_SHEETS, SHEETS, STUDY_SHEETS
from .validate import read_case
from .xlsx_write import build_workbook, cell_value, save_workbook


def records_of(case: Case) -> dict[str, Any]:
    """The case as plain records: ``{"system": {name: value}, sheet: [row dicts]}``."""
    out: dict[str, Any] = {"system": dict(case.settings)}
    for sheet in SHEETS.values():
        if sheet.kind != "table":
            continue
        df = case.tables.get(sheet.name)
        rows = []
        if df is not None:
            for key, row in df.iterrows():
                rec = {c: cell_value(row.get(c)) for c in sheet.column_names if c != sheet.key}
                if sheet.key:
                    rec[sheet.key] = key
                rows.append(rec)
        out[sheet.name] = rows
    return out



def case_from_records(records: dict[str, Any], name: str = "<records>") -> Case:
    """Build a Case from plain records through the same reader and checks a workbook goes through
    (raises WorkbookError listing every problem)."""
    buf = io.BytesIO()
    build_workbook(records).save(buf)
    return read_case(buf.getvalue(), name=name)


def write_case(case: Case, path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Write ``case`` as a workbook in the schema's layout (atomically; never over an existing
    file unless ``overwrite``)."""
    return save_workbook(build_workbook(records_of(case)), path, overwrite)


def write_template(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """An empty workbook: every sheet with its header (the system sheet with defaults) and a
    ``_schema`` sheet documenting every column, unit, default and bound."""
    return save_workbook(build_workbook({}, schema_sheet=True), path, overwrite)


def write_study(records: dict[str, Any], path: str | os.PathLike, overwrite: bool = False,
                with_case: dict[str, Any] | None = None) -> Path:
    """A study workbook from records ``{"study": {name: value}, "sweep": [row dicts]}``; with
    ``with_case`` (a case's records) the case's sheets are written into the same workbook."""
    return _write_side(STUDY_SHEETS, records, path, overwrite, with_case)


def write_mpc(records: dict[str, Any], path: str | os.PathLike, overwrite: bool = False,
              with_case: dict[str, Any] | None = None) -> Path:
    """The sheets of a receding-horizon run from records ``{"mpc": {name: value}, "profile": [row dicts]}``;
    only the sheets given are written (an empty profile sheet would replace the events sheet's loads); with
    ``with_case`` (a case's records) the case's sheets in the same workbook, as :func:`write_study`."""
    return _write_side({k: s for k, s in MPC_SHEETS.items() if k in records}, records, path, overwrite, with_case)


def write_commitment(records: dict[str, Any], path: str | os.PathLike, overwrite: bool = False,
                     with_case: dict[str, Any] | None = None) -> Path:
    """The sheets of a unit commitment from records ``{"commitment": {name: value}, "periods": [row dicts],
    "units": [row dicts]}`` (the sheets given), after the case's sheets if given, as :func:`write_mpc`."""
    return _write_side({k: s for k, s in COMMIT_SHEETS.items() if k in records}, records, path, overwrite, with_case)


def _write_side(side: dict, records: dict[str, Any], path, overwrite: bool, with_case: dict[str, Any] | None) -> Path:
    """Side sheets (a study's, a receding-horizon run's) from records, after the case's sheets if given."""
    sheets = {**SHEETS, **side} if with_case is not None else side
    return save_workbook(build_workbook({**(with_case or {}), **records}, sheets=sheets), path, overwrite)


def write_mpc_template(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """An empty case workbook with the sheets of a receding-horizon run: every case sheet, ``mpc``
    (defaults) and ``profile`` (header), and ``_schema``."""
    return save_workbook(build_workbook({}, schema_sheet=True, sheets={**SHEETS, **MPC_SHEETS}), path, overwrite)


def write_commit_template(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """An empty case workbook with the sheets of a unit commitment: every case sheet, ``commitment``
    (defaults), ``periods`` and ``units`` (headers), and ``_schema``."""
    return save_workbook(build_workbook({}, schema_sheet=True, sheets={**SHEETS, **COMMIT_SHEETS}), path, overwrite)


def write_study_template(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """An empty study workbook: sheets ``study`` (defaults) and ``sweep`` (header), and ``_schema``."""
    return save_workbook(build_workbook({}, schema_sheet=True, sheets=STUDY_SHEETS), path, overwrite)
