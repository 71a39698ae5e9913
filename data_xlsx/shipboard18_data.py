"""Reconstructed 18-bus shipboard test system (13.8 kV MVAC, 60 Hz, one island).

This is a documented RECONSTRUCTION, NOT the data of Baldwin & Lewis,
"Distribution load flow methods for shipboard power systems", IEEE Trans. Ind.
Appl. 40(5), 2004 (ref. [19] of the paper), which were not available.
Only Tables I and II and the Sec. IV scenario values are taken from the paper
("Dynamics-aware Optimal Operation of Microgrids in Islanded Mode").  Everything else is
reconstructed from the cited cable data and stated rules; see README.md.

Per-unit values are COMPUTED below from ohm/km (or uF/km) data and lengths;
nothing in LINES / GENERATORS is a typed final per-unit number.

Plain Python, only ``math`` is imported.  Run ``python shipboard18_data.py``
to execute ``check()`` and print per-unit ranges.
"""
import math

# ---------------------------------------------------------------------------
# System settings and paper scenario
# ---------------------------------------------------------------------------
SETTINGS = {
    "S_base": 10.0,   # MVA, system base (order of one generator rating)
    "V_base": 13.8,   # kV line-to-line, MVAC distribution voltage
    "f_nom": 60.0,    # Hz
}

# Values stated verbatim in the paper, Sec. IV (and Sec. III for the time steps).
SCENARIO = {
    "dt_D": 0.05,          # s, dynamics time step
    "dt_S": 2.5,           # s, set-point time step
    "T": 7.5,              # s, scheduling horizon (t0 = 0)
    "step_time": 2.5,      # s, time of the load step
    "step_fraction": 0.40, # all active-power loads increase by 40 %
    "case2_cost_target": 1.249,  # $, paper Sec. IV-B (target for load_scale calibration)
}

Z_BASE = SETTINGS["V_base"] ** 2 / SETTINGS["S_base"]  # ohm (13.8^2/10 = 19.044)
OMEGA = 2.0 * math.pi * SETTINGS["f_nom"]              # rad/s
SQRT3 = math.sqrt(3.0)

# ---------------------------------------------------------------------------
# Cable data
# ---------------------------------------------------------------------------
# Cited values (per conductor size) from the marine MV cable table:
#   Caledonian Cables, "Marine Cable P4 or P4/P11 RFOU/TFOU 8.7/15KV",
#   'Electrical Characteristics' table (same table: UE Cables product page
#   "P4 or P4/P11 RFOU/TFOU 8.7/15KV NEK606 MV cable", standards listed there:
#   IEC 60092-354, IEC 60092-351, IEC 60092-359, NEK 606:2004).
#   Construction: tinned Cu class 2, semicon screen, halogen-free EPR,
#   semicon + tinned Cu braid screen, Cu braid armour.
#   d_cond  = nominal conductor diameter [mm]
#   R_dc20  = maximum DC resistance at 20 C [ohm/km]
#   I_3core = continuous current rating at 45 C ambient, 3-core cable [A]
CABLE_SOURCE = ("Caledonian Cables / UE Cables 'Marine Cable P4 or P4/P11 RFOU/TFOU "
                "8.7/15KV' (IEC 60092-354, NEK 606:2004), Electrical Characteristics table")
CABLE_TABLE = {
    "3x70":  {"d_cond": 10.3, "R_dc20": 0.270,  "I_3core": 169.0},
    "3x95":  {"d_cond": 12.2, "R_dc20": 0.195,  "I_3core": 205.0},
    "3x150": {"d_cond": 15.1, "R_dc20": 0.126,  "I_3core": 272.0},
    "3x240": {"d_cond": 19.6, "R_dc20": 0.0762, "I_3core": 365.0},
}
# Insulation thickness for 8.7/15 kV XLPE/EPR (50-240 mm2): IEC 60502-2, as tabulated
# in UE Cables "Three Core Cables to IEC 60502", Table 1.
T_INSULATION_MM = 4.5
# Textbook-typical / assumed geometry and material values (labelled as such):
EPS_R_EPR = 3.0          # relative permittivity of EPR (textbook-typical, IEC 60287-1-1 value)
T_COND_SCREEN_MM = 0.5   # conductor semicon screen thickness (assumed)
T_INS_SCREEN_MM = 1.2    # insulation semicon screen + Cu braid, radial (assumed)


def cable_per_km(size):
    """Per-km, per-circuit parameters of one 3-core 8.7/15 kV EPR marine cable.

    r  : R_dc20 from the cited table [ohm/km] (used directly; AC/skin and
         temperature corrections are NOT applied, see README).
    c  : C = eps_r / (18 ln(Di/dc)) [uF/km], IEC 60287-1-1 coaxial formula,
         dc = conductor diameter incl. conductor screen, Di = dc + 2 t_ins.
    l  : L = 0.05 + 0.2 ln(2 s / d) [mH/km], textbook formula for three
         conductors in touching trefoil, s = core axis spacing = core diameter
         over insulation screen.
    x  : omega * L [ohm/km] at f_nom.
    """
    d = CABLE_TABLE[size]
    dc = d["d_cond"] + 2.0 * T_COND_SCREEN_MM
    Di = dc + 2.0 * T_INSULATION_MM
    s = Di + 2.0 * T_INS_SCREEN_MM
    c_uF = EPS_R_EPR / (18.0 * math.log(Di / dc))
    l_mH = 0.05 + 0.2 * math.log(2.0 * s / d["d_cond"])
    x = OMEGA * l_mH * 1e-3
    return {"r": d["R_dc20"], "x": x, "c_uF": c_uF, "l_mH": l_mH,
            "I_rated": d["I_3core"], "Di": Di, "s": s}


