"""``mgdispatch commit``: the least-cost line-up and dispatch over an operating day such that in every
period the trip of every running unit (and the period's other contingencies) keeps the simulated
frequency within the security limits (docs/commitment.md).

:func:`run_commitment` reads the workbook (:func:`mgdispatch.data.commit_input.read_commitment`), lists
the line-ups each period allows (every non-empty set of its available generators holding its must-run
ones), and finds three schedules, all costed by the same judge (:mod:`.lineup`, cached per line-up and
load level, so periods of equal level and the three schedules share every judgement):

* ``secured``: the commitment asked for, by the workbook's method (:mod:`.schedule` enumeration with an
  exact dynamic programme, or the MILP of :mod:`.milp`; ``auto`` by the fleet's size);
* ``unsecured``: the same search with each line-up costed by Case 0 without limits (what a commitment
  that ignores the frequency would run);
* ``all_on``: every available unit in every period, each judged with security.

The cost of security is the secured schedule's cost minus the unsecured one's, and minus all-on's.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ...data.case import Case
from ...data.commit_input import CommitBook, read_commitment
from ...errors import Issue, WorkbookError
from ...limits import Limits
from .lineup import Judgement, Level, Lineup, bridges, judge, level_of, unsecured_level
from .milp import milp_schedule
from .schedule import Plan, Rules, dp_schedule

#: The most generators an enumeration takes (2^12 - 1 = 4,095 line-ups per load level).
ENUMERATE_MAX = 12
#: The schedules a commitment reports (module docstring).
SCHEDULES = {"secured": "secured commitment", "unsecured": "commitment without frequency security",
             "all_on": "every available unit on"}


@dataclass
class Commitment:
    """What ``mgdispatch commit`` found: the schedules (SCHEDULES -> Plan, or None where none holds), the
    judgements made (line-up, level, secured -> Judgement), the method, the periods' levels, and times."""

    book: CommitBook
    case: Case
    method: str
    plans: dict[str, Plan | None]
    judgements: dict[tuple[Lineup, Level, bool], Judgement]
    levels: list[Level]
    search: dict[str, Any] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)
    cache_hits: int = 0  # requests for a (line-up, level) judged before: periods of equal level, schedules sharing

    def judgement(self, t: int, lineup: Lineup, secured: bool = True) -> Judgement | None:
        level = self.levels[t] if secured else unsecured_level(self.levels[t])
        return self.judgements.get((lineup, level, secured))

    def breakdown_usd(self, key: str) -> dict[str, float] | None:
        """A schedule's cost in parts over the day: fuel, no-load (generators.c of the running sets),
        battery (throughput) and start-ups (None where the schedule does not hold)."""
        plan = self.plans.get(key)
        if plan is None:
            return None
        out = {"fuel_usd": 0.0, "no_load_usd": 0.0, "battery_usd": 0.0, "startup_usd": plan.startup_usd}
        hours = [float(h) for h in self.book.periods["duration_h"]]
        for t, L in enumerate(plan.lineups):
            j = self.judgement(t, L, secured=(key != "unsecured"))
            out["fuel_usd"] += hours[t] * j.fuel_usd_h
            out["no_load_usd"] += hours[t] * j.no_load_usd_h
            out["battery_usd"] += hours[t] * j.battery_usd_h
        return out

    @property
    def cost_of_security_usd(self) -> dict[str, float | None]:
        """The secured schedule's cost minus the unsecured one's and minus all-on's (None where either
        has no schedule)."""
        sec = self.plans.get("secured")
        out = {}
        for k in ("unsecured", "all_on"):
            other = self.plans.get(k)
            out[f"vs_{k}"] = None if sec is None or other is None else sec.total_usd - other.total_usd
        return out

    def to_json(self) -> dict[str, Any]:
        """The ``commitment`` block of summary.json."""
        periods = []
        for t, (p, row) in enumerate(self.book.periods.iterrows()):
            rec = {"period": str(p), "duration_h": float(row["duration_h"]), "load_scale": float(row["load_scale"]),
                   "mode": str(row["mode"] or "")}
            for k, plan in self.plans.items():
                if plan is None:
                    continue
                L = plan.lineups[t]
                j = self.judgement(t, L, secured=(k != "unsecured"))
                rec[k] = {"lineup": list(L), "operation_usd": plan.operation_usd[t],
                          "binding": j.binding if j else None, "nadir_hz": j.nadir_hz if j else None,
                          "status": j.status if j else None}
            periods.append(rec)
        return {"method": self.method, "generators": list(self.case.generators.index),
                "schedules": {k: None if p is None else {"total_usd": p.total_usd,
                                                         "operation_usd": float(sum(p.operation_usd)),
                                                         "startup_usd": p.startup_usd, "starts": p.starts,
                                                         "breakdown_usd": self.breakdown_usd(k)}
                              for k, p in self.plans.items()},
                "cost_of_security_usd": self.cost_of_security_usd, "periods": periods,
                "judged": len(self.judgements), "cache_hits": self.cache_hits, "search": dict(self.search),
                "judgements": [j.to_json() for j in self.judgements.values()],
                "timings_s": dict(self.timings_s)}


