"""The input of a receding-horizon run (``mgdispatch mpc``): a case workbook with its ``mpc`` settings
sheet and the load profile the plant sees.

:func:`read_mpc` reads the case as :func:`~mgdispatch.data.validate.read_case` does (from the same
bytes), the optional ``mpc`` settings sheet by cell (schema defaults when the sheet is absent), and the
truth profile, by precedence: the file the user gives (``profile_path``, the CLI's ``--profile``), else
the sheet's ``profile_file`` (a bare ``.csv`` or ``.parquet`` file name beside the workbook: the rule of
:func:`~mgdispatch.data.xlsx.file_beside`, which a study's ``case_workbook`` follows too), else the
workbook's ``profile`` sheet, else the case's events sheet
(:func:`~mgdispatch.data.profiles.profile_from_events`).  Every problem of the settings, the case and
the profiles is collected and raised together in one :class:`~mgdispatch.errors.WorkbookError`.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import Issue, WorkbookError
from ..limits import Limits
from .case import Case, Locator
from .load_model import Profile
from .load_profile import SUFFIXES, profile_file, profile_sheet
from .profiles import profile_from_events
from .parse import side_settings
from .schema import MPC, PROFILE
from .validate import is_multiple, is_on_grid, read_case
from .xlsx import file_beside, load_bytes, read_raw

#: What a profile file named in the mpc sheet must be, in messages.
_PROFILE_FILE = "a .csv or .parquet file"
#: The noise forecast's settings: a value other than 0 with another forecast is a warning.
_NOISE_SETTINGS = ("forecast_sigma", "forecast_bias", "forecast_delay")


@dataclass
class MpcBook:
    """A receding-horizon run's input as read.  ``settings`` holds every ``mpc`` setting (schema defaults
    when the sheet is absent) with ``duration`` resolved (blank = the case's T)."""

    settings: dict[str, Any]  # the mpc settings sheet parsed
    truth: Profile  # what the plant sees
    forecast_profile: Profile | None  # forecast = "profile": the second profile; else None
    path: str
    issues: list[Issue] = field(default_factory=list)  # warnings (settings and profiles)
    locator: Locator = field(default_factory=Locator)  # where each mpc setting sits (cell(name))

    def cell(self, setting: str) -> str | None:
        """``B4``-style cell of an mpc setting in its sheet (None when the sheet does not give it)."""
        return self.locator.cell(MPC.name, setting, "value")


def read_mpc(path: str | os.PathLike, limits: Limits | None = None,
             profile_path: str | os.PathLike | None = None) -> tuple[MpcBook, Case]:
    """The mpc settings, the truth profile (and the forecast's second profile) of the workbook ``path``
    and its validated case; WorkbookError listing every problem found (settings, case, profiles)."""
    path = str(path)
    limits = limits or Limits.current()
    data = load_bytes(path, limits)
    raw = read_raw(data, name=path, limits=limits)
    loc, issues = Locator(), []
    settings = side_settings(raw, MPC, loc, issues)
    try:
        case = read_case(data, name=path, limits=limits)
    except WorkbookError as exc:
        raise WorkbookError(issues + exc.issues, path=path) from None
    cell = lambda k: loc.cell(MPC.name, k, "value")  # noqa: E731
    issues += check_settings(settings, case, loc)

    def from_file(p: str | os.PathLike) -> Profile | None:
        prof, found = profile_file(p, case, limits)
        issues.extend(found)
        return prof

    def beside(setting: str) -> str | None:
        p, issue = file_beside(path, settings[setting], SUFFIXES, _PROFILE_FILE, MPC.name, setting, cell(setting))
        if issue:
            issues.append(issue)
        return p

    name = settings.get("profile_file") or ""
    # a profile sheet with no rows (a template's header) is no profile: the events sheet still applies
    has_sheet = PROFILE.name in raw.sheets and any(any(v is not None and str(v).strip() != "" for v in row.values())
                                                   for _, row in raw.sheets[PROFILE.name].rows)
    truth: Profile | None = None
    if profile_path is not None:
        truth = from_file(profile_path)
        given = Path(profile_path).name
        if name:
            issues.append(Issue(MPC.name, cell("profile_file"), f"profile_file {name!r} is not read: the profile "
                                                                f"given ({given}) replaces it", "warning"))
        elif has_sheet:
            issues.append(Issue(PROFILE.name, None, f"the profile sheet is not read: the profile given ({given}) "
                                                    "replaces it", "warning"))
    elif name:
        found = beside("profile_file")
        truth = from_file(found) if found else None
        if has_sheet:
            issues.append(Issue(PROFILE.name, None, f"the profile sheet is not read: profile_file ({name}) names the "
                                                    "profile", "warning"))
    elif has_sheet:
        truth, found = profile_sheet(raw.sheets[PROFILE.name], case, limits)
        issues.extend(found)
    else:
        truth = profile_from_events(case)
    if truth is not None and truth.source != "events sheet" and len(case.events):
        issues.append(Issue("events", None, f"the events sheet's {len(case.events)} event(s) are not used: the "
                                            f"profile ({truth.source}) sets the loads", "warning"))
    duration = settings.get("duration")
    if truth is not None and duration is not None and truth.end_s > duration * (1 + 1e-9):
        issues.append(Issue(MPC.name, cell("duration"), f"the profile ({truth.source}) sets loads up to t = "
                                                        f"{truth.end_s:g} s, after the run ends at duration = "
                                                        f"{duration:g} s", "warning"))
    second = None
    if settings.get("forecast") == "profile" and settings.get("forecast_profile_file"):
        found = beside("forecast_profile_file")
        second = from_file(found) if found else None
    if any(i.severity == "error" for i in issues) or truth is None:
        raise WorkbookError(issues, path=path)
    return MpcBook(settings, truth, second, path, issues, loc), case


def check_settings(settings: dict[str, Any], case: Case, loc: Locator) -> list[Issue]:
    """The mpc settings against each other and the case's time grid, each at its cell; fills a blank
    ``duration`` with the case's T."""
    cell = lambda k: loc.cell(MPC.name, k, "value")  # noqa: E731
    failed = lambda k: (MPC.name, k, "value") in loc.failed  # noqa: E731
    s = case.settings
    dS, dD, T = s["dt_S"], s["dt_D"], s["T"]
    out = []
    window = settings.get("window")
    if window is not None and not is_multiple(window, dS):
        out.append(Issue(MPC.name, cell("window"), f"window = {window:g} s is not a whole multiple of dt_S = {dS:g} s "
                                                   "(system sheet: each re-solve covers whole set-point intervals)"))
    if settings.get("duration") is None and not failed("duration"):
        settings["duration"] = float(T)
    duration = settings.get("duration")
    if duration is not None and not is_multiple(duration, dS):
        out.append(Issue(MPC.name, cell("duration"), f"duration = {duration:g} s is not a whole multiple of dt_S = "
                                                     f"{dS:g} s (system sheet)"))
    delay = settings.get("forecast_delay")
    if delay is not None and not is_on_grid(delay, dD):
        out.append(Issue(MPC.name, cell("forecast_delay"), f"forecast_delay = {delay:g} s is not a whole multiple of "
                                                           f"dt_D = {dD:g} s (system sheet; 0 allowed)"))
    bias = settings.get("forecast_bias")
    if bias is not None and not bias > -1:
        out.append(Issue(MPC.name, cell("forecast_bias"), f"forecast_bias = {bias:g} must be > -1 (a share of the "
                                                          "load: -1 forecasts no load at all)"))
    forecast = settings.get("forecast")
    if forecast is None:
        return out  # failed to parse: reported at its cell, nothing to check the others against
    if forecast != "noise":
        for k in _NOISE_SETTINGS:
            if settings.get(k) not in (None, 0, 0.0):
                out.append(Issue(MPC.name, cell(k), f"{k} = {settings[k]:g} is ignored: forecast is {forecast!r} "
                                                    "(only noise uses it)", "warning"))
    elif all(settings.get(k) == 0 for k in _NOISE_SETTINGS):
        out.append(Issue(MPC.name, cell("forecast"), "forecast = noise with forecast_sigma, forecast_bias and "
                                                     "forecast_delay all 0 is the perfect forecast", "warning"))
    second = settings.get("forecast_profile_file") or ""
    if forecast == "profile" and not second and not failed("forecast_profile_file"):
        out.append(Issue(MPC.name, cell("forecast_profile_file") or cell("forecast"),
                         "forecast = profile needs forecast_profile_file, the file name of the profile the controller "
                         f"believes ({_PROFILE_FILE} beside this workbook)"))
    elif forecast != "profile" and second:
        out.append(Issue(MPC.name, cell("forecast_profile_file"), f"forecast_profile_file {second!r} is ignored: "
                                                                  f"forecast is {forecast!r} (only profile uses it)",
                         "warning"))
    return out
