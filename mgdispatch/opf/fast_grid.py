"""The reduced fast grid (``ModelOptions(fast_grid="reduced")``, docs/model.md "The reduced fast
grid", docs/decisions.md): the network on a few steps, the machines on every step.

In the paper's formulation every fast step t of T^D carries the whole linearized network (Eqs.
(3)-(17)); the frequency dynamics (21b)-(21d) only read each machine's electrical output P^e.  Here
the network is stated on the *network steps* T^N (the first step, the steps on both sides of every load
change and of the onset of shedding, and the last step of each set-point interval, so the final state
too), and on every other step t (the set
T^R) P^e is the network's own linear response to the machines' angles and the buses' injections
around the next network step a(t) (its *anchor*):

    P^e_g,t = P^e_g,a + sum_h K_gh (delta_h,t - delta_h,a)
              + sum_i LP_gi (P^inj_i,t - P^inj_i,a) + sum_i LQ_gi (Q^inj_i,t - Q^inj_i,a)       (R1)

with P^inj = -P^d (+ a battery's P_b, + a shed load), Q^inj = -Q^d (+ a shed load's Q).  K, LP and
LQ are the sensitivities of Eq. (16)'s P^e to delta and to the injections through the balances
(14)-(15) with the flows (3)-(4), at constant EMF dE (the classical machine's, Eq. (16)): exact for
the network's linear part.  What (R1) does not carry is the change of the losses (10) between t and
its anchor (they are the anchor's), and the limits (5)-(7), (6S) and Q's (17) between network steps.

:func:`reduce_fast_grid` adds the sets and the sensitivities to a model data dict
(:func:`mgdispatch.opf.params.to_pyomo_data`, a contingency scenario's
:func:`mgdispatch.opf.security.scenario_data`).
"""
from __future__ import annotations

import numpy as np

#: a sensitivity below this (relative to the largest of its matrix) is dropped: round-off of the solve
DROP = 1e-10


def network_steps(TD: list[int], ts_of: dict, P_d: dict, Q_d: dict, buses: list,
                  also: tuple[int, ...] = ()) -> list[int]:
    """T^N: the first step, both steps around every change of the loads (the last before it and the
    first after it, so that no step anchors across a change: its frozen losses are of its own loads),
    the last step of each set-point interval (the last step of T^D among them), and around each step
    of ``also`` (where shedding starts, Eq. (S1))."""
    out = {TD[0], TD[-1]}
    present = set(TD)
    for prev, k in zip(TD, TD[1:]):
        if ts_of[k] != ts_of[prev]:
            out.add(prev)
        if any(P_d[i, k] != P_d[i, prev] or Q_d[i, k] != Q_d[i, prev] for i in buses):
            out |= {prev, k}
    for k in also:
        out |= {j for j in (k - 1, k) if j in present}
    return sorted(out)


def anchors(TD: list[int], TN: list[int]) -> dict[int, int]:
    """a(t) for t in T^R = T^D - T^N: the next network step (each interval ends with one)."""
    out, nxt = {}, None
    net = set(TN)
    for k in reversed(TD):
        if k in net:
            nxt = k
        else:
            out[k] = nxt
    return out


def sensitivities(d: dict, gens: list, buses: list, p_buses: list, q_buses: list):
    """K (G x G), LP (G x p_buses), LQ (G x q_buses) of (R1) from the data dict ``d`` (values unwrapped).

    The balances' linear part in x = (theta, dV) is J x + B_delta delta + E_P P^inj + E_Q Q^inj
    (+ constants) = 0; with dE constant, dx = -J^-1 (B_delta d(delta) + E_P dP^inj + E_Q dQ^inj) and
    dP^e_g = (d(delta)_g - d(theta)_bus(g)) / X_g."""
    n = len(buses)
    pos = {b: k for k, b in enumerate(buses)}
    J = np.zeros((2 * n, 2 * n))  # rows: P balance of bus i (i), Q balance (n + i); columns theta_i, dV_i
    th, dv = (lambda i: pos[i]), (lambda i: n + pos[i])
    for e in d["E"]:
        i, j = d["from_bus"][e], d["to_bus"][e]
        g, b, sh, tap = d["g_ij"][e], d["b_ij"][e], d["b_sh"][e], d["tap"][e]
        # the residual is made - P^d - (flows out of the bus); P_ij at i, P_ji at j (model.add_line_flows)
        for row, coefs in ((i, {dv(i): g / tap, dv(j): -g, th(i): -b, th(j): b}),
                           (j, {dv(i): -g / tap, dv(j): g, th(i): b, th(j): -b})):
            for col, c in coefs.items():
                J[pos[row], col] -= c
        for row, coefs in ((i, {dv(i): -(2 * sh + b) / tap, dv(j): b, th(i): -g, th(j): g}),
                           (j, {dv(i): b / tap, dv(j): -(2 * sh + b), th(i): g, th(j): -g})):
            for col, c in coefs.items():
                J[n + pos[row], col] -= c
    for i in buses:  # a shunt draws G_s (1 + 2 dV) and injects B_s (1 + 2 dV) (model.add_nodal_balances)
        J[pos[i], dv(i)] -= 2.0 * d["G_s"][i]
        J[n + pos[i], dv(i)] += 2.0 * d["B_s"][i]
    B_delta = np.zeros((2 * n, len(gens)))
    for k, g in enumerate(gens):  # P^e = (delta - theta_i) / X_g, Q^e = (dE - dV_i) / X_g
        i, x = d["bus"][g], d["X_g"][g]
        J[pos[i], th(i)] -= 1.0 / x
        J[n + pos[i], dv(i)] -= 1.0 / x
        B_delta[pos[i], k] = 1.0 / x
    E = np.zeros((2 * n, len(p_buses) + len(q_buses)))
    for k, i in enumerate(p_buses):
        E[pos[i], k] = 1.0
    for k, i in enumerate(q_buses):
        E[n + pos[i], len(p_buses) + k] = 1.0
    sel = np.array([pos[d["bus"][g]] for g in gens], dtype=int)
    inv_x = np.array([1.0 / d["X_g"][g] for g in gens])
    try:
        rows = np.linalg.solve(J.T, np.eye(2 * n)[:, sel]).T  # the rows of J^-1 at the machines' theta: G x 2n
    except np.linalg.LinAlgError:
        raise ValueError("fast_grid = reduced: the linearized network has no unique solution for the machines' "
                         "angles (a bus or island that reaches no machine, or reactances that cancel); set "
                         "system.fast_grid to network") from None
    K = inv_x[:, None] * (np.eye(len(gens)) + rows @ B_delta)  # d(delta) - d(theta) = d(delta) + rows (B d(delta) + E d(inj))
    L = inv_x[:, None] * (rows @ E)
    return K, L[:, :len(p_buses)], L[:, len(p_buses):]


