"""The sweep of the frequency-deviation penalty kappa behind the choice kappa = 20 (docs/validation.md).

``python -m mgdispatch.studies.paper.kappa_sweep [WORKBOOK] [KAPPA ...]`` prints one row per kappa.
"""
from __future__ import annotations

import sys

from ...data.case import Case
from .cases import case0

#: The values of docs/validation.md's table.
KAPPAS = (5.0, 10.0, 20.0, 50.0, 100.0, 1000.0)


def kappa_sweep(case: Case, kappas=KAPPAS) -> list[dict]:
    """Case 0's simulated cost, nadir and final deviation for several kappa (docs/validation.md).

    The loss penalty follows the workbook (blank: the case's lowest marginal cost, raised where a
    solution is inexact); docs/validation.md's table was measured with loss_penalty = kappa, the
    blank cell's meaning before issue 17."""
    rows = []
    for k in kappas:
        work = case.copy()
        work.settings["kappa"] = float(k)
        r = case0(work)
        rows.append(dict(kappa=k, cost_usd=r.cost_usd, cost_lp_usd=r.dispatch.summary.cost_usd,
                         nadir_hz=float(r.metrics["nadir_hz"].min()),
                         df_T_mhz=float(r.metrics["df_T_mhz"].abs().max()),
                         loss_gap_kW=1e3 * r.dispatch.report.loss_gap_MW,
                         solve_s=r.dispatch.report.timings_s["solve"]))
    return rows


def main(argv: list[str]) -> int:  # pragma: no cover - a documented script around kappa_sweep
    from ...data.validate import read_case

    workbook = argv[0] if argv else "data_xlsx/shipboard18.xlsx"
    kappas = tuple(float(k) for k in argv[1:]) or KAPPAS
    print("kappa  cost_usd  cost_lp_usd  nadir_hz  |df_T| mHz  loss gap kW  solve s")
    for r in kappa_sweep(read_case(workbook), kappas):
        print(f"{r['kappa']:g}  {r['cost_usd']:.4f}  {r['cost_lp_usd']:.4f}  {r['nadir_hz']:.3f}  "
              f"{r['df_T_mhz']:.2f}  {r['loss_gap_kW']:.3g}  {r['solve_s']:.1f}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv[1:]))
