"""The one load model (mgdispatch.data.load_model, issue 25 item 3): the events sheet and a contingency's
load step or pulses are rows of a Profile, evaluated by Profile.loads and summed per bus by loads_per_bus
for the LP's data, the security scenarios and the simulator's input alike.

The reference below is written from the rules of docs/data_format.md (events and contingencies sheets),
instant by instant in plain Python, independently of the vectorized evaluator: an event sets, from its t
on (tolerance 1e-9 x max(1, T)), the load's P (Q) to scale_P (scale_Q) x P_d (Q_d) x load_scale, in time
order (sheet order at equal t), ``*`` every load; a load_step sets its load(s) to scale_P (scale_Q, blank =
scale_P) x base from t on, a load_pulse while a pulse is on, during [t + n period, t + n period + duration)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import SHIP, TINY

import mgdispatch
from mgdispatch.data import load_profile, profiles
from mgdispatch.data.load_model import Profile
from mgdispatch.data.records import case_from_records, records_of
from mgdispatch.data.validate import read_case
from mgdispatch.sim.from_case import load_profile as sim_load_profile


@pytest.fixture(scope="module")
def ship():
    return read_case(SHIP)


def crowded(extra: int):
    """tiny2 (one load D1 on bus 2) with ``extra`` more loads on bus 2 and one on bus 1, awkward values so
    that the order of a bus's sum shows, load_scale 1.07, and events on single loads and on "*"."""
    rec = records_of(read_case(TINY))
    rec["loads"] += [dict(load_id=f"X{i}", bus="2", P_d=0.1 * (i + 1), Q_d=0.7 / (i + 3)) for i in range(extra)]
    rec["loads"].append(dict(load_id="Y", bus="1", P_d=2.3, Q_d=0.9))
    rec["events"] += [dict(event="drop", t=5.0, load_id="X0", scale_P=0.3, scale_Q=0.35),
                      dict(event="all", t=6.0, load_id="*", scale_P=1.15, scale_Q=0.95),
                      dict(event="y", t=6.0, load_id="Y", scale_P=0.5, scale_Q=0.6)]
    case = case_from_records(rec, name=f"crowded{extra}")
    case.settings["load_scale"] = 1.07
    return case


def reference(case, row, times):
    """Bus loads (MW, MVAr; times x buses) and load scales (times x loads) by the module docstring's rules,
    one instant at a time."""
    T = float(case.settings["T"])
    eps = 1e-9 * max(1.0, T)
    ls = float(case.settings["load_scale"])
    loads = list(case.loads.index)
    ev = case.events.reset_index()
    order = sorted(range(len(ev)), key=lambda i: float(ev.loc[i, "t"]))  # stable: sheet order at equal t
    buses = list(case.buses.index)
    P = np.zeros((len(times), len(buses)))
    Q = np.zeros((len(times), len(buses)))
    S = np.ones((len(times), len(loads)))
    for k, x in enumerate(times):
        sp = {lid: 1.0 for lid in loads}
        sq = dict(sp)
        for i in order:
            e = ev.loc[i]
            if x >= float(e["t"]) - eps:
                for lid in (loads if e["load_id"] == "*" else [e["load_id"]]):
                    sp[lid], sq[lid] = float(e["scale_P"]), float(e["scale_Q"])
        if row is not None and row["kind"] in ("load_step", "load_pulse"):
            t0 = float(row["t"])
            if row["kind"] == "load_step":
                on = x >= t0 - eps
            else:
                per = row.get("period")
                start = t0  # the first pulse, or the one the instant is in
                if per is not None and not pd.isna(per):
                    start = t0 + max(math.floor((x - t0 + eps) / float(per)), 0) * float(per)
                on = start - eps <= x < start + float(row["duration"]) - eps
            if on:
                q = row.get("scale_Q")
                for lid in (loads if row["element"] == "*" else [row["element"]]):
                    sp[lid] = float(row["scale_P"])
                    sq[lid] = float(row["scale_P"] if q is None or pd.isna(q) else q)
        for j, lid in enumerate(loads):
            b = buses.index(case.loads.at[lid, "bus"])
            P[k, b] += sp[lid] * (float(case.loads.at[lid, "P_d"]) * ls)
            Q[k, b] += sq[lid] * (float(case.loads.at[lid, "Q_d"]) * ls)
            S[k, j] = sp[lid]
    return P, Q, S


