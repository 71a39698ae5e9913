"""``mgdispatch bench --suite commit``: the unit commitment's time against the number of units, for both
methods (docs/performance.md, "Unit commitment").

Each fleet is a synthetic case of ``mgdispatch synth`` (:mod:`mgdispatch.tools.synth`) with ``n`` units on
``n`` switchboards and ``n`` load centres, made a commitment workbook by :func:`fleet_records`: the trip of
every unit at 0.5 s in a 5 s horizon, a nadir limit, and a four-hour day of two load levels with start-up
costs and minimum up/down times.  The values are benchmark settings (provenance ``reconstructed: synthetic
benchmark``), not a plant's.  Each (fleet, method) runs ``mgdispatch commit`` in a fresh interpreter with
at most ``timeout`` seconds, its judgements on a LocalCluster of ``workers`` processes; a row gives the wall
time, the judgements made and answered from the cache, the MILP's rounds and the secured cost, and the
methods' relative difference where both finished."""
from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from .bench import number_cell

BEGIN = "<!-- commit bench: begin (mgdispatch bench --suite commit --write-doc docs/performance.md) -->"
END = "<!-- commit bench: end -->"

#: The fleets' sizes and the methods timed on each (enumeration judges 2^n - 1 line-ups per level).
UNITS = (4, 8, 12)
METHODS = ("enumerate", "milp")
#: The benchmark day: four one-hour periods on two load levels (times the synthetic case's load).
DAY = (0.6, 1.0, 1.0, 0.6)
#: The nadir limit [Hz] the trips are judged against, and the commitment data of every unit.
F_MIN_HZ = 59.5
UNIT = dict(startup_cost=25.0, startup_time=0.0, min_up=2.0, min_down=2.0, initial_status="on", initial_hours=8.0)
#: The bundled day's rules of thumb (data_xlsx/make_workbooks.py): no-load cost c = NO_LOAD x the unit's
#: Table II cost at P_g_max, minimum stable load P_g_min = MIN_LOAD x P_g_max.
NO_LOAD, MIN_LOAD = 0.2, 0.15
#: Enumeration is timed up to this many units (12 would judge 4,095 line-ups per level).
ENUMERATE_UP_TO = 8
#: The most one (fleet, method) may take [s]: the 8-unit enumeration took 36 min (docs/performance.md).
TIMEOUT_S = 3600.0
SOURCE = "reconstructed: synthetic benchmark"


def fleet_records(units: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """The case records and the commitment records of the benchmark fleet of ``units`` units."""
    from .synth import synth_records

    case = synth_records(2 * units, units, horizon=5.0)
    case["events"] = []  # a period is judged at its steady load: the trips are the events
    case["system"].update(f_min=F_MIN_HZ, security_lp="case0", fast_grid="reduced", discretization="exact")
    for g in case["generators"]:
        g["c"] = round(NO_LOAD * (g["a"] * g["P_g_max"] ** 2 + g["b"] * g["P_g_max"]), 2)
        g["P_g_min"] = round(MIN_LOAD * g["P_g_max"], 3)
    case["contingencies"] = [dict(contingency=f"trip_{g['gen']}", kind="gen_trip", element=g["gen"], t=0.5)
                             for g in case["generators"]]
    case["provenance"] = [p for p in case["provenance"] if p["sheet"] != "events"] + [
        dict(sheet="system", key=k, column="value", source=f"{SOURCE}: {why}") for k, why in (
            ("f_min", f"{F_MIN_HZ:g} Hz nadir limit after every trip"),
            ("security_lp", "case0: the security LP on the case's grid (faster judgements)"),
            ("fast_grid", "reduced (Eq. R1)"), ("discretization", "exact (Eq. X1)"))] + [
        dict(sheet="generators", key="*", column="c", source=f"{SOURCE}: {NO_LOAD:g} x Table II's cost at P_g_max"),
        dict(sheet="generators", key="*", column="P_g_min", source=f"{SOURCE}: {MIN_LOAD:g} x P_g_max"),
        dict(sheet="contingencies", key="*", column="*", source=f"{SOURCE}: the trip of every unit at 0.5 s"),
        dict(sheet="periods", key="*", column="*", source=f"{SOURCE}: four hours at load x {', '.join(map(str, DAY))}"),
        dict(sheet="units", key="*", column="*", source=f"{SOURCE}: $25 starts, 2 h minimum up and down")]
    side = {"commitment": {"trips": "every_running"},
            "periods": [dict(period=f"h{t:02d}", duration_h=1.0, load_scale=s) for t, s in enumerate(DAY)],
            "units": [dict(gen=g["gen"], **UNIT) for g in case["generators"]]}
    return case, side


def write_fleet(units: int, path: str | Path) -> Path:
    """The benchmark fleet of ``units`` units as a commitment workbook (a new file)."""
    from ..data.records import write_commitment

    case, side = fleet_records(units)
    return write_commitment(side, path, with_case=case)


def measure(workbook: str, method: str, workers: int) -> dict[str, Any]:
    """One commitment in this process: its numbers, or ``error`` with the message."""
    from ..studies.commit.run import run_commitment

    t0 = time.perf_counter()
    try:
        c = run_commitment(workbook, method=method, workers=workers)
    except Exception as exc:  # noqa: BLE001 - a failed run is a row with its message, not a crash
        return {"error": f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}",
                "wall_s": time.perf_counter() - t0}
    sec = c.plans["secured"]
    search = c.search.get("secured", {})
    return {"wall_s": time.perf_counter() - t0, "secured_s": search.get("seconds"),
            "rounds": search.get("rounds"), "judged": len(c.judgements), "cache_hits": c.cache_hits,
            "secured_usd": sec.total_usd if sec else None,
            "lineups": [list(L) for L in sec.lineups] if sec else None}


