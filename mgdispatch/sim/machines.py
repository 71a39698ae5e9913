"""Classical machines with first-order governors (Eqs. (16), (18)-(20)) and their t0 equilibrium.

:class:`SimMachines` is the input; :func:`initialize` finds the equilibrium of a power flow at
t0 (:class:`InitialState`): EMFs behind X_g, rotor angles, P_m = P_r = P_e and dw = 0.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ._arrays import vec as _vec
from .network import PQ, PV, SLACK, PowerFlowResult, SimNetwork, ac_power_flow

logger = logging.getLogger(__name__)


@dataclass
class SimMachines:
    """Classical machines with first-order governors, system base (Eqs. (18)-(20))."""

    gen_ids: list
    bus_idx: np.ndarray
    X_g: np.ndarray
    M: np.ndarray
    D: np.ndarray
    tau: np.ndarray
    inv_R: np.ndarray
    P_min: np.ndarray
    P_max: np.ndarray
    #: first-order AVRs (mgdispatch.sim.exciter): gain K_A (NaN or 0: no AVR, the constant EMF), time
    #: constant T_A [s], EMF limits [pu]; None: no machine has one
    avr_K: np.ndarray | None = None
    avr_T: np.ndarray | None = None
    E_min: np.ndarray | None = None
    E_max: np.ndarray | None = None
    #: the governor's speed deadband, half-width [pu of speed] (0: none), and the prime mover's ramp rate
    #: [pu/s] (inf: none); None: none for every machine
    deadband: np.ndarray | None = None
    ramp: np.ndarray | None = None

    def __post_init__(self):
        self.gen_ids = list(self.gen_ids)
        ng = len(self.gen_ids)
        self.bus_idx = _vec(self.bus_idx, ng, "bus_idx", int)
        for name in ("X_g", "M", "D", "tau", "inv_R", "P_min", "P_max"):
            setattr(self, name, _vec(getattr(self, name), ng, name))
        for name in ("X_g", "M", "tau"):
            if np.any(getattr(self, name) <= 0):
                raise ValueError(f"SimMachines.{name} must be > 0")
        if np.any(self.P_min > self.P_max):
            raise ValueError("SimMachines: P_min > P_max")
        for name, blank in (("avr_K", np.nan), ("avr_T", np.nan), ("E_min", -np.inf), ("E_max", np.inf),
                            ("deadband", 0.0), ("ramp", np.inf)):
            v = getattr(self, name)
            v = np.full(ng, blank) if v is None else _vec(v, ng, name)
            setattr(self, name, np.where(np.isnan(v), blank, v))
        if np.any(self.has_avr & ~(self.avr_T > 0)):
            raise ValueError("SimMachines: a machine with an AVR (avr_K > 0) needs avr_T > 0")
        if np.any(self.E_min > self.E_max):
            raise ValueError("SimMachines: E_min > E_max")
        if np.any(self.deadband < 0) or np.any(~(self.ramp > 0)):
            raise ValueError("SimMachines: deadband must be >= 0 and ramp > 0")

    @property
    def has_avr(self) -> np.ndarray:
        """Per machine: it has an AVR (avr_K > 0)."""
        return np.nan_to_num(self.avr_K, nan=0.0) > 0

    @property
    def n_gen(self) -> int:
        return len(self.gen_ids)

    def incidence(self, n_bus: int) -> np.ndarray:
        """(n_bus x n_gen) 0/1 matrix: generator g sits at bus i."""
        C = np.zeros((n_bus, self.n_gen))
        C[self.bus_idx, np.arange(self.n_gen)] = 1.0
        return C



@dataclass
class InitialState:
    """Equilibrium at t0 (see :func:`initialize`)."""

    V: np.ndarray            # complex bus voltages of the power flow
    E: np.ndarray            # complex internal EMF per generator
    E_mag: np.ndarray        # |E_g|, constant during the simulation
    delta: np.ndarray        # rotor angle = angle(E_g) [rad]
    P_e: np.ndarray          # electrical power per generator [pu]
    Q_e: np.ndarray          # reactive power at the terminal per generator [pu]
    P_m: np.ndarray          # = P_e (equilibrium)
    P_r0: np.ndarray         # = P_e (equilibrium set-points)
    dw: np.ndarray           # zeros
    slack_gen: int
    slack_mismatch: float    # P_e[slack] - P_e_target[slack] (network-loss mismatch)
    power_flow: PowerFlowResult
    loads_P0: np.ndarray
    loads_Q0: np.ndarray
    P_inj0: np.ndarray | None = None   # per-bus battery injection at t0 in the power flow (None: none)



def gen_index(machines: SimMachines, gen) -> int:
    if isinstance(gen, (int, np.integer)) and not isinstance(gen, bool):
        if not 0 <= gen < machines.n_gen:
            raise ValueError(f"generator index {gen} out of range")
        return int(gen)
    if gen not in machines.gen_ids:
        raise ValueError(f"unknown generator {gen!r}")
    return machines.gen_ids.index(gen)


def initialize(net: SimNetwork, machines: SimMachines, loads_P0, loads_Q0, P_e_target,
               V_gen_target, slack_gen, *, q_share="equal", tol: float = 1e-10,
               P_inj0=None) -> InitialState:
    """Equilibrium operating point at t0 from an AC power flow (Eqs. (1)-(2)).

    Generator buses are PV with ``P = sum(P_e_target at the bus) - P_load`` and
    ``|V| = V_gen_target`` (generators at one bus must share the same target); the bus of
    ``slack_gen`` (id or index) is the slack, angle 0.  Generators at one bus take their
    ``P_e_target`` (the slack generator alone takes the network-loss mismatch at its bus, tiny
    Newton residuals elsewhere are split equally); the bus reactive generation is split by
    ``q_share``: ``"equal"`` or per-generator weights (array, >= 0).  Then
    ``I_g = conj(S_g / V_bus)``, ``E_g = V_bus + j X_g I_g``, ``delta_g = angle(E_g)``, and the
    state ``dw = 0``, ``P_m = P_r0 = P_e`` is an exact equilibrium of Eqs. (18)-(20).

    ``P_inj0`` (per bus, pu, default None): constant-power injections at t0 (the batteries'
    ``P_b(0)``, :mod:`mgdispatch.sim.storage`), subtracted from the buses' active loads in the
    power flow; ``InitialState.loads_P0`` stays the loads themselves and ``P_inj0`` is kept.
    ``None`` is exactly the power flow without injections."""
    n, ng = net.n_bus, machines.n_gen
    PL, QL = _vec(loads_P0, n, "loads_P0"), _vec(loads_Q0, n, "loads_Q0")
    Pt, Vt = _vec(P_e_target, ng, "P_e_target"), _vec(V_gen_target, ng, "V_gen_target")
    s = gen_index(machines, slack_gen)
    bus = machines.bus_idx
    C = machines.incidence(n)
    codes = np.full(n, PQ)
    codes[bus] = PV
    codes[bus[s]] = SLACK
    V_spec = np.ones(n)
    for b in np.unique(bus):
        vb = Vt[bus == b]
        if np.ptp(vb) > 1e-9:
            raise ValueError(f"generators at bus {net.bus_ids[b]!r} have different V targets")
        V_spec[b] = vb[0]
    PLn = PL
    if P_inj0 is not None:
        P_inj0 = _vec(P_inj0, n, "P_inj0")
        PLn = PL - P_inj0
    pf = ac_power_flow(net, C @ Pt - PLn, -QL, V_spec, codes, tol=tol)
    S_gen_bus = pf.P + PLn + 1j * (pf.Q + QL)

    equal = isinstance(q_share, str) and q_share == "equal"
    w = np.ones(ng) if equal else _vec(q_share, ng, "q_share")
    if np.any(w < 0):
        raise ValueError("q_share weights must be >= 0")
    P_e, Q_e = Pt.copy(), np.zeros(ng)
    for b in np.unique(bus):
        gb = np.flatnonzero(bus == b)
        resid = S_gen_bus.real[b] - Pt[gb].sum()
        if b == bus[s]:
            P_e[s] += resid
        else:
            P_e[gb] += resid / gb.size
        wb = w[gb] if w[gb].sum() > 0 else np.ones(gb.size)
        Q_e[gb] = S_gen_bus.imag[b] * wb / wb.sum()
    Vg = pf.V[bus]
    I_g = np.conj((P_e + 1j * Q_e) / Vg)
    E = Vg + 1j * machines.X_g * I_g
    mismatch = float(P_e[s] - Pt[s])
    logger.info("initialized: slack %s mismatch %.4g pu", machines.gen_ids[s], mismatch)
    return InitialState(V=pf.V, E=E, E_mag=np.abs(E), delta=np.angle(E), P_e=P_e, Q_e=Q_e,
                        P_m=P_e.copy(), P_r0=P_e.copy(), dw=np.zeros(ng), slack_gen=s,
                        slack_mismatch=mismatch, power_flow=pf, loads_P0=PL, loads_Q0=QL,
                        P_inj0=P_inj0)
