"""Build the bundled workbooks from their documented data modules.

    python data_xlsx/make_workbooks.py [--force]

The .xlsx files are the source of truth once written (engineers edit them, and
``mgdispatch calibrate`` updates the calibrated cells in place with provenance);
this script records how they were first assembled, and refuses to overwrite an
existing workbook unless ``--force`` is given.  With ``--force`` the settings the
existing workbook holds as ``calibrated: ...`` are carried over (value and provenance),
so rebuilding a workbook after a schema change does not undo its calibration.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from mgdispatch.data.records import case_from_records, write_case, write_commitment, write_mpc, write_study  # noqa: E402

#: Table I of the paper (M [s], D, tau [s], 1/R), per-unit on the system base.
TABLE_I = {
    "1": dict(M=3.64, D=20.0, tau=0.150, inv_R=102.46),
    "2": dict(M=6.4, D=20.0, tau=0.100, inv_R=54.0),
    "3": dict(M=3.01, D=20.0, tau=0.083, inv_R=25.0),
    "4": dict(M=3.64, D=20.0, tau=0.150, inv_R=102.46),
}
#: Table II of the paper (a [$/MW^2h], b [$/MWh], c [$/h]); c = 0 as in Sec. IV.
TABLE_II = {
    "1": dict(a=2.200, b=30.0, c=0.0),
    "2": dict(a=0.850, b=20.0, c=0.0),
    "3": dict(a=1.225, b=10.0, c=0.0),
    "4": dict(a=1.725, b=13.0, c=0.0),
}

#: Paper Sec. IV: T = 7.5 s, dt^D = 0.05 s, dt^S = 2.5 s; the 40 % step of every active load at 2.5 s.
SEC_IV_SETTINGS = dict(f_nom=60.0, T=7.5, dt_D=0.05, dt_S=2.5)
SEC_IV_EVENT = dict(event="step", t=2.5, load_id="*", scale_P=1.4, scale_Q=1.0,
                    notes="paper Sec. IV-B: all active loads +40 % at t = 2.5 s; reactive loads unchanged")

#: Provenance of the security study's settings a workbook leaves at the schema's defaults (both workbooks;
#: only the security study reads them, never Cases 0-2).
SECURITY_DEFAULTS_PROVENANCE = [
    dict(sheet="system", key=k, column="value", source=f"reconstructed: {rule}") for k, rule in (
        ("rocof_max", "blank, not enforced (the paper sets no RoCoF limit)"),
        ("rocof_window", "0.5 s, a settings default, not a published value"),
        ("qss_band", "blank, not enforced (the paper sets no quasi-steady band)"),
        ("qss_time", "blank, not enforced (the paper sets no quasi-steady band)"),
        ("ufls_delay", "0.1 s, a settings default, not a published value"),
        ("security_penalty", "10,000 $/Hz, a settings default, not a published value"),
        ("security_lp", "fine, the settings default: the exact step at dt_D / 2 on the reduced fast grid for the "
                        "security LP alone (docs/decisions.md); Cases 0-2 keep the paper's grid"))]


#: Provenance of the plant-limit columns the paper's model has not (issue 27 item 2), left off in both
#: workbooks: the paper's classical machine with a linear governor.
PLANT_LIMITS_PROVENANCE = [
    dict(sheet="generators", key="*", column=k, source=f"reconstructed: {rule}") for k, rule in (
        ("deadband", "0, no governor deadband (the paper's linear governor, Eq. 20)"),
        ("ramp_rate", "blank, no ramp limit (the paper's linear governor, Eq. 20)"),
        ("avr_K", "blank, no AVR: the paper's classical machine with a constant EMF"),
        ("avr_T", "blank, no AVR"), ("E_min", "blank, no AVR"), ("E_max", "blank, no AVR"))]


def tiny2_records() -> dict:
    """Two buses, one lossless cable, two generators (Table I/II units 2 and 3), one load.

    Small enough to check by hand: with r = 0 there are no losses, so the steady state
    after the step follows from the discrete recursion and the economic split from
    the two units' piecewise-linear marginal costs.
    """
    gens = []
    for g, bus in (("2", "1"), ("3", "2")):
        gens.append(dict(gen=g, bus=bus, P_g_min=0.0, P_g_max=20.0, Q_g_min=-10.0, Q_g_max=10.0,
                         X_g=0.25, S_rated=12.5, **TABLE_I[g], **TABLE_II[g],
                         notes=f"paper Table I/II unit {g}; limits and X_g illustrative"))
    prov = [
        dict(sheet="generators", key="*", column="M", source="paper Table I"),
        dict(sheet="generators", key="*", column="D", source="paper Table I"),
        dict(sheet="generators", key="*", column="tau", source="paper Table I"),
        dict(sheet="generators", key="*", column="inv_R", source="paper Table I"),
        dict(sheet="generators", key="*", column="a", source="paper Table II"),
        dict(sheet="generators", key="*", column="b", source="paper Table II"),
        dict(sheet="generators", key="*", column="c", source="paper Table II"),
        dict(sheet="events", key="step", column="*", source="paper Sec. IV"),
    ]
    for k in SEC_IV_SETTINGS:
        prov.append(dict(sheet="system", key=k, column="value", source="paper Sec. IV"))
    illustrative = "reconstructed: illustrative value of the hand-checkable tiny case"
    for sheet in ("buses", "lines", "loads", "generators", "agc"):
        prov.insert(0, dict(sheet=sheet, key="*", column="*", source=illustrative))
    for k in ("S_base", "V_base", "S", "H", "theta_bar", "theta_bar_margin", "kappa", "loss_penalty", "load_scale",
              "loss_terms", "discretization", "fast_grid", "S_sides", "agc_K_I", "agc_K_P", "agc_beta", "agc_T_sample"):
        prov.append(dict(sheet="system", key=k, column="value", source=illustrative))
    prov.append(dict(sheet="system", key="f_min", column="value",
                     source="reconstructed: blank, not enforced (the tiny case has no contingencies)"))
    prov += SECURITY_DEFAULTS_PROVENANCE + PLANT_LIMITS_PROVENANCE
    return {
        "system": dict(S_base=10.0, V_base=13.8, S=4, H=8, theta_bar=0.1, kappa=20.0, **SEC_IV_SETTINGS),
        "buses": [dict(bus="1", zone="A"), dict(bus="2", zone="B")],
        "lines": [dict(line="L1", from_bus="1", to_bus="2", r=0.0, x=0.05, b_sh=0.0,
                       notes="lossless, illustrative")],
        "loads": [dict(load_id="D1", bus="2", P_d=10.0, Q_d=3.0)],
        "generators": gens,
        "events": [SEC_IV_EVENT],
        "agc": [dict(gen="2", alpha=0.5), dict(gen="3", alpha=0.5)],
        "provenance": prov,
    }


#: Modelling choices of the shipboard case (docs/decisions.md), not network data.
MODEL_SETTINGS = dict(S=10, H=10, kappa=20.0, load_scale=1.0, solver="clarabel", solver_method="ipm", agc_K_I=1.0)
#: Swing-bus style AGC: the reference unit (generator 1) takes the whole AGC action (docs/decisions.md).
AGC_RULE = [dict(gen="1", alpha=1.0), dict(gen="2", alpha=0.0), dict(gen="3", alpha=0.0), dict(gen="4", alpha=0.0)]
MODEL_PROVENANCE = [
    dict(sheet="system", key="S", column="value",
         source="reconstructed: modelling choice, 10 loss segments per line (paper gives no value)"),
    dict(sheet="system", key="H", column="value",
         source="reconstructed: modelling choice, 10 cost segments per unit (paper gives no value)"),
    dict(sheet="system", key="solver", column="value",
         source="reconstructed: modelling choice, the fastest backend measured on this case, with the compact "
                "formulation it selects (docs/performance.md; same optimum as HiGHS to 1e-6)"),
    dict(sheet="system", key="kappa", column="value",
         source="reconstructed: placeholder before calibration (paper gives no value)"),
    dict(sheet="system", key="load_scale", column="value",
         source="reconstructed: 1.0 before calibration against the paper's Case 2 cost"),
    dict(sheet="system", key="loss_penalty", column="value",
         source="reconstructed: blank = the case's lowest marginal cost, raised only where a solution is inexact; "
                "keeps the loss relaxation exact (docs/decisions.md)"),
    dict(sheet="system", key="theta_bar", column="value",
         source="reconstructed: blank = per-line domain from the flow the line can carry (docs/decisions.md)"),
    dict(sheet="system", key="theta_bar_margin", column="value",
         source="reconstructed: modelling choice, domain = 3 x the angle of max(DC-flow estimate at peak load, "
                "1 % of the largest estimate), resized where it binds (docs/decisions.md)"),
    dict(sheet="agc", key="*", column="*",
         source="reconstructed: swing-bus style AGC, the reference unit 1 takes all of it (docs/decisions.md)"),
    dict(sheet="system", key="agc_K_I", column="value",
         source="reconstructed: placeholder until `mgdispatch calibrate` (paper gives no AGC parameters)"),
    dict(sheet="system", key="agc_K_P", column="value", source="reconstructed: pure integral AGC (docs/decisions.md)"),
    dict(sheet="system", key="agc_beta", column="value",
         source="reconstructed: blank = sum(D + 1/R), the standard bias (docs/simulation.md)"),
    dict(sheet="system", key="agc_T_sample", column="value",
         source="reconstructed: continuous integrator (docs/decisions.md)"),
    dict(sheet="system", key="loss_terms", column="value",
         source="reconstructed: modelling choice, the paper's loss g theta^2 (Eq. 8)"),
    dict(sheet="system", key="discretization", column="value",
         source="reconstructed: modelling choice, backward Euler (docs/decisions.md: the printed forward Euler is "
                "unstable at 0.05 s); the values of the paper's table were computed with it"),
    dict(sheet="system", key="fast_grid", column="value",
         source="reconstructed: modelling choice, the paper's formulation: the network at every fast step (docs/model.md)"),
    dict(sheet="system", key="S_sides", column="value",
         source="reconstructed: modelling choice, default 16 sides (no apparent-power limit in this case)"),
    dict(sheet="lines", key="*", column="tap",
         source="reconstructed: cables, no transformer in the paper's network (tap 1)"),
    dict(sheet="lines", key="*", column="shift",
         source="reconstructed: cables, no transformer in the paper's network (shift 0)"),
    dict(sheet="lines", key="*", column="S_ij_max",
         source="reconstructed: blank, the paper gives no apparent-power ratings"),
]


#: The paper's published results (Sec. IV-B), the shipboard workbook's `references` sheet: what its report
#: compares with and what `mgdispatch calibrate` fits (Cases 2 and 1).  The tiny case names none.
PAPER_SOURCE = "paper Sec. IV-B"
PAPER_REFERENCES = [
    dict(quantity="case0_cost_usd", value=1.334, source=PAPER_SOURCE,
         notes="Case 0 (dynamics-aware OPF) operation cost over 7.5 s [$]; a prediction, not fitted"),
    dict(quantity="case1_cost_usd", value=1.435, source=PAPER_SOURCE,
         notes="Case 1 (standard OPF + primary control + AGC) cost [$]; calibration target of agc_K_I"),
    dict(quantity="case2_cost_usd", value=1.249, source=PAPER_SOURCE,
         notes="Case 2 (standard OPF + primary control) cost [$]; calibration target of load_scale"),
    dict(quantity="savings_pct", value=7.04, source=PAPER_SOURCE,
         notes="savings of Case 0 against Case 1, 100 (C1 - C0) / C1 [%]; a prediction"),
]


def shipboard18_records() -> dict:
    """The 18-bus shipboard reconstruction (see data_xlsx/README.md and shipboard18_data.py)."""
    import shipboard18_data as d

    d.check()
    gens = []
    for rec in d.GENERATORS:
        rec = {k: v for k, v in rec.items() if k not in ("S_rated_MVA", "description")}
        rec["S_rated"] = next(r["S_rated_MVA"] for r in d.GENERATORS if r["gen"] == rec["gen"])
        rec["notes"] = next(r.get("description", "") for r in d.GENERATORS if r["gen"] == rec["gen"])
        gens.append(rec)
    buses = [{k: v for k, v in r.items() if k != "description"} | {"notes": r.get("description", "")}
             for r in d.BUSES]
    loads = [dict(load_id=r["load"], bus=r["bus"], P_d=r["P_d"], Q_d=r["Q_d"], shed_max=r["shed_max"], voll=r["voll"],
                  notes=r.get("description", "")) for r in d.LOADS]
    contingencies = [{k: v for k, v in r.items() if k != "description"} | {"notes": r.get("description", "")}
                     for r in d.CONTINGENCIES]
    storage = [{k: v for k, v in r.items() if k != "description"} | {"notes": r.get("description", "")}
               for r in d.STORAGE]
    system = dict(d.SETTINGS) | SEC_IV_SETTINGS | MODEL_SETTINGS | d.SECURITY
    known_settings = set(system) | {"S", "H", "theta_bar", "kappa", "load_scale"}
    prov = []
    for rec in d.PROVENANCE:  # the data module also documents scenario values that are not settings
        rec = dict(rec, column="S_rated" if rec["column"] == "S_rated_MVA" else rec["column"])
        if rec["sheet"] == "system" and rec["key"] not in known_settings:
            continue
        if rec["sheet"] == "system" and rec["key"] in SEC_IV_SETTINGS:
            continue  # added below, once
        prov.append(rec)
    prov += MODEL_PROVENANCE + SECURITY_DEFAULTS_PROVENANCE + PLANT_LIMITS_PROVENANCE
    prov.append(dict(sheet="events", key="step", column="*", source="paper Sec. IV"))
    for k in SEC_IV_SETTINGS:
        prov.append(dict(sheet="system", key=k, column="value", source="paper Sec. IV"))
    for r in PAPER_REFERENCES:
        prov.append(dict(sheet="references", key=r["quantity"], column="*", source=PAPER_SOURCE))
    return {
        "system": system,
        "buses": buses,
        "lines": list(d.LINES),
        "loads": loads,
        "generators": gens,
        "events": [SEC_IV_EVENT],
        "contingencies": contingencies,
        "storage": storage,
        "agc": AGC_RULE,
        "references": PAPER_REFERENCES,
        "provenance": prov,
    }


def keep_calibrated(records: dict, existing: Path) -> list[str]:
    """Carry the settings ``existing`` holds as ``calibrated: ...`` (value and provenance row) into
    ``records``; returns their names.  Nothing else of the existing workbook is kept."""
    from mgdispatch.data.case import provenance_kind
    from mgdispatch.data.validate import read_case

    old = read_case(existing)
    kept = []
    for k, v in old.settings.items():
        src = old.source_of("system", k, "value")
        if provenance_kind(src) != "calibrated":
            continue
        records["system"][k] = v
        records["provenance"] = [p for p in records["provenance"] if (p["sheet"], p["key"]) != ("system", k)]
        records["provenance"].append(dict(sheet="system", key=k, column="value", source=src))
        kept.append(k)
    return kept


def shipboard18_sweep_records() -> dict:
    """The bundled scenario study of the shipboard case (docs/sweep.md): the paper's load step from
    10 % to 80 % in 5 % steps, and a small Monte Carlo of the load level under the paper's 40 % step.
    Both are study choices, not data: the step range brackets the paper's 40 %, and the load-level
    spread (sigma 5 %, truncated at +-15 %) is a planning assumption, not a measured forecast error."""
    return {
        "study": {"case_workbook": "shipboard18.xlsx", "studies": "0,1,2"},
        "sweep": [
            {"axis": "step", "part": "step", "sheet": "events", "key": "step", "column": "scale_P",
             "values": "1.1:1.8:0.05",
             "notes": "the paper's step (scale_P = 1.4 at t = 2.5 s) from +10 % to +80 % in 5 % steps"},
            {"axis": "load_level", "part": "monte_carlo", "sheet": "system", "column": "load_scale", "mode": "scale",
             "distribution": "truncnormal", "mean": 1.0, "std": 0.05, "low": 0.85, "high": 1.15, "samples": 20,
             "seed": 2026, "notes": "assumed: the calibrated load level times a factor, sigma 5 %, within +-15 % "
                                    "(a planning spread, not a measured forecast error); the paper's 40 % step"},
        ],
    }


def shipboard18_bess_records() -> dict:
    """The shipboard case with its battery in service: shipboard18.xlsx as it is on disk (its
    calibrated cells included), with the storage row switched on; nothing else differs."""
    from mgdispatch.data.records import records_of
    from mgdispatch.data.validate import read_case

    records = records_of(read_case(HERE / "shipboard18.xlsx"))
    for row in records["storage"]:
        row["in_service"] = "yes"
    for row in records["provenance"]:
        if row["sheet"] == "storage" and row["column"] == "in_service":
            row["source"] = "reconstructed: on here (shipboard18.xlsx keeps it off: the paper's table unchanged)"
    return records


#: The unit out for maintenance in shipboard18_maintenance.xlsx: ATG 4 (aft, 15 MW).
MAINTENANCE_OUT = "4"


def shipboard18_maintenance_records() -> dict:
    """The shipboard case with one unit out for maintenance, where frequency security binds (issue 27
    item 5): shipboard18.xlsx as it is on disk (its calibrated cells included) without ATG 4 (its
    generators row, its AGC row and its trip contingency) and without the paper's published costs
    (they are the four-unit line-up's), with the exact step of the fast dynamics; nothing else differs.  Three units carry the same load, and a trip of MTG 2 or MTG 3 under Case
    0's dispatch takes the frequency below f_min = 59.5 Hz in simulation."""
    from mgdispatch.data.records import records_of
    from mgdispatch.data.validate import read_case

    records = records_of(read_case(HERE / "shipboard18.xlsx"))
    out = MAINTENANCE_OUT
    records["generators"] = [g for g in records["generators"] if str(g["gen"]) != out]
    records["agc"] = [a for a in records["agc"] if str(a["gen"]) != out]
    gone = {c["contingency"] for c in records["contingencies"] if c["kind"] == "gen_trip" and str(c["element"]) == out}
    records["contingencies"] = [c for c in records["contingencies"] if c["contingency"] not in gone]
    records["provenance"] = [r for r in records["provenance"]
                             if not (r["sheet"] in ("generators", "agc") and str(r["key"]) == out)
                             and not (r["sheet"] == "contingencies" and r["key"] in gone)]
    # the paper's published costs are of the four-unit line-up: not a reference for this one
    records["references"] = []
    records["provenance"] = [r for r in records["provenance"] if r["sheet"] != "references"]
    records["system"]["discretization"] = "exact"
    for r in records["provenance"]:
        if r["sheet"] == "system" and r["key"] == "discretization":
            r["source"] = ("reconstructed: the exact step (docs/decisions.md, issue 27), so that the LP's own "
                           "post-trip nadir is close to the simulated one and the study's tightening stays small")
    records["provenance"].append(dict(
        sheet="generators", key="*", column="*",
        source=f"reconstructed: shipboard18.xlsx's line-up with unit {out} (ATG 4) out for maintenance: its "
               "generators row, its agc row and its trip contingency removed; every other value as there"))
    return records


#: The receding-horizon example's settings (sheet mpc; docs/mpc.md), each with the rule it follows.
MPC_SETTINGS = {
    "window": (7.5, "reconstructed: the paper's horizon T = 7.5 s as the look-ahead window (3 set-point intervals)"),
    "duration": (600.0, "reconstructed: ten minutes, the length of the example profile"),
    "forecast": ("noise", "reconstructed: assumption, a forecast with an error, so the run shows what it costs"),
    "forecast_sigma": (0.02, "reconstructed: assumption, a 2 % load forecast error (not a measured one)"),
    "forecast_bias": (0.0, "reconstructed: assumption, no bias"),
    "forecast_delay": (0.0, "reconstructed: assumption, no delay"),
    "forecast_seed": (2026, "reconstructed: assumption, a fixed seed so that a rerun draws the same error"),
    "f_band": (25.0, "reconstructed: assumption, a tight 25 mHz band that tells the strategies apart on this "
                     "profile (no strategy leaves the 100 mHz default); a study choice, not a standard's value"),
    "baselines": ("yes", "reconstructed: the paper's Case 1 and Case 2 strategies (standard OPF with primary "
                         "control, with and without AGC) re-dispatched each interval, to compare with"),
}

#: Propulsion (both shafts, scale of the base 4.0 MW cruise load each): (t, kind, scale_P, note).
PROPULSION = [
    (60.0, "level", 1.0, "cruise until the order to speed up (anchors the ramp below)"),
    (120.0, "ramp", 1.5, "speed up: 4.0 -> 6.0 MW per shaft over 60 s"),
    (300.0, "level", 1.5, "hold the higher speed (anchors the ramp below)"),
    (330.0, "ramp", 0.8, "slow down for a turn: 6.0 -> 3.2 MW per shaft over 30 s"),
    (450.0, "level", 0.8, "hold the slow speed (anchors the ramp below)"),
    (510.0, "ramp", 1.0, "back to cruise over 60 s"),
]
#: Hotel and ship-service loads: (t, load_id, kind, scale_P, note); a few per cent, slowly.
HOTEL = [
    (150.0, "D6", "level", 1.04, "HVAC: a chiller compressor stage cuts in (+4 %)"),
    (180.0, "D7", "level", 1.0, "galley: meal preparation starts (anchors the ramp below)"),
    (240.0, "D7", "ramp", 1.06, "galley: ranges and ovens up, +6 % over 60 s"),
    (300.0, "D2", "ramp", 1.03, "ship service: a slow drift, +3 % over the first five minutes"),
    (300.0, "D5", "ramp", 1.03, "ship service: a slow drift, +3 % over the first five minutes"),
    (300.0, "D9", "ramp", 1.03, "ship service: a slow drift, +3 % over the first five minutes"),
    (390.0, "D6", "level", 0.97, "HVAC: a chiller stage cuts out (-3 %)"),
    (480.0, "D7", "level", 1.06, "galley: hold (anchors the ramp below)"),
    (540.0, "D7", "ramp", 1.0, "galley: back to its base over 60 s"),
    (600.0, "D2", "ramp", 0.99, "ship service: drifts back, to -1 % at the end"),
    (600.0, "D5", "ramp", 0.99, "ship service: drifts back, to -1 % at the end"),
    (600.0, "D9", "ramp", 0.99, "ship service: drifts back, to -1 % at the end"),
]
#: Pulsed sensors: pulse trains added on top of their loads' level.
SENSORS = [
    dict(t=30.0, load_id="D1", kind="pulse", P_d=0.8, Q_d=0.2, duration=2.0, period=10.0, until=570.0,
         notes="radar-like: 0.8 MW (0.2 MVAr) for 2 s every 10 s, from 30 s to 570 s"),
    dict(t=100.0, load_id="D13", kind="pulse", P_d=0.4, Q_d=0.1, duration=0.5, period=4.0, until=500.0,
         notes="sonar-like: 0.4 MW (0.1 MVAr) for 0.5 s every 4 s, from 100 s to 500 s"),
]


def shipboard18_mpc_profile() -> list[dict]:
    """The example's profile sheet: ten minutes of propulsion ramps, hotel-load variation and two pulsed-sensor
    trains (data_xlsx/README.md), rows in time order (stable: the propulsion rows of a time first)."""
    rows = [dict(t=t, load_id=shaft, kind=kind, scale_P=scale, notes=f"propulsion, {note}")
            for t, kind, scale, note in PROPULSION for shaft in ("D4", "D8")]
    rows += [dict(t=t, load_id=load, kind=kind, scale_P=scale, notes=note) for t, load, kind, scale, note in HOTEL]
    rows += [dict(r) for r in SENSORS]
    return sorted(rows, key=lambda r: r["t"])


def shipboard18_mpc_records() -> tuple[dict, dict]:
    """The receding-horizon example (docs/mpc.md): shipboard18.xlsx as it is on disk (calibrated cells
    included, battery off) with its events sheet emptied (the profile replaces the paper's step) and its
    references dropped (the paper's costs are for that step), plus the mpc settings and the profile.
    Returns the case's records and the mpc records."""
    from mgdispatch.data.records import records_of
    from mgdispatch.data.validate import read_case

    records = records_of(read_case(HERE / "shipboard18.xlsx"))
    records["events"] = []
    records["references"] = []
    records["provenance"] = [r for r in records["provenance"] if r["sheet"] not in ("events", "references")]
    records["provenance"] += [dict(sheet="mpc", key=k, column="value", source=src)
                              for k, (_, src) in MPC_SETTINGS.items()]
    records["provenance"].append(dict(sheet="profile", key="*", column="*",
                                      source="reconstructed: an illustrative ten-minute operating profile, not "
                                             "measured data: propulsion ramps, hotel-load variation of a few per "
                                             "cent and two pulsed-sensor trains (data_xlsx/README.md)"))
    mpc = {"mpc": {k: v for k, (v, _) in MPC_SETTINGS.items()}, "profile": shipboard18_mpc_profile()}
    return records, mpc


#: The ship's day of shipboard18_day.xlsx (docs/commitment.md): (mode, hours, load_scale, contingencies of the
#: mode besides the trips), in time order from midnight.  Reconstructed, not a published or measured profile.
DAY_MODES = [("harbour", 6, 0.55, ""), ("manoeuvring", 2, 0.8, "step_20"), ("transit", 6, 1.0, ""),
             ("pulsed-load exercise", 2, 1.0, "pulse_D13"), ("transit", 4, 1.0, ""), ("manoeuvring", 1, 0.8, "step_20"),
             ("harbour", 3, 0.55, "")]
#: When the day's contingencies strike in each period's horizon [s] (T = 5 s: 4.5 s after it hold the nadir).
DAY_EVENT_T = 0.5
#: The generating sets' commitment data (units sheet) and the rules their other values follow.
DAY_UNITS = {g: dict(startup_cost=25.0, startup_time=0.0, min_up=2.0, min_down=1.0,
                     initial_status="on" if g in ("2", "3") else "off", initial_hours=8.0) for g in TABLE_I}
#: generators.c (the no-load cost, $/h) = DAY_NO_LOAD x the set's Table II cost at P_g_max; P_g_min =
#: DAY_MIN_LOAD x P_g_max (minimum stable load).  Rules of thumb, not the ship's data.
DAY_NO_LOAD, DAY_MIN_LOAD = 0.2, 0.15


def shipboard18_day_records() -> tuple[dict, dict]:
    """The unit-commitment example (issue 28, docs/commitment.md): shipboard18.xlsx as it is on disk with
    a steady load per period (no events), no-load costs and minimum stable loads by DAY_NO_LOAD and
    DAY_MIN_LOAD, its contingencies at DAY_EVENT_T in a 5 s horizon (a 20 % step for manoeuvring in place
    of the 80 % one), the security LP on Case 0's grid with the exact step on the reduced fast grid, and
    the day of DAY_MODES.  Returns the case's records and the commitment records."""
    from mgdispatch.data.records import records_of
    from mgdispatch.data.validate import read_case

    records = records_of(read_case(HERE / "shipboard18.xlsx"))
    records["events"] = []
    records["references"] = []
    prov = [r for r in records["provenance"] if r["sheet"] not in ("events", "references", "contingencies")]
    system = records["system"]
    rules = {"T": (5.0, "a 5 s horizon: the contingencies strike at 0.5 s and the nadir is within 2 s of them"),
             "security_lp": ("case0", "the security LP on Case 0's own grid, which is the exact step on the reduced "
                                      "fast grid here: a line-up is judged in about 5 s (docs/commitment.md)"),
             "discretization": ("exact", "the exact step (docs/decisions.md), so the LP's nadir is within a few mHz "
                                         "of the simulated one"),
             "fast_grid": ("reduced", "the reduced fast grid (docs/decisions.md)")}
    for k, (v, why) in rules.items():
        system[k] = v
        prov = [r for r in prov if not (r["sheet"] == "system" and r["key"] == k)]
        prov.append(dict(sheet="system", key=k, column="value", source=f"reconstructed: {why}"))
    for g in records["generators"]:
        full = g["a"] * g["P_g_max"] ** 2 + g["b"] * g["P_g_max"]
        g["c"] = round(DAY_NO_LOAD * full, 2)
        g["P_g_min"] = round(DAY_MIN_LOAD * g["P_g_max"], 3)
    prov = [r for r in prov if not (r["sheet"] == "generators" and r["column"] in ("c", "P_g_min"))]
    prov += [dict(sheet="generators", key="*", column="c",
                  source=f"reconstructed: no-load cost = {DAY_NO_LOAD:g} x the set's Table II cost at P_g_max "
                         "(a rule of thumb for diesel and gas sets, not the ship's data)"),
             dict(sheet="generators", key="*", column="P_g_min",
                  source=f"reconstructed: minimum stable load = {DAY_MIN_LOAD:g} x P_g_max (a rule of thumb, not the "
                         "ship's data)")]
    cons = [dict(contingency=f"trip_{g}", kind="gen_trip", element=g, t=DAY_EVENT_T) for g in TABLE_I]
    cons += [dict(contingency="step_20", kind="load_step", element="*", t=DAY_EVENT_T, scale_P=1.2, scale_Q=1.2,
                  notes="a bow thruster started while manoeuvring: every load +20 %"),
             dict(contingency="pulse_D13", kind="load_pulse", element="D13", t=DAY_EVENT_T, scale_P=2.0,
                  duration=0.25, period=1.0, notes="the pulsed load of the exercise")]
    records["contingencies"] = cons
    prov.append(dict(sheet="contingencies", key="*", column="*",
                     source=f"reconstructed: the trip of every set, a 20 % step and a pulse train of D13 at "
                            f"{DAY_EVENT_T:g} s (not published)"))
    periods = []
    hour = 0
    for mode, hours, scale, cons_ in DAY_MODES:
        for _ in range(hours):
            periods.append(dict(period=f"h{hour:02d}", duration_h=1.0, load_scale=scale, mode=mode,
                                contingencies=cons_))
            hour += 1
    prov += [dict(sheet="periods", key="*", column="*",
                  source="reconstructed: an illustrative ship's day (harbour, manoeuvring, transit, a pulsed-load "
                         "exercise), hourly, not measured data"),
             dict(sheet="units", key="*", column="*",
                  source="reconstructed: assumed commitment data ($25 a start, 2 h minimum up, 1 h minimum down, "
                         "the two MTGs running for 8 h before midnight), not the ship's data")]
    records["provenance"] = prov
    commit = {"commitment": {"method": "auto", "enumerate_max_units": 8, "trips": "every_running",
                             "battery_bridge_h": 0.25},
              "periods": periods, "units": [dict(gen=g, **u) for g, u in DAY_UNITS.items()]}
    return records, commit


#: Case workbooks with the sheets of a unit commitment (commitment, periods, units).
COMMIT_BOOKS = {"shipboard18_day": shipboard18_day_records}

#: Study workbooks (sheets study and sweep only), each naming its case workbook.
STUDIES = {"shipboard18_sweep": shipboard18_sweep_records}
#: Case workbooks with the sheets of a receding-horizon run (mpc, profile).
MPC_BOOKS = {"shipboard18_mpc": shipboard18_mpc_records}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", action="store_true",
                    help="overwrite existing workbooks (keeping their calibrated settings)")
    ap.add_argument("which", nargs="*", default=["tiny2", "shipboard18", "shipboard18_bess", "shipboard18_maintenance",
                                                 *STUDIES, *MPC_BOOKS, *COMMIT_BOOKS])
    args = ap.parse_args()
    for name in args.which:
        if name in STUDIES:
            print(f"wrote {write_study(STUDIES[name](), HERE / f'{name}.xlsx', overwrite=args.force)}")
            continue
        if name in MPC_BOOKS:
            from mgdispatch.data.mpc_input import read_mpc

            records, mpc = MPC_BOOKS[name]()
            case_from_records(records, name=name)  # the case's own checks first
            out = write_mpc(mpc, HERE / f"{name}.xlsx", overwrite=args.force, with_case=records)
            book, _ = read_mpc(out)
            print(f"wrote {out} ({len(book.truth.rows)} profile rows, {len(book.issues)} warning(s))")
            continue
        if name in COMMIT_BOOKS:
            from mgdispatch.data.commit_input import read_commitment

            records, commit = COMMIT_BOOKS[name]()
            case_from_records(records, name=name)
            out = write_commitment(commit, HERE / f"{name}.xlsx", overwrite=args.force, with_case=records)
            book, _ = read_commitment(out)
            print(f"wrote {out} ({len(book.periods)} periods, {len(book.issues)} warning(s))")
            continue
        records = {"tiny2": tiny2_records, "shipboard18": shipboard18_records,
                   "shipboard18_bess": shipboard18_bess_records,
                   "shipboard18_maintenance": shipboard18_maintenance_records}[name]()
        target = HERE / f"{name}.xlsx"
        if args.force and target.exists() and name not in ("shipboard18_bess", "shipboard18_maintenance"):
            for k in keep_calibrated(records, target):
                print(f"{name}: kept calibrated {k} = {records['system'][k]!r}")
        case = case_from_records(records, name=name)
        out = write_case(case, target, overwrite=args.force)
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
