"""Solve the LP for a Case: build the instance, solve it, extract the results.

The one path from a Case to Results used by the CLI, the case studies and the tests:
``solve_opf(case)`` is Case 0's dynamics-aware OPF, ``solve_opf(case, dynamics=False)``
the standard OPF snapshot that Cases 1 and 2 start from.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..data.case import Case
from ..data.solver_options import check_native_options, parse_solver_options
from ..errors import Issue, SolveError, WorkbookError
from ..stages import Stages
from .backends import BACKENDS, SolveStatus, check_native, preferred_formulation, solve
from .model import ModelOptions, build_model
from .params import MeasuredState, loss_penalty_of, theta_bar_of, to_pyomo_data, voltage_loss_domain
from .results import Results, extract

log = logging.getLogger(__name__)

#: Above this share of its domain a line's loss linearization counts as binding: widened and solved again.
DOMAIN_WARN = 0.999
#: Repairs (a wider domain, a higher loss_penalty) at most this many times, then warn.
MAX_REPAIRS = 4
#: Each repair multiplies the blank-cell loss_penalty by this.
PENALTY_STEP = 10.0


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
                   formulation: str | None = None, theta_bar_at_least: dict[str, float] | None = None,
                   loss_penalty: float | None = None, u_bar_at_least: dict[str, float] | None = None,
                   measured: MeasuredState | None = None):
    """The concrete Pyomo instance of the case (Case 0's LP, or the standard OPF), in the
    ``paper`` formulation (default) or the equivalent ``compact`` one (mgdispatch.opf.model);
    ``theta_bar_at_least``, ``u_bar_at_least`` and ``loss_penalty`` are :func:`solve_opf`'s repairs
    (params.to_pyomo_data); ``measured`` states the state at t0 as data (``initial_state="measured"``)."""
    from pyomo.common.gc_manager import PauseGC

    kw = {k: v for k, v in (("discretization", discretization), ("formulation", formulation)) if v}
    opts = ModelOptions(dynamics=dynamics, initial_state="steady" if measured is None else "measured", **kw)
    data = to_pyomo_data(case, dynamics=dynamics, theta_bar_at_least=theta_bar_at_least,
                         u_bar_at_least=u_bar_at_least, loss_penalty=loss_penalty, measured=measured)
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
              stages: Stages | None = None, measured: MeasuredState | None = None) -> Dispatch:
    """Build, solve (raising SolveError unless optimal) and extract.

    ``formulation`` defaults to the one the solver solves fastest (``backends.preferred_formulation``:
    compact for clarabel, the paper's for the others; both have the same optimum).  ``native``
    solver options are added to (and override) the workbook's ``solver_options``; ``stages``
    (see :mod:`mgdispatch.stages`) times and announces the build, solve and extract stages, which
    are also the Dispatch's own ``timings_s``.  ``measured`` (a MeasuredState) solves from that state
    at t0 instead of the synchronous steady state (mgdispatch.opf.model, initial_state)."""
    what = "Case 0 LP (dynamics-aware OPF)" if dynamics else "standard OPF"
    s = case.settings
    solver = solver or s["solver"]
    method = method or s["solver_method"]
    formulation = formulation or preferred_formulation(solver)
    native = {**workbook_options(case, solver), **(native or {})}
    if str(solver).lower() in BACKENDS:  # an unknown solver is find()'s to report (BackendUnavailable)
        check_native(str(solver).lower(), native)
    stages = stages if stages is not None else Stages()
    auto_domain, auto_penalty = s.get("theta_bar") is None, s.get("loss_penalty") is None
    penalty, at_least, u_at_least = loss_penalty_of(case), {}, {}
    timings = {"build": 0.0, "solve": 0.0, "extract": 0.0}
    repairs: list[str] = []
    for attempt in range(1 + MAX_REPAIRS):
        try:
            inst, res, status, stats = _solve_once(case, dynamics, solver, method, discretization, formulation,
                                                   native, tee, stages, what, (at_least, u_at_least), penalty, timings,
                                                   measured)
        except SolveError as exc:  # the domains' caps may be what makes the LP infeasible: widen them all
            infeasible = exc.status is not None and "infeasible" in str(exc.status.termination).lower()
            if not (infeasible and auto_domain) or attempt == MAX_REPAIRS:
                raise
            at_least, u_at_least = widened_domains(case, at_least, u_at_least)
            repairs.append(f"LP infeasible: every loss domain widened x{float(s['theta_bar_margin']):g}")
            log.info("solving again: %s", repairs[-1])
            continue
        binding = _binding_domains(res)
        gap = res.summary.get("loss_relaxation_gap_MW", 0.0)
        inexact = gap > loss_gap_tolerance_MW(case)
        if attempt == MAX_REPAIRS or not ((binding and auto_domain) or (inexact and auto_penalty)):
            break
        if binding and auto_domain:  # a domain held a flow: size every domain from this solution's angles
            margin = float(s["theta_bar_margin"])
            for col, floor in (("theta_ij", at_least), ("u_ij", u_at_least)):
                for e, v in _max_abs(res, col).items():
                    floor[e] = max(floor.get(e, 0.0), margin * v)
            repairs.append(f"loss domains resized to {margin:g} x the angles of the solution, where "
                           f"{len(binding)} bound ({', '.join(map(str, binding[:5]))}{' ...' if len(binding) > 5 else ''})")
        if inexact and auto_penalty:  # losses used as a dump load: price them higher, solve again
            penalty *= PENALTY_STEP
            repairs.append(f"loss_penalty raised to {penalty:.4g} $/(pu s) (modelled losses exceeded the "
                           f"loss of the angles by {gap * 1e3:.3g} kW)")
        log.info("solving again: %s", repairs[-1])
    for k, v in timings.items():
        stages.timings_s[stages.prefix + k] = v
    warnings = []
    used = res.summary.get("loss_domain_max_used", 0.0)
    if used >= DOMAIN_WARN:
        warnings.append(f"a line's loss-linearization domain binds (|theta_ij| reaches theta_bar_ij, used {used:.3f}); "
                        + ("it stays bound after widening it "
                           f"{MAX_REPAIRS} times" if auto_domain else "set system.theta_bar blank (a domain per line, "
                           "widened where it binds) or raise it"))
    if gap > loss_gap_tolerance_MW(case):
        warnings.append(f"modelled losses exceed the piecewise-linear loss of |theta| by up to {gap * 1e3:.2f} kW: "
                        "the LP uses losses as a dump load; " + (
                            f"still so with loss_penalty = {penalty:.4g}" if auto_penalty else
                            "raise system.loss_penalty or leave it blank (docs/decisions.md)"))
    warnings += res.summary.pop("storage_warnings", [])
    for w in warnings:
        log.warning(w)
    res.summary.update(loss_penalty=penalty, loss_repairs=repairs)
    res.summary.update(status=status.termination, solver=status.solver, solver_version=status.solver_version,
                       timings_s=dict(timings), warnings=warnings,
                       formulation="dynamics-aware" if dynamics else "standard OPF",
                       discretization=inst._mg_options.discretization,
                       lp_formulation=inst._mg_options.formulation, solver_stats=stats)
    return Dispatch(res, status, timings, inst if keep_instance else None, warnings, stats)


def _solve_once(case, dynamics, solver, method, discretization, formulation, native, tee, stages, what,
                floors, penalty, timings, measured=None):
    """One build, solve and extract (timings added to ``timings``)."""
    s = case.settings
    with stages("build", what) as st:
        inst = build_instance(case, dynamics=dynamics, discretization=discretization, formulation=formulation,
                              theta_bar_at_least=floors[0], u_bar_at_least=floors[1], loss_penalty=penalty,
                              measured=measured)
        st.detail = f"{what}: {inst.nvariables()} variables, {inst.nconstraints()} constraints"
    stats: dict[str, Any] = {}
    with stages("solve", f"{what} with {solver} ({method})") as st:
        status = solve(inst, solver, method=method, time_limit=s.get("time_limit"),
                       native=native, tee=tee, stats=stats)
        st.detail = f"{what}: {status.termination}"
    with stages("extract", what):
        res = extract(inst, case)
    timings["build"] += stages.timings_s[stages.prefix + "build"]
    timings["solve"] += status.wall_time_s  # the solver call itself
    timings["extract"] += stages.timings_s[stages.prefix + "extract"]
    return inst, res, status, stats


def widened_domains(case: Case, theta_floor: dict, u_floor: dict) -> tuple[dict, dict]:
    """Every loss domain (theta_bar and the (8V) u_bar) theta_bar_margin times the one the floors
    give now: the repair of an LP the domains' caps make infeasible (here and in opf.persistent)."""
    margin = float(case.settings["theta_bar_margin"])
    return ({e: margin * v for e, v in theta_bar_of(case, theta_floor).items()},
            {e: margin * v for e, v in voltage_loss_domain(case, u_floor).items()})


def loss_gap_tolerance_MW(case: Case) -> float:
    """Above this the loss relaxation counts as inexact: 1e-6 of the base-case load, at least 1 W."""
    return max(1e-6 * float(case.loads["P_d"].abs().sum() * case.settings["load_scale"]), 1e-6)


def _max_abs(res: Results, column: str) -> dict:
    """max over the horizon of the absolute value of a line column (theta_ij', u_ij) per line."""
    if column not in res.line:
        return {}
    return res.line[column].abs().groupby(level="line", sort=False).max().to_dict()


def _binding_domains(res: Results) -> list:
    """The lines whose |theta_ij'| reaches DOMAIN_WARN of their loss domain somewhere in the horizon."""
    line = res.line
    if not len(line) or "loss_domain_used" not in line:
        return []
    used = line["loss_domain_used"]
    if "u_domain_used" in line:
        used = np.maximum(used, line["u_domain_used"])
    used = used.groupby(level="line", sort=False).max()
    return [e for e, u in used.items() if u >= DOMAIN_WARN]
