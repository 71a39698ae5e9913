"""Case -> model data: the one place where workbook values become the LP's Params.

Per-unit conversion (powers MW -> pu on S_base), the line admittances, the loads on the fast grid,
Eq. (9)'s loss segments and slopes (:func:`loss_segments`), Eq. (22)'s cost segments and slopes
(:func:`cost_segments`), the loss domain theta_bar and the DC-flow estimate it is sized from, and
Table II's quadratic cost itself (:func:`quadratic_cost`), which the results and the studies use
too.  :func:`to_pyomo_data` assembles the ``{None: {...}}`` dict of ``create_instance``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..data.case import Case
from ..data.profiles import bus_loads, fast_times, slow_of_fast


def quadratic_cost(a, b, c, P_MW):
    """Table II's cost rate C_g(P) = a P^2 + b P + c in $/h, P in MW (numbers or arrays)."""
    return a * P_MW**2 + b * P_MW + c


def quadratic_cost_rate(case: Case, P_m_pu, gens: list[str]) -> np.ndarray:
    """C_g(P_m) in $/h of every generator of ``gens``; ``P_m_pu`` is (..., gen) in per-unit."""
    G = case.generators.loc[gens]
    return quadratic_cost(G["a"].to_numpy(), G["b"].to_numpy(), G["c"].to_numpy(),
                          np.asarray(P_m_pu) * case.settings["S_base"])


def line_admittance(r: float, x: float) -> tuple[float, float]:
    """g_ij + j b_ij = 1 / (r + j x)."""
    z2 = r * r + x * x
    return r / z2, -x / z2


def _dc_network(case: Case) -> tuple[np.ndarray, list, np.ndarray]:
    """The lossless DC network at flat voltage (the LP's P_ij = -b theta_ij'): the susceptance matrix
    B (bus x bus), the lines as (e, i, j, y, shift), and the injections a phase shift acts as
    (y shift at its sending end, -y shift at its receiving end)."""
    buses = list(case.buses.index)
    n = len(buses)
    B = np.zeros((n, n))
    ends, shift_inj = [], np.zeros(n)
    for e, row in case.lines.iterrows():
        i, j = buses.index(row["from_bus"]), buses.index(row["to_bus"])
        y, phi = 1.0 / row["x"], math.radians(row["shift"])
        B[i, i] += y
        B[j, j] += y
        B[i, j] -= y
        B[j, i] -= y
        shift_inj[i] += y * phi  # P_ij = y (theta_i - theta_j - shift): the shift acts as a pair of injections
        shift_inj[j] -= y * phi
        ends.append((e, i, j, y, phi))
    return B, ends, shift_inj


def _peak_load(case: Case, Pd=None) -> np.ndarray:
    """Bus loads (pu) at the peak of the horizon (or of ``Pd``, time x bus in MW)."""
    if Pd is None:
        Pd, _ = bus_loads(case, fast_times(case))
    return Pd.loc[Pd.sum(axis=1).idxmax()].to_numpy() / case.settings["S_base"]


def dc_flow_estimate(case: Case) -> dict[str, float]:
    """|P_ij| in pu from a lossless DC power flow at the horizon's peak load, generation shared
    in proportion to P_g_max (an estimate of the flow level, used to size the loss domain); one
    linear solve, bus 0 the slack."""
    buses = list(case.buses.index)
    if not len(case.lines):
        return {}
    load = _peak_load(case)
    gens = case.generators
    share = gens["P_g_max"] / gens["P_g_max"].sum()
    inj = -load
    for g, row in gens.iterrows():
        inj[buses.index(row["bus"])] += share[g] * load.sum()
    B, ends, shift_inj = _dc_network(case)
    inj = inj + shift_inj
    theta = np.zeros(len(buses))
    theta[1:] = np.linalg.solve(B[1:, 1:], inj[1:])
    return {e: abs(y * (theta[i] - theta[j] - phi)) for e, i, j, y, phi in ends}


