"""Nonlinear time-domain simulation of an islanded microgrid.

Classical machines (constant EMF behind ``j X_g``), first-order governors, optional AGC, and
the full nonlinear AC network of the paper's Eqs. (1)-(2) with constant-power loads, and
optionally batteries with fast frequency response (:mod:`mgdispatch.sim.storage`).  This
replaces the paper's PSAT simulation; it is independent of Pyomo (numpy/scipy only).

Conventions (docs/model.md, "Units and the per-unit decision"): per-unit on the system base, angles in
radians, ``dw`` is the speed deviation in per-unit of synchronous speed and
``d(delta)/dt = omega_s * dw`` with ``omega_s = 2*pi*f_nom``.  ``M`` [s] (= 2H), ``D`` [pu],
``tau`` [s] and ``inv_R`` (= 1/R) [pu] are on the system base.

Per generator ``g`` (paper Eqs. (18)-(20), with Eq. (18) scaled by ``omega_s``)::

    d delta_g/dt = omega_s * dw_g                         (18)
    M_g d dw_g/dt = P_m,g - P_e,g - D_g dw_g               (19)
    tau_g d P_m,g/dt = P_r,g - P_m,g - inv_R_g dw_g        (20)

with the prime mover's limits (valve limits, issue 27 item 2): ``P_m`` stays in ``[P_min, P_max]``
(the workbook's ``P_g_min``, ``P_g_max``, the range the LP holds ``P_m`` in at every step, Eq. (23)),
a non-windup lag: at ``P_max`` (``P_min``) the rate of (20) is 0 while it would raise (lower) ``P_m``,
so ``P_m`` leaves the limit the moment (20)'s input turns back (ANDES's ``LagAntiWindup`` in
``TGOV1N`` with ``VMAX``/``VMIN``).  The limits are located by the step control, not by event
functions, as the batteries' are: the state may pass a limit by ~rtol, and what drives (19) and is
reported as ``P_m`` is the state clipped to the limits.  A unit whose t0 equilibrium lies outside its
range (a dispatch at ``P_max`` plus the simulator's own losses on the slack unit) has that range
widened to its t0 value, so the run starts in equilibrium as before.  Optional per machine
(``SimMachines.deadband``, ``ramp``): (20)'s speed input through a no-jump deadband, ``dw`` beyond
``+-deadband`` (ANDES's TGOV1NDB), and its rate clipped to ``+-ramp``; an AVR moves the EMF
(:mod:`mgdispatch.sim.exciter`), and under-frequency relay stages shed load (:mod:`mgdispatch.sim.ufls`).

``P_e,g = Re(E_g conj(I_g))`` with ``I_g = (E_g - V_bus(g)) / (j X_g)``; the bus voltages solve
the network equations at every right-hand-side evaluation (Newton, warm-started).

Per battery ``b`` (:mod:`mgdispatch.sim.storage`; the LP states the same law)::

    tau_b dP_b/dt = P_b_r(t) - K_b dw_coi - M_b d(dw_coi)/dt - P_b
    P_inj = clip(P_b, lo, hi),   dSoC/dt = -(max(P_inj, 0)/eta_dis + min(P_inj, 0) eta_ch) / E_max

with ``hi = P_dis_max`` (0 once SoC <= SoC_min), ``lo = -P_ch_max`` (0 once SoC >= SoC_max) and
anti-windup on ``P_b``; ``P_inj`` is a constant-power injection at its bus (unity power factor).

Decisions (also in the docstrings below):

- Generators sharing a bus take their own ``P_e_target`` (the slack generator takes the
  loss mismatch); the bus reactive generation is split equally unless ``q_share`` weights
  are given.
- At a restart instant (load event, set-point boundary, AGC sample) the output holds two
  rows: the left limit, then the right value; :meth:`SimResult.on_grid` returns the right
  value, like :meth:`LoadProfile.at` ("an event at t applies for t >= t_event").
- AGC anti-windup is conditional integration on the shared integrator ``z``: it stops moving
  up only when EVERY participating unit is at ``P_max`` (``z >= z_hi``), down only when every
  one is at ``P_min``; while some unit still has headroom ``z`` keeps integrating, so the
  others pick up the saturated unit's share.
- The network is solved in a frame rotating with the centre-of-inertia angle (the equations
  are invariant under a common rotation), which keeps the warm start and the reused
  Jacobian good while all angles drift with the frequency.
- A generator trip ``(t, gen)`` is a restart instant: from ``t`` on the machine and its
  governor are disconnected (``NetworkSolver.set_online``), their states frozen; its outputs
  are P_e = Q_e = P_m = P_r = 0 and dw = f_hz = NaN, ``online`` = 0, and ``dw_coi`` weighs the
  machines still online.  Under AGC a tripped unit's participation is lost
  (:class:`SetpointLaw`).
- Storage: each battery adds the states ``P_b`` and ``SoC`` after the machines' (and the AGC
  integrator's); its measured frequency is the centre-of-inertia speed of the machines online
  (the LP has no bus frequency), with ``d(dw_coi)/dt`` from the Eq. (19) rates of the same
  right-hand-side call (``P_b`` is a state: no algebraic loop).  Its set-points
  (:class:`StorageSchedule`, 0 without one) apply in every mode and their boundaries are restart
  instants.  ``P_inj`` enters the network solve as ``load - P_inj`` at its bus
  (``NetworkSolver.set_injection``); ``P_b(0) = P_b_r(0)``, ``SoC(0) = SoC_0``, and the t0
  equilibrium holds those injections (``initialize(..., P_inj0=...)``; a mismatch is logged).
  The SoC limits switch the right-hand side; they are located by the step control (SoC passes
  a limit by ~1e-8), not by event functions.  ``storage=None`` is the run without storage, bit
  for bit.

Public API of :mod:`mgdispatch.sim`: :class:`SimNetwork`, :class:`SimMachines`,
:class:`LoadProfile`, :class:`AGCSettings`, :class:`SetpointSchedule`, :class:`SimStorage`,
:class:`StorageSchedule`, :class:`InitialState`,
:class:`PowerFlowResult`, :func:`ac_power_flow`, :func:`line_flows`, :func:`initialize`,
:func:`simulate`, :data:`MODES`, :class:`SimResult`, :class:`SimulationError`, and the exact
frequency extrema of :mod:`mgdispatch.sim.extrema`: :func:`nadir`, :func:`rocof`,
:func:`max_deviation`.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from ..errors import SimulationError
from ._arrays import TIME_TOL, coi_weights, vec as _vec
from .control import AGCSettings, SetpointLaw, SetpointSchedule
from .machines import InitialState, SimMachines, gen_index
from .network import LoadProfile, NetworkSolver, SimNetwork
from .exciter import Exciters
from .storage import SimStorage, StorageSchedule
from .ufls import Operation, Relays, UFLSStage

logger = logging.getLogger(__name__)

MODES = ("dynopf", "primary", "agc")


_SERIES = ("dw", "f_hz", "P_m", "P_e", "Q_e", "delta", "P_r", "V", "theta", "z", "dw_coi",
           "online", "P_b", "P_b_r", "SoC", "E")


@dataclass
class SimResult:
    """Trajectories; rows are the instants ``t`` (1-D, non-decreasing).

    ``t`` holds a uniform grid (spacing ``output_dt``) plus every restart instant (load events,
    set-point boundaries, AGC samples) TWICE: first the left limit (end of the previous
    segment), then the right value (start of the next).  Per generator (time x gen): ``dw``,
    ``f_hz`` (= f_nom (1 + dw)), ``P_m``, ``P_e``, ``Q_e`` (terminal), ``delta``, ``P_r``; per bus
    (time x bus): ``V`` (magnitude), ``theta`` (angle, unwrapped in time; like ``delta`` it
    drifts with the system frequency); 1-D: ``z`` (AGC integrator, 0 without
    AGC), ``dw_coi`` (= sum(M dw)/sum(M) over the machines online).

    ``online`` (time x gen): 1.0 while a machine is connected, 0.0 after its trip (at the trip
    instant the left row is 1, the right row 0).  After a trip its ``dw`` and ``f_hz`` are NaN,
    ``P_e``, ``Q_e``, ``P_m``, ``P_r`` are 0 and ``delta`` holds its value at the trip.

    Per battery (time x battery, :mod:`mgdispatch.sim.storage`; ``storage_ids`` their order):
    ``P_b`` the injection actually delivered, ``clip(P_b, lo, hi)`` [pu], ``P_b_r`` its set-point
    [pu], ``SoC`` its state of charge [share of E_max].  Without storage they are empty
    (n_t x 0) and ``storage_ids`` is ``[]``.

    ``dense``: with ``simulate(..., dense=True)`` one ``(a, b, OdeSolution)`` per segment
    ``[a, b]`` between restarts (the integrator's continuous extension of the state
    ``(delta, dw, P_m[, z][, P_b, SoC])``, used by :mod:`mgdispatch.sim.extrema`); empty
    otherwise, and empty in the result of :meth:`on_grid`."""

    t: np.ndarray
    dw: np.ndarray
    f_hz: np.ndarray
    P_m: np.ndarray
    P_e: np.ndarray
    Q_e: np.ndarray
    delta: np.ndarray
    P_r: np.ndarray
    V: np.ndarray
    theta: np.ndarray
    z: np.ndarray
    dw_coi: np.ndarray
    gen_ids: list
    bus_ids: list
    mode: str = ""
    f_nom: float = 60.0
    restart_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rhs_evals: int = 0
    net_iterations: int = 0
    wall_time: float = 0.0
    online: np.ndarray | None = None
    dense: list = field(default_factory=list)
    storage_ids: list = field(default_factory=list)
    P_b: np.ndarray | None = None
    P_b_r: np.ndarray | None = None
    SoC: np.ndarray | None = None
    #: the under-frequency load-shedding stages that operated (:mod:`mgdispatch.sim.ufls`), in order
    ufls: list[Operation] = field(default_factory=list)
    #: every machine's EMF magnitude [pu] (time x gen): constant but where an AVR moves it
    #: (:mod:`mgdispatch.sim.exciter`); NaN in a result built without it
    E: np.ndarray | None = None

    def __post_init__(self):
        if self.online is None:           # a result built without trips: every machine online
            self.online = np.ones(np.shape(self.dw))
        if self.E is None:
            self.E = np.full(np.shape(self.dw), np.nan)
        for name in ("P_b", "P_b_r", "SoC"):    # a result built without storage: n_t x 0
            if getattr(self, name) is None:
                setattr(self, name, np.zeros((np.size(self.t), len(self.storage_ids))))

    def on_grid(self, times) -> "SimResult":
        """Values at the given instants.  At a restart instant (within ``TIME_TOL``) the
        RIGHT-hand value is used (loads and set-points in force from that instant on, as in
        :meth:`LoadProfile.at`); between stored samples values are linearly interpolated, which
        right after a step is only ~1e-5 pu accurate at 10 ms spacing: for exact values at
        off-grid instants pass them to :func:`simulate` as ``output_times``.  The LP's fast grid
        (multiples of 0.05 s) lies on the default 0.01 s grid, so it is sampled exactly.
        ``online`` is carried like the other series (0 from a trip instant on), and so are the
        batteries' ``P_b``, ``P_b_r``, ``SoC``; the result holds no dense output, so
        :mod:`mgdispatch.sim.extrema` uses its samples."""
        q = np.atleast_1d(np.asarray(times, dtype=float))
        t = self.t
        if q.size and (q.min() < t[0] - TIME_TOL or q.max() > t[-1] + TIME_TOL):
            raise ValueError(f"on_grid: times outside [{t[0]}, {t[-1]}]")
        i = np.clip(np.searchsorted(t, q + TIME_TOL, side="right") - 1, 0, t.size - 1)
        j = np.minimum(i + 1, t.size - 1)
        exact = np.abs(t[i] - q) <= TIME_TOL
        span = np.where(exact | (j == i), 1.0, t[j] - t[i])
        w = np.where(exact, 0.0, (q - t[i]) / span)
        out = {}
        for name in _SERIES:
            a = getattr(self, name)
            wk = w.reshape((-1,) + (1,) * (a.ndim - 1))
            out[name] = a[i] + wk * (a[j] - a[i])
        return SimResult(t=q, gen_ids=self.gen_ids, bus_ids=self.bus_ids, mode=self.mode,
                         f_nom=self.f_nom, restart_times=self.restart_times,
                         rhs_evals=self.rhs_evals, net_iterations=self.net_iterations,
                         wall_time=self.wall_time, storage_ids=list(self.storage_ids), ufls=list(self.ufls), **out)




def _breakpoints(loads, setpoints, agc, mode, t_end, trip_times=(), storage_times=()):
    """Restart instants in (0, t_end): load events, set-point boundaries, AGC samples, trips and
    the batteries' set-point boundaries."""
    pts = [te for te, _, _ in loads.events] + list(trip_times) + list(storage_times)
    if setpoints is not None and mode in ("dynopf", "agc"):
        pts += list(setpoints.times[1:])
    if mode == "agc" and agc.T_sample > 0:
        pts += agc_samples(agc, 0.0, t_end)
    return restarts(pts, 0.0, t_end)


