"""The one way into a Case: read, parse, check; and the checks that look across sheets.

:func:`read_case` returns a valid :class:`~mgdispatch.data.case.Case` or raises
:class:`~mgdispatch.errors.WorkbookError` listing every problem (errors and warnings, each at its
Excel cell).  The small ``check_*`` functions each look at one rule across sheets (references,
limits, connectivity, time grid ...); a value that failed to parse is None/NaN there and each
check skips it, so one bad cell does not hide the other problems of its row.
"""
from __future__ import annotations

import math
import os
from collections import defaultdict
from typing import Callable

from ..errors import Issue, WorkbookError, listed
from ..limits import Limits
from ..stages import Stages
from .case import NON_DATA_SETTINGS, Case, provenance_kind
from .parse import did_you_mean, parse
from .schema import SHEETS, SIDE_SHEETS
from .size import check_size
from .solver_options import check_solver_settings
from .xlsx import read_raw


def read_case(source: str | os.PathLike | bytes, name: str | None = None, stages: Stages | None = None,
              limits: Limits | None = None) -> Case:
    """Read a workbook (a path, or its bytes labelled ``name``) into a valid :class:`Case`.

    Every sheet is parsed and every check of :data:`CHECKS` runs, then the size check against
    ``limits`` (default :meth:`Limits.current`: the file, its parts, the LP and the simulations);
    a :class:`WorkbookError` listing all issues is raised if any is an error, and the warnings are
    kept on ``case.warnings``.  ``stages`` times and announces the two stages, ``read`` (the file)
    and ``validate``."""
    stages = stages if stages is not None else Stages()
    limits = limits or Limits.current()
    label = name or (str(source) if not isinstance(source, (bytes, bytearray)) else "<workbook>")
    with stages("read", label):
        raw = read_raw(source, name=name, limits=limits)
    with stages("validate", f"{os.path.basename(label)}: every sheet and cross-sheet check") as st:
        case, issues = parse(raw)
        case.issues = issues + check_case(case) + check_size(case, limits)
        if any(i.severity == "error" for i in case.issues):
            raise WorkbookError(case.issues, path=raw.path)
        st.detail = f"{len(case.warnings)} warning(s)"
    return case


def validate_workbook(source, limits: Limits | None = None) -> list[Issue]:
    """All problems of a workbook (errors and warnings), returned instead of raised."""
    try:
        return list(read_case(source, limits=limits).warnings)
    except WorkbookError as exc:
        return exc.issues


# ----------------------------------------------------------------------------- cross-sheet checks


def is_given(*values) -> bool:
    return all(v is not None and not (isinstance(v, float) and math.isnan(v)) for v in values)


def _rows_of(case: Case, sheet: str) -> dict[str, int]:
    return case.locator.rows.get(sheet, {})


def check_foreign_keys(case: Case) -> list[Issue]:
    """Every foreign-key column names an existing row of the referenced sheet."""
    out = []
    for spec in SHEETS.values():
        if spec.kind != "table":
            continue
        df = case.tables[spec.name]
        for c in spec.columns:
            if not c.fk:
                continue
            targets = set(case.tables[c.fk].index)
            names = [str(t) for t in case.tables[c.fk].index]
            bad = 0
            for key, v in df[c.name].items() if c.name != spec.key else zip(df.index, df.index):
                if not is_given(v) or (c.wildcard and v == "*"):
                    continue
                if v not in targets:
                    cell = case.locator.cell(spec.name, key, c.name)
                    what = SHEETS[c.fk].key
                    bad += 1  # a suggestion costs a search of every name: only for the first ones
                    hint = did_you_mean(str(v), names) if bad <= 10 else ""
                    out.append(Issue(spec.name, cell, f"{c.name} {v!r} is not a {what} of sheet {c.fk!r}{hint}"))
    # settings referencing tables
    sysspec = SHEETS["system"]
    for c in sysspec.columns:
        v = case.settings.get(c.name)
        if c.fk and v:
            if v not in case.tables[c.fk].index:
                out.append(Issue("system", case.locator.cell("system", c.name, "value"),
                                 f"{c.name} {v!r} is not a {SHEETS[c.fk].key} of sheet {c.fk!r}"))
    return out


