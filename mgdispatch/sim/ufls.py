"""Under-frequency load-shedding relays as stages (issue 27 item 2; docs/simulation.md).

A stage has a threshold f_s [Hz], a delay d_s [s] and what it sheds: a fraction of named loads.  It
measures the frequency of the centre of inertia of the machines online (on a ship's or a small
island's buses the machines swing together within a few mHz: docs/decisions.md), picks up when that
frequency falls below f_s, resets when it rises above f_s again, and operates when it has stayed
below f_s for d_s without a break (a definite-time relay).  It operates at most once; from then on
its loads are off the network: :attr:`UFLSStage.shed` gives the bus loads it removes at an instant
(its fraction of the named loads as connected then), evaluated at every restart of the run, so the
shed part follows the loads' schedule (every load change is a restart).

The simulator (:func:`mgdispatch.sim.simulate`) integrates each segment with one event function per
stage not yet operated (non-terminal: a pickup changes nothing in the plant), reads from the
crossings whether a stage operates inside the segment, and if so integrates the segment again up to
that instant (the same steps: the trajectory up to it is the same) and restarts there with the
stage's loads removed.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ._arrays import TIME_TOL, coi_weights


@dataclass(frozen=True)
class UFLSStage:
    """One relay stage: ``f_hz`` threshold, ``delay`` [s], ``shed(t) -> (P, Q)`` the bus loads [pu]
    it keeps off the network at t once operated (``load_ids``: what it names, for the results)."""

    id: str
    f_hz: float
    delay: float
    shed: Callable[[float], tuple[np.ndarray, np.ndarray]] = field(repr=False)
    load_ids: tuple[str, ...] = ()


@dataclass(frozen=True)
class Operation:
    """A stage that operated: when [s], and the active and reactive load it removed [pu]."""

    stage: str
    t: float
    P: float
    Q: float


class Relays:
    """The stages of one run and their state (armed, picked up since when, operated); :meth:`shed_at`
    the bus loads [pu] the operated ones keep off the network."""

    def __init__(self, stages: list[UFLSStage], f_nom: float, n_bus: int):
        ids = [s.id for s in stages]
        if len(set(ids)) != len(ids):
            raise ValueError(f"ufls: stage ids must be unique, got {ids}")
        for s in stages:
            if not (np.isfinite(s.f_hz) and 0 < s.f_hz < f_nom):
                raise ValueError(f"ufls stage {s.id!r}: threshold {s.f_hz} Hz must be in (0, f_nom = {f_nom})")
            if not (np.isfinite(s.delay) and s.delay >= 0):
                raise ValueError(f"ufls stage {s.id!r}: delay {s.delay} s must be >= 0")
        self.stages, self.f_nom = list(stages), f_nom
        self.picked: list[float | None] = [None] * len(stages)
        self.done = [False] * len(stages)
        self.n_bus = n_bus
        self.operations: list[Operation] = []

    def armed(self) -> list[int]:
        return [i for i, d in enumerate(self.done) if not d]

    def events(self, M: np.ndarray, on: np.ndarray, ng: int) -> list:
        """One event function per armed stage: the COI frequency minus its threshold, in pu."""
        w = coi_weights(M, on)
        out = []
        for i in self.armed():
            level = self.stages[i].f_hz / self.f_nom - 1.0

            def g(t, y, level=level):
                return float(w @ y[ng:2 * ng]) - level
            out.append(g)
        return out

    def first_operation(self, a: float, b: float, y_a: np.ndarray, M, on, ng: int,
                        t_events: list) -> tuple[float | None, list[int], list[float | None]]:
        """From the crossings of one integrated segment [a, b]: the earliest instant a stage operates
        in (a, b] (None: none does), the armed stages that operate then, and every armed stage's
        pickup as it stands at that instant (or at b)."""
        w = coi_weights(M, on)
        dw_coi = float(w @ y_a[ng:2 * ng])
        walks = [(i, self._walk(i, a, b, dw_coi, c)) for i, c in zip(self.armed(), t_events)]
        found = {i: t_op for i, (t_op, _) in walks if t_op is not None}
        if not found:
            return None, [], [picked for _, (_, picked) in walks]
        t_first = min(found.values())
        now = [i for i, t in found.items() if t <= t_first + TIME_TOL]
        picked = [self._walk(i, a, t_first, dw_coi, [c for c in cr if c <= t_first + TIME_TOL])[1]
                  for i, cr in zip(self.armed(), t_events)]
        return t_first, now, picked

    def _walk(self, i: int, a: float, b: float, dw_coi_a: float, crossings) -> tuple[float | None, float | None]:
        """Stage i over [a, b]: (the instant it operates or None, its pickup at the end)."""
        s = self.stages[i]
        below = dw_coi_a < s.f_hz / self.f_nom - 1.0
        # the frequency is continuous: below at a, the stage picked up before (or at a, the run's start)
        picked = (self.picked[i] if self.picked[i] is not None else a) if below else None
        for c in sorted(float(x) for x in crossings):  # the crossings alternate, from the side at a
            if picked is not None:  # below: this crossing goes up, and resets the stage
                if picked + s.delay <= c + TIME_TOL:
                    return max(picked + s.delay, a), picked
                picked = None
            else:  # above: this crossing goes down, and picks the stage up
                picked = c
        if picked is not None and picked + s.delay <= b + TIME_TOL:
            return max(picked + s.delay, a), picked
        return None, picked

    def shed_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The bus loads [pu] the operated stages keep off the network at t."""
        P, Q = np.zeros(self.n_bus), np.zeros(self.n_bus)
        for i, d in enumerate(self.done):
            if d:
                p, q = self.stages[i].shed(t)
                P, Q = P + p, Q + q
        return P, Q

    def operate_due(self, a: float, y: np.ndarray, M, on, ng: int) -> None:
        """Operate the armed stages that are due at ``a`` itself, before a segment from ``a`` is integrated:
        a stage without delay whose threshold the frequency is below at ``a`` (the centre of inertia
        jumps where a trip changes its weights)."""
        armed = self.armed()
        if not armed:
            return
        t_op, which, picked = self.first_operation(a, a, y, M, on, ng, [[] for _ in armed])
        self.keep(picked)
        if t_op is not None:
            self.operate(which, a)

    def keep(self, picked: list[float | None]) -> None:
        """Store the armed stages' pickups at the end of a piece."""
        for i, p in zip(self.armed(), picked):
            self.picked[i] = p

    def operate(self, which: list[int], t: float) -> None:
        """The stages ``which`` operate at t: their loads come off the network."""
        for i in which:
            s = self.stages[i]
            P, Q = s.shed(t)
            self.done[i] = True
            self.picked[i] = None
            self.operations.append(Operation(s.id, float(t), float(np.sum(P)), float(np.sum(Q))))
