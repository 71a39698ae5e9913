"""``mgdispatch sweep``: every scenario of a definition, on Dask or in-process, into a resumable dataset.

:func:`run_sweep` finds which (scenario, study) rows the output folder already holds, writes the rows
of the scenarios refused before computing (``invalid``), and hands every other scenario to an engine:

* ``workers=0``: in this process, one after the other (for debugging: breakpoints, profilers);
* default: a Dask ``LocalCluster`` on this machine (worker processes, one per core, one thread and
  one solver thread each), started and closed here;
* ``scheduler="tcp://host:8786"``: an existing Dask scheduler (a cluster of dask-jobqueue on SLURM or
  PBS, or of dask-kubernetes; docs/sweep.md).

The finished scenarios' rows are written by this process as they arrive (a part at least every
FLUSH_S seconds, atomically), so Ctrl-C loses at most the scenarios in flight (a killed worker loses
none: below), a crash of this process also the rows of the last FLUSH_S seconds, and a rerun computes
exactly the rows missing.  At the end the parts are folded into one (sweep_rows.compact).

On Dask the case is a task of its own (:func:`_load_case`, its pickled bytes in the task), not scattered
data: the scheduler keeps the bytes, so a worker that joins later, or replaces the only one holding the
case, rebuilds it.  A scenario whose worker dies is sent to another worker by Dask (a scenario computes
and writes nothing else, so running it again is safe; its rows are written once, here) and counted as
rerun; a scenario that kills workers repeatedly (Dask's ``allowed-failures``) ends as a ``failed`` row.
The sweep goes on with the workers it has or gets, and ends (OutputError, the finished rows written) only
when the cluster has had no worker for ``worker_wait`` seconds (``--worker-wait``).
"""
from __future__ import annotations

import asyncio
import logging
import math
import os
import pickle
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, TextIO

import pandas as pd

from ... import __version__
from ..._fs import FolderLock, unwritable_reason, write_json
from ...data.case import Case
from ...errors import OutputError
from .definition import KEY_COLUMNS, ROW_COLUMNS, SweepDefinition, SweepInfo
from .rows import BAD_DIR, ROWS_DIR, STATUSES, compact, empty_row, read_rows, run_scenario, write_part

log = logging.getLogger(__name__)

#: What a sweep folder holds; a folder with anything else is not written into.
SWEEP_ENTRIES = frozenset({ROWS_DIR, BAD_DIR, "sweep.json", "report.html", "report.md", "figures", ".sweep.lock"})
#: One solver and BLAS thread per worker process: the cores are shared by processes, not by threads.
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
LOCK = ".sweep.lock"
#: Imported by every local worker process at its start (studies.sweep.worker: Ctrl-C is the parent's).
WORKER_SETUP = "mgdispatch.studies.sweep.worker"
#: Rows are written at least this often (seconds) and at most this many at a time.
FLUSH_S, FLUSH_ROWS = 2.0, 500
#: How long (seconds) a Dask sweep waits for a worker when its cluster has none (--worker-wait): long
#: enough for a preempted node's replacement or a batch job to start.
WORKER_WAIT_S = 600.0
#: How often (seconds) the Dask engine looks at the cluster's workers while it waits for results.
WATCH_S = 1.0
#: Dask's ``retries`` of a task that raised on its worker (a study's failure is a row, not a raise: this
#: is a worker's own fault, e.g. a broken install there), so another worker may take it.
RETRIES = 2


@dataclass
class SweepSummary:
    """What a sweep run did (sweep.json): rows by status, rows computed now and found already there."""

    info: SweepInfo
    engine: str
    workers: int | None
    counts: dict[str, StatusCounts]  # study -> its rows by status (of this definition)
    computed: int  # scenarios computed by this run
    present: int  # (scenario, study) rows found in the folder before this run
    refused: int  # invalid scenarios (written as rows without computing)
    pending: int  # (scenario, study) rows still missing (an interrupted run)
    seconds: float
    interrupted: bool = False
    dashboard: str | None = None
    broken_parts: list[str] = field(default_factory=list)
    rows: pd.DataFrame = field(default=None, repr=False)
    rerun: int = 0  # scenarios Dask sent to another worker because theirs was lost

    @property
    def failed(self) -> int:
        """Rows of this definition that are not ok (failed or invalid)."""
        return sum(c.not_ok for c in self.counts.values())

    def to_json(self) -> dict[str, Any]:
        return {"mgdispatch": __version__, **self.info.to_json(), "engine": self.engine, "workers": self.workers,
                "counts": {k: c.to_json() for k, c in self.counts.items()}, "computed_scenarios": self.computed,
                "rerun_scenarios": self.rerun,
                "rows_present_before": self.present,
                "invalid_scenarios": self.refused, "pending_rows": self.pending, "seconds": self.seconds,
                "interrupted": self.interrupted, "failed_rows": self.failed, "unreadable_parts": self.broken_parts}