def agc_samples(agc, a: float, b: float) -> list:
    """The sampled AGC's instants k T_sample in [a, b] (within TIME_TOL): the same floating-point values
    whatever ``a``, so a run stepped in intervals (mgdispatch.sim.plant) restarts where simulate does."""
    T = agc.T_sample
    return list(np.arange(int(np.ceil(a / T - TIME_TOL)), int(np.floor(b / T + TIME_TOL)) + 1) * T)


def restarts(points, a: float, b: float) -> list[float]:
    """The instants of ``points`` inside (a, b) by more than TIME_TOL, sorted, each within TIME_TOL
    of the one kept before it dropped."""
    merged: list[float] = []
    for p in sorted(p for p in points if a + TIME_TOL < p < b - TIME_TOL):
        if not merged or p - merged[-1] > TIME_TOL:
            merged.append(float(p))
    return merged


def _output_grid(t_end, output_dt, output_times):
    k = np.arange(int(np.floor(t_end / output_dt + 1e-9)) + 1)
    grid = np.append(k * output_dt, t_end)
    if output_times is not None:
        grid = np.concatenate([grid, _vec(output_times)])
    return np.unique(grid[(grid >= 0) & (grid <= t_end)])


def _check_inputs(net, machines, loads, init, mode, setpoints, agc, t_end):
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if mode == "dynopf" and setpoints is None:
        raise ValueError("mode 'dynopf' needs a SetpointSchedule")
    if mode == "agc" and agc is None:
        raise ValueError("mode 'agc' needs AGCSettings")
    if t_end <= 0:
        raise ValueError("t_end must be > 0")
    ng = machines.n_gen
    if setpoints is not None and setpoints.P_r.shape[1] != ng:
        raise ValueError(f"SetpointSchedule.P_r needs {ng} columns")
    if agc is not None and agc.alpha.size != ng:
        raise ValueError(f"AGCSettings.alpha needs {ng} entries")
    if loads.P0.size != net.n_bus or init.V.size != net.n_bus:
        raise ValueError("loads / initial state do not match the network size")
    if (np.max(np.abs(loads.P0 - init.loads_P0)) > 1e-9
            or np.max(np.abs(loads.Q0 - init.loads_Q0)) > 1e-9):
        logger.warning("LoadProfile.P0/Q0 differ from the loads of the initial state: "
                       "the start is not an equilibrium")


