"""Interrupted and killed runs: SIGTERM cleans up like Ctrl-C (exit 143), what a killed run left
behind is cleaned up by the next one (a previous report renamed aside is put back), temporaries
of running processes are left alone, and ``run --out`` refuses an unwritable folder before solving."""
from __future__ import annotations

import hashlib
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT, TINY
from mgdispatch import _fs, cli
from mgdispatch.report.write import make_report
from mgdispatch.studies import run as run_module

pytestmark = pytest.mark.skipif(os.name != "posix", reason="POSIX signals and process ids")

RANDOM = "abcdefgh"  # the 8-character random part of tempfile's names


def snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def hidden(parent: Path) -> list[str]:
    """Staging folders, temporaries and renamed-aside folders in ``parent``."""
    return sorted(p.name for p in parent.iterdir() if _fs.TMP_TAG in p.name or _fs.OLD_TAG in p.name)


def dead_pid() -> int:
    """The pid of a process that has finished (and been reaped)."""
    for _ in range(5):
        p = subprocess.Popen([sys.executable, "-c", "pass"])
        p.wait()
        try:
            os.kill(p.pid, 0)
        except ProcessLookupError:
            return p.pid
    pytest.skip("every finished process's pid was reused at once")


@pytest.fixture(scope="module")
def first_report(tmp_path_factory) -> Path:
    """A finished report of tiny2 (made once, copied into each test)."""
    base = tmp_path_factory.mktemp("first")
    wb = base / "tiny2.xlsx"
    shutil.copy(TINY, wb)
    return make_report(wb, base / "out").out


@pytest.fixture
def setup(tmp_path, first_report):
    """(workbook copy, out holding a previous report, that report's file hashes)."""
    wb = tmp_path / "tiny2.xlsx"
    shutil.copy(TINY, wb)
    out = tmp_path / "reports" / "out"
    shutil.copytree(first_report, out)
    return wb, out, snapshot(out)


def start_report(wb: Path, out: Path, tmp_path: Path, tag: str) -> tuple[subprocess.Popen, Path]:
    """A ``mgdispatch report`` subprocess (stdout and stderr to files); returns it and its stderr file."""
    err = tmp_path / f"{tag}.stderr"
    with open(tmp_path / f"{tag}.stdout", "wb") as so, open(err, "wb") as se:
        proc = subprocess.Popen([sys.executable, "-m", "mgdispatch", "report", str(wb), "--out", str(out)],
                                stdout=so, stderr=se, cwd=ROOT)
    return proc, err


def wait_for_staging(proc: subprocess.Popen, out: Path, timeout: float = 60.0) -> Path:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = [p for p in out.parent.glob(f".{out.name}{_fs.TMP_TAG}*") if p.is_dir()]
        if found:
            return found[0]
        if proc.poll() is not None:
            pytest.fail(f"the report ended (exit {proc.returncode}) before its staging folder was seen")
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    pytest.fail("no staging folder appeared")


def run_report(wb: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mgdispatch", "report", str(wb), "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)


# ----------------------------------------------------------------------------- SIGTERM, SIGKILL


def test_sigterm_cleans_up_like_ctrl_c_and_keeps_the_previous_report(setup, tmp_path):
    wb, out, before = setup
    proc, err = start_report(wb, out, tmp_path, "second")
    staging = wait_for_staging(proc, out)
    assert f"{_fs.TMP_TAG}{proc.pid}-" in staging.name  # named with its owner's pid
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=120) == 143
    text = err.read_text()
    assert "terminated" in text and "Traceback" not in text, text
    assert hidden(out.parent) == []
    assert snapshot(out) == before


def test_a_killed_report_is_cleaned_up_by_the_next_one(setup, tmp_path):
    wb, out, before = setup
    proc, _ = start_report(wb, out, tmp_path, "killed")
    staging = wait_for_staging(proc, out)
    proc.send_signal(signal.SIGKILL)
    assert proc.wait(timeout=60) == -signal.SIGKILL
    assert staging.is_dir()  # nobody could clean up
    assert snapshot(out) == before
    done = run_report(wb, out)
    assert done.returncode == 0, done.stderr
    assert "WARNING" in done.stderr and str(staging) in done.stderr and "Traceback" not in done.stderr
    assert hidden(out.parent) == []
    assert (out / "report.html").is_file() and set(snapshot(out)) == set(before)


