"""Solve the LP for a Case: the cold path of the one pipeline (mgdispatch.opf.problem).

``solve_opf(case)`` is Case 0's dynamics-aware OPF, ``solve_opf(case, dynamics=False)`` the standard
OPF snapshot that Cases 1 and 2 start from; both are a :class:`~mgdispatch.opf.problem.Problem`
solved by :func:`mgdispatch.opf.problem.solve` into a :class:`~mgdispatch.opf.problem.Solution`.
"""
from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

from ..data.case import Case
from ..errors import SolveError, listed
from ..stages import Stages, quiet_log
from .backends import BACKENDS, check_native, preferred_formulation
from .model import ModelOptions
from .params import MeasuredState
from .problem import (Attempt, LossSettings, Problem, RepairPolicy, Solution, cell_of, infeasible,
                      loss_gap_tolerance_MW, solve, workbook_options)

__all__ = ["build_instance", "loss_gap_tolerance_MW", "opf_problem", "solve_opf", "workbook_options"]


def opf_problem(case: Case, dynamics: bool = True, solver: str | None = None, method: str | None = None,
                discretization: str | None = None, formulation: str | None = None,
                native: dict[str, Any] | None = None, measured: MeasuredState | None = None) -> Problem:
    """Case 0's LP (or with ``dynamics=False`` the standard OPF) as a Problem: the workbook's solver
    (or ``solver``) with its ``solver_options`` and ``native`` on top, in the formulation that solver
    solves fastest unless ``formulation`` says otherwise (both have the same optimum), the repairs a
    blank theta_bar and loss_penalty allow."""
    s = case.settings
    solver = solver or s["solver"]
    native = {**workbook_options(case, solver), **(native or {})}
    if str(solver).lower() in BACKENDS:  # an unknown solver is find()'s to report (BackendUnavailable)
        check_native(str(solver).lower(), native)
    kw = {"discretization": discretization or s["discretization"]}
    opts = ModelOptions(dynamics=dynamics, formulation=formulation or preferred_formulation(solver),
                        fast_grid=s["fast_grid"] if dynamics else "network",
                        initial_state="steady" if measured is None else "measured", **kw)
    return Problem(case, opts, measured=measured, loss=LossSettings(), repairs=RepairPolicy.of(case),
                   attempts=(Attempt(solver, method or s["solver_method"], native),))


def build_instance(case: Case, dynamics: bool = True, discretization: str | None = None,
                   formulation: str | None = None, theta_bar_at_least: dict[str, float] | None = None,
                   loss_penalty: float | None = None, u_bar_at_least: dict[str, float] | None = None,
                   measured: MeasuredState | None = None):
    """The concrete Pyomo instance of the case (Case 0's LP, or the standard OPF), in the ``paper``
    formulation (default) or the equivalent ``compact`` one (mgdispatch.opf.model), with the loss
    settings given (opf.problem.LossSettings); ``measured`` states the state at t0 as data."""
    kw = {"discretization": discretization or case.settings["discretization"]}
    opts = ModelOptions(dynamics=dynamics, formulation=formulation or "paper",
                        fast_grid=case.settings["fast_grid"] if dynamics else "network", initial_state="steady" if measured is None else "measured", **kw)
    loss = LossSettings(loss_penalty, dict(theta_bar_at_least or {}), dict(u_bar_at_least or {}))
    return Problem(case, opts, measured=measured, loss=loss).build()


#: Case 0 sizes its loss domains from the standard OPF's (standard_opf_domains) on networks of more buses than
#: this, where a re-solve of Case 0 is what costs.  On the bundled 18-bus ship the standard OPFs would add
#: 0.2-0.3 s to a 0.6-0.8 s Case 0 (the reduced grid), and no bundled workbook's Case 0 repairs a domain;
#: PGLib's case3-case14 repair none either, case30_as one (4.2 s in all with it); on MATPOWER's case118 they
#: take 2.4 s and save 3 whole re-solves (509 s -> 170 s) (docs/decisions.md, "The loss-linearization
#: domain theta_bar").
PRESIZE_MIN_BUSES = 30