def _sparse(M: np.ndarray, rows: list, cols: list) -> dict:
    if not M.size:
        return {}
    tol = DROP * max(float(np.abs(M).max()), 1.0)
    return {(rows[a], cols[b]): float(M[a, b]) for a in range(M.shape[0]) for b in range(M.shape[1])
            if abs(M[a, b]) > tol}


def load_jumps(TD: list[int], P_d: dict, Q_d: dict, buses: list, also: tuple[int, ...] = ()) -> list[int]:
    """The steps k whose loads differ from step k - 1's (and the steps of ``also``: where shedding starts):
    where the trapezoidal rule reads P^e just before the step (model.add_swing_dynamics, Eq. (R2))."""
    out = {k for prev, k in zip(TD, TD[1:])
           if any(P_d[i, k] != P_d[i, prev] or Q_d[i, k] != Q_d[i, prev] for i in buses)}
    return sorted(out | {k for k in also if k in set(TD[1:])})


def reduce_fast_grid(data: dict, all_load_buses: bool = False, reduce: bool = True) -> dict:
    """Add T^N, T^R, the anchors and (R1)'s sensitivities to a model data dict ``{None: {...}}`` (in
    place; returned).  The buses whose injections (R1) follows: those whose P^d (Q^d) changes over
    the horizon, with a battery or a sheddable load; ``all_load_buses`` (a re-solve engine, whose loads
    change after the build) every bus.  Recomputed from the dict's own sets, so a contingency
    scenario's data (its steps, its machines) gets its own.  With ``reduce=False`` only the
    sensitivities and the load jumps (what the trapezoidal rule's Eq. (R2) reads; the network on every step)."""
    d = data[None]
    val = lambda name: d[name][None]  # noqa: E731  a set or scalar, unwrapped
    TD, buses, gens = list(val("TD")), list(val("N")), list(val("G"))
    P_d, Q_d = d["P_d"], d["Q_d"]
    shed_from = (int(d["shed_from"][None]),) if val("L_shed") and "shed_from" in d else ()
    TN = network_steps(TD, d["ts_of"], P_d, Q_d, buses, also=shed_from) if reduce else TD
    anchor = anchors(TD, TN)
    if all_load_buses:
        p_buses = q_buses = buses
    else:
        first = TD[0]
        varies = lambda D, i: any(D[i, k] != D[i, first] for k in TD)  # noqa: E731
        extra = {d["bus_b"][b] for b in val("B")} | {d["shed_bus"][s] for s in val("L_shed")}
        p_buses = [i for i in buses if varies(P_d, i) or i in extra]
        q_buses = [i for i in buses if varies(Q_d, i) or i in {d["shed_bus"][s] for s in val("L_shed")}]
    plain = {name: (v[None] if isinstance(v, dict) and set(v) == {None} else v) for name, v in d.items()}
    K, LP, LQ = sensitivities(plain, gens, buses, p_buses, q_buses)
    weight = {a: 1 for a in TN}  # the fast steps a network step's losses stand for (Eq. (21a)'s loss weight)
    for a in anchor.values():
        weight[a] += 1
    d.update(N_P={None: p_buses}, N_Q={None: q_buses}, T_jump={None: load_jumps(TD, P_d, Q_d, buses, shed_from)},
             K_fg=_sparse(K, gens, gens), LP_fg=_sparse(LP, gens, p_buses), LQ_fg=_sparse(LQ, gens, q_buses))
    if reduce:
        d.update(TN={None: TN}, TR={None: [k for k in TD if k in anchor]}, anchor=dict(anchor), net_weight=weight)
    return data
