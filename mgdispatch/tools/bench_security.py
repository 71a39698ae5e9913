"""``mgdispatch bench --suite security``: build and solve times of the security LP with 0, 1, 4 and 8
contingencies on a workbook (default the bundled shipboard case), for docs/performance.md, on each of
the security LP's grids (:data:`LP_GRIDS`): the workbook's own dt_D and discretization with
``fast_grid = network`` (the paper's every-step network) and ``reduced`` (Eq. (R1)), and
``security_lp = fine`` (the default since issue 27 item 1: the exact step at dt_D / 2 on the reduced
grid), the workbook's other settings as they are.

The contingencies are the workbook's own considered rows, cycled and spread in time when more are
asked for than it has (a copy of a row at another fast step is a new scenario of the same size or
larger: an earlier event gives a longer own trajectory).  Each count is built and solved
``repeat`` times; medians are reported.  Not a test: no time is asserted anywhere.
"""
from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

from ..data.records import case_from_records, records_of
from ..data.validate import read_case
from ..opf import security

BEGIN = "<!-- security bench: begin (mgdispatch bench --suite security --write-doc docs/performance.md) -->"
END = "<!-- security bench: end -->"
COUNTS = (0, 1, 4, 8)
#: The security LP's grids the bench compares: name -> the system settings it sets
LP_GRIDS = {"network": {"security_lp": "case0", "fast_grid": "network"},
            "reduced": {"security_lp": "case0", "fast_grid": "reduced"},
            "fine": {"security_lp": "fine"}}


def with_contingencies(case, n: int, settings: dict | None = None):
    """The case with exactly ``n`` considered contingencies: its own, cycled, each round of copies 0.5 s
    earlier than the one before (kept inside the horizon), ids suffixed; ``settings`` (e.g. an entry of
    LP_GRIDS) replace the workbook's."""
    r = records_of(case)
    r["system"] = {**r["system"], **(settings or {})}
    own = [c for c in r.get("contingencies", []) if str(c.get("considered", "yes")).lower() == "yes"]
    if n and not own:
        raise ValueError("the workbook has no considered contingency to cycle")
    rows = []
    for k in range(n):
        c = dict(own[k % len(own)])
        shift = 0.5 * (k // len(own))
        c["t"] = max(float(case.settings["dt_D"]), float(c["t"]) - shift)
        c["contingency"] = f"{c['contingency']}_{k}"
        rows.append(c)
    r["contingencies"] = rows
    return case_from_records(r, name=f"{n} contingencies")


def run(workbook, repeat: int = 1, report=None) -> dict[str, Any]:
    """{"rows": [{lp_grid, contingencies, build_s, solve_s, variables, constraints, solver, soft_limits,
    iterations}]} (medians over ``repeat``), per LP grid (``lp_grid``: a key of LP_GRIDS) and count."""
    base = read_case(workbook)
    out: dict[str, Any] = {"workbook": str(workbook), "repeat": repeat, "rows": []}
    for grid, settings in LP_GRIDS.items():
        for n in COUNTS:
            case = security.security_case(with_contingencies(base, n, settings))
            builds, solves, last = [], [], None
            for _ in range(repeat):
                t0 = time.perf_counter()
                last = security.solve_security(case)
                builds.append(last.report.timings_s["build"])
                solves.append(last.report.timings_s["solve"])
                if report:
                    report(f"{grid}, {n} contingencies: build {builds[-1]:.2f} s, solve {solves[-1]:.2f} s "
                           f"({time.perf_counter() - t0:.1f} s in all, {last.report.solver})")
            out["rows"].append({"lp_grid": grid, "contingencies": n, "build_s": statistics.median(builds),
                                "solve_s": statistics.median(solves), "variables": last.report.variables,
                                "constraints": last.report.constraints, "soft_limits": last.report.soft_limits,
                                "solver": last.report.solver, "objective": last.report.objective,
                                "iterations": last.report.solver_stats.get("iterations")})
    return out


def render_markdown(out: dict[str, Any]) -> str:
    """The table of docs/performance.md's security section (write_doc puts it between BEGIN and END)."""
    lines = ["", f"Workbook `{Path(out['workbook']).name}`, medians of {out['repeat']} run(s), this machine "
             "(2 cores; the first attempt, hard limits, with the workbook's solver), on each of the security LP's "
             "grids (network, reduced: the workbook's dt_D and discretization; fine: security_lp = fine):", "",
             "| LP grid | contingencies | variables | constraints | build [s] | solve [s] | objective | solver | limits |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in out["rows"]:
        obj = "-" if r.get("objective") is None else f"{r['objective']:.6f}"
        lines.append(f"| {r['lp_grid']} | {r['contingencies']} | {r['variables']} | {r['constraints']} | "
                     f"{r['build_s']:.2f} | {r['solve_s']:.2f} | {obj} | {r['solver']} | "
                     f"{'priced' if r['soft_limits'] else 'hard'} |")
    return "\n".join(lines) + "\n\n"
