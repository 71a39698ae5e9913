"""The commitment's schedule over the periods: the start-up and minimum up/down rules both methods share,
and the exact dynamic programme over enumerated line-ups (docs/commitment.md, "Exact enumeration").

The rules (:class:`Rules`), per generator:

* a start before period t costs ``startup_cost + startup_time x c`` (the run-up's no-load cost);
* a running unit stops only after it has run ``min_up`` hours, a stopped one starts only after
  ``min_down`` hours; the hours before the first period are ``initial_hours`` in ``initial_status``
  (blank: long enough).

:func:`dp_schedule` is exact: its state is, per unit, whether it runs and the hours it has been so
(capped at the largest of its minimum times: more hours change nothing), so every schedule the rules
allow is one path, and the cheapest is found by forward recursion over the periods.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ...data.case import Case
from ...data.commit_input import CommitBook
from .lineup import Lineup

#: Hours are compared with this slack (a 0.25 h period four times is 1 h).
HOURS_TOL = 1e-9


@dataclass(frozen=True)
class UnitRules:
    """One generator's commitment data (units sheet, no-load cost generators.c)."""

    start_usd: float  # startup_cost + startup_time x c
    min_up: float
    min_down: float
    on0: bool
    hours0: float  # inf: long enough

    @property
    def cap(self) -> float:
        return max(self.min_up, self.min_down)


@dataclass(frozen=True)
class Rules:
    """Every generator's rules, in the generators sheet's order."""

    gens: tuple[str, ...]
    units: dict[str, UnitRules]

    @classmethod
    def of(cls, case: Case, book: CommitBook) -> "Rules":
        out = {}
        for g, u in book.units.iterrows():
            h0 = u["initial_hours"]
            start = float(u["startup_cost"]) + float(u["startup_time"]) * max(float(case.generators.at[g, "c"]), 0.0)
            out[str(g)] = UnitRules(start, float(u["min_up"]), float(u["min_down"]), u["initial_status"] == "on",
                                    math.inf if h0 is None or math.isnan(h0) else float(h0))
        return cls(tuple(str(g) for g in case.generators.index), out)

    @property
    def initial(self) -> Lineup:
        return tuple(g for g in self.gens if self.units[g].on0)

    def start_cost(self, before: Lineup, after: Lineup) -> float:
        return sum(self.units[g].start_usd for g in after if g not in before)


@dataclass
class Plan:
    """A schedule: the line-up of each period, its operating cost per period ($, the line-up's cost per
    hour times the period's hours), the start-up cost and the starts."""

    lineups: list[Lineup]
    operation_usd: list[float]
    startup_usd: float
    starts: int
    method: str = ""

    @property
    def total_usd(self) -> float:
        return float(sum(self.operation_usd)) + self.startup_usd


def plan_of(rules: Rules, lineups: list[Lineup], costs: list[dict[Lineup, float]], method: str) -> Plan:
    """The Plan of a chosen line-up per period, with its costs (``costs[t][lineup]``: $ of period t)."""
    ops = [costs[t][L] for t, L in enumerate(lineups)]
    before, start, starts = rules.initial, 0.0, 0
    for L in lineups:
        start += rules.start_cost(before, L)
        starts += sum(1 for g in L if g not in before)
        before = L
    return Plan(list(lineups), ops, start, starts, method)


def _state0(rules: Rules) -> tuple:
    return tuple((u.on0, min(u.hours0, u.cap)) for u in (rules.units[g] for g in rules.gens))


def allowed(rules: Rules, state: tuple, lineup: Lineup) -> bool:
    """The minimum up and down times allow moving from ``state`` (per unit: runs, hours so) to ``lineup``."""
    for g, (on, h) in zip(rules.gens, state):
        u = rules.units[g]
        now = g in lineup
        if on and not now and h < u.min_up - HOURS_TOL:
            return False
        if not on and now and h < u.min_down - HOURS_TOL:
            return False
    return True


def advance(rules: Rules, state: tuple, lineup: Lineup, hours: float) -> tuple:
    """The state after a period of ``hours`` run with ``lineup``."""
    out = []
    for g, (on, h) in zip(rules.gens, state):
        now = g in lineup
        cap = rules.units[g].cap
        out.append((now, min(cap, (h if now == on else 0.0) + hours)))
    return tuple(out)


def dp_schedule(rules: Rules, durations: list[float], costs: list[dict[Lineup, float]]) -> Plan | None:
    """The cheapest schedule over the periods (``costs[t]``: line-up -> $ of period t, the line-ups that
    may run in it), or None when the rules leave no schedule (module docstring)."""
    front: dict[tuple, tuple[float, Lineup | None, tuple | None]] = {_state0(rules): (0.0, None, None)}
    history = []
    for t, hours in enumerate(durations):
        nxt: dict[tuple, tuple[float, Lineup, tuple]] = {}
        for state, (cost, _, _) in front.items():
            before = tuple(g for g, (on, _) in zip(rules.gens, state) if on)  # the state holds the last line-up
            for L, c in costs[t].items():
                if not allowed(rules, state, L):
                    continue
                total = cost + c + rules.start_cost(before, L)
                s2 = advance(rules, state, L, hours)
                if s2 not in nxt or total < nxt[s2][0] - 1e-12:
                    nxt[s2] = (total, L, state)
        if not nxt:
            return None
        history.append(nxt)
        front = nxt
    end = min(front, key=lambda s: front[s][0])
    lineups = []
    state = end
    for t in range(len(durations) - 1, -1, -1):
        _, L, back = history[t][state]
        lineups.append(L)
        state = back
    return plan_of(rules, lineups[::-1], costs, "enumerate")