def _pair_check(case: Case, sheet: str, lo: str, hi: str) -> list[Issue]:
    out = []
    df = case.tables[sheet]
    for key, row in df.iterrows():
        if is_given(row[lo], row[hi]) and row[lo] > row[hi]:
            out.append(Issue(sheet, case.locator.cell(sheet, key, lo),
                             f"{lo} = {row[lo]:g} is greater than {hi} = {row[hi]:g} for {SHEETS[sheet].key} {key!r}"))
    return out


def check_limits(case: Case) -> list[Issue]:
    """Lower limits do not exceed upper limits."""
    return (_pair_check(case, "generators", "P_g_min", "P_g_max")
            + _pair_check(case, "generators", "Q_g_min", "Q_g_max")
            + _pair_check(case, "buses", "V_min", "V_max"))


def check_lines(case: Case) -> list[Issue]:
    """A line joins two different buses."""
    out = []
    for key, row in case.tables["lines"].iterrows():
        if is_given(row["from_bus"]) and row["from_bus"] == row["to_bus"]:
            out.append(Issue("lines", case.locator.cell("lines", key, "to_bus"),
                             f"line {key!r} starts and ends at bus {row['from_bus']!r}"))
    return out


def check_connected(case: Case) -> list[Issue]:
    """All buses form one island (a single bus with no lines is a copper-plate case)."""
    buses = list(case.buses.index)
    if len(buses) <= 1:
        return []
    adj: dict[str, set[str]] = defaultdict(set)
    for _, row in case.lines.iterrows():
        f, t = row["from_bus"], row["to_bus"]
        if f in case.buses.index and t in case.buses.index:
            adj[f].add(t)
            adj[t].add(f)
    seen = {buses[0]}
    stack = [buses[0]]
    while stack:
        b = stack.pop()
        for n in adj[b] - seen:
            seen.add(n)
            stack.append(n)
    cut = [b for b in buses if b not in seen]
    if not cut:
        return []
    shown = ", ".join(repr(b) for b in cut[:10]) + (" ..." if len(cut) > 10 else "")
    rows = _rows_of(case, "buses")
    cell = f"{rows[cut[0]]}:{rows[cut[0]]}" if cut[0] in rows else None
    return [Issue("buses", cell, f"the network is not connected: {len(cut)} bus(es) cannot be reached from bus "
                                 f"{buses[0]!r} through the lines: {shown}")]


def check_generators(case: Case) -> list[Issue]:
    """At least one generator and one bus (the system cannot be balanced otherwise)."""
    out = []
    for sheet in ("buses", "generators"):
        spec = SHEETS[sheet]
        if len(case.tables[sheet]) < spec.min_rows:
            out.append(Issue(sheet, None, f"sheet {sheet!r} has no rows: at least {spec.min_rows} "
                                          f"{spec.key} is needed"))
    return out


def check_avr(case: Case) -> list[Issue]:
    """A generator with an AVR (avr_K > 0) has its time constant avr_T, and its EMF limits in order."""
    gens = case.tables["generators"]
    out = []
    for g, row in gens.iterrows():
        K, T, lo, hi = row["avr_K"], row["avr_T"], row["E_min"], row["E_max"]
        if is_given(K) and K > 0 and not is_given(T):
            out.append(Issue("generators", case.locator.cell("generators", g, "avr_T"),
                             f"generator {g!r} has an AVR (avr_K = {K:g}) but no avr_T: give its time constant [s]"))
        if is_given(lo, hi) and lo > hi:
            out.append(Issue("generators", case.locator.cell("generators", g, "E_min"),
                             f"generator {g!r}: E_min = {lo:g} pu is above E_max = {hi:g} pu"))
        if (is_given(lo) or is_given(hi) or is_given(T)) and not (is_given(K) and K > 0):
            out.append(Issue("generators", case.locator.cell("generators", g, "avr_K"),
                             f"generator {g!r} has AVR settings (avr_T, E_min or E_max) but no avr_K: they are "
                             "ignored (the classical constant EMF)", "warning"))
    return out