def _dc_sensitivities(case: Case) -> tuple[list, np.ndarray, np.ndarray]:
    """The lossless DC flows as an affine map of the bus injections (pu), bus 0 the slack:
    P_ij = PTDF[e] @ inj + offset[e] (:func:`_dc_network`; a dense inverse, for dc_flow_bound only)."""
    B, ends, shift_inj = _dc_network(case)
    n = B.shape[0]
    X = np.zeros((n, n))
    X[1:, 1:] = np.linalg.inv(B[1:, 1:])
    ptdf = np.array([y * (X[i] - X[j]) for _, i, j, y, _ in ends])
    offset = ptdf @ shift_inj - np.array([y * phi for _, _, _, y, phi in ends])
    return [r[0] for r in ends], ptdf, offset


def dc_flow_bound(case: Case, Pd=None, out_of_service: str | None = None) -> dict[str, float]:
    """The largest |P_ij| [pu] any dispatch within the generators' limits can put on each line in a
    lossless DC power flow at the peak load: P_ij is linear in the outputs x_g, so its extremes over
    {P_g_min <= x_g <= P_g_max, sum x_g = load} come from filling the units in the order of their
    sensitivity (a fractional knapsack, exact).  A loss domain sized from it cannot hold a flow of
    the DC model, whatever the dispatch (a contingency scenario's domains, opf.security)."""
    if not len(case.lines):
        return {}
    buses = list(case.buses.index)
    S_base = float(case.settings["S_base"])
    load = _peak_load(case, Pd)
    gens = case.generators.drop(index=[out_of_service]) if out_of_service is not None else case.generators
    lo, hi = gens["P_g_min"].to_numpy() / S_base, gens["P_g_max"].to_numpy() / S_base
    at = np.array([buses.index(b) for b in gens["bus"]])
    lines, ptdf, offset = _dc_sensitivities(case)
    fixed = offset - ptdf @ load
    total = min(max(load.sum(), lo.sum()), hi.sum())
    out = {}
    for n, e in enumerate(lines):
        coef = ptdf[n, at]
        extremes = []
        for order in (np.argsort(-coef), np.argsort(coef)):  # the largest, then the smallest flow
            x, rest = lo.copy(), total - lo.sum()
            for g in order:
                step = min(hi[g] - lo[g], rest)
                x[g] += step
                rest -= step
            extremes.append(coef @ x + fixed[n])
        out[e] = float(max(abs(v) for v in extremes))
    return out


#: With theta_bar blank, a line whose DC-flow estimate is below this share of the largest estimate
#: gets a domain sized from that share (a line the estimate leaves idle may still carry power).
LEVEL_FLOOR = 0.01


def flow_levels(case: Case) -> dict[str, float]:
    """The flow level [pu] the loss domains of every line are sized from: max(|P_ij| of the DC flow
    estimate, LEVEL_FLOOR x the largest estimate) (theta_bar_of, voltage_loss_domain)."""
    flows = dc_flow_estimate(case)
    floor = LEVEL_FLOOR * max(flows.values(), default=0.0)
    return {e: max(flows.get(e, 0.0), floor) for e in case.lines.index}


def theta_bar_of(case: Case, at_least: dict[str, float] | None = None) -> dict[str, float]:
    """theta_bar_ij per line (docs/decisions.md).

    A number in ``theta_bar`` applies to every line, as in the paper.  Blank sizes the domain to
    the flow the case makes: margin x max(|P_ij| of a DC flow estimate at peak load, LEVEL_FLOOR x
    the largest such |P|) / |b_ij|, the smallest domain that holds the flows, because a
    wider one makes the chords of Eq. (9) overstate the loss at small angles (and lets the LP raise
    its modelled losses above g theta^2).  The rating does not enter: a generous one (MATPOWER's
    9900 MW "no limit") would inflate the domain.  ``at_least`` widens single lines to a given
    theta_bar: the solve wrapper (:func:`mgdispatch.opf.solve.solve_opf`) resizes the domains from the
    angles of a solution where one binds and solves again, so the domain is never a hidden flow limit.
    """
    s = case.settings
    if s.get("theta_bar") is not None:
        return {e: float(s["theta_bar"]) for e in case.lines.index}
    levels = flow_levels(case)
    out = {}
    for e, row in case.lines.iterrows():
        _, b = line_admittance(row["r"], row["x"])
        level = levels[e]
        tbar = float(s["theta_bar_margin"]) * level / abs(b) if level > 0 else 0.2
        out[e] = max(tbar, (at_least or {}).get(e, 0.0))
    return out


