"""The report's tables, built once from the run's numbers and rendered to HTML, Markdown and Excel.

A :class:`Table` holds raw values and a format per column (:class:`Col`); the renderers
(:mod:`mgdispatch.report.render`) and results.xlsx read the same rows.  A new report table is a
function here returning a Table, listed in :func:`build_tables` and in a section of
:data:`mgdispatch.report.render.SECTIONS`.
"""
from __future__ import annotations

import hashlib
import math
import platform
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import __version__
from ..data.case import Case
from ..data.schema import SHEETS
from ..data.profiles import slow_of_fast, slow_times
from ..studies.metrics import trajectory_cost
from ..studies.paper import PUBLISHED_COST_USD, PUBLISHED_SAVINGS_PCT
from ..studies.run import RunSummary
from ..versions import DEPENDENCIES, version

#: A calibrated case further than this (relative) from its published cost is flagged "off target"
#: (mgdispatch.studies.calibrate fits Case 2 within 0.1 % and Case 1 within 0.5 %).
OFF_TARGET = 0.005


@dataclass(frozen=True)
class Col:
    """A table column: header (with unit), Python format spec for numbers, text for a missing value."""

    label: str
    fmt: str = ""  # "" = str(); else e.g. ".4f"
    missing: str = "-"

    def text(self, v: Any) -> str:
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return self.missing
        if self.fmt and isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool):
            return format(float(v), self.fmt)
        return str(v)


@dataclass
class Table:
    """Rows of raw values with column formats; ``key`` names the results.xlsx sheet ``report_<key>``."""

    key: str
    title: str
    columns: list[Col]
    rows: list[list[Any]]
    note: str = ""

    @property
    def labels(self) -> list[str]:
        return [c.label for c in self.columns]

    def frame(self) -> pd.DataFrame:
        return pd.DataFrame(self.rows, columns=self.labels)

    def text_rows(self) -> list[list[str]]:
        return [[c.text(v) for c, v in zip(self.columns, row)] for row in self.rows]


def interval_costs(case: Case, cr) -> list[tuple[float, float, float]]:
    """(start s, end s, cost $) of the case's simulated P_m in each set-point interval of T^S;
    they add up to ``cr.cost_usd`` (the same sum over the fast grid, split by interval)."""
    which = slow_of_fast(case)
    starts = slow_times(case)
    dt_S = float(case.settings["dt_S"])
    return [(float(a), float(a + dt_S), trajectory_cost(case, cr.grid.P_m[which == j])) for j, a in enumerate(starts)]


def calibrated_cases(case: Case) -> dict[str, str]:
    """Case key -> the setting calibrated to its published cost (from the provenance: a
    ``calibrated: ... Case k cost ...`` source, as written by ``mgdispatch calibrate``)."""
    prov = case.provenance_table()
    out: dict[str, str] = {}
    for _, r in prov[prov["kind"] == "calibrated"].iterrows():
        m = re.search(r"case\s*(\d)\s+cost", str(r["source"]), flags=re.I)
        if m:
            name = r["key"] if r["sheet"] == "system" else f"{r['sheet']}.{r['key']}.{r['column']}"
            out.setdefault(m.group(1), name)
    return out


@dataclass(frozen=True)
class CostRow:
    """One case's cost against the paper's: what the cost table and the CLI show."""

    key: str
    name: str
    cost_usd: float
    interval_costs_usd: tuple[float, ...]
    paper_usd: float | None
    status: str  # "predicted", or "calibrated (<setting>)", possibly ", off target"

    @property
    def diff_usd(self) -> float | None:
        return None if not self.paper_usd else self.cost_usd - self.paper_usd

    @property
    def diff_pct(self) -> float | None:
        return None if not self.paper_usd else 100 * (self.cost_usd - self.paper_usd) / self.paper_usd


def cost_rows(case: Case, summary: RunSummary) -> list[CostRow]:
    """Cases 0, 1, 2 of the run: cost in total and per set-point interval, the paper's beside it,
    and whether ours is calibrated to it (from the provenance) or predicted."""
    cal = calibrated_cases(case)
    rows = []
    for k, c in summary.cases.items():
        ours, paper = float(c["cost_usd"]), PUBLISHED_COST_USD.get(k)
        status = f"calibrated ({cal[k]})" if k in cal else "predicted"
        if k in cal and paper and abs(ours - paper) > OFF_TARGET * paper:
            status += ", off target"
        per = tuple(cost for _, _, cost in interval_costs(case, summary.results[k]))
        rows.append(CostRow(k, c["name"], ours, per, paper, status))
    return rows


