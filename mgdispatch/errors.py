"""The project's exception types and the CLI exit codes they map to.

Every failure a user can cause (a bad workbook, an infeasible case, a missing
solver) ends in one of these, never in an unexplained traceback.
"""
from __future__ import annotations

from dataclasses import dataclass

#: Exit codes of the ``mgdispatch`` command (documented in README.md).
EXIT_OK = 0
EXIT_BAD_INPUT = 1
EXIT_SOLVER_FAILURE = 2
EXIT_MISSING_BACKEND = 3
EXIT_SCENARIOS_FAILED = 4  # mgdispatch sweep: it ran, and some (scenario, study) rows failed or were invalid


def listed(items, n: int = 10, sep: str = ", ") -> str:
    """The first ``n`` of ``items`` joined by ``sep`` (each as str), with " and k more" where there are more:
    the one way a message names many buses, units or rows."""
    items = list(items)
    shown = sep.join(str(v) for v in items[:n])
    return shown + (f" and {len(items) - n} more" if len(items) > n else "")


class MgdispatchError(Exception):
    """Base class of every error mgdispatch raises on purpose."""

    exit_code = EXIT_BAD_INPUT


@dataclass(frozen=True)
class Issue:
    """One problem found in a workbook.

    ``sheet`` and ``cell`` locate it the way Excel does (``lines!D7``); ``cell``
    may be a row reference (``lines!7:7``) or ``None`` for a sheet-wide problem.
    """

    sheet: str | None
    cell: str | None
    message: str
    severity: str = "error"  # "error" or "warning"

    @property
    def where(self) -> str:
        if self.sheet and self.cell:
            return f"{self.sheet}!{self.cell}"
        return self.sheet or "workbook"

    def __str__(self) -> str:
        tag = "" if self.severity == "error" else "warning: "
        return f"{self.where}: {tag}{self.message}"


class WorkbookError(MgdispatchError):
    """A workbook that cannot be used; carries every problem found, not just the first."""

    exit_code = EXIT_BAD_INPUT

    def __init__(self, issues: list[Issue], path: str | None = None):
        self.issues = list(issues)
        self.path = path
        errors = [i for i in self.issues if i.severity == "error"]
        head = f"{path}: " if path else ""
        lines = [f"{head}{len(errors)} problem(s) found"] + [str(i) for i in self.issues]
        super().__init__("\n".join(lines))

    @property
    def errors(self) -> list[Issue]:
        return [i for i in self.issues if i.severity == "error"]


class OutputError(MgdispatchError):
    """An output file or folder cannot be written where asked (a file in the way, no permission...)."""

    exit_code = EXIT_BAD_INPUT


class SolverOptionError(MgdispatchError, ValueError):
    """A native solver option that is not allowed (unknown, names a file) or has an invalid value
    (mgdispatch.data.solver_options).  Bad input; also a ``ValueError``."""

    exit_code = EXIT_BAD_INPUT


class SolveError(MgdispatchError):
    """The solver ran but did not return an optimal solution (infeasible, unbounded, time limit...)."""

    exit_code = EXIT_SOLVER_FAILURE

    def __init__(self, message: str, status=None):
        self.status = status
        super().__init__(message)


class BackendUnavailable(MgdispatchError):
    """The requested solver (or simulator) is not installed or not usable here."""

    exit_code = EXIT_MISSING_BACKEND


class SimulationError(MgdispatchError, RuntimeError):
    """A power flow or the network solve inside the simulation failed (e.g. voltage collapse).

    A ``RuntimeError`` and one of the project's errors (CLI exit code: solver failure)."""

    exit_code = EXIT_SOLVER_FAILURE
