"""Synthetic zonal cases (mgdispatch.synth, ``mgdispatch synth``): valid, connected, the sizes asked
for, built by the shipboard reconstruction's rules, and a 100-bus 20-generator case solves."""
from __future__ import annotations

import math
import subprocess
import sys
from collections import defaultdict

import pytest

from conftest import SHIP
from mgdispatch.cli import main
from mgdispatch.data.validate import read_case
from mgdispatch.opf.params import line_admittance
from mgdispatch.tools.synth import LOAD_SHARE, STEP_SCALE, SYNTH, TABLE_I, TABLE_II, synth_case, synth_records, write_synth
from mgdispatch.data.validate import validate_workbook

SIZES = [(18, 4), (40, 8), (7, 3), (3, 2), (4, 1), (100, 20)]


def components(case) -> list[set[str]]:
    adj = defaultdict(set)
    for _, r in case.lines.iterrows():
        adj[r["from_bus"]].add(r["to_bus"])
        adj[r["to_bus"]].add(r["from_bus"])
    left, comps = set(case.buses.index), []
    while left:
        stack, comp = [left.pop()], set()
        while stack:
            b = stack.pop()
            comp.add(b)
            stack.extend(adj[b] - comp)
        left -= comp
        comps.append(comp)
    return comps


@pytest.mark.parametrize("buses,gens", SIZES)
def test_sizes_as_asked_and_valid(buses, gens):
    case = synth_case(buses, gens)  # read and validated like a workbook: raises on any error
    assert not case.issues, [str(i) for i in case.issues]  # no warnings either
    s = case.summary()
    assert (s["buses"], s["generators"], s["loads"]) == (buses, gens, buses - gens)
    assert (s["horizon_s"], s["fast_steps"], s["setpoint_intervals"]) == (7.5, 150, 3)  # paper Sec. IV grid


@pytest.mark.parametrize("buses,gens", SIZES)
def test_connected_ring_of_switchboards_and_radial_load_centres(buses, gens):
    case = synth_case(buses, gens)
    assert len(components(case)) == 1  # one island
    sw = {str(g) for g in range(1, gens + 1)}
    assert set(case.generators["bus"]) == sw and list(case.generators.index) == sorted(sw, key=int)
    ties = case.lines[case.lines["from_bus"].isin(sw) & case.lines["to_bus"].isin(sw)]
    assert len(ties) == (gens if gens >= 3 else gens - 1)  # a ring (one tie for two, none for one)
    if gens >= 3:
        degree = defaultdict(int)
        for _, r in ties.iterrows():
            degree[r["from_bus"]] += 1
            degree[r["to_bus"]] += 1
        assert set(degree.values()) == {2}
    # the rest is radial: each load centre has exactly one feeder coming in, from upstream
    feeders = case.lines.drop(ties.index)
    assert sorted(feeders["to_bus"], key=int) == [str(b) for b in range(gens + 1, buses + 1)]
    assert len(case.lines) == len(ties) + buses - gens


def test_shipboard_sized_case_follows_the_shipboard_rules():
    """18 buses and 4 generators, as the bundled case: the same ratings, Table I/II units, load level
    (20 MW of 70 MW P_g_max, data_xlsx/README.md) and per-unit impedances of the same order."""
    case, ship = synth_case(18, 4), read_case(SHIP)
    g, gs = case.generators, ship.generators
    for col in ("P_g_max", "Q_g_min", "Q_g_max", "X_g", "M", "D", "tau", "inv_R", "a", "b", "c"):
        assert list(g[col]) == pytest.approx(list(gs[col]), rel=1e-12), col
    assert case.loads["P_d"].sum() == pytest.approx(ship.loads["P_d"].sum(), rel=1e-12)  # 20 MW
    assert LOAD_SHARE == pytest.approx(20.0 / 70.0)
    ties = case.lines.iloc[:4]
    assert list(ties["r"]) == pytest.approx(list(ship.lines.iloc[:4]["r"]), rel=1e-3)  # same cables and lengths
    y = [abs(complex(*line_admittance(r, x))) for r, x in zip(case.lines["r"], case.lines["x"])]
    ys = [abs(complex(*line_admittance(r, x))) for r, x in zip(ship.lines["r"], ship.lines["x"])]
    # the same cable table and route lengths (mgdispatch.synth docstring), sized by rule rather than by hand:
    # the extreme admittances agree within a factor 3 (measured 0.77 and 1.33; shipboard |y| 1.3e3-7.2e3 pu)
    assert 0.3 < min(y) / min(ys) < 3 and 0.3 < max(y) / max(ys) < 3
    for s in ("S_base", "V_base", "f_nom", "T", "dt_D", "dt_S", "S", "H", "kappa"):
        assert case.settings[s] == ship.settings[s], s
    assert synth_case(100, 20).settings["kappa"] == 5 * 20.0  # scaled with sum(D): 20 generators, 5 x the damping


