"""``mgdispatch compare A B``: what changed between two workbooks and what it did (docs/compare.md).

Each side is a workbook, whose case studies are run here (:func:`mgdispatch.studies.run.run_cases`,
the cases ``cases`` names, as ``mgdispatch run --case``), or a run folder of ``mgdispatch run`` or
``report``, read back and not solved again (its summary.json, and its results.xlsx for the echoed
inputs and Case 0's trajectories).  Both sides go through one reader (:meth:`Findings.from_json` on
summary.json's contents; a side run here is first written to that text and read back), so a run
folder and a fresh run of the same workbook give the same numbers.  The folder, by default
``reports/compare_<A>_vs_<B>``::

    report.html, report.md   what changed in the workbook (mgdispatch.data.diff: per sheet, rows by
                             key, each value by its cell) and what it did: per case its cost and other
                             headline quantities of summary.json's ``cases``, the frequency per
                             generator, Case 0's dispatch per unit and set-point interval, the
                             security verdicts per strategy and scenario; A, B and B - A side by side
    summary.json             {"mgdispatch", "compare": Comparison.to_json()}
    results.xlsx             one sheet per table (compare_<key>), strings stored as text

What one side lacks (a case, a security study, the echoed inputs) is said in the report's notes, and
the rest compared.  Written as the run's report is (:mod:`.write`): assembled in a hidden staging
folder beside the target, then swapped in; a target holding anything but these entries, or holding
either side, is refused.
"""
from __future__ import annotations

import json
import math
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from .. import __version__
from .._fs import json_text, make_staging, ordinary_permissions, swap_in, why_unwritable, write_json
from ..data.diff import (RESULTS, RUN_FOLDER, SUMMARY, WORKBOOK, Inputs, WorkbookDiff, diff_inputs, inputs_of_case,
                         inputs_of_results, is_number, no_echo, side_kind)
from ..data.validate import read_case
from ..data.xlsx import read_raw, sheet_names
from ..errors import Issue, WorkbookError
from ..stages import Progress, Stages
from ..studies.paper.names import CASE_NAMES
from ..studies.run import RunSummary, run_cases, trajectory_sheets
from .render import Page, Section, write_page, write_tables_xlsx
from .tables import Col, Table
from .write import ReportError, check_target

#: The entries a comparison folder holds.
COMPARE_ENTRIES = frozenset({"report.html", "report.md", "summary.json", "results.xlsx"})
#: A run folder's summary.json larger than this is refused (a run's is a few kB; a security run's tens).
SUMMARY_MAX_MIB = 64
#: The case-level quantities of summary.json's ``cases.<k>`` compared, with their units, in report
#: order (a case has those of its kind: a simulated case, Case 0's LP alone, the standard OPF alone).
CASE_QUANTITIES = (("cost_usd", "$"), ("cost_lp_usd", "$"), ("objective", "-"), ("penalty_usd", "$"),
                   ("storage_cost_usd", "$"), ("ufls_cost_usd", "$"), ("cost_usd_per_h", "$/h"),
                   ("losses_MW", "MW"), ("status", "-"), ("opf_status", "-"))
#: The lowest of the generators' nadirs, beside them (studies.case_summary.FrequencyMetrics.lowest_nadir_hz).
LOWEST_NADIR = ("lowest_nadir_hz", "Hz")
#: The per-generator quantities of ``cases.<k>`` compared (generator -> value in the file).
GENERATOR_QUANTITIES = (("nadir_hz", "Hz"), ("nadir_t_s", "s"), ("rocof_max_hz_s", "Hz/s"), ("df_T_mhz", "mHz"),
                        ("settling_s", "s"), ("P_g_MW", "MW"), ("Q_g_MVAr", "MVAr"))
