"""A line-up (the generators that run) at a period's load level, as the case the security study judges,
and its judgement (docs/commitment.md, "What a line-up costs").

:func:`lineup_case` is the workbook's case with only the line-up's generators (their AGC participation
renormalised, the reference machine the first running one where the workbook's is stopped), the period's
load level and limits, and the period's contingencies: the trip of every running unit (``trips =
every_running``) and the contingencies of its mode; a trip of a stopped unit is no event and is left out.

:func:`judge` gives a line-up's verdict and cost:

* ``secured``: the security loop of the security study (:func:`mgdispatch.studies.security.study.secured_loop`:
  the security LP on its own grid, every scenario simulated, cuts where the simulation breaks a limit
  the LP held) with the limits as hard rows.  Secure when every scenario holds every limit in
  simulation; the cost is the secured base case's simulated cost (Table II on the simulated P_m, as the
  security study counts it), per hour;
  Where the case has batteries, they must also hold the energy to keep up what they give after each trip
  above their set-points until the sets take it back: for battery_bridge_h, plus the quickest standby
  set's startup_time where the running sets left lack the headroom (:func:`bridge_energy`: storage as
  reserve);
* not ``secured`` (the unsecured commitment): Case 0 (the dynamics-aware OPF without limits) and its
  simulated cost per hour; feasible when its LP solves.

Before any LP, the necessary conditions of :func:`capacity_shortfall` (the running units' capacity
covers the load, and after each trip what is left plus the batteries' discharge and the sheddable load)
reject a line-up at once: the LP would be infeasible there.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ...data.case import Case
from ...data.commit_input import CommitBook, period_load_mw
from ...errors import SimulationError, SolveError, WorkbookError
from ...opf.security import contingencies, limits_of, security_case, sheddable_mw, storage_dis_mw

#: A line-up: the running generators, in the generators sheet's order.
Lineup = tuple[str, ...]


@dataclass(frozen=True)
class Level:
    """What a period asks of a line-up (periods with equal levels share every judgement): its load
    scale, its mode's contingencies besides the trips, its limits (None: the system sheet's)."""

    load_scale: float
    contingencies: tuple[str, ...]
    f_min: float | None
    rocof_max: float | None
    #: the period's unavailable generators where a battery's bridge reads which sets can start (bridge_energy);
    #: () otherwise, so that periods differing only in them share judgements
    unavailable: tuple[str, ...] = ()
    #: the period's reserve rules (periods.reserve_MW, min_units), on top of the frequency security
    reserve_mw: float = 0.0
    min_units: int = 1


def unsecured_level(level: Level) -> Level:
    """The level as the unsecured judge (Case 0) sees it: its load and reserve rules (no contingencies, no
    limits: the frequency security is what it leaves out)."""
    return Level(level.load_scale, (), None, None, reserve_mw=level.reserve_mw, min_units=level.min_units)


def level_of(row, standby: bool = False) -> Level:
    """The Level of a row of CommitBook.periods; ``standby``: with its unavailable generators (a case whose
    batteries bridge a trip until a standby set starts)."""
    def opt(v):
        return None if v is None or (isinstance(v, float) and np.isnan(v)) else float(v)
    return Level(float(row["load_scale"]), tuple(sorted(row["contingencies"])), opt(row["f_min"]), opt(row["rocof_max"]),
                 tuple(sorted(row["unavailable"])) if standby else (), float(row["reserve_MW"]), int(row["min_units"]))


def bridges(case: Case, book: CommitBook) -> bool:
    """Whether the commitment checks a battery's bridge (the case has batteries, battery_bridge_h > 0)."""
    return len(case.storage) > 0 and float(book.settings.get("battery_bridge_h") or 0.0) > 0