# ----------------------------------------------------------------------------- the stale rule


def test_only_the_leftovers_of_finished_processes_are_removed(tmp_path, caplog):
    target = tmp_path / "out"
    dead = dead_pid()
    live = tmp_path / f".out{_fs.TMP_TAG}{os.getpid()}-{RANDOM}"  # this process: still running
    stale = tmp_path / f".out{_fs.TMP_TAG}{dead}-{RANDOM}"
    other = tmp_path / f".other{_fs.TMP_TAG}{dead}-{RANDOM}"  # another target's: not ours to clean
    for d in (live, stale, other):
        d.mkdir()
        (d / "report.html").write_text("half")
    with caplog.at_level(logging.WARNING, logger="mgdispatch._fs"):
        mine = _fs.make_staging(target)
    assert f"{_fs.TMP_TAG}{os.getpid()}-" in mine.name
    assert live.is_dir() and other.is_dir() and not stale.exists()
    assert str(stale) in caplog.text and str(live) not in caplog.text
    # a temporary file of atomic_write: the same rule
    stale_file = tmp_path / f".summary.json{_fs.TMP_TAG}{dead}-{RANDOM}.json"
    live_file = tmp_path / f".summary.json{_fs.TMP_TAG}{os.getpid()}-{RANDOM}.json"
    stale_file.write_text("{")
    live_file.write_text("{")
    _fs.write_json(tmp_path / "summary.json", {"a": 1})
    assert not stale_file.exists() and live_file.exists()
    assert (tmp_path / "summary.json").read_text().startswith("{")


def test_a_previous_report_renamed_aside_is_put_back_or_deleted(tmp_path, caplog):
    target = tmp_path / "out"
    old = tmp_path / f".out{_fs.OLD_TAG}{dead_pid()}-{RANDOM}"
    old.mkdir()
    (old / "report.html").write_text("the previous report")
    with caplog.at_level(logging.WARNING, logger="mgdispatch._fs"):
        shutil.rmtree(_fs.make_staging(target))
    assert (target / "report.html").read_text() == "the previous report"  # restored, never lost
    assert hidden(tmp_path) == [] and str(old) in caplog.text
    # with the target there, a folder renamed aside is a leftover of a finished swap: deleted
    old.mkdir()
    (old / "report.html").write_text("older")
    shutil.rmtree(_fs.make_staging(target))
    assert (target / "report.html").read_text() == "the previous report"
    assert hidden(tmp_path) == []


def test_names_without_a_pid_are_removed_only_when_a_day_old(tmp_path, monkeypatch, caplog):
    target = tmp_path / "out"
    legacy = tmp_path / f".out{_fs.TMP_TAG}{RANDOM}"  # mkdtemp's name before pids: .<name>.tmp-<random>
    legacy.mkdir()
    with caplog.at_level(logging.WARNING, logger="mgdispatch._fs"):
        assert _fs.remove_stale(target) == []
    assert legacy.is_dir() and str(legacy) in caplog.text  # too young: its writer may still run; named
    now = time.time()
    monkeypatch.setattr(_fs.time, "time", lambda: now + _fs.STALE_AGE_S + 60)
    assert _fs.remove_stale(target) == [legacy]
    assert hidden(tmp_path) == []


# ----------------------------------------------------------------------------- the CLI's handler


