"""``mgdispatch report``: the paper's case studies as a self-contained report folder.

:func:`make_report` runs the case studies through :func:`mgdispatch.studies.run.run_cases`
(the same pipeline and the same case selection as ``mgdispatch run``: all three by default,
``cases="opf"`` for the standard OPF alone, or ``cases="security"`` for the three and the
frequency-security study) and writes, into ``reports/<workbook stem>/`` by default::

    report.html    self-contained: tables, figures as base64 PNG, inline CSS, no scripts
    report.md      the same tables, figures linked from figures/
    summary.json   exactly the contract of ``mgdispatch run`` (see mgdispatch/studies/run.py)
    results.xlsx   report_* tables, input_* (the workbook echoed), res_* (Case 0 LP), sim_case<k>,
                   with ``cases="security"`` sec_traces and sec_system (every scenario's trajectories,
                   the LP's beside the simulation's: mgdispatch.studies.security.traces)
    security_traces.parquet, security_system.parquet
                   the same two tables (``cases="security"`` only)
    figures/       fig2a-c (frequency per case), fig3 (Case 0 P_m and P_r), fig4 (comparison),
                   fig5 (frequency per contingency, ``cases="security"`` only); not written for
                   the standard OPF alone (a steady case: no trajectories to draw)

A case's numbers are compared with published values only where the workbook's ``references``
sheet names them (:meth:`mgdispatch.data.case.Case.reference`).

Writing is atomic at the folder level (:mod:`mgdispatch._fs`): everything is assembled in a
hidden temporary folder next to the target (same filesystem), then the old report is renamed
aside, the new one renamed in, and the old one deleted.  A failure before the swap removes the
temporary folder and leaves the previous report as it was; the input workbook is only ever read.
"""
from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from .._fs import make_staging, ordinary_permissions, swap_in, why_unwritable
from ..data.case import Case
from ..data.diff import cases_read_the_same
from ..data.validate import read_case
from ..errors import OutputError
from ..stages import Progress, Stages
from ..studies.run import RunSummary, compare_references, run_cases, write_run
from ..studies.security.traces import PARQUET
from .figures import build_figures, figure_png
from .render import Page, intro_text, run_sections, tag_cell, write_page
from .tables import Table, build_tables, input_sheets

#: The entries a report folder holds; an existing folder with anything else is never replaced.
REPORT_ENTRIES = frozenset({"report.html", "report.md", "summary.json", "results.xlsx", "figures",
                            *PARQUET.values()})


class ReportError(OutputError):
    """The report cannot be written where asked (unwritable, not a report folder...): exit 1."""


def default_out(workbook: str | os.PathLike) -> Path:
    """``reports/<workbook stem>`` (relative to the working directory)."""
    return Path("reports") / Path(workbook).stem


def check_target(target: Path, workbook: Path, entries: frozenset[str] = REPORT_ENTRIES) -> None:
    """Refuse targets the swap would damage: a file, a folder with entries not of ``entries``, the
    workbook's folder."""
    if target.is_symlink() or (target.exists() and not target.is_dir()):
        raise ReportError(f"{target} exists and is not a folder; choose another --out")
    if target.exists() and target.resolve() in workbook.resolve().parents:
        raise ReportError(f"{target} holds the input workbook {workbook}; choose another --out")
    if target.is_dir():
        foreign = sorted(set(os.listdir(target)) - entries)
        if foreign:
            shown = ", ".join(foreign[:5]) + (" ..." if len(foreign) > 5 else "")
            raise ReportError(f"{target} exists and holds files that are not part of a report ({shown}); "
                              "it is replaced as a whole, so choose another --out or remove them")


@dataclass
class Report:
    """What :func:`make_report` wrote: the folder, its files, the case read, the run's summary (``to_json()`` is
    summary.json, ``results`` the case results), the tables, and the stage times (s)."""

    out: Path
    files: list[Path]
    case: Case
    summary: RunSummary
    tables: dict[str, Table] = field(repr=False)
    timings_s: dict[str, float] = field(default_factory=dict)
    reused: bool = False  # the studies' results are those of the report it followed (make_report's reuse)

    @property
    def results(self):
        return self.summary.results


