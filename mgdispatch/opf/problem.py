"""The one LP pipeline: a problem, its build, its repairs, one solve loop, one result.

Every LP of the package goes through here (docs/architecture.md, "The path of one LP"):

* :class:`Problem` is the frozen specification: the case, the model's options
  (:class:`~mgdispatch.opf.model.ModelOptions`), a measured state at t0, an extension that adds its
  own blocks, rows and readers (the contingency scenarios of :mod:`mgdispatch.opf.security`), the
  loss settings of the first build (:class:`LossSettings`), the repair policy (:class:`RepairPolicy`)
  and the solver attempts in order (:class:`Attempt`: the case's solver, then fallbacks);
* :meth:`Problem.build` is the one build: :func:`~mgdispatch.opf.params.to_pyomo_data` and
  :func:`instantiate` (the package's only ``create_instance``);
* :func:`solve` is the one loop: run an attempt on an engine, read the results, repair as the policy
  says (widen every loss domain after an infeasible solve, resize the domains from the solution's
  angles where one binds, raise the loss penalty while the relaxation is inexact), fall back to the
  next attempt where one fails, and return a :class:`Solution`;
* an engine runs one attempt: :class:`ColdEngine` builds and solves anew each time
  (:func:`mgdispatch.opf.backends.solve`); the persistent re-solve engine
  (:class:`mgdispatch.opf.persistent.Dispatcher`) keeps its compiled LP and its solver warm.
"""
from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Mapping, Protocol

import numpy as np
import pyomo.environ as pyo

from ..data.case import Case
from ..data.solver_options import check_native_options, parse_solver_options
from ..errors import Issue, SolveError, WorkbookError
from ..stages import Stages
from .backends import BACKENDS, solve as backend_solve
from .fast_grid import reduce_fast_grid
from .model import CONTINUOUS_AT_EVENTS, ModelOptions, build_model
from .params import MeasuredState, loss_penalty_of, theta_bar_of, to_pyomo_data, voltage_loss_domain
from .results import LPSummary, Results, extract

log = logging.getLogger(__name__)

#: Above this share of its domain a line's loss linearization counts as binding.
DOMAIN_WARN = 0.999
#: Repairs (a wider domain, a higher loss_penalty) at most this many times per attempt, then warn.
MAX_REPAIRS = 4
#: Each repair multiplies the blank-cell loss_penalty by this.
PENALTY_STEP = 10.0


def instantiate(model, data: dict):
    """The concrete instance of an AbstractModel (:func:`~mgdispatch.opf.model.build_model`) for
    ``data``: the package's one ``create_instance``, with the cyclic GC paused (the build allocates
    ~10^6 small objects; GC passes over them cost ~20 %)."""
    from pyomo.common.gc_manager import PauseGC

    with PauseGC():
        return model.create_instance(data)


# ----------------------------------------------------------------------------- the specification


@dataclass(frozen=True)
class LossSettings:
    """The loss model of one build: ``penalty`` the loss_penalty [$/(pu s)] (None: the workbook's or
    the default, params.loss_penalty_of) and the floors of the loss domains per line (theta_bar,
    the (8V) u_bar) that earlier repairs settled on."""

    penalty: float | None = None
    theta_floor: Mapping[Any, float] = field(default_factory=dict)
    u_floor: Mapping[Any, float] = field(default_factory=dict)

    def penalty_of(self, case: Case) -> float:
        return loss_penalty_of(case) if self.penalty is None else float(self.penalty)

    def same_domains(self, other: "LossSettings") -> bool:
        return dict(self.theta_floor) == dict(other.theta_floor) and dict(self.u_floor) == dict(other.u_floor)

    def widened(self, case: Case) -> "LossSettings":
        """Every loss domain (theta_bar and the (8V) u_bar) theta_bar_margin times the one the floors
        give now: the repair of an LP the domains' caps make infeasible."""
        margin = float(case.settings["theta_bar_margin"])
        return replace(self, theta_floor={e: margin * v for e, v in theta_bar_of(case, dict(self.theta_floor)).items()},
                       u_floor={e: margin * v for e, v in voltage_loss_domain(case, dict(self.u_floor)).items()})

    def resized(self, case: Case, res: Results) -> "LossSettings":
        """The floors raised to theta_bar_margin times the largest angle (voltage difference) of the
        solution on every line: the repair of a binding domain."""
        margin = float(case.settings["theta_bar_margin"])
        floors = []
        for col, floor in (("theta_ij", self.theta_floor), ("u_ij", self.u_floor)):
            out = dict(floor)
            for e, v in _max_abs(res, col).items():
                out[e] = max(out.get(e, 0.0), margin * v)
            floors.append(out)
        return replace(self, theta_floor=floors[0], u_floor=floors[1])