# ---------------------------------------------------------------------------
# Buses
# ---------------------------------------------------------------------------
# Zones of a ~150 m destroyer-size hull: 1 = forward, 2 = midships, 3 = aft.
_BUS_SPECS = [
    ("1", 1, "SWBD 1: forward starboard generator switchboard (ATG 1)"),
    ("2", 3, "SWBD 2: aft starboard generator switchboard, main machinery room (MTG 2)"),
    ("3", 3, "SWBD 3: aft port generator switchboard, main machinery room (MTG 3)"),
    ("4", 1, "SWBD 4: forward port generator switchboard (ATG 4)"),
    ("5", 1, "LC: forward radar and combat-system load centre"),
    ("6", 1, "LC: zone 1 starboard ship-service load centre"),
    ("7", 1, "sub-LC (via 6): forward auxiliary machinery (pumps, compressors)"),
    ("8", 3, "LC: starboard propulsion motor drive"),
    ("9", 3, "LC: zone 3 starboard ship-service load centre"),
    ("10", 3, "sub-LC (via 9): aft HVAC chiller plant"),
    ("11", 2, "LC: zone 2 starboard hotel/galley load centre"),
    ("12", 3, "LC: port propulsion motor drive"),
    ("13", 3, "LC: zone 3 port ship-service load centre"),
    ("14", 3, "sub-LC (via 13): hangar, aviation support and steering gear"),
    ("15", 1, "LC: zone 1 port ship-service and fire-pump load centre"),
    ("16", 2, "LC: zone 2 combat systems / weapons load centre"),
    ("17", 1, "sub-LC (via 16): sonar and pulsed-sensor loads"),
    ("18", 2, "LC: zone 2 port auxiliary machinery / desalination"),
]
V_MIN, V_MAX = 0.95, 1.05
BUSES = [{"bus": b, "V_min": V_MIN, "V_max": V_MAX, "zone": z, "description": txt}
         for (b, z, txt) in _BUS_SPECS]
SWITCHBOARD_BUSES = ["1", "2", "3", "4"]

# ---------------------------------------------------------------------------
# Lines (cables)
# ---------------------------------------------------------------------------
# (line, from, to, cable size, parallel runs, length_km, routing note)
_LINE_SPECS = [
    # bus-tie ring between the four switchboards
    ("L1", "1", "2", "3x240", 2, 0.100, "starboard longitudinal bus tie, fwd to aft"),
    ("L2", "2", "3", "3x240", 2, 0.050, "aft athwartships bus tie incl. risers"),
    ("L3", "3", "4", "3x240", 2, 0.105, "port longitudinal bus tie, aft to fwd"),
    ("L4", "4", "1", "3x240", 2, 0.055, "forward athwartships bus tie incl. risers"),
    # radial feeders (from = upstream)
    ("L5", "1", "5", "3x95", 1, 0.045, "feeder up to radar/combat LC"),
    ("L6", "1", "6", "3x95", 1, 0.030, "feeder to zone 1 stbd LC"),
    ("L7", "6", "7", "3x70", 1, 0.025, "sub-feeder"),
    ("L8", "2", "8", "3x240", 1, 0.020, "propulsion drive feeder inside machinery room"),
    ("L9", "2", "9", "3x95", 1, 0.040, "feeder to zone 3 stbd LC"),
    ("L10", "9", "10", "3x70", 1, 0.035, "sub-feeder"),
    ("L11", "2", "11", "3x95", 1, 0.060, "feeder forward to midships LC"),
    ("L12", "3", "12", "3x240", 1, 0.020, "propulsion drive feeder inside machinery room"),
    ("L13", "3", "13", "3x95", 1, 0.040, "feeder to zone 3 port LC"),
    ("L14", "13", "14", "3x70", 1, 0.030, "sub-feeder aft to hangar"),
    ("L15", "4", "15", "3x95", 1, 0.030, "feeder to zone 1 port LC"),
    ("L16", "4", "16", "3x95", 1, 0.050, "feeder aft to midships combat LC"),
    ("L17", "16", "17", "3x70", 1, 0.040, "sub-feeder forward to sonar"),
    ("L18", "4", "18", "3x95", 1, 0.065, "feeder aft to midships aux LC"),
]


