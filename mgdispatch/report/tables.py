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
from ..data.case import PROVENANCE_KINDS, Case, Reference
from ..data.schema import SHEETS
from ..data.profiles import slow_of_fast, slow_times
from ..studies.metrics import throughput_cost, trajectory_cost
from ..studies.run import OPF_KEY, RunSummary
from ..opf.security import base_event_time
from ..studies.security.study import BASE_ID, BINDS_HZ, STRATEGIES, TOLERANCE
from ..versions import DEPENDENCIES, version

#: A calibrated case further than this (relative) from its reference cost is flagged "off target"
#: (mgdispatch.studies.paper.calibrate fits Case 2 within 0.1 % and Case 1 within 0.5 %).
OFF_TARGET = 0.005
#: How a published value is shown: as the workbook holds it (up to 10 significant digits).
REFERENCE_FMT = ".10g"


def number(v: float, spec: str) -> str:
    """``format(v, spec)`` without the sign of a value that rounds to zero: a cost of security of
    -3e-7 is "0.0000", not "-0.0000" (a '+' in ``spec`` still gives "+0.0000")."""
    text = format(float(v), spec)
    if text.lstrip().startswith("-") and math.isfinite(v) and float(text.replace(",", "").rstrip("%")) == 0:
        return format(0.0, spec)
    return text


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
            return number(v, self.fmt)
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


def reference_columns(refs: list[Reference | None], unit: str, taken: list[str]) -> tuple[list[Col], list[list]]:
    """The reference columns of a table whose rows have ``refs`` (the workbook's reference of each
    row, or None): one column per source named, headed ``<source> [unit]`` (the workbook's text;
    the renderers escape it), and each row's cells under them.  No reference, no column."""
    sources = list(dict.fromkeys(r.source for r in refs if r is not None))
    labels: list[str] = []
    for src in sources:
        label = f"{src} [{unit}]"
        while label in taken or label in labels:  # a source that reads like one of our own headers
            label = f"{label} (reference)"
        labels.append(label)
    cols = [Col(label, REFERENCE_FMT) for label in labels]
    cells = [[r.value if r is not None and r.source == src else None for src in sources] for r in refs]
    return cols, cells


def interval_costs(case: Case, cr) -> list[tuple[float, float, float]]:
    """(start s, end s, cost $) of the case's simulated P_m (and its batteries' throughput) in each
    set-point interval of T^S; they add up to ``cr.cost_usd`` (the same sum over the fast grid, split
    by interval)."""
    which = slow_of_fast(case)
    starts = slow_times(case)
    dt_S = float(case.settings["dt_S"])
    g = cr.grid
    return [(float(a), float(a + dt_S), trajectory_cost(case, g.P_m[which == j])
             + throughput_cost(case, g.P_b[which == j], g.storage_ids)) for j, a in enumerate(starts)]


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
    """One case's cost against the workbook's reference for it (if any): what the cost table and the CLI show."""

    key: str
    name: str
    cost_usd: float
    interval_costs_usd: tuple[float, ...]
    reference: Reference | None  # the workbook's ``case<k>_cost_usd`` row
    status: str  # "predicted", or "calibrated (<setting>)", possibly ", off target"

    @property
    def diff_usd(self) -> float | None:
        return None if not self.reference else self.cost_usd - self.reference.value

    @property
    def diff_pct(self) -> float | None:
        ref = self.reference
        return None if not ref or not ref.value else 100 * (self.cost_usd - ref.value) / abs(ref.value)


def cost_rows(case: Case, summary: RunSummary) -> list[CostRow]:
    """The simulated cases of the run: cost in total and per set-point interval, the workbook's
    reference beside it (where it names one), and whether ours is calibrated (from the provenance)
    or predicted."""
    cal = calibrated_cases(case)
    rows = []
    for k, c in summary.cases.items():
        if k not in summary.results:
            continue
        ours, ref = float(c.cost_usd), case.reference(f"case{k}_cost_usd")
        status = f"calibrated ({cal[k]})" if k in cal else "predicted"
        if k in cal and ref is not None and abs(ours - ref.value) > OFF_TARGET * abs(ref.value):
            status += ", off target"
        per = tuple(cost for _, _, cost in interval_costs(case, summary.results[k]))
        rows.append(CostRow(k, c.name, ours, per, ref, status))
    return rows