@dataclass(frozen=True)
class RepairPolicy:
    """What the solve loop may change between solves of one attempt (each at most ``budget`` times in
    all): ``widen_when_infeasible`` every loss domain x theta_bar_margin after an infeasible solve;
    ``resize_from_angles`` the domains from the solution's angles where one binds; ``raise_penalty``
    the loss_penalty x PENALTY_STEP while the loss relaxation is inexact (up to ``penalty_cap``).
    ``checks``: the solution's loss checks become warnings (off where the caller checks, security).
    ``warm``: the policy of a warm engine (opf.persistent), which keeps its structure: its warnings
    say what to change there (build a new engine, set_loss_penalty) instead of the workbook's cells."""

    widen_when_infeasible: bool = False
    resize_from_angles: bool = False
    raise_penalty: bool = False
    budget: int = MAX_REPAIRS
    penalty_cap: float | None = None
    checks: bool = True
    warm: bool = False

    @classmethod
    def of(cls, case: Case, resize_from_angles: bool = True, penalty_cap: float | None = None,
           warm: bool = False) -> "RepairPolicy":
        """The repairs a workbook allows: a blank theta_bar lets the loop size the domains, a blank
        loss_penalty lets it raise the penalty (docs/decisions.md)."""
        auto_domain, auto_penalty = case.settings.get("theta_bar") is None, case.settings.get("loss_penalty") is None
        return cls(widen_when_infeasible=auto_domain, resize_from_angles=auto_domain and resize_from_angles,
                   raise_penalty=auto_penalty, penalty_cap=penalty_cap, warm=warm)


#: No repair at all (an LP whose loss settings are decided elsewhere: the security LP).
NO_REPAIRS = RepairPolicy(checks=False)


@dataclass(frozen=True)
class Attempt:
    """One solver attempt: backend name, method, native options, the formulation (None: the
    problem's); ``soft`` builds an extension's limits priced instead of hard (security);
    ``after_failure`` is the note when the loop comes to it after the previous attempt failed
    (``{solver}`` and ``{termination}`` name that attempt's)."""

    solver: str
    method: str = "auto"
    native: Mapping[str, Any] = field(default_factory=dict)
    soft: bool = False
    formulation: str | None = None
    after_failure: str = ""


class Extension(Protocol):
    """What an extension of the one model (the contingency scenarios) provides to the pipeline."""

    kind: str  # the formulation's name in the report

    def build(self, problem: "Problem", base, data: dict, soft: bool) -> Any:
        """The model to solve, holding ``base`` (the instance of the problem's own model and data)."""

    def base(self, model) -> Any:
        """The base instance inside the model ``build`` made."""

    def read(self, model, case: Case) -> Any:
        """The extension's own results of a solved model."""

    def warnings(self, readings) -> list[str]:
        """The warnings of those results."""


