"""Frequency security inside the dynamics-aware OPF (beyond the paper; docs/model.md, "Frequency
security").

A set K of contingency scenarios besides the base trajectory.  Scenario c (a considered row of the
``contingencies`` sheet, event at step k_c) has its own copy of the fast-grid network and dynamics
from k_c on: an instance of the one model (:mod:`mgdispatch.opf.model`, ``initial_state="linked"``)
over the steps k_c .. |T^D| - 1, with the scenario's loads (a load step or pulse), without a tripped
generator, and with the load shedding of Eq. (S1).  Its first step continues the base trajectory:

* (K1) :func:`add_event_transition`: Eqs. (21b)-(21d) from the base's state at k_c - 1 to the
  scenario's at k_c (backward Euler, as the model's own rows), and the constant EMF dE of every
  machine left equal to the base's; a battery's lag (B2) and state of charge (B3) likewise;
* (K2) :func:`add_setpoint_links`: the scenario's set-points (the generators' and the batteries')
  equal the base's in every interval of T^S (preventive security), except the intervals that start at or after t_c + detection_delay
  where a delay is given (corrective: the scenario's own set-points);
* (F1)-(F3) :func:`add_frequency_limits`: the nadir, RoCoF and quasi-steady limits of the system
  sheet as bounds on the frequency variables of the base and of every scenario, each softened by one
  violation variable per scenario and limit, priced at ``security_penalty``: an insecure plant gets a
  dispatch, its shedding and a verdict, not "infeasible";
* the objective (21a) of the base, plus per scenario its shed energy at the value of lost load and
  SCENARIO_WEIGHT times its own (21a) (a tie-breaker: it makes the corrective set-points well defined
  and moves the base optimum by less than that weight), its loss term at SCENARIO_LOSS_WEIGHT (what
  keeps the scenario's loss relaxation exact).

With K empty and no limit given the LP is the base instance alone: Case 0's LP, the same optimum.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from typing import Mapping

import pyomo.environ as pyo

from ..data.case import Case
from ..data.profiles import contingency_loads, contingency_scales, event_times, fast_times, given
from ..data.size import check_security_size, fast_grid_share, system_place
from ..errors import Issue, WorkbookError
from ..stages import Stages
from .backends import preferred_formulation
from .model import (CONTINUOUS_AT_EVENTS, ModelOptions, angle_row, build_model, governor_row, soc_row, storage_lag_row,
                    swing_row)
from .params import chords, dc_flow_bound, line_admittance, loss_segments, voltage_loss_domain
from .problem import (DOMAIN_WARN, NO_REPAIRS, Attempt, LossSettings, Problem, Solution, instantiate, solve)
from .results import Results, extract

#: The id of the base trajectory among the scenarios (a contingency id is a workbook key, never this).
BASE_ID = "base"

#: The solver of the security LP with its limits priced (soft): its interior point with crossover
#: solves it where Clarabel's stalls on the spread of the objective's coefficients or returns a
#: point far from the optimum (measured on the shipboard workbook, docs/decisions.md).
SOFT_SOLVER = "highs"

log = logging.getLogger(__name__)

#: Clarabel's iteration limit on the security LP (its default, 200, stops it short: the shipboard
#: list doubled to 8 contingencies took 370 iterations, about 31 s; docs/performance.md).
CLARABEL_MAX_ITER = 1000

#: Weight of each scenario's own objective (21a) in the security LP's objective (module docstring).
SCENARIO_WEIGHT = 1e-4
#: Weight of each scenario's loss term (loss_penalty dt sum P_loss, of its (21a)) instead: at
#: SCENARIO_WEIGHT the interior point leaves the scenarios' loss relaxation inexact, 8-12 kW above the
#: loss of the angles on the ship's worst line, a phantom load that moved the pulse's LP RoCoF by 18 %;
#: at 1e-2 the gap is below 0.04 kW and the secured dispatch stays (simulated nadirs within 0.3 mHz),
#: at 1 it moves (the base nadir by 8 mHz: the scenarios' wide loss domains then price their flows).
#: Measured on the bundled list, docs/decisions.md ("The scenarios' loss relaxation").
SCENARIO_LOSS_WEIGHT = 1e-2

#: A scenario's loss domain holds this many times the largest DC flow of any dispatch (_scenario_domains):
#: room for the losses and the reactive flows the DC model leaves out.
DOMAIN_MARGIN = 1.5

#: The generator-indexed entries of the model data (filtered when a scenario trips a generator).
GEN_PARAMS = ("bus", "P_g_min", "P_g_max", "Q_g_min", "Q_g_max", "X_g", "M", "D", "tau", "inv_R", "a", "b", "c",
              "C_min", "P_seg", "beta")


@dataclass(frozen=True)
class Contingency:
    """A considered row of the contingencies sheet, placed on the fast grid."""

    id: str
    kind: str  # gen_trip, load_step, load_pulse
    element: str
    t: float
    k: int  # the event's fast step
    corrective_from: int | None  # first interval of T^S with the scenario's own set-points, or None
    row: dict = field(repr=False, default_factory=dict)

    @property
    def tripped(self) -> str | None:
        return self.element if self.kind == "gen_trip" else None


def contingencies(case: Case) -> list[Contingency]:
    """The considered contingencies of the workbook, in sheet order."""
    s = case.settings
    dt, dt_S = float(s["dt_D"]), float(s["dt_S"])
    out = []
    for cid, row in case.contingencies.iterrows():
        if str(row["considered"]).strip().lower() != "yes":
            continue
        t = float(row["t"])
        corrective = None
        if given(row.get("detection_delay")):
            corrective = math.ceil((t + float(row["detection_delay"])) / dt_S - 1e-9)
            corrective = corrective if corrective < case.n_slow else None
        out.append(Contingency(str(cid), str(row["kind"]), str(row["element"]), t, int(round(t / dt)), corrective,
                               dict(row)))
    return out


@dataclass(frozen=True)
class Limits:
    """The frequency-security limits of the system sheet (None = not enforced)."""

    f_nom: float
    f_min: float | None
    rocof_max: float | None  # Hz/s over rocof_window
    rocof_window: float
    qss_band_mhz: float | None
    qss_time: float | None
    penalty: float  # $ per Hz (per Hz/s for RoCoF) of the largest violation
    ufls_delay: float

    def window_steps(self, dt: float) -> int:
        return int(round(self.rocof_window / dt))


def limits_of(case: Case) -> Limits:
    s = case.settings

    def opt(name):
        v = s.get(name)
        return float(v) if given(v) else None

    band, qss_t = opt("qss_band"), opt("qss_time")
    return Limits(float(s["f_nom"]), opt("f_min"), opt("rocof_max"), float(s["rocof_window"]),
                  band if qss_t is not None else None, qss_t if band is not None else None,
                  float(s["security_penalty"]), float(s["ufls_delay"]))


#: What ``security_lp = fine`` changes against Case 0's settings (security_case): the exact step of the
#: fast dynamics on the reduced fast grid, at 1 / FINE_STEP_DIVISOR of dt_D.  Halving keeps every instant
#: that lies on Case 0's grid (events, rocof_window, ufls_delay, dt_S) on the security LP's.  Measured on
#: the bundled ship (docs/decisions.md): LP nadir minus simulated -0.3..+4.3 mHz, RoCoF -4.3..+1.1 %, 0.2x
#: the rows of the paper's grid at dt_D.
FINE_STEP_DIVISOR = 2
FINE_SETTINGS = {"discretization": "exact", "fast_grid": "reduced"}


def security_case(case: Case) -> Case:
    """The case the security LP is built on and its scenarios are judged on (system.security_lp):
    ``fine`` = the case with dt_D / FINE_STEP_DIVISOR and FINE_SETTINGS; ``case0`` = the case itself.
    Cases 0-2 (and the baselines they give the study) keep the workbook's settings."""
    if str(case.settings.get("security_lp", "fine")) != "fine":
        return case
    out = case.copy()
    out.settings.update(FINE_SETTINGS, dt_D=float(case.settings["dt_D"]) / FINE_STEP_DIVISOR)
    return out


