"""Workbooks as a hostile sender would make them: the reader never loses rows, hangs, parses a DTD,
unpacks gigabytes or reads a device, and every refusal is one message (docs/untrusted_workbooks.md).

Every hostile file is written here, inside the test's temporary folder.  Tests that a file could
make hang on a reader without these guards run the CLI in a subprocess with a timeout, so they
fail instead of hanging.
"""
from __future__ import annotations

import io
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import openpyxl
import pytest

from mgdispatch.cli import main
from mgdispatch.data.validate import read_case
from mgdispatch.data.xlsx import read_raw
from mgdispatch.errors import WorkbookError
from mgdispatch.limits import ENV, Limits

from conftest import TINY, header_col


def rewrite_parts(src: Path, dst: Path, edit) -> Path:
    """A copy of the zip ``src`` with ``edit(name, data) -> bytes | None`` applied to each part
    (None drops it); ``edit`` may also return extra parts through the ``extra`` list attribute."""
    extra = getattr(edit, "extra", [])
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = edit(info.filename, zin.read(info))
            if data is not None:
                zout.writestr(info.filename, data)
        for name, data in extra:
            zout.writestr(name, data)
    return dst


def sheet_part(path: Path, title: str) -> str:
    """The zip member holding sheet ``title`` (openpyxl writes xl/worksheets/sheetK.xml in sheet order)."""
    names = openpyxl.load_workbook(path, read_only=True).sheetnames
    return f"xl/worksheets/sheet{names.index(title) + 1}.xml"


def cli(*args, env=None, timeout=120):
    """The CLI in a subprocess: (exit code, stdout + stderr); a hang fails the test at the timeout."""
    full_env = {**os.environ, **(env or {})}
    r = subprocess.run([sys.executable, "-m", "mgdispatch", *args], capture_output=True, text=True,
                       timeout=timeout, env=full_env)
    return r.returncode, r.stdout + r.stderr


@pytest.fixture
def loads14(tmp_path) -> Path:
    """tiny2 with 14 loads (12 added at bus 2, 0.1 MW each: within tiny2's generation)."""
    dst = tmp_path / "loads14.xlsx"
    wb = openpyxl.load_workbook(TINY)
    ws = wb["loads"]
    bus_col, id_col, p_col = (header_col(ws, c) for c in ("bus", "load_id", "P_d"))
    bus = ws.cell(2, bus_col).value
    start = ws.max_row + 1
    for k in range(14 - (start - 2)):
        ws.cell(start + k, id_col, f"extra{k}")
        ws.cell(start + k, bus_col, bus)
        ws.cell(start + k, p_col, 0.1)
    wb.save(dst)
    assert len(read_case(dst).loads) == 14
    return dst


# ----------------------------------------------------------------------------- rows and cells


def test_every_row_is_read_whatever_the_dimension_tag_says(loads14, tmp_path):
    """A 14-row loads sheet tagged A1:E5 (the issue's case) loses no load: all 14 are read."""
    part = sheet_part(loads14, "loads")

    def shrink(name, data):
        if name != part:
            return data
        new, n = re.subn(rb'<dimension ref="[^"]*"', b'<dimension ref="A1:E5"', data)
        assert n == 1
        return new

    bad = rewrite_parts(loads14, tmp_path / "tagged.xlsx", shrink)
    case = read_case(bad)
    assert len(case.loads) == 14
    assert case.warnings == []


def test_a_value_in_the_last_cell_pads_nothing(tmp_path):
    """A stray value at XFD1048576 (dimension A1:XFD1048576: 1,048,576 x 16,384 cells if taken at its
    word) costs nothing: only the header's columns are read, every table is as before."""
    dst = tmp_path / "stray.xlsx"
    wb = openpyxl.load_workbook(TINY)
    wb["loads"]["XFD1048576"] = "stray"
    wb.save(dst)
    code, out = cli("validate", str(dst))
    assert code == 0, out
    assert len(read_case(dst).loads) == len(read_case(TINY).loads)