def voltage_loss_domain(case: Case, at_least: dict[str, float] | None = None) -> dict[str, float]:
    """u_bar_ij of Eq. (8V), the end of the domain of |dV_i' - dV_j|, sized as theta_bar is: margin x
    the voltage drop |z_ij| |P| of the flow level of :func:`theta_bar_of` (the current of the flow
    through the series impedance), at most the largest |dV_i' - dV_j| the voltage limits (7) allow
    (dV_i' = V_i / tap - 1); ``at_least`` widens single lines (the solve wrapper's repair)."""
    V = case.buses[["V_min", "V_max"]]
    levels = flow_levels(case)
    margin = float(case.settings["theta_bar_margin"])
    out = {}
    for e, row in case.lines.iterrows():
        (lo_i, hi_i), (lo_j, hi_j) = V.loc[row["from_bus"]], V.loc[row["to_bus"]]
        t = float(row["tap"])
        most = float(max(abs(hi_i / t - lo_j), abs(lo_i / t - hi_j)))
        level = levels[e]
        drop = margin * level * math.hypot(float(row["r"]), float(row["x"]))
        out[e] = min(max(drop if level > 0 else most, (at_least or {}).get(e, 0.0)), most)
    return out


def default_loss_penalty(case: Case) -> float:
    """The loss_penalty of a blank cell, in $/(pu s): the case's lowest marginal generation cost,
    min over the units with an active range (P_g_max > P_g_min: a synchronous condenser has no
    marginal cost to speak of) of dC_g/dP at P_g_min = b + 2 a P_g_min [$/MWh] (at least 1 $/MWh),
    converted with S_base / 3600.  Losses then cost at most twice their economic value in the
    objective, enough to keep the loss relaxation exact where generation pays for them; the solve
    wrapper checks exactness at the solution and raises the penalty where the LP still uses losses as
    a dump load (docs/decisions.md)."""
    G = case.generators
    G = G[G["P_g_max"] > G["P_g_min"]]  # validate: at least one unit has a range
    marginal = (G["b"] + 2.0 * G["a"] * G["P_g_min"]).min()
    return max(float(marginal), 1.0) * float(case.settings["S_base"]) / 3600.0


def cost_segments(case: Case) -> dict[str, dict[str, Any]]:
    """Breakpoints and slopes of Eqs. (22)-(24) per generator, in per-unit P and $/h."""
    S_base = case.settings["S_base"]
    H = int(case.settings["H"])
    out = {}
    for g, row in case.generators.iterrows():
        lo, hi = float(row["P_g_min"]) / S_base, float(row["P_g_max"]) / S_base
        a, b, c = float(row["a"]), float(row["b"]), float(row["c"])

        def cost(p):
            return quadratic_cost(a, b, c, p * S_base)

        pts = [lo + (hi - lo) * h / H for h in range(H + 1)]
        widths = [pts[h] - pts[h - 1] for h in range(1, H + 1)]
        slopes = [(cost(pts[h]) - cost(pts[h - 1])) / widths[h - 1] if widths[h - 1] > 0 else 0.0
                  for h in range(1, H + 1)]
        out[g] = {"breakpoints": pts, "widths": widths, "slopes": slopes, "C_min": cost(lo)}
    return out


def chords(g: float, end: float, n: int) -> dict[str, list[float]]:
    """Breakpoints, widths, slopes and intercepts of the n chords of g x^2 on [0, end]: slope (9)
    g (x_s + x_{s-1}), intercept g x_{s-1}^2 - slope x_{s-1} = -g x_s x_{s-1}."""
    w = float(end) / n
    pts = [s * w for s in range(n + 1)]
    slopes = [g * (pts[s] + pts[s - 1]) for s in range(1, n + 1)]
    icpts = [g * pts[s - 1] * pts[s - 1] - slopes[s - 1] * pts[s - 1] for s in range(1, n + 1)]
    return {"breakpoints": pts, "widths": [w] * n, "slopes": slopes, "intercepts": icpts}