def cost_table(case: Case, summary: RunSummary) -> Table:
    """Cases 0, 1, 2: cost per set-point interval and in total, the paper's value beside ours."""
    spans = interval_costs(case, next(iter(summary.results.values())))
    cols = [Col("case"), Col("what")]
    cols += [Col(f"cost {a:g}-{b:g} s [$]", ".4f") for a, b, _ in spans]
    cols += [Col("cost total [$]", ".4f"), Col("paper [$]", ".3f"), Col("difference [$]", "+.4f"),
             Col("difference [%]", "+.2f"), Col("ours is")]
    rows = [[r.key, r.name, *r.interval_costs_usd, r.cost_usd, r.paper_usd, r.diff_usd, r.diff_pct, r.status]
            for r in cost_rows(case, summary)]
    return Table("costs", "Operation cost (Table II quadratic cost of the simulated P_m)", cols, rows,
                 note="Cost of a case: sum over the 0.05 s grid and the generators of C_g(P_m) dt / 3600 with "
                      "Table II's coefficients and the simulated mechanical power. 'paper' is Sec. IV-B "
                      "(published for the paper's 18-bus shipboard system). 'calibrated' marks a case whose "
                      "published cost was used to fit a workbook value (named); the others are predictions. "
                      "'off target': a calibrated case now more than 0.5 % from its target (the workbook changed "
                      "since; mgdispatch calibrate refits).")


def savings_table(case: Case, summary: RunSummary) -> Table:
    cal = calibrated_cases(case)
    cols = [Col("quantity"), Col("ours [%]", ".2f"), Col("paper [%]", ".2f"), Col("difference [points]", "+.2f"),
            Col("ours is")]
    rows = []
    if summary.savings_pct is not None:
        s = float(summary.savings_pct)
        rows.append(["savings of Case 0 against Case 1", s, PUBLISHED_SAVINGS_PCT, s - PUBLISHED_SAVINGS_PCT,
                     "calibrated" if "0" in cal else "predicted"])
    return Table("savings", "Savings of the dynamics-aware OPF", cols, rows,
                 note=f"100 (cost 1 - cost 0) / cost 1; the paper reports {PUBLISHED_SAVINGS_PCT:g} %.")


def nadir_table(case: Case, summary: RunSummary) -> Table:
    band = case.settings["settle_band"]
    cols = [Col("case"), Col("generator"), Col("nadir [Hz]", ".3f"), Col("nadir at [s]", ".2f"),
            Col("largest |RoCoF| [Hz/s]", ".3f"), Col("deviation at T [mHz]", "+.2f"),
            Col("settling time [s]", ".2f", missing="not settled")]
    rows = []
    for k, c in summary.cases.items():
        if "nadir_hz" not in c:
            continue
        for g in c["nadir_hz"]:
            rows.append([k, g, c["nadir_hz"][g], c["nadir_t_s"][g], c["rocof_max_hz_s"][g], c["df_T_mhz"][g],
                         c["settling_s"][g]])
    return Table("nadir", "Frequency of every generator after the load step", cols, rows,
                 note=f"From the fine simulation. Settling time: after the first event, until the frequency stays "
                      f"within +-{band:g} mHz of nominal ('not settled' if it is outside at T).")


def lp_vs_sim_table(case: Case, summary: RunSummary) -> Table:
    lv = summary.lp_vs_simulation or {}
    cols = [Col("generator"), Col("P_m at T, LP [MW]", ".4f"), Col("P_m at T, simulation [MW]", ".4f"),
            Col("difference [%]", "+.3f")]
    rows = [[g, lv["steady_state_P_m_lp_MW"][g], lv["steady_state_P_m_sim_MW"][g],
             lv["steady_state_P_m_diff_pct"][g]] for g in lv.get("steady_state_P_m_diff_pct", {})]
    note = ""
    if lv:
        c0 = summary.cases["0"]
        note = (f"Largest transient difference {lv['max_transient_diff_MW']:.3f} MW (generator "
                f"{lv['max_transient_diff_gen']}, t = {lv['max_transient_diff_t_s']:.2f} s). Case 0 cost: "
                f"LP ${c0['cost_lp_usd']:.4f}, simulation ${c0['cost_usd']:.4f}; LP objective "
                f"{c0['objective']:.4f} (with the frequency penalty), status {c0['status']}.")
    return Table("lp_vs_sim", "Case 0: the LP against the simulation (the paper's Fig. 3 claim)", cols, rows, note)


