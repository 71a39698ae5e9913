"""A Case as the simulator's inputs (per-unit arrays), and the t0 operating point from an LP.

Kept apart from the rest of :mod:`mgdispatch.sim`, which knows nothing of workbooks or Pyomo.
"""
from __future__ import annotations

import numpy as np

from ..data.case import Case
from ..data.profiles import change_times, contingency_loads, profile_from_events, tol
from .control import AGCSettings, SetpointSchedule
from .machines import InitialState, SimMachines, initialize
from .network import LoadProfile, SimNetwork
from .storage import SimStorage, StorageSchedule
from .ufls import UFLSStage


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
        avr_K=G["avr_K"].to_numpy(float), avr_T=G["avr_T"].to_numpy(float), E_min=G["E_min"].to_numpy(float),
        E_max=G["E_max"].to_numpy(float),
        deadband=G["deadband"].to_numpy(float) / 1000.0 / float(case.settings["f_nom"]),
        ramp=G["ramp_rate"].to_numpy(float) / S_base,
    )


def load_profile(case: Case, contingency=None, also=()) -> LoadProfile:
    """Bus loads (pu) at t0 and at every instant they change (``data.profiles.change_times``): after each
    event of the workbook, and in the scenario of ``contingency`` (a row of the contingencies sheet) at its
    step or every edge of its pulses (the same loads the LP sees); ``also``: more instants to start a
    row at (inside the horizon)."""
    S_base = case.settings["S_base"]
    T = float(case.settings["T"])
    times = np.array(sorted({*change_times(case, contingency), *(float(t) for t in also if t < T)}))
    P, Q = contingency_loads(case, contingency, times)
    P, Q = P.to_numpy() / S_base, Q.to_numpy() / S_base
    return LoadProfile(P0=P[0], Q0=Q[0], events=[(float(times[i]), P[i], Q[i]) for i in range(1, len(times))])


def ufls_named(case: Case, cell) -> np.ndarray:
    """Per load (case.loads order): whether a ``ufls`` row's ``loads`` cell names it ("*" = every load)."""
    from ..data.validate import EVERY_LOAD, ufls_loads

    names = set(ufls_loads(cell))
    return np.array([EVERY_LOAD in names or str(i) in names for i in case.loads.index], dtype=bool)


def scheduled_loads(case: Case, contingency=None, shed_mw: dict[str, float] | None = None,
                    t_shed: float | None = None):
    """``at(t) -> (P, Q)`` per load [MW, MVAr, case.loads order]: the scenario's schedule (the contingency's
    row, None: the base case; load_scale included), less the LP's preferential trip ``shed_mw`` from
    ``t_shed`` on (its Q at the load's Q_d / P_d), never below 0 MW: what an under-frequency relay stage
    finds connected at t."""
    model = profile_from_events(case, contingency)
    eps = tol(case)
    ids = [str(k) for k in case.loads.index]
    P_d, Q_d = case.loads["P_d"].to_numpy(float), case.loads["Q_d"].to_numpy(float)
    cut_P = np.array([float((shed_mw or {}).get(i, 0.0)) for i in ids])
    cut_Q = cut_P * np.divide(Q_d, P_d, out=np.zeros_like(Q_d), where=P_d != 0)

    def at(t: float) -> tuple[np.ndarray, np.ndarray]:
        P, Q = model.loads(case, np.array([float(t)]), eps)
        P, Q = P[0], Q[0]
        if t_shed is not None and t >= t_shed - eps and cut_P.any():
            left = np.maximum(P - cut_P, 0.0)
            Q = Q - cut_Q * np.divide(P - left, cut_P, out=np.zeros_like(P), where=cut_P > 0)
            P = left
        return P, Q
    return at


def ufls_stages(case: Case, contingency=None, shed_mw: dict[str, float] | None = None,
                t_shed: float | None = None) -> list[UFLSStage]:
    """The ``ufls`` sheet's stages in service as the simulator's relays, in the scenario of
    ``contingency`` (a row of the contingencies sheet, None: the base case) with the LP's preferential
    trip ``shed_mw`` from ``t_shed`` (scheduled_loads): each removes, while operated, its fraction of
    the named loads as connected at each instant, per bus in pu."""
    from ..data.load_model import loads_per_bus

    U = case.ufls
    if not len(U):
        return []
    at = scheduled_loads(case, contingency, shed_mw, t_shed)
    S_base = float(case.settings["S_base"])
    out = []
    for sid, row in U.iterrows():
        mask = ufls_named(case, row["loads"])
        share = float(row["fraction"]) * mask / S_base

        def shed(t, share=share):
            P, Q = at(t)
            Pb, Qb = loads_per_bus(case, (share * P)[None, :], (share * Q)[None, :])
            return Pb[0], Qb[0]
        out.append(UFLSStage(str(sid), float(row["f_threshold"]), float(row["delay"]), shed,
                             tuple(str(i) for i, m in zip(case.loads.index, mask) if m)))
    return out


def agc_settings(case: Case) -> AGCSettings:
    """Participation factors from the agc sheet (generators not listed take 0) and the system gains."""
    s = case.settings
    alpha = np.array([float(case.agc["alpha"].get(g, 0.0)) if len(case.agc) else 0.0 for g in case.generators.index])
    if not len(case.agc):
        alpha = np.full(len(case.generators), 1.0 / len(case.generators))
    return AGCSettings(alpha=alpha, K_I=float(s["agc_K_I"]), K_P=float(s["agc_K_P"]), beta=s.get("agc_beta"),
                       T_sample=float(s["agc_T_sample"]))


