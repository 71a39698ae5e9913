"""The dynamics-aware OPF of the paper, Section III, as a Pyomo AbstractModel.

:func:`build_model` lists the equation families in the paper's order; each
``add_*`` function states one family, cites its equation numbers, and every
component carries ``doc="Eq. (k) ..."``.  Rules only read Params: the per-unit
conversion, segment breakpoints and the slopes alpha (Eq. 9) and beta (Eq. 22)
are computed before the model, in :func:`mgdispatch.opf.params.to_pyomo_data`.

Options of the one model (never a second copy):

* ``dynamics=False`` gives the standard, dynamics-oblivious OPF: one steady-state
  snapshot (T^D has a single step), P_m = P_e = P_r and dw = 0 through the
  initial-state constraints, no swing or governor steps.
* ``discretization``: ``"explicit"`` is (21b)-(21d) exactly as printed (forward
  Euler: the right-hand sides read step t); ``"implicit"`` (the default) reads
  step t + dt (backward Euler); ``"symplectic"`` reads t except the speed in
  (21b).  Forward Euler is unstable for the fast inter-machine swing modes of a
  stiff network on the 0.05 s grid (|1 + lambda dt| > 1), so the LP's own
  dynamics would amplify round-off; backward Euler is stable for every mode
  (docs/decisions.md).
* ``formulation``: ``"paper"`` (the default) states every quantity of Section III as a
  variable with its defining row and the piecewise-linear loss and cost with segment variables
  (Eqs. (10)-(13), (22)-(24)), exactly as printed.  ``"compact"`` is the same LP, smaller: the
  defined quantities P_ij, P_ji, Q_ij, Q_ji (3)-(4) and P^e, Q^e (16) are Expressions (their
  limits (5), (6), (17) become rows on the expressions), and the convex piecewise-linear loss
  (10)-(13) is an epigraph above one cut per segment of |theta_ij| instead of segment variables.
  The cost (22)-(24) keeps its segments in both: as an epigraph it took Clarabel 2.5 times the
  interior-point iterations (docs/performance.md).

No I/O, no printing, no solver calls here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import pyomo.environ as pyo

from .exact_step import machine_step

INF = float("inf")
#: Eq. (B6)'s tie-break [$/(pu s)] on the energy a battery cycles (add_storage).
STORAGE_TIE_BREAK = 1e-6


#: How (18)-(20) become (21b)-(21d): which step's state the right-hand sides read.
DISCRETIZATIONS = ("explicit", "symplectic", "implicit", "trapezoidal", "exact")
#: The discretizations whose states are continuous at an event: the row over the step that ends at a
#: load step reads P^e just before it (Eq. (R2)), and a contingency scenario starts from the base's
#: state at its event step (opf.security, (K1)).
CONTINUOUS_AT_EVENTS = ("trapezoidal", "exact")
#: How the families are stated: as printed, or the equivalent compact LP (module docstring).
FORMULATIONS = ("paper", "compact")
#: The fast grid: the network at every step (the paper) or on the network steps with Eq. (R1) between
#: (mgdispatch.opf.fast_grid).
FAST_GRIDS = ("network", "reduced")
#: The state at t0: the synchronous steady state the LP chooses (the paper), a measured one given
#: as data (dw_0, delta_0, P_m_0: a re-solve from the plant's state, mgdispatch.opf.persistent), or
#: "linked": no row at t0 at all, the caller links the first step to another trajectory (a
#: contingency scenario continues the base case's, mgdispatch.opf.security).
INITIAL_STATES = ("steady", "measured", "linked")


@dataclass(frozen=True)
class ModelOptions:
    """Variants of the one model."""

    dynamics: bool = True
    discretization: str = "implicit"  # or "explicit" ((21b)-(21d) as printed), "symplectic", "trapezoidal", "exact"
    formulation: str = "paper"  # or "compact" (the same LP with fewer rows and columns)
    fast_grid: str = "network"  # or "reduced" (opf.fast_grid: the network on few steps, Eq. (R1) between)
    initial_state: str = "steady"  # or "measured" (dw, delta, P_m at t0 are data) or "linked"
    #: Eq. (17) on the electrical output P^e; off in a contingency scenario (opf.security): there the
    #: rating limits the prime mover (P_m, Eqs. (23)-(24)), while the electrical output right after an
    #: event is what the rotor's inertia gives, above the rating for a moment if need be
    electrical_limits: bool = True
    #: Eq. (M1), from a measured state only (receding-horizon operation, mgdispatch.studies.mpc.loop): P_m may
    #: leave [P_min, P_max] at a price, and the set-points stay inside it.  The plant's governors have no
    #: output limits, so a unit at P_min whose frequency rises answers below P_min (and one at P_max
    #: above it); from such a state Eqs. (21d), (23)-(24) have no solution
    prime_mover_band: bool = False
    #: the data a re-solve changes without changing the structure (loads, kappa, loss_penalty, the
    #: measured state) as mutable Params, so a built instance takes new values (opf.persistent)
    mutable: bool = False

    def __post_init__(self):
        if self.initial_state not in INITIAL_STATES:
            raise ValueError(f"initial_state must be one of {INITIAL_STATES}, not {self.initial_state!r}")
        if self.discretization not in DISCRETIZATIONS:
            raise ValueError(f"discretization must be one of {DISCRETIZATIONS}, not {self.discretization!r}")
        if self.formulation not in FORMULATIONS:
            raise ValueError(f"formulation must be one of {FORMULATIONS}, not {self.formulation!r}")
        if self.fast_grid not in FAST_GRIDS:
            raise ValueError(f"fast_grid must be one of {FAST_GRIDS}, not {self.fast_grid!r}")
        if self.prime_mover_band and self.initial_state != "measured":
            raise ValueError("prime_mover_band is for a measured initial state (initial_state='measured')")


def build_model(options: ModelOptions | None = None) -> pyo.AbstractModel:
    """The LP of Section III: problem (21) with the linearized cost (22)-(24)."""
    o = options or ModelOptions()
    m = pyo.AbstractModel(name="dynamics-aware OPF" if o.dynamics else "standard OPF")
    add_sets(m)
    add_params(m, o)
    add_network_variables(m, o)  # Eqs. (5)-(7), (11), (13) as bounds
    add_generator_variables(m, o)  # Eqs. (17), (21e), (24) as bounds
    add_line_flows(m, o)  # Eqs. (3)-(4) (compact: with the limits (5)-(6))
    add_apparent_power_limits(m)  # Eq. (6S), beyond the paper
    add_line_losses(m, o)  # Eqs. (8)-(13)
    add_load_shedding(m)  # Eq. (S1), beyond the paper (contingency scenarios only)
    add_storage(m, o)  # Eqs. (B1)-(B6), beyond the paper (batteries with fast frequency response)
    add_nodal_balances(m)  # Eqs. (14)-(15)
    add_generator_output(m, o)  # Eq. (16) (compact: with the limits (17))
    add_reduced_network(m)  # Eq. (R1), the reduced fast grid (no row in the paper's formulation)
    if o.dynamics:
        add_swing_dynamics(m, o)  # Eqs. (21b)-(21d)
    add_frequency_split(m)  # Eq. (21e)
    add_reference_and_initial_state(m, o)  # Eq. (21f) and the synchronous steady state at t0
    add_generator_cost(m, o)  # Eqs. (22)-(23)
    add_objective(m)  # Eq. (21a)
    return m


# ----------------------------------------------------------------------------- sets and data


def add_sets(m):
    """The paper's sets N, E, G, S, H, T^D, T^S and derived incidence sets."""
    m.N = pyo.Set(ordered=True, doc="N: buses")
    m.E = pyo.Set(ordered=True, doc="E: lines (i, j)")
    m.G = pyo.Set(ordered=True, doc="G: online generators")
    m.S = pyo.Set(ordered=True, within=pyo.PositiveIntegers, doc="S: loss-linearization segments")
    m.H = pyo.Set(ordered=True, within=pyo.PositiveIntegers, doc="H: cost-linearization segments")
    m.TD = pyo.Set(ordered=True, within=pyo.NonNegativeIntegers, doc="T^D: fast steps t0 + k dt^D")
    m.TS = pyo.Set(ordered=True, within=pyo.NonNegativeIntegers, doc="T^S: set-point intervals t0 + n dt^S")
    m.B = pyo.Set(ordered=True, doc="B: batteries in service (beyond the paper; empty in the standard OPF)")