def _build_line(spec):
    lid, fb, tb, size, npar, length, _note = spec
    p = cable_per_km(size)
    R_ohm = p["r"] * length / npar
    X_ohm = p["x"] * length / npar
    C_tot_F = p["c_uF"] * 1e-6 * length * npar
    S_rate_MVA = SQRT3 * SETTINGS["V_base"] * p["I_rated"] * npar / 1000.0  # kV*A/1000
    cable = "%s%s mm2 Cu/EPR 8.7/15 kV marine (RFOU)" % (
        "%dx(" % npar if npar > 1 else "", size + (")" if npar > 1 else ""))
    return {
        "line": lid, "from_bus": fb, "to_bus": tb,
        "r": R_ohm / Z_BASE,
        "x": X_ohm / Z_BASE,
        "b_sh": (OMEGA * C_tot_F / 2.0) * Z_BASE,   # per end of the Pi model
        "P_ij_max": S_rate_MVA,                       # MW, symmetric box
        "Q_ij_max": S_rate_MVA,                       # MVAr, symmetric box
        "length_km": length,
        "cable": cable,
    }


LINES = [_build_line(s) for s in _LINE_SPECS]

# ---------------------------------------------------------------------------
# Loads (total P_d = 20.0 MW; split is a reconstruction, load_scale calibrated later)
# ---------------------------------------------------------------------------
# (load, bus, P_d MW, power factor, description)
_LOAD_SPECS = [
    ("D1", "5", 1.6, 0.85, "forward radar and combat-system electronics (via PCM)"),
    ("D2", "6", 1.1, 0.82, "zone 1 starboard ship service (lighting, HVAC fans, hotel)"),
    ("D3", "7", 0.8, 0.80, "forward auxiliary machinery (induction-motor pumps, compressors)"),
    ("D4", "8", 4.0, 0.90, "starboard propulsion motor drive (partial speed, cruise)"),
    ("D5", "9", 1.0, 0.83, "zone 3 starboard ship service"),
    ("D6", "10", 1.3, 0.84, "aft HVAC chiller plant (motor loads)"),
    ("D7", "11", 0.9, 0.88, "midships hotel and galley loads"),
    ("D8", "12", 4.0, 0.90, "port propulsion motor drive (partial speed, cruise)"),
    ("D9", "13", 1.0, 0.83, "zone 3 port ship service"),
    ("D10", "14", 0.7, 0.81, "hangar, aviation support and steering gear"),
    ("D11", "15", 0.9, 0.80, "zone 1 port ship service and fire pumps"),
    ("D12", "16", 1.2, 0.87, "combat systems / weapons power (via PCM)"),
    ("D13", "17", 0.6, 0.86, "sonar and pulsed sensors"),
    ("D14", "18", 0.9, 0.85, "midships auxiliary machinery / desalination"),
]
# Under-frequency load shedding (security study only; Cases 0-2 never read these columns).
# Non-vital = hotel and ship-service loads by the descriptions above; every other load is vital
# (propulsion, combat systems and sensors, machinery, steering gear, fire pumps, and the HVAC chillers,
# whose chilled water a warship's combat electronics depend on): shed_max 0, no VOLL.
SHEDDABLE = {
    "D2": "zone 1 stbd ship service (lighting, HVAC fans, hotel)",
    "D5": "zone 3 stbd ship service",
    "D7": "midships hotel and galley",
    "D9": "zone 3 port ship service",
}
SHED_MAX = 0.5     # share of a non-vital load's base P_d that may be shed (design rule)
VOLL = 10000.0     # $/MWh, value of lost load (order of magnitude of published VOLL estimates)
LOADS = [{"load": lid, "bus": b, "P_d": p, "Q_d": p * math.tan(math.acos(pf)),
          "shed_max": SHED_MAX if lid in SHEDDABLE else 0.0, "voll": VOLL if lid in SHEDDABLE else None,
          "description": txt} for (lid, b, p, pf, txt) in _LOAD_SPECS]
LOAD_PF = {lid: pf for (lid, _b, _p, pf, _t) in _LOAD_SPECS}

# ---------------------------------------------------------------------------
# Generators
# ---------------------------------------------------------------------------
# Table I (verbatim): M [s], D, tau [s], 1/R ; Table II (verbatim): a [$/(MWh)^2... as printed], b [$/MWh], c
_TABLE_I = {"1": (3.64, 20.0, 0.150, 102.46),
            "2": (6.4, 20.0, 0.100, 54.0),
            "3": (3.01, 20.0, 0.083, 25.0),
            "4": (3.64, 20.0, 0.150, 102.46)}
_TABLE_II = {"1": (2.200, 30.0, 0.0),
             "2": (0.850, 20.0, 0.0),
             "3": (1.225, 10.0, 0.0),
             "4": (1.725, 13.0, 0.0)}
# Reconstructed ratings: two main (MTG) + two auxiliary (ATG) turbine generators.
RATED_PF = 0.8            # rated power factor of the machines (assumed, typical)
Q_FRACTION = 0.6          # |Q_g| <= 0.6 * S_rated (assumed)
XD_PRIME_MACHINE = 0.25   # pu on machine base; textbook range ~0.15-0.4 (round rotor)
_GEN_SPECS = [
    # gen, bus, S_rated MVA, description
    ("1", "1", 18.75, "ATG 1: auxiliary gas-turbine generator, forward starboard (15 MW)"),
    ("2", "2", 25.0, "MTG 2: main gas-turbine generator, aft starboard (20 MW)"),
    ("3", "3", 25.0, "MTG 3: main gas-turbine generator, aft port (20 MW)"),
    ("4", "4", 18.75, "ATG 4: auxiliary gas-turbine generator, forward port (15 MW)"),
]


