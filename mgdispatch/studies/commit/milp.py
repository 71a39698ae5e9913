"""The commitment MILP on HiGHS for fleets too large to enumerate (docs/commitment.md, "The MILP and its
cuts"): a logic-based decomposition that judges only the line-ups it proposes and ends at the same
optimum as the enumeration.

The MILP (a Pyomo ConcreteModel) has per generator g and period t the binaries u (runs), the start
and stop indicators v, w, the output p in [P_g_min u, P_g_max u] and a period cost theta_t >= 0, and
minimises sum_t theta_t + sum start_usd v subject to

* (C1) theta_t >= hours_t x sum_g fuel_g(p, u): the economic dispatch of the period's load without the
  network, its losses and its dynamics, fuel_g the tangents of Table II's a p^2 + b p + c u (below the
  quadratic), sum_g p >= load: a lower bound of what any line-up costs in the judge;
* (C2) sum_g P_g_max u >= load + reserve_MW and sum_g u >= min_units (the period's reserve rules), and
  per considered trip of g: sum_k P_g_max,k u_k - P_g_max,g u_g >= load -
  sheddable load - the batteries' discharge (the judge's capacity_shortfall: necessary for any line-up to be secure);
* (C3) the start-up and minimum up/down rules of schedule.Rules, with the initial status and hours;
* (C4) for a line-up L judged secure at period t's level with cost C per hour: theta_t >= hours_t x
  (sum_g fuel_g + (C - B_L) (1 - mismatch_t(L))), B_L the least sum of fuel (C1) allows for L
  (CommitMilp.bound_usd_h) and mismatch_t(L) = sum_{g in L} (1 - u_gt) + sum_{g not in L} u_gt: exact
  where u is L (the dispatch at B_L gives C), the bound (C1) elsewhere; the lift C - B_L is the network's,
  the losses' and security's share of the cost, small against C, so the MILP's relaxation stays tight;
* (C5) for a line-up judged insecure or infeasible there: mismatch_t(L) >= 1 (a no-good cut).

Each round the MILP's line-up of every period is judged where it is not yet (C4 or C5 added); when
every proposed line-up has been judged secure the proposal's cost is the MILP's objective, a lower
bound of every schedule's cost (C1 bounds the line-ups not judged, C4 is exact for those judged):
the proposal is optimal.  Rounds are finite: each judges at least one new (level, line-up).
A generator with a falling cost (b < 0) runs to its P_g_max in (C1) (sum p >= load), and B_L counts it so.
"""
from __future__ import annotations

import logging
from typing import Callable

import numpy as np

from ...data.case import Case
from ...data.commit_input import CommitBook, period_load_mw
from ...errors import SolveError
from ...opf.security import sheddable_mw, storage_dis_mw
from .lineup import Judgement, Level, Lineup, trips_of
from .schedule import HOURS_TOL, Plan, Rules, plan_of

log = logging.getLogger(__name__)

#: Tangents of each quadratic cost over [P_g_min, P_g_max] in (C1).
TANGENTS = 12
#: HiGHS's relative MIP gap: the optimum is proved to this (the methods agree within 1e-6 relative).
MIP_GAP = 1e-7
#: (C1) is scaled down by this much, so a bound that equals a judged cost up to rounding stays below it.
BOUND_SLACK = 1e-7


def milp_schedule(case: Case, book: CommitBook, rules: Rules, levels: list[Level],
                  judge_many: Callable[[list[tuple[Lineup, Level]]], dict[tuple[Lineup, Level], Judgement]],
                  allowed: list[tuple[set[str], set[str]]], progress: Callable[[str], None] | None = None,
                  trips: bool = True) -> tuple[Plan | None, dict]:
    """The optimal schedule (module docstring) and the search's record (rounds, line-ups judged, bound);
    ``levels[t]`` is period t's level, ``allowed[t]`` its (must-run, unavailable) generators, and
    ``judge_many`` judges a list of (line-up, level) (the run's cached judge).  None when no schedule
    holds: every line-up the rules allow is judged insecure in some period.  ``trips``: the judge considers
    the trips (the secured commitment), so (C2)'s trip rows hold; without, only the load's."""
    durations = [float(h) for h in book.periods["duration_h"]]
    known: dict[tuple[Lineup, Level], Judgement] = {}
    record = {"rounds": 0, "judged": 0, "bound_usd": None}
    milp = CommitMilp(case, book, rules, levels, durations, allowed, trips)
    max_rounds = (2 ** len(rules.gens)) * len(set(levels))  # each round judges a new (line-up, level)
    for rnd in range(1, max_rounds + 1):
        record["rounds"] = rnd
        proposal, bound = milp.solve()
        record["bound_usd"] = bound
        if proposal is None:
            return None, record
        new = sorted({(L, levels[t]) for t, L in enumerate(proposal) if (L, levels[t]) not in known},
                     key=lambda k: (k[1].load_scale, k[0]))
        if progress:
            progress(f"commit milp: round {rnd}, bound ${bound:,.2f}, {len(new)} new line-up(s) to judge")
        if not new:
            costs = [{L: known[(L, levels[t])].cost_usd_h * durations[t]} for t, L in enumerate(proposal)]
            return plan_of(rules, list(proposal), costs, "milp"), record
        found = judge_many([(L, levels[t]) for t, L in enumerate(proposal)])  # the known ones from the cache
        for key in new:
            known[key] = found[key]
            milp.cut(key[0], key[1], found[key])
        record["judged"] = len(known)
    raise SolveError(f"the commitment MILP did not settle in {max_rounds} rounds")  # pragma: no cover - finite