@dataclass(frozen=True)
class Judgement:
    """A line-up at a level: ``status`` is ``secure`` (secured: every scenario within the limits in
    simulation; unsecured: Case 0 solved), ``insecure`` (no dispatch of the line-up holds the limits) or
    ``infeasible`` (the line-up cannot carry the load, before or after a trip); the cost per hour of its
    dispatch where secure; the binding scenario (lowest simulated nadir after an event) with its nadir
    [Hz] and the load the secured dispatch sheds there [MW]; the security loop's rounds; why where not
    secure; the wall time."""

    lineup: Lineup
    level: Level
    secured: bool
    status: str
    cost_usd_h: float | None = None
    binding: str | None = None
    nadir_hz: float | None = None
    shed_mw: float = 0.0
    rounds: int = 0
    why: str = ""
    seconds: float = 0.0
    bridge_mwh: float = 0.0  # the energy a battery gives to bridge a trip (bridge_energy; 0 without)
    #: the parts of cost_usd_h (where secure): the running sets' no-load cost (generators.c) and the
    #: batteries' throughput cost; the rest is fuel (fuel_usd_h)
    no_load_usd_h: float = 0.0
    battery_usd_h: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status == "secure"

    @property
    def fuel_usd_h(self) -> float | None:
        """The cost per hour of the sets' output above their no-load cost (Table II's a P^2 + b P)."""
        return None if self.cost_usd_h is None else self.cost_usd_h - self.no_load_usd_h - self.battery_usd_h

    def to_json(self) -> dict[str, Any]:
        return {"lineup": list(self.lineup), "load_scale": self.level.load_scale,
                "contingencies": list(self.level.contingencies), "unavailable": list(self.level.unavailable),
                "reserve_mw": self.level.reserve_mw, "min_units": self.level.min_units,
                "f_min_hz": self.level.f_min,
                "rocof_max_hz_s": self.level.rocof_max, "secured": self.secured,
                "status": self.status, "cost_usd_h": self.cost_usd_h, "binding": self.binding,
                "fuel_usd_h": self.fuel_usd_h, "no_load_usd_h": self.no_load_usd_h,
                "battery_usd_h": self.battery_usd_h,
                "nadir_hz": self.nadir_hz, "shed_mw": self.shed_mw, "bridge_mwh": self.bridge_mwh,
                "rounds": self.rounds, "why": self.why,
                "seconds": self.seconds}


def trips_of(book: CommitBook, case: Case, lineup: Lineup, level: Level) -> list[str]:
    """The contingencies a line-up is judged on at a level: its running units' trips (every one with
    trips = every_running; the listed ones otherwise) and the level's others, in sheet order."""
    every = str(book.settings.get("trips")) == "every_running"

    def judged(c) -> bool:
        if c.tripped is None:
            return c.id in level.contingencies
        return c.tripped in lineup and (every or c.id in level.contingencies)
    return [c.id for c in contingencies(case) if judged(c)]


def lineup_case(case: Case, book: CommitBook, lineup: Lineup, level: Level) -> Case:
    """The case of a line-up at a level (module docstring)."""
    out = case.copy()
    off = [g for g in case.generators.index if g not in lineup]
    out.tables["generators"] = case.generators.drop(index=off)
    if "agc" in case.tables and len(case.agc):
        agc = case.agc.drop(index=[g for g in off if g in case.agc.index])
        total = float(agc["alpha"].sum()) if len(agc) else 0.0
        agc["alpha"] = agc["alpha"] / total if total > 0 else 1.0 / max(len(agc), 1)
        out.tables["agc"] = agc
    keep = trips_of(book, case, lineup, level)
    out.tables["contingencies"] = case.contingencies.loc[keep] if keep else case.contingencies.iloc[0:0]
    out.tables["references"] = case.references.iloc[0:0]  # published costs are of the workbook's own line-up
    s = out.settings
    s["load_scale"] = float(s["load_scale"]) * level.load_scale
    if level.f_min is not None:
        s["f_min"] = level.f_min
    if level.rocof_max is not None:
        s["rocof_max"] = level.rocof_max
    if s.get("ref_gen") and s["ref_gen"] not in lineup:
        s["ref_gen"] = lineup[0]
    return out


def capacity_shortfall(case: Case, book: CommitBook, lineup: Lineup, level: Level, trips: bool = True) -> str | None:
    """Why the line-up cannot carry the level's load (None: it may): the running units' P_g_max below the
    load, fewer of them than the period's min_units or less P_g_max than the load plus its reserve_MW
    (the reserve rules), or (``trips``) after a considered trip below the load less the sheddable load (loads.shed_max)
    and the batteries' discharge (storage.P_dis_max: the battery as reserve for a set not started)."""
    gens = case.generators
    load = period_load_mw(case, level.load_scale)
    cap = float(gens.loc[list(lineup), "P_g_max"].sum())
    if cap < load:
        return f"the running units give {cap:.4g} MW, the load is {load:.4g} MW"
    if len(lineup) < level.min_units:
        return f"{len(lineup)} set(s) run, the period's min_units is {level.min_units}"
    if cap < load + level.reserve_mw - 1e-9:
        return (f"the running units give {cap:.4g} MW, the load of {load:.4g} MW and the period's reserve_MW = "
                f"{level.reserve_mw:g} need {load + level.reserve_mw:.4g} MW")
    if not trips:
        return None
    shed, dis = sheddable_mw(case) * level.load_scale, storage_dis_mw(case)
    cons = case.contingencies
    for cid in trips_of(book, case, lineup, level):
        g = str(cons.at[cid, "element"]) if cons.at[cid, "kind"] == "gen_trip" else None
        if g is not None and cap - float(gens.at[g, "P_g_max"]) + dis + shed < load:
            return (f"after the trip of {g} the units left give {cap - float(gens.at[g, 'P_g_max']):.4g} MW"
                    + (f", the batteries at most {dis:.4g} MW" if dis else "")
                    + f" and at most {shed:.4g} MW may be shed, the load is {load:.4g} MW")
    return None