def test_main_turns_sigterm_into_exit_143_and_restores_the_handler(monkeypatch, capsys):
    calls = []

    def safety(signum, frame):  # stands for whatever handler the caller had
        calls.append(signum)

    def cmd(args):
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(100):  # the handler runs between bytecodes of the main thread
            time.sleep(0.01)
        return 0

    previous = signal.signal(signal.SIGTERM, safety)
    try:
        monkeypatch.setattr(cli, "_cmd_solvers", cmd)
        assert cli.main(["solvers"]) == 143
        assert signal.getsignal(signal.SIGTERM) is safety and calls == []
        err = capsys.readouterr().err
        assert "terminated" in err and "Traceback" not in err
    finally:
        signal.signal(signal.SIGTERM, previous)


# ----------------------------------------------------------------------------- run --out, checked first


def _no_solve(monkeypatch):
    def fail(*a, **k):
        pytest.fail("the run read or solved before checking its output folder")

    for name in ("read_case", "solve_opf", "run_case_studies"):
        monkeypatch.setattr(run_module, name, fail)


def _as_root() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0


@pytest.mark.parametrize("kind", ["a file", "under a read-only parent", "a read-only folder", "results.xlsx a folder"])
def test_run_checks_its_output_folder_before_solving(kind, tmp_path, monkeypatch, capsys):
    if "read-only" in kind and _as_root():
        pytest.skip("root ignores permissions")
    if kind == "a file":
        out = tmp_path / "out"
        out.write_text("not a folder")
    elif kind == "under a read-only parent":
        out = tmp_path / "ro" / "out"
        out.parent.mkdir()
        out.parent.chmod(0o500)
    elif kind == "a read-only folder":
        out = tmp_path / "out"
        out.mkdir()
        out.chmod(0o500)
    else:
        out = tmp_path / "out"
        (out / "results.xlsx").mkdir(parents=True)
    _no_solve(monkeypatch)
    try:
        t0 = time.perf_counter()
        code = cli.main(["run", str(TINY), "--out", str(out)])
        elapsed = time.perf_counter() - t0
    finally:
        for p in (tmp_path / "ro", out):
            if p.is_dir():
                p.chmod(0o700)
    err = capsys.readouterr().err
    assert code == 1
    assert err.startswith("error: ") and str(out) in err and "Traceback" not in err, err
    assert elapsed < 2.0


def test_an_interruption_a_library_swallows_still_ends_the_run():
    """highspy catches the KeyboardInterrupt of a Ctrl-C or SIGTERM during its solve, cancels and
    returns (Pyomo then reports termination 'error': exit 2 instead of 130/143, or the run went on).
    The handlers remember the signal; raise_if_received, called after each solve, raises it again."""
    from mgdispatch import interrupts

    previous = interrupts.install()
    try:
        try:  # a library that swallows the interruption
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        with pytest.raises(interrupts.Terminated):
            interrupts.raise_if_received()
        interrupts.raise_if_received()  # raised once, then forgotten
        signal.signal(signal.SIGTERM, interrupts._handler)
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
        except KeyboardInterrupt as exc:
            assert not isinstance(exc, interrupts.Terminated)
        with pytest.raises(KeyboardInterrupt):
            interrupts.raise_if_received()
    finally:
        interrupts.restore(previous)


def test_sigterm_during_the_highs_solve_is_exit_143(tmp_path):
    """tiny2 with HiGHS: SIGTERM at several instants of the run, including inside the HiGHS solve
    (which catches it): the run ends with 143 every time it has not finished already."""
    from mgdispatch.data.records import case_from_records, records_of, write_case
    from mgdispatch.data.validate import read_case

    rec = records_of(read_case(TINY))
    rec["system"]["solver"] = "highs"
    wb = tmp_path / "highs.xlsx"
    write_case(case_from_records(rec, "highs"), wb)
    codes = []
    for delay in (0.5, 1.0, 1.5, 2.0, 2.5):
        proc = subprocess.Popen([sys.executable, "-m", "mgdispatch", "report", str(wb), "--out", str(tmp_path / "o")],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
        time.sleep(delay)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
        codes.append(proc.returncode)
        assert proc.returncode in (0, 143), (delay, proc.returncode, err.decode()[-400:])
        assert b"Traceback" not in err, err.decode()
    assert 143 in codes


def test_an_interruption_landing_in_a_destructor_is_quiet_and_still_ends_the_run(capsys):
    """A SIGTERM that arrives while Python runs a __del__ (a ZipFile being collected, seen under load)
    is "ignored" by Python with a traceback on stderr. The hook keeps it quiet and the next stage
    boundary raises it: the run still ends, with one word on stderr."""
    from mgdispatch import interrupts
    from mgdispatch.stages import Stages

    class Dying:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)  # the handler raises here, inside __del__: an unraisable exception

    previous = interrupts.install()
    try:
        stages = Stages()
        with pytest.raises(interrupts.Terminated):
            with stages("build"):
                d = Dying()
                del d  # the interruption is swallowed by __del__ ...
            # ... and raised again at the end of the stage
        assert "Traceback" not in capsys.readouterr().err
    finally:
        interrupts.restore(previous)
    assert sys.unraisablehook is sys.__unraisablehook__ or sys.unraisablehook is previous.get("unraisablehook")


