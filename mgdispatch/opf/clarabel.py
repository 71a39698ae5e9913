"""Clarabel on the LP's matrices: the standard form of a built instance and an in-process solver.

:func:`standard_form` compiles a linear instance to ``row_lo <= A x <= row_hi``,
``col_lo <= x <= col_hi`` with Pyomo's standard-form compiler; :class:`ClarabelSolver` poses it
in Clarabel's cones, solves it (a retry with shorter steps when it stalls) and loads the primal
solution back into the Pyomo variables.  The registry in :mod:`mgdispatch.opf.backends` calls it.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

log = logging.getLogger(__name__)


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
    constraints: list  # the ConstraintData of each row (a re-solve maps new data to its bounds)


def standard_form(instance) -> StandardForm:
    """The matrices of a linear instance from Pyomo's ``LinearStandardFormCompiler``
    (mixed standard form: each row keeps its sense; the two halves of a ranged row are merged)."""
    import numpy as np
    import pyomo.environ as pyo
    import scipy.sparse as sp
    from pyomo.repn.plugins.standard_form import LinearStandardFormCompiler, StandardFormFormat

    r = LinearStandardFormCompiler().write(instance, format=StandardFormFormat.MIXED_STANDARD_FORM, set_sense=None)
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
    constraints = [row.constraint for row, k in zip(r.rows, keep) if k]
    if not keep.all():
        A, lo, hi = A[keep], lo[keep], hi[keep]
    cols = list(r.columns)
    col_lo = np.array([-np.inf if v.lb is None else v.lb for v in cols], dtype=float)
    col_hi = np.array([np.inf if v.ub is None else v.ub for v in cols], dtype=float)
    obj = r.objectives[0] if r.objectives else None
    sense = -1 if obj is not None and obj.sense == pyo.maximize else 1
    c = np.asarray(r.c.toarray()).ravel() if r.c.shape[0] else np.zeros(len(cols))
    c0 = float(r.c_offset[0]) if len(r.c_offset) else 0.0
    return StandardForm(A, lo, hi, col_lo, col_hi, sense * c, sense * c0, sense, cols, list(r.eliminated_vars),
                        constraints)


class ClarabelProblem:
    """A standard form posed in Clarabel's cones: ``Acl x + s = b``, s in the zero cone for the
    equality rows and fixed columns, in the non-negative cone for one-sided rows and finite variable
    bounds.  The cone layout depends on which rows and bounds are finite and which are equalities;
    :meth:`b_of` maps new row and column bounds of the same layout to Clarabel's b (a re-solve)."""

    def __init__(self, lp: StandardForm):
        import clarabel
        import numpy as np
        import scipy.sparse as sp

        n = lp.A.shape[1]
        eye = sp.identity(n, format="csr")
        A, lo, hi = lp.A, lp.row_lo, lp.row_hi
        fixed_col = lp.col_lo == lp.col_hi
        eq, up, dn = lo == hi, np.isfinite(hi) & (lo != hi), np.isfinite(lo) & (lo != hi)
        cu, cl = np.isfinite(lp.col_hi) & ~fixed_col, np.isfinite(lp.col_lo) & ~fixed_col
        self._masks = (eq, fixed_col, up, dn, cu, cl)
        blocks = [A[eq], eye[fixed_col], A[up], -A[dn], eye[cu], -eye[cl]]
        self.n_zero = int(eq.sum() + fixed_col.sum())
        self.n_pos = int(up.sum() + dn.sum() + cu.sum() + cl.sum())
        self.A = sp.csc_matrix(sp.vstack(blocks, format="csc"))
        self.b = self.b_of(lp)
        self.q = np.asarray(lp.c, dtype=float)
        self.n = n
        self.cones = [c for c, k in ((clarabel.ZeroConeT(self.n_zero), self.n_zero),
                                     (clarabel.NonnegativeConeT(self.n_pos), self.n_pos)) if k]

    def b_of(self, lp: StandardForm):
        """Clarabel's b for the bounds of ``lp`` (the layout of the constructor's)."""
        import numpy as np

        eq, fixed_col, up, dn, cu, cl = self._masks
        return np.concatenate([lp.row_hi[eq], lp.col_hi[fixed_col], lp.row_hi[up], -lp.row_lo[dn],
                               lp.col_hi[cu], -lp.col_lo[cl]])

    def same_layout(self, lp: StandardForm) -> bool:
        """Whether ``lp``'s equalities and finite bounds sit where the constructor's did."""
        import numpy as np

        fixed_col = lp.col_lo == lp.col_hi
        masks = (lp.row_lo == lp.row_hi, fixed_col, np.isfinite(lp.row_hi) & (lp.row_lo != lp.row_hi),
                 np.isfinite(lp.row_lo) & (lp.row_lo != lp.row_hi), np.isfinite(lp.col_hi) & ~fixed_col,
                 np.isfinite(lp.col_lo) & ~fixed_col)
        return all(np.array_equal(a, b) for a, b in zip(masks, self._masks))