def check_active_range(case: Case) -> list[Issue]:
    """A unit without active range (P_g_min = P_g_max: a synchronous condenser at 0) holds P_m at that
    value, so no governor can act on it: its inv_R is 0 (else Eq. (20) would need a set-point that
    follows the frequency: no solution after any event).  And some unit has a range (else nothing
    can follow a load)."""
    gens = case.tables["generators"]
    if not len(gens):
        return []
    out = []
    ranged = False
    for g, row in gens.iterrows():
        lo, hi, inv_R = row["P_g_min"], row["P_g_max"], row["inv_R"]
        if not is_given(lo, hi):
            continue
        if hi > lo:
            ranged = True
        elif hi == lo and is_given(inv_R) and inv_R != 0:
            out.append(Issue("generators", case.locator.cell("generators", g, "inv_R"),
                             f"inv_R = {inv_R:g} for generator {g!r}, which has no active range (P_g_min = P_g_max "
                             f"= {hi:g} MW: its P_m stays there, so no governor can act): give inv_R = 0"))
    if not ranged and gens[["P_g_min", "P_g_max"]].notna().all().all():
        out.append(Issue("generators", case.locator.cell("generators", None, "P_g_max"),
                         "no generator has an active range (P_g_max > P_g_min): nothing can follow a load"))
    return out


def check_absorbing_units(case: Case) -> list[Issue]:
    """A negative P_g_min (a unit that absorbs active power at its minimum: a pumped-storage set pumping,
    MATPOWER's negative PMIN) is allowed; where no provenance row gives it a source (a value typed by
    hand, where a minus sign may be a slip) it is one warning naming the units and the first cell."""
    gens = case.tables["generators"]
    if not len(gens):
        return []
    unsourced = []
    for g, lo in gens["P_g_min"].items():
        if is_given(lo) and lo < 0:
            if provenance_kind(case.source_of("generators", g, "P_g_min")) in ("undocumented", "assumed"):
                unsourced.append(g)
    if not unsourced:
        return []
    names = listed(map(repr, unsourced), 5)
    return [Issue("generators", case.locator.cell("generators", unsourced[0], "P_g_min"),
                  f"P_g_min < 0 for generator(s) {names}: each absorbs active power at its minimum (a pumped-storage "
                  "set pumping, a dispatchable load), and no provenance row gives the value a source; check the sign "
                  "if that is not meant", "warning")]


def is_multiple(a: float, b: float) -> bool:
    n = a / b
    return abs(n - round(n)) < 1e-9 * max(1.0, abs(n)) and round(n) >= 1


def check_time_grid(case: Case) -> list[Issue]:
    """dt^S is a multiple of dt^D and T a multiple of dt^S (Sec. III)."""
    s = case.settings
    T, dD, dS = s.get("T"), s.get("dt_D"), s.get("dt_S")
    if None in (T, dD, dS):
        return []
    cell = lambda k: case.locator.cell("system", k, "value")  # noqa: E731
    out = []
    if not is_multiple(dS, dD):
        out.append(Issue("system", cell("dt_S"), f"dt_S = {dS:g} s is not a whole multiple of dt_D = {dD:g} s"))
    if not is_multiple(T, dS):
        out.append(Issue("system", cell("T"), f"T = {T:g} s is not a whole multiple of dt_S = {dS:g} s"))
    return out


def check_events(case: Case) -> list[Issue]:
    """Events lie inside the horizon, on the fast grid."""
    s = case.settings
    T, dD = s.get("T"), s.get("dt_D")
    if T is None or dD is None:
        return []
    out = []
    for key, row in case.tables["events"].iterrows():
        t = row["t"]
        cell = case.locator.cell("events", key, "t")
        if not is_given(t):
            continue
        if t >= T:
            out.append(Issue("events", cell, f"event {key!r} at t = {t:g} s is outside the horizon [0, {T:g}) s"))
        elif abs(t / dD - round(t / dD)) > 1e-9 * max(1.0, t / dD):
            out.append(Issue("events", cell, f"event {key!r} at t = {t:g} s is not on the fast grid "
                                             f"(a multiple of dt_D = {dD:g} s)"))
    return out


def _failed(case: Case, sheet: str, key: str, column: str) -> bool:
    """The value failed to parse (already reported at its cell), so it is not merely blank."""
    return (sheet, key, column) in case.locator.failed


def is_on_grid(x: float, dt: float) -> bool:
    """x is a whole number (0 included) of steps dt."""
    n = x / dt
    return abs(n - round(n)) <= 1e-9 * max(1.0, abs(n))


