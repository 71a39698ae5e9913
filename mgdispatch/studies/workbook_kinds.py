"""``mgdispatch validate`` and ``mgdispatch info`` on any workbook the product reads: its kinds told
from its sheets (:data:`mgdispatch.data.schema.WORKBOOK_KINDS`), each checked by the very function the
command that runs it calls before it runs (:data:`CHECKS`), the case it names included.

A kind's check returns the case, the warnings the command would print and what ``info`` shows of the
kind beyond the case; it raises :class:`~mgdispatch.errors.WorkbookError` as the command does.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Callable

from ..data.case import Case
from ..data.parse import did_you_mean
from ..data.schema import SCHEMA_SHEET, SHEETS, SIDE_SHEETS, WorkbookKind, kinds_of, no_kind
from ..data.validate import read_case
from ..data.xlsx import sheet_names
from ..errors import Issue, WorkbookError
from ..limits import Limits
from .mpc.run import check_mpc
from .sweep.definition import check_study

#: What a kind's check gives: the case, the warnings, the kind's block of ``info``.
KindCheck = Callable[[str, Limits], tuple[Case, list[Issue], dict[str, Any]]]


def _case(path: str, limits: Limits) -> tuple[Case, list[Issue], dict[str, Any]]:
    case = read_case(path, limits=limits)  # mgdispatch run, report, export, calibrate
    return case, list(case.warnings), {}


def _study(path: str, limits: Limits) -> tuple[Case, list[Issue], dict[str, Any]]:
    defn = check_study(path, limits=limits)  # mgdispatch sweep (--check)
    invalid = [s for s in defn.scenarios if s.invalid]
    notes = [Issue("sweep", None, f"scenario {s.id} {s.values} is invalid ({s.invalid}): the sweep records it "
                                  "invalid and runs the others", "warning") for s in invalid]
    info = {"case_workbook": os.path.basename(defn.book.case_path), "studies": list(defn.studies),
            "scenarios": len(defn.scenarios), "invalid": len(invalid),
            "axes": [f"{a.name}: {a.target}, {len(a.values)} {'samples' if a.distribution else 'values'}"
                     for a in defn.axes]}
    return defn.case, defn.warnings + _in_file(defn.case.warnings, path, defn.book.case_path) + notes, info


def _mpc(path: str, limits: Limits) -> tuple[Case, list[Issue], dict[str, Any]]:
    try:
        book, case, run = check_mpc(path, limits=limits)  # mgdispatch mpc
    except ValueError as exc:  # what mgdispatch mpc reports as "error: ..." (exit 1)
        raise WorkbookError([Issue("mpc", None, str(exc))], path=path) from None
    s = book.settings
    info = {"window_s": run.s.window, "duration_s": run.s.duration, "setpoint_intervals": run.n_intervals,
            "profile": book.truth.source, "forecast": s["forecast"], "f_band_mHz": s["f_band"],
            "baselines": s["baselines"]}
    return case, list(book.issues) + list(case.warnings), info


def _commit(path: str, limits: Limits) -> tuple[Case, list[Issue], dict[str, Any]]:
    from ..data.commit_input import read_commitment

    book, case = read_commitment(path, limits=limits)  # mgdispatch commit
    p = book.periods
    info = {"periods": len(p), "hours": float(p["duration_h"].sum()), "load_scale": f"{p['load_scale'].min():g} to "
            f"{p['load_scale'].max():g}", "method": book.settings["method"], "trips": book.settings["trips"]}
    return case, list(book.issues) + list(case.warnings), info


#: The check of each kind, by WorkbookKind.name: the function its command calls before it runs.
CHECKS: dict[str, KindCheck] = {"case": _case, "study": _study, "mpc": _mpc, "commitment": _commit}


@dataclass
class Checked:
    """A workbook checked as the commands that run it check it: its kinds, its case, every warning
    (each once), and per kind other than case what ``info`` shows of it."""

    path: str
    kinds: list[WorkbookKind]
    case: Case
    warnings: list[Issue] = field(default_factory=list)
    blocks: dict[str, dict[str, Any]] = field(default_factory=dict)


def _in_file(issues: list[Issue], path: str, other: str | None) -> list[Issue]:
    """Issues of another workbook (the case workbook a study names) located as Excel cites a cell of
    another workbook: ``[shipboard18.xlsx]generators!H2``."""
    if not other or os.path.abspath(other) == os.path.abspath(path):
        return issues
    name = os.path.basename(other)
    return [Issue(f"[{name}]{i.sheet or ''}", i.cell, i.message, i.severity) for i in issues]


def _unique(issues: list[Issue]) -> list[Issue]:
    """Each issue once, in order (a case checked by two kinds reports its warnings once)."""
    return list(dict.fromkeys(issues))


def check_workbook(path: str | os.PathLike, limits: Limits | None = None) -> Checked:
    """Tell the kinds of the workbook ``path`` and check it as each kind's command does; WorkbookError
    listing every problem (of a workbook of no kind: the sheets that would make it one)."""
    path = str(path)
    limits = limits or Limits.current()
    names = sheet_names(path, limits)
    kinds = kinds_of(names)
    if not kinds:
        known = [*SHEETS, *SIDE_SHEETS]
        hints = "".join(did_you_mean(n, known) for n in names if n != SCHEMA_SHEET)
        raise WorkbookError([Issue(None, None, no_kind([n for n in names if n != SCHEMA_SHEET]) + hints)], path=path)
    issues: list[Issue] = []
    blocks: dict[str, dict[str, Any]] = {}
    case = None
    for kind in kinds:
        try:
            case, warnings, block = CHECKS[kind.name](path, limits)
        except WorkbookError as exc:
            issues += _in_file(exc.issues, path, exc.path)
            continue
        issues += warnings
        if kind.name != "case":
            blocks[kind.name] = block
    issues = _unique(issues)
    if case is None or any(i.severity == "error" for i in issues):
        raise WorkbookError(issues, path=path)
    return Checked(path, kinds, case, issues, blocks)