def test_a_value_in_a_column_without_header_is_a_warning(tmp_path):
    """Inside the table's width, a value under an empty header cell is not read: a warning at it."""
    dst = tmp_path / "gap.xlsx"
    wb = openpyxl.load_workbook(TINY)
    ws = wb["loads"]
    last = ws.max_column
    ws.cell(1, last + 2, "comment")
    ws.cell(2, last + 1, "a note without a header")
    wb.save(dst)
    letter = openpyxl.utils.get_column_letter(last + 1)
    warnings = [str(i) for i in read_case(dst).warnings]
    assert f"loads!{letter}2: warning: 1 value(s) outside the table (in a column without a header in row 1) " \
           "are ignored" in warnings, warnings


def test_rows_out_of_order_in_the_xml_are_refused_not_dropped(tmp_path):
    """openpyxl's streaming reader skips a row stored after a higher one (and a repeated row number)
    without a word; such a file is refused, naming the part."""
    part = sheet_part(TINY, "generators")

    def swap(name, data):
        if name != part:
            return data
        rows = re.findall(rb"<row [^>]*>.*?</row>", data, re.S)
        assert len(rows) >= 3
        return data.replace(rows[1] + rows[2], rows[2] + rows[1])

    bad = rewrite_parts(TINY, tmp_path / "order.xlsx", swap)
    code, out = cli("validate", str(bad))
    assert code == 1 and f"part '{part}' stores row 2 after row 3" in out, out


def test_cells_out_of_order_in_a_row_are_all_read(tmp_path):
    """A row whose last stored cell is not its rightmost one loses nothing (openpyxl cuts such a row at
    the last stored cell's column when it is read without a width)."""
    part = sheet_part(TINY, "generators")

    def shuffle(name, data):
        if name != part:
            return data
        def rev(m):
            cells = re.findall(rb"<c [^>]*?(?:/>|>.*?</c>)", m.group(2), re.S)
            return m.group(1) + b"".join(reversed(cells)) + m.group(3)
        return re.sub(rb'(<row r="2"[^>]*>)(.*?)(</row>)', rev, data, count=1, flags=re.S)

    bad = rewrite_parts(TINY, tmp_path / "cells.xlsx", shuffle)
    got, want = read_case(bad).generators, read_case(TINY).generators
    assert got.equals(want)


def test_merged_cells_that_hide_a_table_value_are_a_warning_with_the_range(tmp_path):
    """Merging the cost constant c of tiny2's two generators shows one value for both, but only the
    top cell holds it: the second generator's c would be its default (0) without a word. Now: a
    warning at the range."""
    dst = tmp_path / "merged.xlsx"
    wb = openpyxl.load_workbook(TINY)
    ws = wb["generators"]
    col = openpyxl.utils.get_column_letter(header_col(ws, "c"))
    ws[f"{col}2"] = 5.0
    ws.merge_cells(f"{col}2:{col}3")
    wb.save(dst)
    case = read_case(dst)
    warnings = [str(i) for i in case.warnings]
    assert any(w.startswith(f"generators!{col}2:{col}3: warning: cells {col}2:{col}3 are merged: only {col}2 "
                            "holds a value, so 1 table cell(s)") for w in warnings), warnings
    assert list(case.generators["c"]) == [5.0, 0.0]  # what the warning is about


def test_merged_cells_outside_the_table_say_nothing(tmp_path):
    dst = tmp_path / "merged_notes.xlsx"
    wb = openpyxl.load_workbook(TINY)
    wb["loads"].merge_cells("K2:L5")  # no header above: not part of the table
    wb.save(dst)
    assert not any("merged" in str(i) for i in read_case(dst).warnings)


# ----------------------------------------------------------------------------- the container