def _worker_main() -> int:
    """``python -m mgdispatch.tools.bench_commit --worker``: a JSON request on stdin, the result on stdout."""
    req = json.loads(sys.stdin.read())
    sys.stdout.write(json.dumps(measure(req["workbook"], req["method"], req["workers"]), default=float) + "\n")
    return 0


def run_one(workbook: Path, method: str, workers: int, timeout: float | None) -> dict[str, Any]:
    """One commitment in a fresh interpreter (``timeout`` seconds at most)."""
    from .bench import in_fresh_interpreter

    request = dict(workbook=str(workbook), method=method, workers=workers)
    return in_fresh_interpreter("mgdispatch.tools.bench_commit", request, timeout)


def run(units: tuple[int, ...] = UNITS, methods: tuple[str, ...] = METHODS, workers: int = 2,
        timeout: float | None = TIMEOUT_S, report=None) -> dict[str, Any]:
    """Every method on every fleet: ``{"fleets": [{"units": n, "<method>": {...}}], "environment", ...}``."""
    from .bench import environment

    out: dict[str, Any] = {"environment": environment(), "timeout": timeout, "workers": workers,
                           "day": list(DAY), "fleets": []}
    with tempfile.TemporaryDirectory(prefix="mgbench-commit-") as tmp:
        for n in units:
            wb = write_fleet(n, Path(tmp) / f"fleet{n}.xlsx")
            row: dict[str, Any] = {"units": n}
            for method in methods:
                if method == "enumerate" and n > ENUMERATE_UP_TO:
                    row[method] = {"error": f"not run: {2 ** n - 1:,} line-ups per level"}
                    continue
                if report:
                    report(f"commit bench: {n} units, {method}")
                res = run_one(wb, method, workers, timeout)
                row[method] = res
                if report:
                    report("      " + (res.get("error") or f"${number_cell(res['secured_usd'], '{:,.2f}')}, {res['judged']} judged")
                           + f"; {res.get('wall_s', 0.0):.0f} s")
            out["fleets"].append(row)
    out["environment"]["load_average_end"] = environment()["load_average"]
    return out


def render_markdown(out: dict[str, Any]) -> str:
    """The table of docs/performance.md's commitment section (write_doc puts it between BEGIN and END)."""
    from .bench import md_cell

    env = out["environment"]
    lim = f", at most {out['timeout']:g} s per run" if out.get("timeout") else ""
    lines = ["", f"Measured by `mgdispatch bench --suite commit` ({out['workers']} Dask workers{lim}) on {env['cpus']} "
             f"CPUs, Python {env['python']}, Pyomo {env['pyomo']}, highspy {env['highspy']}; load average "
             f"{env['load_average'][0]} at the start, {env.get('load_average_end', ['-'])[0]} at the end; one run "
             f"each. The fleets are `mgdispatch synth` cases (n units, 2n buses) over {len(out['day'])} hours at load "
             f"x {', '.join(map(str, out['day']))}; *judged*: (line-up, level) pairs judged over the "
             "three schedules; *secured search*: the secured schedule's search alone.", "",
             "| units | method | status | wall [s] | secured search [s] | judged | cache hits | MILP rounds "
             "| secured cost [$] | against the other method |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for row in out["fleets"]:
        done = {m: row[m] for m in METHODS if m in row and "error" not in row[m]}
        for m in METHODS:
            if m not in row:
                continue
            r = row[m]
            if "error" in r:
                lines.append(f"| {row['units']} | {m} | {md_cell(r['error'])} | {number_cell(r.get('wall_s'), '{:.0f}')} "
                             "| - | - | - | - | - | - |")
                continue
            other = [o for k, o in done.items() if k != m]
            diff = ("-" if not other or r["secured_usd"] is None or other[0]["secured_usd"] is None else
                    f"{(r['secured_usd'] - other[0]['secured_usd']) / other[0]['secured_usd']:.1e}")
            lines.append(f"| {row['units']} | {m} | done | {number_cell(r['wall_s'], '{:.0f}')} | {number_cell(r['secured_s'], '{:.0f}')} "
                         f"| {r['judged']} | {r['cache_hits']} | {number_cell(r.get('rounds'), '{}')} "
                         f"| {number_cell(r['secured_usd'], '{:,.2f}')} | {diff} |")
    return "\n".join(lines) + "\n\n"


if __name__ == "__main__":  # pragma: no cover - the worker process
    if sys.argv[1:] == ["--worker"]:
        sys.exit(_worker_main())
    print("usage: mgdispatch bench --suite commit ... (this module's own entry point is the --worker process)",
          file=sys.stderr)
    sys.exit(2)