#: Where summary.json's top-level savings and the security study's cost sit in the case column.
SAVINGS_CASE, SECURITY_CASE = "0 against 1", "security"
#: The strategy of the security study's own scenarios (its baselines are the cases "0", "1", "2").
SECURED = "secure"
#: The trajectories of Case 0 that hold its dispatch (studies.run.trajectory_sheets).
CASE0_SHEET = "sim_case0"
_COLUMN = re.compile(r"^(P_r|P_m)\[(.*)\]$")


def default_compare_out(a: str | Path, b: str | Path) -> Path:
    """``reports/compare_<A>_vs_<B>``: each side's file stem or folder name."""
    def name(p: Path) -> str:
        p = p.resolve() if p.name in ("", ".", "..") else p
        return p.name if p.is_dir() else p.stem

    return Path("reports") / f"compare_{name(Path(a))}_vs_{name(Path(b))}"


def _num(v: Any) -> float | None:
    """A finite number of a summary (None otherwise: a run folder is untrusted, its integers may not fit)."""
    if not is_number(v):
        return None
    try:
        x = float(v)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class Verdict:
    """One scenario under one strategy, as the security study judged it in the simulation."""

    secure: bool | None
    nadir_hz: float | None
    shed_mw: float | None


@dataclass(frozen=True)
class Findings:
    """What one side's run found, as compared: per case its quantities (name -> value; a per-generator
    quantity: generator -> value), the savings, Case 0's dispatch per (generator, interval) as (set-point,
    mean simulated P_m) [MW] over ``intervals`` [s], and the security study's verdicts per (strategy,
    scenario) with its cost (None: no security study)."""

    cases: dict[str, dict[str, Any]]
    savings_pct: float | None = None
    dispatch: dict[tuple[str, int], tuple[float, float]] | None = None
    intervals: tuple[tuple[float, float], ...] = ()
    verdicts: dict[tuple[str, str], Verdict] | None = None
    cost_of_security_usd: float | None = None
    version: str | None = None  # the mgdispatch that ran it

    @classmethod
    def from_json(cls, data: dict[str, Any], case0: pd.DataFrame | None = None) -> "Findings":
        """From summary.json's contents (mgdispatch.studies.run.RunSummary.to_json), leniently: what the file
        lacks or holds in another type is absent; ``case0``: Case 0's trajectories (the ``sim_case0`` sheet,
        ``t`` a column), for its dispatch."""
        cases: dict[str, dict[str, Any]] = {}
        blocks = data.get("cases")
        for k, block in (blocks.items() if isinstance(blocks, dict) else ()):
            if not isinstance(block, dict):
                continue
            q: dict[str, Any] = {}
            for name, _ in CASE_QUANTITIES:
                v = block.get(name)
                if isinstance(v, str) or _num(v) is not None:
                    q[name] = v if isinstance(v, str) else _num(v)
            for name, _ in GENERATOR_QUANTITIES:
                v = block.get(name)
                if isinstance(v, dict):
                    q[name] = {str(g): _num(x) for g, x in v.items()}
            nadirs = [x for x in q.get("nadir_hz", {}).values() if x is not None]
            if nadirs:
                q[LOWEST_NADIR[0]] = min(nadirs)
            cases[str(k)] = q
        dispatch, intervals = _dispatch(case0, data.get("case_info")) if "0" in cases else (None, ())
        verdicts, cost = None, None
        sec = data.get("security")
        if isinstance(sec, dict):
            verdicts = {}
            base = sec.get("baselines")
            runs = [(SECURED, sec.get("scenarios"))] + list(base.items() if isinstance(base, dict) else ())
            for strategy, outcomes in runs:
                for o in (outcomes if isinstance(outcomes, list) else ()):
                    if isinstance(o, dict) and "id" in o:
                        secure = o.get("secure")
                        verdicts[(str(strategy), str(o["id"]))] = Verdict(
                            secure if isinstance(secure, bool) else None, _num(o.get("nadir_hz")), _num(o.get("shed_mw")))
            cost = _num(sec.get("cost_of_security_usd"))
        version = data.get("mgdispatch")
        return cls(cases, _num(data.get("savings_pct")), dispatch, intervals, verdicts, cost,
                   version if isinstance(version, str) else None)


