"""Build once, re-solve many: the LP of a case as a persistent object (the engine under sweeps and
receding-horizon operation).

:class:`Dispatcher` builds the instance of the one AbstractModel (mgdispatch.opf.model) once, with
the data a re-solve changes as mutable Params (``ModelOptions(mutable=True)``: the per-bus loads on
the fast grid, kappa, loss_penalty, and with ``initial_state="measured"`` the state at t0), compiles
it once to matrices, and keeps the solver between solves: Clarabel with its b and q updated in place
(no new symbolic factorization), or HiGHS's dual simplex from the previous basis (``engine``).  A
re-solve writes the new values into the instance's Params and maps them to the LP's right-hand sides
and objective with affine maps found at build time.  There is no second statement of the LP: the
maps are read off the instance's own constraints and objective (each row's bounds and constant term,
each objective coefficient, as functions of the Params in them), and checked against the compiled
matrices.

What a re-solve cannot change (the structure): buses, lines, generators, the time grids, the
segments, cost coefficients and limits; build a new Dispatcher for those.  Of solve_opf's repairs,
the loss_penalty's (only q changes) and the widening of every loss domain after an infeasible solve
(a rebuild, carrying the data over) are done; a domain that binds at a solution is a warning in
the Solution's report, not resized.  The repair loop is the one of mgdispatch.opf.problem.solve:
the Dispatcher is its warm engine (:meth:`Dispatcher.start`, :meth:`Dispatcher.run`).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..data.case import Case
from ..data.profiles import bus_loads, fast_times
from ..errors import SolveError
from ..stages import Stages
from .backends import SolveStatus
from .clarabel import (CLARABEL_RETRY_ON, ClarabelProblem, ClarabelSolver, attempt_options, clarabel_settings,
                       standard_form)
from .model import ModelOptions
from .params import MeasuredState, loss_penalty_of
from .problem import (MAX_REPAIRS, PENALTY_STEP, Attempt, LossSettings, Problem, RepairPolicy, Run, Solution,
                      solve)

log = logging.getLogger(__name__)

#: How a Dispatcher solves: Clarabel's interior point with its data updated in place (every solve
#: takes its ~40 iterations), or HiGHS's dual simplex from the previous basis (slow first solve, fast
#: when the optimum moves little: docs/performance.md).
ENGINES = ("clarabel", "highs")
#: The Params a re-solve may change (mutable with ``ModelOptions(mutable=True)``).
DATA_PARAMS = ("P_d", "Q_d", "kappa", "loss_penalty", "dw_0", "delta_0", "P_m_0", "P_b_0", "SoC_0")


@dataclass
class _AffineMap:
    """v(p) = v0 + J (p - p0) for the entries ``index`` of a vector (the rest do not depend on p)."""

    index: np.ndarray
    v0: np.ndarray
    J: Any  # scipy.sparse.csr_array, len(index) x len(p)

    def apply(self, out: np.ndarray, dp: np.ndarray) -> None:
        if len(self.index):
            out[self.index] = self.v0 + self.J @ dp


class Dispatcher:
    """The case's LP built and compiled once (Case 0's dynamics-aware OPF, or with ``dynamics=False``
    the standard OPF), re-solved by Clarabel after changes of the loads, kappa, loss_penalty and
    (with ``measured`` given) the measured state at t0: a warm engine of the one solve loop
    (mgdispatch.opf.problem.solve), whose :meth:`solve` returns the same Solution as solve_opf.  The
    compact formulation, as solve_opf uses with Clarabel; ``options`` are Clarabel settings on top of
    the defaults (presolve is off so that Clarabel accepts data updates); ``engine="highs"`` re-solves
    with HiGHS's dual simplex from the previous basis instead (ENGINES).  ``electrical_limits=False``
    drops Eq. (17) on P^e and ``prime_mover_band=True`` adds Eq. (M1) (a measured state only): what a
    controller re-solving from a plant off its equilibrium needs (mgdispatch.studies.mpc.loop;
    docs/decisions.md).  ``keep_penalty``: with a blank loss_penalty, each solve's repairs start from
    the penalty the previous solve ended with instead of the default (a sequence of similar solves then
    repairs once, not every time).

    The repairs (opf.problem.RepairPolicy, the budget of MAX_REPAIRS): with a blank loss_penalty, a
    solution whose modelled losses exceed the loss of the angles is solved again with the penalty x10
    (a re-solve: only q changes; :meth:`set_loss_penalty` makes the penalty the caller's, without
    repair); with a blank theta_bar, an infeasible LP is rebuilt with every loss domain x
    theta_bar_margin (a new structure: ``rebuilds``).  The domains are not resized from a solution's
    angles here (a binding domain is a warning)."""

    def __init__(self, case: Case, dynamics: bool = True, measured: MeasuredState | None = None,
                 options: dict[str, Any] | None = None, engine: str = "clarabel", electrical_limits: bool = True,
                 prime_mover_band: bool = False, keep_penalty: bool = False):
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, not {engine!r}")
        self.engine = engine
        self._highs = None
        self.case = case
        self.dynamics = dynamics
        self.options = ModelOptions(dynamics=dynamics, formulation="compact", mutable=True,
                                    fast_grid=case.settings["fast_grid"] if dynamics else "network",
                                    discretization=case.settings["discretization"],
                                    initial_state="measured" if measured is not None else "steady",
                                    electrical_limits=electrical_limits, prime_mover_band=prime_mover_band)
        self._clarabel_options = {**(options or {}), "presolve_enable": False, "input_sparse_dropzeros": False}
        self._keep_penalty = keep_penalty
        # kept from solve to solve (keep_penalty), the penalty stops where one cold solve's repairs can take it
        cap = loss_penalty_of(case) * PENALTY_STEP ** MAX_REPAIRS
        self.problem = Problem(case, self.options, measured=measured,
                               repairs=RepairPolicy.of(case, resize_from_angles=False, penalty_cap=cap, warm=True),
                               attempts=(Attempt(engine),))
        self.times = fast_times(case) if dynamics else fast_times(case)[:1]
        self.rebuilds: list[str] = []
        self._build(LossSettings())

    def _build(self, loss: LossSettings, carry: dict | None = None) -> None:
        """Build (the problem's one build), compile and map the instance with the loss domains of
        ``loss``; ``carry`` holds the data Params' current values (name -> {index: value}) to keep."""
        from pyomo.common.gc_manager import PauseGC

        t0 = time.perf_counter()
        self.instance = self.problem.build(replace(loss, penalty=None))
        for name, values in (carry or {}).items():
            param = getattr(self.instance, name)
            for idx, v in values.items():
                param[idx] = v
        t1 = time.perf_counter()
        with PauseGC():
            self.lp = standard_form(self.instance)
        t2 = time.perf_counter()
        self._params = [pd for name in DATA_PARAMS for pd in getattr(self.instance, name).values()]
        self._slot = {id(pd): j for j, pd in enumerate(self._params)}
        self._p0 = self._values()
        self._row_lo, self._row_hi = self._row_maps()
        self._c = self._objective_map()
        self._expr = self._expression_maps()
        t3 = time.perf_counter()
        self.clarabel_problem = ClarabelProblem(self.lp)
        self._clarabel_attempts = attempt_options(self._clarabel_options, self.lp.A)  # the KKT solver once per build
        self._engine = None
        self._highs = None
        self._loss = replace(loss, penalty=None)
        self.build_timings_s = {"build": t1 - t0, "compile": t2 - t1, "maps": t3 - t2,
                                "setup": time.perf_counter() - t3}

    # ------------------------------------------------------------------ what a re-solve may change

    def set_loads(self, P_d_MW, Q_d_MW=None) -> None:
        """New loads: (time x bus) tables in MW / MVAr on the LP's fast grid (the Dispatcher's
        ``times`` and the case's buses), e.g. from ``mgdispatch.data.profiles.bus_loads``."""
        S_base = float(self.case.settings["S_base"])
        for name, table in (("P_d", P_d_MW), ("Q_d", Q_d_MW)):
            if table is None:
                continue
            arr = np.asarray(table[list(self.instance.N)].to_numpy(dtype=float) if hasattr(table, "columns") else table,
                             dtype=float)
            if arr.shape != (len(self.instance.TD), len(self.instance.N)):
                raise ValueError(f"{name}: {arr.shape} values, the LP has {len(self.instance.TD)} steps x "
                                 f"{len(self.instance.N)} buses")
            if not np.isfinite(arr).all():
                raise ValueError(f"{name}: a value is not finite")
            param = getattr(self.instance, name)
            for k, row in zip(self.instance.TD, (arr / S_base).tolist()):
                for i, v in zip(self.instance.N, row):
                    param[i, k] = v

    def set_loads_from(self, case: Case) -> None:
        """The loads of ``case`` (a changed copy of the Dispatcher's: load_scale, loads, events)."""
        if list(case.buses.index) != list(self.instance.N):
            raise ValueError("set_loads_from: the case's buses are not the Dispatcher's; build a new Dispatcher")
        P, Q = bus_loads(case, self.times)
        self.set_loads(P, Q)

    def set_kappa(self, kappa: float) -> None:
        """A new kappa [$/(pu s)]."""
        self._scalar("kappa", kappa)

    def set_loss_penalty(self, penalty: float) -> None:
        """The caller's loss_penalty [$/(pu s)]: used as it is from now on (no repair)."""
        self._scalar("loss_penalty", penalty)
        self.problem = replace(self.problem, repairs=replace(self.problem.repairs, raise_penalty=False))

    def set_state(self, state: MeasuredState) -> None:
        """The measured state at t0 (a Dispatcher built with ``measured``)."""
        if self.options.initial_state != "measured":
            raise ValueError("set_state: this Dispatcher was built for the steady state at t0; build it with "
                             "measured=MeasuredState(...)")
        state.check(list(self.instance.G), list(self.instance.B))
        for name, values, keys in (("dw_0", state.dw, self.instance.G), ("delta_0", state.delta, self.instance.G),
                                   ("P_m_0", state.P_m, self.instance.G), ("P_b_0", state.P_b, self.instance.B),
                                   ("SoC_0", state.SoC, self.instance.B)):
            param = getattr(self.instance, name)
            for g in keys:
                param[g] = float(values[g])

    def _scalar(self, name: str, value: float) -> None:
        v = float(value)
        if not np.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be a finite number >= 0, not {value!r}")
        getattr(self.instance, name).set_value(v)

    # ------------------------------------------------------------------ solve (the engine of problem.solve)

    def solve(self, tee: bool = False) -> Solution:
        """Solve with the Params' current values (the first call solves the LP as built), with the
        repairs of the class docstring."""
        return solve(self.problem, engine=self, stages=Stages(), tee=tee)

    def start(self, problem: Problem) -> LossSettings:
        """The loss settings a solve starts from: the domains built, and the penalty the caller set,
        the last solve's (keep_penalty) or the default (as a cold solve's repairs start)."""
        if problem.repairs.raise_penalty and not self._keep_penalty:
            return replace(self._loss, penalty=loss_penalty_of(self.case))
        return replace(self._loss, penalty=float(self.instance.loss_penalty.value))

    def run(self, problem: Problem, loss: LossSettings, attempt: Attempt, stages: Stages, tee: bool,
            raise_on_failure: bool, why: str = "") -> Run:
        """One solve with ``loss``: a rebuild (the Params' values carried over) where its domains are
        not the built ones, the penalty into its Param, the compiled LP's data updated, solved warm."""
        if not loss.same_domains(self._loss):
            carry = {name: {idx: pd.value for idx, pd in getattr(self.instance, name).items()} for name in DATA_PARAMS}
            self._build(loss, carry)
            self.rebuilds.append(f"{why}, rebuilt")
        self.instance.loss_penalty.set_value(loss.penalty_of(self.case))
        tm = {"update": 0.0, "solve": 0.0, "load": 0.0}
        dp = self._values() - self._p0
        lp = self.lp
        lp.row_lo, lp.row_hi, lp.c = lp.row_lo.copy(), lp.row_hi.copy(), lp.c.copy()
        self._row_lo.apply(lp.row_lo, dp)
        self._row_hi.apply(lp.row_hi, dp)
        self._c.apply(lp.c, dp)
        x, objective, iterations = (self._highs_solve if self.engine == "highs" else self._clarabel_solve)(lp, tm, tee)
        t = time.perf_counter()
        self._load(x)
        values = {name: M @ x + c0 for name, (M, c0) in self._expr.items()}
        tm["load"] = time.perf_counter() - t
        status = SolveStatus(ok=True, termination="optimal", solver=self.engine, solver_version=None,
                             wall_time_s=tm["solve"], objective=objective + float(lp.c0), message="")
        return Run(self.instance, status, {}, values, tm, iterations)

    def _clarabel_solve(self, lp, tm: dict, tee: bool):
        """Clarabel with its data updated in place (a new symbolic factorization only the first time)."""
        import clarabel
        from pyomo.opt import TerminationCondition as TC

        t = time.perf_counter()
        b, q = self.clarabel_problem.b_of(lp), np.asarray(lp.c, dtype=float)
        first, again = self._clarabel_attempts
        settings = clarabel_settings(first, tee)
        if self._engine is None or not self._engine.is_data_update_allowed():
            self._engine = clarabel.DefaultSolver(_empty_P(self.clarabel_problem.n), q, self.clarabel_problem.A, b,
                                                  self.clarabel_problem.cones, settings)
        else:
            self._engine.update(q=q, b=b)
        tm["update"] += time.perf_counter() - t
        t = time.perf_counter()
        sol = self._engine.solve()
        stats: dict[str, Any] = {}
        term, note, x = ClarabelSolver.solution_status(lp, sol, stats)
        iterations = int(sol.iterations)
        if term != TC.optimal and again is not None and str(sol.status) in CLARABEL_RETRY_ON:  # as ClarabelSolver
            cp = self.clarabel_problem
            retry = clarabel.DefaultSolver(_empty_P(cp.n), q, cp.A, b, cp.cones, clarabel_settings(again, tee))
            sol = retry.solve()
            term, note, x = ClarabelSolver.solution_status(lp, sol, stats)
            iterations += int(sol.iterations)
        tm["solve"] = time.perf_counter() - t
        if term != TC.optimal:
            raise SolveError(f"clarabel ended with {sol.status} on the re-solve ({note})", status=term)
        return x, float(sol.obj_val), iterations

    def _highs_solve(self, lp, tm: dict, tee: bool):
        """HiGHS's dual simplex from the previous solve's basis: only the changed row bounds and costs
        are passed (the first solve is a cold simplex, slow: 17-19 s on the shipboard Case 0 LP)."""
        import highspy

        inf = highspy.kHighsInf

        def finite(v):
            return np.where(np.isfinite(v), v, np.where(v > 0, inf, -inf))

        t = time.perf_counter()
        if self._highs is None:
            import scipy.sparse as sp

            h = highspy.Highs()
            h.setOptionValue("output_flag", bool(tee))
            h.setOptionValue("solver", "simplex")
            h.setOptionValue("presolve", "off")  # presolve would discard the basis between solves
            A = sp.csc_matrix(lp.A)
            m = highspy.HighsLp()
            m.num_col_, m.num_row_ = A.shape[1], A.shape[0]
            m.col_cost_, m.col_lower_, m.col_upper_ = lp.c, finite(lp.col_lo), finite(lp.col_hi)
            m.row_lower_, m.row_upper_ = finite(lp.row_lo), finite(lp.row_hi)
            m.a_matrix_.format_ = highspy.MatrixFormat.kColwise
            m.a_matrix_.start_, m.a_matrix_.index_, m.a_matrix_.value_ = A.indptr, A.indices, A.data
            h.passModel(m)
            self._highs = h
        else:
            h = self._highs
            lo0, hi0, c0 = self._highs_data
            rows = np.flatnonzero((lp.row_lo != lo0) | (lp.row_hi != hi0)).astype(np.int32)
            if len(rows):
                h.changeRowsBounds(len(rows), rows, finite(lp.row_lo[rows]), finite(lp.row_hi[rows]))
            cols = np.flatnonzero(lp.c != c0).astype(np.int32)
            if len(cols):
                h.changeColsCost(len(cols), cols, lp.c[cols])
        self._highs_data = (lp.row_lo.copy(), lp.row_hi.copy(), lp.c.copy())
        tm["update"] += time.perf_counter() - t
        t = time.perf_counter()
        h.run()
        tm["solve"] = time.perf_counter() - t
        info = h.getInfo()
        status = h.getModelStatus()
        if status != highspy.HighsModelStatus.kOptimal:
            self._highs = None  # the next solve starts again from a fresh model
            from pyomo.opt import TerminationCondition as TC

            raise SolveError(f"highs ended with {h.modelStatusToString(status)} on the re-solve",
                             status=TC.infeasible if status == highspy.HighsModelStatus.kInfeasible else None)
        return (np.asarray(h.getSolution().col_value, dtype=float), float(info.objective_function_value),
                int(info.simplex_iteration_count))

    def _load(self, x) -> None:
        import pyomo.environ as pyo

        for v, val in zip(self.lp.columns, x.tolist()):
            v.set_value(val, skip_validation=True)
        for v, expr in self.lp.eliminated:
            v.set_value(pyo.value(expr), skip_validation=True)

    # ------------------------------------------------------------------ the affine maps

    def _values(self) -> np.ndarray:
        return np.fromiter((p.value for p in self._params), dtype=float, count=len(self._params))

    def _row_maps(self) -> tuple[_AffineMap, _AffineMap]:
        """How each row's bounds depend on the data Params: for a row lo <= body <= hi of the
        compiled form, lo = lower - constant(body) and hi = upper - constant(body), where the
        constraint's lower, upper and the body's constant term are expressions of the Params; the
        coefficients are found by unit steps of each Param in the row (the rows are affine in them)."""
        from pyomo.core.expr.visitor import identify_mutable_parameters
        from pyomo.repn import generate_standard_repn

        lo_rows, hi_rows = [], []
        for n, con in enumerate(self.lp.constraints):
            found = {}
            for part in (con.body, con.lower, con.upper):
                if part is not None and not isinstance(part, (int, float)):
                    for p in identify_mutable_parameters(part):
                        if id(p) in self._slot:
                            found[id(p)] = p
            if not found:
                continue
            const = generate_standard_repn(con.body, compute_values=False, quadratic=False).constant
            for bound, rows in ((con.lower, lo_rows), (con.upper, hi_rows)):
                if bound is None:
                    continue

                def f(bound=bound):
                    import pyomo.environ as pyo
                    return float(pyo.value(bound)) - float(pyo.value(const))

                rows.append((n, f(), self._slopes(found, bound - const)))
        lo = self._assemble(lo_rows, self.lp.row_lo, "lower bound")
        hi = self._assemble(hi_rows, self.lp.row_hi, "upper bound")
        return lo, hi

    def _objective_map(self) -> _AffineMap:
        """How each objective coefficient depends on the data Params (kappa, loss_penalty)."""
        import pyomo.environ as pyo
        from pyomo.core.expr.visitor import identify_mutable_parameters
        from pyomo.repn import generate_standard_repn

        col = {id(v): j for j, v in enumerate(self.lp.columns)}
        repn = generate_standard_repn(self.instance.objective.expr, compute_values=False, quadratic=False)
        rows = []
        for v, coef in zip(repn.linear_vars, repn.linear_coefs):
            if isinstance(coef, (int, float)) or id(v) not in col:
                continue
            found = {id(p): p for p in identify_mutable_parameters(coef) if id(p) in self._slot}
            if found:
                f = (lambda coef=coef: float(pyo.value(coef)) * self.lp.sense)
                rows.append((col[id(v)], f(), self._slopes(found, coef * self.lp.sense)))
        return self._assemble(rows, self.lp.c, "objective coefficient")

    def _expression_maps(self) -> dict:
        """The compact formulation's defined quantities (Eqs. (3)-(4), (16), (22)) as matrices over
        the LP's columns, M x + c0, in the order the results tables use (index-major, time-minor):
        extracting them is then two products instead of 10^4 expression walks.  A component that
        depends on a data Param or on a variable outside the columns is left to extract()."""
        import scipy.sparse as sp
        from pyomo.core.base.expression import Expression
        from pyomo.core.expr.visitor import identify_mutable_parameters
        from pyomo.repn import generate_standard_repn

        inst = self.instance
        col = {id(v): j for j, v in enumerate(self.lp.columns)}
        out = {}
        for name, over in (("P_e", inst.G), ("Q_e", inst.G), ("cost_rate", inst.G), ("P_ij", inst.E),
                           ("P_ji", inst.E), ("Q_ij", inst.E), ("Q_ji", inst.E)):
            comp = getattr(inst, name)
            if comp.ctype is not Expression or not len(over):
                continue
            r, c, d, c0 = [], [], [], []
            ok = True
            steps = inst.TD if name in ("P_e", "cost_rate") else inst.TN  # the network's on T^N (opf.fast_grid)
            for n, (a, k) in enumerate((a, k) for a in over for k in steps):
                expr = comp[a, k].expr
                if any(id(p) in self._slot for p in identify_mutable_parameters(expr)):
                    ok = False
                    break
                repn = generate_standard_repn(expr, quadratic=False)
                for v, coef in zip(repn.linear_vars, repn.linear_coefs):
                    j = col.get(id(v))
                    if j is None:
                        ok = False
                        break
                    r.append(n)
                    c.append(j)
                    d.append(float(coef))
                if not ok:
                    break
                c0.append(float(repn.constant))
            if ok:
                out[name] = (sp.csr_array((d, (r, c)), shape=(len(c0), len(self.lp.columns))), np.array(c0))
        return out

    def _slopes(self, found: dict, expr) -> list[tuple[int, float]]:
        """d expr / d p for the Params ``found`` (slot, slope), in one reverse pass over the expression:
        the rows and coefficients are affine in the data Params, so the derivative is the map's column
        (a unit step of each Param, the earlier way, walked the expression once per Param: 85 s for
        Eq. (R1)'s rows on the ship, whose every row holds tens of loads)."""
        from pyomo.core.expr.calculus.derivatives import Modes, differentiate

        params = list(found.values())
        slopes = differentiate(expr, wrt_list=params, mode=Modes.reverse_numeric)
        return [(self._slot[id(p)], float(d)) for p, d in zip(params, slopes)]

    def _assemble(self, rows, compiled, what: str) -> _AffineMap:
        import scipy.sparse as sp

        index = np.array([n for n, _, _ in rows], dtype=int)
        v0 = np.array([v for _, v, _ in rows], dtype=float)
        if len(index):
            bad = np.flatnonzero(~np.isclose(v0, compiled[index], rtol=1e-9, atol=1e-12))
            if bad.size:  # the maps must reproduce the compiled matrices: otherwise a re-solve would be wrong
                raise RuntimeError(f"persistent LP: the {what} of {bad.size} row(s) is not the compiled one "
                                   f"(first: {v0[bad[0]]!r} against {compiled[index[bad[0]]]!r})")
        r, c, d = [], [], []
        for k, (_, _, steps) in enumerate(rows):
            for j, coef in steps:
                if coef != 0.0:
                    r.append(k)
                    c.append(j)
                    d.append(coef)
        J = sp.csr_array((d, (r, c)), shape=(len(rows), len(self._params)))
        return _AffineMap(index, v0, J)


def _empty_P(n: int):
    import scipy.sparse as sp

    return sp.csc_matrix((n, n))
