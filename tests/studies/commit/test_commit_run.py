"""Unit commitment (issue 28, docs/commitment.md): the line-ups of an operating day chosen at least cost
such that every running unit's trip keeps the simulated frequency within the limits, by exact
enumeration with a dynamic programme and by the MILP on HiGHS, which must agree."""
from __future__ import annotations


import pytest

from mgdispatch.data.commit_input import read_commitment
from mgdispatch.data.records import write_commitment
from mgdispatch.errors import WorkbookError
from mgdispatch.studies.commit.lineup import Judgement, level_of
from mgdispatch.studies.commit.milp import milp_schedule
from mgdispatch.studies.commit.run import candidate_lineups, run_commitment
from mgdispatch.studies.commit.schedule import Rules, dp_schedule

#: The hand case's units on one bus: costs linear (a = 0), so each line-up's optimal dispatch and its cost
#: per hour follow by hand; dynamics of the paper's Table I units 2 and 3 (their values only matter to the
#: nadir, which no limit binds here).
HAND_UNITS = {"A": dict(b=20.0, c=50.0, M=6.4, D=20.0, tau=0.1, inv_R=54.0),
              "B": dict(b=30.0, c=20.0, M=3.01, D=20.0, tau=0.083, inv_R=25.0)}
HAND_LOAD_MW = 10.0


def hand_records(periods, units=(), commitment=None, f_min=None, storage=(), fleet=None):
    """A single bus (a copper plate: no losses), two 20 MW units (or ``fleet``: name -> HAND_UNITS-like
    values with P_g_max), one 10 MW load, each unit's trip at 0.5 s in a 5 s horizon."""
    fleet = fleet or {g: dict(u, P_g_max=20.0) for g, u in HAND_UNITS.items()}
    gens = [dict(gen=g, bus="1", P_g_min=0.0, Q_g_min=-10.0, Q_g_max=10.0, X_g=0.25, a=0.0, **u)
            for g, u in fleet.items()]
    case = {"system": dict(S_base=10.0, V_base=13.8, T=5.0, dt_D=0.05, dt_S=2.5, H=4, S=4, kappa=20.0,
                           security_lp="case0", discretization="exact", fast_grid="reduced", f_min=f_min),
            "buses": [dict(bus="1")], "lines": [],
            "loads": [dict(load_id="D1", bus="1", P_d=HAND_LOAD_MW, Q_d=2.0)],
            "generators": gens, "agc": [dict(gen="A", alpha=0.5), dict(gen="B", alpha=0.5)],
            "contingencies": [dict(contingency=f"trip_{g}", kind="gen_trip", element=g, t=0.5) for g in fleet],
            "storage": list(storage)}
    side = {"periods": periods, "units": list(units), "commitment": commitment or {"method": "enumerate"}}
    return case, side


def hand_workbook(tmp_path, periods, units=(), commitment=None, f_min=None, name="hand.xlsx", storage=(), fleet=None):
    case, side = hand_records(periods, units, commitment, f_min, storage, fleet)
    return write_commitment(side, tmp_path / name, with_case=case)


def test_two_units_on_one_bus_follow_by_hand(tmp_path):
    """Per hour at 10 MW: A alone 50 + 20 x 10 = $250, B alone 20 + 30 x 10 = $320, both 50 + 20 + 20 x 10 =
    $270 (A carries the load, B at 0).  Without security A alone is the cheapest; with the trip of every
    running unit a lone unit's trip leaves nothing (infeasible), so both run: $270/h.  Two hours: $540 and
    $500.  Tolerance 1e-6 relative: the LP's and the simulation's tolerances (the steady base case's P_m
    is its set-point)."""
    wb = hand_workbook(tmp_path, [dict(period="p1", duration_h=2.0)])
    for method in ("enumerate", "milp"):
        c = run_commitment(wb, method=method)
        assert c.plans["secured"].lineups == [("A", "B")]
        assert c.plans["secured"].total_usd == pytest.approx(540.0, rel=1e-6)
        assert c.plans["unsecured"].lineups == [("A",)]
        assert c.plans["unsecured"].total_usd == pytest.approx(500.0, rel=1e-6)
        assert c.plans["all_on"].total_usd == pytest.approx(540.0, rel=1e-6)
        assert c.cost_of_security_usd["vs_unsecured"] == pytest.approx(40.0, rel=1e-5)
        # the parts by hand: both run, A's 10 MW at 20 $/MWh (fuel) and c_A + c_B = 70 $/h (no-load), 2 h;
        # without security A alone: the same fuel, c_A = 50 $/h; no battery, no start (both on before)
        for key, no_load in (("secured", 140.0), ("unsecured", 100.0)):
            b = c.breakdown_usd(key)
            assert b["fuel_usd"] == pytest.approx(400.0, rel=1e-6) and b["no_load_usd"] == pytest.approx(no_load)
            assert b["battery_usd"] == 0.0 and b["startup_usd"] == 0.0
        j = c.judgement(0, ("A",))
        if method == "enumerate":
            assert j.status == "infeasible" and "trip of A" in j.why
        else:  # the MILP's capacity row after a trip (C2) never proposes it
            assert j is None