class Progress:
    """Scenarios done and failed, the rate and the time left, on stderr at most every ``every`` s."""

    def __init__(self, total: int, stream: TextIO | None = None, enabled: bool = True, every: float = 2.0):
        self.total, self.enabled, self.every = total, enabled, every
        self.stream = stream
        self.done = self.failed = 0
        self.rerun = 0  # scenarios sent to another worker after theirs was lost (the Dask engine counts them)
        self.t0 = time.perf_counter()
        self._last = -math.inf

    def say(self, text: str) -> None:
        if self.enabled:
            print(f"sweep: {text}", file=self.stream or sys.stderr, flush=True)

    def step(self, failed: bool) -> None:
        self.done += 1
        self.failed += bool(failed)
        now = time.perf_counter()
        if now - self._last < self.every and self.done < self.total:
            return
        self._last = now
        rate = self.done / max(now - self.t0, 1e-9) * 60.0
        left = (self.total - self.done) / rate * 60.0 if rate > 0 else math.nan
        self.say(f"{self.done}/{self.total} scenarios done ({self.failed} with a failed study"
                 + (f", {self.rerun} rerun after a lost worker" if self.rerun else "") + f"), {rate:.1f}/min"
                 + (f", about {_duration(left)} left" if self.done < self.total else ""))