def base_event_time(case: Case) -> float:
    """When the base scenario's own event is: the first of the events sheet (0 without events); its
    limits hold, and it is judged, from there on (add_frequency_limits, studies.security.study, the report)."""
    return (event_times(case) or [0.0])[0]


def sheddable_loads(case: Case) -> list[str]:
    """The loads with shed_max > 0 (loads sheet): the set L_shed of every scenario."""
    return [l for l, v in case.loads["shed_max"].items() if given(v) and float(v) > 0]


def sheddable_mw(case: Case) -> float:
    """The most load [MW] a scenario may shed at the base load: sum of shed_max x P_d over L_shed, times
    system.load_scale."""
    L = case.loads
    return sum(float(L.at[l, "shed_max"]) * max(float(L.at[l, "P_d"]), 0.0)
               for l in sheddable_loads(case)) * float(case.settings["load_scale"])


def storage_dis_mw(case: Case) -> float:
    """The most the batteries inject [MW] after an event: sum of P_dis_max over those holding energy above
    SoC_min at t0 (one at SoC_min gives nothing)."""
    B = case.storage
    return float(sum(float(B.at[b, "P_dis_max"]) for b in B.index
                     if float(B.at[b, "SoC_0"]) > float(B.at[b, "SoC_min"])))


def reactive_share(case: Case, load: str) -> float:
    """Q^d / P^d of a load: what its reactive load falls by per unit of active load shed (Eq. (S1),
    and the simulator's replay of it); 0 for a load with P^d = 0."""
    P = float(case.loads.at[load, "P_d"])
    return float(case.loads.at[load, "Q_d"]) / P if P else 0.0