def _dispatch(frame: pd.DataFrame | None, info: Any) -> tuple[dict | None, tuple]:
    """Case 0's set-point and mean simulated P_m [MW] per generator and set-point interval, from its
    trajectories (pu on the fast grid) and the summary's case_info (S_base, horizon, intervals)."""
    if frame is None or not isinstance(info, dict) or "t" not in frame.columns:
        return None, ()
    S_base, T, n = _num(info.get("S_base_MVA")), _num(info.get("horizon_s")), _num(info.get("setpoint_intervals"))
    if not (S_base and T and n and n == int(n) and 0 < n <= 10_000):
        return None, ()
    n = int(n)
    t = pd.to_numeric(frame["t"], errors="coerce").to_numpy(dtype=float)
    dt = T / n
    intervals = tuple((j * dt, (j + 1) * dt) for j in range(n))
    out: dict[tuple[str, int], tuple[float, float]] = {}
    gens = list(dict.fromkeys(m.group(2) for c in frame.columns if (m := _COLUMN.match(str(c)))))
    for g in gens:
        if f"P_r[{g}]" not in frame.columns or f"P_m[{g}]" not in frame.columns:
            continue
        p_r = pd.to_numeric(frame[f"P_r[{g}]"], errors="coerce").to_numpy(dtype=float)
        p_m = pd.to_numeric(frame[f"P_m[{g}]"], errors="coerce").to_numpy(dtype=float)
        for j, (a, b) in enumerate(intervals):
            inside = (t >= a - 1e-9) & (t < b - 1e-9)
            if inside.any():
                out[(g, j)] = (float(p_r[inside].mean()) * S_base, float(p_m[inside].mean()) * S_base)
    return out, intervals


@dataclass
class Side:
    """One side of the comparison: its path and kind, its inputs (None: a run folder that echoes none),
    what its run found, and the run made here (None for a run folder)."""

    path: Path
    kind: str
    inputs: Inputs | None
    findings: Findings
    summary: RunSummary | None = field(default=None, repr=False)

    def to_json(self) -> dict[str, Any]:
        return {"path": str(self.path), "kind": self.kind, "solved_here": self.summary is not None,
                "mgdispatch": self.findings.version}


def workbook_side(path: Path, cases: str, solver: str | None, stages: Stages) -> Side:
    """A workbook read and its case studies run here; its findings read from the summary's JSON text."""
    case = read_case(path, stages=stages)
    summary = run_cases(path, cases=cases, solver=solver, stages=stages, case=case)
    data = json.loads(json_text(summary.to_json()))
    case0 = trajectory_sheets(summary.results).get(CASE0_SHEET)
    findings = Findings.from_json(data, None if case0 is None else case0.reset_index())
    return Side(path, WORKBOOK, inputs_of_case(case, str(path), sheet_names(path)), findings, summary)