def _check_trips(trips, machines, t_end):
    """The trips as a sorted list of ``(t, gen index)``.  ValueError unless every entry is a pair
    ``(t, gen)`` with ``t`` inside the horizon (0, t_end), ``gen`` a known id or index, no
    machine tripped twice and at least one machine left online."""
    if trips is None:
        return []
    out = []
    for item in trips:
        try:
            t, gen = item
            t = float(t)
        except (TypeError, ValueError):
            raise ValueError(f"trips: each entry must be a pair (t, gen), got {item!r}") from None
        try:
            g = gen_index(machines, gen)
        except ValueError:
            raise ValueError(f"trips: unknown generator {gen!r} (ids {machines.gen_ids} or "
                             f"indices 0..{machines.n_gen - 1})") from None
        if not (np.isfinite(t) and TIME_TOL < t < t_end - TIME_TOL):
            raise ValueError(f"trips: the trip of generator {machines.gen_ids[g]!r} at t = {t} s "
                             f"is not inside the horizon (0, {t_end}) s")
        if g in [h for _, h in out]:
            raise ValueError(f"trips: generator {machines.gen_ids[g]!r} is tripped twice")
        out.append((t, g))
    if len(out) == machines.n_gen:
        raise ValueError("trips: every machine would be tripped; the last one cannot be "
                         "(an island needs at least one machine online)")
    return sorted(out)


