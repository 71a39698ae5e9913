"""`mgdispatch report WB --watch` (mgdispatch.report.watch): a save is detected once, by a real
spreadsheet program too; a save that does not validate keeps the last good report and shows its
errors; the loopback page serves the report with its reload script and nothing outside the report."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import openpyxl
import pytest

from conftest import TINY, find_row, needs_soffice
from mgdispatch.data.validate import read_case
from mgdispatch.report.render import CSP
from mgdispatch.report.watch import (SERVED_CSP, ReportServer, SaveDetector, WatchState, complete_xlsx,
                                     watch_report)
from mgdispatch.report.write import REPORT_ENTRIES

#: Fast polling for the tests (the command's defaults are 0.5 s and 1 s).
POLL, SETTLE = 0.05, 0.3


class Watching:
    """watch_report on a thread with a writer that validates the workbook (read_case, as make_report
    does first) and counts its reports."""

    def __init__(self, workbook: Path):
        self.workbook, self.reports, self.lines = workbook, [], []
        self.stop, self.state = threading.Event(), WatchState()
        self.thread = threading.Thread(target=watch_report, args=(workbook, self.write, self.lines.append),
                                       kwargs=dict(stop=self.stop, detector=SaveDetector(workbook, POLL, SETTLE),
                                                   state=self.state), daemon=True)

    def write(self) -> str:
        case = read_case(self.workbook)
        self.reports.append(float(case.loads.at["D1", "P_d"]) if "D1" in case.loads.index else None)
        return f"report {len(self.reports)}"

    def waiting(self, n: int, timeout: float = 60.0) -> None:
        """Until the n-th "waiting" line (the watch is idle after its n-th look at the workbook)."""
        end = time.monotonic() + timeout
        while sum("waiting for" in ln for ln in self.lines) < n:
            assert time.monotonic() < end, self.lines
            time.sleep(0.02)

    def __enter__(self):
        self.thread.start()
        self.waiting(1)
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(10)


def copy_of(src: Path, tmp_path: Path, name: str = "ship.xlsx") -> Path:
    dst = tmp_path / "work" / name
    dst.parent.mkdir(exist_ok=True)
    shutil.copyfile(src, dst)
    return dst


def set_cell(path: Path, sheet: str, key: str, column: str, value) -> None:
    """An engineer's edit: one cell of a keyed row, saved in place by openpyxl."""
    wb = openpyxl.load_workbook(path)
    ws = wb[sheet]
    header = [c.value for c in ws[1]]
    ws.cell(row=find_row(ws, header[0], key), column=header.index(column) + 1, value=value)
    wb.save(path)


@needs_soffice
def test_a_libreoffice_save_over_the_file_gives_one_new_report(tmp_path):
    """LibreOffice converts a copy over the watched workbook (as its File > Save replaces the file): one
    new report, not one per write of the file; its lock files beside the workbook are never read."""
    wb = copy_of(TINY, tmp_path, "tiny.xlsx")
    (tmp_path / "src").mkdir()
    saved = shutil.copyfile(TINY, tmp_path / "src" / "tiny.xlsx")  # converted over work/tiny.xlsx
    with Watching(wb) as w:
        cmd = ["soffice", f"-env:UserInstallation={(tmp_path / 'lo-profile').as_uri()}", "--headless",
               "--convert-to", "xlsx", "--outdir", str(wb.parent), str(saved)]
        assert subprocess.run(cmd, capture_output=True, timeout=300).returncode == 0
        w.waiting(2)
        # a spreadsheet program's lock files come and go beside the workbook (LibreOffice's, Excel's)
        (wb.parent / ".~lock.tiny.xlsx#").write_text("engineer,host,01.01.2027 10:00,")
        (wb.parent / "~$tiny.xlsx").write_bytes(b"\0" * 162)
        time.sleep(3 * SETTLE)  # no second report for the same save, none for the lock files
        (wb.parent / ".~lock.tiny.xlsx#").unlink()
        time.sleep(3 * SETTLE)
    assert len(w.reports) == 2 and w.state.token == 2 and w.state.errors == []


