"""``mgdispatch bench --suite mpc``: the receding-horizon loop on the bundled 10-minute example
(data_xlsx/shipboard18_mpc.xlsx, or another mpc workbook): the real-time factor of the whole loop (the
controller, both baselines and the three plants) and the distribution of the controller's per-interval
solve times against the set-point interval, the real-time budget (docs/performance.md)."""
from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from ..stages import quiet_log

BEGIN = "<!-- mpc bench: begin (mgdispatch bench --suite mpc --write-doc docs/performance.md) -->"
END = "<!-- mpc bench: end -->"


@quiet_log()
def run(workbook, duration: float | None = None, report=None) -> dict[str, Any]:
    """One run of the loop (no report): the summary's numbers and the solve-time distribution."""
    import numpy as np

    from ..studies.mpc.output import read_intervals
    from ..studies.mpc.run import run_mpc
    from .bench import peak_mib, environment

    if report:
        report(f"mpc bench: {Path(workbook).name}")
    with tempfile.TemporaryDirectory(prefix="mgbench-mpc-") as tmp:
        t0 = time.perf_counter()
        r = run_mpc(workbook, Path(tmp) / "run", duration=duration,
                    progress=(lambda info: report(f"  t = {info['t_s']:.0f} s, real-time factor "
                                                  f"{info['real_time_factor']:.2f}x")) if report else None)
        wall = time.perf_counter() - t0
        s = r.summary()
        iv = read_intervals(Path(tmp) / "run")
    mpc = iv[iv["strategy"] == "mpc"]
    measured = mpc["solve_s"].to_numpy(float)[1:]  # decision 0 is the steady LP, solved before the run starts
    q = (lambda p: float(np.quantile(measured, p))) if len(measured) else (lambda p: float("nan"))
    return {
        "workbook": str(workbook), "environment": environment(), "simulated_s": s.simulated_s, "wall_s": wall,
        "real_time_factor": s.simulated_s / wall, "budget_s": s.real_time.budget_s,
        "solve_s": s.strategies["mpc"].solve_s.to_json(), "first_solve_s": float(mpc["solve_s"].iloc[0]),
        "measured_quantiles_s": {"p05": q(0.05), "p25": q(0.25), "p50": q(0.5), "p75": q(0.75), "p99": q(0.99)},
        "baseline_solve_median_s": s.strategies["opf_primary"].solve_s.median if "opf_primary" in s.strategies
        else None,
        "strategies": {k: {"cost_usd": v.cost_usd, "nadir_hz": v.nadir_hz, "peak_hz": v.peak_hz,
                           "time_outside_band_s": v.time_outside_band_s} for k, v in s.strategies.items()},
        "f_band_mhz": s.settings.f_band_mhz, "failed_solves": s.strategies["mpc"].failed_solves,
        "peak_rss_mib": peak_mib(),
    }


def render_markdown(out: dict[str, Any]) -> str:
    env, s, q = out["environment"], out["solve_s"], out["measured_quantiles_s"]
    lines = [f"Measured by `mgdispatch bench {Path(out['workbook']).name} --suite mpc` (Python {env['python']}, "
             f"{env['cpus']} cores, load average {env['load_average'][0]}); one run, the whole loop: the controller, "
             "both baselines, three plants and the datasets.", "",
             "| simulated [s] | wall [s] | real-time factor | peak MiB |", "|---|---|---|---|",
             f"| {out['simulated_s']:g} | {out['wall_s']:.0f} | {out['real_time_factor']:.2f} | "
             f"{out['peak_rss_mib']:.0f} |", "",
             f"The controller's solve per interval against the {out['budget_s']:g} s budget "
             f"({s['n']} solves; the first, {out['first_solve_s']:.2f} s, is the steady LP before the run starts):", "",
             "| median | p95 | max | over budget | measured-state solves p05 / p25 / p50 / p75 / p99 | baselines' OPF "
             "(median) | failed |", "|---|---|---|---|---|---|---|",
             f"| {s['median']:.3f} | {s['p95']:.3f} | {s['max']:.3f} | {s['over_budget']} of {s['n']} | "
             f"{q['p05']:.3f} / {q['p25']:.3f} / {q['p50']:.3f} / {q['p75']:.3f} / {q['p99']:.3f} | "
             f"{out['baseline_solve_median_s'] or float('nan'):.3f} | {out['failed_solves']} |", ""]
    lines.append("Whole run: " + "; ".join(
        f"{k} ${v['cost_usd']:.4f}, nadir {v['nadir_hz']:.4f} Hz, highest {v['peak_hz']:.4f} Hz, "
        f"{v['time_outside_band_s']:.2f} s outside +-{out['f_band_mhz']:g} mHz" for k, v in out["strategies"].items())
        + ".")
    lines.append("")
    return "\n".join(lines)
