"""Tests of the LP (mgdispatch.model) against the paper, Sections II-III.

* structure: component counts on tiny2, the standard OPF, the ``doc="Eq. (k) ..."`` convention and
  the equation table of docs/model.md against ``EQUATIONS``;
* analytic answers on tiny2 and variants of it built with records_of + case_from_records:
  the post-step steady state of the discrete recursion (21c)-(21d) with one generator, and the
  economic split of the piecewise-linear costs (22)-(24) between two generators;
* conservation and consistency on the bundled shipboard case (one Case 0 solve, shared);
* the linearized network (3), (4), (8) against a nonlinear AC power flow (Eqs. (1)-(2)) at the
  standard OPF's t0 operating point.

Every number has its source next to it (paper, analytic derivation, or an independent
computation in this file) and its tolerance.  Units: workbook MW, model per-unit on S_base,
dw in pu of synchronous speed.
"""
from __future__ import annotations

import copy
import inspect
import re

import numpy as np
import pyomo.environ as pyo
import pytest

from conftest import ROOT, SHIP, TINY, resolve_function
from mgdispatch.opf.solve import build_instance, solve_opf
from mgdispatch.data.records import case_from_records, records_of
from mgdispatch.data.validate import read_case
from mgdispatch.opf.params import cost_segments, line_admittance, loss_penalty_of, theta_bar_of
from mgdispatch.opf.model import EQUATIONS, ModelOptions, build_model
from mgdispatch.sim import ac_power_flow, line_flows
from mgdispatch.sim.from_case import network as sim_network

# Paper Sec. IV: T = 7.5 s, dt^D = 0.05 s, dt^S = 2.5 s, +40 % active load at t = 2.5 s.
T, DT_D, DT_S, T_STEP, STEP = 7.5, 0.05, 2.5, 2.5, 1.4
N_D = round(T / DT_D)  # |T^D| = 150
N_S = round(T / DT_S)  # |T^S| = 3
K_STEP = round(T_STEP / DT_D)  # fast step of the load event (50)


# ============================================================================= fixtures


@pytest.fixture(scope="module")
def tiny_case():
    return read_case(TINY)


@pytest.fixture(scope="module")
def tiny_records(tiny_case):
    return records_of(tiny_case)


@pytest.fixture(scope="module")
def tiny_dyn(tiny_case):
    """Case 0 LP on tiny2 (workbook settings: kappa = 20, H = 8, S = 4)."""
    return solve_opf(tiny_case, keep_instance=True)


@pytest.fixture(scope="module")
def tiny_std(tiny_case):
    return solve_opf(tiny_case, dynamics=False, keep_instance=True)


def single_gen_case(records, kappa=None):
    """tiny2 without generator "3": unit "2" at bus 1 feeds the 10 MW load at bus 2 over the
    lossless line (r = 0), so P_e = P_d at every step (Eq. (14) summed over both buses)."""
    r = copy.deepcopy(records)
    r["generators"] = [g for g in r["generators"] if g["gen"] == "2"]
    r["agc"] = [dict(gen="2", alpha=1.0)]
    if kappa is not None:
        r["system"]["kappa"] = kappa
    return case_from_records(r, name="tiny2-single")


@pytest.fixture(scope="module")
def single(tiny_records):
    case = single_gen_case(tiny_records)
    return case, solve_opf(case, keep_instance=True)


@pytest.fixture(scope="module")
def single_kappa0(tiny_records):
    case = single_gen_case(tiny_records, kappa=0.0)
    return case, solve_opf(case, keep_instance=True)


@pytest.fixture(scope="module")
def ship_case():
    return read_case(SHIP)


@pytest.fixture(scope="module")
def ship_dyn(ship_case):
    """Case 0 on the bundled shipboard case in the paper formulation, which these tests inspect
    (HiGHS ipm, ~13 s; the workbook's own solver, clarabel, selects the compact formulation,
    checked against this one in tests/test_performance.py), shared by every shipboard test."""
    return solve_opf(ship_case, solver="highs", formulation="paper", keep_instance=True)


@pytest.fixture(scope="module")
def ship_std(ship_case):
    return solve_opf(ship_case, dynamics=False, solver="highs", formulation="paper", keep_instance=True)


def series(inst, var, key):
    """Values of var[key, k] over T^D as an array."""
    return np.array([pyo.value(var[key, k]) for k in inst.TD])


# ============================================================================= structure