def loss_segments(case: Case, at_least: dict[str, float] | None = None) -> dict[str, dict[str, list[float]]]:
    """Breakpoints, widths, slopes and chord intercepts of Eqs. (9)-(13) per line: [0, theta_bar_ij]
    cut into S equal segments theta_hat_{s-1}..theta_hat_s, slope (9)
    alpha_s = g (theta_hat_s + theta_hat_{s-1}) of the chord of g theta^2, and the chord's
    intercept g theta_hat_{s-1}^2 - alpha_s theta_hat_{s-1} = -g theta_hat_s theta_hat_{s-1}
    (the compact formulation's cuts)."""
    S = int(case.settings["S"])
    tbar = theta_bar_of(case, at_least)
    out = {}
    for e, row in case.lines.iterrows():
        g, _ = line_admittance(float(row["r"]), float(row["x"]))
        out[e] = chords(g, tbar[e], S) | {"theta_bar": float(tbar[e])}  # Eq. (9)
    return out


def _per_bus_step(table, buses, S_base: float) -> dict:
    """{(bus, k): value / S_base} from a time x bus table (one array pass, not a lookup per cell)."""
    names = list(buses)  # a plain list: iterating a pandas Index once per time step cost 1 s at T = 75 s
    arr = (table[names].to_numpy(dtype=float) / S_base).tolist()
    return {(i, k): v for k, row in enumerate(arr) for i, v in zip(names, row)}


@dataclass(frozen=True)
class MeasuredState:
    """The plant's state at t0 as data (``ModelOptions(initial_state="measured")``), in model units,
    per generator: frequency deviation dw [pu of omega_s], rotor angle delta [rad, any frame common
    to all generators], mechanical power P_m [pu of S_base]; per battery (Eq. (B4)): its injection
    P_b [pu] and state of charge SoC [-] (required when the case has batteries)."""

    dw: dict
    delta: dict
    P_m: dict
    P_b: dict = field(default_factory=dict)
    SoC: dict = field(default_factory=dict)

    @classmethod
    def from_results(cls, results, t: float) -> "MeasuredState":
        """The state an LP solution (opf.results.Results) has at time ``t`` [s] of its fast grid."""
        gen = results.gen.xs(float(t), level="t")
        st = results.storage.xs(float(t), level="t") if len(results.storage) else None
        return cls(gen["dw"].to_dict(), gen["delta"].to_dict(), gen["P_m"].to_dict(),
                   {} if st is None else st["P_b"].to_dict(), {} if st is None else st["SoC"].to_dict())

    def check(self, gens, batteries=()) -> None:
        """ValueError unless every generator of ``gens`` and every battery of ``batteries`` has a finite
        value of each of its quantities."""
        for name, keys, what in (("dw", gens, "generator"), ("delta", gens, "generator"), ("P_m", gens, "generator"),
                                 ("P_b", batteries, "battery"), ("SoC", batteries, "battery")):
            values = getattr(self, name)
            missing = [g for g in keys if g not in values]
            if missing:
                raise ValueError(f"measured state: no {name} for {what}(s) {', '.join(map(str, missing))}")
            bad = [g for g in keys if not math.isfinite(float(values[g]))]
            if bad:
                raise ValueError(f"measured state: {name} of {what}(s) {', '.join(map(str, bad))} not finite")