def clarabel_settings(options: dict[str, Any], tee: bool = False):
    """Clarabel's DefaultSettings from :data:`CLARABEL_DEFAULTS` and ``options`` (its own names)."""
    import clarabel

    settings = clarabel.DefaultSettings()
    settings.verbose = bool(tee)
    for k, v in {**CLARABEL_DEFAULTS, **options}.items():
        if not hasattr(settings, k):
            raise ValueError(f"clarabel has no setting {k!r}")
        setattr(settings, k, type(getattr(settings, k))(v))
    return settings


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
        import scipy.sparse as sp
        from pyomo.opt import TerminationCondition as TC

        from pyomo.common.gc_manager import PauseGC

        stats = {} if stats is None else stats
        t0 = time.perf_counter()
        with PauseGC():  # the compiler allocates ~10^5 short-lived objects: cyclic GC passes cost 10-20 %
            lp = standard_form(instance)
        stats["compile_s"] = time.perf_counter() - t0
        pb = ClarabelProblem(lp)
        n, Acl, b, cones = pb.n, pb.A, pb.b, pb.cones
        stats.update(rows=int(Acl.shape[0]), columns=n, nonzeros=int(Acl.nnz))
        stats["setup_s"] = time.perf_counter() - t0 - stats["compile_s"]
        first, retry = attempt_options(self.options, lp.A)
        attempts = [first] if retry is None else [first, retry]
        changed = {k: v for k, v in (retry or {}).items() if first.get(k) != v}  # what the retry changes
        stats["kkt_method"] = first["direct_solve_method"]
        its, solver_time, engine_time = 0, 0.0, 0.0
        limit, ran = self.options.get("time_limit"), 0
        for extra in attempts:
            if ran and limit is not None:  # the time limit covers both attempts together
                left = float(limit) - engine_time
                if left <= 0:
                    break
                extra = {**extra, "time_limit": left}
            settings = clarabel_settings(extra, tee)
            ran += 1
            t1 = time.perf_counter()
            engine = clarabel.DefaultSolver(sp.csc_matrix((n, n)), lp.c, Acl, b, cones, settings)
            sol = engine.solve()
            engine_time += time.perf_counter() - t1
            its += int(sol.iterations)
            solver_time += float(sol.solve_time)
            term, note, x = self.solution_status(lp, sol, stats)
            if term == TC.optimal or str(sol.status) not in CLARABEL_RETRY_ON:
                break
            log.info("clarabel stopped with %s; solving again with %s", sol.status, changed)
        stats.update(iterations={"ipm": its}, solver_time_s=solver_time, engine_s=engine_time, attempts=ran)
        if ran > 1:
            note += f" (second attempt, {changed})"
        self._x, self._columns, self._eliminated = (x if term == TC.optimal else None), lp.columns, lp.eliminated
        return term, note

    @staticmethod
    def solution_status(lp: "StandardForm", sol, stats: dict[str, Any]):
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
#: supernodal faer on some of these LPs, measured 7-11x slower per iteration than qdldl here; a
#: primal-dual gap of 1e-7 (Clarabel's default 1e-8) saves 10 of 54 iterations on the shipboard
#: Case 0 LP, whose objective then differs from the 1e-8 solution by 8e-8 relative and from
#: HiGHS's by 1.4e-7; and iterative refinement off (issue 12) halves the time per iteration at the
#: same optimum: shipboard Case 0 2.53 -> 1.21 s (x10 horizon 24.6 -> 18.4 s), the objective 3.5e-8
#: from HiGHS's simplex vertex (docs/performance.md).  A workbook ``tolerance`` overrides the gap.
CLARABEL_DEFAULTS: dict[str, Any] = {"direct_solve_method": "qdldl", "tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7,
                                     "iterative_refinement_enable": False}