def cost_table(case: Case, summary: RunSummary) -> Table:
    """The cases: cost per set-point interval and in total, the workbook's reference values beside ours."""
    spans = interval_costs(case, next(iter(summary.results.values())))
    crs = cost_rows(case, summary)
    cols = [Col("case"), Col("what")]
    cols += [Col(f"cost {a:g}-{b:g} s [$]", ".4f") for a, b, _ in spans]
    cols += [Col("cost total [$]", ".4f")]
    batteries = any(summary.cases[r.key].storage is not None for r in crs)
    if batteries:  # the storage column: the batteries' throughput cost inside the total
        cols += [Col("of it, batteries [$]", ".4f")]
    ref_cols, ref_cells = reference_columns([r.reference for r in crs], "$", [col.label for col in cols]
                                             + ["difference [$]", "difference [%]", "ours is"])
    compared = bool(ref_cols)
    if compared:
        cols += ref_cols + [Col("difference [$]", "+.4f"), Col("difference [%]", "+.2f")]
    cols += [Col("ours is")]
    rows = [[r.key, r.name, *r.interval_costs_usd, r.cost_usd]
            + ([summary.cases[r.key].storage_cost_usd] if batteries else [])
            + (cells + [r.diff_usd, r.diff_pct] if compared else []) + [r.status]
            for r, cells in zip(crs, ref_cells)]
    note = ("Cost of a case: sum over the 0.05 s grid and the generators of C_g(P_m) dt / 3600 with "
            "Table II's coefficients and the simulated mechanical power. ")
    if batteries:
        note += ("With batteries in service the total includes their throughput cost (the storage sheet's "
                 "throughput_cost on the energy charged and discharged in the simulation, Eq. (B6)). ")
    if compared:
        note += ("A reference column (headed by its source) holds the published costs of the workbook's "
                 "references sheet; the differences are ours minus the case's reference. ")
    note += ("'calibrated' marks a case whose cost was fitted by a workbook value (named, from its provenance); "
             "the others are predictions.")
    if compared:
        note += (" 'off target': a calibrated case now more than 0.5 % from its reference (the workbook changed "
                 "since; mgdispatch calibrate refits).")
    return Table("costs", "Operation cost (Table II quadratic cost of the simulated P_m)", cols, rows, note=note)


def savings_table(case: Case, summary: RunSummary) -> Table:
    """Case 0 against Case 1, and the workbook's ``savings_pct`` reference where it names one."""
    cal = calibrated_cases(case)
    ref = case.reference("savings_pct")
    cols = [Col("quantity"), Col("ours [%]", ".2f")]
    ref_cols, (cells,) = reference_columns([ref], "%", [col.label for col in cols] + ["difference [points]", "ours is"])
    cols += ref_cols + ([Col("difference [points]", "+.2f")] if ref else []) + [Col("ours is")]
    rows = []
    note = "100 (cost 1 - cost 0) / cost 1."
    if summary.savings_pct is not None:
        s = float(summary.savings_pct)
        rows.append(["savings of Case 0 against Case 1", s] + cells + ([s - ref.value] if ref else [])
                    + ["calibrated" if "0" in cal else "predicted"])
    if ref is not None:
        note = f"100 (cost 1 - cost 0) / cost 1; {ref.source} reports {ref.value:g} %."
    return Table("savings", "Savings of the dynamics-aware OPF", cols, rows, note=note)


