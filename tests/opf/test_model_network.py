"""The network beyond the paper's cables (issue 17): transformers (tap, shift), bus shunts, the
apparent-power polygon (6S), the voltage-difference loss term (8V), and the loss treatment that is
right by default (default loss_penalty, loss domains resized where they bind, widened where they
make the LP infeasible).  Each number is a closed form on one or two buses, derived next to it, or
an equality between two solves of the same LP (the solver's tolerance: 1e-7 relative for HiGHS)."""
from __future__ import annotations

import math

import pytest

from mgdispatch.data.records import case_from_records
from mgdispatch.opf.params import default_loss_penalty
from mgdispatch.opf.solve import solve_opf

S_BASE = 10.0
GEN = dict(P_g_min=0.0, Q_g_min=-20.0, Q_g_max=20.0, X_g=0.25, M=6.4, D=20.0, tau=0.1, inv_R=54.0, c=0.0)


def two_bus(line=None, buses=None, gens=None, load=(8.0, 0.0), **system):
    """Bus 1 with a cheap unit, bus 2 with a dear one and the load, one branch 1 -> 2."""
    rec = {
        "system": dict(S_base=S_BASE, V_base=13.8, S=10, H=10, kappa=20.0, **system),
        "buses": buses or [dict(bus="1"), dict(bus="2")],
        "lines": [dict(line="T1", from_bus="1", to_bus="2", r=0.0, x=0.1) | (line or {})],
        "loads": [dict(load_id="D", bus="2", P_d=load[0], Q_d=load[1])],
        "generators": gens or [dict(gen="A", bus="1", P_g_max=20.0, a=0.1, b=10.0, **GEN),
                               dict(gen="B", bus="2", P_g_max=20.0, a=0.1, b=40.0, **GEN)],
    }
    return case_from_records(rec, "two-bus")


def at_t0(d):
    r = d.results
    line = r.line.xs(0.0, level="t") if len(r.line) else r.line
    return r.bus.xs(0.0, level="t"), r.gen.xs(0.0, level="t"), line


@pytest.mark.parametrize("formulation", ["paper", "compact"])
@pytest.mark.parametrize("tap, shift_deg", [(1.0, 0.0), (0.95, 0.0), (1.05, -10.0), (1.0, 20.0)])
def test_a_lossless_transformer_in_the_lp_is_the_linearized_closed_form(formulation, tap, shift_deg):
    """r = 0, b_sh = 0: the cheap unit A carries the whole 8 MW load (B costs 40 > 10 + 2 0.1 8),
    so P_ij = 0.8 pu; the linearized flow P_ij = -b theta_ij' = (theta_1 - theta_2 - shift) / x
    gives theta_2 = theta_1 - shift - x P_ij; and Q_ij = (dV_1' - dV_2) / x with
    dV_1' = (1 + dV_1) / tap - 1, the line's reactive flow (0 here: B's own Q is free)."""
    case = two_bus(line=dict(tap=tap, shift=shift_deg))
    d = solve_opf(case, dynamics=False, solver="highs", formulation=formulation)
    bus, gen, line = at_t0(d)
    x, phi = 0.1, math.radians(shift_deg)
    assert gen.loc["A", "P_e"] == pytest.approx(0.8, abs=1e-7)
    assert line.loc["T1", "P_ij"] == pytest.approx(0.8, abs=1e-7)
    th1, th2 = bus.loc["1", "theta"], bus.loc["2", "theta"]
    assert th1 - th2 - phi == pytest.approx(x * 0.8, abs=1e-8)
    dv1p = (1 + bus.loc["1", "dV"]) / tap - 1
    assert line.loc["T1", "Q_ij"] == pytest.approx((dv1p - bus.loc["2", "dV"]) / x, abs=1e-7)
    assert line.loc["T1", "Q_ji"] == pytest.approx(-line.loc["T1", "Q_ij"], abs=1e-7)  # no shunt, r = 0
    assert line.loc["T1", "theta_ij"] == pytest.approx(x * 0.8, abs=1e-8)  # the angle across the branch


def test_a_transformer_with_resistance_loses_g_theta_prime_squared():
    """A resistive transformer with a 10 degree shift: the modelled loss is the chord interpolation of
    g theta'^2 at theta' = theta_ij - shift, between g theta'^2 and that plus the chord error g w^2 / 4
    of the segment width w (not g theta_ij^2: the shift alone moves no power)."""
    case = two_bus(line=dict(r=0.02, tap=0.97, shift=10.0))
    d = solve_opf(case, dynamics=False, solver="highs", keep_instance=True)
    _, _, line = at_t0(d)
    th = line.loc["T1", "theta_ij"]
    g = 0.02 / (0.02**2 + 0.1**2)
    w = float(d.instance.seg_width["T1", 1])
    assert line.loc["T1", "P_loss_exact"] == pytest.approx(g * th**2, rel=1e-12)
    assert g * th**2 - 1e-9 <= line.loc["T1", "P_loss"] <= g * th**2 + g * w**2 / 4 + 1e-9
    assert abs(th) < 0.1  # about x P = 0.08 rad, far from the 10 degree (0.175 rad) shift


