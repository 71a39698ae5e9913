"""LP solver backends: a small registry over Pyomo's solver interfaces (exports: :mod:`mgdispatch.opf.export`).

``solve(instance, name, options)`` picks the first Pyomo interface of the named
solver that is available, translates the common options (time limit,
tolerance, method, threads) to the solver's own names, solves with
``load_solutions=False``, checks the termination condition, and only then loads
the solution.  The result is a :class:`SolveStatus`; a failed solve is a status
(and a :class:`~mgdispatch.errors.SolveError` when asked to raise), never an
unexplained traceback.

Two kinds of backend sit behind the same ``solve``: ``pyomo`` ones go through a Pyomo
solver interface; ``matrix`` ones (``clarabel``, :mod:`mgdispatch.opf.clarabel`) take the
instance's matrices from Pyomo's standard-form compiler, solve in-process and load the primal
solution back into the Pyomo variables.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

from .. import interrupts
from ..data.solver_options import check_native_options
from ..errors import BackendUnavailable, SolveError, SolverOptionError
from .clarabel import ClarabelSolver

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Backend:
    """One solver: the Pyomo names to try (newest first) and its option names."""

    name: str
    pyomo_names: tuple[str, ...]
    time_limit: str | None
    tolerance: tuple[str, ...]  # primal/dual feasibility (or optimality) tolerance names
    threads: str | None
    methods: dict[str, dict[str, Any]]  # common method -> native options
    license: str
    kind: str = "pyomo"  # "pyomo": a Pyomo solver interface; "matrix": standard form solved in-process
    formulation: str = "paper"  # the model formulation this backend solves fastest (docs/performance.md)


BACKENDS: dict[str, Backend] = {
    b.name: b
    for b in (
        Backend("highs", ("highs", "appsi_highs"), "time_limit",
                ("primal_feasibility_tolerance", "dual_feasibility_tolerance", "ipm_optimality_tolerance"), "threads",
                {"auto": {}, "ipm": {"solver": "ipm", "run_crossover": "off"},
                 "simplex": {"solver": "simplex"}, "pdlp": {"solver": "pdlp"}}, "MIT (highspy wheel)"),
        # glpsol takes whole seconds; Pyomo's glpk interface cannot read an --interior solution
        Backend("glpk", ("glpk",), "tmlim", (), None, {"auto": {}, "simplex": {}}, "GPL (glpsol)"),
        Backend("cbc", ("cbc",), "seconds", ("primalTolerance", "dualTolerance"), "threads",
                {"auto": {}, "ipm": {"barrier": ""}, "simplex": {"dualSimplex": ""}}, "EPL (coinor-cbc)"),
        Backend("cplex", ("cplex_direct", "cplex"), "timelimit", ("simplex_tolerances_feasibility",), "threads",
                {"auto": {}, "ipm": {"lpmethod": 4}, "simplex": {"lpmethod": 2}}, "commercial"),
        Backend("gurobi", ("gurobi_direct", "gurobi"), "TimeLimit", ("FeasibilityTol", "OptimalityTol"), "Threads",
                {"auto": {}, "ipm": {"Method": 2}, "simplex": {"Method": 1}, "pdlp": {"Method": 2}}, "commercial"),
        Backend("xpress", ("xpress_direct", "xpress"), "maxtime", ("feastol",), "threads",
                {"auto": {}, "ipm": {"defaultalg": 4}, "simplex": {"defaultalg": 2}}, "commercial"),
        Backend("mosek", ("mosek_direct", "mosek"), "dparam.optimizer_max_time", ("dparam.intpnt_tol_pfeas",),
                "iparam.num_threads", {"auto": {}, "ipm": {}, "simplex": {"iparam.optimizer": "free_simplex"}},
                "commercial"),
        Backend("clarabel", ("clarabel",), "time_limit", ("tol_feas", "tol_gap_abs", "tol_gap_rel"), "max_threads",
                {"auto": {}, "ipm": {}}, "Apache-2.0 (clarabel wheel, a dependency)", kind="matrix",
                formulation="compact"),
    )
}

DEFAULT = "highs"


@dataclass
class SolveStatus:
    """What a solve did.  ``ok`` is True only for an optimal solution that was loaded."""

    ok: bool
    termination: str
    solver: str
    solver_version: str | None
    wall_time_s: float
    objective: float | None
    message: str
    interface: str | None = None
    options: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _factory(pyomo_name: str):
    import pyomo.environ  # noqa: F401 - registers the solver plugins
    from pyomo.opt import SolverFactory

    try:
        solver = SolverFactory(pyomo_name)
    except Exception:  # noqa: BLE001 - an interface that cannot even be built is "not available"
        return None
    try:
        if solver is None or not solver.available(exception_flag=False):
            return None
    except Exception:  # noqa: BLE001
        return None
    return solver


def _version(solver) -> str | None:
    try:
        v = solver.version()
    except Exception:  # noqa: BLE001
        return None
    if isinstance(v, tuple):
        return ".".join(str(p) for p in v)
    return None if v is None else str(v)


def preferred_formulation(name: str) -> str:
    """The formulation (mgdispatch.opf.model.FORMULATIONS) a solver gets unless one is asked for: the
    faster one for that backend, both having the same optimum (docs/performance.md); "paper" for
    an unknown name (find() reports it)."""
    b = BACKENDS.get(str(name).lower())
    return b.formulation if b is not None else "paper"


def find(name: str):
    """(Backend, Pyomo solver object, Pyomo name) for the first available interface of ``name``
    (for a ``matrix`` backend: its in-process solver object and name)."""
    key = name.lower()
    if key not in BACKENDS:
        raise BackendUnavailable(f"unknown solver {name!r}; known: {', '.join(BACKENDS)}")
    backend = BACKENDS[key]
    for pn in backend.pyomo_names:
        solver = MATRIX_SOLVERS[pn]() if backend.kind == "matrix" else _factory(pn)
        if solver is not None and (backend.kind != "matrix" or solver.available()):
            return backend, solver, pn
    raise BackendUnavailable(
        f"solver {name!r} is not installed or not licensed here (tried Pyomo interfaces "
        f"{', '.join(backend.pyomo_names)}); see `mgdispatch solvers`")


def availability() -> list[dict[str, Any]]:
    """One row per registered solver: name, available, Pyomo interface, version, license."""
    rows = []
    for b in BACKENDS.values():
        try:
            _, solver, pn = find(b.name)
            rows.append(dict(solver=b.name, available=True, interface=pn, version=_version(solver), license=b.license))
        except BackendUnavailable:
            rows.append(dict(solver=b.name, available=False, interface=None, version=None, license=b.license))
    return rows


def check_native(name: str, native: dict[str, Any] | None) -> None:
    """Raise SolverOptionError unless every ``native`` option is on the allow-list of backend ``name``
    (:data:`mgdispatch.data.solver_options.ALLOWED`: no option that names a file, values in range)."""
    problems = check_native_options(name, native)
    if problems:
        raise SolverOptionError(f"solver options not valid for {name}: " + "; ".join(problems))


def translate(backend: Backend, method: str = "auto", time_limit: float | None = None,
              tolerance: float | None = None, threads: int | None = None,
              native: dict[str, Any] | None = None) -> dict[str, Any]:
    """Common options -> the backend's own option names; ``native`` options (checked against the
    backend's allow-list, SolverOptionError otherwise) are added last and override."""
    check_native(backend.name, native)
    if method not in backend.methods:
        raise SolverOptionError(f"solver {backend.name!r} has no method {method!r}; it has {', '.join(backend.methods)}")
    opts = dict(backend.methods[method])
    if time_limit is not None and backend.time_limit:
        opts[backend.time_limit] = int(math.ceil(time_limit)) if backend.name == "glpk" else time_limit
    if tolerance is not None:
        for t in backend.tolerance:
            opts[t] = tolerance
    if threads is not None and backend.threads:
        opts[backend.threads] = threads
    opts.update(native or {})
    return opts