def folder_side(path: Path, stages: Stages) -> Side:
    """A run folder read back: summary.json, and results.xlsx's echoed inputs and Case 0's trajectories."""
    file = path / SUMMARY
    with stages("read", str(path)):
        if file.stat().st_size > SUMMARY_MAX_MIB * 1024 * 1024:
            raise WorkbookError([Issue(None, None, f"larger than {SUMMARY_MAX_MIB} MiB: not a run's summary")],
                                path=str(file))
        try:
            data = json.loads(file.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise WorkbookError([Issue(None, None, f"not a JSON summary ({exc})")], path=str(file)) from None
        if not isinstance(data, dict) or not isinstance(data.get("cases"), dict):
            raise WorkbookError([Issue(None, None, "no cases block: not the summary of mgdispatch run or report "
                                                   "(a sweep, mpc or commit folder is not compared)")],
                                path=str(file))
        raw = read_raw(path / RESULTS)
    sheet = raw.sheets.get(CASE0_SHEET)
    case0 = pd.DataFrame.from_records([vals for _, vals in sheet.rows], columns=list(sheet.header)) if sheet else None
    return Side(path, RUN_FOLDER, inputs_of_results(raw, str(path)), Findings.from_json(data, case0))


@dataclass(frozen=True)
class QuantityDiff:
    """One quantity of one case on both sides (``generator`` None: of the case), and B - A."""

    case: str
    quantity: str
    unit: str
    a: Any
    b: Any
    generator: str | None = None

    @property
    def difference(self) -> float | None:
        return self.b - self.a if is_number(self.a) and is_number(self.b) else None

    @property
    def difference_pct(self) -> float | None:
        d = self.difference
        return None if d is None or not self.a else 100.0 * d / abs(self.a)

    def to_json(self) -> dict[str, Any]:
        return {"case": self.case, "quantity": self.quantity, "generator": self.generator, "unit": self.unit,
                "a": self.a, "b": self.b, "difference": self.difference, "difference_pct": self.difference_pct}


@dataclass(frozen=True)
class DispatchDiff:
    """Case 0's dispatch of one generator in one set-point interval [MW] on both sides."""

    generator: str
    start_s: float
    end_s: float
    setpoint_a: float | None
    setpoint_b: float | None
    p_m_a: float | None
    p_m_b: float | None

    @staticmethod
    def _d(a, b):
        return None if a is None or b is None else b - a

    def to_json(self) -> dict[str, Any]:
        return {"generator": self.generator, "start_s": self.start_s, "end_s": self.end_s,
                "setpoint_MW_a": self.setpoint_a, "setpoint_MW_b": self.setpoint_b,
                "setpoint_MW_difference": self._d(self.setpoint_a, self.setpoint_b),
                "P_m_mean_MW_a": self.p_m_a, "P_m_mean_MW_b": self.p_m_b,
                "P_m_mean_MW_difference": self._d(self.p_m_a, self.p_m_b)}


@dataclass(frozen=True)
class VerdictDiff:
    """One scenario under one strategy on both sides (a side without it: None)."""

    strategy: str
    scenario: str
    a: Verdict | None
    b: Verdict | None

    @property
    def changed(self) -> bool:
        return (self.a is None) != (self.b is None) or (self.a is not None and self.a.secure != self.b.secure)

    def to_json(self) -> dict[str, Any]:
        def one(v):
            return None if v is None else {"secure": v.secure, "nadir_hz": v.nadir_hz, "shed_mw": v.shed_mw}

        return {"strategy": self.strategy, "scenario": self.scenario, "a": one(self.a), "b": one(self.b),
                "verdict_changed": self.changed}


@dataclass
class Comparison:
    """What :func:`compare` found and wrote: the sides, the inputs' diff (None: a side echoes no inputs),
    the results side by side, the notes on what could not be compared, the folder and its files."""

    a: Side
    b: Side
    inputs: WorkbookDiff | None
    quantities: list[QuantityDiff]
    dispatch: list[DispatchDiff]
    verdicts: list[VerdictDiff]
    notes: list[str]
    out: Path | None = None
    files: list[Path] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)

    def quantity(self, case: str, quantity: str, generator: str | None = None) -> QuantityDiff | None:
        return next((q for q in self.quantities if (q.case, q.quantity, q.generator) == (case, quantity, generator)),
                    None)

    def to_json(self) -> dict[str, Any]:
        """The ``compare`` block of summary.json."""
        return {"a": self.a.to_json(), "b": self.b.to_json(),
                "inputs": None if self.inputs is None else self.inputs.to_json(),
                "cases": [q.to_json() for q in self.quantities], "dispatch": [d.to_json() for d in self.dispatch],
                "security": [v.to_json() for v in self.verdicts], "notes": list(self.notes)}


def _case_order(keys) -> list[str]:
    """The paper's cases in their order, then any other (opf) by name."""
    return [k for k in CASE_NAMES if k in keys] + sorted(k for k in keys if k not in CASE_NAMES)


