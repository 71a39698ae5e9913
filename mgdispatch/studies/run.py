"""``mgdispatch run``: read, validate, solve the requested case studies, write summary.json.

:func:`run_cases` returns a :class:`RunSummary`; :meth:`RunSummary.to_json` is the
machine-readable contract of a run (summary.json): for each case ``cases.<k>`` holds
``cost_usd`` (Table II quadratic cost of the simulated P_m trajectory), the frequency metrics
per generator (``nadir_hz``, ``nadir_t_s``, ``rocof_max_hz_s``, ``df_T_mhz``, ``settling_s``)
and, for Case 0, ``cost_lp_usd`` (the same cost of the LP's P_m), ``objective`` (the LP
objective), ``status``, ``solver`` and the model size; ``savings_pct`` and
``lp_vs_simulation`` compare the cases; ``timings_s`` at the top level holds the per-stage
times (the schema of :mod:`mgdispatch.stages`).  With ``simulate=False`` only Case 0's LP is
solved and ``cost_usd`` is its LP cost.  ``cases="opf"`` solves the standard OPF alone (the
steady snapshot at t0, no dynamics, no simulation): ``cases.opf`` holds ``cost_usd_per_h`` (Table
II's cost rate of the dispatch), ``P_g_MW``, ``Q_g_MVAr`` per generator and ``losses_MW``.
``cases="security"`` runs Cases 0, 1, 2 and the security study (mgdispatch.studies.security.study):
``security`` holds the limits, the contingencies, ``scenarios`` (the base case and every contingency
under the security-constrained dispatch: ``id``, ``nadir_hz``, ``nadir_t_s``, ``rocof_hz_s``,
``qss_mhz``, ``shed_mw``, ``secure``, ``cost_usd``, all from the simulation, and ``lp`` with the LP's
own values), ``baselines`` (the same per scenario under the set-points of Cases 0, 1 and 2) and
``cost_of_security_usd``.
``references`` (only when the workbook's ``references`` sheet names a result of this run) compares
with the published values: per quantity (``case0_cost_usd`` ... ``savings_pct``,
``opf_cost_usd_per_h``) the workbook's ``value`` and ``source``, ``ours``, ``difference`` (ours -
value, in the quantity's unit) and ``difference_pct`` (relative to the value, in %).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from .. import __version__
from .._fs import atomic_writes, json_text, unwritable_reason, why_unwritable
from ..data.case import Case
from ..data.validate import read_case
from ..errors import Issue, OutputError, WorkbookError
from ..opf.problem import Solution
from ..opf.solve import solve_opf
from ..stages import Stages
from .security import traces as security_traces
from .case_summary import AnyCaseSummary, LPCaseSummary, LPFields, OPFSummary
from .metrics import LPVersusSimulation, lp_vs_simulation
from .mpc.summary import MpcSummary
from .paper.names import CASE_KEYS
from .paper.cases import CaseResult, run_case_studies


@dataclass
class RunSummary:
    """What a run found: per case its summary (the JSON contract of one case), the savings of
    Case 0 against Case 1, Case 0's LP against its simulation, the stage timings, and (not in
    the JSON) the full results behind them."""

    workbook: str | None  # None: an mpc file's that does not say (of_mpc_file)
    case_info: dict[str, Any]
    cases: dict[str, AnyCaseSummary]
    timings_s: dict[str, float]
    savings_pct: float | None = None
    lp_vs_simulation: LPVersusSimulation | None = None
    results: dict[str, CaseResult] = field(default_factory=dict, repr=False)
    lp: Solution | None = field(default=None, repr=False)  # Case 0's LP (or the first case's OPF)
    version: str | None = __version__
    references: dict[str, Comparison] = field(default_factory=dict)  # quantity -> compare_references' entry
    security: Any = field(default=None, repr=False)  # studies.security.study.SecurityStudy (--case security)
    mpc: MpcSummary | None = None  # an mpc run's (mgdispatch.studies.mpc.run)

    @classmethod
    def of_mpc_file(cls, data: dict[str, Any]) -> "RunSummary":
        """An mpc run folder's summary.json (a JSON object with an ``mpc`` object), leniently: what the
        report reads of it (the workbook, the mgdispatch, the case_info, the timings and the ``mpc``
        block, MpcSummary.from_json); a field the file lacks is None (the workbook, the version) or empty."""
        def obj(key):
            v = data.get(key)
            return dict(v) if isinstance(v, dict) else {}

        wb, version = data.get("workbook"), data.get("mgdispatch")
        return cls(None if wb is None else str(wb), obj("case_info"), {}, obj("timings_s"),
                   version=None if version is None else str(version), mpc=MpcSummary.from_json(data["mpc"]))

    def to_json(self) -> dict[str, Any]:
        """The contents of summary.json."""
        out: dict[str, Any] = {"workbook": self.workbook, "mgdispatch": self.version,
                               "cases": {k: c.to_json() for k, c in self.cases.items()},
                               "case_info": self.case_info, "timings_s": self.timings_s}
        if self.savings_pct is not None:
            out["savings_pct"] = self.savings_pct
        if self.lp_vs_simulation is not None:
            out["lp_vs_simulation"] = self.lp_vs_simulation.to_json()
        if self.references:
            out["references"] = {q: c.to_json() for q, c in self.references.items()}
        if self.security is not None:
            out["security"] = self.security.summary().to_json()
        if self.mpc is not None:
            out["mpc"] = self.mpc.to_json()
        return out


#: ``--case opf``: the standard OPF alone.
OPF_KEY = "opf"
#: ``--case security``: Cases 0, 1, 2 and the security study (studies.security.study).
SECURITY_KEY = "security"


#: What a row of the ``references`` sheet compares with: quantity -> (key in ``cases``, its field);
#: a key of None is a field of the summary itself.  The schema's ``quantity`` choices, in report order.
REFERENCE_QUANTITIES = {
    "case0_cost_usd": ("0", "cost_usd"), "case1_cost_usd": ("1", "cost_usd"), "case2_cost_usd": ("2", "cost_usd"),
    "savings_pct": (None, "savings_pct"), OPF_KEY + "_cost_usd_per_h": (OPF_KEY, "cost_usd_per_h"),
}


def ours_of(summary: RunSummary, quantity: str) -> float | None:
    """This run's value of a reference quantity, or None when the run did not compute it."""
    key, name = REFERENCE_QUANTITIES[quantity]
    value = getattr(summary if key is None else summary.cases.get(key), name, None)
    return None if value is None else float(value)