def scenario_data(case: Case, base: dict, c: Contingency) -> dict:
    """The model data of scenario c from the base case's (:func:`params.to_pyomo_data`): the steps
    k_c .. |T^D| - 1 and the intervals of T^S they fall in (the base's own numbers, so a step is the
    same step in both), the scenario's loads, the generators without a tripped one, the sheddable
    loads of Eq. (S1) acting from the event plus ufls_delay, and loss domains (13) sized from the
    flows any dispatch of the machines left can make (_scenario_domains)."""
    s = case.settings
    S_base, dt = float(s["S_base"]), float(s["dt_D"])
    d = {name: dict(v) for name, v in base[None].items()}
    own = [k for k in base[None]["TD"][None] if k >= c.k]
    first_interval = base[None]["ts_of"][c.k]
    d["TD"] = {None: own}
    d["TS"] = {None: [n for n in base[None]["TS"][None] if n >= first_interval]}
    for name in ("t", "ts_of"):
        d[name] = {k: v for k, v in d[name].items() if k >= c.k}
    P, Q = contingency_loads(case, c.row, fast_times(case)[c.k:])
    buses = list(case.buses.index)
    _scenario_domains(case, d, P, c)
    for name, table in (("P_d", P), ("Q_d", Q)):
        arr = table[buses].to_numpy(dtype=float) / S_base
        d[name] = {(i, c.k + j): float(arr[j, n]) for j in range(len(own)) for n, i in enumerate(buses)}
    if c.tripped is not None:
        gens = [g for g in d["G"][None] if g != c.tripped]
        d["G"] = {None: gens}
        for name in GEN_PARAMS:
            d[name] = {key: v for key, v in d[name].items() if (key[0] if isinstance(key, tuple) else key) != c.tripped}
        d["ref_gen"] = {None: gens[0]}  # no reference row in a linked scenario; the Param must name a machine
    shed_from = c.k + int(round(float(s["ufls_delay"]) / dt))
    # shedding that would act after the horizon is no decision: no sheddable load at all then
    shed = sheddable_loads(case) if shed_from < case.n_fast else []
    loads = case.loads
    scale = float(s["load_scale"])
    # at most shed_max of the load present from shed_from on (an event or the contingency may lower it)
    present = contingency_scales(case, c.row, fast_times(case)[shed_from:])[0].min() if shed else {}
    d["L_shed"] = {None: shed}
    d["shed_bus"] = {l: loads.at[l, "bus"] for l in shed}
    d["P_shed_max"] = {l: float(loads.at[l, "shed_max"]) * max(float(loads.at[l, "P_d"]) * float(present[l]), 0.0)
                       * scale / S_base for l in shed}
    d["shed_q"] = {l: reactive_share(case, l) for l in shed}
    d["voll"] = {l: float(loads.at[l, "voll"]) * S_base / 3600.0 for l in shed}  # $/MWh -> $/(pu s)
    d["shed_from"] = {None: shed_from}
    return {None: d}


def _scenario_domains(case: Case, d: dict, P, c: Contingency) -> None:
    """Eqs. (9), (13) of scenario c: theta_bar_ij = max(the base's, DOMAIN_MARGIN x the largest DC
    flow any dispatch of the machines left can make at the scenario's peak load / |b_ij|
    (params.dc_flow_bound)), its segments and chords (params.loss_segments), into ``d``; with
    Eq. (8V), u_bar_ij the largest voltage difference the limits (7) allow.
    After an event the flows are the governors' and the rotors', not an economic dispatch's, so the
    base case's sizing (a DC estimate, resized from the solution) does not hold them; a cap that binds
    would be a hidden flow limit that the base case pays for."""
    if not len(case.lines) or case.settings.get("theta_bar") is not None:
        return
    bound = dc_flow_bound(case, P, c.tripped)
    at_least = {}
    for e, row in case.lines.iterrows():
        _, b = line_admittance(float(row["r"]), float(row["x"]))
        at_least[e] = max(d["theta_bar"][e], DOMAIN_MARGIN * bound[e] / abs(b))
    segs = loss_segments(case, at_least)
    if d["E_dV"][None]:  # (8V): the whole |dV_i' - dV_j| the voltage limits allow (no hidden cap either)
        u_bar = voltage_loss_domain(case, {e: math.inf for e in d["E_dV"][None]})
        for e in d["E_dV"][None]:
            ch = chords(d["g_ij"][e], u_bar[e], len(d["S"][None]))
            d["u_bar"][e] = u_bar[e]
            for n, sidx in enumerate(d["S"][None]):
                d["alpha_V"][e, sidx] = ch["slopes"][n]
                d["loss_V_icpt"][e, sidx] = ch["intercepts"][n]
    for e in case.lines.index:
        d["theta_bar"][e] = segs[e]["theta_bar"]
        for n, sidx in enumerate(d["S"][None]):
            d["seg_width"][e, sidx] = segs[e]["widths"][n]
            d["alpha"][e, sidx] = segs[e]["slopes"][n]
            d["loss_icpt"][e, sidx] = segs[e]["intercepts"][n]