def check_contingencies(case: Case) -> list[Issue]:
    """Each contingency hits an element its kind can hit, at a time inside the horizon on the fast grid;
    a load pulse has a duration, and its duration and period fit the fast grid (every row, considered or not)."""
    df = case.contingencies
    if not len(df):
        return []
    s = case.settings
    T, dD, dS = s.get("T"), s.get("dt_D"), s.get("dt_S")
    gens = case.generators.index
    loads = case.loads.index
    out = []
    bad = [0]  # unknown elements so far: a suggestion costs a search of every name, only for the first ones

    def issue(key, col, msg, severity="error"):
        out.append(Issue("contingencies", case.locator.cell("contingencies", key, col), msg, severity))

    def hint(element, names) -> str:
        bad[0] += 1
        return did_you_mean(str(element), [str(n) for n in names]) if bad[0] <= 10 else ""

    for key, row in df.iterrows():
        kind, element, t = row["kind"], row["element"], row["t"]
        label = f"contingency {key!r}"
        if str(key).strip().lower() == "base":  # the base case's id among the scenarios (opf.security.BASE_ID)
            issue(key, "contingency", f'{label}: "base" names the base case in the results; choose another id')
        if is_given(kind, element):
            if kind == "gen_trip":
                if element == "*":
                    issue(key, "element", f'{label}: a gen_trip trips one generator: element "*" must be a gen of '
                                          "sheet 'generators'")
                elif element not in gens:
                    issue(key, "element", f"{label}: element {element!r} is not a gen of sheet 'generators' (kind "
                                          f"gen_trip){hint(element, gens)}")
                elif len(gens) == 1:
                    issue(key, "element", f"{label}: a gen_trip of {element!r}, the only generator, leaves nothing to "
                                          "carry the load")
            elif element != "*" and element not in loads:
                issue(key, "element", f"{label}: element {element!r} is not a load_id of sheet 'loads' or \"*\" "
                                      f"(kind {kind}){hint(element, loads)}")
            if kind == "gen_trip":
                extra = [c for c, v in (("scale_P", row["scale_P"]), ("scale_Q", row["scale_Q"]))
                         if is_given(v) and (c == "scale_Q" or v != 1.0)]
                if extra:
                    issue(key, extra[0], f"{label}: {' and '.join(extra)} ignored for a gen_trip (the generator's "
                                         "whole output leaves)", "warning")
        if is_given(t, T, dD):
            n, last = t / dD, T / dD - 1  # the last fast step at which an event can still act
            if n > last + 1e-9 * max(1.0, last):
                issue(key, "t", f"{label} at t = {t:g} s is outside the horizon: 0 < t <= T - dt_D = {T - dD:g} s")
            elif not is_on_grid(t, dD):
                issue(key, "t", f"{label} at t = {t:g} s is not on the fast grid (a multiple of dt_D = {dD:g} s)")
        duration, period = row["duration"], row["period"]
        if kind == "load_pulse":
            if not is_given(duration):
                if not _failed(case, "contingencies", key, "duration"):
                    issue(key, "duration", f"{label}: a load_pulse needs a duration (the pulse length) [s]")
            elif is_given(dD) and not is_on_grid(duration, dD):
                issue(key, "duration", f"{label}: duration = {duration:g} s is not a whole multiple of dt_D = {dD:g} s")
            if is_given(period):
                if is_given(dD) and not is_on_grid(period, dD):
                    issue(key, "period", f"{label}: period = {period:g} s is not a whole multiple of dt_D = {dD:g} s")
                elif is_given(duration) and not period > duration:
                    issue(key, "period", f"{label}: period = {period:g} s must be longer than duration = "
                                         f"{duration:g} s (blank = one pulse)")
        elif is_given(kind):
            for col, v in (("duration", duration), ("period", period)):
                if is_given(v):
                    issue(key, col, f"{label}: {col} is ignored for a {kind} (only a load_pulse has one)", "warning")
        delay = row["detection_delay"]
        if is_given(delay, t, T, dS) and math.ceil((t + delay) / dS - 1e-9) * dS >= T - 1e-9 * T:
            issue(key, "detection_delay",
                  f"{label}: no set-point interval starts at or after t + detection_delay = {t + delay:g} s within "
                  f"the horizon T = {T:g} s, so the scenario has no corrective set-points (preventive only)", "warning")
    return out