@dataclass(frozen=True)
class Problem:
    """One LP to solve (module docstring).  ``attempts`` default to the case's solver, method and
    ``solver_options``; ``label`` names the LP in progress lines."""

    case: Case
    options: ModelOptions = field(default_factory=ModelOptions)
    measured: MeasuredState | None = None
    extension: Extension | None = None
    loss: LossSettings = field(default_factory=LossSettings)
    repairs: RepairPolicy = NO_REPAIRS
    attempts: tuple[Attempt, ...] = ()
    label: str = ""

    @property
    def what(self) -> str:
        if self.label:
            return self.label
        return "Case 0 LP (dynamics-aware OPF)" if self.options.dynamics else "standard OPF"

    @property
    def formulation(self) -> str:
        """The report's name of the LP: dynamics-aware, standard OPF or the extension's."""
        if self.extension is not None:
            return self.extension.kind
        return "dynamics-aware" if self.options.dynamics else "standard OPF"

    def data(self, loss: LossSettings | None = None) -> dict:
        """The model data of the case with the loss settings ``loss`` (default: the problem's)."""
        loss = loss if loss is not None else self.loss
        data = to_pyomo_data(self.case, dynamics=self.options.dynamics, theta_bar_at_least=dict(loss.theta_floor),
                             u_bar_at_least=dict(loss.u_floor), loss_penalty=loss.penalty, measured=self.measured)
        return self.reduced(data)

    def reduced(self, data: dict) -> dict:
        """``data`` with the reduced fast grid's sets and sensitivities where the options ask for it
        (:func:`mgdispatch.opf.fast_grid.reduce_fast_grid`; a contingency scenario's data too)."""
        reduce = self.options.fast_grid == "reduced"
        if not (reduce or self.options.discretization in CONTINUOUS_AT_EVENTS) or not self.options.dynamics:
            return data
        return reduce_fast_grid(data, all_load_buses=self.options.mutable, reduce=reduce)

    def build(self, loss: LossSettings | None = None, soft: bool = False):
        """The one build: the instance of the one model for the case, with the extension's blocks and
        rows around it when there is one; refused first when this study's LP is estimated beyond
        the memory limit (:func:`check_lp_size`)."""
        if self.extension is None:  # an extension checks its own size (opf.security: check_security_size)
            check_lp_size(self)
        data = self.data(loss)
        base = instantiate(build_model(self.options), data)
        return base if self.extension is None else self.extension.build(self, base, data, soft)

    def for_attempt(self, attempt: Attempt) -> "Problem":
        """The problem as ``attempt`` builds it (its formulation)."""
        if attempt.formulation in (None, self.options.formulation):
            return self
        return replace(self, options=replace(self.options, formulation=attempt.formulation))


def check_lp_size(problem: Problem, limits=None) -> None:
    """A WorkbookError at the cell that makes it big when the problem's own study (Case 0, or the
    one-step standard OPF) is estimated beyond ``limits.lp_memory_gib`` (default Limits.current()):
    the check per study that read_case leaves as a warning for Case 0 (mgdispatch.data.size)."""
    from ..data.size import Counts, lp_size_issue

    case = problem.case
    study = "case0" if problem.options.dynamics else "standard"
    issue = lp_size_issue(case.settings, Counts.of(case), study, lambda k: case.locator.cell("system", k, "value"),
                          limits)
    if issue is not None:
        raise WorkbookError([issue], path=case.source)


def slow_case0(problem: Problem) -> str | None:
    """The warning of a Case 0 whose interior point is estimated at more than
    :data:`mgdispatch.data.size.SLOW_CASE0_S` (:func:`mgdispatch.data.size.slow_case0_issue`, at its
    cell), or None (not Case 0, or quick enough).  An extension with a ``work_share(fast steps)`` (the
    security LP's scenarios) scales the estimate by it, and its ``fast_grid_source()`` (where its dt_D comes
    from, one more way to shorten it) goes into the text; one without ``work_share`` is not estimated.  The
    message names its cells itself, so it is given without the Issue's location prefix."""
    from ..data.size import Counts, slow_case0_issue

    if not problem.options.dynamics:
        return None
    case = problem.case
    share, what, source, also = 1.0, "Case 0", None, None
    if problem.extension is not None:
        work_share = getattr(problem.extension, "work_share", None)
        if work_share is None:
            return None
        share, what = work_share(int(round(case.settings["T"] / case.settings["dt_D"]))), f"the {problem.what}"
        grid = getattr(problem.extension, "fast_grid_source", None)
        if grid is not None:
            source, also = grid(case)
    issue = slow_case0_issue(case.settings, Counts.of(case), lambda k: case.locator.cell("system", k, "value"),
                             share, what, source, also)
    return None if issue is None else issue.message


# ----------------------------------------------------------------------------- the result


