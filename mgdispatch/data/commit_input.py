"""The input of a unit commitment (``mgdispatch commit``): a case workbook with its ``periods`` sheet (the
operating day), an optional ``units`` sheet (the sets' commitment data) and an optional ``commitment``
settings sheet (schema defaults when absent).

:func:`read_commitment` reads the case as :func:`~mgdispatch.data.validate.read_case` does (from the
same bytes) and the three sheets by cell, then checks them against the case: the contingencies and
generators a period names exist, no generator is both must-run and unavailable, every generator has a
trip row where ``trips = every_running``, and every period's load can be carried by the units available
in it (a load no line-up carries is named by its period and cell, before anything is solved).  Every
problem is raised together in one :class:`~mgdispatch.errors.WorkbookError`.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from ..errors import Issue, WorkbookError
from ..limits import Limits
from .case import Case, Locator
from .parse import parse_sheet, side_settings
from .schema import COMMITMENT, PERIODS, UNITS
from .validate import read_case
from .xlsx import load_bytes, read_raw

#: What separates the names of a list cell (contingencies, must_run, unavailable).
SEPARATOR = ";"


@dataclass
class CommitBook:
    """A unit commitment's input as read: the settings (defaults filled), the periods in time order
    (indexed by ``period``, with ``contingencies``, ``must_run`` and ``unavailable`` as tuples of names),
    every generator's commitment data (``units``, indexed by ``gen``, defaults for a generator without a
    row), the warnings, and where each value sits."""

    settings: dict[str, Any]
    periods: pd.DataFrame
    units: pd.DataFrame
    path: str
    issues: list[Issue] = field(default_factory=list)
    locator: Locator = field(default_factory=Locator)

    def cell(self, sheet: str, key: str | None, column: str) -> str | None:
        return self.locator.cell(sheet, key, column)


def names_of(text: Any) -> tuple[str, ...]:
    """The names of a list cell ("a; b"), stripped, blanks dropped."""
    if text is None or (isinstance(text, float) and math.isnan(text)):
        return ()
    return tuple(n.strip() for n in str(text).split(SEPARATOR) if n.strip())


def period_load_mw(case: Case, load_scale: float) -> float:
    """The total active load [MW] of a period at ``load_scale`` (times system.load_scale), net of negative
    loads (a PV plant entered as a load)."""
    return float(case.loads["P_d"].sum()) * float(case.settings["load_scale"]) * float(load_scale)


def read_commitment(path: str | os.PathLike, limits: Limits | None = None) -> tuple[CommitBook, Case]:
    """The commitment sheets of the workbook ``path`` and its validated case; WorkbookError listing every
    problem found (sheets and case)."""
    path = str(path)
    limits = limits or Limits.current()
    data = load_bytes(path, limits)
    raw = read_raw(data, name=path, limits=limits)
    loc, issues = Locator(), []
    settings = side_settings(raw, COMMITMENT, loc, issues)
    periods = parse_sheet(raw.sheets[PERIODS.name], PERIODS, loc, issues) if PERIODS.name in raw.sheets else None
    units = parse_sheet(raw.sheets[UNITS.name], UNITS, loc, issues) if UNITS.name in raw.sheets else None
    if periods is None:
        issues.append(Issue(PERIODS.name, None, "missing sheet 'periods': a unit commitment needs the operating day, "
                                                "one row per period (`mgdispatch template --commit` writes one)"))
    elif not len(periods) and not any(i.sheet == PERIODS.name and i.severity == "error" for i in issues):
        issues.append(Issue(PERIODS.name, "2:2", "the periods sheet has no period: give one row per period of the day"))
    try:
        case = read_case(data, name=path, limits=limits)
    except WorkbookError as exc:
        raise WorkbookError(issues + exc.issues, path=path) from None
    if any(i.severity == "error" for i in issues):
        raise WorkbookError(issues, path=path)
    book = CommitBook(settings, periods, _units(case, units), path, issues, loc)
    gens = set(case.generators.index)
    issues += [Issue(UNITS.name, loc.cell(UNITS.name, g, "gen"), f"no generator {g!r} in the generators sheet")
               for g in (units.index if units is not None else ()) if g not in gens]
    issues += check_commitment(book, case)
    if any(i.severity == "error" for i in issues):
        raise WorkbookError(issues, path=path)
    return book, case


def _units(case: Case, units: pd.DataFrame | None) -> pd.DataFrame:
    """Every generator's commitment data: its row of the units sheet, or the schema's defaults."""
    cols = [c for c in UNITS.columns if c.name not in (UNITS.key, "notes")]
    rows = []
    for g in case.generators.index:
        have = units is not None and g in units.index
        rows.append({c.name: (units.at[g, c.name] if have else c.default) for c in cols})
    out = pd.DataFrame(rows, index=pd.Index(list(case.generators.index), dtype=object, name="gen"))
    return out.astype({c.name: float for c in cols if c.dtype == "float"})


def check_commitment(book: CommitBook, case: Case) -> list[Issue]:
    """The commitment sheets against the case, each problem at its cell; turns the periods' list cells
    into tuples of names."""
    out: list[Issue] = []
    P, U = PERIODS.name, UNITS.name
    gens = [str(g) for g in case.generators.index]
    cons = case.contingencies
    considered = cons[cons["considered"].astype(str).str.lower() == "yes"] if len(cons) else cons
    others = [str(c) for c, r in considered.iterrows() if r["kind"] != "gen_trip"]
    periods = book.periods.copy()
    for col in ("contingencies", "must_run", "unavailable"):
        periods[col] = periods[col].astype(object)
    f_nom = float(case.settings["f_nom"])
    for p, row in book.periods.iterrows():
        listed = names_of(row["contingencies"])
        if listed == ("*",):
            listed = tuple(others)
        for cid in listed:
            if cid == "*":
                out.append(Issue(P, book.cell(P, p, "contingencies"), '"*" stands alone (every considered '
                                                                      "contingency that is not a gen_trip)"))
            elif cid not in cons.index:
                out.append(Issue(P, book.cell(P, p, "contingencies"), f"period {p}: no contingency {cid!r} in the "
                                                                      "contingencies sheet"))
            elif cid not in considered.index:
                out.append(Issue(P, book.cell(P, p, "contingencies"), f"period {p}: contingency {cid!r} has "
                                                                      "considered = no", "warning"))
        periods.at[p, "contingencies"] = tuple(c for c in listed if c in considered.index)
        for col in ("must_run", "unavailable"):
            named = names_of(row[col])
            for g in named:
                if g not in gens:
                    out.append(Issue(P, book.cell(P, p, col), f"period {p}: no generator {g!r} in the generators "
                                                              "sheet"))
            periods.at[p, col] = tuple(g for g in named if g in gens)
        both = set(periods.at[p, "must_run"]) & set(periods.at[p, "unavailable"])
        if both:
            out.append(Issue(P, book.cell(P, p, "must_run"), f"period {p}: generator(s) {', '.join(sorted(both))} "
                                                             "both must run and are unavailable"))
        f_min = row["f_min"]
        if f_min is not None and not math.isnan(f_min) and f_min >= f_nom:
            out.append(Issue(P, book.cell(P, p, "f_min"), f"period {p}: f_min = {f_min:g} Hz must be below f_nom = "
                                                          f"{f_nom:g} Hz"))
        available = [g for g in gens if g not in periods.at[p, "unavailable"]]
        cap = float(case.generators.loc[available, "P_g_max"].sum()) if available else 0.0
        load = period_load_mw(case, row["load_scale"])
        if load > cap:
            out.append(Issue(P, book.cell(P, p, "load_scale"), f"period {p}: the load is {load:.4g} MW and the "
                                                               f"generators available in it can give {cap:.4g} MW: no "
                                                               "line-up carries it; lower load_scale or make a "
                                                               "generator available"))
        elif load + float(row["reserve_MW"]) > cap:
            out.append(Issue(P, book.cell(P, p, "reserve_MW"), f"period {p}: the load of {load:.4g} MW and "
                                                               f"reserve_MW = {row['reserve_MW']:g} need "
                                                               f"{load + float(row['reserve_MW']):.4g} MW, the "
                                                               f"generators available in it give {cap:.4g} MW"))
        if int(row["min_units"]) > len(available):
            out.append(Issue(P, book.cell(P, p, "min_units"), f"period {p}: min_units = {int(row['min_units'])}, "
                                                              f"{len(available)} generator(s) available in it"))
    if str(book.settings.get("trips")) == "every_running":
        trips = {str(r["element"]) for _, r in considered.iterrows() if r["kind"] == "gen_trip"}
        missing = [g for g in gens if g not in trips]
        if missing:
            out.append(Issue(COMMITMENT.name, book.cell(COMMITMENT.name, "trips", "value") or None,
                             f"trips = every_running needs a considered gen_trip row in the contingencies sheet for "
                             f"every generator; none for {', '.join(missing)} (add them, or set trips = listed)"))
    durations = book.periods["duration_h"]
    for g, row in book.units.iterrows():
        if row["startup_time"] > 0 and len(durations) > 1 and row["startup_time"] > float(durations.min()) + 1e-9:
            out.append(Issue(U, book.cell(U, g, "startup_time"), f"unit {g}: startup_time = {row['startup_time']:g} h "
                                                                 f"is longer than the shortest period "
                                                                 f"({float(durations.min()):g} h): a start is decided "
                                                                 "period by period, so the run-up must fit in the "
                                                                 "period before"))
    if len(case.events):
        out.append(Issue("events", None, f"the events sheet's {len(case.events)} event(s) act in every period's "
                                         "horizon: each period is judged and costed with them (a period is meant to "
                                         "be a steady load; its contingencies are the events)", "warning"))
    book.periods = periods
    return out