def add_event_transition(top, blocks: list, cons: list[Contingency], discretization: str = "implicit") -> None:
    """(K1): Eqs. (21b)-(21d) across the event step, backward Euler as the model's own rows: from the
    base's state at k_c - 1 to the scenario's at k_c, with the set-point of the base's interval of
    k_c - 1; and dE of every machine left equal to the base's (the EMF is constant, Eq. (16)).

    With the trapezoidal rule and the exact step (CONTINUOUS_AT_EVENTS) the event happens at t_c itself: the states (delta, dw, P_m and the
    batteries' P_b, SoC) are continuous there, so the scenario's state at k_c is the base's at k_c
    (the base's rows carry it across [t_c - dt, t_c] with the loads before the event), and only the
    algebraic P^e jumps."""
    base = top.base
    idx = [(n, g) for n, b in enumerate(blocks) for g in b.G]
    if discretization in CONTINUOUS_AT_EVENTS:
        def same(name):
            return lambda top, n, g: getattr(blocks[n], name)[g, cons[n].k] == getattr(base, name)[g, cons[n].k]
        top.eq_event_angle = pyo.Constraint(idx, rule=same("delta"), doc="(K1) Eq. (21b): the angle is continuous")
        top.eq_event_swing = pyo.Constraint(idx, rule=same("dw"), doc="(K1) Eq. (21c): the speed is continuous")
        top.eq_event_governor = pyo.Constraint(idx, rule=same("P_m"), doc="(K1) Eq. (21d): P_m is continuous")
        top.eq_event_dE = pyo.Constraint(idx, rule=lambda top, n, g: blocks[n].dE[g] == base.dE[g],
                                         doc="(K1) the constant EMF of each machine left is the base's")
        bidx = [(n, j) for n, b in enumerate(blocks) for j in b.B]
        top.eq_event_storage_lag = pyo.Constraint(bidx, rule=same("P_b"), doc="(K1) Eq. (B2): P_b is continuous")
        top.eq_event_soc = pyo.Constraint(bidx, rule=same("SoC"), doc="(K1) Eq. (B3): the charge is continuous")
        return

    # the model's own rows (model.angle_row, swing_row, governor_row), the implicit discretization
    # the base is built with: the right-hand sides read the scenario's state at k_c
    def angle(top, n, g):
        b, k = blocks[n], cons[n].k
        return angle_row(base, b.delta[g, k], base.delta[g, k - 1], b.dw[g, k])

    def swing(top, n, g):
        b, k = blocks[n], cons[n].k
        return swing_row(base, g, b.dw[g, k], base.dw[g, k - 1], b.P_m[g, k], b.dw[g, k], b.P_e[g, k])

    def governor(top, n, g):
        b, k = blocks[n], cons[n].k
        return governor_row(base, g, b.P_m[g, k], base.P_m[g, k - 1], base.P_r[g, base.ts_of[k - 1]], b.P_m[g, k],
                            b.dw[g, k])

    top.eq_event_angle = pyo.Constraint(idx, rule=angle, doc="(K1) Eq. (21b) across the event step")
    top.eq_event_swing = pyo.Constraint(idx, rule=swing, doc="(K1) Eq. (21c) across the event step")
    top.eq_event_governor = pyo.Constraint(idx, rule=governor, doc="(K1) Eq. (21d) across the event step")
    top.eq_event_dE = pyo.Constraint(idx, rule=lambda top, n, g: blocks[n].dE[g] == base.dE[g],
                                     doc="(K1) the constant EMF of each machine left is the base's")
    bidx = [(n, j) for n, b in enumerate(blocks) for j in b.B]

    def lag(top, n, j):  # Eq. (B2): the battery's lag, from the base's state at k_c - 1
        b, k = blocks[n], cons[n].k
        return storage_lag_row(base, j, b.P_b[j, k], base.P_b[j, k - 1], base.P_b_r[j, base.ts_of[k - 1]], b.P_b[j, k],
                               b.dw_coi[k], b.dw_coi[k], base.dw_coi[k - 1])

    def soc(top, n, j):  # Eq. (B3)
        b, k = blocks[n], cons[n].k
        return soc_row(base, j, b.SoC[j, k], base.SoC[j, k - 1], b.P_dis[j, k], b.P_ch[j, k])

    top.eq_event_storage_lag = pyo.Constraint(bidx, rule=lag, doc="(K1) Eq. (B2) across the event step")
    top.eq_event_soc = pyo.Constraint(bidx, rule=soc, doc="(K1) Eq. (B3) across the event step")