def test_one_period_all_on_equals_the_security_study(tmp_path):
    """With one period whose every unit must run, the secured schedule is the security study's dispatch of
    the workbook's case: its cost per hour is the study's secured base case's cost over T, per hour."""
    from mgdispatch.data.validate import read_case
    from mgdispatch.studies.security.study import run_security_study

    wb = hand_workbook(tmp_path, [dict(period="p1", duration_h=1.0, must_run="A; B")], f_min=59.0)
    c = run_commitment(wb)
    study = run_security_study(read_case(wb))
    per_hour = study.outcomes["secure"][0].cost_usd * 3600.0 / 5.0
    assert c.plans["secured"].lineups == [("A", "B")]
    assert c.plans["secured"].total_usd == pytest.approx(per_hour, rel=1e-9)
    j = c.judgement(0, ("A", "B"))
    secured_nadirs = {o.scenario: o.nadir_hz for o in study.outcomes["secure"]}
    assert j.nadir_hz == pytest.approx(secured_nadirs[j.binding], abs=1e-9)


def test_a_load_no_line_up_carries_is_named_by_its_cell(tmp_path):
    """41 MW against 2 x 20 MW: refused before anything is solved, at the period's load_scale cell (C3)."""
    wb = hand_workbook(tmp_path, [dict(period="p1", duration_h=1.0), dict(period="p2", duration_h=1.0,
                                                                          load_scale=4.1)])
    with pytest.raises(WorkbookError) as err:
        read_commitment(wb)
    where = [i.where for i in err.value.issues]
    assert where == ["periods!C3"], err.value.issues
    assert "41 MW" in err.value.issues[0].message


def test_bad_names_are_named_by_their_cells(tmp_path):
    wb = hand_workbook(tmp_path, [dict(period="p1", duration_h=1.0, must_run="A; Z", contingencies="nope",
                                       unavailable="A")], units=[dict(gen="Q")],
                       commitment={"trips": "every_running"})
    with pytest.raises(WorkbookError) as err:
        read_commitment(wb)
    text = "\n".join(f"{i.where}: {i.message}" for i in err.value.issues)
    assert "no generator 'Z'" in text and "no contingency 'nope'" in text
    assert "both must run and are unavailable" in text
    assert "units!A2" in text  # the unknown generator of the units sheet


def test_a_period_no_line_up_secures_is_named(tmp_path):
    """A nadir limit of 59.99 Hz: no line-up of the hand case survives a trip within 10 mHz, so the run
    ends with the period named at its cell, not a solver failure."""
    wb = hand_workbook(tmp_path, [dict(period="p1", duration_h=1.0)], f_min=59.99)
    with pytest.raises(WorkbookError) as err:
        run_commitment(wb)
    assert err.value.issues[0].where == "periods!C2"
    assert "no line-up judged is secure" in err.value.issues[0].message


