"""Solve the LP for a Case: build the instance, solve it, extract the results.

The one path from a Case to Results used by the CLI, the case studies and the tests:
``solve_opf(case)`` is Case 0's dynamics-aware OPF, ``solve_opf(case, dynamics=False)``
the standard OPF snapshot that Cases 1 and 2 start from.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

from .backends import SolveStatus, parse_native_options, preferred_formulation, solve
from .case import Case
from .io import to_pyomo_data
from .model import ModelOptions, build_model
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
    ``paper`` formulation (default) or the equivalent ``compact`` one (mgdispatch.model)."""
    from pyomo.common.gc_manager import PauseGC

    kw = {k: v for k, v in (("discretization", discretization), ("formulation", formulation)) if v}
    opts = ModelOptions(dynamics=dynamics, **kw)
    data = to_pyomo_data(case, dynamics=dynamics)
    with PauseGC():  # the build allocates ~10^6 small objects; cyclic GC passes over them cost ~20 %
        return build_model(opts).create_instance(data)


class SolutionView:
    """A solved instance as :func:`mgdispatch.results.extract` reads it, for either formulation:
    in the compact formulation the defined quantities (P_ij ..., P_e, Q_e) are Expressions, which
    answer ``.value`` here like Vars; everything else is the instance's own component."""

    def __init__(self, instance):
        self._inst = instance

    def __getattr__(self, name):
        import pyomo.environ as pyo

        comp = getattr(self._inst, name)
        if isinstance(comp, pyo.Expression) and comp.is_indexed():
            return _Values(comp)
        return comp


class _Value(float):
    """A number with the ``.value`` of a Var (pyo.value reads it as the number it is)."""

    @property
    def value(self) -> float:
        return float(self)


from pyomo.common.numeric_types import RegisterNumericType  # noqa: E402

RegisterNumericType(_Value)


class _Values:
    def __init__(self, comp):
        self._comp = comp

    def __getitem__(self, idx):
        import pyomo.environ as pyo

        return _Value(pyo.value(self._comp[idx]))


def solve_opf(case: Case, dynamics: bool = True, solver: str | None = None, method: str | None = None,
              discretization: str | None = None, tee: bool = False, keep_instance: bool = False,
              formulation: str | None = None, native: dict[str, Any] | None = None, progress=None) -> Dispatch:
    """Build, solve (raising SolveError unless optimal) and extract.

    ``formulation`` defaults to the one the solver solves fastest (``backends.preferred_formulation``:
    compact for clarabel, the paper's for the others; both have the same optimum).  ``native``
    solver options are added to (and override) the workbook's ``solver_options``; ``progress``
    (see :mod:`mgdispatch.progress`) hears of the build and solve stages."""
    from .progress import silent

    progress = progress or silent()
    what = "Case 0 LP (dynamics-aware OPF)" if dynamics else "standard OPF"
    s = case.settings
    formulation = formulation or preferred_formulation(solver or s["solver"])
    timings: dict[str, float] = {}
    progress.start("build", what)
    t0 = time.perf_counter()
    try:
        inst = build_instance(case, dynamics=dynamics, discretization=discretization, formulation=formulation)
    except BaseException:
        progress.failed("build")
        raise
    timings["build"] = time.perf_counter() - t0
    progress.done("build", timings["build"], f"{what}: {inst.nvariables()} variables, {inst.nconstraints()} constraints")
    stats: dict[str, Any] = {}
    progress.start("solve", f"{what} with {solver or s['solver']} ({method or s['solver_method']})")
    try:
        status = solve(inst, solver or s["solver"], method=method or s["solver_method"], time_limit=s.get("time_limit"),
                       native={**parse_native_options(s.get("solver_options")), **(native or {})}, tee=tee,
                       stats=stats)
    except BaseException:
        progress.failed("solve")
        raise
    timings["solve"] = status.wall_time_s
    progress.done("solve", timings["solve"], f"{what}: {status.termination}")
    t0 = time.perf_counter()
    res = extract(SolutionView(inst), case)
    timings["extract"] = time.perf_counter() - t0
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
                       timings_s=timings, warnings=warnings,
                       formulation="dynamics-aware" if dynamics else "standard OPF",
                       discretization=inst._mg_options.discretization,
                       lp_formulation=inst._mg_options.formulation, solver_stats=stats)
    return Dispatch(res, status, timings, inst if keep_instance else None, warnings, stats)