def test_a_part_that_inflates_beyond_the_limit_is_refused_before_parsing(tmp_path):
    """150 MiB of sheet XML (compressed to ~150 KiB) against the default 100 MiB per part."""
    part = sheet_part(TINY, "loads")
    big = b"<!-- " + b" " * (150 * 1024 * 1024) + b" -->"

    def inflate(name, data):
        return data.replace(b"</worksheet>", big + b"</worksheet>") if name == part else data

    bad = rewrite_parts(TINY, tmp_path / "bomb.xlsx", inflate)
    assert bad.stat().st_size < 2 * 1024 * 1024
    code, out = cli("validate", str(bad))
    assert code == 1 and "Traceback" not in out
    assert f"part '{part}' of the .xlsx unpacks to 150.0 MiB, more than the limit of 100.0 MiB per part" in out
    assert "--limit part_mib=" in out and ENV in out


def test_the_part_limit_can_be_raised_by_the_user_not_the_workbook(tmp_path):
    part = sheet_part(TINY, "loads")

    def pad(name, data):  # 2 MiB of comment in the loads sheet
        return data.replace(b"</worksheet>", b"<!--" + b" " * (2 << 20) + b"--></worksheet>") if name == part else data

    bad = rewrite_parts(TINY, tmp_path / "padded.xlsx", pad)
    with pytest.raises(WorkbookError, match="limit of 1.0 MiB per part"):
        read_raw(bad, limits=Limits(part_mib=1))
    assert read_raw(bad, limits=Limits(part_mib=3)).sheets["loads"].rows
    code, out = cli("validate", str(bad), env={ENV: "part_mib=1"})
    assert code == 1 and "limit of 1.0 MiB per part" in out
    code, out = cli("validate", str(bad), env={ENV: "part_mib=3"})
    assert code == 0, out


def test_all_parts_together_are_capped(tmp_path):
    """Many parts each under the per-part limit still cannot unpack to more than unzipped_mib."""
    def edit(name, data):
        return data
    edit.extra = [(f"xl/media/filler{k}.bin", b"\0" * (1 << 20)) for k in range(4)]
    bad = rewrite_parts(TINY, tmp_path / "many.xlsx", edit)
    with pytest.raises(WorkbookError, match=r"unpacks to 4\.\d MiB, more than the limit of 2.0 MiB"):
        read_raw(bad, limits=Limits(unzipped_mib=2))


def test_too_many_parts_are_refused(tmp_path):
    def edit(name, data):
        return data
    edit.extra = [(f"xl/media/p{k}.bin", b"") for k in range(60)]
    bad = rewrite_parts(TINY, tmp_path / "parts.xlsx", edit)
    with pytest.raises(WorkbookError, match="parts, more than the limit of 50"):
        read_raw(bad, limits=Limits(zip_entries=50))


LAUGHS = (b'<?xml version="1.0"?>\n<!DOCTYPE lolz [<!ENTITY lol "lol">'
          + b"".join(b'<!ENTITY lol%d "%s">' % (k, (b"&lol%d;" % (k - 1) if k > 1 else b"&lol;") * 10)
                     for k in range(1, 10))
          + b"]>\n")


@pytest.mark.parametrize("kind", ["billion laughs in a sheet", "external entity in a sheet's text",
                                  "utf-16 DTD in the workbook part"])
def test_dtds_and_entities_are_refused(kind, tmp_path):
    """Entity expansion (a billion 'lol's from a few hundred bytes) and an external entity naming a
    local file: refused with one message, nothing expanded or read."""
    secret = tmp_path / "secret.txt"
    secret.write_text("TOP-SECRET")
    target = {"billion laughs in a sheet": sheet_part(TINY, "buses"),
              "external entity in a sheet's text": sheet_part(TINY, "lines"),
              "utf-16 DTD in the workbook part": "xl/workbook.xml"}[kind]

    def poison(name, data):
        if name != target:
            return data
        body = re.sub(rb"^<\?xml[^>]*\?>", b"", data)
        if kind.startswith("billion"):
            return LAUGHS + body.replace(b"<sheetData>", b"<sheetData><!-- &lol9; -->", 1)
        if kind.startswith("external"):
            dtd = b'<?xml version="1.0"?>\n<!DOCTYPE worksheet [<!ENTITY x SYSTEM "' + secret.as_uri().encode() + b'">]>\n'
            assert b"<t>" in body
            return dtd + body.replace(b"<t>", b"<t>&x;", 1)
        text = '<?xml version="1.0" encoding="UTF-16"?>\n<!DOCTYPE workbook [<!ENTITY e "e">]>\n'
        return text.encode("utf-16-le") + body.decode("utf-8").encode("utf-16-le")

    bad = rewrite_parts(TINY, tmp_path / "dtd.xlsx", poison)
    code, out = cli("validate", str(bad), timeout=60)
    assert code == 1, out
    assert "Traceback" not in out and "TOP-SECRET" not in out
    assert f"part '{target}' holds a DTD or entity declaration" in out