@dataclass
class SolveReport:
    """How a solve went (every LP of the package reports the same fields)."""

    status: str  # the solver's termination (optimal, ...)
    solver: str
    solver_version: str | None
    formulation: str  # dynamics-aware, standard OPF, security-constrained
    lp_formulation: str  # paper or compact (model.FORMULATIONS)
    discretization: str
    initial_state: str
    objective: float  # the LP's objective as solved [$]
    variables: int
    constraints: int
    timings_s: dict[str, float] = field(default_factory=dict)  # per stage, summed over repairs and attempts
    iterations: int | None = None
    solver_stats: dict[str, Any] = field(default_factory=dict)  # backends.solve's stats of the last solve
    repairs: list[str] = field(default_factory=list)
    rebuilds: list[str] = field(default_factory=list)  # a warm engine's new builds (persistent)
    warnings: list[str] = field(default_factory=list)
    loss_penalty: float = math.nan  # the loss_penalty of the solution [$/(pu s)]
    loss_gap_MW: float = 0.0  # modelled losses above the loss of the angles
    soft_limits: bool = False  # an extension's limits priced (the fallback attempt)
    solve_status: Any = field(default=None, repr=False)  # backends.SolveStatus of a cold solve
    loss: Any = field(default=None, repr=False)  # the LossSettings the solution was built with (after the repairs)

    def total_s(self) -> float:
        return float(sum(self.timings_s.values()))


@dataclass
class Solution:
    """A solved LP: the result tables, the report of the solve, the extension's readings (the
    security LP's scenarios) and, when asked for, the instance."""

    results: Results
    report: SolveReport
    extension: Any = None
    instance: Any = field(default=None, repr=False)

    @property
    def summary(self) -> LPSummary:
        return self.results.summary

    def record(self) -> dict[str, Any]:
        """The LP's summary and its report as one flat record (the res_summary sheet and
        res_summary.json): the LP's quantities, then the solve's."""
        r = self.report
        out = self.results.summary.to_dict()
        out.update(loss_penalty=r.loss_penalty, loss_repairs=list(r.repairs), status=r.status, solver=r.solver,
                   solver_version=r.solver_version, timings_s=dict(r.timings_s), warnings=list(r.warnings),
                   formulation=r.formulation, discretization=r.discretization, lp_formulation=r.lp_formulation,
                   solver_stats=dict(r.solver_stats))
        if r.rebuilds:
            out["rebuilds"] = list(r.rebuilds)
        return out


# ----------------------------------------------------------------------------- engines


@dataclass
class Run:
    """One attempt's solve on an engine: the solved model, its status, the solver's stats, the
    variables' values of defined quantities (a warm engine's; None: read from the model) and the
    seconds per stage."""

    model: Any
    status: Any  # backends.SolveStatus
    stats: dict[str, Any]
    values: dict | None
    timings_s: dict[str, float]
    iterations: int | None = None


class ColdEngine:
    """A new build for every solve, solved by :func:`mgdispatch.opf.backends.solve`; but a repair that
    changes the loss_penalty alone (the same problem, attempt and loss domains) sets it in the LP
    built last instead (the Param ``loss_penalty`` is mutable in every model), which is then compiled
    and solved again: the same LP as a new build, without building it."""

    def __init__(self, time_limit: float | None = None):
        self.time_limit = time_limit
        self.rebuilds: list[str] = []
        self._last: tuple[Problem, Attempt, LossSettings, Any] | None = None

    def start(self, problem: Problem) -> LossSettings:
        self._last = None
        return problem.loss

    def _built(self, problem: Problem, loss: LossSettings, attempt: Attempt):
        """The model built last, when ``loss`` differs from its settings in the penalty only, else None."""
        if self._last is None or problem.extension is not None:
            return None
        p, a, built_loss, model = self._last
        return model if (p is problem and a == attempt and built_loss.same_domains(loss)) else None

    def run(self, problem: Problem, loss: LossSettings, attempt: Attempt, stages: Stages, tee: bool,
            raise_on_failure: bool, why: str = "") -> Run:
        what = problem.what
        with stages("build", what) as st:
            model = self._built(problem, loss, attempt)
            self._last = None  # released before a new build: two large LPs at once double the peak memory
            if model is not None:
                model.loss_penalty.set_value(loss.penalty_of(problem.case))
                st.detail = f"{what}: loss_penalty {float(model.loss_penalty.value):g} $/(pu s) set in the built LP"
            else:
                model = problem.for_attempt(attempt).build(loss, soft=attempt.soft)
                st.detail = f"{what}: {model.nvariables()} variables, {model.nconstraints()} constraints"
            self._last = (problem, attempt, loss, model)
        build_s = st.seconds
        stats: dict[str, Any] = {}
        with stages("solve", f"{what} with {attempt.solver} ({attempt.method})"
                             f"{', limits priced' if attempt.soft else ''}") as st:
            status = backend_solve(model, attempt.solver, method=attempt.method, time_limit=self.time_limit,
                                   native=dict(attempt.native), tee=tee, stats=stats,
                                   raise_on_failure=raise_on_failure)
            st.detail = f"{what}: {status.termination}"
        iterations = stats.get("iterations")
        return Run(model, status, stats, None, {"build": build_s, "solve": status.wall_time_s},
                   iterations if isinstance(iterations, int) else None)