def fleet_book(tmp_path, P_max: dict, periods, units=(), M=None, trips="listed", costs=None):
    """A single-bus fleet whose line-ups a stub judges (no LP): units g with P_g_max[g], Table II costs
    ``costs[g] = (a, b, c)`` (default 0, 1, 0: the MILP's bound (C1) far below every stub cost), a 10 MW
    load, each unit's trip."""
    costs = costs or {}
    gens = [dict(gen=g, bus="1", P_g_min=0.0, P_g_max=p, Q_g_min=-10.0, Q_g_max=10.0, X_g=0.25,
                 **dict(zip("abc", costs.get(g, (0.0, 1.0, 0.0)))),
                 M=(M or {}).get(g, 4.0), D=20.0, tau=0.1, inv_R=30.0) for g, p in P_max.items()]
    case = {"system": dict(S_base=10.0, V_base=13.8, T=5.0), "buses": [dict(bus="1")], "lines": [],
            "loads": [dict(load_id="D1", bus="1", P_d=HAND_LOAD_MW, Q_d=2.0)], "generators": gens,
            "contingencies": [dict(contingency=f"trip_{g}", kind="gen_trip", element=g, t=0.5) for g in P_max]}
    wb = write_commitment({"periods": periods, "units": list(units), "commitment": {"trips": trips}},
                          tmp_path / "fleet.xlsx", overwrite=True, with_case=case)
    return read_commitment(wb)


def stub_search(book, case, cost_of):
    """Both methods over a stub judge: ``cost_of(lineup, level)`` is $/h, or None for an insecure line-up."""
    rules = Rules.of(case, book)
    levels = [level_of(r) for _, r in book.periods.iterrows()]
    allowed = [(set(r["must_run"]), set(r["unavailable"])) for _, r in book.periods.iterrows()]
    gens = [str(g) for g in case.generators.index]
    judged = []

    def judge_many(pairs):
        judged.extend(pairs)
        return {(L, lev): Judgement(L, lev, True, "secure" if cost_of(L, lev) is not None else "insecure",
                                    cost_of(L, lev)) for L, lev in pairs}

    hours = [float(h) for h in book.periods["duration_h"]]
    cands = [candidate_lineups(gens, must, off) for must, off in allowed]
    costs = [{L: cost_of(L, lev) * h for L in Ls if cost_of(L, lev) is not None}
             for Ls, lev, h in zip(cands, levels, hours)]
    dp = dp_schedule(rules, hours, costs)
    milp, record = milp_schedule(case, book, rules, levels, judge_many, allowed)
    return dp, milp, record, judged


def test_minimum_down_time_and_start_up_cost_by_hand(tmp_path):
    """X is cheap but stopped 1 h before the day with a 2 h minimum down time; Y runs.  Three 1 h periods,
    $/h: Y alone 100, X alone 10, both 60.  X may start from the second period on: Y, X, X costs 100 + 10 +
    10 + X's start; Y throughout 300.  A $150 start: 270 (X from the second period); a $200 start: 320 > 300,
    so Y throughout.  Both methods give the hand optimum."""
    per_h = {("Y",): 100.0, ("X",): 10.0, ("X", "Y"): 60.0}
    periods = [dict(period=f"p{i}", duration_h=1.0) for i in range(3)]
    for start, total, lineups in ((150.0, 270.0, [("Y",), ("X",), ("X",)]), (200.0, 300.0, [("Y",)] * 3)):
        units = [dict(gen="X", startup_cost=start, min_down=2.0, initial_status="off", initial_hours=1.0),
                 dict(gen="Y", initial_status="on")]
        book, case = fleet_book(tmp_path, {"X": 20.0, "Y": 20.0}, periods, units)
        dp, milp, _, _ = stub_search(book, case, lambda L, lev: per_h[L])
        for plan in (dp, milp):
            assert plan.lineups == lineups, plan
            assert plan.total_usd == pytest.approx(total, rel=1e-9)


