"""Solve the LP for a Case: build the instance, solve it, extract the results.

The one path from a Case to Results used by the CLI, the case studies and the tests:
``solve_opf(case)`` is Case 0's dynamics-aware OPF, ``solve_opf(case, dynamics=False)``
the standard OPF snapshot that Cases 1 and 2 start from.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

from ..data.case import Case
from ..data.solver_options import check_native_options, parse_solver_options
from ..errors import Issue, WorkbookError
from ..stages import Stages
from .backends import BACKENDS, SolveStatus, check_native, preferred_formulation, solve
from .model import ModelOptions, build_model
from .params import to_pyomo_data
from .results import Results, extract

log = logging.getLogger(__name__)

#: Above this share of its domain a line's loss linearization is reported as (nearly) binding.
DOMAIN_WARN = 0.999


@dataclass
class Dispatch:
    """A solved LP: results, solver status, per-stage timings (s) and the instance."""

    results: Results
    status: SolveStatus
    timings_s: dict[str, float]
    instance: Any = field(repr=False, default=None)
    warnings: list[str] = field(default_factory=list)
    solver_stats: dict[str, Any] = field(default_factory=dict)  # iterations, solver time (backends.solve)


def build_instance(case: Case, dynamics: bool = True, discretization: str | None = None,
                   formulation: str | None = None):
    """The concrete Pyomo instance of the case (Case 0's LP, or the standard OPF), in the
    ``paper`` formulation (default) or the equivalent ``compact`` one (mgdispatch.opf.model)."""
    from pyomo.common.gc_manager import PauseGC

    kw = {k: v for k, v in (("discretization", discretization), ("formulation", formulation)) if v}
    opts = ModelOptions(dynamics=dynamics, **kw)
    data = to_pyomo_data(case, dynamics=dynamics)
    with PauseGC():  # the build allocates ~10^6 small objects; cyclic GC passes over them cost ~20 %
        return build_model(opts).create_instance(data)


def workbook_options(case: Case, solver: str) -> dict[str, Any]:
    """The workbook's ``system.solver_options`` for ``solver``, checked against that backend's
    allow-list (the run's solver may differ from ``system.solver``: ``--solver``, ``solver=``);
    a WorkbookError naming the cell otherwise.  Before any solver is looked up or model built."""
    text = case.settings.get("solver_options")
    cell = case.locator.cell("system", "solver_options", "value")
    try:
        options = parse_solver_options(text)
    except ValueError as exc:
        raise WorkbookError([Issue("system", cell, f"solver_options: {exc}")], path=case.source) from None
    key = str(solver).lower()
    problems = check_native_options(key, options) if key in BACKENDS and options else []
    if problems:
        raise WorkbookError([Issue("system", cell, f"solver_options {text!r} not valid for {key}: {p}")
                             for p in problems], path=case.source)
    return options


def solve_opf(case: Case, dynamics: bool = True, solver: str | None = None, method: str | None = None,
              discretization: str | None = None, tee: bool = False, keep_instance: bool = False,
              formulation: str | None = None, native: dict[str, Any] | None = None,
              stages: Stages | None = None) -> Dispatch:
    """Build, solve (raising SolveError unless optimal) and extract.

    ``formulation`` defaults to the one the solver solves fastest (``backends.preferred_formulation``:
    compact for clarabel, the paper's for the others; both have the same optimum).  ``native``
    solver options are added to (and override) the workbook's ``solver_options``; ``stages``
    (see :mod:`mgdispatch.stages`) times and announces the build, solve and extract stages, which
    are also the Dispatch's own ``timings_s``."""
    what = "Case 0 LP (dynamics-aware OPF)" if dynamics else "standard OPF"
    s = case.settings
    solver = solver or s["solver"]
    method = method or s["solver_method"]
    formulation = formulation or preferred_formulation(solver)
    native = {**workbook_options(case, solver), **(native or {})}
    if str(solver).lower() in BACKENDS:  # an unknown solver is find()'s to report (BackendUnavailable)
        check_native(str(solver).lower(), native)
    stages = stages if stages is not None else Stages()
    with stages("build", what) as st:
        inst = build_instance(case, dynamics=dynamics, discretization=discretization, formulation=formulation)
        st.detail = f"{what}: {inst.nvariables()} variables, {inst.nconstraints()} constraints"
    stats: dict[str, Any] = {}
    with stages("solve", f"{what} with {solver} ({method})") as st:
        status = solve(inst, solver, method=method, time_limit=s.get("time_limit"),
                       native=native, tee=tee, stats=stats)
        st.detail = f"{what}: {status.termination}"
    with stages("extract", what):
        res = extract(inst, case)
    stages.timings_s[stages.prefix + "solve"] = status.wall_time_s  # the solver call itself
    timings = {k: stages.timings_s[stages.prefix + k] for k in ("build", "solve", "extract")}
    warnings = []
    used = res.summary.get("loss_domain_max_used", 0.0)
    if used >= DOMAIN_WARN:
        warnings.append(f"a line's loss-linearization domain binds (|theta_ij| reaches theta_bar_ij); raise "
                        f"system.theta_bar_margin or set system.theta_bar (used {used:.3f} of the domain)")
    gap = res.summary.get("loss_relaxation_gap_MW", 0.0)
    if gap > 1e-4:
        warnings.append(f"modelled losses exceed the piecewise-linear loss of |theta| by up to {gap * 1e3:.2f} kW: "
                        "the LP uses losses as a dump load; raise system.loss_penalty (docs/decisions.md)")
    for w in warnings:
        log.warning(w)
    res.summary.update(status=status.termination, solver=status.solver, solver_version=status.solver_version,
                       timings_s=dict(timings), warnings=warnings,
                       formulation="dynamics-aware" if dynamics else "standard OPF",
                       discretization=inst._mg_options.discretization,
                       lp_formulation=inst._mg_options.formulation, solver_stats=stats)
    return Dispatch(res, status, timings, inst if keep_instance else None, warnings, stats)
