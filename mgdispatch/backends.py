"""LP solver backends: a small registry over Pyomo's solver interfaces, and the model exports.

``solve(instance, name, options)`` picks the first Pyomo interface of the named
solver that is available, translates the common options (time limit,
tolerance, method, threads) to the solver's own names, solves with
``load_solutions=False``, checks the termination condition, and only then loads
the solution.  The result is a :class:`SolveStatus`; a failed solve is a status
(and a :class:`~mgdispatch.errors.SolveError` when asked to raise), never an
unexplained traceback.

Two kinds of backend sit behind the same ``solve``: ``pyomo`` ones go through a Pyomo
solver interface; ``matrix`` ones (``clarabel``) take the instance's matrices from Pyomo's
``LinearStandardFormCompiler`` (:func:`standard_form`), solve in-process and load the
primal solution back into the Pyomo variables.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .errors import BackendUnavailable, SolveError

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
    """The formulation (mgdispatch.model.FORMULATIONS) a solver gets unless one is asked for: the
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


def parse_native_options(text: str | None) -> dict[str, Any]:
    """``"key=value; key=value"`` -> dict (numbers converted)."""
    out: dict[str, Any] = {}
    for part in (text or "").replace("\n", ";").split(";"):
        part = part.strip()
        if not part:
            continue
        if "=" not in part:
            raise ValueError(f"solver option {part!r} is not of the form key=value")
        k, v = (s.strip() for s in part.split("=", 1))
        for conv in (int, float):
            try:
                v = conv(v)
                break
            except ValueError:
                continue
        out[k] = v
    return out


def translate(backend: Backend, method: str = "auto", time_limit: float | None = None,
              tolerance: float | None = None, threads: int | None = None,
              native: dict[str, Any] | None = None) -> dict[str, Any]:
    """Common options -> the backend's own option names."""
    if method not in backend.methods:
        raise BackendUnavailable(f"solver {backend.name!r} has no method {method!r}; it has {', '.join(backend.methods)}")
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
        status = SolveStatus(False, "error", backend.name, _version(solver), time.perf_counter() - t0, None,
                             f"{backend.name} failed: {type(exc).__name__}: {exc}", pn, opts)
        if raise_on_failure:
            raise SolveError(status.message, status) from None
        return status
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
                           "(P_g_max total vs load x load_scale x scale_P) and the line and voltage limits",
            TC.infeasibleOrUnbounded: "the LP is infeasible or unbounded: check generation limits against the load",
            TC.unbounded: "the LP is unbounded: a variable lacks a bound (report this as a bug)",
            TC.maxTimeLimit: "the solver hit its time limit (system.time_limit, or a time_limit solver option)",
        }
        message = f"{backend.name} ended with termination '{term}': " + hints.get(term, "no solution loaded")
        if info:  # what the solver itself said (a matrix backend's status and iterations)
            message += f" ({info})"
        if term == TC.other and backend.name == "clarabel":
            message += "; try --solver highs (same LP, the paper formulation)"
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


# ----------------------------------------------------------------------------- matrix backends


@dataclass
class StandardForm:
    """The LP ``min c x + c0`` s.t. ``row_lo <= A x <= row_hi``, ``col_lo <= x <= col_hi`` of a
    built instance, with ``columns`` the Pyomo variables of x (ranged rows appear once)."""

    A: Any  # scipy.sparse.csr_array, rows x columns
    row_lo: Any
    row_hi: Any
    col_lo: Any
    col_hi: Any
    c: Any
    c0: float
    sense: int  # 1 minimize, -1 maximize (c and c0 are of the minimized objective)
    columns: list
    eliminated: list


def standard_form(instance) -> StandardForm:
    """The matrices of a linear instance from Pyomo's ``LinearStandardFormCompiler``
    (``mixed_form=True``: each row keeps its sense; the two halves of a ranged row are merged)."""
    import numpy as np
    import pyomo.environ as pyo
    import scipy.sparse as sp
    from pyomo.repn.plugins.standard_form import LinearStandardFormCompiler

    r = LinearStandardFormCompiler().write(instance, mixed_form=True, set_sense=None)
    A = sp.csr_array(r.A)
    rhs = np.asarray(r.rhs, dtype=float)
    kind = np.fromiter((row.bound_type for row in r.rows), dtype=np.int8, count=len(r.rows))
    lo = np.where(kind == 1, -np.inf, rhs)
    hi = np.where(kind == -1, np.inf, rhs)
    # a ranged row is two consecutive rows of the same constraint (<= then >=): keep one
    keep = np.ones(len(r.rows), dtype=bool)
    for n in range(1, len(r.rows)):
        if kind[n] == -1 and kind[n - 1] == 1 and r.rows[n].constraint is r.rows[n - 1].constraint:
            lo[n - 1] = lo[n]
            keep[n] = False
    if not keep.all():
        A, lo, hi = A[keep], lo[keep], hi[keep]
    cols = list(r.columns)
    col_lo = np.array([-np.inf if v.lb is None else v.lb for v in cols], dtype=float)
    col_hi = np.array([np.inf if v.ub is None else v.ub for v in cols], dtype=float)
    obj = r.objectives[0] if r.objectives else None
    sense = -1 if obj is not None and obj.sense == pyo.maximize else 1
    c = np.asarray(r.c.toarray()).ravel() if r.c.shape[0] else np.zeros(len(cols))
    c0 = float(r.c_offset[0]) if len(r.c_offset) else 0.0
    return StandardForm(A, lo, hi, col_lo, col_hi, sense * c, sense * c0, sense, cols, list(r.eliminated_vars))


