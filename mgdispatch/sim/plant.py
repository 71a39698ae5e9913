"""The simulator as a plant stepped interval by interval (receding-horizon operation).

:func:`~mgdispatch.sim.simulate.simulate` integrates a whole horizon whose set-points are known in
advance.  A controller decides each interval's set-points from the state the plant has reached, so
:class:`Plant` keeps the integration state of :func:`simulate` (the state vector, the warm-started
network solvers, the set-point law with the AGC integrator, the batteries) between calls of
:meth:`Plant.advance`: one interval with its set-points and the true loads, then :meth:`Plant.state`
for the next decision.  It is the same integration (``simulate.RunState``), so a run stepped in
intervals with a schedule's rows is :func:`simulate` with that schedule, sample for sample
(tests/sim/test_plant.py).

Each :meth:`advance` returns the interval's :class:`~mgdispatch.sim.simulate.SimResult` only: the
caller keeps or writes what it needs, so memory does not grow with the simulated time.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ._arrays import TIME_TOL
from .control import AGCSettings, SetpointSchedule
from .machines import InitialState, SimMachines
from .network import SimNetwork
from .simulate import MODES, SimResult, storage_of_run, RunState, agc_samples, restarts
from .storage import SimStorage, StorageSchedule


@dataclass
class PlantState:
    """What a controller measures at an instant ``t`` [s]: per generator the rotor angle ``delta``
    [rad, the simulator's frame], speed deviation ``dw`` [pu], mechanical power ``P_m`` and
    electrical power ``P_e`` [pu]; per bus the voltage angle ``theta`` [rad] and magnitude ``V``
    [pu]; the AGC integrator ``z``; per battery its injection ``P_b`` [pu] and ``SoC`` [-]."""

    t: float
    delta: np.ndarray
    dw: np.ndarray
    P_m: np.ndarray
    P_e: np.ndarray
    theta: np.ndarray
    V: np.ndarray
    z: float
    P_b: np.ndarray
    SoC: np.ndarray


class Plant:
    """The nonlinear plant of :func:`simulate` from the equilibrium ``init`` at t = 0, stepped by
    :meth:`advance`.  ``mode``: ``"dynopf"`` (the set-points given to each :meth:`advance`, with the
    governors' droop: also the standard OPF re-dispatched with primary control) or ``"agc"`` (those
    set-points as the AGC's base points, ``P_r = P_base + alpha u``).  ``P_b_r0``: the batteries'
    set-points at t = 0 (their injection at rest, ``P_b(0)``; 0 when None), which ``init`` must
    hold (``initialize(..., P_inj0=...)``).  Integration settings as :func:`simulate`'s."""

    def __init__(self, net: SimNetwork, machines: SimMachines, init: InitialState, mode: str = "dynopf",
                 agc: AGCSettings | None = None, storage: SimStorage | None = None, *, f_nom: float = 60.0,
                 rtol: float = 1e-8, atol: float = 1e-10, max_step: float = 0.01, method: str = "RK45",
                 output_dt: float = 0.01, net_tol: float = 1e-11, dense: bool = False, P_b_r0=None):
        if mode not in ("dynopf", "agc"):
            raise ValueError(f"Plant: mode must be 'dynopf' or 'agc' (of {MODES}), not {mode!r}")
        if mode == "agc" and agc is None:
            raise ValueError("Plant: mode 'agc' needs AGCSettings")
        self.net, self.machines, self.init = net, machines, init
        self.output_dt = float(output_dt)
        first = SetpointSchedule(times=np.zeros(1), P_r=init.P_r0.reshape(1, -1))
        nb = 0 if storage is None else storage.n
        b0 = np.zeros(nb) if P_b_r0 is None else np.asarray(P_b_r0, dtype=float).reshape(nb)
        bat_first = StorageSchedule(times=np.zeros(1), P_b_r=b0.reshape(1, nb)) if nb else None
        storage = storage_of_run(storage, bat_first, net, init) if nb else None
        self._run = RunState(net, machines, init, mode, first, agc, storage, bat_first, f_nom=f_nom, rtol=rtol,
                         atol=atol, max_step=max_step, method=method, net_tol=net_tol, dense=dense)
        self.agc = agc
        self.t = 0.0
        self._last: SimResult | None = None

    @property
    def storage_ids(self) -> list:
        return [] if self._run.storage is None else list(self._run.storage.ids)

    def advance(self, t_end: float, P_r, load_times, P, Q, P_b_r=None, reset_agc: bool = False) -> SimResult:
        """Integrate from the current time to ``t_end`` with the set-points ``P_r`` [pu per generator]
        held (the AGC's base points in ``agc`` mode), the batteries' ``P_b_r`` [pu] held (0 when
        None), and the bus loads [pu] ``P[k]``, ``Q[k]`` (rows, one per entry of ``load_times``) in
        force from ``load_times[k]`` on; ``load_times[0]`` must be the current time.  Rows equal to
        the previous one are no restart.  ``reset_agc`` sets the AGC integrator to 0 first (the new
        base points carry what it had integrated).  Returns the interval's SimResult (the restart
        instants twice, as :func:`simulate` has them)."""
        wall0 = time.perf_counter()
        run, ng = self._run, self.machines.n_gen
        a0, t_end = self.t, float(t_end)
        if not t_end > a0 + TIME_TOL:
            raise ValueError(f"Plant.advance: t_end = {t_end} s is not after the plant's time {a0} s")
        lt = np.asarray(load_times, dtype=float)
        P, Q = np.atleast_2d(np.asarray(P, dtype=float)), np.atleast_2d(np.asarray(Q, dtype=float))
        if lt.ndim != 1 or not len(lt) or abs(lt[0] - a0) > TIME_TOL or np.any(np.diff(lt) <= TIME_TOL):
            raise ValueError("Plant.advance: load_times must start at the plant's time and increase")
        if P.shape != (len(lt), self.net.n_bus) or Q.shape != P.shape:
            raise ValueError(f"Plant.advance: P and Q need {len(lt)} rows x {self.net.n_bus} buses")
        P_r = np.asarray(P_r, dtype=float).reshape(ng)
        run.law.sched = SetpointSchedule(times=np.zeros(1), P_r=P_r.reshape(1, ng))
        if run.bat is not None:
            b = np.zeros(run.storage.n) if P_b_r is None else np.asarray(P_b_r, dtype=float).reshape(run.storage.n)
            run.bat.sched = StorageSchedule(times=np.zeros(1), P_b_r=b.reshape(1, -1))
        if reset_agc and run.law.mode == "agc":
            run.law.z, run.law.u = 0.0, 0.0
            if run.law.continuous:
                run.y[3 * ng] = 0.0
        keep = np.concatenate([[True], np.any(np.diff(P, axis=0) != 0, axis=1) | np.any(np.diff(Q, axis=0) != 0,
                                                                                             axis=1)])
        keep &= lt < t_end - TIME_TOL
        rows = np.flatnonzero(keep)
        inside = list(lt[rows[1:]]) + (agc_samples(self.agc, a0, t_end) if run.law.sampled else [])
        edges = [a0] + restarts(inside, a0, t_end) + [t_end]  # load changes and AGC samples, as simulate's
        row_at = np.searchsorted(lt[rows], np.array(edges[:-1]) + TIME_TOL, side="right") - 1
        dt = self.output_dt  # the instants k dt of simulate's output grid, the same floating-point values
        grid = np.arange(int(np.ceil(a0 / dt - 1e-9)), int(np.floor(t_end / dt + 1e-9)) + 1) * dt
        pieces = [run.segment(a, b, P[rows[j]], Q[rows[j]], grid)
                  for a, b, j in zip(edges[:-1], edges[1:], row_at)]
        self.t = t_end
        res = run.result(pieces, restart_times=np.array(edges[1:-1]), wall0=wall0)
        self._last = res
        return res

    def state(self) -> PlantState:
        """The state at the current time (the end of the last :meth:`advance`; the initial
        equilibrium before the first)."""
        run, ng = self._run, self.machines.n_gen
        y = run.y
        if self._last is None:
            init = self.init
            nb = 0 if run.bat is None else run.storage.n
            P_b = np.zeros(nb) if run.bat is None else run.bat.at(0.0)
            SoC = np.zeros(0) if run.bat is None else run.storage.SoC_0.copy()
            return PlantState(0.0, init.delta.copy(), init.dw.copy(), init.P_m.copy(), init.P_e.copy(),
                              np.angle(init.V), np.abs(init.V), float(run.law.z), P_b, SoC)
        last = self._last
        P_b = y[run.bat.iP].copy() if run.bat is not None else np.zeros(0)
        SoC = y[run.bat.iS].copy() if run.bat is not None else np.zeros(0)
        z = float(y[3 * ng]) if run.law.continuous else float(run.law.z)
        # P_m as the machines deliver it: the state clipped to the valve limits (sim.simulate), as result() reports it
        return PlantState(self.t, y[:ng].copy(), y[ng:2 * ng].copy(), np.clip(y[2 * ng:3 * ng], *run.valve),
                          last.P_e[-1].copy(),
                          last.theta[-1].copy(), last.V[-1].copy(), z, P_b, SoC)