def rows_of(case):
    """The case's own contingencies, and a load_step and load_pulses of every shape on its loads."""
    loads = list(case.loads.index)
    t = min(3.0, float(case.settings["T"]) / 2)
    made = [pd.Series(dict(t=t, kind=k, element=el, scale_P=1.25, scale_Q=sq, duration=d, period=p))
            for k, el, sq, d, p in [("load_step", loads[0], np.nan, np.nan, np.nan),
                                    ("load_step", "*", 0.7, np.nan, np.nan),
                                    ("load_pulse", loads[-1], np.nan, 0.5, 2.0),
                                    ("load_pulse", "*", 1.3, 0.35, 1.1),
                                    ("load_pulse", loads[0], 0.0, 1.0, np.nan),
                                    ("load_pulse", loads[0], np.nan, 0.05, 0.1)]]
    return [None] + [r for _, r in case.contingencies.iterrows()] + made


@pytest.mark.parametrize("which", ["ship", 1, 3])  # one load per bus; two on a bus (numpy's sum); four (pandas')
def test_events_and_contingencies_lowered_to_the_load_model_match_the_rules(which, request):
    case = request.getfixturevalue(which) if which == "ship" else crowded(which)
    times = np.concatenate([profiles.fast_times(case), [1e-12, 2.5 - 1e-10, 5.0 + 1e-10]])
    for row in rows_of(case):
        ref_P, ref_Q, ref_S = reference(case, row, times)
        P, Q = profiles.contingency_loads(case, row, times)
        S, _ = profiles.contingency_scales(case, row, times)
        # the same products; a bus's sum may differ in its last bits only (3+ loads: pandas' compensated sum)
        assert np.allclose(P.to_numpy(), ref_P, rtol=1e-14, atol=0.0)
        assert np.allclose(Q.to_numpy(), ref_Q, rtol=1e-14, atol=0.0)
        assert np.array_equal(S.to_numpy(), ref_S)
        assert list(P.columns) == list(case.buses.index) and list(S.columns) == list(case.loads.index)
    base = profiles.bus_loads(case, times)
    assert np.array_equal(base[0].to_numpy(), profiles.contingency_loads(case, None, times)[0].to_numpy())


def test_the_simulator_sees_a_contingencys_pulses_from_the_load_model(ship):
    """The ship's pulse_D13: D13 (bus 17, P_d 0.6 MW, Q_d 0.356019 MVAr) at 2 x base for 0.25 s every 1 s
    from t = 5 s; T = 7.5 s, so pulses [5, 5.25), [6, 6.25), [7, 7.25); the events sheet's step at 2.5 s
    (P x 1.4, Q x 1.0) before them; S_base 10 MVA."""
    row = ship.contingencies.loc["pulse_D13"]
    prof = sim_load_profile(ship, row)
    assert [t for t, _, _ in prof.events] == pytest.approx([2.5, 5.0, 5.25, 6.0, 6.25, 7.0, 7.25], abs=1e-12)
    ls, S = float(ship.settings["load_scale"]), float(ship.settings["S_base"])
    j = list(ship.buses.index).index("17")
    P_on, Q_on = 2.0 * 0.6 * ls / S, 2.0 * float(ship.loads.at["D13", "Q_d"]) * ls / S
    P_off, Q_off = 1.4 * 0.6 * ls / S, 1.0 * float(ship.loads.at["D13", "Q_d"]) * ls / S
    want = [(P_off, Q_off)] + [(P_on, Q_on), (P_off, Q_off)] * 3  # at 2.5 s, then on and off three times
    got = [(p[j], q[j]) for _, p, q in prof.events]
    assert got == [pytest.approx(w, rel=1e-15) for w in want]  # the same products, rounding only
    # the base case: the events sheet only, one change at 2.5 s
    assert [t for t, _, _ in sim_load_profile(ship).events] == [2.5]


def test_one_evaluator_and_one_aggregation_of_loads_to_buses():
    """The profile reader builds the load model's Profile, and the old evaluators (the events' scale loop,
    the contingency pulse test, a second per-bus sum) are gone: no module but load_model sums loads per bus
    with a group-by."""
    assert load_profile.Profile is Profile
    for gone in ("load_scales", "sum_per_bus", "pulse_on", "_per_bus"):
        assert not hasattr(profiles, gone), gone
    pkg = Path(mgdispatch.__file__).parent
    summing = sorted(str(p.relative_to(pkg)) for p in pkg.rglob("*.py")
                     if any("groupby(" in line and "bus" in line for line in p.read_text().splitlines()))
    assert summing == ["data/load_model.py"]