def opf_table(case: Case, summary: RunSummary) -> Table:
    """The standard OPF alone (``--case opf``): its cost rate, the workbook's
    ``opf_cost_usd_per_h`` reference where it names one, the losses and the generation."""
    opf = summary.cases[OPF_KEY]
    ours, ref = float(opf.cost_usd_per_h), case.reference("opf_cost_usd_per_h")
    cols = [Col("what"), Col("cost [$/h]", ".4f")]
    ref_cols, (cells,) = reference_columns([ref], "$/h", [col.label for col in cols] + [
        "difference [$/h]", "difference [%]", "generation [MW]", "losses [MW]", "status"])
    if ref is not None:
        ref_cols += [Col("difference [$/h]", "+.4f"), Col("difference [%]", "+.2f")]
        cells += [ours - ref.value, 100 * (ours - ref.value) / abs(ref.value) if ref.value else None]
    cols += ref_cols + [Col("generation [MW]", ".4f"), Col("losses [MW]", ".4f"), Col("status")]
    rows = [["standard OPF (steady dispatch at t0)", ours, *cells, sum(opf.P_g_MW.values()),
             opf.losses_MW, opf.lp.status]]
    note = ("The standard OPF alone: the steady snapshot at t0 without the dynamics of Case 0 and without a "
            "simulation; cost = Table II's cost rate C_g(P_g) of the dispatch, summed over the generators.")
    if ref is not None:
        note += (" The reference column (headed by its source) holds the published cost rate of the workbook's "
                 "references sheet; the differences are ours minus it.")
    return Table("opf", "Standard OPF: cost rate and losses", cols, rows, note=note)


def opf_dispatch_table(case: Case, summary: RunSummary) -> Table:
    """The standard OPF's dispatch per generator (P, Q) beside its limits."""
    opf = summary.cases[OPF_KEY]
    G = case.generators
    cols = [Col("generator"), Col("bus"), Col("P_g [MW]", ".4f"), Col("Q_g [MVAr]", ".4f"),
            Col("P_g_min [MW]", ".4f"), Col("P_g_max [MW]", ".4f"), Col("Q_g_min [MVAr]", ".4f"),
            Col("Q_g_max [MVAr]", ".4f")]
    rows = [[g, G.loc[g, "bus"], p, opf.Q_g_MVAr[g], G.loc[g, "P_g_min"], G.loc[g, "P_g_max"],
             G.loc[g, "Q_g_min"], G.loc[g, "Q_g_max"]] for g, p in opf.P_g_MW.items()]
    return Table("opf_dispatch", "Standard OPF: dispatch per generator", cols, rows)


def nadir_table(case: Case, summary: RunSummary) -> Table:
    band = case.settings["settle_band"]
    cols = [Col("case"), Col("generator"), Col("nadir [Hz]", ".3f"), Col("nadir at [s]", ".2f"),
            Col("largest |RoCoF| [Hz/s]", ".3f"), Col("deviation at T [mHz]", "+.2f"),
            Col("settling time [s]", ".2f", missing="not settled")]
    batteries = any(c.storage is not None for c in summary.cases.values())
    if batteries:  # the storage column: what the batteries gave at most while the frequency fell
        cols.append(Col("batteries' largest discharge [MW]", ".3f"))
    rows = []
    for k, c in summary.cases.items():
        m = c.metrics
        if m is None:
            continue
        peak = sum(v["P_dis_max_MW"] for v in (c.storage or {}).values())
        for g in m.nadir_hz:
            rows.append([k, g, m.nadir_hz[g], m.nadir_t_s[g], m.rocof_max_hz_s[g], m.df_T_mhz[g],
                         m.settling_s[g]] + ([peak] if batteries else []))
    note = (f"From the fine simulation. Settling time: after the first event, until the frequency stays "
            f"within +-{band:g} mHz of nominal ('not settled' if it is outside at T).")
    if batteries:
        note += " Batteries' largest discharge: the sum over the batteries of each one's largest injection."
    return Table("nadir", "Frequency of every generator after the load step", cols, rows, note=note)