def _build_gen(spec):
    g, bus, S, txt = spec
    M, D, tau, invR = _TABLE_I[g]
    a, b, c = _TABLE_II[g]
    return {"gen": g, "bus": bus,
            "P_g_min": 0.0, "P_g_max": RATED_PF * S,
            "Q_g_min": -Q_FRACTION * S, "Q_g_max": Q_FRACTION * S,
            "X_g": XD_PRIME_MACHINE * SETTINGS["S_base"] / S,
            "M": M, "D": D, "tau": tau, "inv_R": invR,
            "a": a, "b": b, "c": c,
            "S_rated_MVA": S, "description": txt}


GENERATORS = [_build_gen(s) for s in _GEN_SPECS]

# ---------------------------------------------------------------------------
# Frequency security: limits and the contingency list (security study only)
# ---------------------------------------------------------------------------
# Nadir limit; rocof_max, qss_band and qss_time are left blank (not enforced).
SECURITY = {"f_min": 59.5}  # Hz
CONTINGENCY_TIME = 5.0      # s: after the paper's +40 % step at 2.5 s, at the loaded level (T = 7.5 s)
PULSE_LOAD = "D13"          # "sonar and pulsed sensors": the one load the list names as pulsed
PULSE = {"scale_P": 2.0, "duration": 0.25, "period": 1.0}  # twice its base P for 0.25 s every 1 s
CONTINGENCIES = (
    [{"contingency": "trip_%s" % g["gen"], "kind": "gen_trip", "element": g["gen"], "t": CONTINGENCY_TIME,
      "considered": "yes",
      "description": "loss of %s (single failure: one unit out at a time)" % g["description"].split(":")[0]}
     for g in GENERATORS]
    + [{"contingency": "step_40", "kind": "load_step", "element": "*", "t": CONTINGENCY_TIME,
        "scale_P": 1.8, "scale_Q": 1.8, "considered": "yes",
        "description": "every load to 1.8 x base: a second 40 % step of the base load on top of the paper's "
                       "(P 1.4 -> 1.8 x base; Q, which the paper's step leaves at 1.0, also to 1.8)"},
       {"contingency": "pulse_%s" % PULSE_LOAD, "kind": "load_pulse", "element": PULSE_LOAD,
        "t": CONTINGENCY_TIME, "considered": "yes", **PULSE,
        "description": "D13 (bus 17) at 2 x its base P for 0.25 s every 1 s: the load list names D13 'sonar and "
                       "pulsed sensors', the one load it describes as pulsed"}]
)

# ---------------------------------------------------------------------------
# Battery energy storage (optional: in_service "no" in shipboard18.xlsx, "yes" in shipboard18_bess.xlsx)
# ---------------------------------------------------------------------------
# Sized by rules a ship engineer would accept, not from the paper (it names storage as future work):
STEP_MW = 8.0  # the paper's +40 % step of the calibrated 20.2 MW load is 8.1 MW
STORAGE = [{
    "storage": "BESS1", "bus": "3", "P_dis_max": STEP_MW, "P_ch_max": STEP_MW, "E_max": STEP_MW * (9 / 60) / (0.5 - 0.2),
    "SoC_min": 0.2, "SoC_max": 0.9, "SoC_0": 0.5, "eta_ch": 0.95, "eta_dis": 0.95, "tau_b": 0.05,
    "K_b": (STEP_MW / 10.0) / 0.02, "M_b": 2 * 2.0 * STEP_MW / 10.0, "throughput_cost": 43.0,
    "SoC_T_rule": "at_least_initial", "in_service": "no",
    "description": "Li-ion battery on switchboard 3 (beside unit 3, the least inertia and the softest droop)"}]
STORAGE_RULES = {
    "bus": "switchboard 3, beside unit 3: the least inertia (M = 3.01 s) and the softest droop (1/R = 25)",
    "P_dis_max": "rated to the paper's design disturbance: its +40 % step of the calibrated load is 8.1 MW",
    "P_ch_max": "a symmetric converter (charge rating = discharge rating)",
    "E_max": "9 minutes at rated power from SoC_0 = 0.5 down to SoC_min = 0.2 (8 MW x 9 min / 0.3 = 4 MWh): "
             "ride-through until a standby diesel is started, synchronised and loaded (5-15 min on ships)",
    "SoC_min": "20 % floor for cell life (typical Li-ion operating window 20-90 %)",
    "SoC_max": "90 % ceiling for cell life (typical Li-ion operating window 20-90 %)",
    "SoC_0": "mid-window, able to absorb and to give",
    "eta_ch": "95 % per way (about 90 % round trip: Li-ion cells with a two-level converter)",
    "eta_dis": "95 % per way (about 90 % round trip: Li-ion cells with a two-level converter)",
    "tau_b": "50 ms: a grid-following converter's power loop with its PLL (tens of milliseconds)",
    "K_b": "2 % droop on its own 8 MW rating: (8 / 10 MVA) / 0.02 = 40 pu on the system base",
    "M_b": "virtual inertia of H = 2 s on its 8 MW rating: 2 H x 8 / 10 = 3.2 pu s on the system base",
    "throughput_cost": "cell wear: 300 $/kWh pack / (5000 cycles x 2 x 0.7 depth) = 43 $/MWh of energy charged "
                       "or discharged",
    "SoC_T_rule": "the horizon borrows no energy: SoC(T) >= SoC_0",
    "in_service": "off in shipboard18.xlsx (the paper's table unchanged); on in shipboard18_bess.xlsx",
}