#: An active range P_g_max - P_g_min above 0 but below this share of S_base is a placeholder, not a
#: machine's range: the old import of a synchronous condenser (1 kW at 100 MVA, 1e-5 pu, ten cost
#: segments of 1e-6 pu, Eq. (17) pinning its rotor to its bus) left Clarabel at its iteration limit on
#: PGLib's case14 and case57 (issue 26).
NARROW_RANGE_PU = 1e-3
#: An inverse droop above 0 but below this share of the case's largest is a placeholder for "no governor".
WEAK_DROOP_SHARE = 1e-4
#: Clarabel's own iteration limit (DefaultSettings.max_iter) where the options do not set one.
CLARABEL_MAX_ITER_DEFAULT = 200


def what_to_change(problem: Problem, status) -> list[str]:
    """What in the workbook to change when the solver ended neither optimal nor with a verdict
    (infeasible, unbounded): the placeholders that make the LP ill-conditioned for an interior point,
    a limit it reached, the fast grid of a large network.  Each names its cell or setting; empty when
    nothing is found."""
    import re

    term = str(getattr(status, "termination", status) or "")
    if "infeasible" in term.lower() or "unbounded" in term.lower():
        return []
    case = problem.case
    S_base = float(case.settings["S_base"])
    G = case.generators
    out = []
    width = G["P_g_max"] - G["P_g_min"]
    narrow = [g for g, w in width.items() if 0 < w < NARROW_RANGE_PU * S_base]
    if narrow:
        cells = ", ".join(cell_of(case, "generators", g, "P_g_max") for g in narrow[:5])
        out.append(f"generator(s) {', '.join(map(str, narrow[:5]))}{' ...' if len(narrow) > 5 else ''} have an "
                   f"active range of only {float(width[narrow].min()):g} MW ({cells}): a unit without active power "
                   "(a synchronous condenser) is P_g_max = P_g_min with inv_R = 0, no placeholder range")
    top = float(G["inv_R"].max()) if len(G) else 0.0
    weak = [g for g, v in G["inv_R"].items() if 0 < v < WEAK_DROOP_SHARE * top]
    if weak:
        cells = ", ".join(cell_of(case, "generators", g, "inv_R") for g in weak[:5])
        out.append(f"inv_R of generator(s) {', '.join(map(str, weak[:5]))}{' ...' if len(weak) > 5 else ''} is below "
                   f"{WEAK_DROOP_SHARE:g} of the largest ({cells}): a unit without governor has inv_R = 0")
    if problem.options.dynamics and problem.options.fast_grid == "network" and len(case.buses) > 10:
        out.append(f"system.fast_grid = network repeats the {len(case.buses)}-bus network at every fast step: set "
                   f"{cell_of(case, 'system', 'fast_grid', 'value')} to reduced (docs/model.md, the reduced fast grid)")
    solver = str(getattr(status, "solver", "") or "")
    found = re.search(r"(\d+) iterations", str(getattr(status, "message", "") or ""))
    if solver == "clarabel" and found:
        limit = int((getattr(status, "options", None) or {}).get("max_iter", CLARABEL_MAX_ITER_DEFAULT))
        if int(found.group(1)) >= limit:
            out.append(f"Clarabel stopped at its iteration limit ({limit}): raise it with system.solver_options = "
                       f"\"max_iter={max(4 * limit, 1000)}\"")
    if term == "maxTimeLimit":
        out.append(f"raise system.time_limit (now {case.settings.get('time_limit')} s) or remove it")
    slow = slow_case0(problem)
    if slow is not None:
        out.append(slow)
    return out


