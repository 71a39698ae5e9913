"""Shared fixtures: the bundled workbooks and a way to make broken copies of them."""
from __future__ import annotations

import importlib
import shutil
import subprocess
from pathlib import Path

import openpyxl
import pytest

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data_xlsx"
TINY = DATA / "tiny2.xlsx"
SHIP = DATA / "shipboard18.xlsx"

#: Skips a test that needs LibreOffice (Debian: libreoffice-calc-nogui) where it is absent.
needs_soffice = pytest.mark.skipif(shutil.which("soffice") is None, reason="LibreOffice (soffice) not installed")


def libreoffice_copy(src: Path, tmp_path: Path) -> Path:
    """``src`` opened and saved by LibreOffice (``soffice --headless --convert-to xlsx``, its own
    profile under ``tmp_path``), as an engineer's spreadsheet program would: the converted file."""
    out = tmp_path / "converted"
    cmd = ["soffice", f"-env:UserInstallation={(tmp_path / 'lo-profile').as_uri()}", "--headless",
           "--convert-to", "xlsx", "--outdir", str(out), str(src)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    converted = out / Path(src).name
    assert proc.returncode == 0 and converted.exists(), proc.stderr
    return converted


@pytest.fixture
def tiny_path() -> Path:
    return TINY


@pytest.fixture
def ship_path() -> Path:
    return SHIP


def find_row(ws, column_name: str, value) -> int:
    """Excel row of the first record whose `column_name` equals `value` (header in row 1)."""
    col = header_col(ws, column_name)
    for r in range(2, ws.max_row + 1):
        if str(ws.cell(r, col).value) == str(value):
            return r
    raise KeyError(value)


def header_col(ws, column_name: str) -> int:
    for c in range(1, ws.max_column + 1):
        if ws.cell(1, c).value == column_name:
            return c
    raise KeyError(column_name)


@pytest.fixture
def broken(tmp_path):
    """broken(src, edit) -> path of a copy of `src` after `edit(workbook)` (openpyxl, formulas kept)."""
    counter = {"n": 0}

    def make(src: Path, edit) -> Path:
        counter["n"] += 1
        dst = tmp_path / f"broken{counter['n']}.xlsx"
        shutil.copy(src, dst)
        wb = openpyxl.load_workbook(dst)
        edit(wb)
        wb.save(dst)
        return dst

    return make


def resolve_function(func: str):
    """A function named in mgdispatch.opf.model.EQUATIONS: a dotted path (model data, computed
    before the model) or an ``add_*`` of mgdispatch.opf.model."""
    module, name = func.rsplit(".", 1) if "." in func else ("mgdispatch.opf.model", func)
    return getattr(importlib.import_module(module), name)
