"""A scenario study's sheets (``study``, ``sweep``) read by cell, and the case workbook they vary.

:func:`read_study` reads a workbook holding a ``sweep`` sheet: either the case workbook itself (its
``study`` sheet's ``case_workbook`` blank) or a study workbook of its own naming the case workbook, a
file name in the same folder (no folders, no ``..``: a workbook from someone else never makes
mgdispatch read outside the folder the user pointed at).  Every cell problem of the study sheets is an
:class:`~mgdispatch.errors.Issue` at its cell; the case workbook goes through :func:`read_case` like
any other.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from ..errors import Issue, WorkbookError
from ..limits import Limits
from .case import Case, Locator
from .parse import parse_sheet
from .schema import STUDY, SWEEP
from .validate import read_case
from .xlsx import file_beside, load_bytes, read_raw


@dataclass
class StudyBook:
    """The study sheets as read: the ``study`` settings, the ``sweep`` table (indexed by ``axis``,
    in sheet order), where each cell sits, and the workbook files involved."""

    settings: dict[str, Any]
    sweep: pd.DataFrame
    locator: Locator
    path: str
    case_path: str
    issues: list[Issue] = field(default_factory=list)

    def cell(self, axis: str | None, column: str) -> str | None:
        """``sweep!F3``-style cell of an axis' column (``column`` only: the column letters)."""
        return self.locator.cell(SWEEP.name, axis, column)

    @property
    def name(self) -> str:
        """The study's name: the stem of its workbook."""
        return Path(self.path).stem


def read_study(path: str | os.PathLike, limits: Limits | None = None) -> tuple[StudyBook, Case]:
    """The study sheets of ``path`` and the validated case they vary.  The study sheets' cell issues
    are kept on the book (define_sweep reports them with its own); a WorkbookError here is a study
    that names no readable case, or the case workbook's own problems."""
    path = str(path)
    limits = limits or Limits.current()
    data = load_bytes(path, limits)
    raw = read_raw(data, name=path, limits=limits)
    if SWEEP.name not in raw.sheets:
        raise WorkbookError([Issue(None, None, f"no sheet {SWEEP.name!r}: a scenario study lists its axes there "
                                               "(docs/sweep.md; `mgdispatch template --study` writes an empty one)")],
                            path=path)
    loc, issues = Locator(), []
    settings = {c.name: c.default for c in STUDY.columns}
    if STUDY.name in raw.sheets:
        settings = parse_sheet(raw.sheets[STUDY.name], STUDY, loc, issues)
    sweep = parse_sheet(raw.sheets[SWEEP.name], SWEEP, loc, issues)
    if not len(sweep) and not any(i.sheet == SWEEP.name for i in issues):
        issues.append(Issue(SWEEP.name, None, "the sweep sheet has no axis rows"))
    name = str(settings.get("case_workbook") or "").strip()
    case_path = path
    if name:
        case_path, issue = file_beside(path, name, (".xlsx",), "an .xlsx workbook", STUDY.name, "case_workbook",
                                       loc.cell(STUDY.name, "case_workbook", "value"))
        if issue:
            issues.append(issue)
    elif "system" not in raw.sheets:
        issues.append(Issue(STUDY.name, loc.cell(STUDY.name, "case_workbook", "value"),
                            "case_workbook is blank but this workbook holds no case (no sheet 'system'): name the "
                            "case workbook beside it, or add the case's sheets"))
    if any(i.severity == "error" and i.sheet == STUDY.name and "case_workbook" in i.message for i in issues):
        raise WorkbookError(issues, path=path)  # no case to check the rows against; the cells' issues say the rest
    case = read_case(data, name=path, limits=limits) if case_path == path else read_case(case_path, limits=limits)
    return StudyBook(settings, sweep, loc, path, case_path, issues), case