def add_setpoint_links(top, blocks: list, cons: list[Contingency]) -> None:
    """(K2): the scenario's set-points are the base's in every interval (preventive), except from the
    interval corrective_from on where a detection delay is given (the scenario's own)."""
    idx = [(n, g, s) for n, b in enumerate(blocks) for g in b.G for s in b.TS
           if cons[n].corrective_from is None or s < cons[n].corrective_from]
    top.eq_setpoint_link = pyo.Constraint(
        idx, rule=lambda top, n, g, s: blocks[n].P_r[g, s] == top.base.P_r[g, s],
        doc="(K2) set-points shared with the base case up to the detection of the event")
    bidx = [(n, j, s) for n, b in enumerate(blocks) for j in b.B for s in b.TS
            if cons[n].corrective_from is None or s < cons[n].corrective_from]
    top.eq_storage_setpoint_link = pyo.Constraint(
        bidx, rule=lambda top, n, j, s: blocks[n].P_b_r[j, s] == top.base.P_b_r[j, s],
        doc="(K2) battery set-points shared with the base case up to the detection of the event")


def add_frequency_limits(top, blocks: list, cons: list[Contingency], limits: Limits, case: Case,
                         soft: bool = True, nadir_margin: dict[int, float] | None = None,
                         rocof_margin: dict[int, float] | None = None, qss_margin: dict[int, float] | None = None) -> None:
    """(F1)-(F3) on the base (position 0) and every scenario (1..|K|), each softened by one violation
    variable per scenario, in pu of frequency (of frequency per window for RoCoF):

    (F1) dw_g,t >= f_min / f_nom - 1 - v^f_p / f_nom          for every step of p,
    (F2) |dw_g,t - dw_g,t-W| <= (rocof_max + v^r_p) W / f_nom   for windows ending at or after p's event,
    (F3) |dw_g,t| <= (qss_band + v^q_p) / f_nom               from t_p + qss_time on,

    for the machines online in p (a tripped one leaves at its event).  A scenario's dw before its
    event is the base's.  The violation variables are in Hz (Hz/s for RoCoF), the unit they are
    priced in: stated in pu of frequency their price would be f_nom times larger, and the interior
    point stalls on the spread of the objective's coefficients (measured with Clarabel).  With
    ``soft=False`` the violations are fixed at 0: the limits are hard rows (solve_security's first
    attempt).  ``nadir_margin`` raises (F1)'s f_min of single positions by that many Hz, ``rocof_margin``
    lowers (F2)'s rocof_max by that many Hz/s and ``qss_margin`` narrows (F3)'s band by that many mHz
    (never below 0): the study's cuts where the simulation finds the LP's trajectory optimistic
    (studies.security.study)."""
    base = top.base
    dt = float(base.dt_D.value)
    positions = list(range(len(blocks) + 1))
    first_event = base_event_time(case)

    def dw(p, g, k):
        if p == 0 or k < cons[p - 1].k:
            return base.dw[g, k]
        return blocks[p - 1].dw[g, k]

    def gens(p):
        return list(base.G) if p == 0 else list(blocks[p - 1].G)

    def start(p):  # the first step of p's own trajectory, and its event time
        return (1, first_event) if p == 0 else (cons[p - 1].k, cons[p - 1].t)

    steps = list(base.TD)
    f_nom = limits.f_nom
    bounds = (0.0, None) if soft else (0.0, 0.0)
    if limits.f_min is not None:
        margin = nadir_margin or {}
        dw_min = {p: (limits.f_min + margin.get(p, 0.0)) / f_nom - 1.0 for p in positions}
        top.v_nadir = pyo.Var(positions, bounds=bounds, doc="(F1) largest nadir violation [Hz]")
        idx = [(p, g, k) for p in positions for g in gens(p) for k in steps if k >= start(p)[0]]
        top.ineq_nadir = pyo.Constraint(idx, rule=lambda top, p, g, k: dw(p, g, k) + top.v_nadir[p] / f_nom >= dw_min[p],
                                        doc="(F1) frequency at or above f_min (plus the position's margin)")
        if hasattr(base, "dw_mid"):  # the exact step: also in the middle of every step (Eq. (X2))
            def mid(p, g, k):
                return (base if p == 0 or k < cons[p - 1].k else blocks[p - 1]).dw_mid[g, k]

            # the base from its first step; a scenario from its event step (the step before is the base's)
            idx = [(p, g, k) for p in positions for g in gens(p) for k in steps[:-1]
                   if k >= (start(p)[0] - 1 if p == 0 else start(p)[0])]
            top.ineq_nadir_mid = pyo.Constraint(
                idx, rule=lambda top, p, g, k: mid(p, g, k) + top.v_nadir[p] / f_nom >= dw_min[p],
                doc="(F1) frequency at or above f_min in the middle of each step too (Eq. (X2), the exact step)")
    if limits.rocof_max is not None:
        w = limits.window_steps(dt)
        r_margin = rocof_margin or {}
        cap = {p: max(limits.rocof_max - r_margin.get(p, 0.0), 0.0) * limits.rocof_window / f_nom for p in positions}
        top.v_rocof = pyo.Var(positions, bounds=bounds, doc="(F2) largest RoCoF violation [Hz/s]")
        per = limits.rocof_window / f_nom  # Hz/s -> pu of frequency over the window
        idx = [(p, g, k) for p in positions for g in gens(p) for k in steps if k >= max(w, start(p)[0])]
        top.ineq_rocof_up = pyo.Constraint(
            idx, rule=lambda top, p, g, k: dw(p, g, k) - dw(p, g, k - w) - per * top.v_rocof[p] <= cap[p],
            doc="(F2) rise of frequency over the window at most rocof_max x window")
        top.ineq_rocof_down = pyo.Constraint(
            idx, rule=lambda top, p, g, k: dw(p, g, k) - dw(p, g, k - w) + per * top.v_rocof[p] >= -cap[p],
            doc="(F2) fall of frequency over the window at most rocof_max x window")
    if limits.qss_band_mhz is not None:
        q_margin = qss_margin or {}
        band = {p: max(limits.qss_band_mhz - q_margin.get(p, 0.0), 0.0) * 1e-3 / f_nom for p in positions}
        top.v_qss = pyo.Var(positions, bounds=bounds, doc="(F3) largest quasi-steady violation [Hz]")
        times = {k: float(base.t[k]) for k in steps}
        idx = [(p, g, k) for p in positions for g in gens(p) for k in steps
               if k >= start(p)[0] and times[k] >= start(p)[1] + limits.qss_time - 1e-9]
        top.ineq_qss_up = pyo.Constraint(idx, rule=lambda top, p, g, k: dw(p, g, k) - top.v_qss[p] / f_nom <= band[p],
                                         doc="(F3) frequency inside the quasi-steady band (above)")
        top.ineq_qss_down = pyo.Constraint(idx, rule=lambda top, p, g, k: dw(p, g, k) + top.v_qss[p] / f_nom >= -band[p],
                                           doc="(F3) frequency inside the quasi-steady band (below)")