def compare_findings(a: Findings, b: Findings, label_a: str = "A", label_b: str = "B",
                     security_asked: bool = False) -> tuple[list[QuantityDiff], list[DispatchDiff], list[VerdictDiff],
                                                            list[str]]:
    """The results of two sides side by side, and the notes on what one side lacks."""
    notes: list[str] = []
    if a.version != b.version:
        notes.append(f"{label_a} was run by mgdispatch {a.version or '(not named)'}, {label_b} by "
                     f"{b.version or '(not named)'}: a difference may come from the versions as well.")
    qs: list[QuantityDiff] = []
    for k in _case_order(set(a.cases) | set(b.cases)):
        if k not in a.cases or k not in b.cases:
            notes.append(f"Case {k} is only in {label_a if k in a.cases else label_b}: not compared.")
            continue
        ca, cb = a.cases[k], b.cases[k]
        for name, unit in (*CASE_QUANTITIES, LOWEST_NADIR):
            if name in ca or name in cb:
                qs.append(QuantityDiff(k, name, unit, ca.get(name), cb.get(name)))
        for name, unit in GENERATOR_QUANTITIES:
            ga, gb = ca.get(name, {}), cb.get(name, {})
            for g in dict.fromkeys([*ga, *gb]):
                qs.append(QuantityDiff(k, name, unit, ga.get(g), gb.get(g), g))
    if a.savings_pct is not None or b.savings_pct is not None:
        qs.append(QuantityDiff(SAVINGS_CASE, "savings_pct", "%", a.savings_pct, b.savings_pct))
    dispatch: list[DispatchDiff] = []
    if a.dispatch is not None and b.dispatch is not None:
        if [tuple(round(x, 9) for x in iv) for iv in a.intervals] != [tuple(round(x, 9) for x in iv)
                                                                     for iv in b.intervals]:
            notes.append("Case 0's set-point intervals differ between the sides: its dispatch is not compared.")
        else:
            gens = list(dict.fromkeys(g for g, _ in [*a.dispatch, *b.dispatch]))
            for g in gens:
                for j, (t0, t1) in enumerate(a.intervals):
                    da, db = a.dispatch.get((g, j), (None, None)), b.dispatch.get((g, j), (None, None))
                    dispatch.append(DispatchDiff(g, t0, t1, da[0], db[0], da[1], db[1]))
    elif "0" in a.cases and "0" in b.cases:
        lacking = [lbl for lbl, f in ((label_a, a), (label_b, b)) if f.dispatch is None]
        notes.append(f"Case 0's dispatch: {' and '.join(lacking)} hold no simulated Case 0 trajectories "
                     f"({CASE0_SHEET}): not compared.")
    verdicts: list[VerdictDiff] = []
    if a.verdicts is not None and b.verdicts is not None:
        for key in dict.fromkeys([*a.verdicts, *b.verdicts]):
            verdicts.append(VerdictDiff(*key, a.verdicts.get(key), b.verdicts.get(key)))
        qs.append(QuantityDiff(SECURITY_CASE, "cost_of_security_usd", "$", a.cost_of_security_usd,
                               b.cost_of_security_usd))
    elif a.verdicts is not None or b.verdicts is not None or security_asked:
        for lbl, f in ((label_a, a), (label_b, b)):
            if f.verdicts is None:
                notes.append(f"{lbl} holds no security study: the security verdicts are not compared "
                             "(a run folder of --case security would hold one).")
    return qs, dispatch, verdicts, notes


def _yes(v: bool | None) -> str | None:
    return None if v is None else ("yes" if v else "no")