def storage_data(case: Case) -> dict[str, Any]:
    """Eqs. (B1)-(B6): the batteries of the plant (Case.storage) in model units (powers pu, energy
    pu s, the throughput cost $/(pu s))."""
    st = case.storage
    S_base = float(case.settings["S_base"])
    B = [str(b) for b in st.index]
    col = lambda c, f=float: {b: f(v) for b, v in zip(B, st[c])}  # noqa: E731
    return {
        "B": B, "bus_b": col("bus", str),
        "P_dis_max": {b: v / S_base for b, v in col("P_dis_max").items()},
        "P_ch_max": {b: v / S_base for b, v in col("P_ch_max").items()},
        "E_max": {b: v * 3600.0 / S_base for b, v in col("E_max").items()},
        "SoC_min": col("SoC_min"), "SoC_max": col("SoC_max"), "SoC_0": col("SoC_0"),
        "SoC_T_rule": col("SoC_T_rule", str),
        "eta_ch": col("eta_ch"), "eta_dis": col("eta_dis"), "tau_b": col("tau_b"), "K_b": col("K_b"),
        "M_b": col("M_b"), "throughput_cost": {b: v * S_base / 3600.0 for b, v in col("throughput_cost").items()},
    }


#: Eq. (M1): P_m outside [P_min, P_max] costs this many times the steepest cost segment of the plant.
BAND_PRICE_FACTOR = 10.0


def band_price(segs: dict) -> float:
    """Eq. (M1)'s price [$/h per pu]: BAND_PRICE_FACTOR x the largest slope beta of any unit's cost
    (1 $/h per pu when every slope is 0), so that no unit ever leaves its range to save fuel: only
    where the plant's state forces it (docs/decisions.md)."""
    steepest = max((float(v) for g in segs.values() for v in g["slopes"]), default=0.0)
    return BAND_PRICE_FACTOR * steepest if steepest > 0 else 1.0


def loss_penalty_of(case: Case) -> float:
    """The workbook's loss_penalty, or :func:`default_loss_penalty` where it is blank."""
    v = case.settings.get("loss_penalty")
    return default_loss_penalty(case) if v is None else float(v)


#: The keys of the data dict that are Sets (given as ``{None: [members]}``).
SETS = ("N", "E", "G", "S", "H", "TD", "TS", "S_side", "E_dV", "L_shed", "B")