def cell_of(case: Case, sheet: str, key: str, column: str) -> str:
    """``sheet!CELL`` of a value, or ``sheet.column`` (``sheet.column of key``) for a case built in code."""
    cell = case.locator.cell(sheet, key, column)
    if cell and cell[0].isalpha() and cell[-1].isdigit():
        return f"{sheet}!{cell}"
    return f"{sheet}.{key}" if sheet == "system" else f"{sheet}.{column} of {key}"


def with_what_to_change(problem: Problem, exc: SolveError) -> SolveError:
    """``exc`` with :func:`what_to_change` appended to its message (itself when there is nothing)."""
    hints = what_to_change(problem, exc.status)
    if not hints:
        return exc
    return SolveError(f"{exc}; what to change: " + "; ".join(hints), exc.status)


def infeasible(exc: SolveError) -> bool:
    """Whether a failed solve says the LP has no solution (the loss domains' caps may be why)."""
    st = exc.status
    term = getattr(st, "termination", st)
    return st is not None and "infeasible" in str(term).lower()


# ----------------------------------------------------------------------------- the loop


def solve(problem: Problem, engine=None, stages: Stages | None = None, tee: bool = False,
          keep_instance: bool = False) -> Solution:
    """Solve ``problem`` on ``engine`` (default: a :class:`ColdEngine` with the case's time limit):
    each attempt in turn until one is optimal (SolveError from the last), each repaired as
    ``problem.repairs`` says (module docstring).  ``stages`` times and announces build, solve and
    extract; their sums over every solve are the report's ``timings_s``."""
    case = problem.case
    engine = engine if engine is not None else ColdEngine(case.settings.get("time_limit"))
    stages = stages if stages is not None else Stages()
    policy = problem.repairs
    attempts = problem.attempts or default_attempts(case)
    loss = engine.start(problem)
    spent: dict[str, float] = {}
    repairs: list[str] = []
    notes: list[str] = []
    run = res = None
    iterations: int | None = None
    failed: dict[str, str] = {}
    slow = slow_case0(problem)
    if slow is not None:  # before the wait, and kept with the report
        log.warning(slow)
        notes.append(slow)
    for n, attempt in enumerate(attempts):
        last = n == len(attempts) - 1
        if failed:
            notes.append(attempt.after_failure.format(**failed) if attempt.after_failure else
                         "{solver} ended '{termination}': solved again with {next}".format(**failed, next=attempt.solver))
            log.info(notes[-1])
        done = 0
        while True:
            run = None  # the last LP released before the next build (a domain repair builds anew)
            try:
                run = engine.run(problem, loss, attempt, stages, tee, raise_on_failure=last,
                                 why=repairs[-1] if repairs else "")
            except SolveError as exc:
                if not (policy.widen_when_infeasible and infeasible(exc)) or done == policy.budget:
                    raise with_what_to_change(problem, exc) from None
                loss = loss.widened(case)
                repairs.append(f"LP infeasible: every loss domain widened x{float(case.settings['theta_bar_margin']):g}")
                log.info("solving again: %s", repairs[-1])
                done += 1
                continue
            _add(spent, run.timings_s)
            if run.iterations is not None:
                iterations = (iterations or 0) + run.iterations
            if not run.status.ok:
                break
            with stages("extract", problem.what) as st:
                base = run.model if problem.extension is None else problem.extension.base(run.model)
                res = extract(base, case, run.values)
                readings = None if problem.extension is None else problem.extension.read(run.model, case)
            _add(spent, {"extract": st.seconds})
            if done == policy.budget:
                break
            nxt = _repair(case, policy, loss, res, repairs)
            if nxt is None:
                break
            loss = nxt
            log.info("solving again: %s", repairs[-1])
            done += 1
        if run.status.ok:
            break
        failed = {"solver": attempt.solver, "termination": str(run.status.termination)}
        run = None  # released before the next attempt's build: two large LPs at once double the peak memory
    for k, v in spent.items():
        stages.timings_s[stages.prefix + k] = v
    penalty = _penalty_of(run.model, problem)
    checks = (loss_warnings(case, policy, res.summary, penalty) + res.summary.storage_warnings) if policy.checks else []
    for w in checks:
        log.warning(w)
    warnings = notes + checks + (problem.extension.warnings(readings) if problem.extension is not None else [])
    status = run.status
    report = SolveReport(
        status=str(status.termination), solver=status.solver, solver_version=status.solver_version,
        formulation=problem.formulation, lp_formulation=problem.for_attempt(attempt).options.formulation,
        discretization=problem.options.discretization, initial_state=problem.options.initial_state,
        objective=float(pyo.value(run.model.objective)), variables=int(run.model.nvariables()),
        constraints=int(run.model.nconstraints()), timings_s=spent, iterations=iterations,
        solver_stats=run.stats, repairs=repairs, rebuilds=list(engine.rebuilds), warnings=warnings,
        loss_penalty=penalty, loss_gap_MW=res.summary.loss_relaxation_gap_MW or 0.0, soft_limits=attempt.soft,
        solve_status=status, loss=loss)
    return Solution(res, report, readings, run.model if keep_instance else None)