def check_security_settings(case: Case) -> list[Issue]:
    """The security study's limits are consistent: f_min below f_nom, the quasi-steady band with its time;
    with contingencies, the RoCoF window and the shedding delay on the fast grid."""
    s = case.settings
    cell = lambda k: case.locator.cell("system", k, "value")  # noqa: E731
    where = lambda k: f"system!{cell(k)}" if cell(k) else "system"  # noqa: E731
    out = []
    f_min, f_nom = s.get("f_min"), s.get("f_nom")
    if is_given(f_min, f_nom) and not f_min < f_nom:
        out.append(Issue("system", cell("f_min"), f"f_min = {f_min:g} Hz must be below f_nom = {f_nom:g} Hz "
                                                  "(the nadir limit of the security study)"))
    band, time = s.get("qss_band"), s.get("qss_time")
    if is_given(band) != is_given(time):
        given, blank = ("qss_band", "qss_time") if is_given(band) else ("qss_time", "qss_band")
        if not _failed(case, "system", blank, "value"):
            out.append(Issue("system", cell(blank),
                             f"{given} ({where(given)}) is given but {blank} ({where(blank)}) is blank: the quasi-steady "
                             "limit needs both qss_band and qss_time (or neither: not enforced)"))
    T, dD = s.get("T"), s.get("dt_D")
    if not len(case.contingencies) or not is_given(T, dD):
        return out
    window, delay = s.get("rocof_window"), s.get("ufls_delay")
    if is_given(window):
        if not is_on_grid(window, dD):
            out.append(Issue("system", cell("rocof_window"),
                             f"rocof_window = {window:g} s is not a whole multiple of dt_D = {dD:g} s"))
        elif window > T * (1 + 1e-9):
            out.append(Issue("system", cell("rocof_window"), f"rocof_window = {window:g} s is longer than the horizon "
                                                             f"T = {T:g} s"))
    if is_given(delay) and not is_on_grid(delay, dD):
        out.append(Issue("system", cell("ufls_delay"),
                         f"ufls_delay = {delay:g} s is not on the fast grid (a multiple of dt_D = {dD:g} s)"))
    return out


def check_load_shedding(case: Case) -> list[Issue]:
    """A load that under-frequency load shedding may disconnect (shed_max > 0) has a value of lost load."""
    out = []
    if "shed_max" not in case.loads.columns:
        return out
    for key, row in case.loads.iterrows():
        shed = row["shed_max"]
        if is_given(shed) and shed > 0 and not is_given(row["voll"]) and not _failed(case, "loads", key, "voll"):
            out.append(Issue("loads", case.locator.cell("loads", key, "voll"),
                             f"voll is required where shed_max > 0: load {key!r} may be shed (shed_max = {shed:g}) "
                             "but has no value of lost load [$/MWh]"))
    return out