def add_params(m, o: ModelOptions):
    """Params named as the workbook's columns (per-unit), plus the quantities derived before the model."""
    m.S_base = pyo.Param(within=pyo.PositiveReals, doc="system power base [MVA]")
    m.omega_s = pyo.Param(within=pyo.PositiveReals, doc="synchronous speed 2 pi f_nom [rad/s]")
    m.dt_D = pyo.Param(within=pyo.PositiveReals, doc="fast step dt^D [s]")
    mut = o.mutable
    m.kappa = pyo.Param(within=pyo.NonNegativeReals, mutable=mut, doc="penalty factor of (21a) [$/(pu s)]")
    m.band_price = pyo.Param(within=pyo.NonNegativeReals, default=0.0,
                             doc="Eq. (M1) price of P_m outside its range [$/h per pu] (params.band_price)")
    # always mutable: the cold solve loop's penalty repair sets it in the built LP (opf.problem.ColdEngine)
    m.loss_penalty = pyo.Param(within=pyo.NonNegativeReals, default=0.0, mutable=True,
                               doc="weight on modelled losses that keeps the loss relaxation exact [$/(pu s)]")
    m.ref_gen = pyo.Param(within=m.G, doc="generator of the reference angle (21f)")
    # buses
    m.V_min = pyo.Param(m.N, doc="Eq. (7) lower voltage limit [pu]")
    m.V_max = pyo.Param(m.N, doc="Eq. (7) upper voltage limit [pu]")
    m.G_s = pyo.Param(m.N, default=0.0, doc="Eq. (14) bus shunt conductance, power drawn at V = 1 [pu]")
    m.B_s = pyo.Param(m.N, default=0.0, doc="Eq. (15) bus shunt susceptance, reactive power injected at V = 1 [pu]")
    # lines
    m.from_bus = pyo.Param(m.E, within=m.N, doc="sending bus i of (i, j)")
    m.to_bus = pyo.Param(m.E, within=m.N, doc="receiving bus j of (i, j)")
    m.g_ij = pyo.Param(m.E, doc="series conductance Re 1/(r + jx) [pu]")
    m.b_ij = pyo.Param(m.E, doc="series susceptance Im 1/(r + jx) [pu] (negative)")
    m.b_sh = pyo.Param(m.E, doc="shunt susceptance at each end [pu]")
    m.tap = pyo.Param(m.E, default=1.0, doc="Eqs. (3)-(4) off-nominal ratio at the sending end, V_i' = V_i / tap")
    m.shift = pyo.Param(m.E, default=0.0, doc="Eqs. (3)-(4) phase shift at the sending end, theta_i' = theta_i - shift [rad]")
    m.P_ij_max = pyo.Param(m.E, default=INF, doc="Eq. (5) active-flow limit [pu]")
    m.Q_ij_max = pyo.Param(m.E, default=INF, doc="Eq. (6) reactive-flow limit [pu]")
    m.S_ij_max = pyo.Param(m.E, default=INF, doc="Eq. (6S) apparent-power limit at either end [pu]")
    m.E_S = pyo.Set(within=m.E, ordered=True, initialize=lambda m: [e for e in m.E if m.S_ij_max[e] != INF],
                    doc="lines with an apparent-power limit")
    m.S_side = pyo.Set(ordered=True, within=pyo.NonNegativeIntegers, doc="sides n of the polygon of Eq. (6S)")
    m.E_dV = pyo.Set(within=m.E, ordered=True, doc="lossy lines whose loss has the voltage-difference term (8V)")
    m.u_bar = pyo.Param(m.E_dV, doc="Eq. (8V) end of the domain of |dV_i' - dV_j| [pu]")
    m.alpha_V = pyo.Param(m.E_dV, m.S, doc="Eq. (8V) slope of the chord of g u^2 on segment s [pu/pu]")
    m.loss_V_icpt = pyo.Param(m.E_dV, m.S, doc="Eq. (8V) intercept of that chord [pu]")
    m.seg_width = pyo.Param(m.E, m.S, doc="Eq. (13) width theta_hat_s - theta_hat_{s-1} [rad]")
    m.alpha = pyo.Param(m.E, m.S, doc="Eq. (9) loss slope g (theta_hat_s + theta_hat_{s-1}) [pu/rad]")
    m.loss_icpt = pyo.Param(m.E, m.S, doc="Eq. (9) intercept of the chord of segment s, g theta_hat_{s-1}^2 - "
                                         "alpha_s theta_hat_{s-1} = -g theta_hat_s theta_hat_{s-1} [pu]")
    m.theta_bar = pyo.Param(m.E, doc="Eq. (13) end of the loss-linearization domain theta_hat_S [rad]")
    m.E_out = pyo.Set(m.N, within=m.E, initialize=_incidence("from_bus", "E"), doc="lines (i, j) leaving bus i")
    m.E_in = pyo.Set(m.N, within=m.E, initialize=_incidence("to_bus", "E"),
                     doc="lines (j, i) entering bus i (their P_ji end is at i)")
    # generators
    m.bus = pyo.Param(m.G, within=m.N, doc="bus of generator g")
    m.G_at = pyo.Set(m.N, within=m.G, initialize=_incidence("bus", "G"), doc="G_i: generators at bus i")
    for name, doc in (("P_g_min", "Eq. (17)/(23) minimum output [pu]"), ("P_g_max", "Eq. (17)/(24) maximum output [pu]"),
                      ("Q_g_min", "Eq. (17) minimum reactive output [pu]"), ("Q_g_max", "Eq. (17) maximum reactive output [pu]"),
                      ("X_g", "Eq. (16) reactance [pu]"), ("M", "Table I inertia M [s]"), ("D", "Table I damping [pu]"),
                      ("tau", "Table I governor time constant [s]"), ("inv_R", "Table I inverse droop 1/R [pu]"),
                      ("a", "Table II a [$/MW^2h]"), ("b", "Table II b [$/MWh]"), ("c", "Table II c [$/h]"),
                      ("C_min", "cost at P_g_min [$/h]")):
        setattr(m, name, pyo.Param(m.G, doc=doc))
    m.P_seg = pyo.Param(m.G, m.H, doc="Eq. (24) segment width P_hat_h - P_hat_{h-1} [pu]")
    m.beta = pyo.Param(m.G, m.H, doc="Eq. (22) cost slope of segment h [$/h per pu]")
    m.G_P = pyo.Set(within=m.G, ordered=True, initialize=lambda m: [g for g in m.G if m.P_g_max[g] > m.P_g_min[g]],
                    doc="units with an active range P_min < P_max (Eq. (17) on P^e; a synchronous condenser has none)")
    m.GH = pyo.Set(within=m.G * m.H, ordered=True,
                   initialize=lambda m: [(g, h) for g in m.G for h in m.H if m.P_seg[g, h] > 0],
                   doc="Eq. (24) the cost segments of non-zero width (a unit without active range has none)")
    # time
    m.t = pyo.Param(m.TD, doc="time of fast step k [s]")
    m.ts_of = pyo.Param(m.TD, within=m.TS, doc="set-point interval t' of T^S containing fast step t")
    m.P_d = pyo.Param(m.N, m.TD, default=0.0, mutable=mut, doc="active load at bus i, step t [pu] (events applied)")
    m.Q_d = pyo.Param(m.N, m.TD, default=0.0, mutable=mut, doc="reactive load at bus i, step t [pu]")
    # the measured state at t0 (initial_state = "measured"; unused in the steady state)
    m.dw_0 = pyo.Param(m.G, default=0.0, mutable=mut, doc="measured frequency deviation at t0 [pu]")
    m.delta_0 = pyo.Param(m.G, default=0.0, mutable=mut, doc="measured rotor angle at t0, any common frame [rad]")
    m.P_m_0 = pyo.Param(m.G, default=0.0, mutable=mut, doc="measured mechanical power at t0 [pu]")
    m.TD_step = pyo.Set(within=m.TD, ordered=True, initialize=lambda m: list(m.TD)[:-1],
                        doc="fast steps with a successor in T^D (dynamics run up to T - dt^D)")
    m.TD_next = pyo.Param(m.TD_step, within=m.TD, initialize=lambda m, k: m.TD.next(k),
                          doc="the fast step t + dt^D after t")
    # the network's steps (opf.fast_grid): every fast step as the paper states it, or the few of the
    # reduced fast grid with (R1) on the others
    reduced = o.fast_grid == "reduced"
    m.TN = pyo.Set(within=m.TD, ordered=True, initialize=None if reduced else (lambda m: list(m.TD)),
                   doc="T^N: the steps the network (3)-(17) is stated on (T^D, or the reduced fast grid's)")
    m.TR = pyo.Set(within=m.TD, ordered=True, initialize=None if reduced else [],
                   doc="T^R = T^D - T^N: the steps of Eq. (R1) (none in the paper's formulation)")
    m.anchor = pyo.Param(m.TR, within=m.TN, doc="Eq. (R1) the network step a(t) a step's P^e is stated around")
    m.net_weight = pyo.Param(m.TN, default=1, doc="fast steps whose losses a network step stands for (Eq. (21a))")
    sens = reduced or (o.discretization in CONTINUOUS_AT_EVENTS and o.dynamics)  # (R1), (R2) read the sensitivities
    m.N_P = pyo.Set(within=m.N, ordered=True, initialize=None if sens else [],
                    doc="Eq. (R1) buses whose active injection changes over the horizon")
    m.N_Q = pyo.Set(within=m.N, ordered=True, initialize=None if sens else [],
                    doc="Eq. (R1) buses whose reactive injection changes over the horizon")
    m.T_jump = pyo.Set(within=m.TD, ordered=True, initialize=None if sens else [],
                       doc="Eq. (R2) steps whose loads differ from the step before's (or where shedding starts)")
    m.K_fg = pyo.Param(m.G, m.G, default=0.0, doc="Eq. (R1) dP^e_g / d(delta_h) through the network [pu/rad]")
    m.LP_fg = pyo.Param(m.G, m.N, default=0.0, doc="Eq. (R1), (R2) dP^e_g / dP^inj_i through the network [-]")
    m.LQ_fg = pyo.Param(m.G, m.N, default=0.0, doc="Eq. (R1), (R2) dP^e_g / dQ^inj_i through the network [-]")


def _incidence(end: str, over: str):
    """Initializer of an incidence set indexed by bus: the members of ``over`` whose Param ``end``
    is that bus, in one pass over ``over`` (not one scan per bus)."""

    def init(m):
        out = {i: [] for i in m.N}
        param = getattr(m, end)
        for x in getattr(m, over):
            out[param[x]].append(x)
        return out

    return init


def _compact(o: ModelOptions) -> bool:
    return o.formulation == "compact"


def _P_e_variable(o: ModelOptions) -> bool:
    """P^e a variable (the paper's formulation; the reduced fast grid, whose (R1) states it on the
    steps without a network) or the compact formulation's Expression (16)."""
    return not _compact(o) or o.fast_grid == "reduced"


def _bounds(lo, hi):
    return (None if lo == -INF else lo, None if hi == INF else hi)


