"""``mgdispatch run``: read, validate, solve the requested case studies, write summary.json.

summary.json is the machine-readable contract of a run: for each case ``cases.<k>`` holds
``cost_usd`` (Table II quadratic cost of the simulated P_m trajectory), the frequency metrics
per generator (``nadir_hz``, ``nadir_t_s``, ``rocof_max_hz_s``, ``df_T_mhz``, ``settling_s``)
and, for Case 0, ``cost_lp_usd`` (the same cost of the LP's P_m), ``objective`` (the LP
objective), ``status``, ``solver`` and the model size; ``savings_pct`` and
``lp_vs_simulation`` compare the cases; ``timings_s`` at the top level holds the per-stage
times.  With ``--no-simulate`` only Case 0's LP is solved and ``cost_usd`` is its LP cost.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from . import __version__
from .case import Case
from .dispatch import solve_opf
from .io import read_case

CASE_KEYS = ("0", "1", "2")


def _case_keys(spec: str) -> list[str]:
    spec = str(spec).strip().lower()
    if spec == "all":
        return list(CASE_KEYS)
    keys = [k.strip() for k in spec.split(",") if k.strip()]
    bad = [k for k in keys if k not in CASE_KEYS]
    if bad or not keys:
        raise ValueError(f"--case must be 0, 1, 2, a comma list of them, or all (got {spec!r})")
    return keys


def write_json_atomic(path: Path, data: dict) -> Path:
    from .io import atomic_write

    def write(tmp):
        with open(tmp, "w") as f:
            json.dump(data, f, indent=2, default=float)

    return atomic_write(path, write, suffix=".json")


def lp_only_summary(dispatch) -> dict[str, Any]:
    """Case 0 without the simulation: cost_usd is the quadratic cost of the LP's P_m."""
    s = dispatch.results.summary
    keep = ("cost_usd", "cost_lp_usd", "objective", "penalty_usd", "status", "solver", "solver_version",
            "timings_s", "variables", "constraints", "warnings", "discretization", "lp_formulation", "loss_relaxation_gap_MW",
            "loss_domain_max_used")
    out = {k: s[k] for k in keep if k in s}
    out["cost_source"] = "LP P_m trajectory (not simulated)"
    return out


def run_cases(workbook: str | os.PathLike, cases: str = "0", out: str | os.PathLike | None = None,
              solver: str | None = None, method: str | None = None, tee: bool = False,
              simulate: bool = True, progress=None, case: Case | None = None) -> dict[str, Any]:
    """Run the case studies named by ``cases`` and return (and, with ``out``, write) the summary.

    Each case is simulated (cost_usd from the simulated P_m); with ``simulate=False`` only Case 0's
    LP is solved and cost_usd is the quadratic cost of its P_m trajectory.  A ``case`` already
    read from ``workbook`` is used as it is; ``progress`` hears of each stage.
    """
    from .errors import Issue, WorkbookError

    try:
        keys = _case_keys(cases)
    except ValueError as exc:
        raise WorkbookError([Issue(None, None, str(exc))]) from None
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    case = case if case is not None else read_case(workbook)
    timings["read_validate"] = time.perf_counter() - t0
    summary: dict[str, Any] = {"workbook": str(workbook), "mgdispatch": __version__, "cases": {},
                               "case_info": case.summary(), "timings_s": timings}
    results0 = None
    studies = {}
    if not simulate:
        if keys != ["0"]:
            raise WorkbookError([Issue(None, None, "--no-simulate runs Case 0's LP only; use --case 0")])
        d = solve_opf(case, solver=solver, method=method, tee=tee, progress=progress)
        summary["cases"]["0"] = lp_only_summary(d)
        timings.update(case0_build=d.timings_s["build"], case0_solve=d.timings_s["solve"])
        results0 = d.results
    else:
        from .cases import run_case_studies

        studies = run_case_studies(case, keys, solver=solver, method=method, timings=timings, tee=tee,
                                   progress=progress)
        summary["cases"] = studies["cases"]
        summary.update({k: v for k, v in studies.items() if not k.startswith("_") and k != "cases"})
        if "0" in studies["_results"]:
            results0 = studies["_results"]["0"].dispatch.results
    if out:
        out = Path(out)
        t0 = time.perf_counter()
        extra = trajectory_sheets(studies.get("_results", {}))
        if results0 is not None or extra:
            from .results import Results

            base = results0 if results0 is not None else studies["_results"][keys[0]].dispatch.results
            base.to_excel(out / "results.xlsx", extra=extra)
        timings["write"] = time.perf_counter() - t0
        write_json_atomic(out / "summary.json", summary)
    summary["_results"] = studies.get("_results", {})
    return summary


def trajectory_sheets(results: dict) -> dict:
    """``sim_case<k>``: each case's simulated trajectories on the fast grid (t x gen columns)."""
    import pandas as pd

    sheets = {}
    for k, r in results.items():
        g = r.grid
        cols = {}
        for name in ("f_hz", "P_m", "P_e", "P_r"):
            arr = getattr(g, name)
            for j, gen in enumerate(g.gen_ids):
                cols[f"{name}[{gen}]"] = arr[:, j]
        sheets[f"sim_case{k}"] = pd.DataFrame(cols, index=pd.Index(g.t, name="t"))
    return sheets