def solve(instance, name: str = DEFAULT, method: str = "auto", time_limit: float | None = None,
          tolerance: float | None = None, threads: int | None = None, native: dict[str, Any] | None = None,
          tee: bool = False, raise_on_failure: bool = True, stats: dict[str, Any] | None = None) -> SolveStatus:
    """Solve a built instance; load the solution only if it is optimal.

    ``stats``, when given, is filled with what the solver reports beyond the status: iteration
    counts (``iterations``, by kind), the solver's own run time (``solver_time_s``) and, for a
    matrix backend, the time to compile the standard form (``compile_s``)."""
    from pyomo.opt import TerminationCondition as TC

    if str(name).lower() in BACKENDS:  # before looking the solver up: a bad option needs no solver to be refused
        check_native(str(name).lower(), native)
    backend, solver, pn = find(name)
    opts = translate(backend, method, time_limit, tolerance, threads, native)
    for k, v in opts.items():
        solver.options[k] = v
    stats = {} if stats is None else stats
    t0 = time.perf_counter()
    try:
        if backend.kind == "matrix":
            term, info = solver.solve(instance, tee=tee, stats=stats)
        else:
            results = solver.solve(instance, load_solutions=False, tee=tee)
            term, info = results.solver.termination_condition, ""
            stats.update(_highs_stats(solver) if backend.name == "highs" else {})
    except Exception as exc:  # noqa: BLE001 - a crashing solver is a status, not a traceback
        interrupts.raise_if_received()  # the "crash" may be a Ctrl-C or SIGTERM the library turned into an error
        status = SolveStatus(False, "error", backend.name, _version(solver), time.perf_counter() - t0, None,
                             f"{backend.name} failed: {type(exc).__name__}: {exc}", pn, opts)
        if raise_on_failure:
            raise SolveError(status.message, status) from None
        return status
    interrupts.raise_if_received()  # highspy catches a KeyboardInterrupt, cancels the solve and returns
    wall = time.perf_counter() - t0
    ok = term == TC.optimal
    objective = None
    if ok:
        if backend.kind == "matrix":
            solver.load(instance)
        else:
            instance.solutions.load_from(results)
        import pyomo.environ as pyo

        objective = float(pyo.value(next(instance.component_objects(pyo.Objective, active=True))))
        message = f"optimal ({backend.name}, {wall:.2f} s{', ' + info if info else ''})"
    else:
        hints = {
            TC.infeasible: "the LP is infeasible: check that generation limits cover the load after every event "
                           "(P_g_max total vs load x load_scale x scale_P) and the line and voltage limits, and "
                           "that a battery's droop stays within its power and state-of-charge limits (storage "
                           "sheet: the LP has no converter saturation)",
            TC.infeasibleOrUnbounded: "the LP is infeasible or unbounded: check generation limits against the load",
            TC.unbounded: "the LP is unbounded: a variable lacks a bound (report this as a bug)",
            TC.maxTimeLimit: "the solver hit its time limit (system.time_limit, or a time_limit solver option)",
        }
        message = f"{backend.name} ended with termination '{term}': " + hints.get(term, "no solution loaded")
        if info:  # what the solver itself said (a matrix backend's status and iterations)
            message += f" ({info})"
    status = SolveStatus(ok, str(term), backend.name, _version(solver), wall, objective, message, pn, opts)
    log.info(message)
    if not ok and raise_on_failure:
        raise SolveError(message, status)
    return status


def _highs_stats(solver) -> dict[str, Any]:
    """Iteration counts and run time from the highspy object behind Pyomo's HiGHS interface
    (a private attribute of that interface: an empty dict when it is not there)."""
    try:
        h = solver._solver_model
        info = h.getInfo()
        its = {"ipm": info.ipm_iteration_count, "simplex": info.simplex_iteration_count,
               "crossover": info.crossover_iteration_count, "pdlp": info.pdlp_iteration_count}
        return {"iterations": {k: int(v) for k, v in its.items() if v > 0}, "solver_time_s": float(h.getRunTime())}
    except Exception:  # noqa: BLE001 - statistics are a nicety, never a failure
        return {}


#: In-process solvers of the ``matrix`` backends, by interface name.
MATRIX_SOLVERS = {"clarabel": ClarabelSolver}