def test_an_invalid_save_keeps_the_last_good_report_and_shows_its_errors(tmp_path):
    """A text in loads!P_d: the report is not written again, the errors name the cell; the next valid
    save writes again and clears them.  A save without a change writes nothing."""
    wb = copy_of(TINY, tmp_path)
    with Watching(wb) as w:
        set_cell(wb, "loads", "D1", "P_d", "lots")
        w.waiting(2)
        assert w.reports == [pytest.approx(read_case(TINY).loads.at["D1", "P_d"])]
        assert w.state.token == 1 and any(e.startswith("loads!") and "P_d" in e for e in w.state.errors), w.state
        set_cell(wb, "loads", "D1", "P_d", 1.25)
        w.waiting(3)
        assert w.reports[-1] == 1.25 and w.state.token == 2 and w.state.errors == []
        os.utime(wb)  # touched, the same bytes
        w.waiting(4)
    assert len(w.reports) == 2
    assert any("saved without a change" in ln for ln in w.lines)


def test_a_save_still_being_written_is_not_read(tmp_path):
    """Half a workbook is no xlsx; the detector waits until the whole file is there."""
    whole = TINY.read_bytes()
    wb = tmp_path / "half.xlsx"
    wb.write_bytes(whole[: len(whole) // 2])
    assert not complete_xlsx(wb)
    stop, said = threading.Event(), []
    det = SaveDetector(wb, POLL, SETTLE, say=said.append)
    wb.write_bytes(whole[: len(whole) // 2 + 10])
    threading.Timer(5 * SETTLE, lambda: wb.write_bytes(whole)).start()  # the half settles first, for SETTLE
    threading.Timer(30.0, stop.set).start()  # a detector that never sees the save fails, not hangs
    t0 = time.monotonic()
    assert det.wait(stop) and time.monotonic() - t0 >= 5 * SETTLE and complete_xlsx(wb)
    stop.set()
    assert len(said) == 1 and "half.xlsx changed but is not a whole xlsx workbook" in said[0], said


def test_the_page_serves_the_report_with_its_reload_script_and_nothing_else(tmp_path):
    """report.html as written has no script; as served it has this server's script and CSP.  Only the
    report's own files are served; the errors page escapes a hostile message."""
    folder = tmp_path / "rep"
    state = WatchState()
    server = ReportServer(folder, state, "<ship>.xlsx", port=0, entries=REPORT_ENTRIES).start()
    try:
        def get(path: str) -> tuple[int, bytes]:
            try:
                with urllib.request.urlopen(server.url.rstrip("/") + path, timeout=10) as r:
                    return r.status, r.read()
            except urllib.error.HTTPError as exc:
                return exc.code, b""

        state.failed(['loads!C2: P_d must be a number, got "<script>alert(1)</script>"'], "does not validate")
        status, body = get("/")
        assert status == 200 and b"<script>alert" not in body and b"&lt;script&gt;alert(1)" in body
        assert b"&lt;ship&gt;.xlsx" in body and b'<script src="/_watch.js" data-token="0">' in body  # follows too
        folder.mkdir()
        (folder / "report.html").write_text(f'<html><head><meta http-equiv="Content-Security-Policy" content="{CSP}">'
                                            "</head><body><h1>r</h1></body></html>")
        (folder / "figures").mkdir()
        (folder / "figures" / "fig2a.png").write_bytes(b"\x89PNG")
        (folder / "summary.json").write_text("{}")
        (folder / "notes.txt").write_text("the engineer's")
        state.written("report 1")
        status, body = get("/")
        assert status == 200 and b'<script src="/_watch.js" data-token="1"></script></body>' in body
        assert SERVED_CSP.encode() in body
        assert json.loads(get("/_watch")[1]) == {"token": 1, "errors": [], "status": "report 1"}
        assert get("/_watch.js")[0] == 200 and get("/figures/fig2a.png") == (200, b"\x89PNG")
        assert get("/summary.json") == (200, b"{}")
        rebound = urllib.request.Request(server.url, headers={"Host": "evil.example"})
        with pytest.raises(urllib.error.HTTPError) as refused:  # another site's name bound to 127.0.0.1
            urllib.request.urlopen(rebound, timeout=10)
        assert refused.value.code == 403
        for bad in ("/notes.txt", "/figures/../summary.json", "/../rep/summary.json", "/figures", "/figures/",
                    "/%2e%2e/x", "/figures/.hidden.png"):
            assert get(bad)[0] == 404, bad
    finally:
        server.close()


def test_the_command_follows_a_save_and_ends_cleanly_on_ctrl_c(tmp_path):
    """`mgdispatch report WB --case opf --watch --port 0` (the standard OPF alone: a report in seconds):
    the first report, then one after an edit, the page's token following; an invalid save leaves the
    report's files as they were and puts its errors in the page's state; Ctrl-C ends with exit 0."""
    wb = copy_of(TINY, tmp_path)
    out = tmp_path / "rep"
    proc = subprocess.Popen([sys.executable, "-m", "mgdispatch", "report", str(wb), "--case", "opf", "--watch",
                             "--port", "0", "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()

    def until(what: str, n: int = 1, timeout: float = 120.0) -> None:
        end = time.monotonic() + timeout
        while sum(what in ln for ln in lines) < n:
            assert time.monotonic() < end and proc.poll() is None, "".join(lines)
            time.sleep(0.05)

    try:
        until("waiting for")
        url = next(ln for ln in lines if "http://127.0.0.1:" in ln).split(" at ")[1].split()[0]
        first = json.loads(urllib.request.urlopen(url + "_watch", timeout=10).read())
        assert first["token"] == 1 and (out / "report.html").is_file()
        set_cell(wb, "loads", "D1", "P_d", 1.25)
        until("waiting for", 2)
        assert json.loads(urllib.request.urlopen(url + "_watch", timeout=10).read())["token"] == 2
        good = (out / "report.html").read_bytes()
        set_cell(wb, "loads", "D1", "P_d", "lots")  # an invalid save: the report on disk stays as it was
        until("waiting for", 3)
        state = json.loads(urllib.request.urlopen(url + "_watch", timeout=10).read())
        assert state["token"] == 2 and any(e.startswith("loads!") for e in state["errors"]), state
        assert (out / "report.html").read_bytes() == good
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(5)
    text = "".join(lines)
    assert text.count("wrote ") == 2 and "watch: stopped" in text, text


@pytest.mark.skipif(not (shutil.which("chromium") or shutil.which("chromium-browser")), reason="no Chromium")
def test_a_browser_shows_the_errors_of_an_invalid_save_on_the_page(tmp_path):
    """Headless Chromium loads the served report: its script fetches /_watch and shows the errors above
    the report, as text (a hostile message stays escaped)."""
    folder = tmp_path / "rep"
    folder.mkdir()
    (folder / "report.html").write_text(
        '<!DOCTYPE html><html><head><meta http-equiv="Content-Security-Policy" content="default-src \'none\'; '
        "img-src data:; style-src 'unsafe-inline'\"></head><body><h1>the last good report</h1></body></html>")
    state = WatchState()
    state.written("report 1")
    state.failed(['loads!C2: <b>bad</b> "lots"'], "does not validate")
    server = ReportServer(folder, state, "ship.xlsx", port=0, entries=REPORT_ENTRIES).start()
    try:
        exe = shutil.which("chromium") or shutil.which("chromium-browser")
        proc = subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=3000",
                               f"--user-data-dir={tmp_path / 'chromium'}", "--dump-dom", server.url],
                              capture_output=True, text=True, timeout=120)
    finally:
        server.close()
    dom = proc.stdout
    assert 'id="mg-watch"' in dom and "loads!C2: &lt;b&gt;bad&lt;/b&gt; \"lots\"" in dom, proc.stderr[-2000:]
    assert "<h1>the last good report</h1>" in dom