def _duration(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    m, sec = divmod(int(round(s)), 60)
    return f"{m} min {sec:02d} s" if m else f"{sec} s"


def check_folder(out: Path) -> None:
    """Refuse a folder a sweep would damage or cannot write: a file, a folder that is not empty and
    holds no sweep.json (a report folder, the user's files), a sweep folder holding other files too,
    a rows/, rows.bad/ or .sweep.lock that is a link (never written through), a rows/ or rows.bad/
    that is not a folder, an unwritable place."""
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise OutputError(f"{out} exists and is not a folder; choose another --out")
    for name in (ROWS_DIR, BAD_DIR, LOCK):
        p = out / name
        if p.is_symlink() or (name != LOCK and p.exists() and not p.is_dir()):
            what = "a symbolic link (a sweep never writes through one)" if p.is_symlink() else "not a folder"
            raise OutputError(f"{p} is {what}; remove it or choose another --out")
    if out.is_dir():
        names = [p.name for p in out.iterdir() if not p.name.startswith(".")]
        foreign = sorted(n for n in names if n not in SWEEP_ENTRIES)
        if foreign or (names and "sweep.json" not in names):
            shown = ", ".join((foreign or names)[:5])
            raise OutputError(f"{out} is not a sweep folder (it holds {shown}); choose another --out (a sweep writes "
                              "only rows/, sweep.json, report.html, report.md and figures/, into a new or empty folder or "
                              "one a sweep made)")
    why = unwritable_reason(out)
    if why:
        raise OutputError(f"cannot write the sweep to {out}: {why}")


def _lock(out: Path) -> FolderLock:
    """One live sweep per folder (mgdispatch._fs.FolderLock on ``.sweep.lock``), taken."""
    return FolderLock(out, LOCK, "sweep").acquire()


@dataclass(frozen=True)
class StatusCounts:
    """One study's rows by status (sweep_rows.STATUSES: ok, failed, invalid)."""

    ok: int = 0
    failed: int = 0
    invalid: int = 0

    @property
    def not_ok(self) -> int:
        return self.failed + self.invalid

    def to_json(self) -> dict[str, int]:
        return {k: getattr(self, k) for k in STATUSES}


def _counts(rows: pd.DataFrame, studies: list[str]) -> dict[str, StatusCounts]:
    out = {}
    for s in studies:
        sel = rows[rows["study"] == s] if len(rows) else rows
        out[s] = StatusCounts(**{k: int((sel["status"] == k).sum()) if len(sel) else 0 for k in STATUSES})
    return out


def _serial(tasks, defn: SweepDefinition, on_rows: Callable) -> None:
    axes = {a.name: a for a in defn.axes}
    for sc, studies in tasks:
        on_rows(sc, run_scenario(defn.case, axes, sc.id, sc.values, studies))


def _load_case(payload: bytes) -> Case:
    """The case on a worker, from the pickled bytes its task holds (module docstring: recomputable)."""
    return pickle.loads(payload)


class _Watch:
    """The cluster's workers as the Dask engine sees them while it waits for results: the scenarios a
    lost worker was running or held the result of (Dask's ``remove-worker`` event; Dask sends them to
    another worker: counted as rerun), the worker count when it changes, and the end of the sweep when
    no worker has been there for ``wait`` seconds."""

    def __init__(self, client, ids: dict, progress: Progress, wait: float, where: str):
        self.client, self.ids, self.progress, self.wait, self.where = client, ids, progress, wait, where
        self.received: set = set()  # keys whose rows are in: no longer rerun when their worker goes
        self.rerun: set[str] = set()  # scenario ids
        self.workers, self.none_since, self._last = None, None, -math.inf
        client.subscribe_topic("all", self._event)

    def _event(self, event) -> None:  # on the client's event loop
        msg = event[1] if isinstance(event, tuple) and len(event) == 2 else event
        if isinstance(msg, dict) and msg.get("action") == "remove-worker":
            for key in (*msg.get("processing-tasks", ()), *msg.get("lost-computed-tasks", ())):
                if key in self.ids and key not in self.received:
                    self.rerun.add(self.ids[key])

    def result(self, fut) -> list[dict] | None:
        """A done future's rows; None if it raised or was cancelled (its status says which).  Its result
        may have been on a worker lost before it reached this process (status "lost"): Dask then computes
        it again (it may then raise, or be cancelled with the scheduler), and waiting for that is waiting
        for a worker (check)."""
        while fut.status not in ("error", "cancelled"):  # "lost", "pending": its result is computed again
            try:
                return fut.result(timeout=WATCH_S)
            except (TimeoutError, asyncio.TimeoutError):
                self.check()
            except Exception:
                if fut.status not in ("error", "cancelled"):
                    raise
        return None

    def check(self) -> None:
        """At most every WATCH_S: say what changed; OutputError when no worker came for ``wait`` s."""
        now = time.monotonic()
        if now - self._last < WATCH_S:
            return
        self._last = now
        try:
            n = int(self.client.scheduler_info(n_workers=0).get("n_workers", 0))
        except (OSError, TimeoutError):  # the scheduler is gone: its futures end as cancelled (lost), not here
            return
        rerun = len(self.rerun)
        if n != self.workers or rerun != self.progress.rerun:
            if self.workers is not None:
                self.progress.say(f"Dask: {n} worker(s) now" + (f"; {rerun} scenario(s) rerun after a lost worker"
                                                                if rerun else ""))
            self.workers, self.progress.rerun = n, rerun
        if n:
            self.none_since = None
        elif self.none_since is None:
            self.none_since = now
            self.progress.say(f"Dask: no worker at {self.where}; waiting up to {_duration(self.wait)} for one to join "
                              "(--worker-wait)")
        elif now - self.none_since >= self.wait:
            left = len(self.ids) - len(self.received)
            raise OutputError(f"the Dask cluster at {self.where} has had no worker for {_duration(self.wait)} "
                              f"(--worker-wait); {left} scenario(s) are not computed (the {len(self.received)} "
                              "finished are written): start workers and run the same command again")


def dask_client(workers: int | None, scheduler: str | None):
    """A Dask client of an existing scheduler (``scheduler``) or of a LocalCluster of ``workers`` worker
    processes (one thread each, the BLAS threads pinned, Ctrl-C left to the parent: WORKER_SETUP), and the
    cluster (None for a scheduler's); the caller closes both.  OutputError where neither can be had."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - a dependency of the package
        raise OutputError(f"Dask distributed is not installed ({exc}); pip install 'dask[distributed]'") from None
    for name in ("distributed", "tornado", "bokeh"):
        logging.getLogger(name).setLevel(logging.ERROR)
    cluster = None
    try:
        if scheduler:
            return Client(scheduler, timeout="30s"), None
        saved = {k: os.environ.get(k) for k in THREAD_ENV}
        os.environ.update({k: saved[k] or v for k, v in THREAD_ENV.items()})  # the worker processes inherit it
        try:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.ERROR,  # a free port: never 8787 of another cluster
                                   preload=[WORKER_SETUP])
        finally:
            for k, v in saved.items():
                os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)
        return Client(cluster), cluster
    except (OSError, ValueError, TypeError) as exc:
        if cluster is not None:
            cluster.close()
        where = f"the Dask scheduler {scheduler}" if scheduler else "a local Dask cluster"
        raise OutputError(f"cannot reach {where}: {exc}") from None


def _dask(tasks, defn: SweepDefinition, on_rows: Callable, workers: int | None, scheduler: str | None,
          progress: Progress, worker_wait: float = WORKER_WAIT_S) -> tuple[str | None, int | None]:
    """The tasks on Dask (module docstring); returns the dashboard link and the number of workers.
    A task that raised (a worker died under it too often) is a failed row; a task the cluster lost
    (the scheduler gone, the run cancelled) is not written, so a rerun computes it: OutputError."""
    client, cluster = dask_client(workers, scheduler)
    from distributed import as_completed  # dask_client has made sure it is there

    futures, lost = {}, []
    try:
        link = client.dashboard_link if (scheduler or _has_bokeh()) else None
        n = len(client.scheduler_info().get("workers", {}))
        progress.say(f"Dask: {n} worker(s)" + (f", dashboard {link}" if link else "")
                     + (f" at {scheduler}" if scheduler else " on this machine (LocalCluster)"))
        axes = {a.name: a for a in defn.axes}
        # once, not pickled into every task; a task, not scattered data, so that it survives its workers
        case = client.submit(_load_case, pickle.dumps(defn.case), pure=False, retries=RETRIES)
        for sc, studies in tasks:
            fut = client.submit(run_scenario, case, axes, sc.id, sc.values, studies, pure=False, retries=RETRIES)
            futures[fut] = (sc, studies)
        watch = _Watch(client, {f.key: sc.id for f, (sc, _) in futures.items()}, progress, worker_wait,
                       scheduler or "this machine (LocalCluster)")
        done = as_completed(list(futures))
        while futures:
            batch = done.next_batch(block=False)
            for fut in batch:
                sc, studies = futures[fut]
                rows = watch.result(fut)
                if rows is not None:
                    on_rows(sc, rows)
                elif fut.status == "error":  # a worker died under it too often (KilledWorker), or it raised
                    exc = fut.exception()
                    on_rows(sc, [empty_row(sc.id, s, sc.values, "failed", f"{type(exc).__name__}: {exc}"[:2000])
                                 for s in studies])
                else:  # cancelled or lost with the scheduler: not a result, so not a row
                    lost.append(sc.id)
                del futures[fut]
                watch.received.add(fut.key)
            if not batch:
                watch.check()
                time.sleep(0.1)
        progress.rerun = len(watch.rerun)
        if lost:
            raise OutputError(f"the Dask cluster lost {len(lost)} scenario(s) (the scheduler went away or the run "
                              "was cancelled); they are not written: run the same command again")
        return link, n
    finally:
        if futures:
            client.cancel(list(futures), force=True)
        client.close()
        if cluster is not None:
            cluster.close()


def _has_bokeh() -> bool:
    import importlib.util

    return importlib.util.find_spec("bokeh") is not None


def run_sweep(defn: SweepDefinition, out: str | os.PathLike, workers: int | None = None,
              scheduler: str | None = None, retry_failed: bool = False,
              progress: Progress | None = None, worker_wait: float = WORKER_WAIT_S) -> SweepSummary:
    """Run every missing row of ``defn`` into ``out`` (module docstring) and write sweep.json (the
    sweep report is the report layer's: mgdispatch.report.sweep_report).  The solver is the case's
    (``system.solver``, part of every scenario's id)."""
    out = Path(out)
    check_folder(out)
    t0 = time.perf_counter()
    with _lock(out):
        return _run(defn, out, workers, scheduler, retry_failed, progress, t0, worker_wait)


def with_axes(rows: pd.DataFrame, defn: SweepDefinition) -> pd.DataFrame:
    """The rows of ``defn``'s scenarios, their axis columns set from the definition (the id does not
    hold the axis names: a renamed axis finds its rows; a column of an axis no longer defined is
    dropped)."""
    if not len(rows):
        return rows
    values = {s.id: s.values for s in defn.scenarios}
    rows = rows[rows["scenario_id"].isin(values)].reset_index(drop=True)
    names = [a.name for a in defn.axes]
    fixed = [c for c in rows.columns if c in KEY_COLUMNS or c not in _axis_like(rows, names)]
    out = rows[fixed].copy()
    for n in names:
        out[n] = [float(values[i].get(n, math.nan)) for i in out["scenario_id"]]
    order = [*KEY_COLUMNS, *names] + [c for c in fixed if c not in KEY_COLUMNS]
    return out[order]


def _axis_like(rows: pd.DataFrame, names: list[str]) -> set[str]:
    """Columns that are axes (today's or a former definition's): not one of frame()'s own."""
    own = {*KEY_COLUMNS, *ROW_COLUMNS}
    return {c for c in rows.columns if c not in own} | set(names)


def _run(defn, out, workers, scheduler, retry_failed, progress, t0, worker_wait) -> SweepSummary:
    axis_names = [a.name for a in defn.axes]
    have, broken = read_rows(out, set_aside=True)  # what is not the sweep's goes to rows.bad/: we hold the lock
    ids = {s.id for s in defn.scenarios}
    keep = have[have["scenario_id"].isin(ids)] if len(have) else have
    if len(keep):  # an invalid row is checked again every run (the limits may have been raised)
        keep = keep[~keep["status"].isin(["invalid", "failed"] if retry_failed else ["invalid"])]
    done = set(zip(keep["scenario_id"], keep["study"])) if len(keep) else set()
    present = len(done)
    tasks, refused, invalid = [], 0, []
    for sc in defn.scenarios:
        missing = [s for s in defn.studies if (sc.id, s) not in done]
        if not missing:
            continue
        if sc.invalid:
            invalid += [empty_row(sc.id, s, sc.values, "invalid", sc.invalid) for s in missing]
            refused += 1
            continue
        tasks.append((sc, missing))
    write_json(out / "sweep.json", {"mgdispatch": __version__, **defn.info().to_json(), "state": "running"})
    if invalid:
        write_part(out, invalid, axis_names)
    progress = progress or Progress(len(tasks))
    progress.total = len(tasks)
    progress.say(f"{defn.name}: {len(defn.scenarios)} scenario(s) x {len(defn.studies)} study(ies); "
                 f"{present} row(s) already in {out}, {refused} scenario(s) refused (invalid), "
                 f"{len(tasks)} to compute")
    buffer: list[dict] = []
    flushed = [time.perf_counter()]

    def flush():
        if buffer:
            write_part(out, buffer, axis_names)
            buffer.clear()
        flushed[0] = time.perf_counter()

    def on_rows(sc, rows):
        buffer.extend(rows)
        if len(buffer) >= FLUSH_ROWS or time.perf_counter() - flushed[0] >= FLUSH_S:
            flush()
        progress.step(any(not r.ok for r in rows))

    engine = "serial" if workers == 0 else ("dask:" + (scheduler or "LocalCluster"))
    link, n_workers, interrupted = None, (0 if workers == 0 else workers), False
    try:
        if tasks and workers == 0:
            _serial(tasks, defn, on_rows)
        elif tasks:
            link, n_workers = _dask(tasks, defn, on_rows, workers, scheduler, progress, worker_wait)
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        flush()
        if not interrupted:
            compact(out)
        rows, broken_now = read_rows(out)
        rows = with_axes(rows, defn)
        have = set(zip(rows["scenario_id"], rows["study"])) if len(rows) else set()
        pending = sum((s.id, st) not in have for s in defn.scenarios for st in defn.studies)
        summary = SweepSummary(defn.info(), engine, n_workers, _counts(rows, defn.studies), progress.done, present,
                               refused, pending, time.perf_counter() - t0, interrupted, link,
                               sorted(set(broken) | set(broken_now)), rows, progress.rerun)
        write_json(out / "sweep.json", {**summary.to_json(), "state": "interrupted" if interrupted else "done"})
        if interrupted:
            progress.say(f"interrupted: {progress.done} scenario(s) computed, {pending} (scenario, study) row(s) still "
                         f"missing; the rows written so far are in {out / ROWS_DIR}; run the same command again to "
                         "go on")
    return summary