def candidate_lineups(gens: list[str], must: set[str], off: set[str]) -> list[Lineup]:
    """Every non-empty line-up of the available generators holding the must-run ones, in sheet order."""
    free = [g for g in gens if g not in off and g not in must]
    fixed = [g for g in gens if g in must]
    out = []
    for n in range(len(free) + 1):
        for pick in itertools.combinations(free, n):
            L = tuple(g for g in gens if g in fixed or g in pick)
            if L:
                out.append(L)
    return out


def run_commitment(workbook: str | Path, method: str | None = None, solver: str | None = None,
                   limits: Limits | None = None, progress: Callable[[str], None] | None = None,
                   book_case: tuple[CommitBook, Case] | None = None, workers: int = 0,
                   scheduler: str | None = None) -> Commitment:
    """The commitment of ``workbook`` (module docstring); ``method`` overrides the workbook's.  The
    judgements run in this process (``workers`` 0), or on Dask as the sweep's do: a LocalCluster of
    ``workers`` processes (None: one per core) or the scheduler at ``scheduler``."""
    if workers == 0 and not scheduler:
        return _run(workbook, method, solver, limits, progress, book_case, None)
    from ..sweep.run import dask_client

    client, cluster = dask_client(workers, scheduler)
    try:
        return _run(workbook, method, solver, limits, progress, book_case, client)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _run(workbook, method, solver, limits, progress, book_case, client) -> Commitment:
    t0 = time.perf_counter()
    book, case = book_case or read_commitment(workbook, limits)
    say = progress or (lambda _text: None)
    method = method or str(book.settings["method"])
    gens = [str(g) for g in case.generators.index]
    if method == "auto":
        method = "enumerate" if len(gens) <= int(book.settings["enumerate_max_units"]) else "milp"
    if method == "enumerate" and len(gens) > ENUMERATE_MAX:
        raise WorkbookError([Issue("commitment", book.cell("commitment", "method", "value"),
                                   f"method = enumerate with {len(gens)} generators would judge {2 ** len(gens) - 1} "
                                   f"line-ups per load level; at most {ENUMERATE_MAX} generators are enumerated: "
                                   "use milp (or auto)")], path=book.path)
    rules = Rules.of(case, book)
    levels = [level_of(row, standby=bridges(case, book)) for _, row in book.periods.iterrows()]
    allowed = [(set(row["must_run"]), set(row["unavailable"])) for _, row in book.periods.iterrows()]
    cache: dict[tuple[Lineup, Level, bool], Judgement] = {}
    hits = [0]

    shared = None

    def _judged(todo, secured: bool):
        """The judgements of ``todo``, in this process or on the Dask client, as they come."""
        nonlocal shared
        if client is None or len(todo) < 2:
            for L, lev in todo:
                yield judge(case, book, L, lev, secured=secured, solver=solver)
            return
        from distributed import as_completed

        if shared is None:  # sent once, not pickled into every task
            shared = client.scatter([case, book], broadcast=True)
        futures = [client.submit(judge, shared[0], shared[1], L, lev, secured, solver, pure=False) for L, lev in todo]
        for fut in as_completed(futures):
            yield fut.result()

    def judge_many(pairs: list[tuple[Lineup, Level]], secured: bool) -> dict[tuple[Lineup, Level], Judgement]:
        out = {}
        asked = pairs
        if not secured:  # Case 0 reads neither the contingencies nor the limits: the load alone is the level
            pairs = [(L, unsecured_level(lev)) for L, lev in pairs]
        todo = list(dict.fromkeys((L, lev) for L, lev in pairs if (L, lev, secured) not in cache))
        hits[0] += len(pairs) - len(todo)
        for i, j in enumerate(_judged(todo, secured), 1):
            L, lev = j.lineup, j.level
            cache[(L, lev, secured)] = j
            say(f"commit: judged {'+'.join(L)} at load x{lev.load_scale:g}"
                + (f" and {', '.join(lev.contingencies)}" if lev.contingencies else "")
                + f" ({'with' if secured else 'without'} security): {j.status}"
                + (f", ${j.cost_usd_h:,.2f}/h" if j.ok else f" ({j.why})") + f" [{i}/{len(todo)}, {j.seconds:.1f} s]")
        for (L, lev), key in zip(asked, pairs):
            out[(L, lev)] = cache[(*key, secured)]
        return out

    plans: dict[str, Plan | None] = {}
    search: dict[str, Any] = {}
    for key, secured in (("secured", True), ("unsecured", False)):
        t1 = time.perf_counter()
        if method == "enumerate":
            plans[key] = _enumerate(rules, book, levels, allowed, gens, lambda pairs: judge_many(pairs, secured))
            search[key] = {"method": "enumerate"}
        else:
            plan, record = milp_schedule(case, book, rules, levels, lambda pairs: judge_many(pairs, secured),
                                         allowed, say, trips=secured)
            plans[key] = plan
            search[key] = {"method": "milp", **record}
        search[key]["seconds"] = time.perf_counter() - t1
        if key == "secured" and plans[key] is None:
            raise WorkbookError(_no_schedule(book, levels, allowed, gens, cache), path=book.path)
    on = [tuple(g for g in gens if g not in off) for _, off in allowed]
    found = judge_many(list(zip(on, levels)), True)
    hours = [float(h) for h in book.periods["duration_h"]]
    costs = [{L: found[(L, lev)].cost_usd_h * h} for L, lev, h in zip(on, levels, hours) if found[(L, lev)].ok]
    # every available unit on, if each period's line-up is secure and the rules allow the walk through them
    plans["all_on"] = dp_schedule(rules, hours, costs) if len(costs) == len(on) else None
    if plans["all_on"] is not None:
        plans["all_on"].method = "all_on"
    search["all_on"] = {"method": "all_on", "holds": plans["all_on"] is not None}
    return Commitment(book, case, method, plans, cache, levels, search, {"total": time.perf_counter() - t0},
                      hits[0])


