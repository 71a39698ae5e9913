"""A scenario study's definition: its axes, the scenarios they make, each applied to the case and checked.

A ``sweep`` row is an axis: a value of the case (``sheet``, ``key`` or ``*``, ``column``; a system
setting by name), the values it takes (a list, a range ``start:stop:step`` with stop included when
the steps land on it, or ``samples`` draws of a distribution with a ``seed``) and how it combines with
the axes above it in its ``part`` (``grid``: every combination; ``zip``: side by side with the row
above).  The parts are sub-studies run side by side.  :func:`define_sweep` checks every row by cell
and refuses a malformed definition before anything runs; it then applies every scenario to a copy of
the case and runs the case's checks on it, so a scenario whose value is out of a bound or breaks a
cross-sheet rule is known (``invalid``, with the message) before the first LP.

A scenario's id is a hash of its inputs: the case's content (every sheet the plant is described by,
not the study sheets, notes or provenance) and the values it sets.  A rerun of the same definition on
the same case finds the same ids, which is what makes a sweep resumable.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ...data.case import Case
from ...data.parse import convert, did_you_mean
from ...data.schema import SHEETS, SWEEP
from ...data.size import Counts, check_size, lp_size_issue
from ...data.solver_options import check_solver_settings
from ...data.study import StudyBook, read_study
from ...data.validate import is_given, check_case
from ...errors import Issue, WorkbookError
from ...limits import Limits, how_to_raise

#: The studies a scenario can run (``study`` sheet, ``studies``).
STUDIES = ("0", "1", "2", "security")
#: An axis name: it becomes a column of the results next to these.
AXIS_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,39}$")
#: Significant digits a range's values are rounded to (1.1 + 6 x 0.05 is 1.4, not 1.4000000000000001).
RANGE_DIGITS = 12
#: The most values one list, range or distribution may hold (the scenarios are limited by sweep_scenarios).
MAX_VALUES = 100_000


@dataclass(frozen=True)
class Axis:
    """One ``sweep`` row: what it changes and the values it takes."""

    name: str
    part: str
    combine: str
    sheet: str
    key: str
    column: str
    mode: str
    values: tuple[float, ...]
    distribution: dict[str, Any] | None = None  # name, low, high, mean, std, samples, seed
    chain: int = 0  # axes of one part with the same chain are zipped (one value of each per scenario)

    @property
    def spec(self):
        """The schema's Column of the value the axis changes."""
        return _column(self.sheet, self.column)

    @property
    def size(self) -> int:
        return int(self.distribution["samples"]) if self.distribution else len(self.values)

    @property
    def target(self) -> str:
        """``events!step!scale_P`` (``system!load_scale`` for a setting)."""
        return f"{self.sheet}!{self.column}" if self.sheet == "system" else f"{self.sheet}!{self.key}!{self.column}"

    @property
    def load_step(self) -> bool:
        """An axis of an event's active-power step factor: the report finds the largest step taken."""
        return self.sheet == "events" and self.column == "scale_P" and self.mode == "set"

    def info(self) -> "AxisInfo":
        """The axis as sweep.json and the sweep report read it."""
        return AxisInfo(self.name, self.part, self.combine, self.chain, self.target, self.sheet, self.key, self.column,
                        self.mode, "distribution" if self.distribution else "values", list(self.values),
                        self.load_step, dict(self.distribution) if self.distribution else None)

    def to_json(self) -> dict[str, Any]:
        return self.info().to_json()


def _get(d: Any, key: str, default: Any = None) -> Any:
    """``d[key]`` of a JSON object; ``default`` when ``d`` is not one or lacks the key (or holds null)."""
    v = d.get(key) if isinstance(d, dict) else None
    return default if v is None else v