def _sheets_table(d: WorkbookDiff) -> Table:
    rows = []
    for s in d.sheets:
        rows.append([s.sheet, s.kind, _yes(s.in_a), _yes(s.in_b), s.rows_a, s.rows_b, len(s.changed), len(s.added),
                     len(s.removed)])
    for name in d.only_a:
        if not any(s.sheet == name for s in d.sheets):
            rows.append([name, "not a case sheet", "yes", "no", None, None, None, None, None])
    for name in d.only_b:
        if not any(s.sheet == name for s in d.sheets):
            rows.append([name, "not a case sheet", "no", "yes", None, None, None, None, None])
    note = ("Every case sheet of the schema, compared as read (defaults filled in): rows by their key, numbers "
            "equal within a relative 1e-12. A sheet that is not a case sheet is listed only when one file lacks it.")
    if not d.sheets_known:
        note += " A run folder echoes every case sheet (one the workbook lacked as an empty one): in A, in B are not known."
    return Table("sheets", "Sheets", [Col("sheet"), Col("kind"), Col("in A"), Col("in B"), Col("rows A", ".0f"),
                                      Col("rows B", ".0f"), Col("values changed", ".0f"), Col("rows added", ".0f"),
                                      Col("rows removed", ".0f")], rows, note)


def _cells_table(d: WorkbookDiff) -> Table:
    rows = [[c.sheet, c.key, c.column, c.unit, c.cell or c.cell_a, c.a, c.b, c.difference] for c in d.changed]
    return Table("cells", "Values changed", [Col("sheet"), Col("key"), Col("column"), Col("unit"), Col("cell"),
                                             Col("A", ".10g", "(blank)"), Col("B", ".10g", "(blank)"),
                                             Col("B - A", "+.6g")], rows,
                 "The cell is B's (A's where B's value is its default); a setting's key is its name and its column "
                 "value. No cell for a run folder: the key and column name the value.")


def _rows_table(d: WorkbookDiff) -> Table:
    def text(values: dict[str, Any]) -> str:
        return "; ".join(f"{k} = {Col('', '.10g').text(v)}" for k, v in values.items())

    rows = [[r.sheet, r.key, r.change, r.cell, text(r.values)] for r in [*d.added, *d.removed]]
    return Table("rows", "Rows added and removed", [Col("sheet"), Col("key"), Col("change"), Col("row"),
                                                    Col("values")], rows,
                 "Rows are matched by their key, so a row moved or renumbered is neither; the row is B's for an "
                 "added one, A's for a removed one.")


def _case_label(k: str) -> str:
    return f"{k}: {CASE_NAMES[k]}" if k in CASE_NAMES else k


def _quantity_cols(first: list[Col]) -> list[Col]:
    return [*first, Col("unit"), Col("A", ".6g"), Col("B", ".6g"), Col("B - A", "+.4g"), Col("B - A [%]", "+.2f")]


def _cases_table(qs: list[QuantityDiff]) -> Table:
    rows = [[_case_label(q.case), q.quantity, q.unit, q.a, q.b, q.difference, q.difference_pct]
            for q in qs if q.generator is None]
    return Table("cases", "Cases", _quantity_cols([Col("case"), Col("quantity")]), rows,
                 "summary.json's quantities per case (its cases block; savings_pct and the security study's cost "
                 "from the top level): A, B and B - A, relative to |A| in %. cost_usd is the simulated cost.")


def _generators_table(qs: list[QuantityDiff]) -> Table:
    rows = [[_case_label(q.case), q.generator, q.quantity, q.unit, q.a, q.b, q.difference, q.difference_pct]
            for q in qs if q.generator is not None]
    return Table("generators", "Per generator", _quantity_cols([Col("case"), Col("generator"), Col("quantity")]),
                 rows, "Each case's frequency metrics (simulated) and the standard OPF's dispatch, per generator.")