# ---------------------------------------------------------------------------
# Provenance
# ---------------------------------------------------------------------------
_RECON = "reconstructed: "
_LEN_RULE = ("ship cable route length on a ~150 m destroyer-size hull "
             "(bus ties 50-150 m, feeders 20-120 m)")
_X_RULE = ("L = 0.05 + 0.2 ln(2s/d) mH/km (textbook trefoil formula, touching cores), "
           "s = d_cond + 2*0.5 + 2*4.5 + 2*1.2 mm (screens assumed, insulation IEC 60502-2)")
_C_RULE = ("C = eps_r/(18 ln(Di/dc)) uF/km (IEC 60287-1-1 formula), eps_r(EPR) = 3.0 "
           "textbook-typical, t_ins 4.5 mm (IEC 60502-2 Table 1 via UE Cables), "
           "conductor screen 0.5 mm assumed")


def _line_provenance():
    out = []
    for (lid, fb, tb, size, npar, length, note) in _LINE_SPECS:
        p = cable_per_km(size)
        par = (" / %d parallel" % npar) if npar > 1 else ""
        parb = (" x %d parallel" % npar) if npar > 1 else ""
        out += [
            {"sheet": "lines", "key": lid, "column": "r", "source": _RECON +
             "%s 3x%s mm2 8.7/15 kV, R_dc20 %.4g ohm/km x %.3f km%s / Z_base %.3f ohm"
             % (CABLE_SOURCE, size[2:], p["r"], length, par, Z_BASE)},
            {"sheet": "lines", "key": lid, "column": "x", "source": _RECON +
             "textbook-typical (no cited marine reactance table found): %s -> %.4f ohm/km at "
             "60 Hz x %.3f km%s / Z_base" % (_X_RULE, p["x"], length, par)},
            {"sheet": "lines", "key": lid, "column": "b_sh", "source": _RECON +
             "textbook-typical (no cited marine capacitance table found): %s -> %.3f uF/km x "
             "%.3f km%s; b_sh = omega*C_total/2 * Z_base" % (_C_RULE, p["c_uF"], length, parb)},
            {"sheet": "lines", "key": lid, "column": "P_ij_max", "source": _RECON +
             "sqrt(3) x 13.8 kV x %d A%s (%s, 3-core rating at 45 C, no grouping derating)"
             % (p["I_rated"], parb, CABLE_SOURCE)},
            {"sheet": "lines", "key": lid, "column": "Q_ij_max", "source": _RECON +
             "same apparent-power rating as P_ij_max used as symmetric box limit"},
            {"sheet": "lines", "key": lid, "column": "length_km", "source": _RECON +
             "%s; %s" % (_LEN_RULE, note)},
            {"sheet": "lines", "key": lid, "column": "cable", "source": _RECON +
             "size chosen so post-step (x1.4) current stays below rating; %s" % CABLE_SOURCE},
        ]
    return out