def add_network_variables(m, o: ModelOptions):
    """Bus and line variables; the box constraints (5)-(7), (11) and (13) are their bounds.

    compact: P_ij, P_ji, Q_ij, Q_ji are Expressions of theta and dV (:func:`add_line_flows`), the
    segments vartheta and theta^+/- give way to |theta_ij| <= theta_bar_ij (:func:`add_line_losses`)."""
    m.theta = pyo.Var(m.N, m.TN, doc="bus voltage angle theta_i [rad]")
    m.dV = pyo.Var(m.N, m.TN, bounds=lambda m, i, k: (m.V_min[i] - 1.0, m.V_max[i] - 1.0),
                   doc="Eq. (7) voltage magnitude deviation dV_i, V_min - 1 <= dV <= V_max - 1 [pu]")
    if not _compact(o):
        flow_p = lambda m, e, k: _bounds(-m.P_ij_max[e], m.P_ij_max[e])  # noqa: E731
        flow_q = lambda m, e, k: _bounds(-m.Q_ij_max[e], m.Q_ij_max[e])  # noqa: E731
        m.P_ij = pyo.Var(m.E, m.TN, bounds=flow_p, doc="Eq. (5) active flow at the sending end [pu]")
        m.P_ji = pyo.Var(m.E, m.TN, bounds=flow_p, doc="Eq. (5) active flow at the receiving end [pu]")
        m.Q_ij = pyo.Var(m.E, m.TN, bounds=flow_q, doc="Eq. (6) reactive flow at the sending end [pu]")
        m.Q_ji = pyo.Var(m.E, m.TN, bounds=flow_q, doc="Eq. (6) reactive flow at the receiving end [pu]")
        m.theta_pos = pyo.Var(m.E, m.TN, within=pyo.NonNegativeReals, doc="Eq. (11) theta_ij^+ >= 0 [rad]")
        m.theta_neg = pyo.Var(m.E, m.TN, within=pyo.NonNegativeReals, doc="Eq. (11) theta_ij^- >= 0 [rad]")
        m.vartheta = pyo.Var(m.E, m.S, m.TN, bounds=lambda m, e, s, k: (0.0, m.seg_width[e, s]),
                             doc="Eq. (13) loss-segment variable 0 <= vartheta_ij,s <= width [rad]")
        m.P_loss = pyo.Var(m.E, m.TN, doc="Eq. (10) linearized line loss [pu]")
        _add_voltage_loss_variables(m, o)
        return

    m.theta_abs = pyo.Var(m.E, m.TN, bounds=lambda m, e, k: (0.0, m.theta_bar[e] if m.g_ij[e] != 0 else None),
                          doc="Eqs. (11)-(13) |theta_ij| <= theta_bar_ij (epigraph of the absolute value; a "
                              "lossless line has no loss domain, so no cap) [rad]")
    # the segments cap the loss at sum_s alpha_s width_s = g theta_bar^2 (Eqs. (9), (13)); the cuts
    # bound it from below only, so the cap is kept as a bound: without it, and with loss_penalty = 0,
    # the LP could burn power in the lines beyond what the paper's formulation allows
    m.P_loss = pyo.Var(m.E, m.TN, bounds=lambda m, e, k: (None, m.g_ij[e] * (
        m.theta_bar[e] ** 2 + (m.u_bar[e] ** 2 if e in m.E_dV else 0.0))),
                       doc="Eqs. (10), (13) linearized line loss, epigraph of the segments' cuts, <= g theta_bar^2 "
                           "(+ g u_bar^2 with the term (8V)) [pu]")
    _add_voltage_loss_variables(m, o)


def _add_voltage_loss_variables(m, o: ModelOptions):
    """Eq. (8V)'s variables, on the lines of E_dV only (none unless ``loss_terms = theta+dV``)."""
    m.u_abs = pyo.Var(m.E_dV, m.TN, bounds=lambda m, e, k: (0.0, m.u_bar[e]),
                      doc="Eq. (8V) |dV_i' - dV_j| <= u_bar (epigraph of the absolute value) [pu]")
    m.P_loss_V = pyo.Var(m.E_dV, m.TN, doc="Eq. (8V) the loss's voltage-difference term g (dV_i' - dV_j)^2, "
                                           "piecewise linear [pu]")


def add_generator_variables(m, o: ModelOptions):
    """Generator variables; (17), (24) and the signs of (21e) are their bounds.

    Beyond the paper, for a unit without active range (P_min = P_max, a synchronous condenser at 0;
    not in G_P): (17) does not bound its P^e, which is what its inertia gives after an event (its P_m
    stays at P_min by (23)); as printed, (17) would pin its rotor to its bus's angle at every fast step
    (P^e = 0), and a 1 kW range in its place leaves the interior point an LP it cannot finish
    (docs/decisions.md).  Its (24) segments have zero width and are left out (GH).

    compact: P^e, Q^e are the Expressions (16) of the rotor angle and EMF, declared here with the
    variables they replace (an AbstractModel constructs components in declaration order, and the
    balances (14)-(15) read them); their limits (17) are rows (:func:`add_generator_output`)."""
    limits = o.electrical_limits
    if _P_e_variable(o):
        m.P_e = pyo.Var(m.G, m.TD, bounds=lambda m, g, k: (m.P_g_min[g], m.P_g_max[g]) if limits and g in m.G_P
                        else (None, None), doc="Eq. (17) electrical active output P^e_g [pu] (bounded on G_P)")
    if not _compact(o):
        m.Q_e = pyo.Var(m.G, m.TN, bounds=lambda m, g, k: (m.Q_g_min[g], m.Q_g_max[g]),
                        doc="Eq. (17) electrical reactive output Q^e_g [pu]")
    m.delta = pyo.Var(m.G, m.TD, doc="rotor angle delta_g [rad]")
    m.dE = pyo.Var(m.G, doc="EMF magnitude deviation dE_g, constant over the horizon (classical machine) [pu]")
    m.dw = pyo.Var(m.G, m.TD, doc="frequency deviation dw_g [pu of omega_s]")
    m.dw_pos = pyo.Var(m.G, m.TD, within=pyo.NonNegativeReals, doc="Eq. (21e) dw^+ >= 0")
    m.dw_neg = pyo.Var(m.G, m.TD, within=pyo.NonNegativeReals, doc="Eq. (21e) dw^- >= 0")
    if _compact(o):
        if not _P_e_variable(o):
            m.P_e = pyo.Expression(m.G, m.TD, rule=lambda m, g, k: (m.delta[g, k] - m.theta[m.bus[g], k]) / m.X_g[g],
                                   doc="Eq. (16) active output behind X_g, P^e = (delta - theta_i) / X_g [pu]")
        m.Q_e = pyo.Expression(m.G, m.TN, rule=lambda m, g, k: (m.dE[g] - m.dV[m.bus[g], k]) / m.X_g[g],
                               doc="Eq. (16) reactive output behind X_g, Q^e = (dE - dV_i) / X_g [pu]")
    m.P_m = pyo.Var(m.G, m.TD, doc="mechanical power P^m_g [pu]")
    m.p_m = pyo.Var(m.GH, m.TD, bounds=lambda m, g, h, k: (0.0, m.P_seg[g, h]),
                    doc="Eq. (24) cost-segment variable 0 <= p^m_g,h <= width [pu], on the segments of non-zero width")
    m.P_r = pyo.Var(m.G, m.TS, doc="set-point P^r_g, constant over each interval of T^S [pu]")


# ----------------------------------------------------------------------------- the families


def add_line_flows(m, o: ModelOptions):
    """Eqs. (3)-(4), the linearized flows, at both ends of each line (i, j):

    P_ij = (dV_i - dV_j) g_ij - b_ij theta_ij,
    Q_ij = -(1 + 2 dV_i) b_ij^sh - (dV_i - dV_j) b_ij - g_ij theta_ij,

    and P_ji, Q_ji the same with i and j swapped (theta_ji = -theta_ij).

    compact: the four flows are Expressions, and the limits (5)-(6) rows on them (P_ji = -P_ij,
    so one row bounds both ends' active flow; a line without a limit has no row).
    """

    # written out as sums of coefficient x variable (Pyomo compiles those ~3x faster than g (dV_i - dV_j));
    # with a transformer, dV_i' = dV_i / tap + (1 / tap - 1) and theta_ij' = theta_ij - shift: the
    # constants are added only where they are not 0, so a line is stated exactly as before
    def p_ij_expr(m, e, k):  # (dV_i' - dV_j) g - b theta_ij'
        i, j, g, b, c0, phi = _ends(m, e)
        return _plus(g / m.tap[e] * m.dV[i, k] - g * m.dV[j, k] - b * m.theta[i, k] + b * m.theta[j, k],
                     g * c0 + b * phi)

    def p_ji_expr(m, e, k):  # (dV_j - dV_i') g + b theta_ij'
        i, j, g, b, c0, phi = _ends(m, e)
        return _plus(-g / m.tap[e] * m.dV[i, k] + g * m.dV[j, k] + b * m.theta[i, k] - b * m.theta[j, k],
                     -g * c0 - b * phi)

    def q_ij_expr(m, e, k):  # -(1 + 2 dV_i') b_sh - (dV_i' - dV_j) b - g theta_ij'
        i, j, g, b, c0, phi = _ends(m, e)
        sh = m.b_sh[e]
        return _plus(-sh - (2 * sh + b) / m.tap[e] * m.dV[i, k] + b * m.dV[j, k] - g * m.theta[i, k]
                     + g * m.theta[j, k], -(2 * sh + b) * c0 + g * phi)

    def q_ji_expr(m, e, k):  # -(1 + 2 dV_j) b_sh + (dV_i' - dV_j) b + g theta_ij'
        i, j, g, b, c0, phi = _ends(m, e)
        sh = m.b_sh[e]
        return _plus(-sh + b / m.tap[e] * m.dV[i, k] - (2 * sh + b) * m.dV[j, k] + g * m.theta[i, k]
                     - g * m.theta[j, k], b * c0 - g * phi)

    if not _compact(o):
        m.eq_P_ij = pyo.Constraint(m.E, m.TN, rule=lambda m, e, k: m.P_ij[e, k] == p_ij_expr(m, e, k),
                                   doc="Eq. (3) active flow at the sending end")
        m.eq_P_ji = pyo.Constraint(m.E, m.TN, rule=lambda m, e, k: m.P_ji[e, k] == p_ji_expr(m, e, k),
                                   doc="Eq. (3) active flow at the receiving end (i, j swapped)")
        m.eq_Q_ij = pyo.Constraint(m.E, m.TN, rule=lambda m, e, k: m.Q_ij[e, k] == q_ij_expr(m, e, k),
                                   doc="Eq. (4) reactive flow at the sending end")
        m.eq_Q_ji = pyo.Constraint(m.E, m.TN, rule=lambda m, e, k: m.Q_ji[e, k] == q_ji_expr(m, e, k),
                                   doc="Eq. (4) reactive flow at the receiving end (i, j swapped)")
        return

    m.P_ij = pyo.Expression(m.E, m.TN, rule=p_ij_expr, doc="Eq. (3) active flow at the sending end [pu]")
    m.P_ji = pyo.Expression(m.E, m.TN, rule=p_ji_expr,
                            doc="Eq. (3) active flow at the receiving end (i, j swapped) [pu]")
    m.Q_ij = pyo.Expression(m.E, m.TN, rule=q_ij_expr, doc="Eq. (4) reactive flow at the sending end [pu]")
    m.Q_ji = pyo.Expression(m.E, m.TN, rule=q_ji_expr,
                            doc="Eq. (4) reactive flow at the receiving end (i, j swapped) [pu]")

    def limit(flow: str, cap: str):
        def rule(m, e, k):
            c = getattr(m, cap)[e]
            return pyo.Constraint.Skip if c == INF else (-c, getattr(m, flow)[e, k], c)
        return rule

    m.ineq_P_ij = pyo.Constraint(m.E, m.TN, rule=limit("P_ij", "P_ij_max"),
                                 doc="Eq. (5) |P_ij| = |P_ji| <= P_ij_max (Eq. (3): P_ji = -P_ij)")
    m.ineq_Q_ij = pyo.Constraint(m.E, m.TN, rule=limit("Q_ij", "Q_ij_max"), doc="Eq. (6) |Q_ij| <= Q_ij_max")
    m.ineq_Q_ji = pyo.Constraint(m.E, m.TN, rule=limit("Q_ji", "Q_ij_max"), doc="Eq. (6) |Q_ji| <= Q_ij_max")