def storage(case: Case, net: SimNetwork | None = None) -> SimStorage | None:
    """The in-service rows of the storage sheet (``case.storage``) on the system base, or None when
    there are none: powers MW / S_base, ``E_max`` MWh * 3600 / S_base [pu s], the shares and
    gains as they are (``K_b`` [pu], ``M_b`` [pu s] are on the system base already).  ``bus`` is
    the position in ``net.bus_ids`` (default: :func:`network`'s order, the buses sheet's)."""
    B = case.storage
    if not len(B):
        return None
    S_base = float(case.settings["S_base"])
    buses = list(net.bus_ids) if net is not None else [str(b) for b in case.buses.index]
    pos = {b: i for i, b in enumerate(buses)}
    missing = [str(b) for b in B["bus"] if str(b) not in pos]
    if missing:
        raise ValueError(f"storage: bus(es) {missing} not in the network's buses")
    col = {c: B[c].to_numpy(float) for c in ("P_dis_max", "P_ch_max", "E_max", "SoC_min", "SoC_max",
                                              "SoC_0", "eta_ch", "eta_dis", "tau_b", "K_b", "M_b")}
    return SimStorage(
        ids=[str(b) for b in B.index], bus=np.array([pos[str(b)] for b in B["bus"]], dtype=int),
        P_dis_max=col["P_dis_max"] / S_base, P_ch_max=col["P_ch_max"] / S_base,
        E_max=col["E_max"] * 3600.0 / S_base,
        **{c: col[c] for c in ("SoC_min", "SoC_max", "SoC_0", "eta_ch", "eta_dis", "tau_b", "K_b", "M_b")})


def storage_schedule(case: Case, table) -> StorageSchedule:
    """The batteries' set-points from an LP's storage table (a DataFrame indexed by (``storage``,
    ``t``), ``t`` in seconds on the fast grid like ``Results.gen``'s, column ``P_b_r`` in pu): the
    value at each set-point interval's start, every ``dt_S / dt_D`` fast steps (as
    :func:`lp_schedule` takes the generators'), columns in the order of :func:`storage`.
    ValueError if an in-service battery has no rows or a set-point is missing."""
    ids = [str(b) for b in case.storage.index]
    per = int(round(case.settings["dt_S"] / case.settings["dt_D"]))
    wide = table["P_b_r"].unstack("storage")
    wide.columns = [str(c) for c in wide.columns]
    absent = [b for b in ids if b not in wide.columns]
    if absent:
        raise ValueError(f"storage_schedule: no rows for battery(ies) {absent} in the storage table")
    P_b_r = wide.sort_index()[ids].to_numpy(float)[::per].copy()
    if not np.all(np.isfinite(P_b_r)):
        raise ValueError("storage_schedule: a set-point P_b_r is missing at an interval start")
    starts = np.arange(len(P_b_r)) * float(case.settings["dt_S"])
    return StorageSchedule(times=starts, P_b_r=P_b_r.reshape(len(starts), len(ids)))


def _storage_t0_injection(case: Case, results, net: SimNetwork):
    """Per bus the batteries' injection ``P_b`` at t0 from ``results.storage`` (pu), or None when
    the results carry no storage table (or an empty one)."""
    table = getattr(results, "storage", None)
    if table is None or not len(table):
        return None
    st = storage(case, net)
    if st is None:
        return None
    P0 = table["P_b"].xs(0.0, level="t")
    P0.index = [str(b) for b in P0.index]
    absent = [b for b in st.ids if b not in P0.index]
    if absent:
        raise ValueError(f"initial_state: no t0 row for battery(ies) {absent} in results.storage")
    return st.bus_injection(P0.loc[st.ids].to_numpy(float), net.n_bus)


def initial_state(case: Case, results, net: SimNetwork | None = None, mach: SimMachines | None = None,
                  loads0=None) -> InitialState:
    """The t0 equilibrium of the simulator from an LP solution: generator P_e and terminal voltages
    1 + dV from the LP at t0, the reference generator's bus as slack (it absorbs the difference
    between the LP's linearized losses and the AC losses).  If ``results`` has a non-empty
    ``storage`` table, the batteries' t0 injections ``P_b`` enter the t0 power flow
    (``initialize(..., P_inj0=...)``); results without one (or without the attribute) give the
    power flow without storage, as before.  ``loads0 = (P0, Q0)``: the bus loads at t0 [pu, the
    network's bus order] instead of the workbook's (a load profile's, :mod:`mgdispatch.studies.mpc.loop`)."""
    net = net or network(case)
    mach = mach or machines(case)
    gen0 = results.gen.xs(0.0, level="t")
    bus0 = results.bus.xs(0.0, level="t")
    if loads0 is None:
        prof = load_profile(case)
        loads0 = (prof.P0, prof.Q0)
    P0, Q0 = loads0
    gens = list(case.generators.index)
    P_e = gen0.loc[gens, "P_e"].to_numpy(float)
    V_gen = np.array([1.0 + bus0.loc[case.generators.loc[g, "bus"], "dV"] for g in gens])
    P_inj0 = _storage_t0_injection(case, results, net)
    return initialize(net, mach, P0, Q0, P_e, V_gen, slack_gen=gens.index(case.ref_gen),
                      P_inj0=P_inj0)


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