@pytest.mark.parametrize("V", [1.0, 1.03])
def test_a_bus_shunt_draws_and_injects_its_linearized_power(V):
    """One bus, V held at V (V_min = V_max): the shunt draws G_s V^2 ~ G_s (1 + 2 dV) and injects
    B_s V^2 ~ B_s (1 + 2 dV), dV = V - 1: P_g = P_d + G_s (1 + 2 dV), Q_g = Q_d - B_s (1 + 2 dV)."""
    G_s, B_s, P_d, Q_d = 0.5, 2.0, 8.0, 3.0  # MW, MVAr
    rec = {
        "system": dict(S_base=S_BASE, V_base=13.8),
        "buses": [dict(bus="1", V_min=V, V_max=V, G_s=G_s, B_s=B_s)],
        "loads": [dict(load_id="D", bus="1", P_d=P_d, Q_d=Q_d)],
        "generators": [dict(gen="A", bus="1", P_g_max=20.0, a=0.1, b=10.0, **GEN)],
    }
    d = solve_opf(case_from_records(rec, "shunt"), dynamics=False, solver="highs")
    _, gen, _ = at_t0(d)
    k = 1 + 2 * (V - 1)
    assert gen.loc["A", "P_e"] * S_BASE == pytest.approx(P_d + G_s * k, abs=1e-6)
    assert gen.loc["A", "Q_e"] * S_BASE == pytest.approx(Q_d - B_s * k, abs=1e-6)


def polygon_P_max(S, Q, sides):
    """The largest P with cos(a_n) P + sin(a_n) Q <= S for every side a_n = 2 pi n / sides (the rows
    of (6S)): the least (S - sin a Q) / cos a over the sides facing P > 0."""
    return min((S - math.sin(a) * Q) / math.cos(a)
               for a in (2 * math.pi * n / sides for n in range(sides)) if math.cos(a) > 1e-12)


@pytest.mark.parametrize("formulation", ["paper", "compact"])
@pytest.mark.parametrize("sides", [4, 16, 32])
def test_the_apparent_power_polygon_limits_the_flow(formulation, sides):
    """S_ij_max = 5 MVA on the branch, 3 MVAr of load that only the line can supply (B's Q pinned at 0):
    |Q_ij| = 0.3 pu, so the cheap unit sends the largest P of the polygon at that Q, between the
    circle's sqrt(5^2 - 3^2) = 4 MW and 1 / cos(pi / sides) times the circle (the outer approximation)."""
    gens = [dict(gen="A", bus="1", P_g_max=20.0, a=0.1, b=10.0, **GEN),
            dict(gen="B", bus="2", P_g_max=20.0, a=0.1, b=40.0, **(GEN | dict(Q_g_min=0.0, Q_g_max=0.0)))]
    case = two_bus(line=dict(S_ij_max=5.0), gens=gens, load=(8.0, 3.0), S_sides=sides)
    d = solve_opf(case, dynamics=False, solver="highs", formulation=formulation)
    _, _, line = at_t0(d)
    P, Q = line.loc["T1", "P_ij"] * S_BASE, line.loc["T1", "Q_ij"] * S_BASE
    assert abs(Q) == pytest.approx(3.0, abs=1e-6)
    assert P == pytest.approx(polygon_P_max(5.0, abs(Q), sides), abs=1e-5)
    assert 4.0 - 1e-6 <= P <= 5.0 / math.cos(math.pi / sides) + 1e-6


def test_without_ratings_nothing_changes_and_a_9900_MW_rating_is_no_limit():
    """MATPOWER's 9900 MW "no limit" as P_ij_max and S_ij_max on every shipboard line: the loss domain
    no longer depends on ratings, so the optimum is the one without (HiGHS simplex: the same vertex,
    1e-9 relative)."""
    from mgdispatch.data.records import records_of
    from mgdispatch.data.validate import read_case

    from conftest import SHIP

    base = read_case(SHIP)
    rec = records_of(base)
    for row in rec["lines"]:
        row["P_ij_max"] = row["S_ij_max"] = 9900.0
    rated = case_from_records(rec, "rated")
    a = solve_opf(base, dynamics=False, solver="highs", method="simplex")
    b = solve_opf(rated, dynamics=False, solver="highs", method="simplex")
    assert b.report.solve_status.objective == pytest.approx(a.report.solve_status.objective, rel=1e-9)
    assert b.instance is None and len(rated.lines) == 18