def test_minimum_up_time_holds_a_started_unit(tmp_path):
    """Y, started in the second of four 1 h periods (the only line-up of it: X is unavailable there), must run
    3 h: in periods 2-4 although X alone is cheaper in the last two.  $/h: X 10, Y 50, both 70; hand optimum
    X, Y, Y, Y = 10 + 150 + Y's $5 start = $165 (X stopping in period 2 with min_up 0); Y from the start
    (Y, Y, Y, X) costs 150 + 10 + 5 + X's $1 restart = $166, and X alongside Y in any period $20 more."""
    per_h = {("X",): 10.0, ("Y",): 50.0, ("X", "Y"): 70.0}
    periods = [dict(period="p0", duration_h=1.0), dict(period="p1", duration_h=1.0, unavailable="X"),
               dict(period="p2", duration_h=1.0), dict(period="p3", duration_h=1.0)]
    units = [dict(gen="X", startup_cost=1.0, initial_status="on"),
             dict(gen="Y", startup_cost=5.0, min_up=3.0, initial_status="off")]
    book, case = fleet_book(tmp_path, {"X": 20.0, "Y": 20.0}, periods, units)
    dp, milp, _, _ = stub_search(book, case, lambda L, lev: per_h[L])
    for plan in (dp, milp):
        assert plan.lineups == [("X",), ("Y",), ("Y",), ("Y",)], plan
        assert plan.total_usd == pytest.approx(165.0, rel=1e-9)
        assert plan.starts == 1


def economic_dispatch_usd_h(costs: dict, P_max: dict, lineup, load: float) -> float:
    """The least Table II cost per hour [$] of ``load`` MW over the line-up's units on a copper plate (P_g_min
    = 0): the equal-marginal-cost split, by bisection on the marginal cost lambda (an independent
    computation of what the judge's LP does without network)."""
    def output(lam):
        return {g: min(P_max[g], max(0.0, (lam - costs[g][1]) / (2 * costs[g][0]))) for g in lineup}
    lo, hi = 0.0, 1e4
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if sum(output(mid).values()) < load else (lo, mid)
    P = output(hi)
    return sum(costs[g][0] * P[g] ** 2 + costs[g][1] * P[g] + costs[g][2] for g in lineup)


def test_enumeration_and_milp_agree_on_a_five_unit_day(tmp_path):
    """Five units, eight periods of 0.5-2 h at three load levels, minimum up/down times and start costs, a
    stub judge whose line-ups are secure when their inertia and their capacity after the largest trip
    suffice (more at a higher load), costed by the economic dispatch of the load plus 3 % (for losses) and
    a redispatch charge of $15/h per unit short of three (security re-dispatch): the MILP reaches the dynamic
    programme's optimum (1e-6 relative, the issue's agreement) judging fewer line-ups (14 of 93 when written).
    A six-unit, twelve-period version of it takes the MILP minutes (docs/performance.md)."""
    P_max = {"g1": 8.0, "g2": 8.0, "g3": 6.0, "g4": 6.0, "g5": 4.0}
    M = {"g1": 6.0, "g2": 6.0, "g3": 4.0, "g4": 4.0, "g5": 2.0}
    costs = {"g1": (0.8, 18.0, 30.0), "g2": (0.9, 17.0, 32.0), "g3": (1.2, 20.0, 20.0), "g4": (1.1, 21.0, 21.0),
             "g5": (2.0, 24.0, 12.0)}
    scales = [0.6, 1.0, 1.4, 1.4, 1.0, 0.6, 1.4, 0.6]
    hours = [1.0, 0.5, 2.0, 1.0, 1.0, 2.0, 0.5, 1.0]
    periods = [dict(period=f"p{i:02d}", duration_h=h, load_scale=s) for i, (h, s) in enumerate(zip(hours, scales))]
    units = [dict(gen=g, startup_cost=10.0 + 5 * i, min_up=1.5 if i % 2 else 1.0, min_down=1.0,
                  initial_status="on" if i < 3 else "off", initial_hours=0.5) for i, g in enumerate(P_max)]
    book, case = fleet_book(tmp_path, P_max, periods, units, M=M, trips="every_running", costs=costs)

    def cost_of(L, lev):
        load = HAND_LOAD_MW * lev.load_scale
        cap = sum(P_max[g] for g in L)
        if sum(M[g] for g in L) < 8.0 * lev.load_scale or cap - max(P_max[g] for g in L) < load:
            return None
        return economic_dispatch_usd_h(costs, P_max, L, 1.03 * load) + 15.0 * max(0, 3 - len(L))

    dp, milp, record, judged = stub_search(book, case, cost_of)
    assert dp is not None and milp is not None
    assert milp.total_usd == pytest.approx(dp.total_usd, rel=1e-6)
    levels = {s for s in scales}
    assert len(set(judged)) < len(levels) * (2 ** len(P_max) - 1)
    assert record["rounds"] >= 2