def _ends(m, e):
    """i, j, g_ij, b_ij, and the transformer's constants 1 / tap - 1 and shift of line e."""
    return m.from_bus[e], m.to_bus[e], m.g_ij[e], m.b_ij[e], 1.0 / m.tap[e] - 1.0, m.shift[e]


def _plus(expr, const):
    return expr + const if const != 0 else expr


def add_apparent_power_limits(m):
    """Eq. (6S) (beyond the paper): P^2 + Q^2 <= S_ij_max^2 at both ends of a line with a rating, as
    the regular polygon of ``S_sides`` sides circumscribing the circle,
    cos(2 pi n / S_sides) P + sin(2 pi n / S_sides) Q <= S_ij_max, n = 0 .. S_sides - 1,
    an outer approximation: it admits at most 1 / cos(pi / S_sides) - 1 more than the rating (2.0 % at
    16 sides) and cuts nothing the circle allows (docs/model.md)."""
    n = lambda m: len(m.S_side)  # noqa: E731

    def side(flow_p, flow_q):
        def rule(m, e, s, k):
            a = 2.0 * math.pi * s / n(m)
            return math.cos(a) * getattr(m, flow_p)[e, k] + math.sin(a) * getattr(m, flow_q)[e, k] <= m.S_ij_max[e]
        return rule

    m.ineq_S_ij = pyo.Constraint(m.E_S, m.S_side, m.TN, rule=side("P_ij", "Q_ij"),
                                 doc="Eq. (6S) apparent power at the sending end inside the polygon")
    m.ineq_S_ji = pyo.Constraint(m.E_S, m.S_side, m.TN, rule=side("P_ji", "Q_ji"),
                                 doc="Eq. (6S) apparent power at the receiving end inside the polygon")


def add_line_losses(m, o: ModelOptions):
    """Eqs. (8)-(13): the loss g_ij theta_ij^2 (8) as a piecewise-linear function of |theta_ij|:

    P_loss = sum_s alpha_s vartheta_s (10), theta_ij = theta^+ - theta^- (11),
    sum_s vartheta_s = theta^+ + theta^- (12), 0 <= vartheta_s <= width_s (13, bounds),
    with the slopes alpha of Eq. (9) computed before the model.

    compact: the same convex function as its epigraph, one cut per segment on
    theta_abs >= |theta_ij| (11)-(12), theta_abs <= theta_bar_ij (13):
    P_loss >= g theta_hat_{s-1}^2 + alpha_s (theta_abs - theta_hat_{s-1}) for s in S (9)-(10), i.e.
    P_loss - alpha_s theta_abs >= loss_icpt_s (rows are written as sums of coefficient x variable
    throughout: Pyomo compiles them ~3x faster than nested products).
    Like the segments, the cuts bound P_loss from below only; loss_penalty keeps it on the
    function at the optimum (docs/decisions.md).

    A lossless line (r = 0, g_ij = 0) has P_loss = 0 whatever its angle, so its loss domain is not
    imposed (no Eq. (12) row, no theta_bar cap): the domain would otherwise be a hidden limit on the
    angle, hence the flow, of a branch with no loss to model (a transformer, a bus tie).

    With a transformer the angle across the series branch is theta_ij' = theta_ij - shift_ij.  With
    ``loss_terms = theta+dV`` the loss of a lossy line also holds Eq. (8V) (:func:`add_voltage_loss`).
    """
    add_voltage_loss(m, o)
    def loss(m, e, k):
        if m.g_ij[e] == 0:
            return 0.0
        pwl = sum(m.alpha[e, s] * m.vartheta[e, s, k] for s in m.S)
        return pwl + m.P_loss_V[e, k] if e in m.E_dV else pwl

    if not _compact(o):
        m.eq_loss = pyo.Constraint(
            m.E, m.TN, rule=lambda m, e, k: m.P_loss[e, k] == loss(m, e, k),
            doc="Eq. (10) piecewise-linear loss (slopes of Eq. (9)), plus (8V) where it applies; 0 on a lossless line")
        m.eq_theta_split = pyo.Constraint(
            m.E, m.TN,
            rule=lambda m, e, k: _plus(m.theta[m.from_bus[e], k] - m.theta[m.to_bus[e], k], -m.shift[e])
            == m.theta_pos[e, k] - m.theta_neg[e, k],
            doc="Eq. (11) theta_ij' = theta_ij - shift = theta^+ - theta^-")
        m.eq_loss_segments = pyo.Constraint(
            m.E, m.TN, rule=lambda m, e, k: (pyo.Constraint.Skip if m.g_ij[e] == 0 else
                                             sum(m.vartheta[e, s, k] for s in m.S) == m.theta_pos[e, k] + m.theta_neg[e, k]),
            doc="Eq. (12) segments add up to |theta_ij| (not on a lossless line: no loss, so no loss domain to cap "
                "its angle)")
        return

    def theta_ij(m, e, k):
        return m.theta[m.from_bus[e], k] - m.theta[m.to_bus[e], k]

    m.ineq_theta_abs_pos = pyo.Constraint(
        m.E, m.TN, rule=lambda m, e, k: _plus(m.theta_abs[e, k] - theta_ij(m, e, k), m.shift[e]) >= 0.0,
        doc="Eqs. (11)-(12) theta_abs >= theta_ij' = theta_ij - shift")
    m.ineq_theta_abs_neg = pyo.Constraint(
        m.E, m.TN, rule=lambda m, e, k: _plus(m.theta_abs[e, k] + theta_ij(m, e, k), -m.shift[e]) >= 0.0,
        doc="Eqs. (11)-(12) theta_abs >= -theta_ij'")

    def cut(m, e, s, k):
        if m.g_ij[e] == 0 and s != m.S.first():  # a lossless line: every cut is P_loss >= 0, keep one
            return pyo.Constraint.Skip
        body = m.P_loss[e, k] - m.alpha[e, s] * m.theta_abs[e, k]
        return (body - m.P_loss_V[e, k] if e in m.E_dV else body) >= m.loss_icpt[e, s]

    m.ineq_loss = pyo.Constraint(
        m.E, m.S, m.TN, rule=cut,
        doc="Eq. (10) piecewise-linear loss as its epigraph, one cut per segment (slopes of Eq. (9))")


def add_voltage_loss(m, o: ModelOptions):
    """Eq. (8V) (beyond the paper, ``loss_terms = theta+dV``): the series loss of a line is
    g ((V_i' - V_j)^2 + V_i' V_j theta'^2) ~ g (u^2 + theta'^2) with u = dV_i' - dV_j; Eq. (8) keeps
    only g theta'^2.  The voltage term, convex like the angle term, is linearized the same way, by
    chords of g u^2 on S equal segments of [0, u_bar] (slopes alpha_V, intercepts loss_V_icpt,
    computed before the model), as the epigraph of one cut per segment on u_abs >= |u|:
    P_loss_V - alpha_V_s u_abs >= loss_V_icpt_s.  P_loss_V enters Eq. (10)'s P_loss.  Without it the
    LP moves power through voltage differences across resistive lines at no modelled loss (r/x > 1)."""
    def u(m, e, k):
        i, j, _, _, c0, _ = _ends(m, e)
        return _plus(m.dV[i, k] / m.tap[e] - m.dV[j, k], c0)

    m.ineq_u_abs_pos = pyo.Constraint(m.E_dV, m.TN, rule=lambda m, e, k: m.u_abs[e, k] - u(m, e, k) >= 0.0,
                                      doc="Eq. (8V) u_abs >= dV_i' - dV_j")
    m.ineq_u_abs_neg = pyo.Constraint(m.E_dV, m.TN, rule=lambda m, e, k: m.u_abs[e, k] + u(m, e, k) >= 0.0,
                                      doc="Eq. (8V) u_abs >= -(dV_i' - dV_j)")
    m.ineq_loss_V = pyo.Constraint(
        m.E_dV, m.S, m.TN,
        rule=lambda m, e, s, k: m.P_loss_V[e, k] - m.alpha_V[e, s] * m.u_abs[e, k] >= m.loss_V_icpt[e, s],
        doc="Eq. (8V) the voltage-difference loss above its chords, one cut per segment")