def judge(case: Case, book: CommitBook, lineup: Lineup, level: Level, secured: bool = True,
          solver: str | None = None) -> Judgement:
    """A line-up's verdict and cost at a level (module docstring).  Nothing raises for a line-up that
    cannot run: its status says why."""
    from ...data.profiles import fast_times
    from ...opf.problem import loss_gap_tolerance_MW
    from ...opf.solve import solve_opf
    from ..metrics import storage_cost
    from ..paper.cases import case0
    from ..security.study import BASE_ID, secured_loop

    t0 = time.perf_counter()

    def done(status: str, **kw) -> Judgement:
        return Judgement(lineup, level, secured, status, seconds=time.perf_counter() - t0, **kw)

    short = capacity_shortfall(case, book, lineup, level, trips=secured)
    if short:
        return done("infeasible", why=short)
    x = lineup_case(case, book, lineup, level)
    hours = float(x.settings["T"]) / 3600.0
    no_load = float(case.generators.loc[list(lineup), "c"].sum())  # c per hour of each running set, in cost_usd
    if not secured:
        try:
            c0 = case0(x, solver=solver)
        except (SolveError, WorkbookError, SimulationError) as exc:
            return done("infeasible", why=_minimum_load_excess(case, lineup, level) or _first_line(exc))
        return done("secure", cost_usd_h=c0.cost_usd / hours, rounds=1, no_load_usd_h=no_load,
                    battery_usd_h=c0.storage_cost_usd / hours)
    try:
        loop = secured_loop(x, security_case(x), limits_of(x), solver=solver, priced=False)
        if loop.dispatch.report.loss_gap_MW > loss_gap_tolerance_MW(x):
            # losses used as a dump load: the penalty Case 0's repairs settle on (the security study always
            # passes Case 0's; the judge solves Case 0 only where its own LP needs it)
            penalty = solve_opf(x, solver=solver).report.loss_penalty
            loop = secured_loop(x, security_case(x), limits_of(x), solver=solver, priced=False, loss_penalty=penalty)
    except SolveError as exc:
        floor = _minimum_load_excess(case, lineup, level)
        if floor:
            return done("infeasible", why=floor)
        return done("insecure", why=f"no dispatch of this line-up holds the limits as hard rows (the security LP "
                                    f"ended {_termination(exc)})")
    except WorkbookError as exc:
        return done("infeasible", why=_first_line(exc))
    except SimulationError as exc:  # e.g. the network cannot carry the load the units left must send after a trip
        return done("insecure", why=f"the simulation of a scenario fails: {_first_line(exc)}")
    events = [o for o in loop.secured if o.scenario != BASE_ID]
    worst = min(events, key=lambda o: o.nadir_hz) if events else None
    kw = dict(binding=worst.scenario if worst else None, nadir_hz=worst.nadir_hz if worst else None,
              shed_mw=worst.shed_mw if worst else 0.0, rounds=loop.attempt + 1)
    if not loop.secure:
        bad = [o.scenario for o in loop.secured if not o.secure]
        return done("insecure", why="the simulation breaks a limit in " + ", ".join(bad), **kw)
    need, short = bridge_energy(x, events, float(book.settings.get("battery_bridge_h") or 0.0),
                                lambda mw: standby_start_h(case, book, lineup, level, mw))
    if short:
        return done("insecure", why=short, bridge_mwh=need, **kw)
    base = loop.secured[0]
    battery = storage_cost(x, base.sim.on_grid(fast_times(x))) / hours
    return done("secure", cost_usd_h=base.cost_usd / hours, bridge_mwh=need, no_load_usd_h=no_load,
                battery_usd_h=battery, **kw)


