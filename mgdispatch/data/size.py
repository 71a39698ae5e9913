"""How big the LP and the simulations of a case will be, known from the workbook before anything is built.

:func:`estimate` counts the Case 0 LP's rows and columns from the settings (T, dt_D, dt_S, S, H)
and the table sizes (|N|, |E|, |G|), with the formulas of the paper formulation of
:mod:`mgdispatch.opf.model` (the larger of the two formulations in rows + columns; every line
flow limit assumed present, so an upper bound), and the memory that takes; likewise the
trajectories the three simulations keep.  :func:`check_size` refuses a case beyond the
:class:`~mgdispatch.limits.Limits`, naming the cells that make it big.  tests/test_limits.py
checks the counts against built instances and docs/untrusted_workbooks.md the memory figures.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import Issue
from ..limits import Limits, how_to_raise
from .case import Case
from .xlsx import SHEET_ROWS  # a sheet's rows: the header plus 1,048,575 rows of results

#: Memory per LP row or column when Pyomo builds and a solver solves it: about 3.3 KiB measured
#: (docs/performance.md: the x10-horizon shipboard LP, 900,125 rows + columns in the paper
#: formulation, peaked at 2892 MiB with the interpreter), rounded up to 4 KiB; plus the interpreter.
LP_BYTES_PER_ENTRY = 4096
BASE_BYTES = 300 * 1024**2
#: mgdispatch.sim.simulate's output spacing and largest step (defaults, used by the case studies).
SIM_STEP_S = 0.01
#: Simulations kept per run (Cases 0, 1, 2), and a factor 2 for the integrator's and the resampled copies.
SIM_CASES, SIM_COPIES = 3, 2


@dataclass(frozen=True)
class SizeEstimate:
    """Sizes of one case's runs (numbers may be huge: they are computed, not allocated)."""

    fast_steps: int  # |T^D| = T / dt_D
    setpoint_intervals: int  # |T^S| = T / dt_S
    lp_rows: int
    lp_columns: int
    lp_memory_bytes: float
    sim_points: int  # instants kept per simulation
    sim_restarts: int  # integrator restarts per simulation (each costs ~5 ms: 20,000 events took 115 s)
    sim_memory_bytes: float
    result_rows: int  # the longest sheet of results.xlsx (res_* tables are one row per element and step)


def _count(x: float) -> int:
    return int(round(x)) if math.isfinite(x) else 0


@dataclass(frozen=True)
class Counts:
    """The table sizes the estimate needs: |N|, |E|, |G|, the batteries and the events."""

    buses: int
    lines: int
    generators: int
    storage: int = 0
    events: int = 0

    @classmethod
    def of(cls, case: Case) -> "Counts":
        return cls(len(case.buses), len(case.lines), len(case.generators), len(case.storage),
                   len(case.tables["events"]))


def estimate(case: Case) -> SizeEstimate | None:
    """The sizes, or None while a needed setting is missing (its own error is reported elsewhere)."""
    return estimate_from(case.settings, Counts.of(case))


def estimate_from(s: dict, counts: Counts) -> SizeEstimate | None:
    """:func:`estimate` from the system settings ``s`` and the table sizes alone: what a file that is
    not yet a Case (a MATPOWER import) is checked by before its workbook is built."""
    T, dD, dS, S, H = (s.get(k) for k in ("T", "dt_D", "dt_S", "S", "H"))
    if None in (T, dD, dS, S, H) or not (T > 0 and dD > 0 and dS > 0):
        return None
    N, E, G, B = counts.buses, counts.lines, counts.generators, counts.storage
    n, n_s = _count(T / dD), _count(T / dS)
    cols = n * (2 * N + 7 * E + E * S + 7 * G + G * H + 4 * B) + G * n_s + G + B * n_s  # B: P_b, P_dis, P_ch, SoC; P_b_r
    rows = n * (2 * N + 7 * E + 7 * G + 3 * B) + 1  # B: (B1)-(B3)
    sample = s.get("agc_T_sample") or 0.0
    restarts = n_s + counts.events + (_count(T / sample) if sample > 0 else 0)
    points = _count(T / SIM_STEP_S) + n + 2 * restarts
    per_point = 7 * G + 2 * N + 3 + 3 * B  # dw, f_hz, P_m, P_e, Q_e, delta, P_r per generator; V, theta per bus; t, z,
    # dw_coi; P_b, P_b_r, SoC per battery
    return SizeEstimate(
        fast_steps=n, setpoint_intervals=n_s, lp_rows=rows, lp_columns=cols,
        lp_memory_bytes=float(LP_BYTES_PER_ENTRY) * (rows + cols) + BASE_BYTES,
        sim_points=points, sim_restarts=restarts, sim_memory_bytes=float(SIM_CASES * SIM_COPIES * 8) * points * per_point,
        result_rows=max(N, E, G, B, 1) * n)


def _gib(b: float) -> str:
    return f"{b / 1024**3:.3g} GiB"


