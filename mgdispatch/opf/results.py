"""Results of a solved instance as pandas tables indexed by the model's sets.

Column names are the model's component names (one name per quantity from Excel to
Pyomo to here); values are in the model's units (per-unit powers, radians, dw in
per-unit of synchronous speed), except the derived ``*_MW`` and ``f_Hz`` columns and
the dollar figures of the summary.
"""
from __future__ import annotations

import io
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._fs import write_json
from ..data.xlsx_write import strings_as_text, write_xlsx
from .params import quadratic_cost_rate

UNITS = {
    "P_m": "pu", "P_e": "pu", "Q_e": "pu", "P_r": "pu", "dw": "pu of omega_s", "delta": "rad",
    "P_m_MW": "MW", "f_Hz": "Hz", "f_mid_Hz": "Hz (in the middle of the step from t; discretization = exact)", "cost": "$/h (Table II quadratic of P_m)", "cost_rate": "$/h (linearized, Eq. 22)",
    "theta": "rad", "dV": "pu", "P_d": "pu", "Q_d": "pu",
    "P_ij": "pu", "P_ji": "pu", "Q_ij": "pu", "Q_ji": "pu", "P_loss": "pu", "P_loss_exact": "pu (g theta^2, Eq. 8)",
    "P_b": "pu (battery net injection, discharge > 0)", "P_dis": "pu", "P_ch": "pu", "SoC": "share of E_max",
    "P_b_r": "pu (battery set-point)",
}


#: Above this, a battery charging and discharging at once is a warning of the solve [MW].
SIMULTANEOUS_WARN_MW = 1e-3
#: The battery table's columns (``Results.storage``, sheet ``res_storage``; Eqs. (B1)-(B3)).
STORAGE_COLUMNS = ("P_b", "P_dis", "P_ch", "SoC", "P_b_r")


def empty_storage() -> pd.DataFrame:
    return pd.DataFrame(columns=list(STORAGE_COLUMNS), index=pd.MultiIndex.from_tuples([], names=["storage", "t"]),
                        dtype=float)


@dataclass
class LPSummary:
    """The LP's own quantities of a solution (how the solve went is the SolveReport's,
    mgdispatch.opf.problem): the objective, the Table II cost of the P_m trajectory, the linearized
    cost, the penalty term, the size, the losses at the first step and the loss model's checks;
    the batteries' where there are some (None where a quantity does not apply)."""

    objective: float
    cost_usd: float  # Table II quadratic cost of the LP's P_m (+ the batteries' throughput cost)
    cost_lp_usd: float  # the linearized cost (22)
    penalty_usd: float  # the kappa term of (21a)
    variables: int
    constraints: int
    P_loss_total_MW_t0: float  # at the instance's first step
    loss_relaxation_gap_MW: float | None = None  # None without lines
    # the LP's losses at the first step above the quadratic loss g theta^2 (+ g u^2, Eq. (8V)) of its own
    # angles, summed over the lines: what the piecewise-linear loss model (9)-(13) over-states [MW]
    loss_model_excess_MW: float | None = None
    loss_domain_max_used: float | None = None
    storage_simultaneous_MW: float | None = None  # None without batteries
    storage_cost_usd: float | None = None
    storage_warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """The quantities that apply, by name (the res_summary record's first part)."""
        return {k: v for k, v in asdict(self).items() if v is not None and k != "storage_warnings"}