def test_a_second_ctrl_c_does_not_break_the_cleanup():
    """Two SIGINTs 5 ms apart gave a traceback from inside the cleanup; the second is now remembered only."""
    from mgdispatch import interrupts

    previous = interrupts.install()
    try:
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
        os.kill(os.getpid(), signal.SIGINT)  # during the "cleanup": no exception
        time.sleep(0.2)
    finally:
        interrupts.restore(previous)


def test_deferred_holds_a_signal_until_the_block_is_done():
    """interrupts.deferred: a SIGINT sent inside the block is raised when the block ends, after its
    last line has run."""
    import os
    import signal

    from mgdispatch import interrupts

    previous = interrupts.install()
    done = []
    try:
        with pytest.raises(KeyboardInterrupt):
            with interrupts.deferred():
                os.kill(os.getpid(), signal.SIGINT)
                done.append("the block's last line")
            done.append("after the block")
    finally:
        interrupts.restore(previous)
    assert done == ["the block's last line"]


def test_a_signal_a_library_turned_into_its_own_error_still_ends_as_the_signal(monkeypatch, capsys):
    """SIGTERM landing while a C extension initializes comes out as ImportError("initialization
    failed") (seen with scipy's HiGHS wrapper): the command still exits 143, with no traceback."""
    import os

    from mgdispatch import cli

    def dying(args):
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)
        except BaseException:
            raise ImportError("initialization failed") from None
        return 0

    monkeypatch.setattr(cli, "_cmd_solvers", dying)
    assert cli.main(["solvers"]) == 143
    assert "terminated" in capsys.readouterr().err


def test_deferred_holds_a_signal_another_thread_took():
    """A process-directed signal may land on any thread that does not block it (a solver's or Dask's
    threads), which the main thread's mask does not cover: the handler itself holds it inside the
    block (seen: the test above failed in the full suite, KeyboardInterrupt at once).  Here the
    handler is called as Python calls it on the main thread for a signal another thread received."""
    import signal

    from mgdispatch import interrupts

    previous = interrupts.install()
    done = []
    try:
        with pytest.raises(interrupts.Terminated):
            with interrupts.deferred():
                with interrupts.deferred():  # nested: raised when the outermost block ends
                    interrupts._handler(signal.SIGTERM, None)
                    done.append("inner")
                done.append("outer")
            done.append("after the block")
    finally:
        interrupts.restore(previous)
    assert done == ["inner", "outer"]


def test_a_held_signal_wins_over_an_error_of_the_block():
    """A signal held by deferred() is raised when the block ends, also when the block itself raised
    (an OSError while writing: the run still ends as interrupted, exit 143, not as bad input), and
    nothing stays held for a later block."""
    import signal

    from mgdispatch import interrupts

    previous = interrupts.install()
    try:
        with pytest.raises(interrupts.Terminated) as exc:
            with interrupts.deferred():
                interrupts._handler(signal.SIGTERM, None)
                raise OSError("disk full")
        assert isinstance(exc.value.__context__, OSError)
        with interrupts.deferred():  # nothing left over
            pass
    finally:
        interrupts.restore(previous)