def check_storage(case: Case) -> list[Issue]:
    """Every battery row: SoC_min <= SoC_0 <= SoC_max.  For the rows in service: one that can neither
    charge nor discharge is a warning (it does nothing and is left out); one whose law the LP cannot
    follow is an error (droop or virtual inertia with no energy window SoC_min = SoC_max; no charging
    while the terminal rule asks for SoC_0 back, or no discharging under equal_initial: the first
    frequency excursion would make the LP infeasible); one whose droop asks for its whole rating
    within the expected deviation is a warning (the LP has no saturation: it keeps the frequency within
    that band)."""
    out = []
    df = case.tables.get("storage")
    if df is None or not len(df):
        return out
    s = case.settings
    dip = _expected_deviation_hz(case)
    for key, row in df.iterrows():
        lo, s0, hi = row["SoC_min"], row["SoC_0"], row["SoC_max"]
        cell = lambda c: case.locator.cell("storage", key, c)  # noqa: E731
        if is_given(lo, hi) and lo > hi:
            out.append(Issue("storage", cell("SoC_min"), f"SoC_min = {lo:g} is greater than SoC_max = {hi:g} for "
                                                         f"storage {key!r}"))
        elif is_given(lo, s0, hi) and not lo <= s0 <= hi:
            out.append(Issue("storage", cell("SoC_0"), f"SoC_0 = {s0:g} is outside [SoC_min, SoC_max] = [{lo:g}, "
                                                       f"{hi:g}] for storage {key!r}"))
        if row["in_service"] != "yes" or not is_given(row["P_dis_max"], row["P_ch_max"], row["K_b"], row["M_b"]):
            continue
        if row["P_dis_max"] == 0 and row["P_ch_max"] == 0:
            out.append(Issue("storage", cell("P_dis_max"), f"storage {key!r} can neither charge nor discharge "
                                                           "(P_dis_max = P_ch_max = 0): it does nothing and is left "
                                                           "out", "warning"))
            continue
        responds = row["K_b"] > 0 or row["M_b"] > 0
        rule = row["SoC_T_rule"]
        if responds and is_given(lo, hi) and lo == hi:
            out.append(Issue("storage", cell("SoC_max"), f"storage {key!r} answers the frequency (K_b or M_b > 0) but "
                                                         f"has no energy window (SoC_min = SoC_max = {lo:g})"))
        if responds and row["P_ch_max"] == 0 and rule in ("at_least_initial", "equal_initial"):
            out.append(Issue("storage", cell("SoC_T_rule"), f"storage {key!r} cannot charge (P_ch_max = 0), so after "
                                                            f"its droop or inertia discharges it cannot return to SoC_0 "
                                                            f"as {rule} asks; give P_ch_max or SoC_T_rule = free"))
        if responds and row["P_dis_max"] == 0 and rule == "equal_initial":
            out.append(Issue("storage", cell("SoC_T_rule"), f"storage {key!r} cannot discharge (P_dis_max = 0), so "
                                                            "after it charges it cannot return to SoC_0 as equal_initial "
                                                            "asks; give P_dis_max or another SoC_T_rule"))
        if row["K_b"] > 0 and dip is not None and is_given(s.get("S_base"), s.get("f_nom")):
            band = row["P_dis_max"] / s["S_base"] / row["K_b"] * s["f_nom"]  # Hz at which the droop asks for the rating
            if band < dip:
                out.append(Issue("storage", cell("K_b"), f"storage {key!r}: its droop asks for its whole P_dis_max "
                                 f"at {1e3 * band:.0f} mHz below nominal, within the {1e3 * dip:.0f} mHz the case's "
                                 "frequency is expected to fall; the LP states the converter without saturation (as "
                                 "the governors), so it holds the frequency within that band, or is infeasible "
                                 "(docs/model.md, \"Storage\")", "warning"))
    return out


def _expected_deviation_hz(case: Case) -> float | None:
    """How far the frequency is expected to fall [Hz]: the nadir limit's band f_nom - f_min where one
    is set, else the steady deviation of the largest load step, dP / (sum D + sum 1/R + sum K_b) x f_nom
    (None without the data)."""
    s = case.settings
    if is_given(s.get("f_min"), s.get("f_nom")):
        return float(s["f_nom"] - s["f_min"])
    gens, st, ev = case.generators, case.storage, case.events
    if not len(ev) or not is_given(s.get("S_base"), s.get("f_nom"), s.get("load_scale")):
        return None
    try:
        P = float(case.loads["P_d"].sum()) * float(s["load_scale"]) / float(s["S_base"])
        dP = P * max(0.0, float(ev["scale_P"].max()) - 1.0)
        gain = float(gens["D"].sum() + gens["inv_R"].sum() + (st["K_b"].sum() if len(st) else 0.0))
    except (TypeError, ValueError, KeyError):
        return None
    return dP / gain * float(s["f_nom"]) if gain > 0 and dP > 0 else None


def check_agc(case: Case) -> list[Issue]:
    """Participation factors sum to 1 (when the agc sheet has rows)."""
    df = case.tables["agc"]
    if not len(df):
        return []
    if df["alpha"].isna().any():
        return []
    total = float(df["alpha"].sum())
    if abs(total - 1.0) > 1e-6:
        rows = _rows_of(case, "agc")
        last = max(rows.values()) if rows else None
        letter = case.locator.letters.get("agc", {}).get("alpha")
        cell = f"{letter}2:{letter}{last}" if letter and last else None
        return [Issue("agc", cell, f"participation factors alpha sum to {total:g}, not 1")]
    return []


