"""``mgdispatch report WB --watch``: the report follows the workbook as the engineer saves it
(docs/watch.md).

:func:`watch_report` writes the report, then waits for the workbook to be saved again and writes it
again, until Ctrl-C (or ``stop``).  What a save is (:class:`SaveDetector`):

* the workbook's own path is polled (``os.stat``: modification time, size, inode), so a spreadsheet
  program's lock files (``~$name.xlsx``, ``.~lock.name.xlsx#``) and temporary files are never read;
  a save by rename-and-replace changes the inode, one in place the time or size; while the path is
  missing (between the delete and the rename) nothing happens;
* a changed file is taken once it has *settled*: unchanged over ``settle`` seconds and a complete xlsx
  (a zip archive whose central directory reads and which holds ``[Content_Types].xml``), so a save that
  is still being written is not read half-way;
* a save whose bytes are those of the last run (saved without an edit, or touched) writes nothing: the
  report stands; the command's writer (cli._watch_report) passes the last report to make_report, which
  takes its results again where only what no study reads changed (provenance, references, notes).

A save that does not validate, or a run that fails, keeps the last good report in place: the errors
are printed, and the page shows them (:class:`WatchState`).  The page follows without a reload by hand
through a loopback-only server (:class:`ReportServer`, 127.0.0.1, ``--port``): it serves the report
folder's files, report.html with a small script that polls ``/_watch`` (the state's token and errors)
once a second and reloads when a new report is written.  The files on disk stay as ``mgdispatch report``
writes them (no script in report.html).
"""
from __future__ import annotations

import hashlib
import html
import json
import os
import threading
import time
import zipfile
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Callable

#: The default port of the loopback server (``--port``; 0 = any free port).
DEFAULT_PORT = 8765
#: Seconds between two looks at the workbook, and how long a changed file must stay unchanged.
POLL_S, SETTLE_S = 0.5, 1.0
#: The page's script: polls /_watch, reloads on a new token, shows the errors of a save that failed.
WATCH_JS = """(function () {
  var token = document.currentScript.getAttribute("data-token");
  function banner(errors) {
    var box = document.getElementById("mg-watch");
    if (!box) {
      box = document.createElement("div");
      box.id = "mg-watch";
      box.setAttribute("style", "position:sticky;top:0;background:#fde2e1;border:2px solid #b00020;" +
        "padding:0.6em 1em;margin:0 0 1em 0;white-space:pre-wrap;font-family:monospace;z-index:9");
      document.body.insertBefore(box, document.body.firstChild);
    }
    box.textContent = errors.join("\\n");
    box.style.display = errors.length ? "block" : "none";
  }
  function look() {
    fetch("/_watch", {cache: "no-store"}).then(function (r) { return r.json(); }).then(function (s) {
      if (String(s.token) !== token) { location.reload(); return; }
      banner(s.errors);
    }).catch(function () { banner(["mgdispatch --watch is not running: this page no longer follows the workbook."]); });
  }
  setInterval(look, 1000);
  look();
})();
"""
#: The served page's Content-Security-Policy: the report's own, plus this server's script and /_watch.
SERVED_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'; script-src 'self'; connect-src 'self'"


def signature(path: Path) -> tuple[int, int, int] | None:
    """(modification time [ns], size, inode) of ``path``, or None while it is missing."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_mtime_ns, st.st_size, st.st_ino


def complete_xlsx(path: Path) -> bool:
    """Whether ``path`` reads as a whole xlsx archive (a save still being written does not)."""
    try:
        with zipfile.ZipFile(path) as z:
            return "[Content_Types].xml" in z.namelist()
    except (OSError, zipfile.BadZipFile, EOFError, ValueError):
        return False


def digest(path: Path) -> str | None:
    """The SHA-256 of the file's bytes, read in 1 MiB blocks (None where it cannot be read)."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError:
        return None
    return h.hexdigest()