def test_component_counts_on_tiny2(tiny_case):
    """|N| = 2, |E| = 1, |G| = 2 (data_xlsx/make_workbooks.py tiny2_records), |S| = 4, |H| = 8
    (its settings), |T^D| = T / dt^D = 150, |T^S| = T / dt^S = 3 (paper Sec. IV)."""
    inst = build_instance(tiny_case)
    nN, nE, nG, nS, nH = 2, 1, 2, 4, 8
    assert (len(inst.N), len(inst.E), len(inst.G), len(inst.S), len(inst.H)) == (nN, nE, nG, nS, nH)
    assert (len(inst.TD), len(inst.TS)) == (N_D, N_S)
    # dynamics (21b)-(21d): one row per generator and fast step that has a successor
    for name in ("eq_angle", "eq_swing", "eq_governor"):
        assert len(getattr(inst, name)) == nG * (N_D - 1), name
    for name in ("eq_P_balance", "eq_Q_balance"):  # (14)-(15): every bus, every step
        assert len(getattr(inst, name)) == nN * N_D, name
    for name in ("eq_P_ij", "eq_P_ji", "eq_Q_ij", "eq_Q_ji", "eq_loss", "eq_theta_split"):
        assert len(getattr(inst, name)) == nE * N_D, name
    assert len(inst.eq_loss_segments) == 0  # (12): tiny2's line is lossless (r = 0): no loss domain
    for name in ("eq_P_e", "eq_Q_e", "eq_dw_split", "eq_P_m_segments"):
        assert len(getattr(inst, name)) == nG * N_D, name
    assert len(inst.vartheta) == nE * nS * N_D  # (13)
    assert len(inst.p_m) == nG * nH * N_D  # (24)
    assert len(inst.P_r) == nG * N_S  # one set-point per generator and interval of T^S
    assert len(inst.dE) == nG  # constant EMF of the classical machine
    assert len(inst.eq_reference) == 1 and len(inst.eq_initial_dw) == nG
    # each fast step maps to the set-point interval that contains it: 50 steps per interval
    assert [inst.ts_of[k] for k in inst.TD] == [k // round(DT_S / DT_D) for k in range(N_D)]


def test_standard_opf_is_one_steady_state_snapshot(tiny_case):
    inst = build_instance(tiny_case, dynamics=False)
    assert len(inst.TD) == 1 and len(inst.TS) == 1
    for name in ("eq_angle", "eq_swing", "eq_governor"):
        assert not hasattr(inst, name), name
    assert len(inst.eq_P_balance) == 2  # |N| x 1
    assert inst.name == "standard OPF"
    assert not hasattr(build_model(ModelOptions(dynamics=False)), "eq_swing")


def test_unknown_discretization_is_refused():
    with pytest.raises(ValueError, match="discretization"):
        ModelOptions(discretization="crank-nicolson")


@pytest.mark.parametrize("dynamics", [True, False])
def test_every_equation_component_cites_its_equation(tiny_case, dynamics):
    inst = build_instance(tiny_case, dynamics=dynamics)
    comps = list(inst.component_objects((pyo.Constraint, pyo.Objective, pyo.Expression)))
    assert len(comps) >= (22 if dynamics else 19)
    bad = [(c.name, c.doc) for c in comps if not (c.doc or "").startswith("Eq. (")]
    assert not bad, bad


def docs_equation_table() -> dict[str, tuple[str, tuple[str, ...]]]:
    """Rows of the table "Eq. | function | Pyomo components | meaning" in docs/model.md."""
    rows = {}
    for line in (ROOT / "docs" / "model.md").read_text().splitlines():
        m = re.match(r"^\|\s*\((\w+)\)\s*\|", line)
        if not m:
            continue
        cells = line.split("|")  # the meaning may itself contain '|' (|theta|): use cells 1-3 only
        func = cells[2].strip().strip("`")
        comps = tuple(re.findall(r"`(\w+)`", cells[3]))
        assert m.group(1) not in rows, f"docs/model.md lists ({m.group(1)}) twice"
        rows[m.group(1)] = (func, comps)
    return rows


def test_docs_table_matches_EQUATIONS():
    table = docs_equation_table()
    assert table, "docs/model.md has no equation table"
    assert set(table) == set(EQUATIONS), (set(table) ^ set(EQUATIONS))
    for eq, (func, comps, _meaning) in EQUATIONS.items():
        assert table[eq] == (func, comps), (eq, table[eq], (func, comps))


@pytest.mark.parametrize("eq", sorted(EQUATIONS))
def test_each_equation_component_exists_and_cites_it(tiny_case, eq):
    """The function named for each equation defines or uses its components, and each component of
    the built model carries doc "Eq. (...k...)" (Eqs. (X1), (X2) in the model built with the exact step)."""
    inst = build_instance(tiny_case, discretization="exact") if eq in ("X1", "X2") else build_instance(tiny_case)
    func, comps, _ = EQUATIONS[eq]
    src = inspect.getsource(resolve_function(func))
    for c in comps:
        comp = getattr(inst, c, None)
        assert comp is not None, f"Eq. ({eq}): {c} is not a component of the model"
        # defined or used there (the Vars theta_pos/neg, dw_pos/neg of (11), (21e) are created with the
        # other variables and used by the function that states the equation)
        assert re.search(rf"\bm\.{c}\b|[\"']{c}[\"']", src), f"{func} neither defines nor uses {c}"
        doc = comp.doc or ""
        assert doc.startswith("Eq. ("), (c, doc)
        assert re.search(rf"\({re.escape(eq)}\)", doc), f"doc of {c} does not cite Eq. ({eq}): {doc!r}"


# ============================================================================= analytic: one generator


def recursion(P_e, P_r_of_k, M, D, tau, inv_R, disc, dt=DT_D):
    """(dw, P_m) of the discrete (21c)-(21d) from the synchronous state dw = 0, P_m = P_e(t0),
    written here independently of the model: explicit/symplectic read step t on the right,
    implicit (backward Euler) reads t + dt; the set-point is that of the interval of t."""
    n = len(P_e)
    dw, Pm = np.zeros(n), np.zeros(n)
    Pm[0] = P_e[0]
    A = np.array([[M + dt * D, -dt], [dt * inv_R, tau + dt]])
    for k in range(n - 1):
        Pr = P_r_of_k[k]
        if disc == "implicit":
            dw[k + 1], Pm[k + 1] = np.linalg.solve(A, [M * dw[k] - dt * P_e[k + 1], tau * Pm[k] + dt * Pr])
        else:
            dw[k + 1] = dw[k] + dt / M * (Pm[k] - D * dw[k] - P_e[k])
            Pm[k + 1] = Pm[k] + dt / tau * (Pr - Pm[k] - inv_R * dw[k])
    return dw, Pm


def test_single_generator_post_step_steady_state(single):
    """Lossless network, one generator: P_e = P_d.  A fixed point of (21c)-(21d) has
    D dw = P_m - P_e and P_r = P_m + dw / R, i.e. dw = (P_r - P_d) / (D + 1/R): the frequency is
    back at synchronous speed iff the set-point equals the new load.  The penalty kappa makes the
    LP raise it: P_r(last interval) = 1.4 x 10 MW / 10 MVA = 1.4 pu, dw(T) = 0, P_m(T) = 1.4 pu."""
    case, d = single
    inst = d.instance
    P_d = 10.0 / case.settings["S_base"]  # load D1 = 10 MW on S_base = 10 MVA
    P_e = series(inst, inst.P_e, "2")
    expected_Pe = np.where(np.arange(N_D) >= K_STEP, STEP * P_d, P_d)  # event at t = 2.5 s, k = 50
    np.testing.assert_allclose(P_e, expected_Pe, atol=1e-9)  # (14) lossless; solver feasibility ~1e-10
    last = inst.TS.last()
    assert inst.P_r["2", inst.TS.first()].value == pytest.approx(P_d, abs=1e-9)  # (21f) initial equilibrium
    assert inst.P_r["2", last].value == pytest.approx(STEP * P_d, abs=1e-6)
    dw, Pm = series(inst, inst.dw, "2"), series(inst, inst.P_m, "2")
    assert abs(dw[-1]) < 1e-6  # returns to synchronous speed
    assert Pm[-1] == pytest.approx(STEP * P_d, abs=1e-6)
    assert dw.min() < -1e-3  # and it did dip: the step is a real disturbance (measured -3.3e-3 pu)


def test_single_generator_without_penalty_keeps_a_droop_deviation(single_kappa0):
    """kappa = 0 (and loss_penalty = kappa = 0): nothing prices dw, the LP lowers the set-point to
    cut the cost of P_m, and the steady state is the droop one dw = (P_r - P_d)/(D + 1/R) != 0
    with P_m = P_d + D dw (analytic fixed point, above; the transient of the last 2.5 s decays as
    exp(-6.6 t), the poles of (M s + D)(tau s + 1) + 1/R = 0 with Table I unit 2, to < 1e-8)."""
    case, d = single_kappa0
    inst = d.instance
    g = case.generators.loc["2"]
    P_new = STEP * 10.0 / case.settings["S_base"]
    Pr = inst.P_r["2", inst.TS.last()].value
    dw_T, Pm_T = inst.dw["2", inst.TD.last()].value, inst.P_m["2", inst.TD.last()].value
    assert Pr < P_new - 0.1  # set-point NOT raised to the load
    assert dw_T == pytest.approx((Pr - P_new) / (g["D"] + g["inv_R"]), abs=1e-6)
    assert Pm_T == pytest.approx(P_new + g["D"] * dw_T, abs=1e-6)
    assert abs(dw_T) > 1e-3


@pytest.mark.parametrize("disc", ["implicit", "explicit", "symplectic"])
def test_single_generator_trajectory_is_the_discrete_recursion(tiny_records, single, disc):
    """The LP's (dw, P_m) trajectory equals the recursion (21c)-(21d) run here in numpy from the
    LP's own set-points and P_e (independent implementation).  Tolerances: the LP's rows hold to
    HiGHS's primal feasibility tolerance 1e-7 (measured <= 9e-8), which (21d) divides by tau = 0.1 s,
    so P_m may differ by ~1e-6 pu (measured 7.7e-7, explicit); dw by 1e-7 (measured 7e-9).  A wrong
    set-point index or step would be off by > 1e-2 pu at the interval boundaries."""
    if disc == "implicit":
        case, d = single
    else:
        case = single_gen_case(tiny_records)
        d = solve_opf(case, discretization=disc, keep_instance=True)
    inst = d.instance
    g = case.generators.loc["2"]
    P_e = series(inst, inst.P_e, "2")
    P_r = np.array([inst.P_r["2", inst.ts_of[k]].value for k in inst.TD])
    dw, Pm = recursion(P_e, P_r, g["M"], g["D"], g["tau"], g["inv_R"], disc)
    np.testing.assert_allclose(series(inst, inst.dw, "2"), dw, atol=1e-7)
    np.testing.assert_allclose(series(inst, inst.P_m, "2"), Pm, atol=2e-6)
    # (21b): delta[t+1] - delta[t] = dt omega_s dw[t] (explicit) or dw[t+1] (implicit, symplectic)
    delta, dw_lp = series(inst, inst.delta, "2"), series(inst, inst.dw, "2")
    w = 2 * np.pi * case.settings["f_nom"]
    speed = dw_lp[:-1] if disc == "explicit" else dw_lp[1:]
    np.testing.assert_allclose(np.diff(delta), DT_D * w * speed, atol=1e-8)
    assert abs(dw_lp[-1]) < 1e-6


# ============================================================================= analytic: economic split


def pwl_cost(gen_row, S_base, H):
    """Table II cost C(P) = a P^2 + b P + c (P in MW, $/h), interpolated linearly between H + 1
    equally spaced breakpoints on [P_min, P_max] (Eqs. (22)-(24)); returns (breakpoints_pu, C_pwl)."""
    lo, hi = gen_row["P_g_min"] / S_base, gen_row["P_g_max"] / S_base
    bp = np.linspace(lo, hi, H + 1)
    C = gen_row["a"] * (bp * S_base) ** 2 + gen_row["b"] * bp * S_base + gen_row["c"]
    return bp, (lambda p: float(np.interp(p, bp, C)))


def economic_split(case, load_pu):
    """Brute force over the kinks: min C2(p) + C3(L - p) of two convex piecewise-linear costs is
    attained at a breakpoint of C2, at L minus a breakpoint of C3, or at an end of the feasible
    range; evaluate all of them.  Returns ({gen: P_pu}, cost $/h, margin to the runner-up $/h)."""
    S_base, H = case.settings["S_base"], int(case.settings["H"])
    (g1, r1), (g2, r2) = list(case.generators.iterrows())
    bp1, C1 = pwl_cost(r1, S_base, H)
    bp2, C2 = pwl_cost(r2, S_base, H)
    lo = max(bp1[0], load_pu - bp2[-1])
    hi = min(bp1[-1], load_pu - bp2[0])
    cand = np.unique(np.clip(np.concatenate([bp1, load_pu - bp2, [lo, hi]]), lo, hi))
    cost = np.array([C1(p) + C2(load_pu - p) for p in cand])
    order = np.argsort(cost)
    p = cand[order[0]]
    return {g1: p, g2: load_pu - p}, cost[order[0]], cost[order[1]] - cost[order[0]]


def test_cost_segments_are_the_table_II_chords(tiny_case):
    """beta_h of Eq. (22) = (C(P_h) - C(P_{h-1})) / (P_h - P_{h-1}) with C from Table II (P in MW)
    and H = 8 equal widths of 20 MW / 8 = 2.5 MW = 0.25 pu (tiny2 data)."""
    segs = cost_segments(tiny_case)
    S_base = tiny_case.settings["S_base"]
    for g, row in tiny_case.generators.iterrows():
        bp, C = pwl_cost(row, S_base, 8)
        np.testing.assert_allclose(segs[g]["breakpoints"], bp, atol=1e-15)
        np.testing.assert_allclose(segs[g]["widths"], 0.25, atol=1e-15)
        chords = np.diff([C(p) for p in bp]) / np.diff(bp)
        np.testing.assert_allclose(segs[g]["slopes"], chords, rtol=1e-12)
        # the chord of segment h is the marginal cost 2 a P_mid + b at its midpoint ($/MWh) x S_base
        mid = (bp[:-1] + bp[1:]) / 2 * S_base
        np.testing.assert_allclose(segs[g]["slopes"], (2 * row["a"] * mid + row["b"]) * S_base, rtol=1e-12)


def test_economic_split_before_the_step(tiny_case, tiny_dyn, tiny_std):
    """10 MW: the brute-force optimum is P("2") = 2.5 MW, P("3") = 7.5 MW (merit order of the
    chords 13.06 (3), 19.19 (3), 22.13 (2), 25.31 (3) $/MWh fills exactly 4 x 2.5 MW); it is
    unique (runner-up > 1 $/h dearer), so P_m(t0) must match to 1e-6 pu in both OPFs."""
    split, cost, margin = economic_split(tiny_case, 10.0 / 10.0)
    assert split == pytest.approx({"2": 0.25, "3": 0.75}, abs=1e-12)
    assert margin > 1.0  # next kink: 2.5 MW x (26.375 - 25.3125) $/MWh = 2.66 $/h
    for d in (tiny_dyn, tiny_std):
        inst = d.instance
        k0 = inst.TD.first()
        for g, p in split.items():
            assert inst.P_m[g, k0].value == pytest.approx(p, abs=1e-6), (inst.name, g)
    # standard OPF objective = that cost rate x dt / 3600 (lossless line, dw = 0)
    assert pyo.value(tiny_std.instance.objective) == pytest.approx(cost * DT_D / 3600.0, rel=1e-9)


def test_economic_split_after_the_step(tiny_case, tiny_dyn):
    """14 MW in the last interval: brute force gives P("2") = 6.5 MW, P("3") = 7.5 MW (the next
    chords are 26.38 (2) then 30.63 (2) < 31.44 (3)).  In steady state P_m = P_e + D dw and the
    split of P_e is free, so the LP holds the economic split once dw = 0; it keeps dw = 0 because
    cutting sum P_r by d saves (max chord / 3600) x sum D x d / sum(D + 1/R) $/s of fuel but
    costs kappa x d / sum(D + 1/R) $/s of penalty: kappa = 20 > kappa* = 306.25 / 3600 x 40 = 3.40."""
    split, _, margin = economic_split(tiny_case, STEP * 10.0 / 10.0)
    assert split == pytest.approx({"2": 0.65, "3": 0.75}, abs=1e-12)
    assert margin > 0.5  # next kink (P("2") = 5 MW): 1.5 MW x (31.4375 - 30.625) $/MWh = 1.22 $/h
    gens = tiny_case.generators
    # the dearest chord a cut could save on: unit "2" in its segment [5, 7.5] MW, a (5 + 7.5) + b $/MWh
    chord = (gens.loc["2", "a"] * (5.0 + 7.5) + gens.loc["2", "b"]) * tiny_case.settings["S_base"]  # $/h per pu
    kappa_star = chord / 3600.0 * gens["D"].sum()
    assert kappa_star == pytest.approx(3.40, abs=0.01)
    assert tiny_case.settings["kappa"] > kappa_star
    inst = tiny_dyn.instance
    kT = inst.TD.last()
    assert max(abs(inst.dw[g, kT].value) for g in inst.G) < 1e-6
    for g, p in split.items():
        assert inst.P_m[g, kT].value == pytest.approx(p, abs=1e-6), g
        assert inst.P_r[g, inst.TS.last()].value == pytest.approx(p, abs=1e-6), g


# ============================================================================= shipboard conservation


def _ship_tables(case, d):
    r = d.results
    return r.gen, r.bus, r.line


def linear_flows(case, bus, k_t):
    """Eqs. (3)-(4) recomputed here from theta, dV at time k_t and the line data (r, x, b_sh)."""
    out = {}
    th, dV = bus["theta"].xs(k_t, level="t"), bus["dV"].xs(k_t, level="t")
    for e, row in case.lines.iterrows():
        g, b = line_admittance(row["r"], row["x"])
        i, j = row["from_bus"], row["to_bus"]
        tij, dv = th[i] - th[j], dV[i] - dV[j]
        P_ij = dv * g - b * tij
        Q_ij = -(1 + 2 * dV[i]) * row["b_sh"] - dv * b - g * tij
        Q_ji = -(1 + 2 * dV[j]) * row["b_sh"] + dv * b + g * tij
        out[e] = (i, j, P_ij, -P_ij, Q_ij, Q_ji)
    return out


def test_ship_nodal_balances_close_at_every_bus_and_step(ship_case, ship_dyn):
    """(14)-(15) with the flows recomputed from theta and dV by (3)-(4) (not read from the LP's
    flow variables): residual < 1e-8 pu at every bus and step (measured ~3e-11 pu with HiGHS ipm)."""
    gen, bus, line = _ship_tables(ship_case, ship_dyn)
    gens = ship_case.generators
    worst_P = worst_Q = 0.0
    for t in gen.index.get_level_values("t").unique():
        Pe, Qe = gen["P_e"].xs(t, level="t"), gen["Q_e"].xs(t, level="t")
        Pd, Qd = bus["P_d"].xs(t, level="t"), bus["Q_d"].xs(t, level="t")
        loss = line["P_loss"].xs(t, level="t")
        flows = linear_flows(ship_case, bus, t)
        for i in ship_case.buses.index:
            inj_P = Pe[gens.index[gens["bus"] == i]].sum() - Pd[i]
            inj_Q = Qe[gens.index[gens["bus"] == i]].sum() - Qd[i]
            out_P = sum((f[2] if f[0] == i else f[3]) + loss[e] / 2 for e, f in flows.items() if i in f[:2])
            out_Q = sum((f[4] if f[0] == i else f[5]) for e, f in flows.items() if i in f[:2])
            worst_P, worst_Q = max(worst_P, abs(inj_P - out_P)), max(worst_Q, abs(inj_Q - out_Q))
    print(f"shipboard nodal balance residuals: P {worst_P:.2e} pu, Q {worst_Q:.2e} pu")
    assert worst_P < 1e-8 and worst_Q < 1e-8


def test_ship_loads_follow_the_event(ship_case, ship_dyn):
    """sum P_d = load_scale x 20 MW (data_xlsx/README: 14 loads summing to 20 MW) before 2.5 s and
    x 1.4 after (paper Sec. IV-B), in pu of 10 MVA."""
    bus = ship_dyn.results.bus
    total = bus["P_d"].groupby(level="t").sum().to_numpy()
    base = ship_case.loads["P_d"].sum() * ship_case.settings["load_scale"] / ship_case.settings["S_base"]
    assert ship_case.loads["P_d"].sum() == pytest.approx(20.0, abs=1e-9)
    np.testing.assert_allclose(total, np.where(np.arange(N_D) >= K_STEP, STEP * base, base), rtol=1e-12)


def test_ship_generation_equals_load_plus_losses(ship_dyn):
    """Summing (14) over buses: the linear flows cancel (P_ij + P_ji = 0 in Eq. (3)), so
    sum P_e = sum P_d + sum P_loss at every step (to 1e-8 pu)."""
    r = ship_dyn.results
    Pe = r.gen["P_e"].groupby(level="t").sum()
    Pd = r.bus["P_d"].groupby(level="t").sum()
    loss = r.line["P_loss"].groupby(level="t").sum()
    assert np.abs(Pe - Pd - loss).max() < 1e-8
    assert loss.min() > 0  # the cables are resistive, so there are losses (measured ~0.14 kW at t0)


def pwl_loss(case, theta_abs: np.ndarray, line_id: str) -> np.ndarray:
    """Eqs. (9)-(13) evaluated here: g theta_hat^2 interpolated between S + 1 equal breakpoints on
    [0, theta_bar_ij]; for a convex loss this is the segment fill sum alpha_s vartheta_s."""
    row = case.lines.loc[line_id]
    g, _ = line_admittance(row["r"], row["x"])
    bp = np.linspace(0.0, theta_bar_of(case)[line_id], int(case.settings["S"]) + 1)
    return np.interp(theta_abs, bp, g * bp**2)


def test_ship_losses_are_the_piecewise_linear_function_of_theta(ship_case, ship_dyn):
    """P_loss = PWL(|theta_ij|) at the solution (the relaxation (10)-(12) is exact): the summary's
    loss_relaxation_gap_MW and a recomputation here both < 1e-6 MW."""
    r = ship_dyn.results
    assert r.summary.loss_relaxation_gap_MW < 1e-6
    assert r.summary.loss_domain_max_used < 0.999  # no domain binds (docs/decisions.md)
    S_base = ship_case.settings["S_base"]
    worst = 0.0
    for e in ship_case.lines.index:
        sub = r.line.xs(e, level="line")
        worst = max(worst, np.abs(sub["P_loss"] - pwl_loss(ship_case, np.abs(sub["theta_ij"].to_numpy()), e)).max())
    print(f"shipboard |P_loss - PWL(|theta|)| max {worst * S_base:.2e} MW")
    assert worst * S_base < 1e-6


def test_ship_cost_lp_usd_is_the_segment_cost(ship_case, ship_dyn):
    """cost_lp_usd = sum_t sum_g (C_min + sum_h beta_h p_m,h) dt / 3600 (Eq. (22)), from the
    solution's segment variables (1e-12 relative), and = the Table II cost interpolated between
    the breakpoints at P_m (the convex fill; 1e-7 relative: ipm puts ~1e-8 pu in later segments)."""
    inst = ship_dyn.instance
    segs = cost_segments(ship_case)
    S_base, H = ship_case.settings["S_base"], int(ship_case.settings["H"])
    by_segments = sum(segs[g]["C_min"] + sum(segs[g]["slopes"][h - 1] * inst.p_m[g, h, k].value for h in inst.H)
                      for g in inst.G for k in inst.TD) * DT_D / 3600.0
    interp = 0.0
    for g, row in ship_case.generators.iterrows():
        _, C = pwl_cost(row, S_base, H)
        interp += sum(C(inst.P_m[g, k].value) for k in inst.TD) * DT_D / 3600.0
    s = ship_dyn.record()
    assert s["cost_lp_usd"] == pytest.approx(by_segments, rel=1e-12)
    assert s["cost_lp_usd"] == pytest.approx(interp, rel=1e-7)
    # and the objective = cost + penalty + loss_penalty dt sum P_loss (Eq. (21a) + docs/decisions.md)
    lp = s["loss_penalty"]  # the penalty the solve used (blank cell: params.default_loss_penalty)
    assert lp == pytest.approx(loss_penalty_of(ship_case), rel=1e-15) and not s["loss_repairs"]
    losses = lp * DT_D * ship_dyn.results.line["P_loss"].sum()
    assert s["objective"] == pytest.approx(s["cost_lp_usd"] + s["penalty_usd"] + losses, rel=1e-9)


def test_ship_initial_state_is_an_equilibrium(ship_dyn):
    """(21f) and no event before 2.5 s: dw = 0 and P_m constant over the first set-point interval
    (steps 0..49), to 1e-7 pu."""
    gen = ship_dyn.results.gen
    first = gen[gen.index.get_level_values("t") < T_STEP - 1e-9]
    assert len(first) == 4 * K_STEP
    assert first["dw"].abs().max() < 1e-7
    spread = first["P_m"].groupby(level="gen").agg(lambda s: s.max() - s.min())
    assert spread.max() < 1e-7
    pe0 = first["P_e"].groupby(level="gen").agg(lambda s: s.max() - s.min())
    assert pe0.max() < 1e-7


def test_ship_frequency_returns_to_synchronous_speed(ship_dyn):
    gen = ship_dyn.results.gen
    t_last = gen.index.get_level_values("t").max()
    assert t_last == pytest.approx(T - DT_D, abs=1e-12)  # T^D ends at T - dt^D
    dw = gen["dw"]
    assert dw.xs(t_last, level="t").abs().max() < 1e-6
    assert dw.min() < -1e-4  # the 40 % step does pull the frequency down first


def test_ship_standard_opf_matches_case0_at_t0(ship_case, ship_dyn, ship_std):
    """With the penalty dominant Case 0 holds the pre-step steady state, so its t0 active dispatch
    is the standard OPF's.  Measured: max |dP_m| = 1.5e-6 pu (15 W, on unit 2, the marginal unit),
    which is the difference in modelled losses: Case 0's reactive dispatch differs (Q_e by up to
    0.12 pu) because its EMF dE is one value over the whole horizon, which moves dV and theta a
    little.  Asserted: 1e-5 pu (0.1 kW) on P_m, and sum P_m differs by the loss difference (to 1e-7 pu)."""
    g0 = ship_dyn.results.gen.xs(0.0, level="t")
    gs = ship_std.results.gen.xs(0.0, level="t")
    dP = (g0["P_m"] - gs["P_m"]).abs()
    dQ = (g0["Q_e"] - gs["Q_e"]).abs()
    print(f"standard OPF vs Case 0 at t0: max |dP_m| {dP.max():.2e} pu, max |dQ_e| {dQ.max():.2e} pu")
    assert dP.max() < 1e-5
    loss0 = ship_dyn.results.line["P_loss"].xs(0.0, level="t").sum()
    losss = ship_std.results.line["P_loss"].xs(0.0, level="t").sum()
    assert (g0["P_m"].sum() - gs["P_m"].sum()) == pytest.approx(loss0 - losss, abs=1e-7)
    # the standard OPF is dw = 0, P_m = P_e = P_r (its initial-state constraints)
    assert gs["dw"].abs().max() < 1e-9
    np.testing.assert_allclose(gs["P_m"], gs["P_e"], atol=1e-8)
    np.testing.assert_allclose(gs["P_m"], gs["P_r"], atol=1e-8)


# ============================================================================= linearization vs AC


def lp_against_ac(case, std):
    """The standard OPF's t0 operating point, and a nonlinear AC power flow (Eqs. (1)-(2)) at the same
    injections: generator buses PV at |V| = 1 + dV and P = P_e - P_d from the LP, the reference
    generator's bus the slack, load buses PQ at -P_d, -Q_d (the simulator's network of the case,
    mgdispatch.sim.from_case.network, with its transformers and shunts)."""
    S_base = case.settings["S_base"]
    r = std.results
    bus, gen, line = (r.bus.xs(0.0, level="t"), r.gen.xs(0.0, level="t"), r.line.xs(0.0, level="t"))
    buses = list(case.buses.index)
    L = case.lines
    net = sim_network(case)
    P = -bus["P_d"].to_numpy().copy()
    Q = -bus["Q_d"].to_numpy().copy()
    types = ["PQ"] * len(buses)
    for g, row in case.generators.iterrows():
        i = buses.index(row["bus"])
        P[i] += gen.loc[g, "P_e"]
        types[i] = "PV"
    slack = buses.index(case.generators.loc[case.ref_gen, "bus"])
    types[slack] = "slack"
    V_lp = 1.0 + bus["dV"].to_numpy()
    pf = ac_power_flow(net, P, Q, V_lp, types)
    th_lp = bus["theta"].to_numpy() - bus["theta"].to_numpy()[slack]  # AC slack angle is 0
    S_ij, S_ji = line_flows(net, pf.V)
    dv = bus["dV"].loc[L["from_bus"]].to_numpy() - bus["dV"].loc[L["to_bus"]].to_numpy()
    g_line = np.array([line_admittance(a, b)[0] for a, b in zip(L["r"], L["x"])])
    m = dict(
        angle_err_rad=float(np.abs(np.angle(pf.V) - th_lp).max()),
        max_angle_rad=float(np.abs(np.angle(pf.V)).max()),
        V_err_pu=float(np.abs(np.abs(pf.V) - V_lp).max()),
        flow_err_MW=float(np.abs(S_ij.real - line["P_ij"].to_numpy()).max() * S_base),
        flow_err_pct=float((np.abs(S_ij.real - line["P_ij"].to_numpy()) / np.abs(S_ij.real)).max() * 100),
        max_flow_MW=float(np.abs(S_ij.real).max() * S_base),
        Q_flow_err_MVAr=float(np.abs(S_ij.imag - line["Q_ij"].to_numpy()).max() * S_base),
        loss_ac_kW=float((S_ij + S_ji).real.sum() * S_base * 1e3),
        loss_lp_kW=float(line["P_loss"].sum() * S_base * 1e3),
        loss_g_theta2_kW=float(line["P_loss_exact"].sum() * S_base * 1e3),
        # what (8) drops: g |V_i - V_j|^2 ~ g ((dV_i - dV_j)^2 + theta_ij^2) for V ~ 1
        loss_with_dV_kW=float((g_line * (dv**2 + line["theta_ij"].to_numpy() ** 2)).sum() * S_base * 1e3),
        slack_P_ac_MW=float(pf.P[slack] * S_base),
        slack_P_lp_MW=float(P[slack] * S_base),
        load_MW=float(bus["P_d"].sum() * S_base),
    )
    m["loss_err_kW"] = m["loss_ac_kW"] - m["loss_lp_kW"]
    m["V_lp_vs_ac_all_pu"] = float(np.abs(np.abs(pf.V) - (1.0 + bus["dV"].to_numpy())).max())
    return m


@pytest.fixture(scope="module")
def ac_vs_lp(ship_case, ship_std):
    return lp_against_ac(ship_case, ship_std)


@pytest.fixture(scope="module")
def ac_vs_lp_dV(ship_case):
    """The same with the voltage-difference loss term (8V), loss_terms = theta+dV."""
    case = ship_case.copy()
    case.settings["loss_terms"] = "theta+dV"
    return lp_against_ac(case, solve_opf(case, dynamics=False, solver="highs", formulation="paper"))


def test_linearized_network_vs_ac_power_flow(ac_vs_lp, record_property):
    """Loose bounds around the measured errors (HiGHS ipm, reconstructed shipboard data, t0 of the
    standard OPF; docs/validation_linearization.md): angles 6.8e-7 rad (of 3.0e-5 rad), |V| 1.4e-6
    pu, P_ij 0.76 kW = 0.10 % of the flow, Q_ij 0.039 MVAr."""
    m = ac_vs_lp
    for k, v in m.items():
        record_property(k, v)
    print("LP linearization vs AC power flow (shipboard, t0): " + ", ".join(f"{k}={v:.4g}" for k, v in m.items()))
    assert m["angle_err_rad"] < 2e-6
    assert m["V_err_pu"] < 5e-6
    assert m["flow_err_MW"] < 2e-3 and m["flow_err_pct"] < 0.3
    assert m["Q_flow_err_MVAr"] < 0.1


def test_linearized_losses_vs_ac_power_flow(ac_vs_lp):
    """Eq. (8) keeps only g theta^2 of the loss g |V_i - V_j|^2; on these resistive cables (r/x
    0.7-2.1) the power flows mostly through the voltage-magnitude term g (dV_i - dV_j) of Eq. (3),
    so the LP's losses (0.13 kW) are a small part of the AC losses (2.16 kW).  Asserted: the AC loss
    is g ((dV_i - dV_j)^2 + theta^2) summed over the lines to 5 % (measured 1 %), the LP's error
    stays under 3 kW = 0.015 % of the 20 MW load, and the slack unit picks it up."""
    m = ac_vs_lp
    assert m["loss_ac_kW"] > m["loss_lp_kW"] > 0
    assert m["loss_ac_kW"] == pytest.approx(m["loss_with_dV_kW"], rel=0.05)
    assert m["loss_err_kW"] < 3.0
    assert m["slack_P_ac_MW"] - m["slack_P_lp_MW"] == pytest.approx(m["loss_err_kW"] / 1e3, rel=0.05)


def test_voltage_loss_term_vs_ac_power_flow(ac_vs_lp, ac_vs_lp_dV):
    """Eq. (8V), loss_terms = theta+dV: on the shipboard cables (r/x 0.7-2.1) the AC loss is mostly
    g (dV_i - dV_j)^2 (test above); with the term the LP models it.  Measured (HiGHS ipm, t0 of the
    standard OPF, AC power flow at the LP's injections and voltages): LP loss 2.002 kW against AC
    1.925 kW (4.0 %; theta only: 0.131 against 2.174 kW, 94 % short), largest P_ij error 0.006 %
    of the flow (theta only 0.098 %), Q_ij 0.0037 MVAr (0.0148); and the dispatch that sees the term
    has lower real losses (1.925 against 2.174 kW).  Bounds: twice the measured errors."""
    m0, m1 = ac_vs_lp, ac_vs_lp_dV
    assert abs(m0["loss_err_kW"]) / m0["loss_ac_kW"] > 0.9  # theta only misses the voltage term
    assert abs(m1["loss_err_kW"]) / m1["loss_ac_kW"] < 0.08
    assert m1["flow_err_pct"] < 0.012 and m1["flow_err_pct"] < m0["flow_err_pct"] / 5
    assert m1["Q_flow_err_MVAr"] < 0.008
    assert m1["loss_ac_kW"] < m0["loss_ac_kW"]
    assert m1["V_err_pu"] < 5e-6 and m1["angle_err_rad"] < 2e-6