def test_commit_command_writes_its_folder_with_hostile_text_escaped(tmp_path, capsys):
    """`mgdispatch commit`: report.html, report.md, summary.json and results.xlsx, with a period id and mode
    that are markup and formulas kept as text everywhere; a folder holding the user's files is refused."""
    import json

    import openpyxl

    from mgdispatch.cli import main

    period, mode = '=HYPERLINK("http://example.invalid","x")', "<script>alert(1)</script> [a](javascript:x)"
    wb = hand_workbook(tmp_path, [dict(period=period, duration_h=1.0, mode=mode)])
    out = tmp_path / "out"
    assert main(["commit", str(wb), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "secured commitment" in printed and "$270.00" in printed
    summary = json.loads((out / "summary.json").read_text())["commitment"]
    assert summary["schedules"]["secured"]["total_usd"] == pytest.approx(270.0, rel=1e-6)
    assert summary["periods"][0]["period"] == period and summary["periods"][0]["secured"]["lineup"] == ["A", "B"]
    page = (out / "report.html").read_text()
    assert "<script>alert" not in page and "&lt;script&gt;" in page
    md = (out / "report.md").read_text()
    assert "<script" not in md and "](javascript:" not in md
    book = openpyxl.load_workbook(out / "results.xlsx")
    cells = [c for ws in book.worksheets for row in ws.iter_rows() for c in row if c.value == period]
    assert cells and all(c.data_type == "s" for c in cells)
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("the user's")
    assert main(["commit", str(wb), "--out", str(tmp_path / "mine"), "--quiet"]) != 0
    assert (tmp_path / "mine" / "notes.txt").read_text() == "the user's"


def test_a_falling_cost_keeps_the_milp_exact(tmp_path):
    """A unit whose linear cost b is negative runs to its P_g_max in the MILP's bound (C1); the lift of its
    judged cost (C4) must count that, or the MILP keeps proposing it (review of issue 28).  $/h: X alone 19,
    Y alone 10, both 19: the optimum is Y alone, $10, for both methods."""
    book, case = fleet_book(tmp_path, {"X": 20.0, "Y": 20.0}, [dict(period="p0", duration_h=1.0)],
                            costs={"X": (0.0, -1.0, 29.0), "Y": (0.0, 1.0, 0.0)})
    per_h = {("X",): 19.0, ("Y",): 10.0, ("X", "Y"): 19.0}
    dp, milp, _, _ = stub_search(book, case, lambda L, lev: per_h[L])
    for plan in (dp, milp):
        assert plan.lineups == [("Y",)] and plan.total_usd == pytest.approx(10.0, rel=1e-9)


def test_every_unit_on_obeys_the_minimum_down_time(tmp_path, monkeypatch):
    """X stopped at the start of the day with a 3 h minimum down time cannot be on in the first periods:
    "every unit on" has no schedule then (it was costed as if X ran from the first hour)."""
    import mgdispatch.studies.commit.run as run

    per_h = {("X",): 10.0, ("Y",): 30.0, ("X", "Y"): 35.0}
    monkeypatch.setattr(run, "judge", lambda case, book, L, lev, secured=True, solver=None:
                        Judgement(L, lev, secured, "secure", per_h[L]))
    periods = [dict(period=f"p{i}", duration_h=1.0) for i in range(3)]
    units = [dict(gen="X", min_down=3.0, initial_status="off", initial_hours=0.0), dict(gen="Y", initial_status="on")]
    book, case = fleet_book(tmp_path, {"X": 20.0, "Y": 20.0}, periods, units)
    c = run.run_commitment("unused", method="enumerate", book_case=(book, case))
    assert c.plans["secured"].lineups == [("Y",)] * 3
    assert c.plans["all_on"] is None and c.cost_of_security_usd["vs_all_on"] is None


def test_report_case_commit_is_the_commit_command(tmp_path, capsys):
    """`mgdispatch report WB --case commit` writes the commitment's folder, as `mgdispatch commit` does."""
    import json

    from mgdispatch.cli import main

    wb = hand_workbook(tmp_path, [dict(period="p1", duration_h=1.0)])
    assert main(["report", str(wb), "--case", "commit", "--out", str(tmp_path / "rep"), "--quiet"]) == 0
    assert "$270.00" in capsys.readouterr().out
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())["commitment"]
    assert summary["schedules"]["unsecured"]["total_usd"] == pytest.approx(250.0, rel=1e-6)


#: A battery on the hand case's bus with a droop of K_b = 20 pu (its share of a lost output beside B's D +
#: 1/R = 20 + 25 pu: 20 / 65 of it).
HAND_BATTERY = dict(storage="BESS", bus="1", P_dis_max=5.0, P_ch_max=5.0, SoC_0=0.5, SoC_min=0.1, K_b=20.0,
                    eta_dis=0.95)


@pytest.mark.parametrize("E_max, secure", [(4.0, True), (2.0, False)])
def test_a_battery_must_hold_the_energy_to_bridge_a_trip(tmp_path, E_max, secure):
    """Storage as reserve: after the trip of A (10 MW, both units running), B and the battery share the
    loss by D + 1/R = 45 pu against K_b = 20 pu, so the battery keeps up 10 x 20 / 65 = 3.077 MW above its
    set-point in the quasi-steady state; for battery_bridge_h = 0.25 h at eta_dis = 0.95 that is 0.810 MWh
    (closed form; 1e-4 relative: 4.5 s after the trip the quasi-steady state is reached to 1e-12 when written).  With E_max = 4 MWh it holds 1.6
    MWh above SoC_min: secure; with 2 MWh, 0.8 MWh: not, and with the lone units' trips infeasible no
    line-up is secure, so the period is named."""
    wb = hand_workbook(tmp_path, [dict(period="p1", duration_h=1.0)], storage=[dict(HAND_BATTERY, E_max=E_max)])
    if secure:
        c = run_commitment(wb)
        j = c.judgement(0, ("A", "B"))
        assert j.ok and j.bridge_mwh == pytest.approx(10 * 20 / 65 * 0.25 / 0.95, rel=1e-4)
    else:
        with pytest.raises(WorkbookError) as err:
            run_commitment(wb)
        assert "battery BESS" in err.value.issues[0].message and "0.8" in err.value.issues[0].message


@pytest.mark.parametrize("battery, short", [(None, True), (dict(HAND_BATTERY, E_max=4.0), False),
                                            (dict(HAND_BATTERY, E_max=4.0, SoC_0=0.1), True)])
def test_a_battery_counts_in_the_capacity_after_a_trip(tmp_path, battery, short):
    """Storage as reserve in the necessary conditions: at 22 MW (load_scale 2.2) both 20 MW units carry the
    load, and after the trip of A the 20 MW of B fall 2 MW short; a battery of P_dis_max = 5 MW covers them
    (20 + 5 >= 22), one at SoC_min gives nothing.  The same sum decides the commitment's (C2) and the security
    study's check_coverable (arithmetic of the sheet's values, exact)."""
    from mgdispatch.data.validate import read_case
    from mgdispatch.opf.security import check_coverable, contingencies
    from mgdispatch.studies.commit.lineup import capacity_shortfall

    wb = hand_workbook(tmp_path, [dict(period="p1", duration_h=1.0, load_scale=2.2)],
                       storage=[battery] if battery else [])
    book, case = read_commitment(wb)
    why = capacity_shortfall(case, book, ("A", "B"), level_of(book.periods.iloc[0]))
    assert (why is not None) == short
    if short:
        assert "after the trip of A the units left give 20 MW" in why
    x = read_case(wb)
    x.settings["load_scale"] = 2.2
    if short:
        with pytest.raises(WorkbookError, match="contingency trip_A"):
            check_coverable(x, contingencies(x))
    else:
        check_coverable(x, contingencies(x))


#: The standby case: A (12 MW) and B (8 MW) run; C (a third set of B's dynamics, dearer) may stand by.
STANDBY_FLEET = {"A": dict(HAND_UNITS["A"], P_g_max=12.0), "B": dict(HAND_UNITS["B"], P_g_max=8.0),
                 "C": dict(HAND_UNITS["B"], b=40.0, P_g_max=8.0)}


@pytest.mark.parametrize("E_max, unavailable, c_max, secure, need_h", [
    (4.0, "", 8.0, False, 0.75), (8.0, "", 8.0, True, 0.75), (8.0, "C", 8.0, False, None),
    (8.0, "", 1.5, False, None)])
def test_a_battery_bridges_until_a_standby_set_starts(tmp_path, E_max, unavailable, c_max, secure, need_h):
    """After the trip of A (10 MW; A carries the load, B at 0), B and the battery share the loss as in the
    two-unit case: the battery 3.077 MW, B's electrical output 6.923 MW (its governor's 3.846 and its
    damping's 3.077, which it must give as P_m once the frequency is restored), so B has 8 - 6.923 = 1.077 MW
    of headroom, less than the battery's share: the battery must hold it until C is started (startup_time 0.5 h) besides
    battery_bridge_h = 0.25 h: 3.077 x 0.75 / 0.95 = 2.429 MWh (closed form, 1e-4 relative as above).  4 MWh
    hold 1.6 MWh above SoC_min: insecure; 8 MWh hold 3.2: secure.  With C unavailable, or too small for the
    3.077 - 1.077 = 2.0 MW B cannot take (P_g_max 1.5 MW), nothing relieves the battery: insecure, whatever
    it holds."""
    from mgdispatch.studies.commit.lineup import bridges, judge

    wb = hand_workbook(tmp_path, [dict(period="p1", duration_h=1.0, unavailable=unavailable)],
                       units=[dict(gen="C", startup_time=0.5, initial_status="off")],
                       fleet={**STANDBY_FLEET, "C": dict(STANDBY_FLEET["C"], P_g_max=c_max)},
                       storage=[dict(HAND_BATTERY, E_max=E_max)])
    book, case = read_commitment(wb)
    assert bridges(case, book)
    j = judge(case, book, ("A", "B"), level_of(book.periods.iloc[0], standby=True))
    assert j.ok == secure, j.why
    if need_h is not None:
        assert j.bridge_mwh == pytest.approx(10 * 20 / 65 * need_h / 0.95, rel=1e-4)
        assert secure or "0.25 + 0.5 h" in j.why
    else:
        assert "no standby set that can take the other 2 MW can start" in j.why, j.why


def test_a_trip_the_simulator_cannot_carry_is_insecure(tmp_path):
    """At 22 MW the battery makes the trip of A coverable (20 + 5 MW), but B alone cannot send it through
    its reactance: the simulator's network solve fails at the trip.  The judgement is insecure with the
    simulator's message (before, the error left judge and stopped the whole commitment)."""
    from mgdispatch.studies.commit.lineup import judge

    wb = hand_workbook(tmp_path, [dict(period="p1", duration_h=1.0, load_scale=2.2)],
                       storage=[dict(HAND_BATTERY, E_max=4.0)])
    book, case = read_commitment(wb)
    j = judge(case, book, ("A", "B"), level_of(book.periods.iloc[0], standby=True))
    assert j.status == "insecure" and "the simulation of a scenario fails" in j.why, j


def test_a_judge_whose_losses_dump_power_takes_case_0s_loss_penalty(tmp_path):
    """A falling cost (b = -5 $/MWh for A) behind a lossy line: the security LP at the workbook's blank
    loss penalty uses its losses as a dump load (5 MW above the angles' loss).  The judge then takes the
    penalty Case 0's repairs settle on, as the security study does: the same cost per hour as the study's
    secured base case (1e-9 relative: the same LPs and simulations)."""
    from mgdispatch.data.validate import read_case
    from mgdispatch.studies.commit.lineup import judge
    from mgdispatch.studies.security.study import run_security_study

    case, side = hand_records([dict(period="p1", duration_h=1.0, must_run="A; B")], f_min=59.0)
    case["buses"] = [dict(bus="1"), dict(bus="2")]
    case["lines"] = [dict(line="L12", from_bus="1", to_bus="2", r=0.05, x=0.1)]
    case["loads"][0]["bus"] = "2"
    case["generators"][0]["b"] = -5.0
    wb = write_commitment(side, tmp_path / "loss.xlsx", with_case=case)
    book, c = read_commitment(wb)
    j = judge(c, book, ("A", "B"), level_of(book.periods.iloc[0]))
    study = run_security_study(read_case(wb))
    assert study.dispatch.report.loss_gap_MW < 1e-3
    assert j.ok and j.cost_usd_h == pytest.approx(study.outcomes["secure"][0].cost_usd * 3600.0 / 5.0, rel=1e-9)


@pytest.mark.parametrize("rule", [dict(min_units=2), dict(reserve_MW=15.0)])
def test_reserve_rules_on_top_keep_two_sets_running(tmp_path, rule):
    """Without security A alone is the cheapest ($250/h against $270/h for both, the hand case above).
    A period's min_units = 2, or reserve_MW = 15 (10 MW of load + 15 MW > 20 MW of one set), keeps both
    running in the unsecured commitment too: $270 for the hour, by both methods (1e-6 relative)."""
    wb = hand_workbook(tmp_path, [dict(period="p1", duration_h=1.0, **rule)])
    for method in ("enumerate", "milp"):
        c = run_commitment(wb, method=method)
        assert c.plans["unsecured"].lineups == [("A", "B")], method
        assert c.plans["unsecured"].total_usd == pytest.approx(270.0, rel=1e-6)
        j = c.judgement(0, ("A",), secured=False)
        if method == "enumerate":
            assert j.status == "infeasible" and ("min_units" in j.why or "reserve_MW" in j.why), j.why
        else:  # (C2) with the rules never proposes it
            assert j is None


def test_reserve_rules_no_line_up_meets_are_named_by_their_cells(tmp_path):
    wb = hand_workbook(tmp_path, [dict(period="p1", duration_h=1.0, min_units=3),
                                  dict(period="p2", duration_h=1.0, reserve_MW=31.0)])
    with pytest.raises(WorkbookError) as err:
        read_commitment(wb)
    text = "\n".join(f"{i.where}: {i.message}" for i in err.value.issues)
    assert "min_units = 3, 2 generator(s) available" in text and "need 41 MW" in text, text
    assert {i.where.split("!")[0] for i in err.value.issues} == {"periods"}


def test_enumeration_and_milp_agree_on_the_bundled_days_judgements():
    """The bundled day (data_xlsx/shipboard18_day.xlsx, 4 sets, 24 periods) searched by both methods over
    the judgements its example report stored (docs/examples/shipboard18_day_commit/summary.json: every
    line-up the enumeration judged, each by the security LP and the simulation; judging them again takes
    two minutes, a benchmark).  The dynamic programme and the MILP give the same schedule and cost within
    1e-6 relative (the issue's agreement), and that cost is the example's secured total."""
    import json

    from conftest import ROOT

    stored = json.loads((ROOT / "docs" / "examples" / "shipboard18_day_commit" / "summary.json").read_text())
    stored = stored["commitment"]
    judged = {(tuple(j["lineup"]), j["load_scale"], tuple(j["contingencies"])): j
              for j in stored["judgements"] if j["secured"]}
    book, case = read_commitment(ROOT / "data_xlsx" / "shipboard18_day.xlsx")

    def cost_of(L, lev):
        j = judged[(L, lev.load_scale, lev.contingencies)]
        return j["cost_usd_h"] if j["status"] == "secure" else None

    dp, milp, record, asked = stub_search(book, case, cost_of)
    assert milp.lineups == dp.lineups
    assert milp.total_usd == pytest.approx(dp.total_usd, rel=1e-6)
    assert dp.total_usd == pytest.approx(stored["schedules"]["secured"]["total_usd"], rel=1e-12)
    assert len(set(asked)) < len(judged)  # the MILP judged fewer line-ups than the enumeration