class SaveDetector:
    """The saves of a workbook (module docstring), looked for every ``poll_s`` seconds."""

    def __init__(self, path: Path, poll_s: float = POLL_S, settle_s: float = SETTLE_S,
                 say: Callable[[str], None] | None = None):
        self.path, self.poll_s, self.settle_s, self.say = Path(path), poll_s, settle_s, say
        self.seen = signature(self.path)

    def wait(self, stop: threading.Event) -> bool:
        """Block until the workbook has been saved and has settled (True) or ``stop`` is set (False);
        a settled file that is no whole xlsx is said once (``say``) and waited on."""
        changed_at, last, told = None, self.seen, None
        while not stop.is_set():
            now = signature(self.path)
            if now is not None and now != self.seen:
                if now != last:
                    changed_at = time.monotonic()  # still moving: the settle time starts again
                elif time.monotonic() - changed_at >= self.settle_s:
                    if complete_xlsx(self.path):
                        self.seen = now
                        return True
                    if told != now and self.say:
                        self.say(f"watch: {self.path.name} changed but is not a whole xlsx workbook; waiting for "
                                 "the next save")
                    told = now
            last = now
            stop.wait(self.poll_s)
        return False


@dataclass
class WatchState:
    """What the page follows: ``token`` (one more for every report written), the errors of the last save
    (empty when its report is the one shown), and a line on what happened."""

    token: int = 0
    errors: list[str] = field(default_factory=list)
    status: str = "starting"
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def to_json(self) -> str:
        with self.lock:
            return json.dumps({"token": self.token, "errors": list(self.errors), "status": self.status})

    def written(self, status: str) -> None:
        with self.lock:
            self.token += 1
            self.errors, self.status = [], status

    def failed(self, errors: list[str], status: str) -> None:
        with self.lock:
            self.errors, self.status = list(errors), status


def served_page(report_html: str, token: int) -> str:
    """report.html as the server sends it: its CSP widened to this server's script, the script added."""
    from .render import CSP

    page = report_html.replace(f'content="{CSP}"', f'content="{SERVED_CSP}"', 1)
    tag = f'<script src="/_watch.js" data-token="{int(token)}"></script>'
    return page.replace("</body>", tag + "</body>", 1) if "</body>" in page else page + tag


def waiting_page(state: WatchState, workbook: str) -> str:
    """The page served while the folder holds no report (the first save did not validate, or a report is
    being swapped in): what happened, and the script, which reloads it when a report is written."""
    from .render import CSS

    errors = "".join(f"<li>{html.escape(e)}</li>" for e in state.errors)
    return (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
            f'<meta http-equiv="Content-Security-Policy" content="{SERVED_CSP}"><title>mgdispatch --watch</title>'
            f"<style>{CSS}</style></head><body><h1>mgdispatch report --watch: {html.escape(workbook)}</h1>"
            f"<p>{html.escape(state.status)}</p><ul>{errors}</ul>"
            f'<script src="/_watch.js" data-token="{int(state.token)}"></script></body></html>')