def test_the_default_loss_penalty_is_the_lowest_marginal_cost():
    """b + 2 a P_min of the cheapest unit (A: 10 $/MWh at P_min = 0) x S_base / 3600 = 10 x 10 / 3600."""
    assert default_loss_penalty(two_bus()) == pytest.approx(10.0 * S_BASE / 3600.0, rel=1e-15)


def test_a_domain_that_binds_is_resized_and_the_lp_solved_again():
    """The DC estimate shares the load by P_g_max (A 2 MW of 20 cheap ... B 198 dear), so the line's
    domain is sized for ~0.8 MW while A, the cheap unit, sends 8 MW: the domain binds, the wrapper
    resizes it from the solution's angle and solves again; at the end nothing binds and A carries the
    load less its own share of the losses (it sends 8 MW plus the modelled loss)."""
    gens = [dict(gen="A", bus="1", P_g_max=20.0, a=0.1, b=10.0, **GEN),
            dict(gen="B", bus="2", P_g_max=180.0, a=0.1, b=40.0, **GEN)]
    case = two_bus(line=dict(r=0.01), gens=gens)
    d = solve_opf(case, dynamics=False, solver="highs")
    s = d.record()
    assert s["loss_repairs"] and "resized" in s["loss_repairs"][0]
    assert s["loss_domain_max_used"] < 0.999 and not d.report.warnings
    _, gen, line = at_t0(d)
    assert gen.loc["B", "P_e"] == pytest.approx(0.0, abs=1e-7)
    assert gen.loc["A", "P_e"] == pytest.approx(0.8 + line.loc["T1", "P_loss"], abs=1e-7)


def test_a_unit_with_a_negative_p_g_min_absorbs_power_where_that_pays():
    """A dear unit A (50 $/MWh) at bus 1 that can absorb down to -5 MW (pumped storage; MATPOWER's negative
    PMIN, kept by the importer since issue 26), a cheap unit B (10 $/MWh) at bus 2 with the 8 MW load, a
    lossless line: A absorbs its 5 MW (it earns 50 $/MWh) and B makes 8 + 5 = 13 MW, so the cost rate is
    50 (-5) + 10 x 13 = -120 $/h and the line carries 5 MW from bus 2 to bus 1 (P_ij = -0.5 pu)."""
    gens = [dict(gen="A", bus="1", P_g_max=20.0, a=0.0, b=50.0, **{**GEN, "P_g_min": -5.0}),
            dict(gen="B", bus="2", P_g_max=20.0, a=0.0, b=10.0, **GEN)]
    case = two_bus(gens=gens)
    d = solve_opf(case, dynamics=False, solver="highs")
    _, gen, line = at_t0(d)
    assert gen.loc["A", "P_e"] == pytest.approx(-0.5, abs=1e-7) and gen.loc["B", "P_e"] == pytest.approx(1.3, abs=1e-7)
    assert line.loc["T1", "P_ij"] == pytest.approx(-0.5, abs=1e-7)
    assert d.summary.cost_usd * 3600.0 / case.settings["dt_D"] == pytest.approx(-120.0, abs=1e-5)


def test_a_negative_p_g_min_typed_without_a_source_is_a_warning_and_a_sourced_one_is_not():
    """The case above: A's -5 MW with no provenance row is one warning at its P_g_min cell (a minus sign may
    be a slip); with a provenance row naming its source (as the importer writes "gen.PMIN") there is none."""
    from mgdispatch.data.records import case_from_records, records_of

    gens = [dict(gen="A", bus="1", P_g_max=20.0, a=0.0, b=50.0, **{**GEN, "P_g_min": -5.0}),
            dict(gen="B", bus="2", P_g_max=20.0, a=0.0, b=10.0, **GEN)]
    case = two_bus(gens=gens)
    warned = [w for w in case.warnings if "P_g_min < 0" in w.message]
    assert len(warned) == 1 and "generator(s) 'A'" in warned[0].message and "'B'" not in warned[0].message
    assert warned[0].cell == case.locator.cell("generators", "A", "P_g_min")
    r = records_of(case)
    r["provenance"] = list(r.get("provenance", [])) + [dict(sheet="generators", key="A", column="P_g_min",
                                                            source="pump mode of the plant's data sheet")]
    assert not any("P_g_min < 0" in w.message for w in case_from_records(r).warnings)