def default_attempts(case: Case, solver: str | None = None, method: str | None = None,
                     native: Mapping[str, Any] | None = None) -> tuple[Attempt, ...]:
    """The case's solver (or ``solver``) with its workbook options and ``native`` on top."""
    name = solver or case.settings["solver"]
    return (Attempt(name, method or case.settings["solver_method"], {**workbook_options(case, name), **(native or {})}),)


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


def _repair(case: Case, policy: RepairPolicy, loss: LossSettings, res: Results, repairs: list[str]):
    """The next loss settings the policy asks for after the solution ``res`` (None: none), the
    reasons appended to ``repairs``."""
    binding = binding_domains(res) if policy.resize_from_angles else []
    gap = res.summary.loss_relaxation_gap_MW or 0.0
    inexact = policy.raise_penalty and gap > loss_gap_tolerance_MW(case)
    penalty = loss.penalty_of(case)
    if inexact and policy.penalty_cap is not None and penalty >= policy.penalty_cap * (1 - 1e-12):
        inexact = False  # as far as one cold solve's repairs can take it
    if not (binding or inexact):
        return None
    nxt = loss
    if binding:  # a domain held a flow: size every domain from this solution's angles
        nxt = nxt.resized(case, res)
        margin = float(case.settings["theta_bar_margin"])
        repairs.append(f"loss domains resized to {margin:g} x the angles of the solution, where "
                       f"{len(binding)} bound ({', '.join(map(str, binding[:5]))}{' ...' if len(binding) > 5 else ''})")
    if inexact:  # losses used as a dump load: price them higher, solve again
        raised = penalty * PENALTY_STEP
        if policy.penalty_cap is not None:
            raised = min(raised, policy.penalty_cap)
        nxt = replace(nxt, penalty=raised)
        repairs.append(f"loss_penalty raised to {raised:.4g} $/(pu s) (modelled losses exceeded the "
                       f"loss of the angles by {gap * 1e3:.3g} kW)")
    return nxt


#: The LP's losses above the quadratic loss of its own angles (LPSummary.loss_model_excess_MW) beyond this
#: share of the load are warned about: measured 0.013-0.08 % on MATPOWER's case9-case118 and PGLib's case3,
#: case14, case30 and case57 (standard OPF within 1 % of the AC optimum where published), so 0.5 % is
#: several times what an accurate loss model leaves.
LOSS_MODEL_WARN_SHARE = 0.005


def loss_model_warning(case: Case, s: LPSummary) -> list[str]:
    """A warning when the piecewise-linear losses (9)-(13) over-state the quadratic loss of the
    solution's own angles by more than LOSS_MODEL_WARN_SHARE of the load (issue 26: a standard OPF 6 %
    above the AC optimum said nothing)."""
    excess = s.loss_model_excess_MW
    load = float(case.loads["P_d"].abs().sum() * case.settings["load_scale"])
    if excess is None or load <= 0 or excess <= LOSS_MODEL_WARN_SHARE * load:
        return []
    return [f"the LP's losses at t0 exceed the quadratic loss g theta^2 of its own angles by {excess:.3g} MW, "
            f"{100 * excess / load:.2g} % of the load: the piecewise-linear loss model (S = {case.settings['S']} "
            "segments over each line's theta_bar) over-states losses and the cost with them; raise system.S, or "
            "give system.theta_bar (blank: sized from a DC estimate of the flows; docs/decisions.md)"]