def violation_cost(top, limits: Limits):
    """security_penalty x the largest violation of each limit in each scenario, in $ (per Hz, per Hz/s)."""
    terms = []
    for name in ("v_nadir", "v_qss", "v_rocof"):
        v = getattr(top, name, None)
        if v is not None:
            terms.append(limits.penalty * sum(v[p] for p in v))
    return sum(terms)


@dataclass(frozen=True)
class Scenarios:
    """The contingency scenarios as an extension of the one pipeline (mgdispatch.opf.problem): the
    base instance (Case 0's LP) as block ``base``, scenario c as block ``scenario_<n>`` (n its
    position in ``contingencies``), the rows (K1), (K2), (F1)-(F3) and the objective (module
    docstring); ``nadir_margin`` (position -> Hz, 0 the base) raises f_min there, ``rocof_margin``
    (Hz/s) lowers rocof_max and ``qss_margin`` (mHz) narrows the quasi-steady band (add_frequency_limits)."""

    contingencies: tuple[Contingency, ...]
    nadir_margin: Mapping[int, float] | None = None
    rocof_margin: Mapping[int, float] | None = None
    qss_margin: Mapping[int, float] | None = None
    kind: str = "security-constrained"

    @staticmethod
    def fast_grid_source(case: Case) -> tuple[str | None, str | None]:
        """Where the LP's dt_D comes from (None: the workbook's dt_D itself) and one more way to shorten its
        solve (None: no other), for mgdispatch.opf.problem.slow_case0: ``security_lp = fine`` solves on
        dt_D / FINE_STEP_DIVISOR, ``case0`` on the workbook's dt_D.  ``case`` is the LP's own case, as
        :func:`security_case` made it (every caller builds the LP on that): its dt_D is already divided."""
        if str(case.settings.get("security_lp", "fine")) != "fine":
            return None, None
        at = lambda k: system_place(k, case.locator.cell("system", k, "value"))  # noqa: E731
        dt = float(case.settings["dt_D"]) * FINE_STEP_DIVISOR
        return (f"{at('dt_D')}'s {dt:g} s / {FINE_STEP_DIVISOR}: security_lp = fine, {at('security_lp')}",
                f"or set security_lp = case0 ({at('security_lp')}): the workbook's dt_D, 1/{FINE_STEP_DIVISOR} of "
                "the fast steps")

    def work_share(self, steps: int) -> float:
        """The LP's fast-grid work as a multiple of Case 0's (mgdispatch.opf.problem.slow_case0): each scenario
        repeats the fast grid from its event's step on (data.size.fast_grid_share, as check_security_size)."""
        return fast_grid_share(steps, [c.k for c in self.contingencies])

    def build(self, problem: Problem, base, data: dict, soft: bool):
        case, cons = problem.case, list(self.contingencies)
        limits = limits_of(case)
        top = pyo.ConcreteModel(name="security-constrained dynamics-aware OPF")
        top.base = base
        linked = build_model(replace(problem.options, initial_state="linked", electrical_limits=False))
        for n, c in enumerate(cons):
            b = instantiate(linked, problem.reduced(scenario_data(case, data, c)))
            top.add_component(f"scenario_{n}", b)
            b.objective.deactivate()
        blocks = self.blocks(top)
        top.base.objective.deactivate()
        add_event_transition(top, blocks, cons, problem.options.discretization)
        add_setpoint_links(top, blocks, cons)
        add_frequency_limits(top, blocks, cons, limits, case, soft, dict(self.nadir_margin or {}),
                             dict(self.rocof_margin or {}), dict(self.qss_margin or {}))
        top.objective = pyo.Objective(
            expr=top.base.operation + sum(b.shed_cost + SCENARIO_WEIGHT * b.operation
                                          + (SCENARIO_LOSS_WEIGHT - SCENARIO_WEIGHT) * b.loss_term for b in blocks)
            + (violation_cost(top, limits) if soft else 0.0), sense=pyo.minimize,
            doc="Eq. (21a) of the base, the scenarios' shed energy and tie-breaker, the limits' violations")
        return top

    def blocks(self, top) -> list:
        return [getattr(top, f"scenario_{n}") for n in range(len(self.contingencies))]

    def base(self, top):
        return top.base

    def read(self, top, case: Case) -> "ScenarioResults":
        cons = list(self.contingencies)
        blocks = self.blocks(top)
        S_base = float(case.settings["S_base"])
        # below 1e-7 (pu of shed power, Hz of violation) a value is the solver's tolerance, not a decision
        shed = [{l: _clean(b.P_shed[l].value) * S_base for l in b.L_shed} for b in blocks]
        viol = []
        for p in range(len(cons) + 1):
            v = {}
            for name, key, per in (("v_nadir", "nadir_hz", 1.0), ("v_qss", "qss_mhz", 1e3),
                                   ("v_rocof", "rocof_hz_s", 1.0)):
                comp = getattr(top, name, None)
                if comp is not None:
                    v[key] = _clean(comp[p].value) * per
            viol.append(v)
        return ScenarioResults([extract(b, case) for b in blocks], cons, limits_of(case), shed, viol)

    def warnings(self, readings: "ScenarioResults") -> list[str]:
        out = []
        for c, r in zip(readings.contingencies, readings.scenarios):
            used = r.summary.loss_domain_max_used or 0.0
            if used >= DOMAIN_WARN:
                out.append(f"contingency {c.id}: a line's loss-linearization domain binds in the scenario "
                           f"(used {used:.3f}); its losses are understated there")
        return out


