"""``mgdispatch mpc WB --out DIR``: read the workbook's receding-horizon settings and profile, run the
loop (mgdispatch.studies.mpc.loop) into a run folder (mgdispatch.studies.mpc.output), and write the
summary and the report; an interruption (Ctrl-C, SIGTERM) writes what was done and says where the
run stopped."""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any, Callable

from ... import __version__
from ...data.case import Case
from ...data.mpc_input import MpcBook, read_mpc
from ...limits import Limits
from .forecast import Forecast
from .loop import MpcRun, MpcSettings
from .output import MpcWriter, folder_lock, prepare
from ..run import RunSummary


def settings_of(book, case, window: float | None = None, duration: float | None = None) -> MpcSettings:
    """The run's settings: the workbook's ``mpc`` sheet, with the command line's window and duration
    on top (checked as the sheet's cells are: a multiple of dt_S)."""
    s = book.settings
    dt_S = float(case.settings["dt_S"])
    w = float(window if window is not None else s["window"])
    d = duration if duration is not None else s.get("duration")
    d = float(case.settings["T"] if d is None else d)
    for name, v in (("--window", w), ("--duration", d)):
        n = v / dt_S  # inf and nan are no multiple either (round() of them would raise)
        if not (math.isfinite(n) and round(n) >= 1 and abs(n - round(n)) < 1e-9):  # at least one interval
            raise ValueError(f"{name} {v:g} s must be a positive multiple of dt_S = {dt_S:g} s")
    fc = Forecast(case, book.truth, s["forecast"], sigma=float(s["forecast_sigma"]), bias=float(s["forecast_bias"]),
                  delay=float(s["forecast_delay"]), seed=int(s["forecast_seed"]), other=book.forecast_profile)
    return MpcSettings(window=w, duration=d, forecast=fc, f_band_mhz=float(s["f_band"]),
                       baselines=s["baselines"] == "yes")


def say_progress(info: dict[str, Any], stream=None) -> None:
    """One progress line: simulated time, real-time factor, the controller's solve times."""
    stream = stream or sys.stderr
    rtf = info["real_time_factor"]
    med, mx = info["solve_median_s"], info["solve_max_s"]
    print(f"mpc: t = {info['t_s']:.1f} / {info['duration_s']:.1f} s ({info['interval']}/{info['intervals']} "
          f"intervals), real-time factor {rtf:.2f}x" + (f", solve median {med:.3f} s, max {mx:.3f} s" if med else ""),
          file=stream, flush=True)


def check_mpc(workbook: str | Path, profile: str | Path | None = None, window: float | None = None,
              duration: float | None = None, limits: Limits | None = None,
              progress: Callable[[dict], None] | None = None) -> tuple[MpcBook, Case, MpcRun]:
    """Everything ``mgdispatch mpc`` checks before it runs (and ``mgdispatch validate`` on an mpc
    workbook): the workbook (read_mpc: the case, the mpc settings, the profiles), the command line's
    window and duration (ValueError), the run's size (MpcRun); the loop ready to run, nothing written."""
    book, case = read_mpc(workbook, limits=limits, profile_path=profile)
    settings = settings_of(book, case, window, duration)
    return book, case, MpcRun(case, book.truth, settings, progress=progress, limits=limits)


def run_mpc(workbook: str | Path, out: str | Path, profile: str | Path | None = None, window: float | None = None,
            duration: float | None = None, limits: Limits | None = None,
            progress: Callable[[dict], None] | None = None, lock=None) -> MpcRun:
    """Run the loop into ``out`` (module docstring; the report is the caller's:
    mgdispatch.report.mpc_report).  An interruption propagates as KeyboardInterrupt after the
    datasets and summary.json (``status: interrupted``, ``stopped_at_s``) are written; any other
    error after summary.json says ``status: failed`` with the error in its notes.  One run at a time
    writes into ``out``: a run already writing there is refused at once (OutputError), before the
    workbook is read.  ``lock`` (mpc_output.folder_lock(out)) is the caller's to hold beyond the run
    (the report); without it the run takes and releases its own."""
    out = Path(out)
    own = lock is None
    lock = folder_lock(out) if own else lock
    lock.check()
    try:
        book, case, run = check_mpc(workbook, profile, window, duration, limits, progress)  # before the folder
        prepare(out, lock, marker={"workbook": str(workbook), "mgdispatch": __version__,
                                   "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
        return _run(workbook, out, book, case, run)
    finally:
        if own:
            lock.release()


def _run(workbook, out: Path, book, case, run: MpcRun) -> MpcRun:
    run.writer = writer = MpcWriter(out)
    run.notes.extend(str(i) for i in book.issues)
    t0 = time.perf_counter()
    try:
        run.run()
        writer.compact()
    except Exception as exc:
        run.status = "failed"
        run.notes.append(f"the run failed at t = {run.stopped_at_s:g} s: {type(exc).__name__}: {exc}")
        raise
    finally:
        writer.flush()
        writer.write_summary(summary_json(workbook, case, run, time.perf_counter() - t0))
    return run


def summary_json(workbook, case, run: MpcRun, wall_s: float) -> dict[str, Any]:
    """summary.json of a run: the contract of ``mgdispatch run`` (no case studies) with its ``mpc``
    block."""
    info = {"buses": len(case.buses), "lines": len(case.lines), "generators": len(case.generators),
            "loads": len(case.loads), "batteries": len(case.storage), "f_nom_Hz": float(case.settings["f_nom"]),
            "S_base_MVA": float(case.settings["S_base"])}
    return RunSummary(str(workbook), info, {}, {"mpc": wall_s}, mpc=run.summary()).to_json()