PROVENANCE = (
    [
        # system
        {"sheet": "system", "key": "S_base", "column": "value", "source": _RECON +
         "10 MVA, order of one generator rating (lead-engineer design rule)"},
        {"sheet": "system", "key": "V_base", "column": "value", "source": _RECON +
         "13.8 kV MVAC, voltage of US Navy notional all-electric ship studies (lead-engineer "
         "rule; not confirmed by a retrieved source, see README)"},
        {"sheet": "system", "key": "f_nom", "column": "value", "source":
         "paper Sec. II-B (omega_s = 2*pi*60 rad/s)"},
        {"sheet": "system", "key": "dt_D", "column": "value", "source": "paper Sec. IV"},
        {"sheet": "system", "key": "dt_S", "column": "value", "source": "paper Sec. IV"},
        {"sheet": "system", "key": "T", "column": "value", "source": "paper Sec. IV"},
        {"sheet": "system", "key": "step_time", "column": "value", "source": "paper Sec. IV"},
        {"sheet": "system", "key": "step_fraction", "column": "value", "source": "paper Sec. IV"},
        {"sheet": "system", "key": "case2_cost_target", "column": "value",
         "source": "paper Sec. IV"},
        # buses
        {"sheet": "buses", "key": "*", "column": "*", "source": _RECON +
         "notional zonal plant: 4 generator switchboards in a bus-tie ring + 14 radial "
         "load centres (Baldwin-Lewis one-line not available)"},
        {"sheet": "buses", "key": "*", "column": "V_min", "source": _RECON +
         "0.95 pu steady-state band (design rule; tighter than typical marine tolerances)"},
        {"sheet": "buses", "key": "*", "column": "V_max", "source": _RECON +
         "1.05 pu steady-state band (design rule)"},
        # loads
        {"sheet": "loads", "key": "*", "column": "*", "source": _RECON +
         "notional load list, total 20.0 MW, split by load type (propulsion, ship service, "
         "combat/radar); to be scaled by calibrated load_scale"},
        {"sheet": "loads", "key": "*", "column": "Q_d", "source": _RECON +
         "Q_d = P_d * tan(acos(pf)), pf 0.80-0.90 chosen per load type"},
        # generators
        {"sheet": "generators", "key": "*", "column": "*", "source": _RECON +
         "two main + two auxiliary turbine generators (MTG/ATG, cf. Doerry & Fireman, "
         "'Designing All Electric Ships', IMDC 2006), ratings reconstructed"},
        {"sheet": "generators", "key": "*", "column": "bus", "source": _RECON +
         "generator g on switchboard bus g"},
        {"sheet": "generators", "key": "*", "column": "P_g_min", "source": _RECON +
         "0 MW (design rule P_g_min >= 0)"},
        {"sheet": "generators", "key": "*", "column": "P_g_max", "source": _RECON +
         "0.8 x S_rated (rated pf 0.8 assumed); headroom over ED at 28 MW (P1 1.4, P2 9.4, "
         "P3 10.6, P4 6.7 MW) plus ~8 MW AGC push on gen 1"},
        {"sheet": "generators", "key": "*", "column": "Q_g_min", "source": _RECON +
         "-0.6 x S_rated (design rule)"},
        {"sheet": "generators", "key": "*", "column": "Q_g_max", "source": _RECON +
         "+0.6 x S_rated (design rule)"},
        {"sheet": "generators", "key": "*", "column": "X_g", "source": _RECON +
         "x'_d = 0.25 pu on machine base (textbook range ~0.15-0.4 pu for round-rotor units, "
         "e.g. Kundur 1994 Table 4.2; not verified here) x S_base / S_rated"},
        {"sheet": "generators", "key": "*", "column": "S_rated_MVA", "source": _RECON +
         "MTG 25 MVA (20 MW), ATG 18.75 MVA (15 MW) at pf 0.8; plant 70 MW"},
    ]
    + [{"sheet": "generators", "key": "*", "column": col, "source": "paper Table I"}
       for col in ("M", "D", "tau", "inv_R")]
    + [{"sheet": "generators", "key": "*", "column": col, "source": "paper Table II"}
       for col in ("a", "b", "c")]
    + [{"sheet": "lines", "key": "*", "column": col, "source": _RECON +
        "zonal one-line: ring L1-L4 between switchboards, radial feeders L5-L18"}
       for col in ("line", "from_bus", "to_bus")]
    + _line_provenance()
    + [
        # frequency security (read only by the security study)
        {"sheet": "system", "key": "f_min", "column": "value", "source": _RECON +
         "59.5 Hz, a first under-frequency load-shedding stage of North American practice (regional "
         "programmes under NERC PRC-006 set their own stages; not checked against a retrieved programme, "
         "and at least one WECC sub-area plan starts at 59.1 Hz); not from the paper"},
        {"sheet": "loads", "key": "*", "column": "shed_max", "source": _RECON +
         "0, a vital load is never shed (propulsion, combat systems and sensors, machinery, steering gear, "
         "fire pumps, HVAC chillers that cool the combat electronics)"},
        {"sheet": "loads", "key": "*", "column": "voll", "source": _RECON +
         "blank, a load that is never shed has no price of lost load"},
    ]
    + [{"sheet": "loads", "key": lid, "column": col, "source": _RECON + rule}
       for lid in SHEDDABLE for col, rule in (
           ("shed_max", "non-vital loads may be shed half (hotel and ship-service loads by the load list's "
                        "descriptions; our design rule, not from the paper)"),
           ("voll", "VOLL 10,000 $/MWh, the order of magnitude of published VOLL estimates (not a value "
                    "taken from one)"))]
    + [{"sheet": "contingencies", "key": c["contingency"], "column": "*", "source": _RECON + rule}
       for c, rule in zip(CONTINGENCIES, ["single-failure criterion of ship classification rules: one "
                                          "generating unit out at a time, at t = 5 s (loaded level)"] * 4 + [
           "the step repeats the paper's Sec. IV-B +40 % step of the base load on top of it at t = 5 s "
           "(P 1.4 -> 1.8 x base; Q, which the paper's step leaves unchanged, is stepped with P to 1.8 x base)",
           "a typical pulsed sensor duty (2 x base P, 0.25 s every 1 s) on the sonar and pulsed-sensor load, "
           "from t = 5 s"])]
    + [{"sheet": "storage", "key": "BESS1", "column": "*", "source": _RECON + "an optional battery (the paper names "
        "energy storage as future work; not in its case study), sized by the rules of its columns"}]
    + [{"sheet": "storage", "key": "BESS1", "column": col, "source": _RECON + rule}
       for col, rule in STORAGE_RULES.items()]
)


