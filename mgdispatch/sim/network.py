"""The AC network of the simulation: Pi-model lines (optionally behind an off-nominal
transformer, MATPOWER's branch model), bus shunts, constant-power loads, the power flow and
the network solve behind the machines at every right-hand-side evaluation (Eqs. (1)-(2)).

:class:`SimNetwork` and :class:`LoadProfile` are inputs; :func:`ac_power_flow` is the full
Newton power flow (the initial state); :class:`NetworkSolver` solves the bus voltages given the
machines' EMFs during the simulation, in a frame rotating with the centre-of-inertia angle.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from ..errors import SimulationError
from ._arrays import TIME_TOL, vec as _vec

logger = logging.getLogger(__name__)

SLACK, PV, PQ = 3, 2, 1
_BUS_CODES = {"slack": SLACK, "ref": SLACK, "pv": PV, "pq": PQ, SLACK: SLACK, PV: PV, PQ: PQ}


@dataclass
class SimNetwork:
    """Buses and branches (Eqs. (1)-(2)): Pi-model lines with series ``y = 1/(r + j x)`` and
    shunt ``j b_sh`` at EACH end, each optionally behind an ideal transformer at its FROM end
    (MATPOWER's branch model), and per-bus shunt admittances.  Indices are 0-based positions
    in ``bus_ids``.

    ``tap`` (default 1) and ``shift`` (radians, default 0): the transformer's off-nominal ratio
    ``a = tap * exp(j shift)``, ``V_i' = V_i / a`` on the line side (the ``j b_sh`` shunts are on
    the line side).  ``y_sh`` (complex pu, default 0): bus shunt, drawing ``conj(y_sh) |V|^2``;
    from MATPOWER's GS, BS: ``y_sh = (GS + j BS) / baseMVA``.  See :meth:`branch_admittances`."""

    bus_ids: list
    from_idx: np.ndarray
    to_idx: np.ndarray
    r: np.ndarray
    x: np.ndarray
    b_sh: np.ndarray
    tap: np.ndarray | None = None
    shift: np.ndarray | None = None
    y_sh: np.ndarray | None = None

    def __post_init__(self):
        self.bus_ids = list(self.bus_ids)
        self.from_idx = _vec(self.from_idx, None, "from_idx", int)
        m = self.from_idx.size
        n = len(self.bus_ids)
        self.to_idx = _vec(self.to_idx, m, "to_idx", int)
        self.r = _vec(self.r, m, "r")
        self.x = _vec(self.x, m, "x")
        self.b_sh = _vec(self.b_sh, m, "b_sh")
        self.tap = np.ones(m) if self.tap is None else _vec(self.tap, m, "tap")
        self.shift = np.zeros(m) if self.shift is None else _vec(self.shift, m, "shift")
        self.y_sh = (np.zeros(n, dtype=complex) if self.y_sh is None
                     else _vec(self.y_sh, n, "y_sh", complex))
        for name, idx in (("from_idx", self.from_idx), ("to_idx", self.to_idx)):
            if idx.size and (idx.min() < 0 or idx.max() >= n):
                raise ValueError(f"SimNetwork.{name}: bus index out of range 0..{n - 1}")
        if np.any(self.from_idx == self.to_idx):
            raise ValueError("SimNetwork: a line connects a bus to itself")
        if np.any(np.hypot(self.r, self.x) == 0):
            raise ValueError("SimNetwork: a line has zero impedance")
        if not np.all(np.isfinite(self.tap) & (self.tap > 0)):
            raise ValueError("SimNetwork.tap: every tap ratio must be finite and > 0")
        if not np.all(np.isfinite(self.shift)):
            raise ValueError("SimNetwork.shift: every phase shift must be finite (radians)")
        if not np.all(np.isfinite(self.y_sh)):
            raise ValueError("SimNetwork.y_sh: every bus shunt admittance must be finite")

    @property
    def n_bus(self) -> int:
        return len(self.bus_ids)

    def branch_admittances(self):
        """``(Y_ff, Y_ft, Y_tf, Y_tt)`` per branch, MATPOWER's model with ``a = tap e^{j shift}``::

            Y_ff = (y + j b_sh) / |a|^2,  Y_ft = -y / conj(a),  Y_tf = -y / a,  Y_tt = y + j b_sh,

        so ``I_f = Y_ff V_f + Y_ft V_t`` and ``I_t = Y_tf V_f + Y_tt V_t``.  Written as
        ``1/conj(a) = e^{j shift}/tap`` and ``1/a = e^{-j shift}/tap``: at tap = 1, shift = 0
        every factor is exactly 1 and the entries are bit-for-bit the plain Pi model's."""
        y = 1.0 / (self.r + 1j * self.x)
        rot = np.exp(1j * self.shift)
        return ((y + 1j * self.b_sh) / self.tap ** 2, -y * rot / self.tap,
                -y * np.conj(rot) / self.tap, y + 1j * self.b_sh)

    def Ybus(self) -> np.ndarray:
        """Dense complex bus admittance matrix: the branches of :meth:`branch_admittances` plus
        ``diag(y_sh)`` (Eqs. (1)-(2)).  Not symmetric when a branch has a phase shift."""
        n, f, t = self.n_bus, self.from_idx, self.to_idx
        Yff, Yft, Ytf, Ytt = self.branch_admittances()
        Y = np.zeros((n, n), dtype=complex)
        np.add.at(Y, (f, f), Yff)
        np.add.at(Y, (t, t), Ytt)
        np.add.at(Y, (f, t), Yft)
        np.add.at(Y, (t, f), Ytf)
        i = np.arange(n)
        Y[i, i] += self.y_sh
        return Y