def add_load_shedding(m):
    """Eq. (S1) (beyond the paper): under-frequency load shedding as a priced last resort, in a
    contingency scenario (mgdispatch.opf.security; the set L_shed is empty elsewhere, and then no row
    or term changes).  A sheddable load l (loads.shed_max > 0) may lose

    0 <= P_shed_l <= shed_max_l P^d_l,  from the step shed_from on (the event plus ufls_delay),

    one amount for the rest of the horizon (a preferential trip disconnects a feeder once); its
    reactive load falls in proportion, Q_shed = (Q^d_l / P^d_l) P_shed.  The shed energy costs
    voll_l per pu s, the ``shed_cost`` Expression of the objective (21a)."""
    m.L_shed = pyo.Set(ordered=True, doc="loads that under-frequency load shedding may disconnect")
    m.shed_bus = pyo.Param(m.L_shed, within=m.N, doc="bus of sheddable load l")
    m.P_shed_max = pyo.Param(m.L_shed, within=pyo.NonNegativeReals, doc="Eq. (S1) shed_max x P^d of load l [pu]")
    m.shed_q = pyo.Param(m.L_shed, doc="Q^d / P^d of load l: its reactive load falls in proportion [-]")
    m.voll = pyo.Param(m.L_shed, within=pyo.NonNegativeReals, doc="value of lost load of l [$/(pu s)]")
    m.shed_from = pyo.Param(within=pyo.NonNegativeIntegers, default=0, doc="first fast step shedding acts on")
    m.L_shed_at = pyo.Set(m.N, within=m.L_shed, initialize=_incidence("shed_bus", "L_shed"),
                          doc="sheddable loads at bus i")
    m.P_shed = pyo.Var(m.L_shed, bounds=lambda m, l: (0.0, m.P_shed_max[l]),
                       doc="Eq. (S1) active load shed from step shed_from on [pu]")
    # the shed energy at its value of lost load (0, and not in the objective, without L_shed)
    m.shed_cost = pyo.Expression(rule=lambda m: m.dt_D * sum(1 for k in m.TD if k >= m.shed_from) * sum(
        m.voll[l] * m.P_shed[l] for l in m.L_shed), doc="Eq. (S1) shed energy times its value of lost load [$]")


def _shed_at(m, i, k, active: bool):
    """The load shed at bus i at step k (Eq. (S1)), active or reactive, or None where no load may
    be shed (the balances are then stated exactly as without the family)."""
    if not m.L_shed_at[i] or k < m.shed_from:
        return None
    if active:
        return sum(m.P_shed[l] for l in m.L_shed_at[i])
    return sum(m.shed_q[l] * m.P_shed[l] for l in m.L_shed_at[i])


def add_storage(m, o: ModelOptions):
    """Eqs. (B1)-(B6), batteries behind converters (beyond the paper; docs/model.md, "Storage"):

    P_b = P_dis - P_ch,  0 <= P_dis <= P_dis_max,  0 <= P_ch <= P_ch_max           (B1)
    tau_b (P_b[t+1] - P_b[t]) = dt (P_b_r[t'] - K_b dw_coi - P_b) - M_b (dw_coi[t+1] - dw_coi[t])  (B2)
    SoC[t+1] - SoC[t] = -dt (P_dis / eta_dis - eta_ch P_ch) / E_max,  SoC_min <= SoC <= SoC_max  (B3)
    P_b(t0) = P_b_r(t0), SoC(t0) = SoC_0 (steady; measured: P_b(t0) = P_b_0)       (B4)
    SoC(T) >= SoC_0 (at_least_initial), = SoC_0 (equal_initial), or free           (B5)
    storage_cost = dt sum throughput_cost (P_dis + P_ch)                            (B6)

    (B2) is the converter's control law: droop K_b and virtual inertia M_b on the centre-of-inertia
    frequency deviation dw_coi = sum_g M_g dw_g / sum_g M_g (the LP has no bus frequency), through
    the lag tau_b, around a set-point P_b_r held over each interval of T^S as the generators' P_r;
    its right-hand side reads step t + dt as (21c)-(21d) do (backward Euler; t with the
    ``explicit`` and ``symplectic`` discretizations).  (B3) reads the same step.  P_b enters the nodal balance (14) at
    the battery's bus.  With B empty every family is empty and the LP is stated exactly as without it."""
    mut = o.mutable
    m.bus_b = pyo.Param(m.B, within=m.N, doc="bus of battery b")
    m.B_at = pyo.Set(m.N, within=m.B, initialize=_incidence("bus_b", "B"), doc="B_i: batteries at bus i")
    m.P_dis_max = pyo.Param(m.B, within=pyo.NonNegativeReals, doc="Eq. (B1) largest discharge [pu]")
    m.P_ch_max = pyo.Param(m.B, within=pyo.NonNegativeReals, doc="Eq. (B1) largest charge [pu]")
    m.E_max = pyo.Param(m.B, within=pyo.PositiveReals, doc="Eq. (B3) energy capacity [pu s]")
    m.SoC_min = pyo.Param(m.B, doc="Eq. (B3) lowest state of charge [-]")
    m.SoC_max = pyo.Param(m.B, doc="Eq. (B3) highest state of charge [-]")
    m.SoC_0 = pyo.Param(m.B, mutable=mut, doc="Eq. (B4) state of charge at t0 [-]")
    m.SoC_T_rule = pyo.Param(m.B, within=pyo.Any, doc="Eq. (B5) the terminal rule: at_least_initial, equal_initial, free")
    m.eta_ch = pyo.Param(m.B, doc="Eq. (B3) charge efficiency [-]")
    m.eta_dis = pyo.Param(m.B, doc="Eq. (B3) discharge efficiency [-]")
    m.tau_b = pyo.Param(m.B, doc="Eq. (B2) converter time constant [s]")
    m.K_b = pyo.Param(m.B, doc="Eq. (B2) frequency droop gain [pu]")
    m.M_b = pyo.Param(m.B, doc="Eq. (B2) virtual-inertia gain [pu s]")
    m.throughput_cost = pyo.Param(m.B, doc="Eq. (B6) cost of the energy charged plus discharged [$/(pu s)]")
    m.P_b_0 = pyo.Param(m.B, default=0.0, mutable=mut, doc="Eq. (B4) measured injection at t0 [pu] (initial_state "
                                                             "measured: MeasuredState.P_b)")
    m.P_b = pyo.Var(m.B, m.TD, bounds=lambda m, b, k: (-m.P_ch_max[b], m.P_dis_max[b]),
                    doc="Eq. (B1) net injection of battery b (discharge > 0) [pu]")
    m.P_dis = pyo.Var(m.B, m.TD, bounds=lambda m, b, k: (0.0, m.P_dis_max[b]), doc="Eq. (B1) discharge [pu]")
    m.P_ch = pyo.Var(m.B, m.TD, bounds=lambda m, b, k: (0.0, m.P_ch_max[b]), doc="Eq. (B1) charge [pu]")
    m.SoC = pyo.Var(m.B, m.TD, bounds=lambda m, b, k: (m.SoC_min[b], m.SoC_max[b]), doc="Eq. (B3) state of charge [-]")
    m.P_b_r = pyo.Var(m.B, m.TS, bounds=lambda m, b, n: (-m.P_ch_max[b], m.P_dis_max[b]),
                      doc="Eq. (B2) set-point of battery b, constant over each interval of T^S [pu]")
    m.dw_coi = pyo.Expression(m.TD, rule=lambda m, k: sum(m.M[g] * m.dw[g, k] for g in m.G) / sum(m.M[g] for g in m.G)
                              if len(m.B) else 0.0, doc="Eq. (B2) centre-of-inertia frequency deviation [pu]")
    m.eq_storage_split = pyo.Constraint(m.B, m.TD, rule=lambda m, b, k: m.P_b[b, k] == m.P_dis[b, k] - m.P_ch[b, k],
                                        doc="Eq. (B1) net injection = discharge - charge")
    if o.dynamics:
        # read as (21c)-(21d); under "exact" the batteries' first-order rows take the trapezoidal rule
        disc = {"symplectic": "explicit", "exact": "trapezoidal"}.get(o.discretization, o.discretization)

        def lag(m, b, k):
            nxt = m.TD_next[k]
            return storage_lag_row(m, b, m.P_b[b, nxt], m.P_b[b, k], m.P_b_r[b, m.ts_of[k]],
                                   read(disc, m.P_b[b, k], m.P_b[b, nxt]), read(disc, m.dw_coi[k], m.dw_coi[nxt]),
                                   m.dw_coi[nxt], m.dw_coi[k])

        def soc(m, b, k):
            nxt = m.TD_next[k]
            return soc_row(m, b, m.SoC[b, nxt], m.SoC[b, k], read(disc, m.P_dis[b, k], m.P_dis[b, nxt]),
                           read(disc, m.P_ch[b, k], m.P_ch[b, nxt]))

        m.eq_storage_lag = pyo.Constraint(m.B, m.TD_step, rule=lag,
                                          doc="Eq. (B2) converter lag with droop and virtual inertia")
        m.eq_soc = pyo.Constraint(m.B, m.TD_step, rule=soc, doc="Eq. (B3) state of charge")
    t0, s0, tT = (lambda m: m.TD.first()), (lambda m: m.TS.first()), (lambda m: m.TD.last())
    state = o.initial_state
    if state != "linked":
        m.eq_storage_initial = pyo.Constraint(
            m.B, rule=lambda m, b: m.P_b[b, t0(m)] == (m.P_b_0[b] if state == "measured" else m.P_b_r[b, s0(m)]),
            doc="Eq. (B4) injection at t0: the set-point (steady), or the measured one")
        m.eq_soc_initial = pyo.Constraint(m.B, rule=lambda m, b: m.SoC[b, t0(m)] == m.SoC_0[b],
                                          doc="Eq. (B4) state of charge at t0")
        def terminal(m, b):
            rule = m.SoC_T_rule[b]
            if rule == "free":
                return pyo.Constraint.Skip
            return m.SoC[b, tT(m)] == m.SoC_0[b] if rule == "equal_initial" else m.SoC[b, tT(m)] >= m.SoC_0[b]

        m.ineq_soc_terminal = pyo.Constraint(m.B, rule=terminal, doc="Eq. (B5) the terminal rule on the state of "
                                                                     "charge, against SoC_0 (a measured one too)")
    m.storage_cost = pyo.Expression(rule=lambda m: m.dt_D * sum(
        m.throughput_cost[b] * (m.P_dis[b, k] + m.P_ch[b, k]) for b in m.B for k in m.TD),
        doc="Eq. (B6) throughput cost of the batteries [$]")
    # a tie-break of 1e-6 $ per pu s cycled: with no throughput cost (or none binding) the split of P_b into
    # P_dis and P_ch would be arbitrary; it moves the optimum by less than 1e-5 $ on the horizon
    m.storage_tie_break = pyo.Expression(rule=lambda m: STORAGE_TIE_BREAK * m.dt_D * sum(
        m.P_dis[b, k] + m.P_ch[b, k] for b in m.B for k in m.TD), doc="Eq. (B6) tie-break on the energy cycled [$]")