def check_size(case: Case, limits: Limits | None = None) -> list[Issue]:
    """Errors for a case whose LP or simulations would exceed ``limits`` (or whose results cannot fit a
    spreadsheet), at the cell that makes it big, the message naming every cell that contributes."""
    return check_sizes(case.settings, Counts.of(case), lambda k: case.locator.cell("system", k, "value"), limits)


def check_sizes(s: dict, counts: Counts, cell_of=lambda k: None, limits: Limits | None = None) -> list[Issue]:
    """:func:`check_size` from the system settings ``s`` and the table sizes alone (``cell_of(setting)``:
    the cell of a setting, None for a default)."""
    est = estimate_from(s, counts)
    if est is None:
        return []
    limits = limits or Limits.current()
    N, E, G = counts.buses, counts.lines, counts.generators
    cell = {k: cell_of(k) for k in ("T", "dt_D", "S", "H", "agc_T_sample")}

    def at(k):
        return f"system!{cell[k]}" if cell[k] else f"system.{k} (default)"

    grid = (f"T = {s['T']:g} s / dt_D = {s['dt_D']:g} s = {est.fast_steps:g} fast steps ({at('T')}, {at('dt_D')})")
    tables = f"{N} buses, {E} lines, {G} generators"
    out = []
    lp_cap = limits.lp_memory_gib * 1024**3
    if est.lp_memory_bytes > lp_cap:
        n = est.fast_steps
        terms = {"S": n * E * s["S"], "H": n * G * s["H"], "T": n * (4 * N + 14 * E + 14 * G)}
        cause = max(terms, key=terms.get)
        out.append(Issue("system", cell[cause],
                         f"the Case 0 LP would have about {est.lp_rows:.3g} rows x {est.lp_columns:.3g} columns and "
                         f"need about {_gib(est.lp_memory_bytes)}, more than the limit of {_gib(lp_cap)}: {grid}, "
                         f"S = {s['S']} ({at('S')}), H = {s['H']} ({at('H')}), {tables}; shorten T, coarsen dt_D or "
                         f"use fewer segments, or {how_to_raise('lp_memory_gib')}"))
    sim_cap = limits.sim_memory_gib * 1024**3
    if est.sim_memory_bytes > sim_cap:
        sample = s.get("agc_T_sample") or 0.0
        extra = f", AGC samples every {sample:g} s ({at('agc_T_sample')})" if sample > 0 else ""
        k = "agc_T_sample" if sample > 0 and s["T"] / sample > s["T"] / SIM_STEP_S else "T"
        out.append(Issue("system", cell[k],
                         f"the simulations would keep about {est.sim_points:.3g} instants each and need about "
                         f"{_gib(est.sim_memory_bytes)}, more than the limit of {_gib(sim_cap)}: T = {s['T']:g} s "
                         f"({at('T')}) at the simulator's {SIM_STEP_S:g} s output step{extra}, {tables}; "
                         f"{how_to_raise('sim_memory_gib')}"))
    if est.sim_restarts > limits.sim_restarts:
        n_ev = counts.events
        sample = s.get("agc_T_sample") or 0.0
        k = "agc_T_sample" if sample > 0 and s["T"] / sample > max(n_ev, est.setpoint_intervals) else None
        out.append(Issue("system" if k else "events", cell[k] if k else None,
                         f"the simulations would restart their integrator about {est.sim_restarts:,} times (every "
                         f"set-point interval, each of the {n_ev} events" + (f", every AGC sample of {sample:g} s" if
                                                                                sample > 0 else "")
                         + f"), more than the limit of {limits.sim_restarts:,}; {how_to_raise('sim_restarts')}"))
    if est.result_rows > SHEET_ROWS - 1 and not out:
        out.append(Issue("system", cell["T"],
                         f"the results would need {est.result_rows:.3g} rows per sheet ({grid} x {max(N, E, G)} "
                         f"elements), more than a spreadsheet's {SHEET_ROWS:,} rows; shorten T or coarsen dt_D"))
    return out


def check_security_size(case: Case, event_steps: list[int], limits: Limits | None = None) -> list[Issue]:
    """An error where the security LP (Case 0's LP plus one copy of its fast-grid part per contingency,
    from the event's step ``k`` on: about (|T^D| - k) / |T^D| of it) would exceed ``lp_memory_gib``,
    before it is built (mgdispatch.opf.security)."""
    est = estimate(case)
    if est is None or not event_steps:
        return []
    limits = limits or Limits.current()
    n = est.fast_steps
    share = 1.0 + sum(max(n - k, 0) / n for k in event_steps)
    need = float(LP_BYTES_PER_ENTRY) * (est.lp_rows + est.lp_columns) * share + BASE_BYTES
    cap = limits.lp_memory_gib * 1024**3
    if need <= cap:
        return []
    return [Issue("contingencies", None,
                  f"the security LP of {len(event_steps)} contingencies would be {share:.3g} x the Case 0 LP and need "
                  f"about {_gib(need)}, more than the limit of {_gib(cap)}: consider fewer rows (considered = no), "
                  f"later events, or {how_to_raise('lp_memory_gib')}")]