class ClarabelSolver:
    """Clarabel (interior point, Apache-2.0) on the standard form: equality rows in the zero cone,
    one-sided rows and finite variable bounds in the non-negative cone.  ``options`` are
    Clarabel's ``DefaultSettings`` names, on top of :data:`CLARABEL_DEFAULTS`."""

    def __init__(self):
        self.options: dict[str, Any] = {}
        self._x = None
        self._columns: list = []
        self._eliminated: list = []

    @staticmethod
    def available() -> bool:
        try:
            import clarabel  # noqa: F401
        except Exception:  # noqa: BLE001
            return False
        return True

    @staticmethod
    def version() -> str | None:
        try:
            import clarabel
        except Exception:  # noqa: BLE001
            return None
        return getattr(clarabel, "__version__", None)

    def solve(self, instance, tee: bool = False, stats: dict[str, Any] | None = None):
        """(Pyomo TerminationCondition, short note); the solution is kept for :meth:`load`."""
        import clarabel
        import numpy as np
        import scipy.sparse as sp
        from pyomo.opt import TerminationCondition as TC

        from pyomo.common.gc_manager import PauseGC

        stats = {} if stats is None else stats
        t0 = time.perf_counter()
        with PauseGC():  # the compiler allocates ~10^5 short-lived objects: cyclic GC passes cost 10-20 %
            lp = standard_form(instance)
        stats["compile_s"] = time.perf_counter() - t0
        n = lp.A.shape[1]
        eye = sp.identity(n, format="csr")
        A, lo, hi = lp.A, lp.row_lo, lp.row_hi
        fixed_col = lp.col_lo == lp.col_hi
        eq, up, dn = lo == hi, np.isfinite(hi) & (lo != hi), np.isfinite(lo) & (lo != hi)
        cu, cl = np.isfinite(lp.col_hi) & ~fixed_col, np.isfinite(lp.col_lo) & ~fixed_col
        blocks = [A[eq], eye[fixed_col], A[up], -A[dn], eye[cu], -eye[cl]]
        rhs = [hi[eq], lp.col_hi[fixed_col], hi[up], -lo[dn], lp.col_hi[cu], -lp.col_lo[cl]]
        n_zero = int(eq.sum() + fixed_col.sum())
        n_pos = int(up.sum() + dn.sum() + cu.sum() + cl.sum())
        Acl = sp.csc_matrix(sp.vstack(blocks, format="csc"))
        b = np.concatenate(rhs)
        cones = [c for c, k in ((clarabel.ZeroConeT(n_zero), n_zero), (clarabel.NonnegativeConeT(n_pos), n_pos)) if k]
        stats.update(rows=int(Acl.shape[0]), columns=n, nonzeros=int(Acl.nnz))
        stats["setup_s"] = time.perf_counter() - t0 - stats["compile_s"]
        attempts = [{}] if "max_step_fraction" in self.options else [{}, CLARABEL_RETRY]
        its, solver_time, engine_time = 0, 0.0, 0.0
        limit, ran = self.options.get("time_limit"), 0
        for extra in attempts:
            if ran and limit is not None:  # the time limit covers both attempts together
                left = float(limit) - engine_time
                if left <= 0:
                    break
                extra = {**extra, "time_limit": left}
            settings = clarabel.DefaultSettings()
            settings.verbose = bool(tee)
            for k, v in {**CLARABEL_DEFAULTS, **self.options, **extra}.items():
                if not hasattr(settings, k):
                    raise ValueError(f"clarabel has no setting {k!r}")
                setattr(settings, k, type(getattr(settings, k))(v))
            ran += 1
            t1 = time.perf_counter()
            engine = clarabel.DefaultSolver(sp.csc_matrix((n, n)), lp.c, Acl, b, cones, settings)
            sol = engine.solve()
            engine_time += time.perf_counter() - t1
            its += int(sol.iterations)
            solver_time += float(sol.solve_time)
            term, note, x = self._status(lp, sol, stats)
            if term == TC.optimal or str(sol.status) not in CLARABEL_RETRY_ON:
                break
            log.info("clarabel stopped with %s; solving again with %s", sol.status, CLARABEL_RETRY)
        stats.update(iterations={"ipm": its}, solver_time_s=solver_time, engine_s=engine_time, attempts=ran)
        if ran > 1:
            note += f" (second attempt, {CLARABEL_RETRY})"
        self._x, self._columns, self._eliminated = (x if term == TC.optimal else None), lp.columns, lp.eliminated
        return term, note

    @staticmethod
    def _status(lp: "StandardForm", sol, stats: dict[str, Any]):
        """(termination, note, x) of one Clarabel solve."""
        import numpy as np
        from pyomo.opt import TerminationCondition as TC

        status = str(sol.status)
        stats["status"] = status
        for k in ("max_violation", "rel_gap"):  # left from an earlier attempt
            stats.pop(k, None)
        x = np.asarray(sol.x, dtype=float)
        term = {"Solved": TC.optimal, "PrimalInfeasible": TC.infeasible, "AlmostPrimalInfeasible": TC.infeasible,
                "DualInfeasible": TC.unbounded, "AlmostDualInfeasible": TC.unbounded,
                "MaxIterations": TC.maxIterations, "MaxTime": TC.maxTimeLimit}.get(status, TC.other)
        note = f"{sol.iterations} iterations"
        if status == "AlmostSolved":
            # Clarabel met its reduced tolerances only: accept when the point is feasible and the gap small
            viol = _violation(lp, x)
            gap = abs(sol.obj_val - sol.obj_val_dual) / max(1.0, abs(sol.obj_val))
            stats.update(max_violation=viol, rel_gap=gap)
            if viol <= ALMOST_TOL and gap <= ALMOST_TOL:
                term, note = TC.optimal, f"{note}, almost solved: violation {viol:.1e}, gap {gap:.1e}"
            else:
                note = f"{note}, almost solved only: violation {viol:.1e}, relative gap {gap:.1e}"
        elif term == TC.other:
            note = f"{note}, clarabel status {status}"
        return term, note, x

    def load(self, instance) -> None:
        """Load the primal solution of the last optimal solve into the Pyomo variables."""
        import pyomo.environ as pyo

        for v, val in zip(self._columns, self._x.tolist()):
            v.set_value(val, skip_validation=True)
        for v, expr in self._eliminated:
            v.set_value(pyo.value(expr), skip_validation=True)