def storage_lag_row(m, b, P_next, P_now, P_r, P_rhs, dw_rhs, dw_next, dw_now):
    """Eq. (B2) over one fast step: tau_b (P_b[t+1] - P_b[t]) = dt (P_b_r - K_b dw_coi - P_b)
    - M_b (dw_coi[t+1] - dw_coi[t]), the right-hand side read where the discretization says."""
    return m.tau_b[b] * (P_next - P_now) == m.dt_D * (P_r - m.K_b[b] * dw_rhs - P_rhs) - m.M_b[b] * (dw_next - dw_now)


def soc_row(m, b, soc_next, soc_now, P_dis, P_ch):
    """Eq. (B3) over one fast step: SoC[t+1] - SoC[t] = -dt (P_dis / eta_dis - eta_ch P_ch) / E_max."""
    return m.E_max[b] * (soc_next - soc_now) == -m.dt_D * (P_dis / m.eta_dis[b] - m.eta_ch[b] * P_ch)


def add_nodal_balances(m):
    """Eqs. (14)-(15): -P^d_i + sum_{G_i} P^e = sum over the line ends at i of (P + P_loss / 2),
    and the same for Q without losses; a bus shunt (beyond the paper's network) draws
    G_s V_i^2 ~ G_s (1 + 2 dV_i) and injects B_s V_i^2 ~ B_s (1 + 2 dV_i), linearized at V = 1."""

    def p_bal(m, i, k):
        out = sum(m.P_ij[e, k] + 0.5 * m.P_loss[e, k] for e in m.E_out[i])
        inn = sum(m.P_ji[e, k] + 0.5 * m.P_loss[e, k] for e in m.E_in[i])
        if m.G_s[i] != 0:  # the shunt draws G_s V^2 ~ G_s (1 + 2 dV_i)
            inn = inn + m.G_s[i] + 2.0 * m.G_s[i] * m.dV[i, k]
        made = sum(m.P_e[g, k] for g in m.G_at[i])
        if m.B_at[i]:  # Eq. (B1): a battery's net injection (no term at a bus without one)
            made = made + sum(m.P_b[b, k] for b in m.B_at[i])
        served = _shed_at(m, i, k, active=True)  # Eq. (S1): a shed load draws less (contingency scenarios only)
        if served is not None:
            return made - m.P_d[i, k] + served == out + inn
        return made - m.P_d[i, k] == out + inn

    def q_bal(m, i, k):
        out = sum(m.Q_ij[e, k] for e in m.E_out[i]) + sum(m.Q_ji[e, k] for e in m.E_in[i])
        if m.B_s[i] != 0:  # the shunt injects B_s V^2 ~ B_s (1 + 2 dV_i)
            out = out - m.B_s[i] - 2.0 * m.B_s[i] * m.dV[i, k]
        served = _shed_at(m, i, k, active=False)
        if served is not None:
            return sum(m.Q_e[g, k] for g in m.G_at[i]) - m.Q_d[i, k] + served == out
        return sum(m.Q_e[g, k] for g in m.G_at[i]) - m.Q_d[i, k] == out

    m.eq_P_balance = pyo.Constraint(m.N, m.TN, rule=p_bal, doc="Eq. (14) nodal active-power balance, losses half to "
                                                               "each end (less the shed load of Eq. (S1))")
    m.eq_Q_balance = pyo.Constraint(m.N, m.TN, rule=q_bal, doc="Eq. (15) nodal reactive-power balance")


def add_generator_output(m, o: ModelOptions):
    """Eq. (16), linearized: P^e_g = (delta_g - theta_i) / X_g (E_g ~ 1, the product E_g delta
    dropped) and Q^e_g = (dE_g - dV_i) / X_g, for g in G_i.  The EMF of the classical machine is
    constant, so dE_g is one variable per generator for the whole horizon (a per-step dE would act
    as an instantaneous exciter that the machine model, and the simulator, do not have).

    compact: P^e and Q^e are the Expressions (16) (declared in :func:`add_generator_variables`);
    here their limits (17) are rows on delta - theta_i and dE - dV_i."""
    if _P_e_variable(o):
        m.eq_P_e = pyo.Constraint(
            m.G, m.TN, rule=lambda m, g, k: m.X_g[g] * m.P_e[g, k] == m.delta[g, k] - m.theta[m.bus[g], k],
            doc="Eq. (16) active output behind X_g")
    if not _compact(o):
        m.eq_Q_e = pyo.Constraint(
            m.G, m.TN, rule=lambda m, g, k: m.X_g[g] * m.Q_e[g, k] == m.dE[g] - m.dV[m.bus[g], k],
            doc="Eq. (16) reactive output behind X_g")
        return

    if not _P_e_variable(o):
        m.ineq_P_e = pyo.Constraint(
            m.G, m.TN, rule=lambda m, g, k: (m.P_g_min[g] * m.X_g[g], m.delta[g, k] - m.theta[m.bus[g], k],
                                             m.P_g_max[g] * m.X_g[g]) if o.electrical_limits and g in m.G_P
            else pyo.Constraint.Skip,
            doc="Eq. (17) P_min <= P^e <= P_max, times X_g (Eq. (16))")
    m.ineq_Q_e = pyo.Constraint(
        m.G, m.TN, rule=lambda m, g, k: (m.Q_g_min[g] * m.X_g[g], m.dE[g] - m.dV[m.bus[g], k],
                                         m.Q_g_max[g] * m.X_g[g]),
        doc="Eq. (17) Q_min <= Q^e <= Q_max, times X_g (Eq. (16))")


def add_reduced_network(m):
    """Eq. (R1), the reduced fast grid (mgdispatch.opf.fast_grid; no row in the paper's formulation,
    where T^R is empty): on a step t without the network, P^e is the network's linear response around
    the network step a = a(t),

    P^e_g,t = P^e_g,a + sum_h K_gh (delta_h,t - delta_h,a) + sum_i LP_gi (P^inj_i,t - P^inj_i,a)
              + sum_i LQ_gi (Q^inj_i,t - Q^inj_i,a),

    P^inj = -P^d + the batteries' P_b + the shed load (S1), Q^inj = -Q^d + the shed load's Q."""

    def p_inj(m, i, k):
        out = -m.P_d[i, k]
        if m.B_at[i]:
            out = out + sum(m.P_b[b, k] for b in m.B_at[i])
        shed = _shed_at(m, i, k, active=True)
        return out if shed is None else out + shed

    def q_inj(m, i, k):
        shed = _shed_at(m, i, k, active=False)
        return -m.Q_d[i, k] if shed is None else -m.Q_d[i, k] + shed

    def terms(m, g):  # (R1)'s nonzero sensitivities of machine g, read once per instance
        cache = m.__dict__.setdefault("_r1_terms", {})
        if g not in cache:
            cache[g] = ([(h, m.K_fg[g, h]) for h in m.G if m.K_fg[g, h] != 0],
                        [(i, m.LP_fg[g, i]) for i in m.N_P if m.LP_fg[g, i] != 0],
                        [(i, m.LQ_fg[g, i]) for i in m.N_Q if m.LQ_fg[g, i] != 0])
        return cache[g]

    def rule(m, g, k):
        a = m.anchor[k]
        K, LP, LQ = terms(m, g)
        return m.P_e[g, k] == (m.P_e[g, a] + sum(c * (m.delta[h, k] - m.delta[h, a]) for h, c in K)
                               + sum(c * (p_inj(m, i, k) - p_inj(m, i, a)) for i, c in LP)
                               + sum(c * (q_inj(m, i, k) - q_inj(m, i, a)) for i, c in LQ))

    m.eq_P_e_reduced = pyo.Constraint(m.G, m.TR, rule=rule,
                                      doc="Eq. (R1) P^e between network steps: the network's linear response")


def add_swing_dynamics(m, o: ModelOptions):
    """Eqs. (21b)-(21d), the discrete-time rotor, swing and governor dynamics on T^D, as printed
    (forward Euler, ``discretization="explicit"``):

    delta[t+1] - delta[t] = dt dw[t]                         (21b)
    M (dw[t+1] - dw[t]) = dt (P_m[t] - D dw[t] - P_e[t])     (21c)
    tau (P_m[t+1] - P_m[t]) = dt (P_r[t'] - P_m[t] - dw[t]/R)  (21d), t' the interval of t,

    for every t of T^D that has a successor (the dynamics run up to T - dt^D; the state at
    the last step has no successor constraint).

    Where the code departs from the printed equations (docs/decisions.md):

    * (21b) carries the factor omega_s, delta[t+1] - delta[t] = dt omega_s dw, because dw is in
      per-unit of the synchronous speed and delta in radians (docs/model.md's units; (18) as printed
      mixes rad/s and pu);
    * the default ``discretization="implicit"`` is backward Euler: the right-hand sides of
      (21b)-(21d) read step t + dt (dw[t+1], P_m[t+1], P_e[t+1]), except the set-point P_r[t'] of
      the interval of t.  Forward Euler as printed is unstable on the 0.05 s grid for the fast
      inter-machine modes (|1 + lambda dt| > 1); ``"symplectic"`` reads t except dw[t+1] in (21b).
    """
    # what the right-hand sides read (read()): step t ("explicit"), t + dt ("implicit"), the mean of both
    # ("trapezoidal"); "symplectic" reads t except for the speed in (21b), which it reads at t + dt
    disc = "explicit" if o.discretization == "symplectic" else o.discretization
    speed = "implicit" if o.discretization == "symplectic" else disc
    if disc == "exact":
        add_exact_dynamics(m)
        return

    def angle(m, g, k):
        nxt = m.TD_next[k]
        return angle_row(m, m.delta[g, nxt], m.delta[g, k], read(speed, m.dw[g, k], m.dw[g, nxt]))

    def swing(m, g, k):
        nxt = m.TD_next[k]
        P_e_next = P_e_before(m, g, nxt) if disc == "trapezoidal" else m.P_e[g, nxt]
        return swing_row(m, g, m.dw[g, nxt], m.dw[g, k], read(disc, m.P_m[g, k], m.P_m[g, nxt]),
                         read(disc, m.dw[g, k], m.dw[g, nxt]), read(disc, m.P_e[g, k], P_e_next))

    def governor(m, g, k):
        nxt = m.TD_next[k]
        return governor_row(m, g, m.P_m[g, nxt], m.P_m[g, k], m.P_r[g, m.ts_of[k]],
                            read(disc, m.P_m[g, k], m.P_m[g, nxt]), read(disc, m.dw[g, k], m.dw[g, nxt]))

    m.eq_angle = pyo.Constraint(m.G, m.TD_step, rule=angle, doc="Eq. (21b) rotor angle, d(delta)/dt = omega_s dw")
    m.eq_swing = pyo.Constraint(m.G, m.TD_step, rule=swing, doc="Eq. (21c) swing equation")
    m.eq_governor = pyo.Constraint(m.G, m.TD_step, rule=governor,
                                   doc="Eq. (21d) governor with droop, set-point held over each interval of T^S")