@dataclass
class Results:
    """gen x t, bus x t, line x t and storage x t tables plus the LP's summary."""

    gen: pd.DataFrame
    bus: pd.DataFrame
    line: pd.DataFrame
    summary: LPSummary
    storage: pd.DataFrame = field(default_factory=empty_storage)

    def to_excel(self, path: str | os.PathLike, extra: dict[str, pd.DataFrame] | None = None,
                 record: dict[str, Any] | None = None) -> Path:
        """``res_gen``, ``res_bus``, ``res_line``, ``res_storage`` (with batteries), ``res_summary`` and
        ``res_units`` sheets (atomic write).  ``res_summary`` is ``record`` (the solve's,
        opf.problem.Solution.record), or the LP's summary alone.

        Every string is stored as text, never a formula (workbook ids and notes are echoed in
        ``extra``'s input_* sheets); the file is made in memory and written in one go."""
        # pandas only fills the openpyxl book here: it is never closed (that would save it through
        # openpyxl's own writer); the book is serialised by write_xlsx instead
        xw = pd.ExcelWriter(io.BytesIO(), engine="openpyxl")
        self.gen.to_excel(xw, sheet_name="res_gen")
        self.bus.to_excel(xw, sheet_name="res_bus")
        self.line.to_excel(xw, sheet_name="res_line")
        if len(self.storage):
            self.storage.to_excel(xw, sheet_name="res_storage")
        flat = {k: (json.dumps(v) if isinstance(v, (dict, list)) else v) for k, v in (record or self.summary.to_dict()).items()}
        pd.Series(flat, name="value").rename_axis("quantity").to_frame().to_excel(xw, sheet_name="res_summary")
        pd.Series(UNITS, name="unit").rename_axis("column").to_frame().to_excel(xw, sheet_name="res_units")
        for name, df in (extra or {}).items():  # a MultiIndex written out on every row (a sheet to filter)
            df.to_excel(xw, sheet_name=name, merge_cells=not isinstance(df.index, pd.MultiIndex))
        return write_xlsx(path, strings_as_text(xw.book), suffix=".xlsx")

    def to_dir(self, folder: str | os.PathLike, record: dict[str, Any] | None = None) -> Path:
        """CSV per table plus res_summary.json (``record``, or the LP's summary) in ``folder``."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.gen.to_csv(folder / "res_gen.csv")
        self.bus.to_csv(folder / "res_bus.csv")
        self.line.to_csv(folder / "res_line.csv")
        if len(self.storage):
            self.storage.to_csv(folder / "res_storage.csv")
        write_json(folder / "res_summary.json", record or self.summary.to_dict())
        return folder


def _value(x) -> float:
    """The value of a Var or an Expression (the compact formulation's defined quantities); NaN
    for a variable the solver left without a value."""
    import pyomo.environ as pyo

    v = pyo.value(x, exception=False)
    return math.nan if v is None else float(v)


def _table(inst, index_set, names: list[str], values: dict | None = None, steps=None) -> pd.DataFrame:
    """(index x t) table of the components ``names`` over ``steps`` (default T^D; the network's
    quantities are on T^N, opf.fast_grid); ``values`` holds precomputed columns (arrays in this order:
    index-major, time-minor), e.g. from a Dispatcher's maps."""
    import pyomo.environ as pyo

    keys = list(index_set)
    ks = list(inst.TD if steps is None else steps)
    idx = pd.MultiIndex.from_tuples([(a, float(inst.t[k])) for a in keys for k in ks],
                                    names=[_level(index_set), "t"])
    data = {}
    for n in names:
        if values is not None and n in values:
            data[n] = values[n]
            continue
        comp = getattr(inst, n)
        if comp.ctype is pyo.Var:  # a variable's value directly (no expression walk)
            data[n] = [math.nan if comp[a, k].value is None else float(comp[a, k].value) for a in keys for k in ks]
        else:
            data[n] = [_value(comp[a, k]) for a in keys for k in ks]
    return pd.DataFrame(data, index=idx)


def _level(s) -> str:
    return {"G": "gen", "N": "bus", "E": "line", "B": "storage"}[s.local_name]


def _set_points(inst) -> dict:
    """P_r per (generator, interval); an interval no constraint uses (with dt_S = dt_D the last fast
    point starts an interval of its own, after the last step) has no value and keeps the one before."""
    out = {}
    for g in inst.G:
        last = math.nan
        for n in inst.TS:
            v = inst.P_r[g, n].value
            last = float(v) if v is not None else last
            out[g, n] = last
    return out


def extract(inst, case, values: dict | None = None) -> Results:
    """Results tables of a solved instance of either formulation (see UNITS).  ``values``: columns
    already computed (component name -> array, index-major and time-minor), which are not evaluated
    again (mgdispatch.opf.persistent maps the compact formulation's Expressions to matrices)."""
    import pyomo.environ as pyo

    S_base = float(pyo.value(inst.S_base))
    f_nom = float(case.settings["f_nom"])
    gen = _table(inst, inst.G, ["P_m", "P_e", "dw", "delta"], values)
    # Q^e on the network's steps (all of T^D in the paper's formulation); NaN between them
    Q_e = _table(inst, inst.G, ["Q_e"], values, steps=inst.TN)["Q_e"]
    gen.insert(2, "Q_e", Q_e.reindex(gen.index) if len(inst.TR) else Q_e.to_numpy())
    P_r = _set_points(inst)
    gen["P_r"] = [P_r[g, inst.ts_of[k]] for g in inst.G for k in inst.TD]
    gen["dE"] = [float(inst.dE[g].value) for g in inst.G for k in inst.TD]
    gen["cost_rate"] = (values["cost_rate"] if values is not None and "cost_rate" in values else
                        [float(pyo.value(inst.cost_rate[g, k])) for g in inst.G for k in inst.TD])
    gens = list(inst.G)
    Pm = gen["P_m"].to_numpy().reshape(len(gens), -1).T  # time x gen
    gen["cost"] = quadratic_cost_rate(case, Pm, gens).T.reshape(-1)
    gen["P_m_MW"] = gen["P_m"] * S_base
    gen["f_Hz"] = f_nom * (1.0 + gen["dw"])
    if hasattr(inst, "dw_mid"):  # discretization = exact: the frequency in the middle of the step from t, Eq. (X2)
        last = inst.TD.last()
        gen["f_mid_Hz"] = [f_nom * (1.0 + float(pyo.value(inst.dw_mid[g, k]))) if k != last else np.nan
                           for g in inst.G for k in inst.TD]
    bus = _table(inst, inst.N, ["theta", "dV"], values, steps=inst.TN)
    bus["P_d"] = [pyo.value(inst.P_d[i, k]) for i in inst.N for k in inst.TN]
    bus["Q_d"] = [pyo.value(inst.Q_d[i, k]) for i in inst.N for k in inst.TN]
    if len(inst.E):
        line = _table(inst, inst.E, ["P_ij", "P_ji", "Q_ij", "Q_ji", "P_loss"], values, steps=inst.TN)
        nT, buses = len(inst.TN), list(inst.N)
        pos = {b: n for n, b in enumerate(buses)}
        TH = bus["theta"].to_numpy().reshape(len(buses), nT)  # bus x time
        DV = bus["dV"].to_numpy().reshape(len(buses), nT)
        fr = [pos[inst.from_bus[e]] for e in inst.E]
        to = [pos[inst.to_bus[e]] for e in inst.E]
        g_line = np.array([float(inst.g_ij[e]) for e in inst.E])
        shift = np.array([float(inst.shift[e]) for e in inst.E])
        # the angle across the series branch, theta_ij' = theta_ij - shift (= theta_ij on a line)
        line["theta_ij"] = (TH[fr] - TH[to] - shift[:, None]).reshape(-1)
        line["P_loss_exact"] = np.repeat(g_line, nT) * line["theta_ij"].to_numpy() ** 2
        if len(inst.E_dV):  # Eq. (8V): plus g (dV_i' - dV_j)^2, dV_i' = (1 + dV_i) / tap - 1
            tap = np.array([float(inst.tap[e]) for e in inst.E])
            line["u_ij"] = ((1.0 + DV[fr]) / tap[:, None] - 1.0 - DV[to]).reshape(-1)
            in_dV = np.repeat([e in inst.E_dV for e in inst.E], nT)
            u_bar = np.repeat([float(inst.u_bar[e]) if e in inst.E_dV else 1.0 for e in inst.E], nT)
            line["P_loss_exact"] += np.where(in_dV, np.repeat(g_line, nT) * line["u_ij"].to_numpy() ** 2, 0.0)
            # |u_ij| / u_bar_ij: how much of the (8V) domain the voltage difference uses
            line["u_domain_used"] = np.where(in_dV, line["u_ij"].abs().to_numpy() / np.where(u_bar > 0, u_bar, 1.0), 0.0)
        width = np.array([float(sum(inst.seg_width[e, s] for s in inst.S)) for e in inst.E])
        # |theta_ij'| / theta_bar_ij: how much of the loss domain the angle uses; 0 on a lossless line,
        # which has no domain (docs/model.md)
        lossy = np.repeat([float(inst.g_ij[e]) != 0 for e in inst.E], nT)
        line["loss_domain_used"] = np.where(lossy, line["theta_ij"].abs().to_numpy() / np.repeat(width, nT), 0.0)
    else:
        line = pd.DataFrame(columns=["P_ij", "P_ji", "Q_ij", "Q_ji", "P_loss"],
                            index=pd.MultiIndex.from_tuples([], names=["line", "t"]))
    dt = float(pyo.value(inst.dt_D))
    summary = LPSummary(
        objective=float(pyo.value(inst.objective)),
        cost_usd=float(gen["cost"].sum() * dt / 3600.0),
        cost_lp_usd=float(gen["cost_rate"].sum() * dt / 3600.0),
        penalty_usd=float(pyo.value(inst.kappa) / len(gens) * dt * (gen["dw"].abs().sum())),
        variables=int(inst.nvariables()),
        constraints=int(inst.nconstraints()),
        # at the first step of the instance (t0; a contingency scenario's event step, opf.security)
        P_loss_total_MW_t0=float(line.xs(float(inst.t[inst.TD.first()]), level="t")["P_loss"].sum() * S_base)
        if len(line) else 0.0,
    )
    if len(line):
        summary.loss_relaxation_gap_MW = _loss_relaxation_gap(inst, line) * S_base
        first = line.xs(float(inst.t[inst.TD.first()]), level="t")
        summary.loss_model_excess_MW = float((first["P_loss"] - first["P_loss_exact"]).sum() * S_base)
        summary.loss_domain_max_used = float(line["loss_domain_used"].max())
        if "u_domain_used" in line:
            summary.loss_domain_max_used = max(summary.loss_domain_max_used, float(line["u_domain_used"].max()))
    storage = empty_storage()
    if len(getattr(inst, "B", ())):
        storage = _table(inst, inst.B, ["P_b", "P_dis", "P_ch", "SoC"], values)
        storage["P_b_r"] = [_interval_value(inst.P_b_r, b, inst.ts_of[k], inst.TS) for b in inst.B for k in inst.TD]
        both = np.minimum(storage["P_dis"].to_numpy(), storage["P_ch"].to_numpy())
        # Eq. (B3)'s losses make charging and discharging at once a waste of energy: the LP uses it only
        # to lose energy it must not keep (docs/model.md); checked here, not assumed
        summary.storage_simultaneous_MW = float(both.max() * S_base)
        summary.storage_cost_usd = float(pyo.value(inst.storage_cost))
        summary.cost_usd += summary.storage_cost_usd  # the operation cost, as the simulated one counts it
        if summary.storage_simultaneous_MW > SIMULTANEOUS_WARN_MW:
            worst = storage.index.get_level_values("storage")[int(np.argmax(both))]
            summary.storage_warnings.append(
                f"battery {worst!r} charges and discharges at once, {summary.storage_simultaneous_MW:.3g} MW: the LP "
                "sheds energy it may not keep (a full battery under equal_initial, or SoC_max binding; "
                "docs/model.md, \"Storage\")")
    return Results(gen, bus, line, summary, storage)


def _interval_value(var, b, n, TS) -> float:
    """A set-point's value in interval n, or the last one before it with a value (as _set_points)."""
    for m in reversed([s for s in TS if s <= n]):
        if var[b, m].value is not None:
            return float(var[b, m].value)
    return math.nan


def _loss_relaxation_gap(inst, line: pd.DataFrame) -> float:
    """max over lines and steps of P_loss minus the piecewise-linear loss of |theta_ij'| (and of
    |dV_i' - dV_j| on the lines of Eq. (8V)): zero when Eqs. (10)-(12) are exact.  The piecewise-
    linear function of a convex g x^2 is the largest of its chords' lines (arrays: line x time)."""
    E, S, nT = list(inst.E), list(inst.S), len(inst.TN)
    th = line["theta_ij"].abs().to_numpy().reshape(len(E), nT)
    slopes = np.array([[float(inst.alpha[e, s]) for s in S] for e in E])
    icpts = np.array([[float(inst.loss_icpt[e, s]) for s in S] for e in E])
    model = (slopes[:, :, None] * th[:, None, :] + icpts[:, :, None]).max(axis=1)
    lossless = np.array([float(inst.g_ij[e]) == 0 for e in E])
    model[lossless] = 0.0
    if len(inst.E_dV):
        u = line["u_ij"].abs().to_numpy().reshape(len(E), nT)
        for n, e in enumerate(E):
            if e in inst.E_dV:
                a = np.array([float(inst.alpha_V[e, s]) for s in S])
                c = np.array([float(inst.loss_V_icpt[e, s]) for s in S])
                model[n] += (a[:, None] * u[n][None, :] + c[:, None]).max(axis=0)
    P_loss = line["P_loss"].to_numpy().reshape(len(E), nT)
    return float(max(0.0, (P_loss - model).max()))
