"""A Case as the simulator's inputs (per-unit arrays), and the t0 operating point from an LP.

Kept apart from the rest of :mod:`mgdispatch.sim`, which knows nothing of workbooks or Pyomo.
"""
from __future__ import annotations

import numpy as np

from ..data.case import Case
from ..data.profiles import bus_loads, event_times
from .control import AGCSettings, SetpointSchedule
from .machines import InitialState, SimMachines, initialize
from .network import LoadProfile, SimNetwork


def network(case: Case) -> SimNetwork:
    """The lines sheet's Pi models with their transformers (tap, shift in degrees -> radians) and
    the buses sheet's shunts, ``y_sh = (G_s + j B_s) / S_base`` (MATPOWER's GS, BS convention)."""
    buses = [str(b) for b in case.buses.index]
    pos = {b: i for i, b in enumerate(buses)}
    L, B = case.lines, case.buses
    S_base = float(case.settings["S_base"])
    return SimNetwork(
        bus_ids=buses,
        from_idx=np.array([pos[b] for b in L["from_bus"]], dtype=int),
        to_idx=np.array([pos[b] for b in L["to_bus"]], dtype=int),
        r=L["r"].to_numpy(float), x=L["x"].to_numpy(float), b_sh=L["b_sh"].to_numpy(float),
        tap=L["tap"].to_numpy(float), shift=np.deg2rad(L["shift"].to_numpy(float)),
        y_sh=(B["G_s"].to_numpy(float) + 1j * B["B_s"].to_numpy(float)) / S_base,
    )


def machines(case: Case) -> SimMachines:
    G = case.generators
    pos = {b: i for i, b in enumerate(case.buses.index)}
    S_base = case.settings["S_base"]
    return SimMachines(
        gen_ids=[str(g) for g in G.index],
        bus_idx=np.array([pos[b] for b in G["bus"]], dtype=int),
        X_g=G["X_g"].to_numpy(float), M=G["M"].to_numpy(float), D=G["D"].to_numpy(float),
        tau=G["tau"].to_numpy(float), inv_R=G["inv_R"].to_numpy(float),
        P_min=G["P_g_min"].to_numpy(float) / S_base, P_max=G["P_g_max"].to_numpy(float) / S_base,
    )


def load_profile(case: Case) -> LoadProfile:
    """Bus loads (pu) at t0 and after each event of the workbook (the same profile the LP sees)."""
    S_base = case.settings["S_base"]
    times = np.array([0.0] + [t for t in event_times(case) if t > 0.0])
    P, Q = bus_loads(case, times)
    P, Q = P.to_numpy() / S_base, Q.to_numpy() / S_base
    events = [(float(times[i]), P[i], Q[i]) for i in range(1, len(times))]
    return LoadProfile(P0=P[0], Q0=Q[0], events=events)


def agc_settings(case: Case) -> AGCSettings:
    """Participation factors from the agc sheet (generators not listed take 0) and the system gains."""
    s = case.settings
    alpha = np.array([float(case.agc["alpha"].get(g, 0.0)) if len(case.agc) else 0.0 for g in case.generators.index])
    if not len(case.agc):
        alpha = np.full(len(case.generators), 1.0 / len(case.generators))
    return AGCSettings(alpha=alpha, K_I=float(s["agc_K_I"]), K_P=float(s["agc_K_P"]), beta=s.get("agc_beta"),
                       T_sample=float(s["agc_T_sample"]))


def initial_state(case: Case, results, net: SimNetwork | None = None, mach: SimMachines | None = None) -> InitialState:
    """The t0 equilibrium of the simulator from an LP solution: generator P_e and terminal voltages
    1 + dV from the LP at t0, the reference generator's bus as slack (it absorbs the difference
    between the LP's linearized losses and the AC losses)."""
    net = net or network(case)
    mach = mach or machines(case)
    gen0 = results.gen.xs(0.0, level="t")
    bus0 = results.bus.xs(0.0, level="t")
    prof = load_profile(case)
    gens = list(case.generators.index)
    P_e = gen0.loc[gens, "P_e"].to_numpy(float)
    V_gen = np.array([1.0 + bus0.loc[case.generators.loc[g, "bus"], "dV"] for g in gens])
    return initialize(net, mach, prof.P0, prof.Q0, P_e, V_gen, slack_gen=gens.index(case.ref_gen))


def lp_schedule(case: Case, gen, init: InitialState, trip: tuple[float, str] | None = None) -> SetpointSchedule:
    """The set-points of an LP's fast-grid gen table (``Results.gen``, or a contingency scenario's
    merged one: a tripped unit has no rows after its trip, its set-point reads 0) per interval of T^S,
    with the reference unit's t0 loss mismatch added (it absorbs the difference between the LP's
    linearized losses and the AC losses, :func:`initial_state`).  Where ``trip = (t, gen)`` trips the
    reference unit, the first unit left takes the mismatch in the intervals that start at or after t."""
    gens = list(case.generators.index)
    per = int(round(case.settings["dt_S"] / case.settings["dt_D"]))
    P_r = gen["P_r"].unstack("gen").reindex(columns=gens).fillna(0.0).to_numpy()[::per].copy()
    starts = np.arange(len(P_r)) * float(case.settings["dt_S"])
    after = np.zeros(len(P_r), dtype=bool)
    if trip is not None and trip[1] == case.ref_gen:
        after = starts >= trip[0] - 1e-9
        P_r[after, next(j for j, g in enumerate(gens) if g != trip[1])] += init.slack_mismatch
    P_r[~after, gens.index(case.ref_gen)] += init.slack_mismatch
    return SetpointSchedule(times=starts, P_r=P_r)