def storage_of_run(storage, schedule, net, init):
    """The storage of a run, or None (also for a SimStorage of no battery).  ValueError for a
    schedule without storage, a schedule of the wrong width or a bus index outside the
    network; a warning when the initial state's t0 injections (``init.P_inj0``) are not those
    of ``P_b(0) = P_b_r(0)``: the start is then not an equilibrium."""
    if storage is None or storage.n == 0:
        if schedule is not None and (storage is None or schedule.P_b_r.shape[1] != 0):
            raise ValueError("storage_setpoints given without storage")
        if init.P_inj0 is not None and np.max(np.abs(init.P_inj0), initial=0.0) > 1e-9:
            logger.warning("the initial state holds battery injections (P_inj0) but the run has "
                           "no storage: the start is not an equilibrium")
        return None
    if schedule is not None and schedule.P_b_r.shape[1] != storage.n:
        raise ValueError(f"StorageSchedule.P_b_r needs {storage.n} columns (one per battery "
                         f"{storage.ids})")
    if np.any(storage.bus >= net.n_bus):
        k = int(np.argmax(storage.bus >= net.n_bus))
        raise ValueError(f"SimStorage: battery {storage.ids[k]!r}: bus index {storage.bus[k]} "
                         f"out of range 0..{net.n_bus - 1}")
    P0 = schedule.at(0.0) if schedule is not None else np.zeros(storage.n)
    lo, hi = storage.limits(storage.SoC_0)
    if np.any((P0 < lo - 1e-9) | (P0 > hi + 1e-9)):
        logger.warning("storage: the t0 set-points P_b_r(0) lie outside the batteries' limits; "
                       "the delivered injection is clipped and the start is not an equilibrium")
    expected = storage.bus_injection(storage.injection(P0, storage.SoC_0), net.n_bus)
    have = np.zeros(net.n_bus) if init.P_inj0 is None else init.P_inj0
    if np.max(np.abs(expected - have)) > 1e-9:
        logger.warning("the batteries' t0 injections differ from the initial state's P_inj0 "
                       "(initialize(..., P_inj0=...)): the start is not an equilibrium")
    return storage


def _online_at(trips, a, n_gen):
    """Machines connected on the segment starting at ``a`` (trips at ``t <= a`` applied)."""
    on = np.ones(n_gen, dtype=bool)
    for t, g in trips:
        if t <= a + TIME_TOL:
            on[g] = False
    return on