def test_openpyxl_parses_through_defusedxml():
    """The second guard: openpyxl refuses entities itself when defusedxml is installed (a dependency)."""
    import openpyxl.xml

    assert openpyxl.xml.DEFUSEDXML


def test_macros_and_external_links_are_noted_never_run(tmp_path):
    def edit(name, data):
        return data
    edit.extra = [("xl/vbaProject.bin", b"\xd0\xcf\x11\xe0 not really VBA"),
                  ("xl/externalLinks/externalLink1.xml", b'<?xml version="1.0"?><externalLink/>')]
    bad = rewrite_parts(TINY, tmp_path / "macro.xlsx", edit)
    warnings = [str(i) for i in read_case(bad).warnings]
    assert any("contains macros (VBA); mgdispatch never runs them" in w for w in warnings)
    assert any("never follows the links" in w for w in warnings)


# ----------------------------------------------------------------------------- not regular files


def test_dev_zero_is_refused_without_reading_it():
    if not os.path.exists("/dev/zero"):
        pytest.skip("no /dev/zero here")
    code, out = cli("validate", "/dev/zero", timeout=60)
    assert code == 1 and "Traceback" not in out and "MemoryError" not in out
    assert "is not a regular file" in out


def test_a_fifo_is_refused_without_blocking(tmp_path):
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs here")
    fifo = tmp_path / "case.xlsx"
    os.mkfifo(fifo)
    code, out = cli("validate", str(fifo), timeout=60)
    assert code == 1 and "is not a regular file" in out


def test_a_symlink_to_a_device_is_refused(tmp_path):
    if not os.path.exists("/dev/zero"):
        pytest.skip("no /dev/zero here")
    link = tmp_path / "case.xlsx"
    link.symlink_to("/dev/zero")
    with pytest.raises(WorkbookError, match="is not a regular file"):
        read_raw(link)


def test_a_workbook_file_above_the_limit_is_refused_before_reading(tmp_path):
    with pytest.raises(WorkbookError, match=r"the file is 0\.0 MiB, larger than the limit of 0\.0 MiB"):
        read_raw(TINY, limits=Limits(workbook_mib=1e-3))
    with pytest.raises(WorkbookError, match="larger than the limit"):
        read_raw(TINY.read_bytes(), name="bytes.xlsx", limits=Limits(workbook_mib=1e-3))


def test_bad_limit_settings_are_one_message(capsys, monkeypatch):
    monkeypatch.setenv(ENV, "lp_memory_gib=lots")
    assert main(["validate", str(TINY)]) == 1
    assert f"environment variable {ENV}: limit 'lp_memory_gib=lots': 'lots' is not a number" in capsys.readouterr().err
    monkeypatch.setenv(ENV, "lp_memry_gib=3")
    assert main(["validate", str(TINY)]) == 1
    assert "expected name=value with name one of workbook_mib" in capsys.readouterr().err