@dataclass
class LoadProfile:
    """Constant-power bus loads: ``(P0, Q0)`` until the first event; an event ``(t, P, Q)``
    sets the ABSOLUTE bus loads for all times ``>= t``."""

    P0: np.ndarray
    Q0: np.ndarray
    events: list = field(default_factory=list)

    def __post_init__(self):
        self.P0 = _vec(self.P0, None, "P0")
        self.Q0 = _vec(self.Q0, self.P0.size, "Q0")
        ev = [(float(t), _vec(p, self.P0.size, "event P"), _vec(q, self.P0.size, "event Q"))
              for t, p, q in self.events]
        self.events = sorted(ev, key=lambda e: e[0])

    def at(self, t: float):
        """Bus loads (P, Q) in force at time ``t`` (an event at ``t_e`` applies for t >= t_e)."""
        P, Q = self.P0, self.Q0
        for te, pe, qe in self.events:
            if te <= t + TIME_TOL:
                P, Q = pe, qe
            else:
                break
        return P, Q



@dataclass
class PowerFlowResult:
    """Converged AC power flow: complex bus voltages and bus injections (pu)."""

    V: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    iterations: int
    converged: bool
    max_mismatch: float



def line_flows(net: SimNetwork, V: np.ndarray):
    """Complex power entering each branch at its from and to end, ``(S_ij, S_ji)``.

    ``S_ij = V_i conj(Y_ff V_i + Y_ft V_j)``, ``S_ji = V_j conj(Y_tf V_i + Y_tt V_j)``
    (:meth:`SimNetwork.branch_admittances`), computed on the line side of the ideal transformer,
    ``V_i' = V_i / a``: ``S_ij = V_i' conj(I_ij')`` with the Pi model's ``I_ij' = (V_i' - V_j) y
    + j b_sh V_i'`` (the ideal transformer carries power unchanged).  With tap = 1, shift = 0,
    Re/Im of ``S_ij`` are Eqs. (1)-(2): ``P_ij = V_i^2 g - V_i V_j (g cos + b sin)``,
    ``Q_ij = -V_i^2 (b + b_sh) + V_i V_j (b cos - g sin)``.  ``S_ij + S_ji`` is the branch loss;
    bus shunts (``y_sh``) are not branches: a bus injection is the sum of the flows leaving it
    plus its shunt's ``conj(y_sh) |V|^2``."""
    f, t = net.from_idx, net.to_idx
    y = 1.0 / (net.r + 1j * net.x)
    Vf = V[f] * np.exp(-1j * net.shift) / net.tap      # V_i / a, exact when a = 1
    I_f = (Vf - V[t]) * y + 1j * net.b_sh * Vf          # line-side current at the from end
    I_t = (V[t] - Vf) * y + 1j * net.b_sh * V[t]
    return Vf * np.conj(I_f), V[t] * np.conj(I_t)


def _dS_dV_polar(Y, V, I):
    """Derivatives of ``S = V conj(Y V)`` w.r.t. angle and magnitude (dense)."""
    Vn = V / np.abs(V)
    dS_dVa = 1j * V[:, None] * np.conj(np.diag(I) - Y * V[None, :])
    dS_dVm = V[:, None] * np.conj(Y * Vn[None, :]) + np.diag(np.conj(I) * Vn)
    return dS_dVa, dS_dVm