@dataclass
class ScenarioResults:
    """What the security LP adds to its base trajectory's results: each scenario's own steps (k_c on),
    the contingencies and limits, the shed load and the limits' violations per scenario."""

    scenarios: list[Results]
    contingencies: list[Contingency]
    limits: Limits
    shed_MW: list[dict[str, float]]  # per scenario: load -> MW shed
    violations: list[dict[str, float]]  # per position (0 = base): nadir_hz, rocof_hz_s, qss_mhz


def _clean(v, tol: float = 1e-7) -> float:
    """A non-negative variable's value with the solver's tolerance around 0 removed (pu, Hz)."""
    v = float(v or 0.0)
    return 0.0 if v < tol else v


def check_coverable(case: Case, cons: list[Contingency]) -> None:
    """A WorkbookError naming the contingency's cell where the machines left after a trip and the batteries
    cannot carry the scenario's load even with every sheddable load shed (the LP would be infeasible: the nodal
    balances (14) hold whatever the frequency limits are)."""
    shed, dis = sheddable_mw(case), storage_dis_mw(case)
    batteries = f", the batteries give at most {dis:.4g} MW (storage.P_dis_max)" if dis else ""
    problems = []
    for c in cons:
        gens = case.generators.drop(index=[c.tripped]) if c.tripped else case.generators
        P, _ = contingency_loads(case, c.row, fast_times(case)[c.k:])
        peak = float(P.sum(axis=1).max())
        cap = float(gens["P_g_max"].sum())
        if peak > cap + shed + dis:
            what = f"after the trip of generator {c.tripped}" if c.tripped else "after the event"
            problems.append(Issue("contingencies", case.locator.cell("contingencies", c.id, "element"),
                                  f"contingency {c.id}: {what} the generators left can give {cap:.4g} MW{batteries}, "
                                  f"the load reaches {peak:.4g} MW and at most {shed:.4g} MW may be shed "
                                  "(loads.shed_max): no operation covers it; allow more shedding or leave the row out "
                                  "(considered = no)"))
    if problems:
        raise WorkbookError(problems, path=case.source)


