"""Calibration of a reconstructed case against published costs: the workbook's ``references`` rows.

Two scalars, one at a time, each by a bracketed root search on a simulated cost:

1. ``load_scale`` so that the simulated Case 2 cost equals the ``case2_cost_usd`` reference
   (the shipboard workbook: $1.249, paper Sec. IV-B; within 0.1 %);
2. ``agc_K_I`` (the AGC integral gain; the participation rule is the workbook's agc sheet)
   so that the simulated Case 1 cost equals the ``case1_cost_usd`` reference ($1.435; within 0.5 %).

A workbook without these two rows is refused (a :class:`~mgdispatch.errors.WorkbookError`
naming them): there is nothing to fit to.  Case 0 is not fitted: with these two values fixed it
is a prediction.  The result is written into the workbook's own cells (nothing else in the file
changes) with provenance ``calibrated: <target> (<the reference's source>)``.
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

from scipy.optimize import brentq

from ...data.case import Case, Reference
from ...data.xlsx_write import as_text, write_xlsx
from ...errors import Issue, MgdispatchError, WorkbookError
from ...opf.solve import solve_opf
from .cases import case1, case2

log = logging.getLogger(__name__)

#: setting -> (the case whose simulated cost it is fitted to, the references row holding the target).
TARGETS = {"load_scale": ("2", "case2_cost_usd"), "agc_K_I": ("1", "case1_cost_usd")}


@dataclass
class Calibrated:
    setting: str
    value: float
    target_usd: float
    achieved_usd: float
    evaluations: int
    target_source: str = ""

    @property
    def rel_error(self) -> float:
        return (self.achieved_usd - self.target_usd) / self.target_usd

    @property
    def source(self) -> str:
        case = TARGETS[self.setting][0]
        return (f"calibrated: simulated Case {case} cost = ${self.target_usd:.10g} ({self.target_source}); "
                f"achieved ${self.achieved_usd:.5f}")


def targets(case: Case, settings=tuple(TARGETS)) -> dict[str, Reference]:
    """setting -> the workbook's reference it is fitted to; a WorkbookError naming every missing
    (or unusable) ``references`` row."""
    found, problems = {}, []
    for setting in settings:
        k, quantity = TARGETS[setting]
        ref = case.reference(quantity)
        if ref is None:
            problems.append(f"no row `{quantity}` (the published Case {k} cost that {setting} is fitted to)")
        elif not ref.value > 0:
            problems.append(f"`{quantity}` is {ref.value:g}: a cost to fit {setting} to must be positive")
        else:
            found[setting] = ref
    if problems:
        raise WorkbookError([Issue("references", None, "mgdispatch calibrate needs the published costs to fit to: "
                                   + "; ".join(problems) + " (add each as a row: quantity, value [$], source)")],
                            case.source)
    return found


def _root(f, lo: float, hi: float, what: str, grow: float = 2.0, tries: int = 6) -> float:
    flo, fhi = f(lo), f(hi)
    for _ in range(tries):
        if flo * fhi <= 0:
            break
        if abs(flo) < abs(fhi):
            lo /= grow
            flo = f(lo)
        else:
            hi *= grow
            fhi = f(hi)
    else:
        raise MgdispatchError(f"cannot calibrate {what}: the target is not bracketed between {lo:g} and {hi:g}")
    return brentq(f, lo, hi, xtol=1e-7, rtol=1e-9)


def calibrate_load_scale(case: Case, target: Reference | None = None) -> Calibrated:
    """``load_scale`` such that the simulated Case 2 cost is ``target`` (default: the workbook's
    ``case2_cost_usd`` reference)."""
    ref = target if target is not None else targets(case, ("load_scale",))["load_scale"]
    target = ref.value
    work = case.copy()
    n = {"evals": 0}

    def gap(scale: float) -> float:
        work.settings["load_scale"] = scale
        n["evals"] += 1
        cost = case2(work).cost_usd
        log.info("load_scale %.6f -> Case 2 $%.5f", scale, cost)
        return cost - target

    scale = _root(gap, 0.8 * case.settings["load_scale"], 1.25 * case.settings["load_scale"], "load_scale")
    work.settings["load_scale"] = scale
    return Calibrated("load_scale", scale, target, case2(work).cost_usd, n["evals"], ref.source)


def calibrate_agc_gain(case: Case, target: Reference | None = None) -> Calibrated:
    """``agc_K_I`` such that the simulated Case 1 cost is ``target`` (default: the workbook's
    ``case1_cost_usd`` reference; participation from the agc sheet)."""
    ref = target if target is not None else targets(case, ("agc_K_I",))["agc_K_I"]
    target = ref.value
    work = case.copy()
    opf = solve_opf(work, dynamics=False)
    n = {"evals": 0}

    def gap(k: float) -> float:
        work.settings["agc_K_I"] = k
        n["evals"] += 1
        cost = case1(work, opf=opf).cost_usd
        log.info("agc_K_I %.6f -> Case 1 $%.5f", k, cost)
        return cost - target

    k = _root(gap, 0.2, 3.0, "agc_K_I")
    work.settings["agc_K_I"] = k
    return Calibrated("agc_K_I", k, target, case1(work, opf=opf).cost_usd, n["evals"], ref.source)


def calibrate(case: Case) -> list[Calibrated]:
    """Both scalars, load level first (Case 1's AGC acts on the calibrated load); both targets are
    checked before anything is simulated."""
    refs = targets(case)
    load = calibrate_load_scale(case, refs["load_scale"])
    work = case.copy()
    work.settings["load_scale"] = load.value
    agc = calibrate_agc_gain(work, refs["agc_K_I"])
    return [load, agc]


def write_settings(src: str | os.PathLike, values: dict[str, float | str], sources: dict[str, str],
                   out: str | os.PathLike) -> Path:
    """Copy ``src`` to ``out`` changing only the named settings' value cells and their provenance rows
    (appended when missing).  ``out`` may equal ``src`` (replaced atomically).  The cells written
    here hold text as text (:func:`~mgdispatch.data.xlsx_write.as_text`); every other cell,
    formulas included, stays as the user made it."""
    import openpyxl

    src, out = Path(src), Path(out)
    wb = openpyxl.load_workbook(src)
    ws = wb["system"]
    head = [c.value for c in ws[1]]
    jn, jv = head.index("name") + 1, head.index("value") + 1
    rows = {ws.cell(r, jn).value: r for r in range(2, ws.max_row + 1)}
    written = []  # the cells this function writes (and only these are made text)
    for name, value in values.items():
        if name not in rows:
            ws.append([name, value])
            written += [ws.cell(ws.max_row, 1), ws.cell(ws.max_row, 2)]
        else:
            cell = ws.cell(rows[name], jv)
            cell.value = value if isinstance(value, str) else float(value)
            written.append(cell)
    if "provenance" not in wb.sheetnames:
        p = wb.create_sheet("provenance")
        p.append(["sheet", "key", "column", "source"])
        written += list(p[1])
    p = wb["provenance"]
    ph = [c.value for c in p[1]]
    js, jk, jc, jsrc = (ph.index(h) + 1 for h in ("sheet", "key", "column", "source"))
    for name, source in sources.items():
        hit = [r for r in range(2, p.max_row + 1)
               if p.cell(r, js).value == "system" and p.cell(r, jk).value == name]
        if hit:
            for r in hit:
                p.cell(r, jsrc).value = source
                written.append(p.cell(r, jsrc))
        else:
            rec = [None] * len(ph)
            rec[js - 1], rec[jk - 1], rec[jc - 1], rec[jsrc - 1] = "system", name, "value", source
            p.append(rec)
            written += [p.cell(p.max_row, j) for j in (js, jk, jc, jsrc)]
    for cell in written:
        as_text(cell)
    return write_xlsx(out, wb, suffix=".xlsx")