class ReportServer:
    """A loopback-only HTTP server of one report folder and its WatchState, on a daemon thread.  It
    serves report.html (:func:`served_page`), the folder's other report files by their exact names and
    figures/*.png, ``/_watch`` (the state, JSON) and ``/_watch.js``; anything else is 404."""

    def __init__(self, folder: Path, state: WatchState, workbook: str, port: int = DEFAULT_PORT,
                 entries: frozenset[str] = frozenset()):
        self.folder, self.state, self.workbook, self.entries = Path(folder), state, workbook, entries
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 - the http.server interface
                if not server.host_ok(self.headers.get("Host")):  # another site's name bound to 127.0.0.1
                    body, kind, code = b"forbidden", "", 403
                else:
                    body, kind = server.respond(self.path.split("?", 1)[0])
                    code = 200 if body is not None else 404
                    body = body if body is not None else b"not found"
                self.send_response(code)
                self.send_header("Content-Type", kind if kind else "text/plain; charset=utf-8")
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.send_header("X-Content-Type-Options", "nosniff")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args):  # the terminal shows what the watch does, not every request
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", port), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, name="mgdispatch-watch", daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/"

    def start(self) -> "ReportServer":
        self.thread.start()
        return self

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()

    def host_ok(self, host: str | None) -> bool:
        """Only this machine's own names for the server (a page elsewhere whose name was rebound to
        127.0.0.1 sends its own name and is refused)."""
        port = self.httpd.server_address[1]
        return host in (f"127.0.0.1:{port}", f"localhost:{port}")

    def respond(self, path: str) -> tuple[bytes | None, str]:
        """The body and content type of a GET of ``path`` (None: not served)."""
        if path == "/_watch":
            return self.state.to_json().encode(), "application/json"
        if path == "/_watch.js":
            return WATCH_JS.encode(), "text/javascript; charset=utf-8"
        if path in ("/", "/report.html"):
            token = self.state.token  # before the file: a report swapped in meanwhile makes the page reload
            try:
                text = (self.folder / "report.html").read_text(encoding="utf-8")
            except OSError:  # none yet, or a report being swapped in
                return waiting_page(self.state, self.workbook).encode(), "text/html; charset=utf-8"
            return served_page(text, token).encode(), "text/html; charset=utf-8"
        name = path.lstrip("/")
        parts = name.split("/")
        if name in self.entries and name != "figures" and len(parts) == 1:
            file = self.folder / name
        elif len(parts) == 2 and parts[0] == "figures" and parts[1].endswith(".png") and parts[1] not in ("", ".png") \
                and "\\" not in parts[1] and not parts[1].startswith("."):
            file = self.folder / "figures" / parts[1]
        else:
            return None, ""
        kinds = {".md": "text/markdown; charset=utf-8", ".json": "application/json", ".png": "image/png"}
        try:
            return file.read_bytes(), kinds.get(file.suffix, "application/octet-stream")
        except OSError:  # not there (or being swapped): not served
            return None, ""


def watch_report(workbook: str | os.PathLike, write: Callable[[], str], say: Callable[[str], None],
                 stop: threading.Event | None = None, detector: SaveDetector | None = None,
                 state: WatchState | None = None) -> WatchState:
    """Write the report (``write()``: a line saying what it wrote; raises where the save does not
    validate or the run fails), then again at every save of ``workbook`` whose bytes changed, until
    ``stop`` is set or Ctrl-C; every outcome goes to ``say`` and into ``state``."""
    from ..errors import MgdispatchError, WorkbookError
    from ..interrupts import interruption

    workbook = Path(workbook)
    stop = stop or threading.Event()
    state = state or WatchState()
    detector = detector or SaveDetector(workbook, say=say)
    last: str | None = None
    first = True
    try:
        while first or _waited(detector, stop, say):
            now = digest(workbook)
            if now is not None and now == last:
                say(f"watch: {workbook.name} saved without a change; the report stands")
                continue
            say(f"watch: {workbook.name} {'read' if first else 'saved'}, writing the report")
            first = False
            try:
                try:
                    line = write()
                except Exception:
                    signalled = interruption()  # a Ctrl-C a solver library turned into its own failure
                    if signalled is not None:
                        raise signalled from None
                    raise
            except WorkbookError as exc:
                errors = [f"{i.where}: {i.message}" if i.where else i.message for i in exc.issues]
                state.failed(errors, f"{workbook.name} does not validate: the last good report stays")
                say(f"watch: {workbook.name} does not validate; the last good report stays:\n  " + "\n  ".join(errors))
                last = now  # the same bytes would not validate again
            except Exception as exc:  # a solver's failure, a folder locked, a defect: the same bytes retry
                why = str(exc) if isinstance(exc, (MgdispatchError, OSError)) else f"{type(exc).__name__}: {exc}"
                state.failed([" ".join(why.split())], "the run failed: the last good report stays")
                say(f"watch: the run failed ({why}); the last good report stays (save again to retry)")
            else:
                state.written(line)
                say(f"watch: {line}")
                last = now
    except KeyboardInterrupt as exc:
        say("watch: stopped")
        if type(exc) is not KeyboardInterrupt:  # SIGTERM (interrupts.Terminated) ends with its own code
            raise
    return state


def _waited(detector: SaveDetector, stop: threading.Event, say: Callable[[str], None]) -> bool:
    say(f"watch: waiting for {detector.path.name} to be saved (Ctrl-C ends)")
    return detector.wait(stop)