def _enumerate(rules: Rules, book: CommitBook, levels: list[Level], allowed, gens: list[str],
               judge_pairs: Callable) -> Plan | None:
    """Every line-up of every period judged (each distinct level once), then the exact programme."""
    cands = [candidate_lineups(gens, must, off) for must, off in allowed]
    # every period's line-ups in turn: a period of a level judged before is answered by the cache
    found = judge_pairs([(L, lev) for Ls, lev in zip(cands, levels) for L in Ls])
    durations = [float(h) for h in book.periods["duration_h"]]
    costs = [{L: found[(L, lev)].cost_usd_h * h for L in Ls if found[(L, lev)].ok}
             for Ls, lev, h in zip(cands, levels, durations)]
    return dp_schedule(rules, durations, costs)


def _no_schedule(book: CommitBook, levels: list[Level], allowed, gens: list[str], cache) -> list[Issue]:
    """Why no secured schedule holds: per period without a secure line-up among those judged that it allows
    (all of them for the enumeration; those the MILP proposed), the period's cell and what the largest met;
    else the minimum up/down times."""
    out = []
    for t, (p, _) in enumerate(book.periods.iterrows()):
        must, off = allowed[t]
        judged = [j for (L, lev, sec), j in cache.items()
                  if sec and lev == levels[t] and must <= set(L) and not off & set(L)]
        if not any(j.ok for j in judged):
            big = max(judged, key=lambda j: len(j.lineup)) if judged else None
            out.append(Issue("periods", book.cell("periods", p, "load_scale"),
                             f"period {p}: no line-up judged is secure" + (
                                 f"; the largest, {'+'.join(big.lineup)}, is {big.status}: {big.why}" if big else
                                 " (none passes the capacity conditions)")))
    if not out:
        out.append(Issue("units", None, "every period has a secure line-up, but the minimum up and down times "
                                        "(and the initial status) leave no schedule that moves between them"))
    return out
