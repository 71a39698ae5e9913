"""Synthetic zonal ship/island cases for scaling studies (``mgdispatch synth``).

:func:`synth_records` builds a case of any size by the rules the bundled shipboard workbook was
reconstructed with (data_xlsx/shipboard18_data.py, data_xlsx/README.md):

* the first ``gens`` buses are generator switchboards, joined in a ring of bus ties (two parallel
  3x240 mm2 cables; one tie for two switchboards, none for one); generator g sits on bus g;
* every other bus is a load centre fed radially from a switchboard (switchboards take load
  centres in turn); every third load centre of a switchboard is a sub-load-centre fed through
  the one before it, as 6 -> 7, 9 -> 10 in the shipboard one-line;
* one load per load centre, cycling the shipboard load list (P share and power factor per load
  type), scaled so that the total load is the shipboard's share of the installed P_g_max
  (20 MW of 70 MW);
* cables from the same cited 8.7/15 kV marine cable table and formulas as the shipboard data
  (R_dc20 and ampacity cited; x and b_sh from the textbook trefoil and coaxial formulas); the
  smallest size (in parallel runs if needed) whose rating carries 1.25 x the post-step
  (P x 1.4) apparent power downstream; route lengths cycle the shipboard's;
* generators cycle the paper's Tables I and II (units 1-4) and the shipboard ratings (ATG 18.75,
  MTG 25, MTG 25, ATG 18.75 MVA), X_g = 0.25 pu on the machine base;
* kappa scaled with the total damping (the shipboard's 20 per 80 pu of sum D), so that restoring
  the frequency pays as it does in the shipboard case;
* the time grid of the paper (dt^D = 0.05 s, dt^S = 2.5 s unless asked otherwise) over
  ``horizon`` seconds, with the paper's event: every active load +40 % at t = 2.5 s.

Every value gets a provenance row starting ``reconstructed: synthetic``.  The records go through
:func:`mgdispatch.data.records.case_from_records`, i.e. the reader and every check of ``mgdispatch validate``.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from ..data.case import Case
from ..data.records import case_from_records, write_case

SYNTH = "reconstructed: synthetic"

#: Base quantities and time steps of the shipboard reconstruction and of the paper (Sec. IV).
S_BASE, V_BASE, F_NOM = 10.0, 13.8, 60.0
DT_D, DT_S = 0.05, 2.5
STEP_T, STEP_SCALE = 2.5, 1.4

#: The cited marine cable table (same source and values as data_xlsx/shipboard18_data.py):
#: conductor diameter [mm], R_dc at 20 C [ohm/km], 3-core rating at 45 C [A].
CABLE_SOURCE = ("Caledonian Cables / UE Cables 'Marine Cable P4 or P4/P11 RFOU/TFOU 8.7/15KV' "
                "(IEC 60092-354, NEK 606:2004), Electrical Characteristics table")
CABLES = {"3x70": (10.3, 0.270, 169.0), "3x95": (12.2, 0.195, 205.0), "3x150": (15.1, 0.126, 272.0),
          "3x240": (19.6, 0.0762, 365.0)}
T_INS_MM, T_COND_SCREEN_MM, T_INS_SCREEN_MM, EPS_R = 4.5, 0.5, 1.2, 3.0

#: Paper Table I (M [s], D, tau [s], 1/R) and Table II (a, b, c), units 1-4, cycled.
TABLE_I = ((3.64, 20.0, 0.150, 102.46), (6.4, 20.0, 0.100, 54.0), (3.01, 20.0, 0.083, 25.0),
           (3.64, 20.0, 0.150, 102.46))
TABLE_II = ((2.200, 30.0, 0.0), (0.850, 20.0, 0.0), (1.225, 10.0, 0.0), (1.725, 13.0, 0.0))
#: Shipboard machine ratings [MVA] and kinds, cycled with the tables.
RATINGS = ((18.75, "ATG"), (25.0, "MTG"), (25.0, "MTG"), (18.75, "ATG"))
RATED_PF, Q_FRACTION, XD_PRIME = 0.8, 0.6, 0.25

#: Shipboard load list: (P_d MW, power factor, kind); cycled, then scaled.
LOAD_TYPES = ((1.6, 0.85, "radar / combat electronics"), (1.1, 0.82, "ship service"),
              (0.8, 0.80, "auxiliary machinery"), (4.0, 0.90, "propulsion motor drive"),
              (1.0, 0.83, "ship service"), (1.3, 0.84, "HVAC chiller plant"), (0.9, 0.88, "hotel / galley"),
              (4.0, 0.90, "propulsion motor drive"), (1.0, 0.83, "ship service"),
              (0.7, 0.81, "hangar / steering gear"), (0.9, 0.80, "ship service / fire pumps"),
              (1.2, 0.87, "combat systems"), (0.6, 0.86, "sonar / pulsed sensors"),
              (0.9, 0.85, "auxiliary machinery / desalination"))
#: Shipboard: 20 MW of load on 70 MW of P_g_max.
LOAD_SHARE = 20.0 / 70.0
#: Route lengths [km] of the shipboard's bus ties, feeders and sub-feeders, cycled.
TIE_KM = (0.100, 0.050, 0.105, 0.055)
FEEDER_KM = (0.045, 0.030, 0.020, 0.040, 0.060, 0.020, 0.040, 0.030, 0.050, 0.065)
SUB_KM = (0.025, 0.035, 0.030, 0.040)
#: The shipboard case's kappa and total damping sum(D) (4 x 20).  In steady state P^m = P^e + D dw,
#: so letting the frequency sag by dw saves sum(D) |dw| of fuel and costs kappa |dw| of penalty:
#: kappa scales with sum(D) to keep the trade-off (with kappa = 20, 20 generators kept a -1.4 Hz sag).
KAPPA_SHIP, D_SHIP = 20.0, 80.0
#: A feeder carries this multiple of the post-step apparent power downstream at most.
RATING_MARGIN = 1.25


def cable_per_km(size: str) -> dict[str, float]:
    """r [ohm/km] (cited), x [ohm/km] (trefoil L = 0.05 + 0.2 ln(2s/d) mH/km), C [uF/km]
    (coaxial eps_r / (18 ln(Di/dc))), rating [A] (cited) of one 3-core 8.7/15 kV cable."""
    d, r, amps = CABLES[size]
    dc = d + 2 * T_COND_SCREEN_MM
    di = dc + 2 * T_INS_MM
    s = di + 2 * T_INS_SCREEN_MM
    c_uF = EPS_R / (18.0 * math.log(di / dc))
    l_mH = 0.05 + 0.2 * math.log(2.0 * s / d)
    return {"r": r, "x": 2 * math.pi * F_NOM * l_mH * 1e-3, "c_uF": c_uF, "amps": amps}


def _cable(size: str, runs: int, km: float) -> tuple[dict[str, Any], dict[str, str]]:
    """A line's per-unit values and their provenance strings."""
    p = cable_per_km(size)
    z_base = V_BASE**2 / S_BASE
    rating = math.sqrt(3) * V_BASE * p["amps"] * runs / 1000.0
    par = f" / {runs} parallel" if runs > 1 else ""
    rec = {"r": p["r"] * km / runs / z_base, "x": p["x"] * km / runs / z_base,
           "b_sh": 2 * math.pi * F_NOM * p["c_uF"] * 1e-6 * km * runs / 2.0 * z_base,
           "P_ij_max": rating, "Q_ij_max": rating, "length_km": km,
           "cable": (f"{runs}x({size})" if runs > 1 else size) + " mm2 Cu/EPR 8.7/15 kV marine (RFOU)"}
    prov = {
        "r": f"{SYNTH}: {CABLE_SOURCE} {size} mm2, R_dc20 {p['r']:.4g} ohm/km x {km:.3f} km{par} / Z_base {z_base:.3f} ohm",
        "x": f"{SYNTH}: textbook trefoil formula L = 0.05 + 0.2 ln(2s/d) mH/km -> {p['x']:.4f} ohm/km x {km:.3f} km{par} / Z_base",
        "b_sh": f"{SYNTH}: coaxial formula C = eps_r/(18 ln(Di/dc)) uF/km, eps_r 3.0 -> {p['c_uF']:.3f} uF/km x {km:.3f} km"
                f" x {runs}; b_sh = omega C / 2 x Z_base",
        "P_ij_max": f"{SYNTH}: sqrt(3) x 13.8 kV x {p['amps']:.0f} A x {runs} ({CABLE_SOURCE})",
        "Q_ij_max": f"{SYNTH}: same apparent-power rating as P_ij_max",
        "length_km": f"{SYNTH}: route lengths of the shipboard reconstruction, cycled",
        "cable": f"{SYNTH}: smallest size whose rating carries {RATING_MARGIN} x the post-step apparent power downstream",
    }
    return rec, prov