#: The KKT solver by the LP's structure (:func:`kkt_method`): QDLDL (Clarabel's own, one thread) where
#: the KKT matrix factors with little fill, the supernodal faer (multithreaded, BLAS-like kernels) where
#: rows couple many columns.  A row with n nonzeros makes a clique of n^2 entries in the factor; above
#: FAER_MIN_CLIQUES of them in all, faer is the faster.  Measured on the reduced fast grid (Eq. (R1)'s rows
#: couple every machine: 2 |G| + 2 nonzeros) of synthetic 100-bus cases and case118, whole Case 0 solves on
#: 2 cores, QDLDL against faer: 15 machines (2.7e6) 2.8 s against 9.8 s, 25 machines (1.1e7) 16.6 s against
#: 14.6 s, 35 (2.7e7) 180 s against 33 s, case118's 54 machines (9.6e7) 45-65 s against 3 s per iteration;
#: the bundled workbooks' LPs (at most 7.7e5) 3-8 % faster with QDLDL, and faer stopped at a numerical
#: error on the shipboard Case 0 with the reduced grid (docs/performance.md, "The KKT solver").
FAER_MIN_CLIQUES = 5e6


def kkt_method(A) -> str:
    """Clarabel's ``direct_solve_method`` for the constraint matrix ``A`` (rows x columns): "faer" when
    the sum over its rows of nonzeros^2 reaches FAER_MIN_CLIQUES, else "qdldl"."""
    import numpy as np
    import scipy.sparse as sp

    counts = (np.bincount(A.indices, minlength=A.shape[0]) if A.format == "csc"
              else np.diff(sp.csr_array(A).indptr)).astype(float)
    return "faer" if float((counts ** 2).sum()) >= FAER_MIN_CLIQUES else "qdldl"


def attempt_options(options: dict[str, Any], A) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """The options of a first solve (``options`` with the KKT solver of :func:`kkt_method` where they name
    none) and of its retry (None where the caller sets max_step_fraction; QDLDL after faer)."""
    first = {**options, "direct_solve_method": options.get("direct_solve_method") or kkt_method(A)}
    if "max_step_fraction" in options:
        return first, None
    retry = {**first, **CLARABEL_RETRY}
    if first["direct_solve_method"] == "faer" and "direct_solve_method" not in options:
        retry["direct_solve_method"] = "qdldl"
    return first, retry


#: When Clarabel stalls short of its tolerances (a line search that ends at step 0: measured on
#: tiny2 with a 75 s horizon, relative gap 9e-6), it solves again with shorter steps and iterative
#: refinement back on, which converged there in 24 iterations; not done when the caller sets
#: max_step_fraction.  After faer chosen by :func:`kkt_method` the retry is with QDLDL.
CLARABEL_RETRY: dict[str, Any] = {"max_step_fraction": 0.95, "iterative_refinement_enable": True}
#: Clarabel's Almost...Infeasible (a certificate to its reduced tolerances only) is solved again too before it
#: counts as infeasible: an infeasible verdict starts the loss-domain widening and the load-step and voltage
#: diagnoses, each of them more solves.
CLARABEL_RETRY_ON = ("AlmostSolved", "InsufficientProgress", "NumericalError", "AlmostPrimalInfeasible",
                     "AlmostDualInfeasible")

#: Clarabel's AlmostSolved is accepted as optimal when the primal point violates no row or bound by
#: more than this (absolute, pu) and the relative primal-dual gap is below it.
ALMOST_TOL = 1e-6


def _violation(lp: StandardForm, x) -> float:
    import numpy as np

    ax = lp.A @ x
    parts = [np.maximum(lp.row_lo - ax, 0.0), np.maximum(ax - lp.row_hi, 0.0),
             np.maximum(lp.col_lo - x, 0.0), np.maximum(x - lp.col_hi, 0.0)]
    return float(max((p.max() for p in parts if p.size), default=0.0))