def check_provenance(case: Case) -> list[Issue]:
    """Provenance rows name existing sheets, keys and columns (warnings: provenance is documentation)."""
    out = []
    df = case.tables.get("provenance")
    if df is None or not len(df):
        return out
    rows = _rows_of(case, "provenance")
    for i, (_, row) in enumerate(df.iterrows()):
        cell = f"{rows[str(i)]}:{rows[str(i)]}" if str(i) in rows else None
        sheet, key, col = row["sheet"], row["key"], row["column"]
        spec = SHEETS.get(sheet) or SIDE_SHEETS.get(sheet)
        if spec is None or sheet == "provenance":
            out.append(Issue("provenance", cell, f"unknown sheet {sheet!r}", "warning"))
            continue
        if spec.kind == "settings":
            if key != "*" and key not in spec.column_names:
                out.append(Issue("provenance", cell, f"unknown setting {key!r}", "warning"))
            continue
        # a side sheet's rows (study, mpc) are read by their own command, not held by the case: keys unchecked
        if key != "*" and spec.key and sheet in case.tables and key not in case.tables[sheet].index:
            out.append(Issue("provenance", cell, f"sheet {sheet!r} has no row {key!r}", "warning"))
        if col != "*" and col not in spec.column_names:
            out.append(Issue("provenance", cell, f"sheet {sheet!r} has no column {col!r}", "warning"))
    return out


#: Columns that hold the machine dynamics (Table I, Eq. 16, the machine rating they scale with).
DYNAMICS_COLUMNS = {"generators": ("X_g", "M", "D", "tau", "inv_R", "S_rated"), "system": ("f_nom",)}


def check_assumed(case: Case) -> list[Issue]:
    """Values whose provenance is ``assumed: <rule>`` (filled by a stated rule, not taken from the
    source file, as ``mgdispatch import`` fills the machine dynamics a MATPOWER file does not hold):
    one warning per sheet and column (all settings together on the system sheet), naming the rule.
    The source of a value is resolved as :meth:`Case.source_of` does (the most specific row)."""
    prov = case.tables.get("provenance")
    if prov is None or not len(prov):
        return []
    lookup: dict[tuple[str, str, str], str] = {}
    for sheet, key, col, src in zip(prov["sheet"], prov["key"], prov["column"], prov["source"]):
        lookup[(str(sheet), str(key), str(col))] = src  # the last row wins, as in Case.source_of
    kinds = {src: provenance_kind(src) for src in set(lookup.values())}
    if "assumed" not in kinds.values():
        return []

    def assumed(sheet: str, key: str, col: str) -> str | None:
        for k, c in ((key, col), ("*", col), (key, "*"), ("*", "*")):
            src = lookup.get((sheet, k, c))
            if src is not None:
                return src if kinds[src] == "assumed" else None
        return None

    found: dict[tuple[str, str], tuple[list[str], dict[str, None]]] = {}  # (sheet, column) -> (keys, rules)
    for name, spec in SHEETS.items():
        if name == "provenance":
            continue
        if spec.kind == "settings":
            for c in spec.columns:
                src = None if c.name in NON_DATA_SETTINGS else assumed(name, c.name, "value")
                if src:
                    keys, rules = found.setdefault((name, "value"), ([], {}))
                    keys.append(c.name)
                    rules[src] = None
            continue
        df = case.tables.get(name)
        if df is None or not len(df):
            continue
        for c in spec.columns:
            if c.name == "notes":
                continue
            for key in df.index:
                src = assumed(name, str(key), c.name)
                if src:
                    keys, rules = found.setdefault((name, c.name), ([], {}))
                    keys.append(str(key))
                    rules[src] = None
    out = []
    for (sheet, col), (keys, rules) in found.items():
        shown = "; ".join([repr(r) for r in list(rules)[:2]] + ([f"and {len(rules) - 2} other rule(s)"] if len(rules) > 2 else []))
        if SHEETS[sheet].kind == "settings":
            names = ", ".join(keys[:8]) + (" ..." if len(keys) > 8 else "")
            what = f"{len(keys)} setting(s) assumed, not from the source file ({names}): {shown}"
            dyn = [k for k in keys if k in DYNAMICS_COLUMNS.get(sheet, ())]
        else:
            what = f"{col}: {len(keys)} value(s) assumed, not from the source file: {shown}"
            dyn = [col] if col in DYNAMICS_COLUMNS.get(sheet, ()) else []
        if dyn:
            what += (f" ({', '.join(dyn)}: dynamics data not from the source file; the frequency response of Cases 0-2 "
                     "rests on them: give the machines' own data where known)")
        out.append(Issue(sheet, case.locator.cell(sheet, None, col), what, "warning"))
    return out