def storage_table(case: Case, summary: RunSummary) -> Table | None:
    """Per case and battery (simulation): the largest discharge and charge, the net energy given, the
    lowest and final state of charge, the throughput cost; and for Case 0 the LP's check that no
    battery charges and discharges at once.  None without batteries."""
    rows = [[k, b, v["P_dis_max_MW"], v["P_ch_max_MW"], 1e3 * v["energy_MWh"], v["SoC_min"], v["SoC_T"], v["cost_usd"]]
            for k, c in summary.cases.items() for b, v in (c.storage or {}).items()]
    if not rows:
        return None
    cols = [Col("case"), Col("battery"), Col("largest discharge [MW]", ".3f"), Col("largest charge [MW]", ".3f"),
            Col("energy given [kWh]", "+.3f"), Col("lowest SoC", ".4f"), Col("SoC at T", ".4f"),
            Col("throughput cost [$]", ".4f")]
    note = ("From the simulation: Case 0 follows the LP's battery set-points; Cases 1 and 2 keep the batteries idle "
            "at set-point 0, answering the frequency by their droop and virtual inertia only (docs/model.md, "
            "\"Storage\").")
    lp = summary.results.get("0")
    if lp is not None and lp.dispatch.summary.storage_simultaneous_MW is not None:
        both = lp.dispatch.summary.storage_simultaneous_MW
        note += (f" Case 0's LP charges and discharges a battery at once by at most {both:.2g} MW (max over time of "
                 "min(P_dis, P_ch): the losses of Eq. (B3) make it a waste, checked here rather than assumed).")
    return Table("storage", "Batteries", cols, rows, note=note)


def lp_vs_sim_table(case: Case, summary: RunSummary) -> Table:
    lv = summary.lp_vs_simulation
    cols = [Col("generator"), Col("P_m at T, LP [MW]", ".4f"), Col("P_m at T, simulation [MW]", ".4f"),
            Col("difference [%]", "+.3f")]
    rows = [[g, lv.steady_state_P_m_lp_MW[g], lv.steady_state_P_m_sim_MW[g], lv.steady_state_P_m_diff_pct[g]]
            for g in (lv.steady_state_P_m_diff_pct if lv is not None else {})]
    note = ""
    if lv is not None:
        c0 = summary.cases["0"]
        note = (f"Largest transient difference {lv.max_transient_diff_MW:.3f} MW (generator "
                f"{lv.max_transient_diff_gen}, t = {lv.max_transient_diff_t_s:.2f} s). Case 0 cost: "
                f"LP ${c0.cost_lp_usd:.4f}, simulation ${c0.cost_usd:.4f}; LP objective "
                f"{c0.lp.objective:.4f} (with the frequency penalty), status {c0.lp.status}.")
    return Table("lp_vs_sim", "Case 0: the LP against the simulation (the paper's Fig. 3 claim)", cols, rows, note)


# ----------------------------------------------------------------------------- frequency security


def yes_no(flag: bool) -> str:
    return "yes" if flag else "no"


def scenario_heads(case: Case, study) -> list[list[Any]]:
    """[id, kind, element, t] of each scenario of the security study, base first (the order of
    ``study.outcomes[strategy]``); the base case is "no contingency" at its first event."""
    heads: list[list[Any]] = [[BASE_ID, "no contingency", None, base_event_time(case)]]
    heads += [[c.id, c.kind, c.element, c.t] for c in study.contingencies]
    return heads


def security_limits_table(summary: RunSummary) -> Table:
    """The limits of the system sheet the security study enforces, with the tolerance of the verdict
    (studies.security.study.TOLERANCE) beside each enforced one; a blank limit is "not enforced"."""
    lim = summary.security.limits
    rows = [["nadir: lowest frequency of a machine online, from the event on", "f_min", lim.f_min, "Hz",
             TOLERANCE["nadir_hz"] if lim.f_min is not None else None],
            ["RoCoF: largest rate of change of frequency over the window", "rocof_max", lim.rocof_max, "Hz/s",
             TOLERANCE["rocof_hz_s"] if lim.rocof_max is not None else None],
            ["RoCoF window", "rocof_window", lim.rocof_window, "s", None],
            ["quasi-steady band: largest |f - f_nom| from the event plus qss_time on", "qss_band", lim.qss_band_mhz,
             "mHz", TOLERANCE["qss_mhz"] if lim.qss_band_mhz is not None else None],
            ["quasi-steady band holds from the event plus", "qss_time", lim.qss_time, "s", None],
            ["load shedding (preferential trip) acts after the event", "ufls_delay", lim.ufls_delay, "s", None],
            ["LP price of a limit's violation", "security_penalty", lim.penalty, "$ per Hz (per Hz/s for RoCoF)",
             None]]
    cols = [Col("limit"), Col("setting"), Col("value", ".6g", missing="not enforced"), Col("unit"),
            Col("tolerance of the verdict", ".6g")]
    note = ("Settings of the system sheet. A scenario is secure when its simulation meets every enforced limit "
            "within the tolerance (the margin of the simulated verdict, not the LP's accuracy: docs/validation.md); "
            "where the limits cannot all be met, the LP prices a violation instead of failing.")
    return Table("security_limits", "Frequency-security limits in force", cols, rows, note=note)