class _Batteries:
    """The batteries of one run (:mod:`mgdispatch.sim.storage`): their place in the state vector
    (``P_b`` then ``SoC``, after the machines' states and the AGC integrator) and the set-points
    in force on the current segment (0 without a schedule)."""

    def __init__(self, storage: SimStorage, schedule: StorageSchedule | None, n_bus: int,
                 k0: int):
        self.st, self.sched, self.n_bus = storage, schedule, n_bus
        nb = storage.n
        self.iP, self.iS = slice(k0, k0 + nb), slice(k0 + nb, k0 + 2 * nb)
        self.P_b_r = self.at(0.0)

    def at(self, t):
        return self.sched.at(t).copy() if self.sched is not None else np.zeros(self.st.n)

    def begin_segment(self, t):
        self.P_b_r = self.at(t)

    def y0(self):
        """``P_b(0) = P_b_r(0)`` (at rest) and ``SoC(0) = SoC_0``."""
        return [self.at(0.0), self.st.SoC_0]

    def inject(self, solver, y):
        """Put the delivered injections of the state ``y`` into ``solver``; returns them."""
        P_inj = self.st.injection(y[self.iP], y[self.iS])
        solver.set_injection(self.st.bus_injection(P_inj, self.n_bus))
        return P_inj


def _make_rhs(solver, machines, law, E_mag, omega_s, counter, on, valve, bat=None, exc=None):
    """Right-hand side of Eqs. (18)-(20) (+ AGC integrator, + the batteries' ``P_b`` and ``SoC``)
    on one segment, (20) with the valve limits ``valve = (P_lo, P_hi)`` of the module docstring; the machines with ``on`` false are tripped: their derivatives are 0 (states
    frozen).  The batteries' injections enter the network solve; their measured ``dw_coi`` and
    ``d(dw_coi)/dt`` weigh the machines online (``coi_weights``), the latter from the Eq. (19)
    rates just computed.  ``exc``: the AVRs (:class:`mgdispatch.sim.exciter.Exciters`), whose EMFs
    replace the constant ``E_mag`` of their machines."""
    ng, bus, yg = machines.n_gen, machines.bus_idx, solver.yg
    M, D, tau, inv_R = machines.M, machines.D, machines.tau, machines.inv_R
    P_lo, P_hi = valve
    band, ramp = machines.deadband, machines.ramp

    def deadband(dw):  # no-jump deadband: 0 inside +-band, the excess outside (ANDES's DeadBand1)
        return dw - np.clip(dw, -band, band)
    wM = coi_weights(M, on)
    off = np.flatnonzero(~on)
    frozen = np.concatenate([off, ng + off, 2 * ng + off])

    def rhs(t, y):
        counter[0] += 1
        delta, dw = y[:ng], y[ng:2 * ng]
        Pm = np.clip(y[2 * ng:3 * ng], P_lo, P_hi)
        E = (E_mag if exc is None else exc.magnitudes(y, E_mag)) * np.exp(1j * delta)
        if bat is not None:
            bat.inject(solver, y)
        V = solver.solve(E, t, wM @ delta)
        Pe = (E * np.conj((E - V[bus]) * yg)).real
        out = np.empty_like(y)
        if law.continuous:
            Pr, out[3 * ng] = law.continuous_rate(dw, y[3 * ng])
        else:
            Pr = law.Pr
        out[:ng] = omega_s * dw                      # (18)
        out[ng:2 * ng] = (Pm - Pe - D * dw) / M      # (19)
        rate = (Pr - Pm - inv_R * deadband(dw)) / tau        # (20), the speed through the governor's deadband
        rate = np.clip(rate, -ramp, ramp)                   # the prime mover's ramp rate
        out[2 * ng:3 * ng] = np.where(((Pm >= P_hi) & (rate > 0)) | ((Pm <= P_lo) & (rate < 0)), 0.0, rate)
        if frozen.size:
            out[frozen] = 0.0
        if bat is not None:
            out[bat.iP], out[bat.iS], _ = bat.st.rates(
                y[bat.iP], y[bat.iS], bat.P_b_r, wM @ dw, wM @ out[ng:2 * ng])
        if exc is not None:
            out[exc.iE] = exc.rates(y, V, on)
        return out

    return rhs