@dataclass(frozen=True)
class AxisInfo:
    """An axis as sweep.json states it (``axes[i]``): its name, part, how it combines (grid, zip) and
    its zip chain, what it changes (``target``: sheet!key!column) and how (``mode``), ``kind``
    (values or distribution) with its values or its distribution, and whether it is a load step.
    :meth:`from_json` reads one leniently (a field it lacks: "" for the texts, None else)."""

    name: str
    part: str = ""
    combine: str = ""
    chain: int | None = None
    target: str = ""
    sheet: str = ""
    key: str = ""
    column: str = ""
    mode: str = ""
    kind: str = ""
    values: list[float] = field(default_factory=list)
    load_step: bool = False
    distribution: dict[str, Any] | None = None

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "AxisInfo":
        dist = _get(d, "distribution")
        return cls(str(d["name"]), *(_get(d, k, "") for k in ("part", "combine")), _get(d, "chain"),
                   *(_get(d, k, "") for k in ("target", "sheet", "key", "column", "mode", "kind")),
                   list(_get(d, "values", [])), bool(_get(d, "load_step", False)),
                   dict(dist) if isinstance(dist, dict) else None)

    def to_json(self) -> dict[str, Any]:
        out = {"name": self.name, "part": self.part, "combine": self.combine, "chain": self.chain,
               "target": self.target, "sheet": self.sheet, "key": self.key, "column": self.column, "mode": self.mode,
               "kind": self.kind, "values": list(self.values), "load_step": self.load_step}
        if self.distribution:
            out["distribution"] = dict(self.distribution)
        return out


@dataclass(frozen=True)
class SweepInfo:
    """A sweep's definition as sweep.json and the sweep report read it: its name, the case workbook
    (its file name), the studies, f_min [Hz] (None: none), the scenario count, the axes, the parts'
    axis names (``sets``), the case's fingerprint.  :meth:`from_json` reads one leniently."""

    name: str = ""
    workbook: str = ""
    studies: list[str] = field(default_factory=list)
    f_min_hz: float | None = None
    scenarios: int | None = None
    axes: list[AxisInfo] = field(default_factory=list)
    sets: list[list[str]] = field(default_factory=list)
    case_fingerprint: str | None = None

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "SweepInfo":
        return cls(str(_get(d, "name", "")), str(_get(d, "workbook", "")), [str(s) for s in _get(d, "studies", [])],
                   _get(d, "f_min_hz"), _get(d, "scenarios"), [AxisInfo.from_json(a) for a in _get(d, "axes", [])],
                   [list(x) for x in _get(d, "sets", [])], _get(d, "case_fingerprint"))

    def axes_of(self, kind: str) -> list[AxisInfo]:
        return [a for a in self.axes if a.kind == kind]

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "workbook": self.workbook, "studies": list(self.studies), "f_min_hz": self.f_min_hz,
                "scenarios": self.scenarios, "axes": [a.to_json() for a in self.axes],
                "sets": [list(x) for x in self.sets], "case_fingerprint": self.case_fingerprint}


@dataclass(frozen=True)
class Scenario:
    """The case with one value of every axis of a part applied."""

    id: str
    part: str
    values: dict[str, float]  # axis -> value
    invalid: str = ""  # why the scenario cannot run (a bound, a cross-sheet check), "" when it can


@dataclass
class SweepDefinition:
    """A checked study: its axes, scenarios and studies, and the case they vary."""

    name: str
    book: StudyBook
    case: Case
    axes: list[Axis]
    scenarios: list[Scenario]
    studies: list[str]
    f_min: float | None
    case_fingerprint: str
    warnings: list[Issue] = field(default_factory=list)

    def info(self) -> SweepInfo:
        """The definition as the sweep report and sweep.json read it."""
        parts = {}
        for a in self.axes:
            parts.setdefault(a.part, []).append(a.name)
        return SweepInfo(self.name, str(self.book.case_path).replace("\\", "/").rsplit("/", 1)[-1], list(self.studies),
                         self.f_min, len(self.scenarios), [a.info() for a in self.axes], list(parts.values()),
                         self.case_fingerprint)


# ----------------------------------------------------------------------------- the rows, by cell