def _shed_text(shed: dict[str, float]) -> str | None:
    """The loads shed in a scenario with their MW (workbook ids: the renderers escape them), or None."""
    parts = [f"{load}: {mw:.4f}" for load, mw in shed.items() if mw > 0]
    return ", ".join(parts) or None


def _violations_note(study) -> str:
    """The LP's priced violations per scenario (none: says so)."""
    found = []
    for o in study.outcomes["secure"]:
        bad = {k: v for k, v in (o.lp.violations if o.lp is not None else {}).items() if v > 1e-6}
        if bad:
            found.append(f"{o.scenario} (" + ", ".join(f"{k} {v:.4g}" for k, v in bad.items()) + ")")
    return ("The LP violates (and pays for) its limits in: " + "; ".join(found) + "." if found
            else "The LP meets every limit in every scenario (no priced violation).")


def _relays_text(operations) -> str | None:
    """The relay stages that operated in a simulation, with when and how much (workbook ids: the renderers
    escape them); "none" where the case has stages and none operated, None where it has none."""
    if operations is None:
        return None
    return "; ".join(f"{o['stage']} at {o['t_s']:.3f} s: {o['P_MW']:.4f} MW" for o in operations) or "none"


def security_table(case: Case, summary: RunSummary) -> Table:
    """The secured dispatch per scenario (base first): the LP's nadir, RoCoF and quasi-steady deviation
    (the last only when enforced) beside the simulation's, the load shed, the simulated cost and the
    simulation's verdict."""
    study = summary.security
    qss = study.limits.qss_band_mhz is not None
    cols = [Col("scenario"), Col("kind"), Col("element"), Col("t [s]", ".2f"),
            Col("nadir, LP [Hz]", ".4f"), Col("nadir, simulation [Hz]", ".4f"),
            Col("RoCoF, LP [Hz/s]", ".3f"), Col("RoCoF, simulation [Hz/s]", ".3f")]
    if qss:
        cols += [Col("quasi-steady deviation, LP [mHz]", ".2f"), Col("quasi-steady deviation, simulation [mHz]", ".2f")]
    relays = bool(len(case.ufls))
    cols += [Col("shed [MW]", ".4f"), Col("shed per load [MW]")]
    cols += [Col("under-frequency relays (simulation)")] if relays else []
    cols += [Col("cost, simulation [$]", ".6f"), Col("secure (simulation)"), Col("nadir limit binds (LP)")]
    sheds = [{}] + list(study.dispatch.extension.shed_MW)
    binds = set(study.summary().binding())
    rows = []
    for head, o, shed in zip(scenario_heads(case, study), study.outcomes["secure"], sheds):
        lp = o.lp
        row = head + [lp.nadir_hz if lp else None, o.nadir_hz, lp.rocof_hz_s if lp else None, o.rocof_hz_s]
        if qss:
            row += [lp.qss_mhz if lp else None, o.qss_mhz]
        rows.append(row + [o.shed_mw, _shed_text(shed)] + ([_relays_text(o.ufls)] if relays else [])
                    + [o.cost_usd, yes_no(o.secure), yes_no(o.scenario in binds)])
    note = ("Base set-points of the security-constrained LP (and each scenario's corrective ones, where the "
            "contingency has a detection_delay), replayed in the nonlinear simulation with the LP's load shedding. "
            "LP: its own linearized trajectory on the fast grid; simulation: exact extrema of the integrator's "
            "dense output, over the machines online, from the event on (the base case: from its first event). "
            "Cost: Table II's cost of the simulated P_m plus the shed energy (the LP's preferential trip and, where "
            "the workbook has ufls stages, what its relays shed in the simulation) at the value of lost load. "
            "The nadir limit binds where the LP's nadir sits at f_min (plus the scenario's margin) within "
            f"{1e3 * BINDS_HZ:g} mHz: those scenarios set the cost of security. "
            f"The security loop took {study.rounds} round(s) of solve and simulate (docs/decisions.md). "
            + _violations_note(study))
    return Table("security", "Frequency security of the secured dispatch per scenario: LP against simulation",
                 cols, rows, note=note)