def _parse_bus_type(bus_type, n):
    try:
        codes = np.array([_BUS_CODES[b.lower() if isinstance(b, str) else int(b)]
                          for b in bus_type])
    except KeyError as exc:
        raise ValueError(f"unknown bus type {exc}; use 'slack', 'PV' or 'PQ'") from None
    if codes.size != n:
        raise ValueError(f"bus_type: expected {n} entries, got {codes.size}")
    if not np.any(codes == SLACK):
        raise ValueError("ac_power_flow needs at least one slack bus")
    return codes


def ac_power_flow(net: SimNetwork, P_spec, Q_spec, V_spec, bus_type, *, V0=None,
                  tol: float = 1e-10, max_iter: int = 30,
                  raise_on_fail: bool = True) -> PowerFlowResult:
    """Full nonlinear AC power flow (Newton-Raphson, polar) on ``net.Ybus()``: the Pi model of
    Eqs. (1)-(2) with the branches' transformers and the bus shunts (the Jacobian is the general
    one of ``S = V conj(Y V)``, valid for a non-symmetric Y).

    ``P_spec, Q_spec``: net injections per bus (generation minus load, pu); ``V_spec``: voltage
    magnitude of slack and PV buses; ``bus_type``: per bus 'slack' | 'PV' | 'PQ' (or MATPOWER
    codes 3/2/1).  Bus shunts are network elements (in ``Ybus``), not part of ``P_spec, Q_spec``
    nor of the returned bus injections ``P, Q``.  Slack angles are 0.  Converged when every P
    (non-slack) and Q (PQ) mismatch is below ``tol`` pu.  Raises :class:`SimulationError` if it
    does not converge (unless ``raise_on_fail=False``, then ``converged`` is False)."""
    n = net.n_bus
    codes = _parse_bus_type(bus_type, n)
    Sspec = _vec(P_spec, n, "P_spec") + 1j * _vec(Q_spec, n, "Q_spec")
    Vs = _vec(V_spec, n, "V_spec")
    Y = net.Ybus()
    pvpq, pq = np.flatnonzero(codes != SLACK), np.flatnonzero(codes == PQ)
    Vm = np.where(codes == PQ, 1.0, Vs)
    Va = np.zeros(n)
    if V0 is not None:
        V0 = _vec(V0, n, "V0", complex)
        Vm[pq], Va[pvpq] = np.abs(V0[pq]), np.angle(V0[pvpq])
    err, it = np.inf, 0
    for it in range(max_iter + 1):
        V = Vm * np.exp(1j * Va)
        I = Y @ V
        mis = V * np.conj(I) - Sspec
        F = np.concatenate([mis.real[pvpq], mis.imag[pq]])
        err = float(np.max(np.abs(F))) if F.size else 0.0
        if err < tol or not np.isfinite(err) or it == max_iter:
            break
        dVa, dVm = _dS_dV_polar(Y, V, I)
        J = np.block([[dVa.real[np.ix_(pvpq, pvpq)], dVm.real[np.ix_(pvpq, pq)]],
                      [dVa.imag[np.ix_(pq, pvpq)], dVm.imag[np.ix_(pq, pq)]]])
        try:
            dx = np.linalg.solve(J, -F)
        except np.linalg.LinAlgError:
            err = np.inf
            break
        Va[pvpq] += dx[:pvpq.size]
        Vm[pq] += dx[pvpq.size:]
    converged = bool(err < tol)
    S = V * np.conj(Y @ V)
    if not converged:
        msg = f"AC power flow did not converge (max mismatch {err:.3g} pu after {it} iterations)"
        if raise_on_fail:
            raise SimulationError(msg)
        logger.warning(msg)
    logger.debug("power flow: %d iterations, mismatch %.2e", it, err)
    return PowerFlowResult(V=V, P=S.real, Q=S.imag, iterations=it, converged=converged,
                           max_mismatch=err)