@dataclass(frozen=True)
class Comparison:
    """One published value against ours: the workbook's value and source, ours, the difference (ours -
    value, in the quantity's unit) and it relative to the value [%] (None for a value of 0)."""

    value: float
    source: str
    ours: float
    difference: float
    difference_pct: float | None

    def to_json(self) -> dict[str, Any]:
        return {"value": self.value, "source": self.source, "ours": self.ours, "difference": self.difference,
                "difference_pct": self.difference_pct}


def compare_references(case: Case, summary: RunSummary) -> dict[str, Comparison]:
    """The workbook's references that this run can compare with (:meth:`Case.reference`): per
    quantity its value and source, ours and the difference.  Nothing for a quantity the workbook
    does not name: no published number is known to the package."""
    out = {}
    for q in REFERENCE_QUANTITIES:
        ref, ours = case.reference(q), ours_of(summary, q)
        if ref is None or ours is None:
            continue
        out[q] = Comparison(ref.value, ref.source, ours, ours - ref.value,
                            100.0 * (ours - ref.value) / abs(ref.value) if ref.value else None)
    return out


def _case_keys(spec: str) -> list[str]:
    spec = str(spec).strip().lower()
    if spec == "all":
        return list(CASE_KEYS)
    if spec == OPF_KEY:
        return [OPF_KEY]
    if spec == SECURITY_KEY:
        return [*CASE_KEYS, SECURITY_KEY]
    keys = [k.strip() for k in spec.split(",") if k.strip()]
    bad = [k for k in keys if k not in CASE_KEYS]
    if bad or not keys:
        raise ValueError(f"--case must be 0, 1, 2, a comma list of them, all, opf (the standard OPF alone) or "
                         f"security (Cases 0, 1, 2 and every contingency) (got {spec!r})")
    return keys


def opf_summary(dispatch: Solution, case: Case) -> OPFSummary:
    """The standard OPF alone: the steady dispatch at t0, its cost rate [$/h] and its losses."""
    res = dispatch.results
    g = res.gen.xs(res.gen.index.get_level_values("t").min(), level="t")
    S_base = float(case.settings["S_base"])
    return OPFSummary(float(g["cost"].sum()), {str(k): float(v) * S_base for k, v in g["P_e"].items()},
                      {str(k): float(v) * S_base for k, v in g["Q_e"].items()},
                      float(dispatch.summary.P_loss_total_MW_t0), LPFields.of(dispatch))