def test_case0_starts_from_the_domains_the_standard_opf_settled_on(monkeypatch):
    """The case above in Case 0 (no event: one load instant, t0), with the standard OPFs asked for on any
    network (PRESIZE_MIN_BUSES = 0; by default from 31 buses): the standard OPF at t0's loads resizes T1's
    domain; Case 0 is built with that domain (its theta_bar is the standard OPF's floor) and needs no
    domain repair of its own, where without the standard OPF's floors it repairs."""
    from mgdispatch.opf import solve as solve_module
    from mgdispatch.opf.problem import LossSettings

    monkeypatch.setattr(solve_module, "PRESIZE_MIN_BUSES", 0)

    gens = [dict(gen="A", bus="1", P_g_max=20.0, a=0.1, b=10.0, **GEN),
            dict(gen="B", bus="2", P_g_max=180.0, a=0.1, b=40.0, **GEN)]
    case = two_bus(line=dict(r=0.01), gens=gens)
    std = solve_opf(case, dynamics=False, solver="highs")
    floor = std.report.loss.theta_floor["T1"]
    assert any("resized" in r for r in std.report.repairs)
    d = solve_opf(case, solver="highs", keep_instance=True)
    assert not any("domain" in r for r in d.report.repairs)
    assert d.instance.theta_bar["T1"] == pytest.approx(floor, rel=1e-12)
    assert d.record()["loss_domain_max_used"] < 0.999
    monkeypatch.setattr(solve_module, "standard_opf_domains", lambda *a, **k: (LossSettings(), None))
    assert any("resized" in r for r in solve_opf(case, solver="highs").report.repairs)


@pytest.mark.parametrize("formulation", ["paper", "compact"])
def test_a_domain_that_makes_the_lp_infeasible_is_widened(formulation):
    """loss_terms = theta+dV, 6 MVAr of load at bus 2 that only the line can bring (B's Q pinned at 0):
    u = dV_1' - dV_2 ~ x Q = 0.06 pu. The (8V) domain is sized from the active flow the DC estimate
    gives the line (A's share 20/200 of 8 MW: 0.8 MW, a drop of 3 x 0.08 x |z| = 0.024 pu), so
    u_abs <= u_bar makes the LP infeasible; the wrapper widens every domain x3 (0.072) and solves."""
    gens = [dict(gen="A", bus="1", P_g_max=20.0, a=0.1, b=10.0, **GEN),
            dict(gen="B", bus="2", P_g_max=180.0, a=0.1, b=40.0, **(GEN | dict(Q_g_min=0.0, Q_g_max=0.0)))]
    case = two_bus(line=dict(r=0.01), gens=gens, load=(8.0, 6.0), loss_terms="theta+dV")
    d = solve_opf(case, dynamics=False, solver="highs", formulation=formulation)
    s = d.record()
    assert any("infeasible" in r for r in s["loss_repairs"])
    _, _, line = at_t0(d)
    # Eqs. (3)-(4) with b_sh = 0 solved for u: [P; Q] = [[g, -b], [-b, -g]] [u; theta'], so u = r P + x Q
    P, Q = line.loc["T1", "P_ij"], line.loc["T1", "Q_ij"]
    assert line.loc["T1", "u_ij"] == pytest.approx(0.01 * P + 0.1 * Q, abs=1e-7)
    assert Q == pytest.approx(0.6, abs=0.01)  # the load's 6 MVAr (plus what x I^2 takes, ~0.4 %)
    assert s["loss_domain_max_used"] < 0.999 and not d.report.warnings


def test_losses_forced_as_a_dump_load_are_reported_after_the_repairs():
    """P_g_min = 12 MW against an 8 MW load: the LP can only balance by modelled losses (the relaxation
    used as a dump), whatever the penalty; the wrapper raises loss_penalty MAX_REPAIRS times, then
    warns that the losses exceed the loss of the angles (never a silent phantom load)."""
    gens = [dict(gen="A", bus="1", P_g_max=20.0, a=0.1, b=10.0, **(GEN | dict(P_g_min=12.0)))]
    case = two_bus(line=dict(r=0.05, x=0.1), gens=gens)
    d = solve_opf(case, dynamics=False, solver="highs")
    s = d.record()
    assert s["loss_relaxation_gap_MW"] > 1.0
    assert any("loss_penalty raised" in r for r in s["loss_repairs"])
    assert any("dump load" in w and "still so" in w for w in d.report.warnings)


def test_a_cold_solve_with_a_fixed_domain_is_told_the_workbook_cells():
    """The same dump, theta_bar given (its domains fixed: no resize) and loss_penalty blank: the
    cold solve raises the penalty and its warning names the workbook's way out ("still so with
    loss_penalty"), not the re-solve engine's set_loss_penalty (the text once chosen from the repair
    flags, which a fixed theta_bar made look like the engine's)."""
    gens = [dict(gen="A", bus="1", P_g_max=20.0, a=0.1, b=10.0, **(GEN | dict(P_g_min=12.0)))]
    case = two_bus(line=dict(r=0.05, x=0.1), gens=gens, theta_bar=1.0)
    d = solve_opf(case, dynamics=False, solver="highs")
    assert any("dump load" in w and "still so" in w for w in d.report.warnings)
    assert not any("set_loss_penalty" in w or "Dispatcher" in w for w in d.report.warnings)