def P_e_before(m, g, k):
    """P^e_g just before step k: P^e_g,k less the jump of Eq. (R2) where the loads step at k."""
    return m.P_e[g, k] - load_jump(m, g, k) if k in m.T_jump else m.P_e[g, k]


def add_exact_dynamics(m):
    """Eq. (X1), ``discretization = "exact"``: (21b)-(21d) as the exact step of each machine's linear
    dynamics (opf.exact_step): x[t+1] = Phi x[t] + a0 P^e[t] + a1 P^e[t+1]^- + r P^r[t'], x = (delta,
    dw, P_m), P^r the set-point of the interval of t held over the step and P^e linear over it
    (P^e[t+1]^- the value just before a load step at t + 1, Eq. (R2)).  The rows keep the names of
    (21b)-(21d), one per state."""
    def step(m, g, within=1.0):  # machine_step is memoized on its numbers
        return machine_step(*(float(pyo.value(p[g])) for p in (m.M, m.D, m.tau, m.inv_R)),
                            float(pyo.value(m.omega_s)), float(pyo.value(m.dt_D)), within)

    def row(i):
        def rule(m, g, k):
            nxt, c = m.TD_next[k], step(m, g)
            now = (m.delta[g, k], m.dw[g, k], m.P_m[g, k])
            new = (m.delta[g, nxt], m.dw[g, nxt], m.P_m[g, nxt])
            return exact_row(new[i], now, c, i, m.P_e[g, k], P_e_before(m, g, nxt), m.P_r[g, m.ts_of[k]])
        return rule

    m.eq_angle = pyo.Constraint(m.G, m.TD_step, rule=row(0), doc="Eq. (X1) the exact step: rotor angle (21b)")
    m.eq_swing = pyo.Constraint(m.G, m.TD_step, rule=row(1), doc="Eq. (X1) the exact step: speed (21c)")
    m.eq_governor = pyo.Constraint(m.G, m.TD_step, rule=row(2), doc="Eq. (X1) the exact step: P_m (21d)")

    def middle(m, g, k):
        c = step(m, g, 0.5)
        now = (m.delta[g, k], m.dw[g, k], m.P_m[g, k])
        return exact_terms(now, c, 1, m.P_e[g, k], P_e_before(m, g, m.TD_next[k]), m.P_r[g, m.ts_of[k]])

    m.dw_mid = pyo.Expression(m.G, m.TD_step, rule=middle,
                              doc="Eq. (X2) the speed at the middle of the step from t (the exact step over dt/2)")


def exact_row(new, now, c, i, P_e_now, P_e_next, P_r):
    """Row i of Eq. (X1): state i after the step = :func:`exact_terms`."""
    return new == exact_terms(now, c, i, P_e_now, P_e_next, P_r)


def exact_terms(now, c, i, P_e_now, P_e_next, P_r):
    """sum_j Phi_ij x_j + a0_i P^e + a1_i P^e_next + r_i P^r (coefficients below 1e-15 of the largest
    left out: the exponential's round-off)."""
    terms = [(float(c.Phi[i, j]), now[j]) for j in range(3)]
    terms += [(float(c.a0[i]), P_e_now), (float(c.a1[i]), P_e_next), (float(c.r[i]), P_r)]
    big = max(abs(a) for a, _ in terms)
    return sum(a * x for a, x in terms if abs(a) > 1e-15 * big)


def load_jump(m, g, k):
    """Eq. (R2): the jump of P^e_g at step k where the loads step there (or shedding starts), the rotor
    angles held: sum_i LP_gi dP^inj_i + sum_i LQ_gi dQ^inj_i with the change of the loads (and of the shed
    load) from step k - 1 to k (opf.fast_grid's sensitivities).  P^e_g,k - this is P^e just before the
    step, which the trapezoidal rule reads over [t_k - dt, t_k]: the loads change at t_k, not half a step
    earlier (without it the event leaks into the step before and rings the inter-machine modes)."""
    prev = m.TD.prev(k)
    out = 0.0
    for i in m.N_P:
        c = m.LP_fg[g, i]
        if c != 0:
            d = -(m.P_d[i, k] - m.P_d[i, prev])
            if m.L_shed_at[i] and k == m.shed_from:
                d = d + sum(m.P_shed[l] for l in m.L_shed_at[i])
            out = out + c * d
    for i in m.N_Q:
        c = m.LQ_fg[g, i]
        if c != 0:
            d = -(m.Q_d[i, k] - m.Q_d[i, prev])
            if m.L_shed_at[i] and k == m.shed_from:
                d = d + sum(m.shed_q[l] * m.P_shed[l] for l in m.L_shed_at[i])
            out = out + c * d
    return out


def read(discretization: str, now, nxt):
    """A right-hand side's value over one fast step: at t (``explicit``), at t + dt (``implicit``,
    backward Euler) or their mean (``trapezoidal``, the trapezoidal rule: second order, A-stable)."""
    if discretization == "trapezoidal":
        return 0.5 * (now + nxt)
    return nxt if discretization == "implicit" else now


def angle_row(m, delta_next, delta_now, dw):
    """Eq. (21b) over one fast step: delta[t+1] - delta[t] = dt omega_s dw, dw read where the
    discretization says (add_swing_dynamics; opf.security states the event step with it too)."""
    return delta_next - delta_now == m.dt_D * m.omega_s * dw


def swing_row(m, g, dw_next, dw_now, P_m, dw, P_e):
    """Eq. (21c) over one fast step: M (dw[t+1] - dw[t]) = dt (P_m - D dw - P_e), the right-hand side
    read where the discretization says."""
    return m.M[g] * (dw_next - dw_now) == m.dt_D * (P_m - m.D[g] * dw - P_e)


def governor_row(m, g, P_m_next, P_m_now, P_r, P_m, dw):
    """Eq. (21d) over one fast step: tau (P_m[t+1] - P_m[t]) = dt (P_r - P_m - dw / R), P_r the
    set-point of the interval of t, the rest read where the discretization says."""
    return m.tau[g] * (P_m_next - P_m_now) == m.dt_D * (P_r - P_m - m.inv_R[g] * dw)


def add_frequency_split(m):
    """Eq. (21e): dw = dw^+ - dw^-, both non-negative (their sum is |dw| at the optimum)."""
    m.eq_dw_split = pyo.Constraint(m.G, m.TD, rule=lambda m, g, k: m.dw[g, k] == m.dw_pos[g, k] - m.dw_neg[g, k],
                                   doc="Eq. (21e) dw = dw^+ - dw^-")


def add_reference_and_initial_state(m, o: ModelOptions):
    """Eq. (21f) delta_ref(t0) = 0, and the synchronous steady state at t0:
    dw_g(t0) = 0 and P^m_g(t0) = P^r_g(t0) = P^e_g(t0) for every generator, so the system
    is in equilibrium before any disturbance (in the standard OPF these are its steady state).

    ``initial_state = "measured"`` (beyond the paper: a re-solve from the plant's state) states the
    state at t0 as data instead: dw_g(t0) = dw_0, delta_g(t0) = delta_0 (which also fixes the angle
    frame, so no reference row), P^m_g(t0) = P_m_0; the set-points of the first interval are then
    free decisions.  With the LP's own steady state as data it is the steady-state LP's optimum."""
    t0 = lambda m: m.TD.first()  # noqa: E731
    s0 = lambda m: m.TS.first()  # noqa: E731
    if o.initial_state == "linked":  # the caller states the first step (opf.security)
        return
    if o.initial_state == "measured":
        m.eq_initial_dw = pyo.Constraint(m.G, rule=lambda m, g: m.dw[g, t0(m)] == m.dw_0[g],
                                         doc="initial state (measured): dw = dw_0 at t0")
        m.eq_initial_delta = pyo.Constraint(m.G, rule=lambda m, g: m.delta[g, t0(m)] == m.delta_0[g],
                                            doc="initial state (measured): delta = delta_0 at t0 (the angle frame)")
        m.eq_initial_P_m = pyo.Constraint(m.G, rule=lambda m, g: m.P_m[g, t0(m)] == m.P_m_0[g],
                                          doc="initial state (measured): P_m = P_m_0 at t0")
        return
    m.eq_reference = pyo.Constraint(rule=lambda m: m.delta[m.ref_gen, t0(m)] == 0.0, doc="Eq. (21f) reference angle")
    m.eq_initial_dw = pyo.Constraint(m.G, rule=lambda m, g: m.dw[g, t0(m)] == 0.0,
                                     doc="Eq. (21f) initial state: synchronous speed at t0")
    m.eq_initial_P_m = pyo.Constraint(m.G, rule=lambda m, g: m.P_m[g, t0(m)] == m.P_e[g, t0(m)],
                                      doc="Eq. (21f) initial state: P_m = P_e at t0")
    m.eq_initial_P_r = pyo.Constraint(m.G, rule=lambda m, g: m.P_r[g, s0(m)] == m.P_m[g, t0(m)],
                                      doc="Eq. (21f) initial state: P_r = P_m at t0")