def security_baselines_table(case: Case, summary: RunSummary) -> Table:
    """The same scenarios under the set-points of Cases 0, 1 and 2 (simulation only, no shedding): per
    case the nadir, RoCoF, quasi-steady deviation (when enforced) and the verdict."""
    study = summary.security
    qss = study.limits.qss_band_mhz is not None
    keys = [k for k in STRATEGIES if k != "secure" and k in study.outcomes]
    cols = [Col("scenario")]
    for k in keys:
        cols += [Col(f"Case {k} nadir [Hz]", ".4f"), Col(f"Case {k} RoCoF [Hz/s]", ".3f")]
        cols += [Col(f"Case {k} quasi-steady deviation [mHz]", ".2f")] if qss else []
        cols += [Col(f"Case {k} secure")]
        cols += [Col(f"Case {k} under-frequency relays")] if len(case.ufls) else []
    rows = []
    for p, head in enumerate(scenario_heads(case, study)):
        row = [head[0]]
        for k in keys:
            o = study.outcomes[k][p]
            row += [o.nadir_hz, o.rocof_hz_s] + ([o.qss_mhz] if qss else []) + [yes_no(o.secure)]
            row += [_relays_text(o.ufls)] if len(case.ufls) else []
        rows.append(row)
    n = len(rows)
    labels = {"secure": "secured dispatch", **{k: f"Case {k}" for k in keys}}
    counts = "; ".join(f"{label} {sum(o.secure for o in study.outcomes[k])} of {n}" for k, label in labels.items())
    note = ("Without security limits: " + "; ".join(f"Case {k} = {STRATEGIES[k]}" for k in keys)
            + ", each scenario simulated with the case's own set-points and control, no preferential trip (the "
              "workbook's under-frequency relay stages, where it has them, act as the plant's), judged "
              f"against the same limits. Secure scenarios: {counts}.")
    return Table("security_baselines", "The same scenarios without security limits (Cases 0, 1, 2; simulation)",
                 cols, rows, note=note)


def security_cost_table(summary: RunSummary) -> Table:
    """The cost of security: the secured base case's simulated cost minus Case 0's, both beside it."""
    study = summary.security
    secured, c0 = study.outcomes["secure"][0].cost_usd, study.cases["0"].cost_usd
    diff = study.cost_of_security_usd
    cols = [Col("secured base case [$]", ".6f"), Col("Case 0 [$]", ".6f"), Col("cost of security [$]", "+.6f"),
            Col("cost of security [% of Case 0]", "+.4f")]
    rows = [[secured, c0, diff, 100.0 * diff / c0 if c0 else None]]
    note = ("Table II's cost of the simulated P_m over the horizon: the secured dispatch's base scenario (no "
            "contingency) against Case 0 (the dynamics-aware OPF without the limits).")
    return Table("security_cost", "Cost of security", cols, rows, note=note)


def security_lp_table(summary: RunSummary) -> Table:
    """The security-constrained LP's solve: status, solver, size, objective, iterations, times and
    every warning of the dispatch (one row each)."""
    d = summary.security.dispatch
    st, sec = d.report.solve_status, summary.security.summary()
    its = sec.iterations
    rows: list[list[Any]] = [
        ["status", st.termination],
        ["solver", f"{st.solver} {st.solver_version or ''}".strip()],
        ["solver message", st.message],
        ["size", f"{sec.variables} variables, {sec.constraints} constraints"],
        ["objective [$]", f"{d.report.objective:.6f}"],
        ["limits priced (soft)", yes_no(bool(sec.soft_limits))],
        ["iterations", ", ".join(f"{a} {b}" for a, b in its.items()) if isinstance(its, dict) else str(its)]]
    rows += [[f"time {k} [s]", f"{v:.3f}"] for k, v in summary.security.timings_s.items()]
    margins = summary.security.nadir_margin_hz
    rows.append(["f_min raised in the LP where the simulation fell short [Hz]",
                 ", ".join(f"{sid} +{m:.4f}" for sid, m in margins.items()) if margins else "nowhere"])
    rows += [["warning", w] for w in d.report.warnings] or [["warnings", "none"]]
    return Table("security_lp", "Security-constrained LP: solve", [Col("item"), Col("value")], rows)