def loss_warnings(case: Case, policy: RepairPolicy, s: LPSummary, penalty: float) -> list[str]:
    """The loss model's checks of a solution as warnings: a binding domain, an inexact relaxation, a
    loss model far above the quadratic losses (loss_model_warning); what to change is what the policy
    leaves to the user."""
    out = loss_model_warning(case, s)
    used = s.loss_domain_max_used or 0.0
    gap = s.loss_relaxation_gap_MW or 0.0
    if policy.warm:  # a warm engine keeps its structure: it neither resizes domains nor rebuilds for them
        if used >= DOMAIN_WARN:
            out.append(f"a line's loss-linearization domain binds (used {used:.3f}); the Dispatcher keeps the "
                       "domains it was built with: build a new one (solve_opf resizes them)")
        if gap > loss_gap_tolerance_MW(case):
            out.append(f"modelled losses exceed the loss of the angles by {gap * 1e3:.3g} kW: raise loss_penalty "
                       "(set_loss_penalty)")
        return out
    if used >= DOMAIN_WARN:
        out.append(f"a line's loss-linearization domain binds (|theta_ij| reaches theta_bar_ij, used {used:.3f}); "
                   + (f"it stays bound after widening it {policy.budget} times" if policy.resize_from_angles else
                      "set system.theta_bar blank (a domain per line, widened where it binds) or raise it"))
    if gap > loss_gap_tolerance_MW(case):
        out.append(f"modelled losses exceed the piecewise-linear loss of |theta| by up to {gap * 1e3:.2f} kW: "
                   "the LP uses losses as a dump load; " + (
                       f"still so with loss_penalty = {penalty:.4g}" if policy.raise_penalty else
                       "raise system.loss_penalty or leave it blank (docs/decisions.md)"))
    return out


def loss_gap_tolerance_MW(case: Case) -> float:
    """Above this the loss relaxation counts as inexact: 1e-6 of the base-case load, at least 1 W."""
    return max(1e-6 * float(case.loads["P_d"].abs().sum() * case.settings["load_scale"]), 1e-6)


def binding_domains(res: Results) -> list:
    """The lines whose |theta_ij'| (or (8V) |u_ij|) reaches DOMAIN_WARN of their loss domain somewhere
    in the horizon."""
    line = res.line
    if not len(line) or "loss_domain_used" not in line:
        return []
    used = line["loss_domain_used"]
    if "u_domain_used" in line:
        used = np.maximum(used, line["u_domain_used"])
    used = used.groupby(level="line", sort=False).max()
    return [e for e, u in used.items() if u >= DOMAIN_WARN]


def _max_abs(res: Results, column: str) -> dict:
    """max over the horizon of the absolute value of a line column (theta_ij', u_ij) per line."""
    if column not in res.line:
        return {}
    return res.line[column].abs().groupby(level="line", sort=False).max().to_dict()


def _penalty_of(model, problem: Problem) -> float:
    """The loss_penalty the solution was solved with: its model's Param (mutable in every model; a warm
    engine's may carry the caller's, a cold repair sets it in place)."""
    base = model if problem.extension is None else problem.extension.base(model)
    return float(base.loss_penalty.value)


def _add(total: dict[str, float], part: dict[str, float]) -> None:
    for k, v in part.items():
        total[k] = total.get(k, 0.0) + float(v)


__all__ = ["Attempt", "check_lp_size", "ColdEngine", "DOMAIN_WARN", "Extension", "LossSettings", "MAX_REPAIRS", "NO_REPAIRS",
           "PENALTY_STEP", "Problem", "RepairPolicy", "Run", "Solution", "SolveReport", "asdict", "binding_domains",
           "default_attempts", "infeasible", "instantiate", "loss_gap_tolerance_MW", "loss_warnings", "solve",
           "what_to_change", "with_what_to_change"]
