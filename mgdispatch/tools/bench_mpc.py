"""``mgdispatch bench --suite mpc``: the receding-horizon loop on the bundled 10-minute example
(data_xlsx/shipboard18_mpc.xlsx, or another mpc workbook), once per engine: the real-time factor of
the whole loop (the controller, both baselines and the three plants) and the distribution of the
controller's per-interval solve times against the 2.5 s budget (docs/performance.md)."""
from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

BEGIN = "<!-- mpc bench: begin (mgdispatch bench --suite mpc --write-doc docs/performance.md) -->"
END = "<!-- mpc bench: end -->"
ENGINES = ("clarabel", "highs")


def run(workbook, engines=ENGINES, duration: float | None = None, report=None) -> dict[str, Any]:
    """One run of the loop per engine (no report), its summary's numbers and the stages' medians."""
    import logging

    import numpy as np

    from ..studies.mpc_output import read_intervals
    from ..studies.mpc_run import run_mpc
    from .bench import _peak_mib, environment

    logging.getLogger("mgdispatch").setLevel(logging.ERROR)
    out: dict[str, Any] = {"workbook": str(workbook), "environment": environment(), "engines": {}}
    for engine in engines:
        if report:
            report(f"mpc bench: {Path(workbook).name}, engine {engine}")
        with tempfile.TemporaryDirectory(prefix="mgbench-mpc-") as tmp:
            t0 = time.perf_counter()
            r = run_mpc(workbook, Path(tmp) / "run", duration=duration, engine=engine,
                        progress=(lambda info: report(f"  t = {info['t_s']:.0f} s, real-time factor "
                                                      f"{info['real_time_factor']:.2f}x")) if report else None)
            wall = time.perf_counter() - t0
            s = r.summary()
            iv = read_intervals(Path(tmp) / "run")
        mpc = iv[iv["strategy"] == "mpc"]
        later = mpc["solve_s"].to_numpy(float)[1:]  # decision 0 is the steady LP, solved before the run starts
        out["engines"][engine] = {
            "simulated_s": s["simulated_s"], "wall_s": wall, "real_time_factor": s["simulated_s"] / wall,
            "solve_s": s["strategies"]["mpc"]["solve_s"],
            "solve_after_first_s": {"median": float(np.median(later[1:])) if len(later) > 1 else None,
                                    "first_measured": float(later[0]) if len(later) else None},
            "baseline_solve_median_s": (s["strategies"].get("opf_primary", {}).get("solve_s", {}).get("median")),
            "costs_usd": {k: v["cost_usd"] for k, v in s["strategies"].items()},
            "nadirs_hz": {k: v["nadir_hz"] for k, v in s["strategies"].items()},
            "outside_band_s": {k: v["time_outside_band_s"] for k, v in s["strategies"].items()},
            "failed_solves": s["strategies"]["mpc"]["failed_solves"], "peak_rss_mib": _peak_mib(),
        }
    return out


def render_markdown(out: dict[str, Any]) -> str:
    env = out["environment"]
    lines = [f"Measured by `mgdispatch bench {Path(out['workbook']).name} --suite mpc` (Python {env['python']}, "
             f"{env['cpus']} cores, load average {env['load_average'][0]}); one run per engine, the whole loop: the "
             "controller, both baselines and three plants.", "",
             "| engine | simulated [s] | wall [s] | real-time factor | controller solve median / p95 / max [s] | "
             "first measured re-solve [s] | intervals over the 2.5 s budget | baselines' OPF solve median [s] | "
             "failed | peak MiB |", "|---|---|---|---|---|---|---|---|---|---|"]
    for e, n in out["engines"].items():
        s = n["solve_s"]
        lines.append(f"| {e} | {n['simulated_s']:g} | {n['wall_s']:.0f} | {n['real_time_factor']:.2f} | "
                     f"{s['median']:.3f} / {s['p95']:.3f} / {s['max']:.3f} | "
                     f"{n['solve_after_first_s']['first_measured']:.2f} | {s['over_budget']} of {s['n']} | "
                     f"{n['baseline_solve_median_s'] or float('nan'):.3f} | {n['failed_solves']} | "
                     f"{n['peak_rss_mib']:.0f} |")
    lines.append("")
    first = next(iter(out["engines"].values()))
    lines.append("Whole-run results (the first engine's run): " + "; ".join(
        f"{k} ${first['costs_usd'][k]:.3f}, lowest nadir {first['nadirs_hz'][k]:.3f} Hz, "
        f"{first['outside_band_s'][k]:.2f} s outside the band" for k in first["costs_usd"]) + ".")
    lines.append("")
    return "\n".join(lines)