def _dispatch_table(ds: list[DispatchDiff]) -> Table:
    def d(a, b):
        return None if a is None or b is None else b - a

    rows = [[x.generator, f"{x.start_s:g}-{x.end_s:g}", x.setpoint_a, x.setpoint_b, d(x.setpoint_a, x.setpoint_b),
             x.p_m_a, x.p_m_b, d(x.p_m_a, x.p_m_b)] for x in ds]
    return Table("dispatch", "Case 0: dispatch per unit and set-point interval",
                 [Col("generator"), Col("interval [s]"), Col("set-point A [MW]", ".4f"), Col("set-point B [MW]", ".4f"),
                  Col("set-point B - A [MW]", "+.4f"), Col("mean P_m A [MW]", ".4f"), Col("mean P_m B [MW]", ".4f"),
                  Col("mean P_m B - A [MW]", "+.4f")], rows,
                 "The dynamics-aware OPF's set-point P_r of each generator in each set-point interval, and the "
                 "simulated mechanical power averaged over it (results.xlsx sim_case0).")


def _verdicts_table(vs: list[VerdictDiff]) -> Table:
    def strategy(s: str) -> str:
        return "secured dispatch" if s == SECURED else f"Case {_case_label(s)}"

    rows = []
    for v in vs:
        a, b = v.a or Verdict(None, None, None), v.b or Verdict(None, None, None)
        nd = None if a.nadir_hz is None or b.nadir_hz is None else b.nadir_hz - a.nadir_hz
        rows.append([strategy(v.strategy), v.scenario, _yes(a.secure), _yes(b.secure),
                     "changed" if v.changed else "same", a.nadir_hz, b.nadir_hz, nd, a.shed_mw, b.shed_mw])
    return Table("security", "Security verdicts", [Col("strategy"), Col("scenario"), Col("secure in A"),
                                                   Col("secure in B"), Col("verdict"), Col("nadir A [Hz]", ".4f"),
                                                   Col("nadir B [Hz]", ".4f"), Col("B - A [Hz]", "+.4f"),
                                                   Col("shed A [MW]", ".3f"), Col("shed B [MW]", ".3f")], rows,
                 "Every scenario of the security study (the base case and each contingency), judged in the "
                 "simulation under the secured dispatch and under each case's set-points.")


def build_tables(c: Comparison) -> list[Table]:
    """The comparison's tables, in page order (the inputs' only where both sides hold inputs)."""
    tables = []
    if c.inputs is not None:
        tables += [_sheets_table(c.inputs), _cells_table(c.inputs), _rows_table(c.inputs)]
    tables += [_cases_table(c.quantities), _generators_table(c.quantities)]
    if c.dispatch:
        tables.append(_dispatch_table(c.dispatch))
    if c.verdicts:
        tables.append(_verdicts_table(c.verdicts))
    if c.notes:
        tables.append(Table("notes", "Not compared", [Col("note")], [[n] for n in c.notes]))
    return tables


def _side_text(tag: str, s: Side) -> str:
    how = "run here" if s.summary is not None else "read back, not solved again"
    return f"{tag}: {s.path.name} ({s.kind}, {how})"


def intro(c: Comparison) -> str:
    """The paragraph under the title (plain text: each renderer escapes it)."""
    text = f"{_side_text('A', c.a)}; {_side_text('B', c.b)}. "
    d = c.inputs
    if d is None:
        text += "The inputs are not compared (see the notes). "
    elif d.same:
        text += "The inputs are the same. "
    else:
        text += (f"Inputs: {len(d.changed)} value(s) changed, {len(d.added)} row(s) added, {len(d.removed)} "
                 "removed")
        text += "".join(f"; sheets only in {t}: {', '.join(names)}" for t, names in (("A", d.only_a), ("B", d.only_b))
                        if names) + ". "
    cost = [q for q in c.quantities if q.quantity == "cost_usd" and q.generator is None and q.difference is not None]
    if cost:
        text += "Cost: " + ", ".join(f"Case {q.case} ${q.a:.4f} to ${q.b:.4f}" for q in cost) + "."
    return text.strip()