def _key_field(sheet):
    return {"buses": "bus", "lines": "line", "loads": "load", "generators": "gen",
            "contingencies": "contingency", "storage": "storage"}[sheet]


def _sheet_rows(sheet):
    if sheet == "system":
        vals = dict(SETTINGS)
        vals.update(SCENARIO)
        vals.update(SECURITY)
        return [{"key": k, "value": v} for k, v in vals.items()], "key"
    table = {"buses": BUSES, "lines": LINES, "loads": LOADS, "generators": GENERATORS,
             "contingencies": CONTINGENCIES, "storage": STORAGE}[sheet]
    return table, _key_field(sheet)


def source_for(sheet, key, column):
    """Most specific provenance string for a value (exact > key-wildcard > all-wildcard)."""
    best, rank = None, -1
    for p in PROVENANCE:
        if p["sheet"] != sheet:
            continue
        if p["key"] not in (key, "*") or p["column"] not in (column, "*"):
            continue
        r = (p["key"] == key) + 2 * (p["column"] == column)
        if r > rank:
            best, rank = p["source"], r
    return best


# ---------------------------------------------------------------------------
# Checks
# ---------------------------------------------------------------------------
def _adjacency(lines):
    adj = {b["bus"]: set() for b in BUSES}
    for ln in lines:
        adj[ln["from_bus"]].add(ln["to_bus"])
        adj[ln["to_bus"]].add(ln["from_bus"])
    return adj


def _components(adj):
    seen, comps = set(), []
    for start in adj:
        if start in seen:
            continue
        stack, comp = [start], set()
        while stack:
            n = stack.pop()
            if n in comp:
                continue
            comp.add(n)
            stack.extend(adj[n] - comp)
        seen |= comp
        comps.append(comp)
    return comps


def check():
    bus_ids = [b["bus"] for b in BUSES]
    assert len(BUSES) == 18 and bus_ids == [str(i) for i in range(1, 19)], "18 buses '1'..'18'"
    assert len(set(bus_ids)) == 18
    assert len(GENERATORS) == 4 and [g["gen"] for g in GENERATORS] == ["1", "2", "3", "4"]
    for ln in LINES:
        assert ln["from_bus"] in bus_ids and ln["to_bus"] in bus_ids, ln["line"]
        assert ln["r"] > 0 and ln["x"] > 0 and ln["b_sh"] >= 0, ln["line"]
        assert ln["P_ij_max"] > 0 and ln["Q_ij_max"] > 0
    assert len({ln["line"] for ln in LINES}) == len(LINES)
    # connected single island
    adj = _adjacency(LINES)
    assert len(_components(adj)) == 1, "network must be one connected island"
    # ring of the 4 switchboards
    sw = set(SWITCHBOARD_BUSES)
    assert {g["bus"] for g in GENERATORS} == sw
    ring = [ln for ln in LINES if ln["from_bus"] in sw and ln["to_bus"] in sw]
    assert len(ring) == 4, "exactly 4 bus ties between switchboards"
    ring_adj = {b: set() for b in sw}
    for ln in ring:
        ring_adj[ln["from_bus"]].add(ln["to_bus"])
        ring_adj[ln["to_bus"]].add(ln["from_bus"])
    assert all(len(v) == 2 for v in ring_adj.values()), "switchboards form a 4-ring"
    assert len(_components(ring_adj)) == 1
    # everything else radial: removing ring ties leaves a forest, one switchboard per tree
    radial = [ln for ln in LINES if ln not in ring]
    assert len(radial) == 14
    comps = _components(_adjacency(radial))
    assert len(comps) == 4 and all(len(c & sw) == 1 for c in comps), "radial feeders"
    assert len(LINES) == len(BUSES), "18 edges on 18 nodes = exactly one cycle (the ring)"
    # loads
    assert len(LOADS) == 14 and [l["load"] for l in LOADS] == ["D%d" % i for i in range(1, 15)]
    assert abs(sum(l["P_d"] for l in LOADS) - 20.0) < 1e-9, "total P_d = 20.0 MW"
    for l in LOADS:
        assert l["bus"] in bus_ids
        pf = l["P_d"] / math.hypot(l["P_d"], l["Q_d"])
        assert 0.8 - 1e-9 <= pf <= 0.9 + 1e-9, (l["load"], pf)
    # generators
    for g in GENERATORS:
        assert 0.0 <= g["P_g_min"] < g["P_g_max"] and g["Q_g_min"] < g["Q_g_max"]
    assert sum(g["P_g_max"] for g in GENERATORS) >= 1.4 * 20.0
    # feeder ratings cover the post-step (x1.4) load they carry (radial downstream sums)
    down = _downstream_load()
    for ln in radial:
        P, Q = down[ln["to_bus"]]
        assert 1.4 * math.hypot(P, Q) < ln["P_ij_max"], ln["line"]
    # security data: non-vital loads exist and have a VOLL; contingencies inside the horizon (0, T - dt_D]
    assert set(SHEDDABLE) <= {l["load"] for l in LOADS}
    for l in LOADS:
        assert 0.0 <= l["shed_max"] <= 1.0 and (l["shed_max"] == 0.0 or l["voll"] > 0), l["load"]
    assert SECURITY["f_min"] < SETTINGS["f_nom"]
    assert len({c["contingency"] for c in CONTINGENCIES}) == len(CONTINGENCIES) == 6
    dt, T = SCENARIO["dt_D"], SCENARIO["T"]
    for c in CONTINGENCIES:
        assert 0.0 < c["t"] <= T - dt and abs(c["t"] / dt - round(c["t"] / dt)) < 1e-9, c
        if c["kind"] == "gen_trip":
            assert c["element"] in [g["gen"] for g in GENERATORS], c
        else:
            assert c["element"] == "*" or c["element"] in [l["load"] for l in LOADS], c
        if c["kind"] == "load_pulse":
            assert c["period"] > c["duration"] > 0, c
    # the N-1 plant: the three units left after any single trip can carry the stepped load (1.4 x 20 MW)
    for g in GENERATORS:
        assert sum(o["P_g_max"] for o in GENERATORS if o is not g) >= 1.4 * 20.0, g["gen"]
    # provenance coverage of every (sheet, key, column)
    for p in PROVENANCE:
        assert set(p) == {"sheet", "key", "column", "source"} and p["source"]
        assert p["sheet"] in ("buses", "lines", "loads", "generators", "system", "contingencies", "storage")
        assert (p["source"].startswith(("paper Table I", "paper Table II", "paper Sec.",
                                        "reconstructed: ", "calibrated: "))), p
    for sheet in ("buses", "lines", "loads", "generators", "system", "contingencies", "storage"):
        rows, kf = _sheet_rows(sheet)
        for row in rows:
            for col in row:
                if col in (kf, "description"):  # the key, and the free text (the workbook's notes)
                    continue
                assert source_for(sheet, row[kf], col), (sheet, row[kf], col)
    return True