#: What a ``ufls`` row's ``loads`` cell names every load with.
EVERY_LOAD = "*"


def ufls_loads(cell) -> list[str]:
    """The load ids a ``ufls`` row's ``loads`` cell names (";"-separated, blanks dropped; "*" = every load
    is returned as ["*"])."""
    return [p.strip() for p in str(cell if cell is not None else "").split(";") if p.strip()]


def check_ufls(case: Case) -> list[Issue]:
    """Every stage's threshold below f_nom, its loads known (or "*"), and no load's shares over the
    stages in service above 1 (every row is checked, in service or not, but the sum)."""
    df = case.tables.get("ufls")
    if df is None or not len(df):
        return []
    f_nom = case.settings.get("f_nom")
    known = {str(k) for k in case.loads.index}
    out, shares = [], {}

    def issue(key, col, msg):
        out.append(Issue("ufls", case.locator.cell("ufls", key, col), msg))

    for key, row in df.iterrows():
        f = row.get("f_threshold")
        if is_given(f) and is_given(f_nom) and not float(f) < float(f_nom):
            issue(key, "f_threshold", f"stage {key!r}: f_threshold {float(f):g} Hz must be below f_nom = {float(f_nom):g} Hz")
        names = ufls_loads(row.get("loads"))
        if not names:
            issue(key, "loads", f'stage {key!r}: name the loads it disconnects (load_ids separated by ";", or "*")')
            continue
        unknown = [n for n in names if n != EVERY_LOAD and n not in known]
        if unknown:
            issue(key, "loads", f"stage {key!r}: unknown load(s) {', '.join(map(repr, unknown))} (not in sheet loads)")
            continue
        if row.get("in_service") == "yes" and is_given(row.get("fraction")):
            for n in (sorted(known) if EVERY_LOAD in names else set(names)):
                shares[n] = shares.get(n, 0.0) + float(row["fraction"])
    loads = case.loads
    unpriced = sorted(n for n in shares if n in loads.index and not is_given(loads.at[n, "voll"]))
    if unpriced:
        out.append(Issue("ufls", case.locator.cell("ufls", None, "loads"),
                         "the stages in service may shed load(s) " + listed(map(repr, unpriced))
                         + " whose value of lost load (loads.voll) "
                         "is blank: their shed energy is not priced in the cases' costs", "warning"))
    f_min = case.settings.get("f_min")
    live = case.ufls["f_threshold"].dropna()
    if is_given(f_min) and len(live) and float(f_min) < float(live.max()):
        out.append(Issue("system", case.locator.cell("system", "f_min", "value"),
                         f"f_min = {float(f_min):g} Hz is below the ufls stages' highest threshold "
                         f"{float(live.max()):g} Hz: the security LP holds f_min and does not state the relays, "
                         "so a secured dispatch may let a stage operate in simulation (docs/decisions.md)", "warning"))
    over = {n: v for n, v in shares.items() if v > 1 + 1e-9}
    if over:
        out.append(Issue("ufls", case.locator.cell("ufls", None, "fraction"),
                         "the stages in service disconnect more than the whole of load(s) "
                         + ", ".join(f"{n!r} ({v:g})" for n, v in sorted(over.items()))
                         + ": a load's fractions over all stages must not exceed 1"))
    return out


CHECKS: tuple[Callable[[Case], list[Issue]], ...] = (
    check_generators,
    check_foreign_keys,
    check_limits,
    check_active_range,
    check_absorbing_units,
    check_avr,
    check_lines,
    check_connected,
    check_time_grid,
    check_events,
    check_contingencies,
    check_security_settings,
    check_load_shedding,
    check_ufls,
    check_storage,
    check_agc,
    check_provenance,
    check_assumed,
    check_solver_settings,
)


def check_case(case: Case) -> list[Issue]:
    """Run every cross-sheet check; return all issues."""
    out: list[Issue] = []
    for check in CHECKS:
        out += check(case)
    return out

