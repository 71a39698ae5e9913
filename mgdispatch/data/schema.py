"""THE data dictionary of an mgdispatch workbook.

One declaration per sheet and per column (dtype, unit, default, bounds, foreign
key, one-line doc) drives the reader (:mod:`mgdispatch.data.parse`), the validator
(:mod:`mgdispatch.data.validate`), the template (``mgdispatch template``) and
``docs/data_format.md`` (:func:`render_markdown`).

Sheets mirror the paper's sets: ``buses`` is N, ``lines`` is E, ``generators``
is G; the ``system`` sheet holds the base quantities, the time grids T^D and
T^S and the segment counts S and H.  Column names are the names of the Pyomo
Params they become and of the result columns they reappear in.

Units follow the MATPOWER habit power engineers know: powers in the workbook are
in MW / MVAr, impedances and voltages in per-unit of the system base, and
Table I's M, D, 1/R in per-unit on the system base (docs/model.md).
The conversion of powers to per-unit happens in one place,
:func:`mgdispatch.opf.params.to_pyomo_data`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

REQUIRED = object()  # sentinel: the value must be given
#: Every number in a workbook is 0 or of a magnitude in [MAGNITUDE_MIN, MAGNITUDE_MAX]: the LP is
#: solved in double precision to tolerances of about 1e-8, so values outside this window cannot be
#: told apart from 0 or infinity by any solver, and squares of them (the cost) overflow.
MAGNITUDE_MIN, MAGNITUDE_MAX = 1e-9, 1e9
BLANK = None  # a default of None means: "blank is allowed and means no value / no limit"


@dataclass(frozen=True)
class Column:
    """A column of a table sheet, or a row of a settings sheet."""

    name: str
    dtype: str  # "str", "float", "int"
    unit: str
    doc: str
    default: Any = REQUIRED
    gt: float | None = None  # value > gt
    ge: float | None = None  # value >= ge
    le: float | None = None  # value <= le
    fk: str | None = None  # name of the sheet whose key this column references
    wildcard: bool = False  # "*" allowed in a foreign-key column (means "all rows")
    choices: tuple[str, ...] | None = None

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def bounds_text(self) -> str:
        parts = []
        if self.gt is not None:
            parts.append(f"> {self.gt:g}")
        if self.ge is not None:
            parts.append(f">= {self.ge:g}")
        if self.le is not None:
            parts.append(f"<= {self.le:g}")
        if self.choices:
            parts.append("one of " + ", ".join(self.choices))
        if self.fk:
            parts.append(f"a `{SHEETS[self.fk].key}` of sheet `{self.fk}`" + (' or "*"' if self.wildcard else ""))
        return "; ".join(parts)

    def default_text(self) -> str:
        if self.default is REQUIRED:
            return "required"
        if self.default is None:
            return "blank"
        if isinstance(self.default, float) and self.default.is_integer():
            return f"{self.default:g}"
        return str(self.default) if self.default != "" else '""'

    def bound_violation(self, v: float) -> str | None:
        """Return a description of the violated bound, or None."""
        if self.gt is not None and not v > self.gt:
            return f"must be > {self.gt:g}"
        if self.ge is not None and not v >= self.ge:
            return f"must be >= {self.ge:g}"
        if self.le is not None and not v <= self.le:
            return f"must be <= {self.le:g}"
        return None


@dataclass(frozen=True)
class Sheet:
    """A workbook sheet: a ``table`` (header row, one record per row, a key column)
    or ``settings`` (rows of ``name | value | unit | doc``)."""

    name: str
    kind: str  # "table" or "settings"
    doc: str
    columns: tuple[Column, ...]
    key: str | None = None
    required: bool = True
    min_rows: int = 0
    paper_set: str | None = None

    @property
    def column_names(self) -> list[str]:
        return [c.name for c in self.columns]


#: Header of a settings sheet (the value is in column B).
SETTINGS_HEADER = ("name", "value", "unit", "doc")

_notes = Column("notes", "str", "-", "Free text for the engineer; ignored by the model.", default="")

SYSTEM = Sheet(
    "system",
    "settings",
    "Base quantities, time grids T^D and T^S (paper Sec. III), linearization segments, penalty and solver settings.",
    (
        Column("S_base", "float", "MVA", "System power base; every per-unit value is on this base.", gt=0),
        Column("V_base", "float", "kV", "System line-to-line voltage base.", gt=0),
        Column("f_nom", "float", "Hz", "Synchronous (nominal) frequency; omega_s = 2*pi*f_nom.", default=60.0, gt=0),
        Column("T", "float", "s", "Scheduling horizon T (the case study: 7.5 s).", default=7.5, gt=0),
        Column("dt_D", "float", "s", "Fast (dynamics) time step dt^D of T^D (paper: 0.05 s).", default=0.05, gt=0),
        Column("dt_S", "float", "s", "Slow (set-point) time step dt^S of T^S (paper: 2.5 s).", default=2.5, gt=0),
        Column("S", "int", "-", "Number of loss-linearization segments |S| on [0, theta_bar] (Eqs. 9-13).", default=10, ge=1),
        Column("H", "int", "-", "Number of cost-linearization segments |H| on [P_g_min, P_g_max] (Eqs. 22-24).", default=10, ge=1),
        Column("theta_bar", "float", "rad", "Upper end of the loss-linearization domain of |theta_ij| (Eq. 13), all lines; blank = per line from the flow it can carry (docs/decisions.md).", default=BLANK, gt=0),
        Column("theta_bar_margin", "float", "-", "With theta_bar blank: theta_bar_ij = margin x max(DC-flow estimate at peak load, 1 % of the largest estimate) / |b_ij|, resized from the solution where it binds (docs/decisions.md).", default=3.0, gt=1),
        Column("kappa", "float", "$/(pu*s)", "Penalty factor on frequency deviations in objective (21a); split kappa/|G| per generator.", default=1000.0, ge=0),
        Column("loss_penalty", "float", "$/(pu*s)", "Weight on modelled losses in the objective that keeps the loss relaxation exact; blank = scaled to the case's own marginal costs and raised only if a solution is inexact, 0 = the paper's objective (docs/decisions.md).", default=BLANK, ge=0),
        Column("load_scale", "float", "-", "Scales every load's P_d and Q_d (one cell to calibrate the total load level).", default=1.0, gt=0),
        Column("ref_gen", "str", "-", "Generator whose rotor angle is the reference, delta = 0 at t0 (Eq. 21f); blank = first generator.", default="", fk="generators"),
        Column("solver", "str", "-", "LP solver backend (see `mgdispatch solvers`).", default="highs"),
        Column("solver_method", "str", "-", "LP method: auto, ipm (interior point), simplex, pdlp.", default="auto",
               choices=("auto", "ipm", "simplex", "pdlp")),
        Column("time_limit", "float", "s", "Solver time limit; blank = none.", default=BLANK, gt=0),
        Column("solver_options", "str", "-", 'Extra solver-native options, "key=value; key=value"; only those of the allow-list (docs/untrusted_workbooks.md), never one naming a file.', default=""),
        Column("agc_K_I", "float", "1/s", "AGC integral gain K_I: dz/dt = -K_I * ACE (Case 1).", default=1.0, ge=0),
        Column("agc_K_P", "float", "-", "AGC proportional gain on ACE (0 = pure integral).", default=0.0, ge=0),
        Column("agc_beta", "float", "pu", "AGC frequency bias beta in ACE = beta * dw_COI; blank = sum over G of (D + inv_R).", default=BLANK, gt=0),
        Column("agc_T_sample", "float", "s", "AGC sampling period; 0 = continuous integrator.", default=0.0, ge=0),
        Column("settle_band", "float", "mHz", "Half-width of the frequency band used for settling times in the reports.", default=10.0, gt=0),
        Column("loss_terms", "str", "-", "What the linearized loss of a line depends on: theta = g theta^2 (the paper's Eq. 8); theta+dV adds g (dV_i - dV_j)^2, so that voltages and losses are meaningful on resistive (r/x > 1) networks (docs/model.md).", default="theta", choices=("theta", "theta+dV")),
        Column("discretization", "str", "-", "How the LP states the fast dynamics (21b)-(21d) over each step dt_D: implicit = backward Euler (the default: stable, first order, damps the first swing); trapezoidal = the trapezoidal rule (stable, second order: the LP's nadir after an event close to the simulated one, docs/decisions.md); explicit = forward Euler as the paper prints it (unstable for fast inter-machine modes at 0.05 s); symplectic = forward Euler with the new speed in (21b); exact = the exact step of each machine's linear swing and governor dynamics with P^e linear over the step (Eq. X1, docs/decisions.md).", default="implicit", choices=("implicit", "trapezoidal", "explicit", "symplectic", "exact")),
        Column("fast_grid", "str", "-", "Where Case 0's LP states the network on the fast grid: network = at every step dt_D, as the paper does; reduced = at the first step, around each load change and at the end of each set-point interval, with each machine's P^e between them the network's linear response (Eq. R1; docs/model.md, docs/decisions.md): far fewer rows on networks beyond a few buses.", default="network", choices=("network", "reduced")),
        Column("S_sides", "int", "-", "Sides of the polygon that approximates each apparent-power limit S_ij_max from outside (docs/model.md); at most 1/cos(pi/sides) - 1 above the circle (16: 2.0 %).", default=16, ge=4),
        # frequency security (sheet contingencies); read only by the security study, never by Cases 0-2
        Column("f_min", "float", "Hz", "Security study: nadir limit, f >= f_min after every considered contingency (e.g. the under-frequency relay setting); must be < f_nom; blank = not enforced.", default=BLANK, gt=0),
        Column("rocof_max", "float", "Hz/s", "Security study: RoCoF limit, |f(t) - f(t - rocof_window)| / rocof_window <= rocof_max; blank = not enforced.", default=BLANK, gt=0),
        Column("rocof_window", "float", "s", "Security study: the window RoCoF is measured over (a multiple of dt_D, <= T); 0.5 s is a settings default, not a published value.", default=0.5, gt=0),
        Column("qss_band", "float", "mHz", "Security study: quasi-steady band, |f - f_nom| <= qss_band from qss_time after each contingency's event on; give both qss_band and qss_time, or neither (= not enforced).", default=BLANK, gt=0),
        Column("qss_time", "float", "s", "Security study: time after each contingency's event from which the quasi-steady band qss_band holds; blank with qss_band blank = not enforced.", default=BLANK, ge=0),
        Column("ufls_delay", "float", "s", "Security study: delay after a contingency's event at which under-frequency load shedding (a preferential trip triggered by the event, as ship power-management systems do) acts; on the fast grid (a multiple of dt_D); 0.1 s is a settings default, not a published value.", default=0.1, ge=0),
        Column("security_lp", "str", "-", "Security study: the fast grid of the security LP and of its scenarios' judgement: fine = the exact step (Eq. X1) at half of dt_D on the reduced fast grid (Eq. R1), the default, whose post-event nadirs come within 5 mHz of the simulation on the bundled ship (docs/decisions.md); case0 = Case 0's own dt_D, discretization and fast_grid. Cases 0-2 always keep their own.", default="fine", choices=("fine", "case0")),
        Column("security_penalty", "float", "$/Hz", "Security study: price per Hz (nadir, quasi-steady band) or per Hz/s (RoCoF) of the largest violation of a limit in a scenario, where the limits cannot all be met as hard constraints: they are then priced, so an insecure plant gets a verdict, never \"infeasible\" (docs/decisions.md).", default=10000.0, gt=0),
    ),
)

BUSES = Sheet(
    "buses",
    "table",
    "Buses, the set N, with voltage-magnitude limits (Eq. 7).",
    (
        Column("bus", "str", "-", "Bus identifier (key)."),
        Column("V_min", "float", "pu", "Lower voltage-magnitude limit; dV >= V_min - 1 (Eq. 7).", default=0.95, gt=0),
        Column("V_max", "float", "pu", "Upper voltage-magnitude limit; dV <= V_max - 1 (Eq. 7).", default=1.05, gt=0),
        Column("G_s", "float", "MW", "Shunt conductance: active power the bus shunt draws at V = 1 pu (MATPOWER GS).", default=0.0),
        Column("B_s", "float", "MVAr", "Shunt susceptance: reactive power the bus shunt injects at V = 1 pu (MATPOWER BS; capacitor > 0, reactor < 0).", default=0.0),
        Column("zone", "str", "-", "Zone or switchboard group, for the engineer's orientation.", default=""),
        _notes,
    ),
    key="bus",
    min_rows=1,
    paper_set="N",
)

LINES = Sheet(
    "lines",
    "table",
    "Lines, cables, bus ties and transformers, the set E, as Pi models (Eqs. 1-6) with an optional ideal transformer (tap, shift) at the sending end; flows are computed at both ends.",
    (
        Column("line", "str", "-", "Line identifier (key)."),
        Column("from_bus", "str", "-", "Sending-end bus i of (i, j).", fk="buses"),
        Column("to_bus", "str", "-", "Receiving-end bus j of (i, j).", fk="buses"),
        Column("r", "float", "pu", "Series resistance on the system base.", ge=0),
        Column("x", "float", "pu", "Series reactance on the system base.", gt=0),
        Column("b_sh", "float", "pu", "Shunt susceptance at EACH end of the Pi model (half the line charging).", default=0.0, ge=0),
        Column("P_ij_max", "float", "MW", "Active-flow limit at either end, |P_ij| <= P_ij_max (Eq. 5); blank = no limit.", default=BLANK, gt=0),
        Column("Q_ij_max", "float", "MVAr", "Reactive-flow limit at either end, |Q_ij| <= Q_ij_max (Eq. 6); blank = no limit.", default=BLANK, gt=0),
        Column("S_ij_max", "float", "MVA", "Apparent-power limit at either end, P^2 + Q^2 <= S_ij_max^2, as a polygon of system.S_sides sides (MATPOWER rateA); blank = no limit.", default=BLANK, gt=0),
        Column("tap", "float", "-", "Off-nominal turns ratio of an ideal transformer at the sending end, V_i' = V_i / tap (MATPOWER TAP; 1 = a line).", default=1.0, gt=0),
        Column("shift", "float", "deg", "Phase shift of that transformer, theta_i' = theta_i - shift (MATPOWER SHIFT).", default=0.0, ge=-90, le=90),
        Column("length_km", "float", "km", "Cable route length, for the record (r, x, b_sh already include it).", default=BLANK, ge=0),
        Column("cable", "str", "-", "Cable type, for the record.", default=""),
        _notes,
    ),
    key="line",
    paper_set="E",
)

LOADS = Sheet(
    "loads",
    "table",
    "Constant-power loads P^d, Q^d (several may share a bus); scaled by system.load_scale and by events.",
    (
        Column("load_id", "str", "-", "Load identifier (key)."),
        Column("bus", "str", "-", "Bus the load is connected to.", fk="buses"),
        Column("P_d", "float", "MW", "Active power demand before any event."),
        Column("Q_d", "float", "MVAr", "Reactive power demand before any event.", default=0.0),
        Column("shed_max", "float", "-", "Security study: share of the load's base P_d that under-frequency load shedding may disconnect (0 = vital, never shed).", default=0.0, ge=0, le=1),
        Column("voll", "float", "$/MWh", "Security study: value of lost load, the price of shed energy; required where shed_max > 0.", default=BLANK, ge=0),
        _notes,
    ),
    key="load_id",
)

GENERATORS = Sheet(
    "generators",
    "table",
    "Online generators, the set G: limits (Eq. 17), classical machine (Eq. 16), Table I dynamics (Eqs. 18-20), Table II cost.",
    (
        Column("gen", "str", "-", "Generator identifier (key)."),
        Column("bus", "str", "-", "Bus the generator is connected to (G_i).", fk="buses"),
        Column("P_g_min", "float", "MW", "Minimum active output; lower end of the cost segments (Eqs. 17, 23). Below 0 for a unit that can absorb active power (a pumped-storage set pumping, MATPOWER's negative PMIN).", default=0.0),
        Column("P_g_max", "float", "MW", "Maximum active output; upper end of the cost segments (Eqs. 17, 23). Equal to P_g_min (0 for a synchronous condenser): a unit without active range, P_m = P_g_min and no cost segment, its P^e free on the fast grid (its inertia answers an event; docs/model.md).", ge=0),
        Column("Q_g_min", "float", "MVAr", "Minimum reactive output (Eq. 17)."),
        Column("Q_g_max", "float", "MVAr", "Maximum reactive output (Eq. 17)."),
        Column("X_g", "float", "pu", "Reactance behind which the constant EMF sits (transient reactance), system base (Eq. 16).", gt=0),
        Column("M", "float", "s", "Inertia constant M = 2H, per-unit on the system base (Table I, Eq. 19).", gt=0),
        Column("D", "float", "pu", "Damping constant, per-unit on the system base (Table I, Eq. 19).", ge=0),
        Column("tau", "float", "s", "Governor time constant (Table I, Eq. 20); with inv_R, M and D bounded by the simulator's stiffness limit (docs/untrusted_workbooks.md, \"Stiffness\").", gt=0),
        Column("inv_R", "float", "pu", "Inverse droop 1/R, per-unit on the system base (Table I, Eq. 20); 0 = no governor action (P_m follows P_r alone), required for a unit without active range.", ge=0),
        Column("a", "float", "$/(MW^2 h)", "Quadratic cost coefficient a_g (Table II).", ge=0),
        Column("b", "float", "$/MWh", "Linear cost coefficient b_g (Table II)."),
        Column("c", "float", "$/h", "Constant cost coefficient c_g (Table II; 0 in the case study).", default=0.0),
        Column("S_rated", "float", "MVA", "Machine rating, for the record (X_g, M, D, inv_R are already on the system base).", default=BLANK, gt=0),
        Column("deadband", "float", "mHz", "Simulation: the governor's speed deadband, half-width: its input is the frequency deviation beyond +-deadband (no jump at the edge, as ANDES's TGOV1NDB); 0 = none (the paper's). The LP does not state it (docs/decisions.md).", default=0.0, ge=0),
        Column("ramp_rate", "float", "MW/s", "Simulation: the prime mover's ramp rate, |dP_m/dt| <= ramp_rate; blank = none (the paper's). The LP does not state it (docs/decisions.md).", default=BLANK, gt=0),
        Column("avr_K", "float", "pu/pu", "Simulation: a first-order AVR's gain K_A, T_A dE/dt = K_A (V_ref - |V_t|) - E on the EMF behind X_g (docs/simulation.md); blank or 0 = no AVR, the classical constant EMF (the paper's cases). The LP keeps the EMF of its operating point (docs/decisions.md).", default=BLANK, ge=0),
        Column("avr_T", "float", "s", "Simulation: the AVR's time constant T_A; required with avr_K.", default=BLANK, gt=0),
        Column("E_min", "float", "pu", "Simulation: the AVR's lowest EMF (its field limit, with anti-windup); blank = none.", default=BLANK, ge=0),
        Column("E_max", "float", "pu", "Simulation: the AVR's highest EMF (its field limit, with anti-windup); blank = none.", default=BLANK, gt=0),
        _notes,
    ),
    key="gen",
    min_rows=1,
    paper_set="G",
)

EVENTS = Sheet(
    "events",
    "table",
    "Load events on the fast grid: from time t on, a load's P and Q are scale_P and scale_Q times its base value.",
    (
        Column("event", "str", "-", "Event identifier (key)."),
        Column("t", "float", "s", "Time the event takes effect (0 <= t < T, on the fast grid).", ge=0),
        Column("load_id", "str", "-", 'Load the event applies to, or "*" for every load.', fk="loads", wildcard=True),
        Column("scale_P", "float", "-", "Active load from t on = scale_P x base P_d (not cumulative).", default=1.0, ge=0),
        Column("scale_Q", "float", "-", "Reactive load from t on = scale_Q x base Q_d (not cumulative).", default=1.0, ge=0),
        _notes,
    ),
    key="event",
    required=False,
)

#: The answers of a switch column (contingencies ``considered``, storage ``in_service``).
YES_NO = ("yes", "no")
#: Kinds of contingency (column ``kind`` of sheet ``contingencies``).
CONTINGENCY_KINDS = ("gen_trip", "load_step", "load_pulse")

CONTINGENCIES = Sheet(
    "contingencies",
    "table",
    "Contingencies of the frequency-security study, each a scenario checked against the limits f_min, rocof_max "
    "and qss_band of the system sheet, with under-frequency load shedding (loads.shed_max) as a priced last resort "
    "(no sheet or no rows: no study; Cases 0-2 never read this sheet).",
    (
        Column("contingency", "str", "-", "Contingency identifier (key)."),
        Column("kind", "str", "-", "gen_trip: a generator's output and machine leave the network at t; load_step: from t on, "
                                   "a load (or every load) is scale_P x its base P_d (scale_Q x Q_d), replacing what the "
                                   "events sheet sets (like an event, not cumulative); load_pulse: during each pulse the "
                                   "load is scale_P x base, otherwise what the base trajectory has.",
               choices=CONTINGENCY_KINDS),
        Column("element", "str", "-", 'What the contingency hits: a `gen` of sheet `generators` for gen_trip; a `load_id` '
                                      'of sheet `loads` or "*" (every load) for load_step and load_pulse.'),
        Column("t", "float", "s", "Time of the event (of the first pulse); on the fast grid, 0 < t <= T - dt_D.", gt=0),
        Column("scale_P", "float", "-", "load_step, load_pulse: the load's P during the step or pulse as a multiple of "
                                        "its base P_d (unused for gen_trip).", default=1.0, ge=0),
        Column("scale_Q", "float", "-", "The same for Q (a multiple of Q_d); blank = scale_P.", default=BLANK, ge=0),
        Column("duration", "float", "s", "load_pulse: pulse length, a multiple of dt_D (required for load_pulse; "
                                         "ignored, with a warning, for the other kinds).", default=BLANK, gt=0),
        Column("period", "float", "s", "load_pulse: repetition period, > duration and a multiple of dt_D; blank = one "
                                       "pulse (ignored, with a warning, for the other kinds).", default=BLANK, gt=0),
        Column("detection_delay", "float", "s", "Blank = preventive only (the scenario shares the base case's set-points); "
                                                "a number = from the first set-point interval starting at or after "
                                                "t + detection_delay the scenario has its own (corrective) set-points.",
               default=BLANK, ge=0),
        Column("considered", "str", "-", 'The switch per row: only "yes" rows are studied.', default="yes",
               choices=YES_NO),
        _notes,
    ),
    key="contingency",
    required=False,
)

UFLS = Sheet(
    "ufls",
    "table",
    "Under-frequency load-shedding relays as stages, as a ship's or a utility's load-shedding system has them: a "
    "stage operates when the frequency of the centre of inertia of the machines online has stayed below its "
    "threshold for its delay, and disconnects a fraction of the loads it names.  Read by the simulation of every "
    "case and scenario (the plant's protection); the LP does not state it (docs/decisions.md).  No sheet or no "
    "rows: no relays.",
    (
        Column("stage", "str", "-", "Stage identifier (key)."),
        Column("f_threshold", "float", "Hz", "Pickup threshold: the stage picks up below it and resets above it; < f_nom.", gt=0),
        Column("delay", "float", "s", "Definite-time delay: how long the frequency must stay below f_threshold before the stage operates.", ge=0),
        Column("loads", "str", "-", 'The loads the stage disconnects: load_ids of sheet `loads` separated by ";", or "*" (every load).'),
        Column("fraction", "float", "-", "Share of each named load's P and Q (as scheduled at the instant the stage operates) that it disconnects; a load's shares over all stages must not exceed 1.", default=1.0, gt=0, le=1),
        Column("in_service", "str", "-", 'The switch per row: only "yes" stages act.', default="yes", choices=YES_NO),
        _notes,
    ),
    key="stage",
    required=False,
)

#: The rules for a battery's state of charge at the end of the horizon (``storage`` column ``SoC_T_rule``).
SOC_T_RULES = ("at_least_initial", "equal_initial", "free")

STORAGE = Sheet(
    "storage",
    "table",
    "Battery energy storage behind a converter, the set B (docs/model.md, \"Storage\"): a net injection P_b "
    "on the fast grid that follows a set-point chosen on the slow grid, with frequency droop and virtual "
    "inertia through the converter's lag tau_b, within its power and energy limits.",
    (
        Column("storage", "str", "-", "Storage identifier (key)."),
        Column("bus", "str", "-", "Bus of the converter.", fk="buses"),
        Column("P_dis_max", "float", "MW", "Largest discharge (injection into the network).", ge=0),
        Column("P_ch_max", "float", "MW", "Largest charge (drawn from the network).", ge=0),
        Column("E_max", "float", "MWh", "Energy capacity (SoC = 1); the usable part lies between SoC_min and "
               "SoC_max.", gt=0),
        Column("SoC_min", "float", "-", "Lowest state of charge, a share of E_max.", default=0.1, ge=0, le=1),
        Column("SoC_max", "float", "-", "Highest state of charge, a share of E_max.", default=0.9, ge=0, le=1),
        Column("SoC_0", "float", "-", "State of charge at t0, between SoC_min and SoC_max.", default=0.5, ge=0, le=1),
        Column("eta_ch", "float", "-", "Charge efficiency: the energy stored per energy drawn.", default=0.95, gt=0,
               le=1),
        Column("eta_dis", "float", "-", "Discharge efficiency: the energy injected per energy taken from the "
               "cells.", default=0.95, gt=0, le=1),
        Column("tau_b", "float", "s", "Time constant of the converter's power response (measurement and "
               "current control); at least 1 ms (faster is instantaneous on the 0.05 s grid, and the simulation's "
               "cost grows as 1/tau_b).", default=0.05, ge=0.001),
        Column("K_b", "float", "pu", "Frequency droop gain on the system base: -K_b dw of injection per pu of "
               "frequency deviation (like a generator's 1/R); 0 = no droop; bounded with tau_b by the simulator's "
               "stiffness limit (docs/untrusted_workbooks.md, \"Stiffness\").", default=0.0, ge=0),
        Column("M_b", "float", "pu*s", "Virtual-inertia gain on the system base: -M_b d(dw)/dt of injection "
               "(like a generator's M); 0 = none; bounded with tau_b by the simulator's stiffness limit "
               "(docs/untrusted_workbooks.md, \"Stiffness\").", default=0.0, ge=0),
        Column("throughput_cost", "float", "$/MWh", "Cost of the energy charged plus discharged (cell wear).",
               default=0.0, ge=0),
        Column("SoC_T_rule", "str", "-", "State of charge at the end of the horizon: at_least_initial (SoC(T) >= "
               "SoC_0: the horizon borrows no energy), equal_initial, or free.", default="at_least_initial",
               choices=SOC_T_RULES),
        Column("in_service", "str", "-", 'The switch per row: only "yes" rows are in the plant.', default="yes",
               choices=YES_NO),
        _notes,
    ),
    key="storage",
    required=False,
    paper_set="B",
)

AGC = Sheet(
    "agc",
    "table",
    "AGC participation factors alpha_g (Case 1); the gains are on the system sheet (agc_*).",
    (
        Column("gen", "str", "-", "Generator (key).", fk="generators"),
        Column("alpha", "float", "-", "Participation factor; the factors sum to 1.", ge=0, le=1),
        _notes,
    ),
    key="gen",
    required=False,
)

REFERENCES = Sheet(
    "references",
    "table",
    "Published values the report compares this case's results with (no sheet or no rows: no comparison).",
    (
        Column("quantity", "str", "-", "Which result the value is compared with (key).",
               choices=("case0_cost_usd", "case1_cost_usd", "case2_cost_usd", "savings_pct", "opf_cost_usd_per_h")),
        Column("value", "float", "-", "The published value, in the result's unit ($ over the horizon, %, $/h)."),
        Column("source", "str", "-", 'Where it is published, e.g. "paper Sec. IV-B" or "MATPOWER case9 AC OPF".'),
        _notes,
    ),
    key="quantity",
    required=False,
)

PROVENANCE = Sheet(
    "provenance",
    "table",
    'Where each value comes from: "paper Table I", "paper Sec. IV", "reconstructed: <rule>", "calibrated: <target>".',
    (
        Column("sheet", "str", "-", "Sheet of the value."),
        Column("key", "str", "-", 'Row key (or setting name on the system sheet); "*" = every row.'),
        Column("column", "str", "-", 'Column; "*" = every column of the row ("value" on the system sheet).'),
        Column("source", "str", "-", "Source of the value."),
    ),
    key=None,
    required=False,
)

#: Sheets in workbook order.
SHEETS: dict[str, Sheet] = {s.name: s for s in (SYSTEM, BUSES, LINES, LOADS, GENERATORS, STORAGE, EVENTS,
                                                CONTINGENCIES, UFLS, AGC, REFERENCES, PROVENANCE)}

#: The sheets a sweep may change a value of (``sweep`` column ``sheet``): the system settings and the
#: table sheets that describe the plant.
SWEEP_TARGETS = ("system", "buses", "lines", "loads", "generators", "storage", "events", "contingencies", "agc")

STUDY = Sheet(
    "study",
    "settings",
    "A scenario study (`mgdispatch sweep`): which case it varies and which studies it runs per scenario.",
    (
        Column("case_workbook", "str", "-", "File name of the case workbook, in the folder of this workbook (a name "
               "only: a study never points into another folder); blank = this workbook holds the case too.",
               default=""),
        Column("studies", "str", "-", "Studies per scenario, a comma list of 0 (dynamics-aware OPF), 1 (standard OPF, "
               "primary control and AGC), 2 (standard OPF and primary control) and security (the security study of "
               "the case's contingencies).", default="0,1,2"),
        Column("f_min", "float", "Hz", "Nadir limit the sweep report judges every scenario by (breach probability, "
               "largest load step); blank = the case's own system f_min.", default=BLANK, gt=0),
        Column("max_scenarios", "int", "-", "A definition with more scenarios than this is refused before anything "
               "runs; it can only lower the user's limit sweep_scenarios (docs/untrusted_workbooks.md).",
               default=BLANK, ge=1),
    ),
    required=False,
)

SWEEP = Sheet(
    "sweep",
    "table",
    "One row per axis of a scenario study: the value it changes, the values it takes (a list, a range or a "
    "distribution) and how it combines with the axes above it. A scenario is the case with one value of every "
    "axis of its part applied.",
    (
        Column("axis", "str", "-", "Name of the axis: its column in the results (a letter, then letters, digits "
               "or _)."),
        Column("part", "str", "-", "Sub-study the axis belongs to: the scenarios of every part are run side by side, "
               "not combined with those of another part.", default="1"),
        Column("combine", "str", "-", "grid: every value with every scenario of the part's axes above; zip: walks "
               "along with the axis on the row above (of the same part, with as many values).", default="grid",
               choices=("grid", "zip")),
        Column("sheet", "str", "-", "Sheet of the value changed.", choices=SWEEP_TARGETS),
        Column("key", "str", "-", 'Row key of the value ("*" = every row of the sheet); blank on sheet system.',
               default=""),
        Column("column", "str", "-", "Column of the value (on sheet system: the setting's name); a numeric one."),
        Column("mode", "str", "-", "set: the axis value replaces the workbook's value; scale: multiplies it.",
               default="set", choices=("set", "scale")),
        Column("values", "str", "-", 'A list ("1.1, 1.2, 1.4"; with ";" between the values a "," is a decimal '
               'comma: "1,1; 1,2") or a range start:stop:step ("1.1:1.8:0.05", stop included when the steps land '
               "on it); blank for a distribution.", default=""),
        Column("distribution", "str", "-", "Monte Carlo: the values are samples of this distribution (blank = the "
               "values column).", default=BLANK, choices=("uniform", "normal", "truncnormal")),
        Column("low", "float", "-", "uniform: lower end; truncnormal: lower truncation (blank = none).", default=BLANK),
        Column("high", "float", "-", "uniform: upper end; truncnormal: upper truncation (blank = none).",
               default=BLANK),
        Column("mean", "float", "-", "normal, truncnormal: mean (before truncation).", default=BLANK),
        Column("std", "float", "-", "normal, truncnormal: standard deviation (before truncation).", default=BLANK,
               gt=0),
        Column("samples", "int", "-", "Number of samples of the distribution.", default=BLANK, ge=1),
        Column("seed", "int", "-", "Seed of the samples (required: a rerun draws the same samples, so it resumes; "
               "give every distribution its own).", default=BLANK, ge=0),
        _notes,
    ),
    key="axis",
    required=False,
)

#: The sheets of a scenario study (``mgdispatch sweep``): in a case workbook beside its sheets, or in a
#: study workbook of their own that names the case workbook.  A case reader passes over them.
STUDY_SHEETS: dict[str, Sheet] = {s.name: s for s in (STUDY, SWEEP)}

#: What the controller of ``mgdispatch mpc`` believes the loads will be (``mpc`` setting ``forecast``).
FORECASTS = ("perfect", "persistence", "noise", "profile")
#: Kinds of a load-profile row (column ``kind`` of sheet ``profile`` and of a profile file).
PROFILE_KINDS = ("level", "ramp", "pulse")

MPC = Sheet(
    "mpc",
    "settings",
    "Receding-horizon operation (`mgdispatch mpc`, docs/mpc.md): how far each re-solve looks ahead, how long the run "
    "is, which load profile the plant sees and what the controller believes of it.",
    (
        Column("window", "float", "s", "Length of the window each re-solve looks ahead; a multiple of dt_S.",
               default=7.5, gt=0),
        Column("duration", "float", "s", "Simulated time of the run; a multiple of dt_S; blank = the case's T.",
               default=BLANK, gt=0),
        Column("profile_file", "str", "-", "File name of the load profile (.csv or .parquet, the columns of sheet "
               "`profile`), in the folder of this workbook (a name only: no folder, no ..); blank = the `profile` "
               "sheet or, without one, the events sheet.", default=""),
        Column("forecast", "str", "-", "What the controller believes: perfect = the truth; persistence = the last "
               "measured load held over the window; noise = the truth with a seeded error (forecast_sigma, "
               "forecast_bias, forecast_delay, forecast_seed); profile = a second profile "
               "(forecast_profile_file).", default="perfect", choices=FORECASTS),
        Column("forecast_profile_file", "str", "-", "forecast = profile: the second profile's file name (.csv or "
               ".parquet, in the folder of this workbook); required then, ignored (with a warning) otherwise.",
               default=""),
        Column("forecast_sigma", "float", "-", "noise: standard deviation of the multiplicative error, a share of "
               "the load.", default=0.0, ge=0),
        Column("forecast_bias", "float", "-", "noise: a multiplicative bias, a share of the load (> -1: the "
               "forecast load stays positive).", default=0.0),
        Column("forecast_delay", "float", "s", "noise: the forecast lags the truth by this; a multiple of dt_D.",
               default=0.0, ge=0),
        Column("forecast_seed", "int", "-", "noise: seed of the error (a rerun draws the same error).", default=0,
               ge=0),
        Column("f_band", "float", "mHz", "Half-width of the frequency band whose exits the results count; 100 mHz "
               "is a settings default, not a published value.", default=100.0, gt=0),
        Column("baselines", "str", "-", "yes: also run the standard OPF re-dispatched each interval with primary "
               "control, with and without AGC.", default="yes", choices=YES_NO),
    ),
    required=False,
)

PROFILE = Sheet(
    "profile",
    "table",
    "A load profile over the run, one row per change, in non-decreasing t (a time series; rows of equal t apply "
    "in row order, later ones winning). level: from t on the load is the row's value; ramp: the load goes "
    "linearly from its value at its previous level or ramp row (its base at t = 0 when there is none) to the "
    "row's value, reached at t; pulse: P_d MW (and Q_d MVAr) added on top during [t + n period, t + n period + "
    "duration) while the pulse start is before until. Before a load's first row it is at its base; after its "
    "last, held. The same columns make a profile file (.csv, .parquet: docs/mpc.md).",
    (
        Column("t", "float", "s", "Time the row takes effect (a ramp: the time its value is reached; a pulse: "
               "the start of its first pulse).", ge=0),
        Column("load_id", "str", "-", 'Load the row applies to, or "*" for every load.', fk="loads", wildcard=True),
        Column("kind", "str", "-", "level, ramp or pulse.", default="level", choices=PROFILE_KINDS),
        Column("scale_P", "float", "-", "level, ramp: the load's P as a multiple of its base P_d (times "
               "load_scale, as events); give scale_P or P_d.", default=BLANK, ge=0),
        Column("scale_Q", "float", "-", "level, ramp: the load's Q as a multiple of its base Q_d; blank = scale_P.",
               default=BLANK, ge=0),
        Column("P_d", "float", "MW", "level, ramp: the load's P in MW (load_scale does not apply); pulse: the MW "
               "each pulse adds (required).", default=BLANK, ge=0),
        Column("Q_d", "float", "MVAr", "level, ramp: the load's Q in MVAr, blank = at the load's base power factor "
               "(P_d x base Q_d / base P_d); pulse: the MVAr each pulse adds, blank = 0.", default=BLANK),
        Column("duration", "float", "s", "pulse: length of each pulse (required).", default=BLANK, gt=0),
        Column("period", "float", "s", "pulse: repetition period, > duration; blank = one pulse.", default=BLANK,
               gt=0),
        Column("until", "float", "s", "pulse: no pulse starts at or after until (> t); blank = forever.",
               default=BLANK, gt=0),
        _notes,
    ),
    key=None,
    required=False,
)

#: The sheets of receding-horizon operation (``mgdispatch mpc``), in the case workbook beside its sheets.
#: A case reader passes over them.
MPC_SHEETS: dict[str, Sheet] = {s.name: s for s in (MPC, PROFILE)}

#: How ``mgdispatch commit`` searches the line-ups (``commitment`` setting ``method``).
COMMIT_METHODS = ("auto", "enumerate", "milp")
#: Which trips a period considers (``commitment`` setting ``trips``).
COMMIT_TRIPS = ("every_running", "listed")
#: A unit's state before the first period (``units`` column ``initial_status``).
ON_OFF = ("on", "off")

COMMITMENT = Sheet(
    "commitment",
    "settings",
    "Unit commitment over an operating day (`mgdispatch commit`, docs/commitment.md): how the line-ups are "
    "searched and which trips every period must survive.  The periods sheet is the day; the units sheet the "
    "commitment data of the generating sets.",
    (
        Column("method", "str", "-", "enumerate = every line-up of every period judged, then a dynamic programme "
               "over the periods (exact; 2^|G| - 1 line-ups); milp = a MILP on HiGHS proposes line-ups, each "
               "proposed one judged, cuts added until the proposal is judged secure and optimal (exact, judges "
               "only what it proposes); auto = enumerate up to enumerate_max_units generators, else milp.",
               default="auto", choices=COMMIT_METHODS),
        Column("enumerate_max_units", "int", "-", "auto: enumerate with at most this many generators "
               "(2^8 - 1 = 255 line-ups per load level), else milp.", default=8, ge=1, le=12),
        Column("trips", "str", "-", "every_running = in every period the trip of every running unit (its "
               "gen_trip row of the contingencies sheet, which every generator must then have) besides the "
               "period's listed contingencies; listed = only the contingencies the period lists.",
               default="every_running", choices=COMMIT_TRIPS),
        Column("battery_bridge_h", "float", "h", "Storage as reserve: how long a battery must keep up what it "
               "gives after a trip above its set-point (its droop share at the end of the judged horizon) until the "
               "running sets left take it back by re-dispatch.  Where they lack the headroom (P_g_max less their "
               "output), a standby set must start first: the quickest available one's units.startup_time is added, "
               "and with none (every other unit unavailable) the line-up is insecure.  A line-up whose batteries "
               "hold less energy above SoC_min than that takes is insecure.  0 = not checked (the horizon alone); "
               "0.25 h is a settings default, not a published value.", default=0.25, ge=0),
    ),
    required=False,
)

PERIODS = Sheet(
    "periods",
    "table",
    "The operating day, one row per period in time order: how long it lasts, its load level, the contingencies "
    "of its operating mode and its limits.  Each period is operated at a steady load: its line-up is judged by "
    "the security study of the case with that load (the security LP and the simulation of every trip and "
    "listed contingency), its cost the secured dispatch's for the period's hours.",
    (
        Column("period", "str", "-", "Period identifier (key); the rows are the periods in time order."),
        Column("duration_h", "float", "h", "Length of the period.", gt=0),
        Column("load_scale", "float", "-", "Every load's P_d and Q_d in this period, as a multiple of its base "
               "(times system.load_scale).", default=1.0, gt=0),
        Column("mode", "str", "-", "Operating mode, for the engineer's orientation (harbour, transit...).",
               default=""),
        Column("contingencies", "str", "-", 'The contingencies of the period\'s mode besides the trips: ids of the '
               'contingencies sheet separated by ";", "*" (every considered row that is not a gen_trip) or blank '
               "(none).  A trip of a unit that is not running is no event and is left out.", default=""),
        Column("f_min", "float", "Hz", "Nadir limit in this period; blank = system.f_min.", default=BLANK, gt=0),
        Column("rocof_max", "float", "Hz/s", "RoCoF limit in this period; blank = system.rocof_max.",
               default=BLANK, gt=0),
        Column("must_run", "str", "-", 'Generators that run in this period whatever it costs, separated by ";".',
               default=""),
        Column("unavailable", "str", "-", 'Generators that cannot run in this period (maintenance, no fuel), '
               'separated by ";".', default=""),
        Column("reserve_MW", "float", "MW", "A reserve rule on top of the frequency security: the running sets' "
               "P_g_max must exceed the period's load by at least this (spinning reserve).", default=0.0, ge=0),
        Column("min_units", "int", "-", "A reserve rule on top of the frequency security: at least this many "
               "sets run (e.g. two in manoeuvring, whatever the trips allow).", default=1, ge=1),
        _notes,
    ),
    key="period",
    min_rows=1,
)

UNITS = Sheet(
    "units",
    "table",
    "The commitment data of the generating sets, one row per generator (a generator without a row takes the "
    "defaults: free to start and stop at once).  Its minimum stable load is generators.P_g_min and its "
    "no-load cost generators.c ($/h, paid in every hour it runs), as the dispatch already reads them.",
    (
        Column("gen", "str", "-", "Generator (key).", fk="generators"),
        Column("startup_cost", "float", "$", "Cost of a start (wear, fuel to crank).", default=0.0, ge=0),
        Column("startup_time", "float", "h", "Hours a set runs up, unloaded, before it carries load: it is "
               "started that long before its first period and its no-load cost over them is added to the "
               "start-up cost; at most the length of the period before (a start decided period by period).",
               default=0.0, ge=0),
        Column("min_up", "float", "h", "Minimum hours a set runs once started.", default=0.0, ge=0),
        Column("min_down", "float", "h", "Minimum hours a set stays stopped once stopped.", default=0.0, ge=0),
        Column("initial_status", "str", "-", "Running (on) or stopped (off) before the first period.",
               default="on", choices=ON_OFF),
        Column("initial_hours", "float", "h", "Hours in initial_status before the first period; blank = long "
               "enough that min_up and min_down do not hold it.", default=BLANK, ge=0),
        _notes,
    ),
    key="gen",
)

#: The sheets of a unit commitment (``mgdispatch commit``), in the case workbook beside its sheets.
COMMIT_SHEETS: dict[str, Sheet] = {s.name: s for s in (COMMITMENT, PERIODS, UNITS)}

#: Every sheet a case reader passes over without a word: read by the command that uses it.
SIDE_SHEETS: dict[str, Sheet] = {**STUDY_SHEETS, **MPC_SHEETS, **COMMIT_SHEETS}


@dataclass(frozen=True)
class WorkbookKind:
    """A kind of workbook mgdispatch reads, told by its sheets: any one of ``sheets`` makes a workbook
    of this kind.  ``mgdispatch validate`` and ``info`` check each kind as ``command`` checks it before
    it runs (the check of each ``name``: :data:`mgdispatch.studies.workbook_kinds.CHECKS`)."""

    name: str
    title: str
    sheets: tuple[str, ...]  # any one of them makes the kind
    needs: str  # what makes one, in the message on a workbook of no kind
    command: str
    template: str
    doc: str  # how it is checked (docs/data_format.md)


#: Every kind.  A workbook is of every kind but ``case`` whose sheets it holds (a study's sheets and an
#: mpc run's may share a case workbook: each is checked, and the case with it); a workbook of none of
#: them holding a case sheet is a case workbook.  A new kind (a commitment profile) is a row here, its
#: sheets above and its check in mgdispatch.studies.workbook_kinds.CHECKS (a test keeps them paired).
WORKBOOK_KINDS: tuple[WorkbookKind, ...] = (
    WorkbookKind("case", "case workbook", tuple(SHEETS),
                 "the sheets " + ", ".join(s.name for s in SHEETS.values() if s.required),
                 "mgdispatch run, report, export, calibrate", "mgdispatch template",
                 "every sheet by cell and every check listed under *Checks made by `mgdispatch validate`*"),
    WorkbookKind("study", "study workbook", tuple(STUDY_SHEETS), "the sheet sweep (and study)",
                 "mgdispatch sweep", "mgdispatch template --study",
                 "as `mgdispatch sweep --check` checks it: the study sheets by cell, the case workbook it names "
                 "(or its own case sheets) as a case workbook, every scenario applied to the case (an invalid "
                 "scenario is a warning: the sweep records it invalid and runs the others)"),
    WorkbookKind("mpc", "receding-horizon workbook", tuple(MPC_SHEETS), "a case's sheets and mpc or profile",
                 "mgdispatch mpc", "mgdispatch template --mpc",
                 "as `mgdispatch mpc` checks it before it runs: the case, the mpc settings against its time grid, "
                 "the truth profile (the profile sheet, the file profile_file names, or the events sheet), a "
                 "forecast's second profile, and the run's size"),
    WorkbookKind("commitment", "commitment workbook", tuple(COMMIT_SHEETS), "a case's sheets and periods",
                 "mgdispatch commit", "mgdispatch template --commit",
                 "as `mgdispatch commit` checks it before it runs: the case, the commitment settings, the periods "
                 "(their contingencies, must_run and unavailable names, a load some period's available units "
                 "cannot carry) and the units by cell"),
)

#: The kinds by name.
KINDS: dict[str, WorkbookKind] = {k.name: k for k in WORKBOOK_KINDS}


def kinds_of(sheet_names) -> list[WorkbookKind]:
    """The kinds of a workbook holding the sheets ``sheet_names`` ([] for none: :func:`no_kind`)."""
    names = set(sheet_names)
    found = [k for k in WORKBOOK_KINDS if k.name != "case" and names & set(k.sheets)]
    return found or [k for k in WORKBOOK_KINDS if k.name == "case" and names & set(k.sheets)]


def no_kind(sheet_names) -> str:
    """Why a workbook holding the sheets ``sheet_names`` is of no kind, and what would make it one."""
    held = ", ".join(repr(n) for n in sheet_names) or "none"
    need = "; ".join(f"a {k.title} needs {k.needs} (`{k.template}` writes one)" for k in WORKBOOK_KINDS)
    return f"no sheet tells what this workbook is (its sheets: {held}): {need}"


#: Sheet written by ``mgdispatch template`` to document the schema; ignored when reading.
SCHEMA_SHEET = "_schema"

#: Pyomo reserves these attribute names on a model; no column or setting may use them.
PYOMO_RESERVED = frozenset(
    "load name type index values keys items model config display write clone active "
    "solve transfer_attributes_from component components block parent_block root_block "
    "fix unfix pprint reconstruct construct dim set_value local_name".split()
)


def all_column_names() -> list[str]:
    return [c.name for s in SHEETS.values() for c in s.columns]


def _sheet_markdown(sheet: Sheet, level: str = "##") -> list[str]:
    req = "required" if sheet.required else "optional"
    set_txt = f" — the set {sheet.paper_set}" if sheet.paper_set else ""
    out = [f"{level} `{sheet.name}` ({sheet.kind}, {req}){set_txt}", "", sheet.doc, ""]
    if sheet.key:
        out += [f"Key column: `{sheet.key}` (unique).", ""]
    head = "setting" if sheet.kind == "settings" else "column"
    out += [f"| {head} | type | unit | default | bounds | meaning |", "|---|---|---|---|---|---|"]
    for c in sheet.columns:
        out.append(f"| `{c.name}` | {c.dtype} | {c.unit} | {c.default_text()} | {c.bounds_text()} | {c.doc} |")
    return out + [""]


def render_markdown() -> str:
    """docs/data_format.md, generated from the schema (a test keeps the file in sync)."""
    out = [
        "# Workbook data format",
        "",
        "<!-- Generated by `python -m mgdispatch.data.schema > docs/data_format.md` from mgdispatch/data/schema.py; do not edit. -->",
        "",
        "An mgdispatch case is one Excel workbook (`.xlsx`). Each sheet below is either a **table**",
        "(row 1 holds the column names, one record per row, the key column first) or a **settings**",
        f"sheet (columns `{' | '.join(SETTINGS_HEADER)}`; only `name` and `value` are read).",
        "Column order does not matter; blank rows are skipped; a column or setting with a default may",
        "be left blank. Unknown sheets and columns are reported as warnings. `mgdispatch template",
        "out.xlsx` writes an empty workbook with these sheets and a `_schema` sheet repeating this page.",
        "",
        "Units: powers in MW / MVAr, impedances and voltages in per-unit of the system base",
        "(`S_base`, `V_base`), Table I's M, D and 1/R per-unit on the system base, angles in radians,",
        "costs in $ with P in MW. Identifiers (keys) are text; a number typed as a key (`1`) is read",
        "as the text `1`.",
        "",
    ]
    out += ["## Kinds of workbook", "",
            "`mgdispatch validate` and `mgdispatch info` tell a workbook's kind from its sheets and check it as the",
            "command that runs it checks it before it runs. A workbook holding a study's or a receding-horizon run's",
            "sheets is of that kind (of both, when it holds both: each is checked), its case checked with it; any",
            "other workbook holding a case sheet is a case workbook. A workbook holding none of these sheets is",
            "refused, the message saying which sheets make each kind.", "",
            "| kind | any of these sheets makes one | run by | an empty one | checked |", "|---|---|---|---|---|"]
    for k in WORKBOOK_KINDS:
        marks = ", ".join(f"`{s}`" for s in k.sheets)
        out.append(f"| {k.title} | {marks} | {k.command} | `{k.template}` | {k.doc} |")
    out.append("")
    for sheet in SHEETS.values():
        out += _sheet_markdown(sheet)
    out += [
        "## Checks made by `mgdispatch validate`",
        "",
        "Every problem is reported (not just the first), one per line as `sheet!CELL: message`;",
        "the exit code is 1 when there is any error, 0 otherwise (warnings alone exit 0).",
        "",
        "- the file is a readable `.xlsx` workbook (not `.xls`, not encrypted, not truncated) within the",
        "  size limits, with no DTD; every stored row is read whatever the sheet's dimension tag says;",
        "  merged cells that hide table values and values outside the table are warnings",
        "  (docs/untrusted_workbooks.md);",
        "- required sheets and columns exist; unknown ones are warnings with a did-you-mean;",
        "- each value has the column's type, is finite, is not blank unless the column has a default,",
        f"  is 0 or of a magnitude between {MAGNITUDE_MIN:g} and {MAGNITUDE_MAX:g} (what double-precision solvers",
        "  can resolve), and is within the column's bounds; a formula cell without a cached value is reported",
        "  (openpyxl reads the value a spreadsheet program stored; save the file in Excel or LibreOffice);",
        "- keys are unique; foreign keys name an existing row;",
        "- `P_g_min <= P_g_max`, `Q_g_min <= Q_g_max`, `V_min <= V_max`, a line joins two different buses;",
        "- the network is connected (one island; a single bus with no lines is a copper plate);",
        "- there is at least one generator, and one with an active range (`P_g_max > P_g_min`); a unit without one "
        "(a synchronous condenser) has `inv_R = 0`;",
        "- `dt_S` is a multiple of `dt_D`, `T` a multiple of `dt_S`; events lie in `[0, T)` on the fast grid;",
        "- contingencies: the `element` of a gen_trip is a generator (not \"*\", and not the only one: nothing",
        "  would be left to carry the load), that of a load_step or load_pulse a load or \"*\"; `t` lies in",
        "  `(0, T - dt_D]` on the fast grid; a load_pulse has a `duration`, `duration` and `period` are multiples",
        "  of `dt_D` and `period > duration`; a `duration` or `period` of another kind is a warning (ignored), as",
        "  is a `detection_delay` after which no set-point interval starts within the horizon;",
        "- security settings: `f_min < f_nom`; `qss_band` and `qss_time` are given together or not at all; with",
        "  contingencies, `rocof_window` is a multiple of `dt_D` and at most `T`, and `ufls_delay` a multiple of",
        "  `dt_D` (0 allowed);",
        "- a load with `shed_max > 0` has a `voll` (the price of the energy shed);",
        "- AGC participation factors sum to 1;",
        "- provenance rows name existing sheets, keys and columns; a value whose provenance is `assumed: ...`",
        "  (filled by a documented rule where the source held nothing, as `mgdispatch import` does for the",
        "  machine dynamics: docs/matpower_import.md) is a warning per sheet and column;",
        "- a negative `P_g_min` (a unit that absorbs power) that no provenance row gives a source is a warning;",
        "- the solver is known and `solver_options` holds only options of its allow-list (no file or path);",
        "- the LP and the simulations this case makes, estimated before anything is built, are within the",
        "  memory limits (`lp_memory_gib`, `sim_memory_gib`; raised with `--limit`; the LP per study: the standard "
        "OPF's here, Case 0's a warning here and refused when Case 0 is built; Case 0's memory holds the interior "
        "point's factorization, which grows with the machines coupled at each fast step), and the results fit",
        "  a spreadsheet's 1,048,576 rows; a Case 0 whose solve is estimated beyond 10 minutes (its machines and",
        "  fast steps: docs/performance.md) is a warning at `dt_D`.",
        "",
    ]
    out += ["## Scenario studies (`mgdispatch sweep`)", "",
            "A study is the sheets below, in the case workbook itself or in a workbook of their own whose",
            "`study` sheet names the case workbook (docs/sweep.md). `mgdispatch sweep` checks them by cell before",
            "any scenario runs; `mgdispatch validate` checks them the same way (a study workbook).", ""]
    for sheet in STUDY_SHEETS.values():
        out += _sheet_markdown(sheet, level="###")
    out += ["## Receding-horizon operation (`mgdispatch mpc`)", "",
            "The sheets below, in the case workbook beside its sheets, describe a receding-horizon run: the",
            "`mpc` settings and the load profile the plant sees (docs/mpc.md). `mgdispatch mpc` checks them, every",
            "problem at its cell, before anything runs, and `mgdispatch validate` the same way. The profile may",
            "instead be a file beside the workbook (`profile_file`) or given on the command line (`--profile`):",
            "a `.csv` (UTF-8, a header row of these column names, comma-separated; or semicolon-separated with",
            "decimal commas, as a spreadsheet in a European locale saves it) or a `.parquet` file with the same",
            "columns. Its rows are numbered as a spreadsheet shows the file: the header is row 1, the first record",
            "row 2 (for Parquet too: record i is row i + 2), and a cell is named by the column's letter from its",
            "position in the file, `ship.csv!C7`. A file of more than `profile_rows` rows or `profile_mib` MiB is",
            "refused before it is parsed (docs/untrusted_workbooks.md).", ""]
    for sheet in MPC_SHEETS.values():
        out += _sheet_markdown(sheet, level="###")
    out += ["## Unit commitment (`mgdispatch commit`)", "",
            "The sheets below, in the case workbook beside its sheets, describe an operating day: the periods",
            "with their load level and contingencies, the generating sets' commitment data, and how the line-ups",
            "are searched (docs/commitment.md). `mgdispatch commit` checks them, every problem at its cell, before",
            "anything is solved, and `mgdispatch validate` the same way.", ""]
    for sheet in COMMIT_SHEETS.values():
        out += _sheet_markdown(sheet, level="###")
    return "\n".join(out)


def _check_schema() -> None:
    names = all_column_names()
    clash = PYOMO_RESERVED.intersection(names)
    assert not clash, f"schema uses Pyomo-reserved names: {clash}"
    for s in SHEETS.values():
        for c in s.columns:
            if isinstance(c.default, float):
                assert math.isfinite(c.default)


_check_schema()

if __name__ == "__main__":  # pragma: no cover - documentation generator
    print(render_markdown(), end="")