class CommitMilp:
    """The MILP of the module docstring, built once ((C1)-(C3)) and cut after each round ((C4), (C5)),
    re-solved by one persistent HiGHS (Pyomo appsi) that keeps what it has built."""

    def __init__(self, case: Case, book: CommitBook, rules: Rules, levels: list[Level], durations: list[float],
                 allowed: list[tuple[set[str], set[str]]], trips: bool):
        import pyomo.environ as pe

        self.gens, self.levels, self.durations, self.case = list(rules.gens), levels, durations, case
        gens, T, G = self.gens, range(len(levels)), case.generators
        m = self.m = pe.ConcreteModel(name="commitment")
        m.u = pe.Var(gens, T, within=pe.Binary)
        m.v = pe.Var(gens, T, bounds=(0, 1))
        m.w = pe.Var(gens, T, bounds=(0, 1))
        m.p = pe.Var(gens, T, bounds=lambda _, g, t: (0, float(G.at[g, "P_g_max"])))
        m.fuel = pe.Var(gens, T)
        m.theta = pe.Var(T, bounds=(0, None))
        m.cons = pe.ConstraintList()
        m.cuts = pe.ConstraintList()
        add = m.cons.add
        shed_base, dis = sheddable_mw(case), storage_dis_mw(case)
        cons = case.contingencies
        for t in T:
            lev = levels[t]
            load = period_load_mw(case, lev.load_scale)
            must, off = allowed[t]
            for g in gens:
                Pmin, Pmax = float(G.at[g, "P_g_min"]), float(G.at[g, "P_g_max"])
                a, b, c = (float(G.at[g, k]) for k in ("a", "b", "c"))
                if g in off:
                    m.u[g, t].fix(0)
                elif g in must:
                    m.u[g, t].fix(1)
                add(m.p[g, t] >= Pmin * m.u[g, t])
                add(m.p[g, t] <= Pmax * m.u[g, t])
                for p0 in np.linspace(Pmin, Pmax, TANGENTS):  # (C1): a p^2 >= a (2 p0 p - p0^2)
                    add(m.fuel[g, t] >= a * (2 * p0 * m.p[g, t] - p0 * p0 * m.u[g, t]) + b * m.p[g, t]
                        + c * m.u[g, t])
                before = (1 if rules.units[g].on0 else 0) if t == 0 else m.u[g, t - 1]
                add(m.v[g, t] >= m.u[g, t] - before)
                add(m.w[g, t] >= before - m.u[g, t])
            add(sum(m.p[g, t] for g in gens) >= load)
            add(m.theta[t] >= (1 - BOUND_SLACK) * durations[t] * sum(m.fuel[g, t] for g in gens))
            cap = sum(float(G.at[g, "P_g_max"]) * m.u[g, t] for g in gens)
            add(cap >= load + lev.reserve_mw)  # (C2), with the period's reserve rules
            if lev.min_units > 1:
                add(sum(m.u[g, t] for g in gens) >= lev.min_units)
            for cid in trips_of(book, case, tuple(gens), lev) if trips else ():  # the trips of an all-on line-up
                if cons.at[cid, "kind"] == "gen_trip":
                    g = str(cons.at[cid, "element"])
                    add(cap - float(G.at[g, "P_g_max"]) * m.u[g, t] >= load - shed_base * lev.load_scale - dis)
        _min_times(m, rules, durations, add)
        m.obj = pe.Objective(expr=sum(m.theta[t] for t in T)
                             + sum(rules.units[g].start_usd * m.v[g, t] for g in gens for t in T))
        from pyomo.contrib.appsi.solvers import Highs

        self.solver = Highs()  # persistent: a re-solve sends HiGHS only the cuts added since
        self.solver.config.mip_gap = MIP_GAP
        self.solver.config.load_solution = False

    def cut(self, lineup: Lineup, level: Level, j: Judgement) -> None:
        """(C4) or (C5) of a judged line-up in every period of its level."""
        m = self.m
        for t, lev in enumerate(self.levels):
            if lev != level:
                continue
            mismatch = sum(1 - m.u[g, t] for g in lineup) + sum(m.u[g, t] for g in self.gens if g not in lineup)
            if j.ok:  # (C4): the judged cost above the bound (C1) gives of the line-up
                bound = (1 - BOUND_SLACK) * self.bound_usd_h(lineup, level)
                if j.cost_usd_h < bound - 1e-6 * abs(bound):
                    log.warning("commit milp: line-up %s judged at $%.4f/h, below the bound (C1) of $%.4f/h: the "
                                "MILP's optimum is not proved for it (a load event below the base load?)",
                                "+".join(lineup), j.cost_usd_h, bound)
                lift = max(0.0, j.cost_usd_h - bound)
                m.cuts.add(m.theta[t] >= self.durations[t] * ((1 - BOUND_SLACK) * sum(m.fuel[g, t] for g in self.gens)
                                                              + lift * (1 - mismatch)))
            else:
                m.cuts.add(mismatch >= 1)

    def bound_usd_h(self, lineup: Lineup, level: Level) -> float:
        """The least sum of fuel (C1) allows for the line-up at the level [$/h]: the tangents of each unit
        make a convex piecewise-linear cost (slope 2 a p0_k + b between the midpoints of the tangent
        points), so the cheapest dispatch of the load fills the segments in order of slope from P_g_min."""
        G = self.case.generators
        total, need, segments = 0.0, period_load_mw(self.case, level.load_scale), []
        for g in lineup:
            Pmin, Pmax = float(G.at[g, "P_g_min"]), float(G.at[g, "P_g_max"])
            a, b, c = (float(G.at[g, k]) for k in ("a", "b", "c"))
            total += a * Pmin * Pmin + b * Pmin + c
            need -= Pmin
            p0 = np.linspace(Pmin, Pmax, TANGENTS)
            edges = np.concatenate([[Pmin], 0.5 * (p0[1:] + p0[:-1]), [Pmax]])
            segments += [(2 * a * p0[k] + b, edges[k + 1] - edges[k]) for k in range(TANGENTS)]
        for slope, width in sorted(segments):
            if need <= 0 and slope >= 0:
                break
            take = width if slope < 0 else min(width, need)  # a falling cost runs to its end: sum p >= load only
            total += slope * take
            need -= take
        return total

    def solve(self) -> tuple[list[Lineup] | None, float | None]:
        import pyomo.environ as pe

        res = self.solver.solve(self.m)
        term = str(res.termination_condition).lower()
        if "infeasible" in term:
            return None, None
        if "optimal" not in term:
            raise SolveError(f"the commitment MILP ended '{term}' (HiGHS)")
        res.solution_loader.load_vars()
        m = self.m
        lineups = [tuple(g for g in self.gens if pe.value(m.u[g, t]) > 0.5) for t in range(len(self.levels))]
        return lineups, float(res.best_feasible_objective)


def _min_times(m, rules: Rules, durations: list[float], add) -> None:
    """(C3): a unit started at the start of period s runs in every period t > s that starts less than
    min_up hours after it; one stopped stays so for min_down hours; the hours before the first period
    count (initial_status, initial_hours)."""
    n = len(durations)
    start = np.concatenate([[0.0], np.cumsum(durations)])  # hour at which each period starts
    for g in rules.gens:
        u = rules.units[g]
        for t in range(n):
            if u.on0 and u.hours0 + start[t] < u.min_up - HOURS_TOL:
                add(m.u[g, t] == 1)
            if not u.on0 and u.hours0 + start[t] < u.min_down - HOURS_TOL:
                add(m.u[g, t] == 0)
            for s in range(t):
                since = start[t] - start[s]
                if since < u.min_up - HOURS_TOL:
                    add(m.u[g, t] >= m.v[g, s])
                if since < u.min_down - HOURS_TOL:
                    add(m.u[g, t] <= 1 - m.w[g, s])