class NetworkSolver:
    """Bus voltages given the EMFs ``E_g`` behind ``j X_g`` and constant-power loads.

    Current balance at every bus (rectangular, all buses unknown)::

        F(V) = Y_aug V - I_src + conj(S_L / V) = 0,
        Y_aug = Ybus + sum_g 1/(j X_g) at bus(g),   I_src = sum_g E_g/(j X_g) at bus(g),

    ``Ybus`` with the branches' transformers and the bus shunts (constant admittances).

    Newton with a reused inverse Jacobian (chord steps), refreshed when convergence slows;
    warm-started from the last solution.  :meth:`set_online` disconnects machines (a trip): their
    ``1/(j X_g)`` leaves ``Y_aug`` and their EMF leaves ``I_src``; :meth:`set_injection` adds
    constant-power active injections (batteries) to the loads of :meth:`set_load`."""

    def __init__(self, net, machines, V0, phi0=0.0, tol=1e-11, max_iter=30):
        n = net.n_bus
        self.n, self.tol, self.max_iter = n, tol, max_iter
        self.yg = 1.0 / (1j * machines.X_g)
        self._Ybus = net.Ybus()
        self._C = machines.incidence(n)
        self.online = np.ones(machines.n_gen, dtype=bool)
        self._assemble(self.yg)
        self.V = np.asarray(V0, dtype=complex) * np.exp(-1j * phi0)   # rotated frame
        self.SLc = np.zeros(n, dtype=complex)
        self._SLc_load = self.SLc
        self.Jinv = None
        self.iterations = 0
        self.refreshes = 0

    def _assemble(self, y_on):
        """``Y_aug``, the source-current map ``Cy`` and the constant Jacobian ``J0`` for the
        machine admittances ``y_on`` (``yg``, with 0 for a disconnected machine)."""
        C = self._C
        self.Yaug = self._Ybus + np.diag(C @ y_on)
        self.Cy = C * y_on[None, :]
        Yr, Yi = self.Yaug.real, self.Yaug.imag
        self.J0 = np.block([[Yr, -Yi], [Yi, Yr]])

    def set_online(self, mask):
        """Connect exactly the machines where ``mask`` is true (a generator trip: the others'
        ``1/(j X_g)`` and ``E_g/(j X_g)`` leave the network equations).  The reused Jacobian is
        dropped; the last voltages stay the warm start of the next solve (the voltages jump at a
        trip, but Newton starts well from the pre-trip solution)."""
        mask = np.asarray(mask, dtype=bool).reshape(-1)
        if mask.size != self.yg.size:
            raise ValueError(f"set_online: expected {self.yg.size} entries, got {mask.size}")
        if not mask.any():
            raise ValueError("set_online: at least one machine must stay connected")
        self.online = mask.copy()
        self._assemble(np.where(mask, self.yg, 0.0))
        self.Jinv = None

    def set_load(self, P, Q):
        self.SLc = np.asarray(P, float) - 1j * np.asarray(Q, float)   # conj(S_L)
        self._SLc_load = self.SLc
        self.Jinv = None

    def set_injection(self, P_inj):
        """Constant-power active injections per bus (batteries, unity power factor) on top of the
        loads of :meth:`set_load`: the network sees the load ``P - P_inj``.  Called at every
        right-hand-side evaluation, so the reused Jacobian is kept (the chord steps refresh it
        when convergence slows); never called without storage, which leaves the load as set."""
        self.SLc = self._SLc_load - np.asarray(P_inj, float)

    def _refresh(self, V):
        n = self.n
        c = -self.SLc / np.conj(V) ** 2        # d conj(S_L/V) / d conj(V)
        J = self.J0.copy()
        i = np.arange(n)
        J[i, i] += c.real
        J[i, i + n] += c.imag
        J[i + n, i] += c.imag
        J[i + n, i + n] -= c.real
        try:
            self.Jinv = np.linalg.inv(J)
        except np.linalg.LinAlgError:
            raise SimulationError("singular network Jacobian (voltage collapse?)") from None
        self.refreshes += 1

    def solve(self, E, t=float("nan"), phi=0.0):
        """Bus voltages for EMFs ``E``.  The equations are invariant under a common rotation,
        so they are solved in a frame turned by ``-phi`` (the caller passes the COI angle):
        the warm start and the reused Jacobian then do not go stale as angles drift."""
        rot = np.exp(1j * phi)
        Is = self.Cy @ (E / rot)
        V = self.V
        F = self.Yaug @ V - Is + self.SLc / np.conj(V)
        err = np.abs(F).max()
        for _ in range(self.max_iter):
            if err < self.tol:
                self.V = V
                return V * rot
            if self.Jinv is None:
                self._refresh(V)
            dx = self.Jinv @ np.concatenate([F.real, F.imag])
            V = V - (dx[:self.n] + 1j * dx[self.n:])
            F = self.Yaug @ V - Is + self.SLc / np.conj(V)
            new = np.abs(F).max()
            self.iterations += 1
            if not np.isfinite(new):
                break
            if new > 0.1 * err:               # slow chord step: refresh the Jacobian
                self.Jinv = None
            err = new
        raise SimulationError(f"network solve did not converge at t={t:.6g} s "
                              f"(mismatch {err:.3g} pu): voltage collapse or load beyond "
                              "the network's transfer capability")