def add_generator_cost(m, o: ModelOptions):
    """Eqs. (22)-(24): the convex cost C_g on [P_min, P_max] as H segments,
    C_hat = sum_h beta_h p^m_h (22) with P^m = P_min + sum_h p^m_h (23)
    and 0 <= p^m_h <= width_h (24, bounds).

    Where the code departs from the printed (22): it adds the constant C_min = C_g(P_min), so
    C_hat = C_min + sum_h beta_h p^m_h and the objective is the cost in dollars (a constant: it
    does not move the optimum; with P_min = 0 and c = 0, as in the case study, it is 0).

    Both formulations state the cost so; as its epigraph (C_hat >= C_g(P_hat_{h-1}) +
    beta_h (P^m - P_hat_{h-1}), h in H: the same function) Clarabel took 113 interior-point
    iterations on the shipboard Case 0 LP instead of 45 (docs/performance.md)."""
    band = o.prime_mover_band
    m.G_band = pyo.Set(within=m.G, initialize=lambda m: list(m.G) if band else [],
                       doc="Eq. (M1) the units whose P_m may leave [P_min, P_max] (all from a measured state, else none)")
    m.P_m_under = pyo.Var(m.G_band, m.TD, within=pyo.NonNegativeReals, doc="Eq. (M1) P_m below P_min [pu]")
    m.P_m_over = pyo.Var(m.G_band, m.TD, within=pyo.NonNegativeReals, doc="Eq. (M1) P_m above P_max [pu]")

    def segments(m, g, k):
        made = m.P_g_min[g] + sum(m.p_m[g, h, k] for h in m.H if (g, h) in m.GH)
        return m.P_m[g, k] == (made - m.P_m_under[g, k] + m.P_m_over[g, k] if g in m.G_band else made)

    m.eq_P_m_segments = pyo.Constraint(m.G, m.TD, rule=segments,
                                       doc="Eq. (23) mechanical power as the sum of cost segments")
    m.ineq_P_r_band = pyo.Constraint(m.G_band, m.TS, rule=lambda m, g, s: (m.P_g_min[g], m.P_r[g, s], m.P_g_max[g]),
                                     doc="Eq. (M1) a set-point within its unit's range")
    m.band_cost = pyo.Expression(rule=lambda m: m.band_price * m.dt_D / 3600.0 * sum(
        m.P_m_under[g, k] + m.P_m_over[g, k] for g in m.G_band for k in m.TD),
        doc="Eq. (M1) price of P_m outside [P_min, P_max] [$]")
    m.cost_rate = pyo.Expression(
        m.G, m.TD, rule=lambda m, g, k: m.C_min[g] + sum(m.beta[g, h] * m.p_m[g, h, k] for h in m.H if (g, h) in m.GH),
        doc="Eq. (22) linearized cost rate C_hat_g(P^m_g,t) [$/h]")


def add_objective(m):
    """Eq. (21a): sum over T^D and G of (C_hat_g(P^m) dt / 3600 + kappa / |G| (dw^+ + dw^-) dt),
    plus ``loss_penalty * dt * sum P_loss`` (0 in the paper; docs/decisions.md): in the dynamic
    problem the cost sits on P_m while losses load P_e, so without it the LP can inflate the
    relaxed losses of Eqs. (10)-(12) and use them as a free, switchable dump load."""

    def obj(m):
        n_g = len(m.G)
        cost = sum(m.cost_rate[g, k] for g in m.G for k in m.TD) * m.dt_D / 3600.0
        penalty = m.kappa / n_g * m.dt_D * sum(m.dw_pos[g, k] + m.dw_neg[g, k] for g in m.G for k in m.TD)
        total = cost + penalty + m.loss_term + (m.band_cost if len(m.G_band) else 0.0)  # Eq. (M1), measured state only
        return total + m.storage_cost + m.storage_tie_break if len(m.B) else total  # Eq. (B6) (none without batteries)

    def loss_term(m):
        if len(m.TR):  # the reduced fast grid: a network step's losses stand for the steps anchored on it
            return m.loss_penalty * m.dt_D * sum(m.net_weight[k] * m.P_loss[e, k] for e in m.E for k in m.TN)
        return m.loss_penalty * m.dt_D * sum(m.P_loss[e, k] for e in m.E for k in m.TN)

    m.loss_term = pyo.Expression(rule=loss_term, doc="Eq. (21a) the loss weight: loss_penalty dt sum P_loss [$]")
    m.operation = pyo.Expression(rule=obj, doc="Eq. (21a) operation cost [$] plus frequency-deviation penalty "
                                               "(and the loss weight)")
    m.objective = pyo.Objective(rule=lambda m: m.operation + m.shed_cost if len(m.L_shed) else m.operation,
                                sense=pyo.minimize,
                                doc="Eq. (21a) operation cost [$] plus frequency-deviation penalty")


#: Equation -> (function, components, meaning); docs/model.md holds the same table, a test keeps both in sync.
EQUATIONS = {
    "3": ("add_line_flows", ("eq_P_ij", "eq_P_ji"), "linearized active flow at both ends"),
    "4": ("add_line_flows", ("eq_Q_ij", "eq_Q_ji"), "linearized reactive flow at both ends"),
    "5": ("add_network_variables", ("P_ij", "P_ji"), "active-flow limits (bounds)"),
    "6": ("add_network_variables", ("Q_ij", "Q_ji"), "reactive-flow limits (bounds)"),
    "6S": ("add_apparent_power_limits", ("ineq_S_ij", "ineq_S_ji"), "apparent-power limit, a polygon at both ends"),
    "7": ("add_network_variables", ("dV",), "voltage limits (bounds)"),
    "8V": ("add_voltage_loss", ("ineq_u_abs_pos", "ineq_u_abs_neg", "ineq_loss_V", "u_abs", "P_loss_V"),
           "voltage-difference loss term (loss_terms = theta+dV)"),
    "9": ("mgdispatch.opf.params.to_pyomo_data", ("alpha",), "loss slopes, computed before the model"),
    "10": ("add_line_losses", ("eq_loss",), "piecewise-linear loss"),
    "11": ("add_line_losses", ("eq_theta_split", "theta_pos", "theta_neg"), "theta = theta+ - theta-"),
    "12": ("add_line_losses", ("eq_loss_segments",), "segments add up to |theta|"),
    "13": ("add_network_variables", ("vartheta",), "segment widths (bounds)"),
    "14": ("add_nodal_balances", ("eq_P_balance",), "active balance, half the loss at each end"),
    "15": ("add_nodal_balances", ("eq_Q_balance",), "reactive balance"),
    "16": ("add_generator_output", ("eq_P_e", "eq_Q_e"), "generator output behind X_g"),
    "17": ("add_generator_variables", ("P_e", "Q_e"), "generator limits (bounds)"),
    "21a": ("add_objective", ("objective",), "cost plus frequency-deviation penalty"),
    "R1": ("add_reduced_network", ("eq_P_e_reduced", "anchor", "K_fg", "LP_fg", "LQ_fg"),
           "P^e between network steps as the network's linear response (fast_grid = reduced)"),
    "R2": ("load_jump", ("LP_fg", "LQ_fg"),
           "P^e just before a load step, read by the trapezoidal rule and the exact step (discretization = trapezoidal, exact)"),
    "X1": ("add_exact_dynamics", ("eq_angle", "eq_swing", "eq_governor"),
           "the exact step of each machine's linear dynamics (discretization = exact)"),
    "X2": ("add_exact_dynamics", ("dw_mid",), "the speed in the middle of each step (discretization = exact)"),
    "21b": ("add_swing_dynamics", ("eq_angle",), "rotor angle"),
    "21c": ("add_swing_dynamics", ("eq_swing",), "swing equation"),
    "21d": ("add_swing_dynamics", ("eq_governor",), "governor with droop"),
    "21e": ("add_frequency_split", ("eq_dw_split", "dw_pos", "dw_neg"), "dw = dw+ - dw-"),
    "21f": ("add_reference_and_initial_state", ("eq_reference", "eq_initial_dw", "eq_initial_P_m", "eq_initial_P_r"),
            "reference angle and synchronous initial state"),
    "22": ("add_generator_cost", ("cost_rate",), "piecewise-linear cost"),
    "23": ("add_generator_cost", ("eq_P_m_segments",), "P_m as the sum of segments"),
    "24": ("add_generator_variables", ("p_m",), "segment widths (bounds)"),
    "S1": ("add_load_shedding", ("P_shed", "shed_cost"), "under-frequency load shedding (contingency scenarios)"),
    "M1": ("add_generator_cost", ("G_band", "P_m_under", "P_m_over", "ineq_P_r_band", "band_cost"),
           "prime mover outside its range at a price, from a measured state (receding horizon)"),
    "B1": ("add_storage", ("eq_storage_split", "P_b", "P_dis", "P_ch"), "battery net injection and its power limits"),
    "B2": ("add_storage", ("eq_storage_lag", "P_b_r", "dw_coi"), "converter lag with droop and virtual inertia"),
    "B3": ("add_storage", ("eq_soc", "SoC"), "state of charge and its limits"),
    "B4": ("add_storage", ("eq_storage_initial", "eq_soc_initial"), "battery state at t0"),
    "B5": ("add_storage", ("ineq_soc_terminal",), "terminal state-of-charge rule"),
    "B6": ("add_storage", ("storage_cost", "storage_tie_break"), "throughput cost"),
}

#: The compact formulation's components per equation (the same families; docs/model.md has the
#: table, tests/test_performance.py keeps both in sync); equations not listed are stated as in EQUATIONS.
COMPACT_EQUATIONS = {
    **EQUATIONS,
    "3": ("add_line_flows", ("P_ij", "P_ji"), "linearized active flow at both ends (Expressions)"),
    "4": ("add_line_flows", ("Q_ij", "Q_ji"), "linearized reactive flow at both ends (Expressions)"),
    "5": ("add_line_flows", ("ineq_P_ij",), "active-flow limit, one row for both ends (P_ji = -P_ij)"),
    "6": ("add_line_flows", ("ineq_Q_ij", "ineq_Q_ji"), "reactive-flow limits (rows)"),
    "9": ("mgdispatch.opf.params.to_pyomo_data", ("alpha", "loss_icpt"), "loss slopes and the chords' intercepts"),
    "10": ("add_line_losses", ("ineq_loss", "P_loss"), "piecewise-linear loss as the epigraph of one cut per segment"),
    "11": ("add_line_losses", ("ineq_theta_abs_pos", "ineq_theta_abs_neg"), "theta_abs >= abs(theta) instead of theta+, theta-"),
    "12": ("add_line_losses", ("ineq_theta_abs_pos", "ineq_theta_abs_neg"), "the cuts' argument is abs(theta)"),
    "13": ("add_network_variables", ("theta_abs", "P_loss"), "theta_abs <= theta_bar, the domain, and P_loss <= g theta_bar^2, the segments' cap (bounds)"),
    "16": ("add_generator_variables", ("P_e", "Q_e"), "generator output behind X_g (Expressions)"),
    "17": ("add_generator_output", ("ineq_P_e", "ineq_Q_e"), "generator limits (rows)"),
}