def security_problem(case: Case, solver: str | None = None, method: str | None = None,
                     formulation: str | None = None, loss_penalty: float | None = None,
                     theta_bar_at_least: dict | None = None, native: dict | None = None,
                     nadir_margin: dict[int, float] | None = None, rocof_margin: dict[int, float] | None = None,
                     qss_margin: dict[int, float] | None = None, priced: bool = True) -> Problem:
    """The security-constrained LP of the case's considered contingencies and limits as a Problem:
    first the limits as hard rows with the case's solver; where that fails (limits no dispatch and no
    shedding meets, or a stalled interior point) the limits priced (soft) with SOFT_SOLVER, unless
    ``priced`` is False (the unit commitment: a line-up whose limits cannot hold is not one to price).
    ``loss_penalty`` and ``theta_bar_at_least`` are those Case 0's solve settled on (the study passes
    them): no repair of its own."""
    from .problem import workbook_options

    s = case.settings
    solver = solver or s["solver"]
    cons = contingencies(case)
    opts = {**workbook_options(case, solver), **(native or {})}
    if str(solver).lower() == "clarabel":  # converges, slowly, where the default limit stops it
        opts.setdefault("max_iter", CLARABEL_MAX_ITER)
    # the workbook's solver_options are for its own solver: not passed on to the fallback
    attempts = (Attempt(solver, method or s["solver_method"], opts,
                        formulation=formulation or preferred_formulation(solver)),
                Attempt(SOFT_SOLVER, "ipm", {"run_crossover": "on"}, soft=True,
                        formulation=formulation or preferred_formulation(SOFT_SOLVER),
                        after_failure="with the limits as hard rows {solver} ended '{termination}': solved again "
                                      f"with the limits priced at security_penalty ({SOFT_SOLVER}, interior point "
                                      "with crossover)"))
    attempts = attempts if priced else attempts[:1]
    return Problem(case, ModelOptions(formulation=formulation or preferred_formulation(solver),
                                      fast_grid=s["fast_grid"], discretization=s["discretization"]),
                   extension=Scenarios(tuple(cons), nadir_margin, rocof_margin, qss_margin),
                   loss=LossSettings(loss_penalty, dict(theta_bar_at_least or {})), repairs=NO_REPAIRS,
                   attempts=attempts, label=f"security LP (Case 0 and {len(cons)} contingencies)")


def solve_security(case: Case, solver: str | None = None, method: str | None = None, formulation: str | None = None,
                   tee: bool = False, stages: Stages | None = None, loss_penalty: float | None = None,
                   theta_bar_at_least: dict | None = None, native: dict | None = None,
                   nadir_margin: dict[int, float] | None = None, rocof_margin: dict[int, float] | None = None,
                   qss_margin: dict[int, float] | None = None, priced: bool = True) -> Solution:
    """Build, solve (SolveError unless optimal) and extract the :func:`security_problem`: its
    Solution's ``extension`` is the ScenarioResults, its ``results`` the base trajectory's."""
    problem = security_problem(case, solver, method, formulation, loss_penalty, theta_bar_at_least, native,
                               nadir_margin, rocof_margin, qss_margin, priced)
    cons = list(problem.extension.contingencies)
    too_big = check_security_size(case, [c.k for c in cons])
    if too_big:
        raise WorkbookError(too_big, path=case.source)
    check_coverable(case, cons)
    return solve(problem, stages=stages, tee=tee)