def provenance_tables(case: Case) -> tuple[Table, Table]:
    """Counts of the case's data values by source kind (paper / reconstructed / calibrated / ...),
    in total and per sheet; and the calibrated values with their source."""
    prov = case.provenance_table()
    kinds = [k for k in ("paper", "reconstructed", "calibrated", "other", "undocumented") if (prov["kind"] == k).any()]
    counts = prov.groupby(["sheet", "kind"], sort=False).size().unstack("kind", fill_value=0)
    cols = [Col("sheet")] + [Col(k) for k in kinds] + [Col("values")]
    rows = [[sheet] + [int(counts.loc[sheet].get(k, 0)) for k in kinds] + [int(counts.loc[sheet].sum())]
            for sheet in counts.index]
    rows.append(["all sheets"] + [int((prov["kind"] == k).sum()) for k in kinds] + [len(prov)])
    summary = Table("provenance", "Data provenance: where the workbook's values come from", cols, rows,
                    note="Every data value of the workbook with its documented source (provenance sheet): "
                         "'paper' = the paper's tables and text, 'reconstructed' = documented reconstruction "
                         "(data_xlsx/README.md), 'calibrated' = fitted to a published cost.")
    cal = prov[prov["kind"] == "calibrated"]
    rows = []
    for _, r in cal.iterrows():
        value = case.settings.get(r["key"]) if r["sheet"] == "system" else case.tables[r["sheet"]].loc[r["key"], r["column"]]
        rows.append([r["sheet"], r["key"], r["column"], value, r["source"]])
    calibrated = Table("calibrated", "Calibrated values", [Col("sheet"), Col("key"), Col("column"),
                                                           Col("value", ".6g"), Col("source")], rows)
    return summary, calibrated


def metadata_table(workbook: Path, summary: RunSummary, options: dict, timings: dict) -> Table:
    """Versions, options and timings of the run."""
    rows: list[list[Any]] = []
    data = workbook.read_bytes()
    rows += [["generated (UTC)", datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S")],
             ["workbook", str(workbook)], ["workbook sha256", hashlib.sha256(data).hexdigest()]]
    rows += [["mgdispatch", __version__], ["Python", f"{platform.python_version()} ({platform.platform()})"]]
    for dist in DEPENDENCIES:
        rows.append([dist, version(dist) or "not installed"])
    if "0" in summary.results:
        st = summary.results["0"].dispatch.status
        rows += [["LP solver (Case 0)", f"{st.solver} {st.solver_version or ''} via Pyomo interface {st.interface}"],
                 ["solver options", ", ".join(f"{k}={v}" for k, v in st.options.items()) or "(defaults)"],
                 ["Case 0 LP size", f"{summary.cases['0']['variables']} variables, "
                                    f"{summary.cases['0']['constraints']} constraints"]]
    rows += [[f"option {k}", v] for k, v in options.items()]
    for k, v in timings.items():
        rows.append([f"time {k} [s]", f"{v:.3f}"])
    return Table("metadata", "Run metadata", [Col("item"), Col("value")], rows)


def build_tables(case: Case, workbook: Path, summary: RunSummary, options: dict,
                 timings: dict) -> dict[str, Table]:
    """Every table of the report, by key (the results.xlsx sheet is ``report_<key>``)."""
    prov, cal = provenance_tables(case)
    tables = [cost_table(case, summary), savings_table(case, summary), nadir_table(case, summary),
              lp_vs_sim_table(case, summary), prov, cal, metadata_table(workbook, summary, options, timings)]
    return {t.key: t for t in tables}


def input_sheets(case: Case) -> dict[str, pd.DataFrame]:
    """The workbook's inputs as read (``input_system`` as name/value/unit, ``input_<sheet>`` tables)."""
    out = {}
    for name, spec in SHEETS.items():
        if spec.kind == "settings":
            out[f"input_{name}"] = pd.DataFrame(
                [(c.name, case.settings.get(c.name), c.unit) for c in spec.columns],
                columns=["name", "value", "unit"]).set_index("name")
        elif name in case.tables:
            out[f"input_{name}"] = case.tables[name]
    return out