def test_the_bytes_of_a_bomb_are_not_needed_to_refuse_it(tmp_path):
    """The declared size is checked, not the inflated bytes: a 3 GiB part declared in a tiny zip is
    refused at once (zipfile never returns more than the declared size, so a lying header only
    makes a checksum error)."""
    part = sheet_part(TINY, "loads")
    buf = io.BytesIO()
    with zipfile.ZipFile(TINY) as zin, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info))
    raw = bytearray(buf.getvalue())
    # patch the uncompressed size of the part in the central directory to 3 GiB
    name = part.encode()
    pos = raw.find(b"PK\x01\x02")
    while pos >= 0:
        n = int.from_bytes(raw[pos + 28:pos + 30], "little")
        if raw[pos + 46:pos + 46 + n] == name:
            raw[pos + 24:pos + 28] = (3 << 30).to_bytes(4, "little")
        pos = raw.find(b"PK\x01\x02", pos + 4)
    bad = tmp_path / "liar.xlsx"
    bad.write_bytes(bytes(raw))
    with pytest.raises(WorkbookError, match=r"unpacks to 3072\.0 MiB, more than the limit"):
        read_raw(bad)


def test_the_row_scan_is_exact_across_read_chunks(tmp_path):
    """The part is scanned in 1 MiB chunks: 300,000 row tags (3.5 MiB) in order pass, whatever falls
    on a chunk boundary, and one pair swapped deep inside is found."""
    from mgdispatch.data.xlsx import _scan_part

    rows = [b'<row r="%d" spans="1:1"/>' % k for k in range(1, 300_001)]
    path = tmp_path / "rows.zip"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("ok.xml", b"<sheetData>" + b"".join(rows) + b"</sheetData>")
        rows[200_000], rows[200_001] = rows[200_001], rows[200_000]
        z.writestr("bad.xml", b"<sheetData>" + b"".join(rows) + b"</sheetData>")
    with zipfile.ZipFile(path) as z:
        assert _scan_part(z, z.getinfo("ok.xml")) == ([], False)
        with pytest.raises(ValueError, match="stores row 200001 after row 200002"):
            _scan_part(z, z.getinfo("bad.xml"))


def test_a_merge_written_with_single_quotes_is_seen(tmp_path):
    """XML allows ref='D2:D3' as well as ref="D2:D3": both are merged ranges."""
    dst = tmp_path / "merged.xlsx"
    wb = openpyxl.load_workbook(TINY)
    ws = wb["generators"]
    col = openpyxl.utils.get_column_letter(header_col(ws, "c"))
    ws.merge_cells(f"{col}2:{col}3")
    wb.save(dst)
    part = sheet_part(dst, "generators")
    quoted = rewrite_parts(dst, tmp_path / "quoted.xlsx", lambda name, data: data.replace(
        f'ref="{col}2:{col}3"'.encode(), f"ref = '{col}2:{col}3'".encode()) if name == part else data)
    assert any("are merged" in str(i) for i in read_case(quoted).warnings)


def test_workbook_ids_are_text_in_the_figures_and_dt_S_may_equal_dt_D(tmp_path):
    """A generator id with $...$ was parsed as mathtext (a traceback in the plot stage), and
    dt_S = dt_D left the last set-point without a value (a traceback in extract)."""
    from mgdispatch.data.records import case_from_records, records_of, write_case
    from mgdispatch.report.write import make_report

    rec = records_of(read_case(TINY))
    old = rec["generators"][0]["gen"]
    new = r"$\undefinedcommand$"
    rec["generators"][0]["gen"] = new
    for sheet in ("agc", "provenance"):
        for row in rec.get(sheet, []):
            for k, v in row.items():
                if v == old:
                    row[k] = new
    if rec["system"].get("ref_gen") == old:
        rec["system"]["ref_gen"] = new
    rec["system"]["dt_S"] = rec["system"]["dt_D"]
    wb = tmp_path / "dollar.xlsx"
    write_case(case_from_records(rec, "dollar"), wb)
    rep = make_report(wb, tmp_path / "rep")
    assert (rep.out / "figures").is_dir()
    P_r = rep.summary.lp.results.gen["P_r"]
    assert P_r.notna().all()