def _record(solver, machines, law, E_mag, Y, on, bat=None, exc=None):
    """Algebraic outputs for the states in columns of ``Y`` (one segment); a tripped machine
    (``on`` false) has P_e = Q_e = P_r = 0.  With batteries also their delivered injection,
    set-point and state of charge."""
    ng, bus, yg = machines.n_gen, machines.bus_idx, solver.yg
    wM = coi_weights(machines.M, on)
    tripped = not on.all()
    rows = {k: [] for k in ("P_e", "Q_e", "P_r", "Vc", "z", "E")}
    if bat is not None:
        rows.update(P_b=[], P_b_r=[], SoC=[])
    for y in Y.T:
        magnitude = E_mag if exc is None else exc.magnitudes(y, E_mag)
        rows["E"].append(magnitude)
        E = magnitude * np.exp(1j * y[:ng])
        if bat is not None:
            rows["P_b"].append(bat.inject(solver, y))
            rows["P_b_r"].append(bat.P_b_r)
            rows["SoC"].append(y[bat.iS])
        V = solver.solve(E, phi=wM @ y[:ng])
        I_g = (E - V[bus]) * yg
        Pe, Qe = (E * np.conj(I_g)).real, (V[bus] * np.conj(I_g)).imag
        if law.continuous:
            Pr, _ = law.continuous_rate(y[ng:2 * ng], y[3 * ng])
            rows["z"].append(y[3 * ng])
        else:
            Pr = law.Pr
            rows["z"].append(law.z)
        if tripped:
            Pe, Qe, Pr = (np.where(on, x, 0.0) for x in (Pe, Qe, Pr))
        rows["P_e"].append(Pe)
        rows["Q_e"].append(Qe)
        rows["P_r"].append(Pr)
        rows["Vc"].append(V)
    return rows


def _mask_tripped(dw, P_m, online):
    """Outputs of tripped machines: dw (hence f_hz) NaN, P_m 0 (the states stay frozen)."""
    if online.all():
        return dw, P_m
    up = online > 0
    return np.where(up, dw, np.nan), np.where(up, P_m, 0.0)


def _coi_series(dw, online, M):
    """``dw_coi`` per row from the speed STATES ``dw`` (frozen, finite, for a tripped machine):
    sum(M dw)/sum(M) over the machines online in that row.  Every row is first computed as
    without trips, ``sum_g dw_g M_g / sum(M)`` column by column, so before a
    trip the result is bit-for-bit that of the run without it; rows with a machine offline are
    then replaced."""
    up = online > 0
    w_all = M / M.sum()
    # summed column by column in a fixed order: each row's value does not depend on how many rows
    # there are (a matrix-vector product's blocking does, in the last bits: a run stepped interval by
    # interval would not be the run in one piece bit for bit)
    coi = np.zeros(dw.shape[0])
    for j in range(dw.shape[1]):
        coi = coi + dw[:, j] * w_all[j]
    if up.all():
        return coi
    part = ~up.all(axis=1)
    w = M * online[part]
    coi[part] = (np.where(up[part], dw[part], 0.0) * w).sum(axis=1) / w.sum(axis=1)
    return coi


def simulate(net: SimNetwork, machines: SimMachines, loads: LoadProfile, init: InitialState,
             mode: str, setpoints: SetpointSchedule | None = None, agc: AGCSettings | None = None,
             t_end: float = 7.5, rtol: float = 1e-8, atol: float = 1e-10,
             max_step: float = 0.01, method: str = "RK45", output_dt: float = 0.01, *,
             f_nom: float = 60.0, output_times=None, net_tol: float = 1e-11, trips=None,
             dense: bool = False, storage: SimStorage | None = None,
             storage_setpoints: StorageSchedule | None = None, ufls: list[UFLSStage] | None = None) -> SimResult:
    """Time-domain simulation of Eqs. (18)-(20) on the nonlinear network of Eqs. (1)-(2).

    ``mode``: ``"dynopf"`` (P_r from ``setpoints``, piecewise constant), ``"primary"`` (P_r
    constant: ``setpoints.P_r[0]`` or ``init.P_r0``), ``"agc"`` (P_r = P_base + alpha*u, see
    :class:`SetpointLaw`; P_base = ``init.P_r0``, or the schedule if ``setpoints`` is given).
    ``solve_ivp`` is restarted at every load event, set-point boundary, AGC sample and trip, so
    no step crosses a discontinuity.  ``output_times`` adds instants to the output grid.

    ``trips``: ``[(t, gen), ...]`` (gen an id or index): at ``t`` the machine and its governor
    disconnect (see :class:`SimResult` for its outputs afterwards); ValueError for a time
    outside (0, t_end), an unknown or twice-tripped generator, or tripping every machine.
    ``dense``: keep each segment's continuous extension in ``SimResult.dense`` (for
    :mod:`mgdispatch.sim.extrema`); it does not change any stored sample.

    ``storage``: batteries with fast frequency response (:mod:`mgdispatch.sim.storage`): two
    states each (``P_b``, ``SoC``) appended to the state vector, their delivered injection a
    constant-power injection at their bus.  ``storage_setpoints``: their set-points ``P_b_r``,
    piecewise constant, in every mode (its boundaries are restart instants); ``None`` means 0
    for every battery (idle: frequency response only).  ``P_b(0) = P_b_r(0)`` and
    ``SoC(0) = SoC_0``; the initial state must hold those t0 injections
    (``initialize(..., P_inj0=...)``) to start at an equilibrium.  ``storage=None`` is the run
    without storage, bit for bit.
    ``ufls``: under-frequency load-shedding stages (:mod:`mgdispatch.sim.ufls`): each operates when the
    centre-of-inertia frequency has stayed below its threshold for its delay, and the run restarts
    there with its loads removed (``SimResult.ufls`` lists what operated); ``None`` or ``[]`` is the
    run without relays, bit for bit.
    Raises :class:`SimulationError` if the network solve fails (voltage collapse) or the
    integrator fails."""
    wall0 = time.perf_counter()
    _check_inputs(net, machines, loads, init, mode, setpoints, agc, t_end)
    trip_list = _check_trips(trips, machines, t_end)
    storage = storage_of_run(storage, storage_setpoints, net, init)
    run = RunState(net, machines, init, mode, setpoints, agc, storage, storage_setpoints, f_nom=f_nom,
               rtol=rtol, atol=atol, max_step=max_step, method=method, net_tol=net_tol, dense=dense,
               trips=trip_list)
    bps = _breakpoints(loads, setpoints, agc, mode, t_end, [t for t, _ in trip_list],
                       [] if storage is None else
                       ([] if storage_setpoints is None else storage_setpoints.times[1:]))
    edges = [0.0] + bps + [float(t_end)]
    grid = _output_grid(t_end, output_dt, output_times)
    if not ufls:
        pieces = [run.segment(a, b, *loads.at(a), grid) for a, b in zip(edges[:-1], edges[1:])]
    else:
        pieces, bps = _with_relays(run, Relays(list(ufls), f_nom, net.n_bus), loads, edges, grid)
    res = run.result(pieces, restart_times=np.array(bps), wall0=wall0)
    logger.info("simulate(%s): %d segments, %d rhs evaluations, %.3f s", mode, len(edges) - 1,
                run.counter[0], res.wall_time)
    return res