def _size_for(s_mva: float) -> tuple[str, int]:
    """Smallest cable size (then parallel runs of 3x240) rated for ``s_mva`` x RATING_MARGIN."""
    need = RATING_MARGIN * s_mva
    for size in ("3x70", "3x95", "3x150", "3x240"):
        if math.sqrt(3) * V_BASE * CABLES[size][2] / 1000.0 >= need:
            return size, 1
    one = math.sqrt(3) * V_BASE * CABLES["3x240"][2] / 1000.0
    return "3x240", math.ceil(need / one)


def synth_records(buses: int, gens: int, horizon: float = 7.5, dt_S: float = DT_S) -> dict[str, Any]:
    """Records of a synthetic zonal case with ``buses`` buses, ``gens`` generators and a horizon
    of ``horizon`` seconds (set-point intervals of ``dt_S`` seconds); see the module docstring."""
    if gens < 1 or buses < gens:
        raise ValueError(f"need 1 <= gens <= buses (got buses={buses}, gens={gens})")
    n_slow = horizon / dt_S
    if abs(n_slow - round(n_slow)) > 1e-9 or round(n_slow) < 1:
        raise ValueError(f"horizon {horizon} s must be a positive multiple of the set-point interval {dt_S} s")
    per = dt_S / DT_D
    if abs(per - round(per)) > 1e-9:
        raise ValueError(f"the set-point interval {dt_S} s must be a multiple of dt_D = {DT_D} s")
    prov: list[dict[str, str]] = []

    # generators on the switchboards 1..G
    gen_rows = []
    for g in range(gens):
        u = g % 4
        s_rated, kind = RATINGS[u]
        M, D, tau, inv_R = TABLE_I[u]
        a, b, c = TABLE_II[u]
        gen_rows.append(dict(gen=str(g + 1), bus=str(g + 1), P_g_min=0.0, P_g_max=RATED_PF * s_rated,
                             Q_g_min=-Q_FRACTION * s_rated, Q_g_max=Q_FRACTION * s_rated,
                             X_g=XD_PRIME * S_BASE / s_rated, M=M, D=D, tau=tau, inv_R=inv_R, a=a, b=b, c=c,
                             S_rated=s_rated, notes=f"{kind} {g + 1} (paper Table I/II unit {u + 1} data)"))
    prov.append(dict(sheet="generators", key="*", column="*",
                     source=f"{SYNTH}: {gens} turbine generators, the shipboard's MTG/ATG pattern cycled"))
    for col, src in (("bus", "generator g on switchboard bus g"),
                     ("P_g_min", "0 MW (design rule of the shipboard case)"),
                     ("P_g_max", "0.8 x S_rated (rated pf 0.8, as the shipboard case)"),
                     ("Q_g_min", "-0.6 x S_rated (as the shipboard case)"), ("Q_g_max", "+0.6 x S_rated"),
                     ("X_g", "x'_d = 0.25 pu on the machine base x S_base / S_rated (as the shipboard case)"),
                     ("S_rated", "shipboard ratings ATG 18.75 / MTG 25 / MTG 25 / ATG 18.75 MVA, cycled")):
        prov.append(dict(sheet="generators", key="*", column=col, source=f"{SYNTH}: {src}"))
    for col in ("M", "D", "tau", "inv_R"):
        prov.append(dict(sheet="generators", key="*", column=col,
                         source=f"{SYNTH}: paper Table I, units 1-4 cycled (generator g takes unit (g-1) mod 4 + 1)"))
    for col in ("a", "b", "c"):
        prov.append(dict(sheet="generators", key="*", column=col,
                         source=f"{SYNTH}: paper Table II, units 1-4 cycled (c = 0 as in Sec. IV)"))

    # load centres G+1..N, dealt to the switchboards in turn; every third one a sub-load-centre
    n_lc = buses - gens
    raw = [LOAD_TYPES[j % len(LOAD_TYPES)] for j in range(n_lc)]
    total_P = LOAD_SHARE * sum(r["P_g_max"] for r in gen_rows)
    scale = total_P / sum(p for p, _, _ in raw) if raw else 0.0
    parent: dict[str, str] = {}
    sub_of_switchboard: dict[int, list[str]] = {g: [] for g in range(gens)}
    for j in range(n_lc):
        bus = str(gens + j + 1)
        sw = j % gens
        mine = sub_of_switchboard[sw]
        parent[bus] = mine[-1] if len(mine) % 3 == 2 else str(sw + 1)
        mine.append(bus)
    bus_rows = [dict(bus=str(g + 1), V_min=0.95, V_max=1.05, zone=f"SWBD {g + 1}", notes="generator switchboard")
                for g in range(gens)]
    load_rows = []
    for j in range(n_lc):
        bus = str(gens + j + 1)
        p, pf, kind = raw[j]
        P = p * scale
        load_rows.append(dict(load_id=f"D{j + 1}", bus=bus, P_d=P, Q_d=P * math.tan(math.acos(pf)), notes=kind))
        sw = int(parent[bus]) if int(parent[bus]) <= gens else int(parent[parent[bus]])
        bus_rows.append(dict(bus=bus, V_min=0.95, V_max=1.05, zone=f"SWBD {sw}",
                             notes=("sub-load-centre" if int(parent[bus]) > gens else "load centre") + f": {kind}"))
    prov += [
        dict(sheet="buses", key="*", column="*",
             source=f"{SYNTH}: {gens} generator switchboards in a bus-tie ring and {n_lc} radial load centres "
                    "(every third one fed through another), the rules of the shipboard reconstruction"),
        dict(sheet="buses", key="*", column="V_min", source=f"{SYNTH}: 0.95 pu band (as the shipboard case)"),
        dict(sheet="buses", key="*", column="V_max", source=f"{SYNTH}: 1.05 pu band (as the shipboard case)"),
        dict(sheet="loads", key="*", column="*",
             source=f"{SYNTH}: shipboard load list cycled, scaled x {scale:.4f} so the total load is "
                    f"20/70 of the installed P_g_max ({total_P:.2f} MW)"),
        dict(sheet="loads", key="*", column="Q_d", source=f"{SYNTH}: Q_d = P_d tan(acos(pf)), pf 0.80-0.90 per load type"),
        dict(sheet="loads", key="*", column="shed_max", source=f"{SYNTH}: 0, no load may be shed"),
        dict(sheet="loads", key="*", column="voll", source=f"{SYNTH}: blank, no load may be shed"),
    ]

    # downstream apparent power after the step, for the cable sizes
    own = {r["bus"]: (STEP_SCALE * r["P_d"], r["Q_d"]) for r in load_rows}
    children: dict[str, list[str]] = {}
    for b, p in parent.items():
        children.setdefault(p, []).append(b)

    def downstream(b: str) -> tuple[float, float]:
        P, Q = own.get(b, (0.0, 0.0))
        for ch in children.get(b, []):
            cp, cq = downstream(ch)
            P, Q = P + cp, Q + cq
        return P, Q

    line_rows: list[dict[str, Any]] = []

    def add_line(fb: str, tb: str, size: str, runs: int, km: float, note: str) -> None:
        lid = f"L{len(line_rows) + 1}"
        rec, p = _cable(size, runs, km)
        line_rows.append(dict(line=lid, from_bus=fb, to_bus=tb, notes=note, **rec))
        prov.extend(dict(sheet="lines", key=lid, column=col, source=src) for col, src in p.items())

    ties = [] if gens == 1 else ([(0, 1)] if gens == 2 else [(g, (g + 1) % gens) for g in range(gens)])
    for n, (a, b) in enumerate(ties):
        add_line(str(a + 1), str(b + 1), "3x240", 2, TIE_KM[n % len(TIE_KM)], "bus tie between switchboards")
    n_feed = n_sub = 0
    for j in range(n_lc):
        bus = str(gens + j + 1)
        size, runs = _size_for(math.hypot(*downstream(bus)))
        if int(parent[bus]) > gens:
            km, note = SUB_KM[n_sub % len(SUB_KM)], "sub-feeder through a load centre"
            n_sub += 1
        else:
            km, note = FEEDER_KM[n_feed % len(FEEDER_KM)], "radial feeder from a switchboard"
            n_feed += 1
        add_line(parent[bus], bus, size, runs, km, note)
    prov += [dict(sheet="lines", key="*", column=col,
                  source=f"{SYNTH}: ring of bus ties between the switchboards, radial feeders to the load centres")
             for col in ("line", "from_bus", "to_bus")]
    prov += [dict(sheet="lines", key="*", column=col, source=f"{SYNTH}: cables, no transformers, no MVA ratings")
             for col in ("tap", "shift", "S_ij_max")]

    kappa = KAPPA_SHIP * sum(r["D"] for r in gen_rows) / D_SHIP
    system = dict(S_base=S_BASE, V_base=V_BASE, f_nom=F_NOM, T=float(horizon), dt_D=DT_D, dt_S=float(dt_S),
                  S=10, H=10, kappa=kappa, load_scale=1.0, solver="clarabel", solver_method="ipm", agc_K_I=1.0)
    prov += [dict(sheet="system", key=k, column="value", source=f"{SYNTH}: {src}") for k, src in (
        ("S_base", "10 MVA, as the shipboard case"), ("V_base", "13.8 kV MVAC, as the shipboard case"),
        ("f_nom", "60 Hz (paper Sec. II-B)"), ("T", f"{horizon:g} s horizon asked for"),
        ("dt_D", "0.05 s (paper Sec. IV)"), ("dt_S", f"{dt_S:g} s set-point interval (paper Sec. IV: 2.5 s)"),
        ("solver", "clarabel, as the shipboard case (docs/performance.md)"),
        ("S", "10 loss segments, as the shipboard case"), ("H", "10 cost segments, as the shipboard case"),
        ("kappa", f"20 x sum(D) / 80 = {kappa:g}: the shipboard case's penalty per unit of total damping, so "
                  "restoring the frequency pays as it does there"), ("load_scale", "1.0 (not calibrated)"),
        ("theta_bar", "blank = per-line domain from the flows (docs/decisions.md)"),
        ("theta_bar_margin", "default 3 (docs/decisions.md)"),
        ("loss_penalty", "blank = the lowest marginal cost, raised where inexact (docs/decisions.md)"),
        ("loss_terms", "theta, the paper's loss g theta^2 (Eq. 8)"), ("S_sides", "default 16 (no S_ij_max given)"),
        ("fast_grid", "default network: the paper's every-step network (docs/decisions.md)"),
        ("discretization", "default implicit: backward Euler, as the paper's table is computed"),
        ("agc_K_I", "1.0, uncalibrated placeholder"), ("agc_K_P", "0, pure integral AGC"),
        ("agc_beta", "blank = sum(D + 1/R)"), ("agc_T_sample", "0, continuous integrator"),
        ("f_min", "blank: no nadir limit (no contingencies)"), ("rocof_max", "blank: no RoCoF limit"),
        ("rocof_window", "default 0.5 s"), ("qss_band", "blank: no quasi-steady band"), ("qss_time", "blank"),
        ("ufls_delay", "default 0.1 s"), ("security_penalty", "default 10000 $/Hz"),
        ("security_lp", "default fine: the exact step at dt_D / 2 on the reduced grid for the security LP alone"))]
    prov += [dict(sheet="events", key="step", column="*",
                  source=f"{SYNTH}: paper Sec. IV-B event, every active load +40 % at t = 2.5 s"),
             dict(sheet="agc", key="*", column="*", source=f"{SYNTH}: swing-bus AGC on unit 1, as the shipboard case")]
    return {
        "system": system,
        "buses": bus_rows,
        "lines": line_rows,
        "loads": load_rows,
        "generators": gen_rows,
        "events": [dict(event="step", t=STEP_T, load_id="*", scale_P=STEP_SCALE, scale_Q=1.0,
                        notes="paper Sec. IV-B: all active loads +40 % at t = 2.5 s")] if horizon > STEP_T else [],
        "agc": [dict(gen=r["gen"], alpha=1.0 if n == 0 else 0.0) for n, r in enumerate(gen_rows)],
        "provenance": prov,
    }


def synth_case(buses: int, gens: int, horizon: float = 7.5, dt_S: float = DT_S) -> Case:
    """The synthetic case, read and validated like a workbook (raises WorkbookError if invalid)."""
    return case_from_records(synth_records(buses, gens, horizon, dt_S), name=f"synth-{buses}bus-{gens}gen")


def write_synth(path: str | os.PathLike, buses: int, gens: int, horizon: float = 7.5, dt_S: float = DT_S,
                overwrite: bool = False) -> Path:
    """Write the synthetic case as a workbook (never over an existing file unless ``overwrite``)."""
    return write_case(synth_case(buses, gens, horizon, dt_S), path, overwrite=overwrite)