def build_page(c: Comparison) -> tuple[Page, list[Table]]:
    tables = build_tables(c)
    by = {t.key: t for t in tables}
    sections = (Section("What changed in the workbook", tuple(by[k] for k in ("sheets", "cells", "rows") if k in by)),
                Section("What it did", tuple(by[k] for k in ("cases", "generators", "dispatch", "security")
                                             if k in by)),
                Section("Notes", tuple(by[k] for k in ("notes",) if k in by)))
    page = Page(f"mgdispatch compare: {c.a.path.name} and {c.b.path.name}", intro(c), sections, "mgdispatch compare",
                ("report.md", "summary.json", "results.xlsx"))
    return page, tables


def write_compare(c: Comparison, folder: Path) -> list[Path]:
    """report.md, report.html, summary.json and results.xlsx of ``c`` into ``folder`` (the staging folder)."""
    page, tables = build_page(c)
    files = write_page(folder, page, {}, prefix="compare_")
    files.append(write_json(folder / "summary.json", {"mgdispatch": __version__, "compare": c.to_json()}))
    files.append(write_tables_xlsx(folder / "results.xlsx", tables, prefix="compare_"))
    ordinary_permissions(files)
    return files


def _check_out(target: Path, sides: list[Path]) -> None:
    """:func:`check_target` for each side, and no run folder replaced: the target is neither side nor
    inside one."""
    for p in sides:
        if p.is_dir():
            if target.resolve() == p.resolve():
                raise ReportError(f"{target} is the run folder compared; choose another --out")
            check_target(target, p / SUMMARY, COMPARE_ENTRIES)
            if p.resolve() in target.resolve().parents:
                raise ReportError(f"{target} is inside the run folder {p}; choose another --out")
        else:
            check_target(target, p, COMPARE_ENTRIES)


def compare(a: str | Path, b: str | Path, out: str | Path | None = None, cases: str = "all",
            solver: str | None = None, progress: Progress | None = None) -> Comparison:
    """Compare A and B (each a workbook, run here with ``cases`` as ``mgdispatch run --case``, or a run
    folder, read back) and write the folder ``out`` (default :func:`default_compare_out`), replaced as a
    whole; a path that is neither, or an ``out`` that holds other files or either side, is refused."""
    stages = Stages(progress)
    pa, pb = Path(a), Path(b)
    kinds = [side_kind(pa), side_kind(pb)]  # before anything runs
    target = Path(out) if out is not None else default_compare_out(pa, pb)
    if target.name in ("", ".."):
        target = target.resolve()
    _check_out(target, [pa, pb])
    new_parent = not target.parent.exists()
    try:
        tmp = make_staging(target)
    except OSError as exc:
        raise ReportError(f"cannot write the comparison to {target}: {why_unwritable(target.parent, exc)}") from None
    try:
        sides = [workbook_side(p, cases, solver, stages.sub(tag)) if kind == WORKBOOK else folder_side(p, stages.sub(tag))
                 for p, kind, tag in ((pa, kinds[0], "a"), (pb, kinds[1], "b"))]
        side_a, side_b = sides
        notes = [f"{tag}: {no_echo(s.path)}." for tag, s in (("A", side_a), ("B", side_b)) if s.inputs is None]
        diff = None if side_a.inputs is None or side_b.inputs is None else diff_inputs(side_a.inputs, side_b.inputs)
        qs, dispatch, verdicts, more = compare_findings(side_a.findings, side_b.findings,
                                                        security_asked=str(cases).strip().lower() == "security")
        c = Comparison(side_a, side_b, diff, qs, dispatch, verdicts, notes + more, target)
        with stages("write", str(target)) as st:
            files = write_compare(c, tmp)
            _check_out(target, [pa, pb])  # again: the folder may have changed during the run
            swap_in(tmp, target)
            c.files = [target / f.relative_to(tmp) for f in files]
            st.detail = f"{len(files)} files"
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if new_parent:
            try:
                target.parent.rmdir()
            except OSError:
                pass
        raise
    c.timings_s = dict(stages.timings_s)
    return c