#: Clarabel settings mgdispatch changes: its "auto" choice of KKT solver takes the multithreaded
#: supernodal faer on some of these LPs, measured 7-11x slower per iteration than qdldl here; and
#: a primal-dual gap of 1e-7 (Clarabel's default 1e-8) saves 10 of 54 iterations on the shipboard
#: Case 0 LP, whose objective then differs from the 1e-8 solution by 8e-8 relative and from
#: HiGHS's by 1.4e-7 (docs/performance.md).  A workbook ``tolerance`` overrides the gap.
CLARABEL_DEFAULTS: dict[str, Any] = {"direct_solve_method": "qdldl", "tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7}
#: When Clarabel stalls short of its tolerances (a line search that ends at step 0: measured on
#: tiny2 with a 75 s horizon, relative gap 9e-6), it solves again with shorter steps, which
#: converged there in 24 iterations; not done when the caller sets max_step_fraction.
CLARABEL_RETRY: dict[str, Any] = {"max_step_fraction": 0.95}
CLARABEL_RETRY_ON = ("AlmostSolved", "InsufficientProgress", "NumericalError")

#: Clarabel's AlmostSolved is accepted as optimal when the primal point violates no row or bound by
#: more than this (absolute, pu) and the relative primal-dual gap is below it.
ALMOST_TOL = 1e-6


def _violation(lp: StandardForm, x) -> float:
    import numpy as np

    ax = lp.A @ x
    parts = [np.maximum(lp.row_lo - ax, 0.0), np.maximum(ax - lp.row_hi, 0.0),
             np.maximum(lp.col_lo - x, 0.0), np.maximum(x - lp.col_hi, 0.0)]
    return float(max((p.max() for p in parts if p.size), default=0.0))


MATRIX_SOLVERS = {"clarabel": ClarabelSolver}


# ----------------------------------------------------------------------------- exports

EXPORT_FORMATS = {"lp": "cpxlp", "mps": "mps", "gms": "gams"}


def export(instance, path: str | Path, fmt: str | None = None) -> Path:
    """Write the built instance as LP, MPS or GAMS (.gms, as in the paper's GAMS implementation)."""
    path = Path(path)
    fmt = (fmt or path.suffix.lstrip(".")).lower()
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; use one of {', '.join(EXPORT_FORMATS)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    io_options = {"symbolic_solver_labels": True}
    if fmt == "gms":
        io_options = {"symbolic_solver_labels": True, "solver": "cplex"}
    instance.write(str(path), format=EXPORT_FORMATS[fmt], io_options=io_options)
    return path