def run_cases(workbook: str | os.PathLike, cases: str = "0", out: str | os.PathLike | None = None,
              solver: str | None = None, method: str | None = None, tee: bool = False,
              simulate: bool = True, stages: Stages | None = None, case: Case | None = None) -> RunSummary:
    """Run the case studies named by ``cases`` and return (and, with ``out``, write) the summary.

    Each case is simulated (cost_usd from the simulated P_m); with ``simulate=False`` only Case 0's
    LP is solved and cost_usd is the quadratic cost of its P_m trajectory.  A ``case`` already
    read from ``workbook`` is used as it is; ``stages`` times and announces each stage.
    """
    try:
        keys = _case_keys(cases)
    except ValueError as exc:
        raise WorkbookError([Issue(None, None, str(exc))]) from None
    if not simulate and keys not in (["0"], [OPF_KEY]):
        raise WorkbookError([Issue(None, None, "--no-simulate runs Case 0's LP only; use --case 0 "
                                               "(or --case opf, which never simulates)")])
    if out:
        check_out(Path(out))  # before the long run: an unwritable folder fails at once
    stages = stages if stages is not None else Stages()
    case = case if case is not None else read_case(workbook, stages=stages)
    summary = RunSummary(str(workbook), case.summary(), {}, {})
    if keys == [OPF_KEY]:
        d = solve_opf(case, dynamics=False, solver=solver, method=method, tee=tee, stages=stages.sub("opf"))
        summary.cases[OPF_KEY] = opf_summary(d, case)
        summary.lp = d
    elif not simulate:
        d = solve_opf(case, solver=solver, method=method, tee=tee, stages=stages.sub("case0"))
        summary.cases["0"] = LPCaseSummary.of(d)
        summary.lp = d
    else:
        studied = [k for k in keys if k != SECURITY_KEY]
        results = run_case_studies(case, studied, solver=solver, method=method, tee=tee, stages=stages)
        if SECURITY_KEY in keys:
            from .security.study import run_security_study
            summary.security = run_security_study(case, solver=solver, method=method, tee=tee, stages=stages,
                                                  cases=results)
        summary.results = results
        summary.cases = {k: r.summary() for k, r in results.items()}
        if "0" in results and "1" in results:
            c0, c1 = results["0"].cost_usd, results["1"].cost_usd
            summary.savings_pct = 100.0 * (c1 - c0) / c1
        if "0" in results:
            summary.lp_vs_simulation = lp_vs_simulation(case, results["0"])
        summary.lp = results[keys[0]].dispatch
    summary.references = compare_references(case, summary)
    summary.timings_s = dict(stages.timings_s)  # the run's stages (a caller's later stages are not the run's)
    if out:
        write_run(summary, Path(out))
    return summary


#: The files :func:`write_run` puts into its folder.
RUN_FILES = ("results.xlsx", "summary.json")


def check_out(out: Path) -> None:
    """Refuse an output folder :func:`write_run` could not write: a file, a path through a file, a
    folder (or the nearest existing parent) without write permission, a results file that is a
    folder.  Creates nothing (a run that fails later leaves no empty folder)."""
    if out.exists() and not out.is_dir():
        raise OutputError(f"cannot write the results to {out}: it exists and is not a folder; choose another --out")
    why = unwritable_reason(out)
    if why is None:
        why = next((f"{out / n} is a folder" for n in RUN_FILES if (out / n).is_dir()), None)
    if why is not None:
        raise OutputError(f"cannot write the results to {out}: {why}")


def write_run(summary: RunSummary, out: Path, extra: dict[str, pd.DataFrame] | None = None,
              stages: Stages | None = None) -> list[Path]:
    """``out/results.xlsx`` (the LP's res_* tables, each case's trajectories and ``extra`` sheets)
    and ``out/summary.json``, whose ``timings_s["write"]`` is the time of results.xlsx (timed by
    ``stages``; default: silently, into the summary's timings)."""
    stages = stages if stages is not None else Stages(timings_s=summary.timings_s)
    sheets = {**(extra or {}), **trajectory_sheets(summary.results)}
    traces = summary.security.traces if summary.security is not None else {}
    sheets.update(security_traces.sheets(traces))

    def results(tmp):
        with stages("write", str(out / "results.xlsx")):
            summary.lp.results.to_excel(tmp, extra=sheets, record=summary.lp.record())

    parquet = [(out / security_traces.PARQUET[name], lambda tmp, df=df: df.to_parquet(tmp, engine="pyarrow", index=False),
                ".parquet") for name, df in traces.items()]
    try:  # all or none: a full disk leaves the earlier results as they were, and no empty folder
        written = atomic_writes([(out / "results.xlsx", results, ".xlsx"),
                                 (out / "summary.json", lambda tmp: Path(tmp).write_text(
                                     json_text(summary.to_json()), encoding="utf-8"), ".json"), *parquet])
    except OSError as exc:
        raise OutputError(f"cannot write the results to {out}: {why_unwritable(out, exc)}; nothing was written "
                          "(an earlier run's files there are as they were)") from None
    for name in security_traces.PARQUET.values():  # an earlier security run's: not this summary's
        stale = out / name
        if stale not in written and stale.is_file() and not stale.is_symlink():
            stale.unlink()
    return written


def trajectory_sheets(results: dict[str, CaseResult]) -> dict[str, pd.DataFrame]:
    """``sim_case<k>``: each case's simulated trajectories on the fast grid (t x gen columns)."""
    sheets = {}
    for k, r in results.items():
        g = r.grid
        cols = {}
        for name in ("f_hz", "P_m", "P_e", "P_r"):
            arr = getattr(g, name)
            for j, gen in enumerate(g.gen_ids):
                cols[f"{name}[{gen}]"] = arr[:, j]
        sheets[f"sim_case{k}"] = pd.DataFrame(cols, index=pd.Index(g.t, name="t"))
    return sheets