def security_tables(case: Case, summary: RunSummary) -> list[Table]:
    """The tables of the security study (``--case security``), in report order; none without it."""
    if summary.security is None:
        return []
    return [security_limits_table(summary), security_table(case, summary), security_baselines_table(case, summary),
            security_cost_table(summary), security_lp_table(summary)]


def provenance_tables(case: Case) -> tuple[Table, Table]:
    """Counts of the case's data values by source kind (case.PROVENANCE_KINDS: paper, reconstructed, ...),
    in total and per sheet; and the calibrated values with their source."""
    prov = case.provenance_table()
    kinds = [k for k in PROVENANCE_KINDS if (prov["kind"] == k).any()]
    counts = prov.groupby(["sheet", "kind"], sort=False).size().unstack("kind", fill_value=0)
    cols = [Col("sheet")] + [Col(k) for k in kinds] + [Col("values")]
    rows = [[sheet] + [int(counts.loc[sheet].get(k, 0)) for k in kinds] + [int(counts.loc[sheet].sum())]
            for sheet in counts.index]
    rows.append(["all sheets"] + [int((prov["kind"] == k).sum()) for k in kinds] + [len(prov)])
    summary = Table("provenance", "Data provenance: where the workbook's values come from", cols, rows,
                    note="Every data value of the workbook with its documented source (provenance sheet): "
                         "'paper' = the paper's tables and text, 'reconstructed' = documented reconstruction "
                         "(data_xlsx/README.md), 'calibrated' = fitted to a published cost, 'imported' = read from "
                         "the file a case was imported from, 'assumed' = filled by a documented rule where that file "
                         "holds nothing (docs/matpower_import.md).")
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
        st = summary.results["0"].dispatch.report.solve_status
        rows += [["LP solver (Case 0)", f"{st.solver} {st.solver_version or ''} via Pyomo interface {st.interface}"],
                 ["solver options", ", ".join(f"{k}={v}" for k, v in st.options.items()) or "(defaults)"],
                 ["Case 0 LP size", f"{summary.cases['0'].lp.variables} variables, "
                                    f"{summary.cases['0'].lp.constraints} constraints"]]
    if OPF_KEY in summary.cases:
        lp = summary.cases[OPF_KEY].lp
        rows += [["LP solver (standard OPF)", f"{lp.solver} {lp.solver_version or ''}".strip()],
                 ["standard OPF LP size", f"{lp.variables} variables, {lp.constraints} constraints"]]
    rows += [[f"option {k}", v] for k, v in options.items()]
    for k, v in timings.items():
        rows.append([f"time {k} [s]", f"{v:.3f}"])
    return Table("metadata", "Run metadata", [Col("item"), Col("value")], rows)


def build_tables(case: Case, workbook: Path, summary: RunSummary, options: dict,
                 timings: dict) -> dict[str, Table]:
    """Every table of the report, by key (the results.xlsx sheet is ``report_<key>``): the standard
    OPF's for a steady run (``--case opf``), else the simulated cases' (the savings with Cases 0
    and 1, the security study's with ``--case security``, the LP against the simulation with Case 0);
    the provenance and the metadata always."""
    prov, cal = provenance_tables(case)
    tables = []
    if OPF_KEY in summary.cases:
        tables += [opf_table(case, summary), opf_dispatch_table(case, summary)]
    if summary.results:
        tables.append(cost_table(case, summary))
        if summary.savings_pct is not None:
            tables.append(savings_table(case, summary))
        tables.append(nadir_table(case, summary))
        tables += [t for t in (storage_table(case, summary),) if t is not None]
        tables += security_tables(case, summary)
        if "0" in summary.results:
            tables.append(lp_vs_sim_table(case, summary))
    tables += [prov, cal, metadata_table(workbook, summary, options, timings)]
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