def solve_opf(case: Case, dynamics: bool = True, solver: str | None = None, method: str | None = None,
              discretization: str | None = None, tee: bool = False, keep_instance: bool = False,
              formulation: str | None = None, native: dict[str, Any] | None = None,
              stages: Stages | None = None, measured: MeasuredState | None = None) -> Solution:
    """Build, solve (raising SolveError unless optimal, after the repairs) and extract: the
    :func:`opf_problem` of the arguments, solved cold.  ``stages`` (see :mod:`mgdispatch.stages`) times
    and announces the build, solve and extract stages, whose sums are the report's ``timings_s``."""
    problem = opf_problem(case, dynamics, solver, method, discretization, formulation, native, measured)
    presize_s = None
    if dynamics and measured is None and problem.repairs.resize_from_angles and len(case.buses) > PRESIZE_MIN_BUSES:
        t0 = time.perf_counter()
        loss, failed = standard_opf_domains(case, solver, method, native)
        if failed is not None:  # a load instant no dispatch carries: Case 0 cannot either, so it is not built
            verdict = infeasible_load_step(case, solver, method, native)
            if verdict is not None:
                raise SolveError(verdict, failed.status) from None
        problem = replace(problem, loss=loss)
        presize_s = time.perf_counter() - t0
    try:
        d = solve(problem, stages=stages, tee=tee, keep_instance=keep_instance)
        if presize_s is not None:  # the standard OPFs that sized the loss domains are part of the build
            d.report.timings_s["build"] = d.report.timings_s.get("build", 0.0) + presize_s
            if stages is not None:
                key = stages.prefix + "build"
                stages.timings_s[key] = stages.timings_s.get(key, 0.0) + presize_s
        return d
    except SolveError as exc:
        if not (measured is None and infeasible(exc)):
            raise
        err = exc.with_traceback(None)  # its frames held the failed LP: released before the checks solve
    verdict = (infeasible_load_step if dynamics else voltage_limits_bind)(case, solver, method, native)
    if verdict is None:
        raise err
    raise SolveError(verdict, err.status) from None


def load_instants(case: Case) -> list[tuple[float, Case]]:
    """The standard OPF's cases of Case 0's load instants: t0's loads and the loads just after each
    event time inside the horizon (copies of the validated case with those loads, load_scale folded in,
    without the events and contingencies, which the standard OPF does not read), each with its time."""
    from ..data.profiles import event_times, profile_from_events

    T = float(case.settings["T"])
    eps = 1e-9 * max(T, 1.0)
    times = [0.0] + [t for t in event_times(case) if 0.0 < t < T]
    P, Q = profile_from_events(case).loads(case, [t + eps if t > 0 else 0.0 for t in times])
    out = []
    for k, t in enumerate(times):
        at = case.copy()
        at.tables["loads"]["P_d"], at.tables["loads"]["Q_d"] = P[k], Q[k]
        at.settings["load_scale"] = 1.0
        for name in ("events", "contingencies"):
            if name in at.tables:
                at.tables[name] = at.tables[name].iloc[0:0]
        out.append((t, at))
    return out


def standard_opf_domains(case: Case, solver: str | None = None, method: str | None = None,
                         native: dict[str, Any] | None = None) -> tuple[LossSettings, SolveError | None]:
    """The loss domains a cold Case 0 starts from where the workbook leaves theta_bar blank: the floors
    the standard OPF's own repairs settle on at each of Case 0's load instants (:func:`load_instants`),
    the largest of each line's.  Where no standard OPF needs a domain repair (every bundled workbook)
    there are no floors and Case 0 starts, as before, from the DC estimate (params.theta_bar_of).  Each
    repair of Case 0 solves its LP again, 50-100 standard OPFs' time on an imported network
    (docs/decisions.md, "The loss-linearization domain theta_bar").  A standard OPF that fails leaves
    its instant out; the first that ends infeasible comes back with the floors (the caller gives the
    "infeasible load step" verdict without building Case 0: the same network, units and limits hold at
    Case 0's network steps at those loads).  Their warnings are not the user's LP's and are silenced."""
    from ..errors import MgdispatchError

    theta: dict[Any, float] = {}
    u: dict[Any, float] = {}
    failed = None
    try:
        instants = load_instants(case)
    except MgdispatchError:  # a case whose loads cannot stand alone: Case 0 starts from the DC estimate
        return LossSettings(), None
    for _, at in instants:
        try:  # the problem itself, not solve_opf: no diagnosis of a failure here
            with quiet_log():
                loss = solve(opf_problem(at, False, solver, method, native=native)).report.loss
        except SolveError as exc:
            if failed is None and infeasible(exc):
                failed = exc.with_traceback(None)
            continue
        except MgdispatchError:
            continue
        for out, floors in ((theta, loss.theta_floor), (u, loss.u_floor)):
            for e, v in floors.items():
                out[e] = max(out.get(e, 0.0), float(v))
    return LossSettings(theta_floor=theta, u_floor=u), failed


#: How voltage_limits_bind's verdict begins.
VOLTAGE_VERDICT = "the standard OPF is infeasible through its voltage limits"
#: The most the voltage limits [pu] are widened to tell whether they are what no dispatch meets, and
#: the bisection steps that find the least widening that solves (0.5 / 2^6 = 0.008 pu).
WIDEN_MAX_PU, WIDEN_STEPS = 0.5, 6