def parse_values(text: str) -> list[float]:
    """``"1.1, 1.2"`` (a list; with ``;`` between the values, ``,`` is a decimal comma: ``"1,1; 1,2"``)
    or ``"1.1:1.8:0.05"`` (a range, stop included when the steps land on it within 1e-9 of a step).
    ValueError says what is wrong.  Only the syntax is checked here: every value a scenario sets is
    checked against its column (type, magnitude, bounds) when the scenario is applied."""
    text = str(text).strip()
    if ":" in text:
        parts = [p.strip() for p in text.split(":")]
        if len(parts) != 3:
            raise ValueError(f"a range is start:stop:step (three numbers), got {text!r}")
        start, stop, step = (_number(p) for p in parts)
        if step == 0:
            raise ValueError("the step of a range must not be 0")
        n = (stop - start) / step
        if n < -1e-9:
            raise ValueError(f"the range {text!r} is empty: from {start:g} a step of {step:g} never reaches {stop:g} "
                             "(the order is start:stop:step)")
        count = int(math.floor(n + 1e-9)) + 1
        if count > MAX_VALUES:
            raise ValueError(f"the range {text!r} has {count:,} values, more than {MAX_VALUES:,}")
        return [_rounded(start + k * step) for k in range(count)]
    semicolons = ";" in text
    items = [p.strip() for p in (text.split(";") if semicolons else text.split(",")) if p.strip()]
    if not items:
        raise ValueError("no values: give a list (1.1, 1.2) or a range (start:stop:step), or a distribution")
    if len(items) > MAX_VALUES:
        raise ValueError(f"{len(items):,} values, more than {MAX_VALUES:,}")
    return [_number(p.replace(",", ".") if semicolons and p.count(",") == 1 and "." not in p else p) for p in items]