def test_generators_cycle_tables_I_and_II():
    g = synth_case(30, 10).generators
    for n, (_, row) in enumerate(g.iterrows()):
        assert tuple(row[["M", "D", "tau", "inv_R"]]) == TABLE_I[n % 4]
        assert tuple(row[["a", "b", "c"]]) == TABLE_II[n % 4]


def test_feeder_ratings_carry_the_post_step_load_downstream():
    """Each feeder's rating covers 1.4 x P (the step of paper Sec. IV-B) with Q, of every load it
    supplies (radial: the load centres below it)."""
    case = synth_case(100, 20)
    sw = set(case.generators["bus"])
    child = defaultdict(list)
    for _, r in case.lines.iterrows():
        if not (r["from_bus"] in sw and r["to_bus"] in sw):
            child[r["from_bus"]].append(r["to_bus"])
    own = defaultdict(lambda: [0.0, 0.0])
    for _, l in case.loads.iterrows():
        own[l["bus"]][0] += STEP_SCALE * l["P_d"]
        own[l["bus"]][1] += l["Q_d"]

    def down(b):
        P, Q = own[b]
        for c in child[b]:
            p, q = down(c)
            P, Q = P + p, Q + q
        return P, Q

    for _, r in case.lines.iterrows():
        if r["to_bus"] not in sw:
            assert r["P_ij_max"] >= math.hypot(*down(r["to_bus"])), r.name


@pytest.mark.parametrize("buses,gens", [(18, 4), (100, 20)])
def test_every_value_has_a_synthetic_provenance(buses, gens):
    case = synth_case(buses, gens)
    table = case.provenance_table()
    assert not table[table["kind"].isin(["undocumented", "other"])].size, table[table["kind"] != "reconstructed"]
    assert table["source"].str.startswith(SYNTH).all()


def test_longer_horizons_have_more_setpoint_intervals():
    case = synth_case(18, 4, horizon=75.0)
    assert (case.n_fast, case.n_slow) == (1500, 30)
    case = synth_case(18, 4, horizon=15.0, dt_S=1.25)
    assert (case.n_fast, case.n_slow) == (300, 12)
    with pytest.raises(ValueError, match="multiple"):
        synth_records(18, 4, horizon=7.0)
    with pytest.raises(ValueError, match="gens"):
        synth_records(3, 4)


def test_written_workbook_validates_clean(tmp_path):
    path = write_synth(tmp_path / "s.xlsx", 40, 8, horizon=15.0)
    assert validate_workbook(path) == []
    assert read_case(path).summary()["buses"] == 40
    with pytest.raises(FileExistsError):
        write_synth(path, 40, 8)


def test_synth_command(tmp_path):
    out = tmp_path / "big.xlsx"
    assert main(["-q", "synth", str(out), "--buses", "30", "--gens", "6", "--horizon", "15"]) == 0
    assert read_case(out).summary()["setpoint_intervals"] == 6
    assert main(["-q", "synth", str(out), "--buses", "30", "--gens", "6"]) == 1  # exists, no --force
    assert main(["-q", "synth", str(out), "--buses", "30", "--gens", "6", "--force"]) == 0
    assert main(["-q", "synth", str(tmp_path / "x.xlsx"), "--buses", "2", "--gens", "6"]) == 1
    res = subprocess.run([sys.executable, "-m", "mgdispatch", "validate", str(out)], capture_output=True, text=True)
    assert res.returncode == 0 and "ok (0 warning(s))" in res.stdout, res.stdout + res.stderr


@pytest.mark.slow
@pytest.mark.optional
def test_100_bus_20_generator_case_solves():
    """Case 0 on 100 buses and 20 generators at the paper's horizon (105k columns, 276k rows in the
    compact formulation): optimal with Clarabel (measured ~100 s here; HiGHS ipm did not finish
    the paper formulation in 600 s, docs/performance.md), losses exact, frequency restored."""
    pytest.importorskip("clarabel")
    from mgdispatch.opf.solve import solve_opf

    d = solve_opf(synth_case(100, 20), solver="clarabel")
    s = d.record()
    assert d.report.solve_status.ok and s["lp_formulation"] == "compact"
    assert s["loss_relaxation_gap_MW"] < 1e-6 and s["loss_domain_max_used"] < 0.999
    gen = d.results.gen
    t_last = gen.index.get_level_values("t").max()
    assert gen["dw"].xs(t_last, level="t").abs().max() < 1e-5
    Pe = gen["P_e"].groupby(level="t").sum()
    Pd = d.results.bus["P_d"].groupby(level="t").sum()
    loss = d.results.line["P_loss"].groupby(level="t").sum()
    # (14) summed over the buses, to Clarabel's feasibility (1e-8 relative to the data's norms): measured
    # 6e-6 pu (60 W of a 100 MW load) at t0, ~1e-7 pu at the other steps
    assert (Pe - Pd - loss).abs().max() < 2e-5