def voltage_limits_bind(case: Case, solver: str | None = None, method: str | None = None,
                        native: dict[str, Any] | None = None) -> str | None:
    """Why the standard OPF is infeasible when its voltage limits are what no dispatch meets: every bus's
    V_min and V_max widened by w, the least w that solves is found by bisection (up to WIDEN_MAX_PU), and
    the buses whose voltage then lies beyond their own limits are named, the largest excess first, at
    their cells.  None when the widest LP has no solution either (the conflict is elsewhere) or a solve
    fails otherwise.  docs/decisions.md, "Why PGLib's case179_goc has no standard OPF"."""
    from ..data.records import case_from_records, records_of
    from ..errors import MgdispatchError

    base = records_of(case)

    def widened(w: float):
        r = {**base, "buses": [{**b, "V_min": max(float(b["V_min"]) - w, 1e-3), "V_max": float(b["V_max"]) + w}
                               for b in base["buses"]]}
        try:  # the problem itself, not solve_opf: no diagnosis of the diagnosis
            return solve(opf_problem(case_from_records(r, name="voltage limits widened"), False, solver, method,
                                     native=native))
        except SolveError as exc:
            if infeasible(exc):
                return None
            raise

    try:
        with quiet_log():  # the widened LPs' own warnings are not the user's LP's
            lo, hi, best = 0.0, WIDEN_MAX_PU, widened(WIDEN_MAX_PU)
            if best is None:
                return None
            for _ in range(WIDEN_STEPS):
                mid = 0.5 * (lo + hi)
                d = widened(mid)
                lo, hi, best = (lo, mid, d) if d is not None else (mid, hi, best)
    except MgdispatchError:
        return None
    dV = best.results.bus["dV"]
    t0 = dV.index.get_level_values(1)[0]
    out = []
    for b in case.buses.index:
        v = 1.0 + float(dV.loc[(b, t0)])
        v_lo, v_hi = float(case.buses.at[b, "V_min"]), float(case.buses.at[b, "V_max"])
        if v > v_hi + 1e-6:
            out.append((v - v_hi, str(b), "V_max", v, v_hi))
        elif v < v_lo - 1e-6:
            out.append((v_lo - v, str(b), "V_min", v, v_lo))
    if not out:
        return None
    out.sort(key=lambda o: -o[0])
    named = listed((f"bus {b} at {v:.4f} pu ({col} = {lim:g}, buses!{case.locator.cell('buses', b, col) or col})"
                    for _, b, col, v, lim in out), sep="; ")
    return (f"{VOLTAGE_VERDICT}: it solves with every bus's V_min and "
            f"V_max widened by {hi:.3g} pu ({f'not by {lo:.3g}' if lo > 0 else 'the least widening tried'}), and "
            f"then {len(out)} bus(es) lie beyond their own: "
            f"{named}. The reactive balance cannot be met inside the limits there: check the reactive range "
            "near those buses (units' Q_g_min and Q_g_max, shunts B_s) and the lines' charging b_sh. The "
            "linearized reactive flow (Eq. 4) carries each line's charging but not the reactive power a "
            "loaded line consumes (x I^2), which in the AC network absorbs much of it (docs/decisions.md, "
            "\"Why PGLib's case179_goc has no standard OPF\")")


def infeasible_load_step(case: Case, solver: str | None = None, method: str | None = None,
                         native: dict[str, Any] | None = None) -> str | None:
    """Why Case 0 is infeasible when the reason is a load that no dispatch can carry: the standard OPF
    (the same network, units and limits at one instant, no dynamics) at t0's loads and at the loads just
    after each event time; the first infeasible one is named, an event by its events rows.  None when
    every one is feasible (the dynamics, then, are what cannot be met), when the case has batteries
    (the standard OPF leaves them out, so it proves nothing) or when a check itself fails otherwise."""
    from ..errors import MgdispatchError

    if len(case.storage):
        return None
    units = float(case.generators["P_g_max"].sum())
    eps = 1e-9 * max(float(case.settings["T"]), 1.0)
    for t, at in load_instants(case):
        try:
            solve_opf(at, dynamics=False, solver=solver, method=method, native=native)
        except SolveError as std:
            if not infeasible(std):
                return None
            load = float(at.loads["P_d"].sum())
            short = (f"{load:.6g} MW of load above the generation limits, {units:.6g} MW of P_g_max" if load > units else
                     f"{load:.6g} MW of load, within the units' {units:.6g} MW of P_g_max: the network's limits")
            if str(std).startswith(VOLTAGE_VERDICT):  # the standard OPF's own diagnosis (voltage_limits_bind)
                short += "; " + str(std)
            ends = f"the standard OPF at those loads ends '{getattr(std.status, 'termination', std.status)}'"
            if t == 0.0:
                return (f"infeasible load: the loads at t0 are infeasible in the standard OPF itself (the same "
                        f"network, units and limits, no dynamics; {short}): no dispatch carries them, before any "
                        f"event ({ends})")
            rows = [str(e) for e, row in case.events.iterrows() if abs(float(row["t"]) - t) <= eps]
            cells = ", ".join(cell_of(case, "events", e, "t") for e in rows[:5])
            return (f"infeasible load step: the loads from the event at t = {t:g} s ({cells}) are infeasible in the "
                    f"standard OPF itself (the same network, units and limits at one instant, no dynamics; {short}): "
                    "no dispatch carries them, so Case 0 has no solution either; make the step smaller or the network "
                    f"and units able to carry it ({ends})")
        except MgdispatchError:
            return None
    return None