def _downstream_load():
    """(P, Q) in MW/MVAr supplied through each non-switchboard bus (radial part)."""
    sw = set(SWITCHBOARD_BUSES)
    children = {b["bus"]: [] for b in BUSES}
    for ln in LINES:
        if ln["from_bus"] in sw and ln["to_bus"] in sw:
            continue
        children[ln["from_bus"]].append(ln["to_bus"])
    own = {b["bus"]: [0.0, 0.0] for b in BUSES}
    for l in LOADS:
        own[l["bus"]][0] += l["P_d"]
        own[l["bus"]][1] += l["Q_d"]

    def tot(b):
        P, Q = own[b]
        for c in children[b]:
            cp, cq = tot(c)
            P, Q = P + cp, Q + cq
        return P, Q
    return {b: tot(b) for b in own}


def summary():
    """Print per-unit ranges of r, x, b_sh and x/r, plus a few derived facts."""
    def rng(vals):
        return "%.3e .. %.3e" % (min(vals), max(vals))
    print("Z_base = %.4f ohm, omega = %.3f rad/s" % (Z_BASE, OMEGA))
    for size in CABLE_TABLE:
        p = cable_per_km(size)
        print("  %-6s r=%.4f ohm/km  x=%.4f ohm/km (L=%.3f mH/km)  C=%.3f uF/km  I=%d A"
              % (size, p["r"], p["x"], p["l_mH"], p["c_uF"], p["I_rated"]))
    print("r    [pu]: " + rng([l["r"] for l in LINES]))
    print("x    [pu]: " + rng([l["x"] for l in LINES]))
    print("b_sh [pu]: " + rng([l["b_sh"] for l in LINES]))
    print("x/r      : %.3f .. %.3f" % (min(l["x"] / l["r"] for l in LINES),
                                        max(l["x"] / l["r"] for l in LINES)))
    print("|y| = 1/|z| [pu]: " + rng([1.0 / math.hypot(l["r"], l["x"]) for l in LINES]))
    print("X_g  [pu]: " + ", ".join("%s=%.4f" % (g["gen"], g["X_g"]) for g in GENERATORS))
    print("P_ij_max [MW]: " + ", ".join(sorted({"%.2f" % l["P_ij_max"] for l in LINES})))
    print("total P_d = %.3f MW, Q_d = %.3f MVAr" % (sum(l["P_d"] for l in LOADS),
                                                   sum(l["Q_d"] for l in LOADS)))


if __name__ == "__main__":
    assert check()
    print("check(): OK")
    summary()
    for ln in LINES:
        print("  %-4s %2s-%-2s %-45s %.3f km  r=%.3e x=%.3e b_sh=%.3e  Smax=%.2f"
              % (ln["line"], ln["from_bus"], ln["to_bus"], ln["cable"], ln["length_km"],
                 ln["r"], ln["x"], ln["b_sh"], ln["P_ij_max"]))