def _with_relays(run: "RunState", relays: Relays, loads: LoadProfile, edges: list[float], grid):
    """The segments of a run with relay stages: each scheduled segment is integrated with the armed
    stages' event functions, cut where a stage operates (the run restarts there with its loads
    removed).  Returns the pieces and the restart instants (the scheduled ones and the operations')."""
    pieces, restarts_at = [], []
    a, k, t_end = edges[0], 1, edges[-1]
    while a < t_end - TIME_TOL:
        b = edges[k]
        relays.operate_due(a, run.y, run.machines.M, _online_at(run.trips, a, run.machines.n_gen), run.machines.n_gen)
        P, Q = loads.at(a)
        shed_P, shed_Q = relays.shed_at(a)  # the operated stages' loads as scheduled now
        piece = run.segment(a, b, P - shed_P, Q - shed_Q, grid, relays)
        pieces.append(piece)
        end = float(piece["t"][-1])
        if end < b - TIME_TOL:  # a stage operated inside the segment
            restarts_at.append(end)
        elif k < len(edges) - 1:
            k += 1
            if b < t_end - TIME_TOL:
                restarts_at.append(b)
        a = end
    run.ufls = list(relays.operations)
    return pieces, restarts_at


class RunState:
    """The integration state of one run, carried from segment to segment: the state vector ``y``,
    the two warm-started network solvers, the set-point law (with the AGC integrator), the
    batteries and the machines online.  :func:`simulate` integrates its segments in one call;
    :class:`mgdispatch.sim.plant.Plant` steps the same object interval by interval, so a run
    resumed at a boundary is the run in one piece."""

    def __init__(self, net, machines, init, mode, setpoints, agc, storage, storage_setpoints, *, f_nom,
                 rtol, atol, max_step, method, net_tol, dense, trips=()):
        self.machines, self.mode, self.f_nom = machines, mode, f_nom
        self.kw = dict(method=method, rtol=rtol, atol=atol, max_step=max_step, dense_output=dense)
        self.dense, self.trips = dense, list(trips)
        self.omega_s = 2.0 * np.pi * f_nom
        ng = machines.n_gen
        self.law = SetpointLaw(mode, machines, init, setpoints, agc)
        phi0 = float(machines.M @ init.delta / machines.M.sum())
        self.solver = NetworkSolver(net, machines, init.V, phi0, tol=net_tol)
        self.out_solver = NetworkSolver(net, machines, init.V, phi0, tol=net_tol)
        self.y = np.concatenate([init.delta, init.dw, init.P_m] + ([[self.law.z]] if self.law.continuous else []))
        # the valve limits (module docstring), widened to a t0 equilibrium outside them
        self.valve = (np.minimum(machines.P_min, init.P_m), np.maximum(machines.P_max, init.P_m))
        self.bat = None
        if storage is not None:
            self.bat = _Batteries(storage, storage_setpoints, net.n_bus, self.y.size)
            self.y = np.concatenate([self.y] + self.bat.y0())
        self.storage = storage
        self.E_mag = init.E_mag
        self.exc = None
        if machines.has_avr.any():
            self.exc = Exciters(machines, init, self.y.size)
            self.y = np.concatenate([self.y] + self.exc.y0())
        self.counter = [0]
        self.on = np.ones(ng, dtype=bool)
        self.net = net
        self.ufls: list[Operation] = []

    def segment(self, a, b, P, Q, grid, relays: Relays | None = None):
        """Integrate ``[a, b]`` (no restart inside) with the bus loads ``P``, ``Q`` [pu]; the output
        instants are ``a``, those of ``grid`` inside and ``b``.  Returns the piece's rows.  With
        ``relays`` the piece ends where a stage operates (the stage operated; the caller restarts
        there), or at b."""
        ng = self.machines.n_gen
        self.solver.set_load(P, Q)
        self.out_solver.set_load(P, Q)
        now_on = _online_at(self.trips, a, ng)
        if not np.array_equal(now_on, self.on):          # a trip at a: disconnect before solving
            self.on = now_on
            for part in (self.solver, self.out_solver, self.law):
                part.set_online(self.on)
        self.law.begin_segment(a, self.y[ng:2 * ng])
        if self.bat is not None:
            self.bat.begin_segment(a)
        rhs = _make_rhs(self.solver, self.machines, self.law, self.E_mag, self.omega_s, self.counter, self.on,
                        self.valve, self.bat, self.exc)
        t_eval, sol = self._integrate(rhs, a, b, grid, relays)
        if relays is not None and relays.armed():
            t_op, which, picked = relays.first_operation(a, b, self.y, self.machines.M, self.on, ng, sol.t_events)
            if t_op is not None and t_op < b - TIME_TOL:  # integrate again, up to the operation
                t_op = max(t_op, a + 1e3 * TIME_TOL)  # a crossing just after a (operate_due took those at a)
                t_eval, sol = self._integrate(rhs, a, t_op, grid, None)
            relays.keep(picked)
            if t_op is not None:
                relays.operate(which, min(t_op, b))
        self.y = sol.y[:, -1].copy()
        piece = {"t": t_eval, "Y": sol.y, "online": np.tile(self.on.astype(float), (t_eval.size, 1)),
                 "dense": (float(a), float(t_eval[-1]), sol.sol) if self.dense else None}
        piece.update(_record(self.out_solver, self.machines, self.law, self.E_mag, sol.y, self.on, self.bat, self.exc))
        logger.debug("segment [%g, %g] s: %d rhs evaluations", a, b, sol.nfev)
        return piece

    def _integrate(self, rhs, a, b, grid, relays):
        """solve_ivp over [a, b] from the current state, sampled at a, the grid inside and b; with
        ``relays`` also the armed stages' crossings (``sol.t_events``)."""
        inner = grid[(grid > a + TIME_TOL) & (grid < b - TIME_TOL)]
        t_eval = np.concatenate([[a], inner, [b]])
        events = relays.events(self.machines.M, self.on, self.machines.n_gen) if relays is not None else None
        sol = solve_ivp(rhs, (a, b), self.y, t_eval=t_eval, events=events or None, **self.kw)
        if sol.status != 0:
            raise SimulationError(f"integration failed on [{a}, {b}] s: {sol.message}")
        return t_eval, sol

    def result(self, pieces, restart_times, wall0) -> SimResult:
        """The :class:`SimResult` of consecutive pieces of :meth:`segment`."""
        machines, ng = self.machines, self.machines.n_gen
        Yall = np.concatenate([p["Y"] for p in pieces], axis=1).T
        online = np.concatenate([p["online"] for p in pieces])
        rec = {k: [v for p in pieces for v in p[k]] for k in pieces[0] if k not in ("t", "Y", "online", "dense")}
        dw_coi = _coi_series(Yall[:, ng:2 * ng], online, machines.M)
        dw, P_m = _mask_tripped(Yall[:, ng:2 * ng], np.clip(Yall[:, 2 * ng:3 * ng], *self.valve), online)
        Vc = np.array(rec["Vc"])
        extra = {}
        if self.bat is not None:
            extra = dict(storage_ids=list(self.storage.ids), P_b=np.array(rec["P_b"]),
                         P_b_r=np.array(rec["P_b_r"]), SoC=np.array(rec["SoC"]))
        return SimResult(
            t=np.concatenate([p["t"] for p in pieces]), dw=dw, f_hz=self.f_nom * (1.0 + dw), P_m=P_m,
            P_e=np.array(rec["P_e"]), Q_e=np.array(rec["Q_e"]), delta=Yall[:, :ng],
            P_r=np.array(rec["P_r"]), V=np.abs(Vc), theta=np.unwrap(np.angle(Vc), axis=0), E=np.array(rec["E"]),
            z=np.array(rec["z"]),
            dw_coi=dw_coi, gen_ids=list(machines.gen_ids),
            bus_ids=list(self.net.bus_ids), mode=self.mode, f_nom=self.f_nom, restart_times=restart_times,
            rhs_evals=self.counter[0], net_iterations=self.solver.iterations,
            wall_time=time.perf_counter() - wall0, online=online,
            dense=[p["dense"] for p in pieces if p["dense"] is not None], ufls=list(self.ufls), **extra)