def to_pyomo_data(case: Case, dynamics: bool = True, theta_bar_at_least: dict[str, float] | None = None,
                  loss_penalty: float | None = None, u_bar_at_least: dict[str, float] | None = None,
                  measured: MeasuredState | None = None) -> dict:
    """The ``{None: {...}}`` data dict of ``build_model(...).create_instance``.

    The one place where workbook units become model units: powers MW -> pu, loads
    aggregated per bus on the fast grid with load_scale and events, line admittances,
    the loss segments and slopes of Eq. (9), the cost segments and slopes of Eq. (22).
    With ``dynamics=False`` (the standard OPF) T^D and T^S hold the single step t0.
    ``theta_bar_at_least`` and ``u_bar_at_least`` widen single lines' loss domains and ``loss_penalty``
    overrides the workbook's
    (the solve wrapper's repairs, :func:`mgdispatch.opf.solve.solve_opf`); ``measured`` is the state
    at t0 of ``ModelOptions(initial_state="measured")``.
    """
    s = case.settings
    S_base = float(s["S_base"])
    buses, lines, gens = case.buses, case.lines, case.generators
    times = fast_times(case) if dynamics else fast_times(case)[:1]
    ts_of = slow_of_fast(case)[: len(times)]
    n_slow = case.n_slow if dynamics else 1
    K = list(range(len(times)))
    Pd, Qd = bus_loads(case, times)
    Sset = list(range(1, int(s["S"]) + 1))
    Hset = list(range(1, int(s["H"]) + 1))

    g_ij, b_ij, seg_width, alpha, loss_icpt = {}, {}, {}, {}, {}
    lsegs = loss_segments(case, theta_bar_at_least)
    for e, row in lines.iterrows():
        g_ij[e], b_ij[e] = line_admittance(float(row["r"]), float(row["x"]))
        for sidx in Sset:
            seg_width[e, sidx] = lsegs[e]["widths"][sidx - 1]
            alpha[e, sidx] = lsegs[e]["slopes"][sidx - 1]
            loss_icpt[e, sidx] = lsegs[e]["intercepts"][sidx - 1]
    segs = cost_segments(case)
    E_dV = [e for e in lines.index if g_ij[e] != 0] if s["loss_terms"] == "theta+dV" else []
    u_bar = {e: v for e, v in voltage_loss_domain(case, u_bar_at_least).items() if e in E_dV} if E_dV else {}
    vsegs = {e: chords(g_ij[e], u_bar[e], len(Sset)) for e in E_dV}

    def opt_limit(v):
        return float(v) / S_base if v is not None and math.isfinite(v) else float("inf")

    d: dict[str, Any] = {
        "N": list(buses.index), "E": list(lines.index), "G": list(gens.index),
        "S": Sset, "H": Hset, "TD": K, "TS": list(range(n_slow)),
        "S_base": S_base, "omega_s": 2 * math.pi * float(s["f_nom"]), "dt_D": float(s["dt_D"]),
        "kappa": float(s["kappa"]), "ref_gen": case.ref_gen,
        "loss_penalty": float(loss_penalty_of(case) if loss_penalty is None else loss_penalty),
        "V_min": buses["V_min"].to_dict(), "V_max": buses["V_max"].to_dict(),
        "G_s": {i: float(v) / S_base for i, v in buses["G_s"].items()},
        "B_s": {i: float(v) / S_base for i, v in buses["B_s"].items()},
        "tap": {e: float(v) for e, v in lines["tap"].items()},
        "shift": {e: math.radians(float(v)) for e, v in lines["shift"].items()},
        "S_ij_max": {e: opt_limit(v) for e, v in lines["S_ij_max"].items()},
        "S_side": list(range(int(s["S_sides"]))),
        "from_bus": lines["from_bus"].to_dict(), "to_bus": lines["to_bus"].to_dict(),
        "g_ij": g_ij, "b_ij": b_ij, "b_sh": {e: float(v) for e, v in lines["b_sh"].items()},
        "P_ij_max": {e: opt_limit(v) for e, v in lines["P_ij_max"].items()},
        "Q_ij_max": {e: opt_limit(v) for e, v in lines["Q_ij_max"].items()},
        "seg_width": seg_width, "alpha": alpha, "loss_icpt": loss_icpt,
        "theta_bar": {e: lsegs[e]["theta_bar"] for e in lines.index},
        "E_dV": E_dV, "u_bar": u_bar, "L_shed": [],
        "alpha_V": {(e, k): vsegs[e]["slopes"][k - 1] for e in E_dV for k in Sset},
        "loss_V_icpt": {(e, k): vsegs[e]["intercepts"][k - 1] for e in E_dV for k in Sset},
        "bus": gens["bus"].to_dict(),
        "t": {k: float(times[k]) for k in K},
        "ts_of": {k: int(ts_of[k]) for k in K},
        "P_d": _per_bus_step(Pd, buses.index, S_base),
        "Q_d": _per_bus_step(Qd, buses.index, S_base),
        "P_seg": {(g, h): segs[g]["widths"][h - 1] for g in gens.index for h in Hset},
        "beta": {(g, h): segs[g]["slopes"][h - 1] for g in gens.index for h in Hset},
        "C_min": {g: segs[g]["C_min"] for g in gens.index},
        "band_price": band_price(segs),
    }
    d.update(storage_data(case) if dynamics else {"B": []})  # the standard OPF: batteries idle (set-point 0)
    if measured is not None:
        measured.check(list(gens.index), d["B"])
        d.update(dw_0={g: float(measured.dw[g]) for g in gens.index},
                 delta_0={g: float(measured.delta[g]) for g in gens.index},
                 P_m_0={g: float(measured.P_m[g]) for g in gens.index})
        if d["B"]:  # Eq. (B4): the batteries' measured injection and state of charge
            d.update(P_b_0={b: float(measured.P_b[b]) for b in d["B"]}, SoC_0={b: float(measured.SoC[b]) for b in d["B"]})
    for col in ("P_g_min", "P_g_max", "Q_g_min", "Q_g_max"):
        d[col] = {g: float(v) / S_base for g, v in gens[col].items()}
    for col in ("X_g", "M", "D", "tau", "inv_R", "a", "b", "c"):
        d[col] = {g: float(v) for g, v in gens[col].items()}
    return {None: {k: (v if isinstance(v, dict) else {None: v}) if k not in SETS
                   else {None: v} for k, v in d.items()}}