def write_files(folder: Path, case: Case, workbook: Path, summary: RunSummary, pngs: dict[str, bytes],
                options: dict, timings: dict) -> tuple[dict[str, Table], list[Path]]:
    """Write every file of the report into ``folder`` (the staging folder); return the tables
    and the files written.  summary.json's ``timings_s["write"]`` is the results.xlsx time, as
    in ``mgdispatch run``."""
    files = []
    tables = build_tables(case, workbook, summary, options, timings)
    extra = {f"report_{k}": t.frame() for k, t in tables.items()}
    extra.update(input_sheets(case))
    files += write_run(summary, folder, extra=extra)
    sec = summary.security
    intro = intro_text(case, workbook, list(summary.cases), None if sec is None else len(sec.contingencies))
    page = Page(f"mgdispatch report: {workbook.stem}", intro, tuple(run_sections(tables, list(pngs))),
                "mgdispatch report", ("report.md", "summary.json", "results.xlsx"), cell=tag_cell)
    files += write_page(folder, page, pngs, prefix="")  # none for a steady run: no empty figures/ folder either
    ordinary_permissions(files)
    return tables, files


def make_report(workbook: str | os.PathLike, out: str | os.PathLike | None = None, *, solver: str | None = None,
                method: str | None = None, tee: bool = False, progress: Progress | None = None,
                cases: str = "all", reuse: Report | None = None) -> Report:
    """Run the case studies ``cases`` (as ``mgdispatch run --case``: ``all`` = Cases 0, 1 and 2, a comma
    list of them, ``opf`` = the standard OPF alone, or ``security`` = Cases 0, 1, 2 and the
    frequency-security study) on ``workbook`` and write the report folder
    ``out`` (default ``reports/<workbook stem>``), replacing a previous report there atomically.
    ``reuse``: a report of the same options this one follows (``report --watch``): where the workbook
    differs from its case only in what no study reads (:func:`mgdispatch.data.diff.cases_read_the_same`:
    provenance, references, notes), its results are taken again, not solved and simulated again."""
    stages = Stages(progress)
    workbook = Path(workbook)
    target = Path(out) if out is not None else default_out(workbook)
    if target.name in ("", ".."):  # "." or "..": name the folder, so the staging folder lands beside it
        target = target.resolve()
    t_start = time.perf_counter()
    check_target(target, workbook)
    new_parent = not target.parent.exists()
    try:  # before the long run: an unwritable target fails at once
        tmp = make_staging(target)
    except OSError as exc:
        raise ReportError(f"cannot write the report to {target}: {why_unwritable(target.parent, exc)}") from None
    try:
        case = read_case(workbook, stages=stages)
        reused = reuse is not None and cases_read_the_same(reuse.case, case)
        if reused:  # the same studies of the same data: only the report's text and references move
            summary = reuse.summary
            summary.references = compare_references(case, summary)
        else:
            summary = run_cases(workbook, cases=cases, solver=solver, method=method, tee=tee, stages=stages,
                                case=case)
        pngs: dict[str, bytes] = {}
        if summary.results:  # a steady run (the standard OPF alone) has nothing to plot
            what = "Fig. 2a-c, Fig. 3, case comparison" + (
                ", frequency per contingency" if summary.security is not None else "")
            with stages("plot", what) as st:
                pngs = {name: figure_png(fig) for name, fig in build_figures(case, summary).items()}
                st.detail = f"{len(pngs)} figures"
        options = {"solver": solver or f"{case.settings['solver']} (workbook)",
                   "method": method or f"{case.settings['solver_method']} (workbook)", "cases": str(cases),
                   "simulation": "built-in nonlinear simulator (mgdispatch.sim)" if summary.results
                   else "none (a steady case)"}
        replaced = target.exists()
        with stages("write", str(target)) as st:
            tables, files = write_files(tmp, case, workbook, summary, pngs, options, dict(stages.timings_s))
            check_target(target, workbook)  # again: the folder may have changed during the run
            swap_in(tmp, target)
            files = [target / f.relative_to(tmp) for f in files]
            st.detail = f"{len(files)} files" + (", previous report replaced" if replaced else "")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if new_parent:
            try:
                target.parent.rmdir()  # only if empty: leave no trace of a failed first report
            except OSError:
                pass
        raise
    stages.timings_s["total"] = time.perf_counter() - t_start
    return Report(target, files, case, summary, tables, stages.timings_s, reused)