def standby_start_h(case: Case, book: CommitBook, lineup: Lineup, level: Level, short_mw: float) -> float | None:
    """The quickest start among the standby sets (the generators neither running nor unavailable at the
    level) that can take ``short_mw`` (P_g_max at least that): their least units.startup_time [h]; None
    where no such set exists.  A set's min_down after a stop is the schedule's rule, not read here."""
    times = [float(book.units.at[g, "startup_time"]) for g in book.units.index
             if g not in lineup and g not in level.unavailable
             and float(case.generators.at[g, "P_g_max"]) >= short_mw - 1e-9]
    return min(times) if times else None


def bridge_energy(case: Case, events, bridge_h: float,
                  standby_h: Callable[[float], float | None] = lambda _mw: 0.0) -> tuple[float, str | None]:
    """Storage as reserve: the largest energy [MWh] a battery must give, over the scenarios ``events``
    (Outcomes of the secured dispatch), to keep up what it delivers at the end of a scenario's horizon above
    its set-point at t0 (its share of a lost set's output) until the sets take it back, and why the line-up
    is insecure where a battery holds less above SoC_min at that instant (None: enough, or nothing asked).

    How long: ``bridge_h`` where the running sets left have the headroom (P_g_max - P_e at the horizon's end:
    at nominal frequency again they give their damping's share too) to take the batteries' share back by
    re-dispatch; else a standby set that can take the rest must start first: ``bridge_h`` plus
    ``standby_h(rest_MW)`` (:func:`standby_start_h`), and with no such set (None) the line-up is insecure
    (the batteries would carry the share to the period's end)."""
    B = case.storage
    if not len(B) or bridge_h <= 0:
        return 0.0, None
    S_base = float(case.settings["S_base"])
    G = case.generators
    worst = 0.0
    for o in events:
        sim = o.sim
        extra = {b: max(0.0, float(sim.P_b[-1, k] - sim.P_b_r[0, k])) * S_base for k, b in enumerate(sim.storage_ids)}
        total = sum(extra.values())
        if total <= 1e-9:
            continue
        online = sim.online[-1] if sim.online is not None else np.ones(len(sim.gen_ids))
        room = sum(max(0.0, float(G.at[g, "P_g_max"]) - float(sim.P_e[-1, i]) * S_base)
                   for i, g in enumerate(sim.gen_ids) if online[i] > 0.5)
        hours, until = bridge_h, f"battery_bridge_h = {bridge_h:g} h (the sets left take it back)"
        if room < total - 1e-6:
            start_h = standby_h(total - room)
            if start_h is None:
                return worst, (f"after {o.scenario} the batteries give {total:.3g} MW above their set-points and the "
                               f"running sets left have {room:.3g} MW of headroom for it, and no standby set that "
                               f"can take the other {total - room:.3g} MW can start (the others are unavailable or "
                               "smaller): the batteries would carry it to the period's end")
            hours = bridge_h + start_h
            until = (f"battery_bridge_h + the quickest standby start = {bridge_h:g} + {start_h:g} h (the sets left "
                     f"have {room:.3g} MW of headroom for {total:.3g} MW)")
        for k, b in enumerate(sim.storage_ids):
            need = extra[b] * hours / float(B.at[b, "eta_dis"])
            held = max(0.0, float(sim.SoC[-1, k]) - float(B.at[b, "SoC_min"])) * float(B.at[b, "E_max"])
            worst = max(worst, need)
            if need > held + 1e-9:
                return worst, (f"after {o.scenario} battery {b} gives {extra[b]:.3g} MW above its set-point: keeping "
                               f"it up for {until} takes {need:.3g} MWh, it holds {held:.3g} MWh above SoC_min")
    return worst, None


def _minimum_load_excess(case: Case, lineup: Lineup, level: Level) -> str | None:
    """Why an LP of the line-up had no solution where its units' minimum stable loads exceed the load."""
    floor = float(case.generators.loc[list(lineup), "P_g_min"].sum())
    load = period_load_mw(case, level.load_scale)
    if floor > load:
        return f"the running units' minimum stable loads (P_g_min) add up to {floor:.4g} MW, the load is {load:.4g} MW"
    return None


def _termination(exc: SolveError) -> str:
    """The solver's termination in a SolveError's message ("ended with termination 'infeasible'")."""
    import re

    found = re.search(r"termination '([^']+)'", str(exc))
    return f"'{found.group(1)}'" if found else "without a solution"


def _first_line(exc: Exception) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:300] if text else type(exc).__name__
