"""``mgdispatch bench --suite sweep``: scenarios per minute of ``mgdispatch sweep`` on this machine,
with 1 and 2 Dask workers, and the engine's per-scenario overhead against a bare loop, for
docs/performance.md.

The scenarios are the first ``scenarios`` (default 8) of the study workbook's definition (default the
bundled shipboard study: load steps), each with the study's studies.  Four ways, each ``repeat``
times into a fresh folder, medians reported:

* bare loop: :func:`run_scenario` for each scenario in this process (no dataset, no engine);
* serial: ``run_sweep(workers=0)`` (the dataset's parts, the resume scan);
* Dask with 1 worker and with 2 workers: ``run_sweep(workers=N)`` with the LocalCluster's start and
  close included (what a user waits for).

Not a test: no time is asserted anywhere.
"""
from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from ..studies.sweep.definition import check_study
from ..studies.sweep.rows import run_scenario
from ..studies.sweep.run import Progress, run_sweep

BEGIN = "<!-- sweep bench: begin (mgdispatch bench --suite sweep --write-doc docs/performance.md) -->"
END = "<!-- sweep bench: end -->"
WAYS = ("bare loop", "serial (--workers 0)", "Dask, 1 worker", "Dask, 2 workers")


def _time_way(way: str, defn) -> float:
    t0 = time.perf_counter()
    if way == "bare loop":
        axes = {a.name: a for a in defn.axes}
        for s in defn.scenarios:
            run_scenario(defn.case, axes, s.id, s.values, defn.studies)
    else:
        workers = {"serial (--workers 0)": 0, "Dask, 1 worker": 1, "Dask, 2 workers": 2}[way]
        with tempfile.TemporaryDirectory(prefix="mgdispatch-bench-sweep-") as tmp:
            s = run_sweep(defn, Path(tmp) / "out", workers=workers, progress=Progress(0, enabled=False))
            if s.failed:
                raise RuntimeError(f"{way}: {s.failed} row(s) failed; the bench needs scenarios that run")
    return time.perf_counter() - t0


def run(workbook, repeat: int = 1, scenarios: int = 8, report=None) -> dict[str, Any]:
    """{way: {seconds, per_minute}} (medians over ``repeat``), the ratio of 1 to 2 workers and the
    engine overhead per scenario."""
    defn = check_study(workbook)
    defn.scenarios = [s for s in defn.scenarios if not s.invalid][:scenarios]
    n = len(defn.scenarios)
    out: dict[str, Any] = {"workbook": str(workbook), "repeat": repeat, "scenarios": n, "studies": defn.studies,
                           "ways": {}}
    for way in WAYS:
        times = []
        for _ in range(repeat):
            times.append(_time_way(way, defn))
            if report:
                report(f"{way}: {n} scenarios in {times[-1]:.1f} s")
        med = statistics.median(times)
        out["ways"][way] = {"seconds": med, "per_minute": 60.0 * n / med}
    w = out["ways"]
    out["speedup_2_over_1"] = w["Dask, 1 worker"]["seconds"] / w["Dask, 2 workers"]["seconds"]
    bare = w["bare loop"]["seconds"]
    out["overhead_s_per_scenario"] = {k: (w[k]["seconds"] - bare) / n for k in WAYS[1:]}
    return out


def render_markdown(out: dict[str, Any]) -> str:
    """The table of docs/performance.md's sweep section (write_doc puts it between BEGIN and END)."""
    lines = ["", f"Study `{Path(out['workbook']).name}`, its first {out['scenarios']} scenarios x studies "
             f"{', '.join(out['studies'])}, medians of {out['repeat']} run(s), this machine (2 cores):", "",
             "| engine | time [s] | scenarios per minute | overhead per scenario against the bare loop [s] |",
             "|---|---|---|---|"]
    for way, r in out["ways"].items():
        over = out["overhead_s_per_scenario"].get(way)
        lines.append(f"| {way} | {r['seconds']:.1f} | {r['per_minute']:.1f} | "
                     f"{'-' if over is None else f'{over:+.2f}'} |")
    lines += ["", f"2 workers against 1: {out['speedup_2_over_1']:.2f} x faster (the cluster's start and close "
              "included in both)."]
    return "\n".join(lines) + "\n\n"