def _number(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{text!r} is not a finite number")
    return v


def _rounded(v: float) -> float:
    return 0.0 if v == 0 else float(f"{v:.{RANGE_DIGITS}g}")


def draw(dist: dict[str, Any]) -> list[float]:
    """The samples of a distribution row, from its own seed (numpy's PCG64: the same samples with the
    same numpy and scipy)."""
    rng = np.random.default_rng(int(dist["seed"]))
    n = int(dist["samples"])
    if dist["name"] == "uniform":
        x = rng.uniform(dist["low"], dist["high"], n)
    elif dist["name"] == "normal":
        x = rng.normal(dist["mean"], dist["std"], n)
    else:
        from scipy.stats import truncnorm

        lo = -np.inf if dist["low"] is None else (dist["low"] - dist["mean"]) / dist["std"]
        hi = np.inf if dist["high"] is None else (dist["high"] - dist["mean"]) / dist["std"]
        x = truncnorm.rvs(lo, hi, loc=dist["mean"], scale=dist["std"], size=n, random_state=rng)
    return [float(v) for v in np.atleast_1d(x)]


def _column(sheet: str, name: str):
    """The schema's Column ``name`` of ``sheet``, or None."""
    return next((c for c in SHEETS[sheet].columns if c.name == name), None)


def _target_issues(row, cell, case: Case) -> list[Issue]:
    """The target (sheet, key, column) names a numeric value of the case."""
    sheet, key, column = row["sheet"], _text(row["key"]), _text(row["column"])
    spec, col = SHEETS[sheet], _column(sheet, column)
    if col is None or column == spec.key:
        names = [c.name for c in spec.columns if c.name != spec.key and c.dtype != "str"]
        what = "setting" if sheet == "system" else "column"
        return [Issue(SWEEP.name, cell("column"), f"{sheet} has no numeric {what} {column!r}{did_you_mean(column, names)}")]
    if col.dtype == "str":
        return [Issue(SWEEP.name, cell("column"), f"{sheet}!{column} is text; a sweep changes numbers only")]
    if sheet == "system":
        if key:
            return [Issue(SWEEP.name, cell("key"), f"a system setting has no row key (got {key!r}); leave key blank")]
        return []
    if not key:
        return [Issue(SWEEP.name, cell("key"), f'give the {spec.key} of the {sheet} row, or "*" for every row')]
    table = case.tables.get(sheet)
    rows = [] if table is None else [str(k) for k in table.index]
    if key != "*" and key not in rows:
        return [Issue(SWEEP.name, cell("key"), f"{sheet} has no {spec.key} {key!r}{did_you_mean(key, rows)}")]
    if key == "*" and not rows:
        return [Issue(SWEEP.name, cell("key"), f"sheet {sheet} has no rows to change")]
    if sheet == "storage":  # a battery out of service (or without power) is not in the plant: nothing changes
        plant = {str(b) for b in case.storage.index}
        idle = [r for r in (rows if key == "*" else [key]) if r not in plant]
        if idle and (key != "*" or not plant):
            return [Issue(SWEEP.name, cell("key"), f"storage {', '.join(map(repr, idle))} is not in the plant "
                                                   "(in_service no, or no power): this axis would change nothing",
                          "warning")]
    return []


def _axis_of(name: str, row, cell, case: Case) -> tuple[Axis | None, list[Issue]]:
    issues = []
    if not AXIS_NAME.match(name):
        issues.append(Issue(SWEEP.name, cell("axis"), f"axis {name!r}: a name starts with a letter and holds letters, "
                                                      "digits or _ (at most 40): it becomes a results column"))
    elif name.lower() in RESERVED_COLUMNS:
        issues.append(Issue(SWEEP.name, cell("axis"), f"axis {name!r} is the name of a results column; choose another"))
    issues += _target_issues(row, cell, case)
    values, dist = [], None
    text = _text(row["values"])
    if not is_given(row["distribution"]):
        if not text:
            issues.append(Issue(SWEEP.name, cell("values"), "no values: give a list (1.1, 1.2), a range "
                                                            "(start:stop:step) or a distribution"))
        else:
            try:
                values = parse_values(text)
            except ValueError as exc:
                issues.append(Issue(SWEEP.name, cell("values"), str(exc)))
        for c in ("low", "high", "mean", "std", "samples", "seed"):
            if is_given(row[c]):
                issues.append(Issue(SWEEP.name, cell(c), f"{c} is given but the axis has no distribution: it is "
                                                         "ignored", "warning"))
    else:
        dist, more = _distribution(row, cell, text)
        issues += more  # drawn once the scenarios are counted (define_sweep)
    spec_col = _column(row["sheet"], _text(row["column"]))
    if spec_col is not None and spec_col.dtype == "int" and row["mode"] == "set":
        if dist is not None:
            issues.append(Issue(SWEEP.name, cell("distribution"), f"{spec_col.name} takes whole numbers: a "
                                                                  "distribution cannot set it"))
        bad = [v for v in values if not float(v).is_integer()]
        if bad:
            issues.append(Issue(SWEEP.name, cell("values"), f"{spec_col.name} takes whole numbers (got {bad[0]:g})"))
    if any(i.severity == "error" for i in issues):
        return None, issues
    ax = Axis(name, _text(row["part"]) or "1", row["combine"], row["sheet"], _text(row["key"]),
              _text(row["column"]), row["mode"], tuple(values), dist)
    return ax, issues


def _text(v) -> str:
    """A text cell as text ("" when blank: None, NaN or "")."""
    return str(v).strip() if is_given(v) else ""


def _distribution(row, cell, text: str) -> tuple[dict | None, list[Issue]]:
    name = row["distribution"]
    need = {"uniform": ("low", "high"), "normal": ("mean", "std"), "truncnormal": ("mean", "std")}[name]
    issues = [Issue(SWEEP.name, cell(c), f"a {name} distribution needs {c}") for c in (*need, "samples", "seed")
              if not is_given(row[c])]
    if text:
        issues.append(Issue(SWEEP.name, cell("values"), "give values or a distribution, not both"))
    for c in {"uniform": ("mean", "std"), "normal": ("low", "high"), "truncnormal": ()}[name]:
        if is_given(row[c]):
            issues.append(Issue(SWEEP.name, cell(c), f"a {name} distribution has no {c}: it is ignored", "warning"))
    lo, hi = (row[c] if is_given(row[c]) else None for c in ("low", "high"))
    if name != "normal" and lo is not None and hi is not None and not lo < hi:
        issues.append(Issue(SWEEP.name, cell("high"), f"high ({hi:g}) must be greater than low ({lo:g})"))
    if is_given(row["samples"]) and int(row["samples"]) > MAX_VALUES:
        issues.append(Issue(SWEEP.name, cell("samples"), f"{int(row['samples']):,} samples, more than {MAX_VALUES:,}"))
    if any(i.severity == "error" for i in issues):
        return None, issues
    dist = {"name": name, "low": lo if name != "normal" else None, "high": hi if name != "normal" else None,
            "mean": row["mean"] if name != "uniform" else None, "std": row["std"] if name != "uniform" else None,
            "samples": int(row["samples"]), "seed": int(row["seed"])}
    return dist, issues


# ----------------------------------------------------------------------------- scenarios


#: The value columns of a result row (sweep_rows.frame), in order.
METRICS = ("cost_usd", "nadir_hz", "nadir_t_s", "rocof_max_hz_s", "rocof_windowed_hz_s", "settling_s", "df_T_mhz",
           "shed_mw", "storage_cost_usd", "solve_s", "simulate_s", "total_s")
#: A result row's own columns: these before the axis columns, and the rest after them.
KEY_COLUMNS = ("scenario_id", "study")
ROW_COLUMNS = ("status", "message", *METRICS, "secure", "worker", "mgdispatch")
#: What an axis may not be named (lower case): a column of the results.
RESERVED_COLUMNS = frozenset(c.lower() for c in (*KEY_COLUMNS, *ROW_COLUMNS))


def _chains(axes: list[Axis], cell_of) -> tuple[list[list[Axis]], list[Issue]]:
    """The zip chains of one part, in order: an axis with ``combine = zip`` joins the chain of the
    row above (as many values), any other starts a chain; the chains combine as a grid."""
    chains: list[list[Axis]] = []
    issues = []
    for a in axes:
        if a.combine == "zip" and chains:
            prev = chains[-1][-1]
            if a.size != prev.size:
                issues.append(Issue(SWEEP.name, cell_of(a.name, "combine"),
                                    f"axis {a.name!r} zips with {prev.name!r} above it, but has {a.size} values "
                                    f"against {prev.size}"))
                continue
            chains[-1].append(a)
        else:
            if a.combine == "zip":
                issues.append(Issue(SWEEP.name, cell_of(a.name, "combine"), f"axis {a.name!r} is the first of part "
                                                                            f"{a.part!r}: there is no axis above "
                                                                            "to zip with", "warning"))
            chains.append([a])
    return chains, issues


def _combine(chains: list[list[Axis]]) -> list[dict[str, float]]:
    """The scenarios of one part: the chains' product, each chain's axes side by side."""
    return [{a.name: a.values[i] for c, i in zip(chains, combo) for a in c}
            for combo in itertools.product(*(range(c[0].size) for c in chains))]


def _overlaps(axes: list[Axis], cell_of) -> list[Issue]:
    """Two axes of one part changing the same value (the same sheet and column, the same key or "*")."""
    out, seen = [], []
    for a in axes:
        for b in seen:
            if (a.part, a.sheet, a.column) == (b.part, b.sheet, b.column) and (
                    a.sheet == "system" or "*" in (a.key, b.key) or a.key == b.key):
                out.append(Issue(SWEEP.name, cell_of(a.name, "column"), f"axis {a.name!r} changes {a.target}, which "
                                                                        f"axis {b.name!r} of the same part changes too"))
                break
        seen.append(a)
    return out


def fingerprint(case: Case) -> str:
    """A hash of everything in the case that can change a result: the settings and every plant sheet
    (not notes or provenance, not the study sheets)."""
    h = hashlib.sha256()
    h.update(json.dumps({k: case.settings[k] for k in sorted(case.settings)}, default=repr, sort_keys=True).encode())
    for name in sorted(case.tables):
        if name == "provenance" or name not in SHEETS:
            continue
        df = case.tables[name]
        df = df[[c for c in df.columns if c != "notes"]]
        h.update(name.encode())
        h.update(df.to_csv(float_format=repr).encode() if len(df) else b"")
    return h.hexdigest()


def scenario_id(case_fp: str, axes: dict[str, Axis], values: dict[str, float]) -> str:
    """16 hex digits of a hash of the case and of what the scenario sets (not the axis names)."""
    sets = sorted([axes[n].sheet, axes[n].key, axes[n].column, axes[n].mode, repr(float(v))] for n, v in values.items())
    return hashlib.sha256(json.dumps([case_fp, sets]).encode()).hexdigest()[:16]


def apply(case: Case, axes: dict[str, Axis], values: dict[str, float]) -> Case:
    """A copy of ``case`` with the scenario's values set (or scaled), each checked as the workbook's
    reader checks a cell (a number of the column's type and magnitude, within its bounds): a
    ValueError names the value that is not."""
    work = case.copy()
    for name, v in values.items():
        a = axes[name]
        spec = a.spec
        if a.sheet == "system":
            work.settings[a.column] = _checked(a, spec, a.column, work.settings[a.column], v)
            continue
        df = work.tables[a.sheet]
        for r in (list(df.index) if a.key == "*" else [a.key]):
            df.at[r, a.column] = _checked(a, spec, f"{a.column} of {r}", df.at[r, a.column], v)
    return work


def _checked(a: Axis, spec, what: str, old, v: float):
    if a.mode == "scale":
        if not is_given(old):
            raise ValueError(f"{a.sheet}!{what} is blank: there is nothing to scale")
        v = float(old) * v
    value, err, _ = convert(float(v), spec)
    if err:
        raise ValueError(f"{a.sheet}!{what} = {float(v):g}: {err}")
    return value


def scenario_problems(case: Case, axes: dict[str, Axis], values: dict[str, float], limits: Limits,
                      case0: bool = True) -> str:
    """Why the scenario cannot run ("" when it can): a value that is not one of its column (a bound,
    a whole number, a magnitude), a cross-sheet check of the case, the size limits (``case0``: the
    scenario builds a dynamics-aware LP, study 0 or security, so Case 0's LP size is one of them)."""
    try:
        work = apply(case, axes, values)
    except ValueError as exc:
        return str(exc)
    issues = check_case(work) + check_size(work, limits)
    if case0:
        lp = lp_size_issue(work.settings, Counts.of(work), "case0",
                           lambda k: work.locator.cell("system", k, "value"), limits)
        issues += [lp] if lp is not None else []
    return "; ".join(str(i) for i in issues if i.severity == "error")


def define_sweep(book: StudyBook, case: Case, limits: Limits | None = None, progress=None) -> SweepDefinition:
    """Check the study sheets by cell, count the scenarios against the limit, draw the
    distributions, expand the axes into scenarios and check each scenario on the case (WorkbookError
    listing every malformed row; a scenario that breaks a bound is ``invalid``).  ``progress`` (a
    callable taking a line) hears how the scenario checks go."""
    limits = limits or Limits.current()
    issues = list(book.issues)
    axes: list[Axis] = []
    for name, row in book.sweep.iterrows():
        if any(f[:2] == (SWEEP.name, name) for f in book.locator.failed) or not is_given(row["sheet"], row["column"]):
            continue  # a cell of the row is reported already (book.issues)
        ax, more = _axis_of(str(name), row, lambda c, nm=str(name): book.cell(nm, c), case)
        issues += more
        if ax is not None:
            axes.append(ax)
    issues += _overlaps(axes, book.cell)
    studies, more = _studies(book)
    issues += more
    f_min = book.settings.get("f_min")
    f_min = float(f_min) if f_min is not None else case.settings.get("f_min")
    if book.settings.get("f_min") is not None and not f_min < float(case.settings["f_nom"]):
        issues.append(Issue("study", book.locator.cell("study", "f_min", "value"),
                            f"f_min = {f_min:g} Hz must be below the case's f_nom = {case.settings['f_nom']:g} Hz"))
    if "security" in studies and not len(case.contingencies):
        issues.append(Issue("study", book.locator.cell("study", "studies", "value"),
                            "the security study needs contingencies; the case has none"))
    if any(i.severity == "error" for i in issues):
        raise WorkbookError(issues, path=book.path)
    parts: dict[str, list[list[str]]] = {}  # part -> its zip chains, as axis names
    for part in dict.fromkeys(a.part for a in axes):
        chains, more = _chains([a for a in axes if a.part == part], book.cell)
        issues += more
        parts[part] = [[a.name for a in c] for c in chains]
    chain_of = {n: i for i, c in enumerate((c for cs in parts.values() for c in cs), 1) for n in c}
    sizes = {a.name: a.size for a in axes}
    count = sum(math.prod(sizes[c[0]] for c in chains) for chains in parts.values())  # before anything is drawn
    cap, own = limits.sweep_scenarios, book.settings.get("max_scenarios")
    if own is not None and int(own) < cap:
        cap = int(own)
    if count > cap:
        where = book.locator.cell("study", "max_scenarios", "value") if cap == own else None
        issues.append(Issue("study" if where else SWEEP.name, where,
                            f"the sweep makes {count:,} scenarios, more than the limit of {cap:,}"
                            + ("" if where else f"; {how_to_raise('sweep_scenarios')}")))
    if any(i.severity == "error" for i in issues):
        raise WorkbookError(issues, path=book.path)
    axes = [replace(a, chain=chain_of[a.name], values=tuple(draw(a.distribution)) if a.distribution else a.values)
            for a in axes]
    by_name = {a.name: a for a in axes}
    combos = [(part, v) for part, chains in parts.items()
              for v in _combine([[by_name[n] for n in c] for c in chains])]
    fp = fingerprint(case)
    scenarios, seen = [], set()
    t0 = time.perf_counter()
    for n, (part, values) in enumerate(combos):
        sid = scenario_id(fp, by_name, values)
        if sid in seen:  # the same values reached twice (two parts, or a list repeating a value): run once
            continue
        seen.add(sid)
        scenarios.append(Scenario(sid, part, values, scenario_problems(case, by_name, values, limits,
                                                                        case0=bool({"0", "security"} & set(studies)))))
        if progress and (n + 1) % 500 == 0:
            progress(f"checked {n + 1:,} of {len(combos):,} scenarios ({time.perf_counter() - t0:.0f} s)")
    warnings = [i for i in issues if i.severity == "warning"]
    return SweepDefinition(book.name, book, case, axes, scenarios, studies, f_min, fp, warnings)


def check_study(path, solver: str | None = None, limits: Limits | None = None, progress=None) -> SweepDefinition:
    """The definition of the study workbook ``path`` checked as ``mgdispatch sweep --check`` (and
    ``mgdispatch validate``) checks it: the study sheets by cell, the case workbook they name (with
    ``solver`` as its system.solver when given: part of every scenario's id), every scenario applied
    to the case; WorkbookError listing every problem."""
    book, case = read_study(path, limits)
    if solver:
        case.settings["solver"] = solver
        bad = [i for i in check_solver_settings(case) if i.severity == "error"]
        if bad:
            raise WorkbookError(bad, path=str(path))
    return define_sweep(book, case, limits=limits, progress=progress)


def _studies(book: StudyBook) -> tuple[list[str], list[Issue]]:
    text = str(book.settings.get("studies") or "").strip()
    got = [s.strip().lower() for s in re.split(r"[,;]", text) if s.strip()]
    bad = [s for s in got if s not in STUDIES]
    if bad or not got:
        return [], [Issue("study", book.locator.cell("study", "studies", "value"),
                          f"studies must be a comma list of {', '.join(STUDIES)} (got {text!r})")]
    return [s for s in STUDIES if s in got], []
