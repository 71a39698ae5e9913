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
#: The interior point's work on Case 0, estimated before anything is built (issue 26).  Each iteration factors
#: the fast grid's time chain, whose every separator holds every machine's state (the network couples them at
#: each fast step: docs/decisions.md, "Why case118's Case 0 does not finish"), so the factor grows with the fast
#: steps and a power of the machines.  Measured with Clarabel and faer on 2 cores (docs/performance.md, "Case 0's
#: work from its machines"): at SOLVE_REF_STEPS fast steps and SOLVE_REF_MACHINES machines (MATPOWER's case118)
#: SOLVE_REF_S per iteration (176 s for 58) and FACTOR_REF_BYTES of factorization above the built LP; from 54 to
#: 110 machines the time grew as about machines^SOLVE_MACHINE_EXPONENT (machines^3.3 to 80, machines^5.1 from 80
#: to 110) and the memory as machines^FACTOR_MACHINE_EXPONENT (2.56 fitted); SOLVE_ITERATIONS iterations (35-58).
SOLVE_REF_S, SOLVE_REF_STEPS, SOLVE_REF_MACHINES = 3.0, 150, 54
SOLVE_MACHINE_EXPONENT, SOLVE_ITERATIONS = 4.0, 45
FACTOR_REF_BYTES, FACTOR_MACHINE_EXPONENT = 591 * 1024**2, 2.5
#: Above this estimated solve [s] validation warns and the solve logs it before it starts (never a refusal).
SLOW_CASE0_S = 600.0
#: What to change where the machines coupled at each fast step make Case 0 big or slow (both messages).
FEWER_STEPS_OR_MACHINES = ("coarsen dt_D, shorten T, or model fewer machines (the units of one plant at one bus as one "
                           "equivalent machine)")


@dataclass(frozen=True)
class SizeEstimate:
    """Sizes of one case's runs (numbers may be huge: they are computed, not allocated)."""

    fast_steps: int  # |T^D| = T / dt_D
    setpoint_intervals: int  # |T^S| = T / dt_S
    lp_rows: int
    lp_columns: int
    lp_memory_bytes: float  # building the LP and the interior point's factorization (lp_factor_bytes)
    lp_factor_bytes: float  # the interior point's factorization of Case 0's fast grid (0 for the standard OPF)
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


#: The LP studies sized per study (issue 26 item 3): Case 0's dynamics-aware OPF over the horizon, and
#: the standard OPF, one step (what Cases 1 and 2 start from).
STUDIES = {"case0": "the Case 0 LP", "standard": "the standard OPF's LP"}


def estimate(case: Case, study: str = "case0") -> SizeEstimate | None:
    """The sizes (``study``'s LP: Case 0's, or the one-step standard OPF's), or None while a needed
    setting is missing (its own error is reported elsewhere)."""
    return estimate_from(case.settings, Counts.of(case), study)


def estimate_from(s: dict, counts: Counts, study: str = "case0") -> SizeEstimate | None:
    """:func:`estimate` from the system settings ``s`` and the table sizes alone: what a file that is
    not yet a Case (a MATPOWER import) is checked by before its workbook is built.  ``study``
    "standard": the LP of the one step t0 (T^D and T^S of one member); the simulations' numbers are
    the same for both."""
    T, dD, dS, S, H = (s.get(k) for k in ("T", "dt_D", "dt_S", "S", "H"))
    if None in (T, dD, dS, S, H) or not (T > 0 and dD > 0 and dS > 0):
        return None
    if study not in STUDIES:
        raise ValueError(f"study must be one of {tuple(STUDIES)}, not {study!r}")
    N, E, G, B = counts.buses, counts.lines, counts.generators, counts.storage
    n_sim = _count(T / dD)
    n, n_s = (n_sim, _count(T / dS)) if study == "case0" else (1, 1)
    # the network's families (balances, flows, losses, Q^e) at each network step: every fast step in the
    # paper's formulation; with fast_grid = reduced at most t0, both sides of each event and each interval's
    # end (opf.fast_grid), the machines' families (and Eq. (R1)'s row per machine) at every step
    n_net = n if s.get("fast_grid", "network") != "reduced" else min(n, 2 + n_s + 2 * counts.events)
    cols = (n_net * (2 * N + 7 * E + E * S + G) + n * (6 * G + G * H + 4 * B)
            + G * n_s + G + B * n_s)  # B: P_b, P_dis, P_ch, SoC; P_b_r
    rows = n_net * (2 * N + 7 * E + G) + n * (6 * G + 3 * B) + 1  # B: (B1)-(B3)
    sample = s.get("agc_T_sample") or 0.0
    restarts = _count(T / dS) + counts.events + (_count(T / sample) if sample > 0 else 0)
    points = _count(T / SIM_STEP_S) + n_sim + 2 * restarts
    per_point = 7 * G + 2 * N + 3 + 3 * B  # dw, f_hz, P_m, P_e, Q_e, delta, P_r per generator; V, theta per bus; t, z,
    # dw_coi; P_b, P_b_r, SoC per battery
    factor = factor_bytes(n, G) if study == "case0" else 0.0
    return SizeEstimate(
        fast_steps=n_sim, setpoint_intervals=_count(T / dS), lp_rows=rows, lp_columns=cols,
        lp_memory_bytes=float(LP_BYTES_PER_ENTRY) * (rows + cols) + BASE_BYTES + factor, lp_factor_bytes=factor,
        sim_points=points, sim_restarts=restarts, sim_memory_bytes=float(SIM_CASES * SIM_COPIES * 8) * points * per_point,
        result_rows=max(N, E, G, B, 1) * n_sim)


def system_place(key: str, cell: str | None) -> str:
    """Where a system setting is, for a message: its cell (``system!B6``), or that the schema's default holds."""
    return f"system!{cell}" if cell else f"system.{key} (default)"


def fast_grid_share(steps: int, event_steps) -> float:
    """The security LP's fast grid as a multiple of Case 0's: each contingency repeats it from its event's
    step k on, (|T^D| - k) / |T^D| of it."""
    return 1.0 + sum(max(steps - k, 0) / steps for k in event_steps)


def factor_bytes(steps: float, machines: int) -> float:
    """The interior point's factorization of a fast grid of ``steps`` steps coupling ``machines`` machines [bytes]:
    FACTOR_REF_BYTES x (steps / SOLVE_REF_STEPS) x (machines / SOLVE_REF_MACHINES)^FACTOR_MACHINE_EXPONENT."""
    return FACTOR_REF_BYTES * (steps / SOLVE_REF_STEPS) * (machines / SOLVE_REF_MACHINES) ** FACTOR_MACHINE_EXPONENT


def case0_solve_s(s: dict, counts: Counts) -> float | None:
    """Case 0's estimated interior-point time [s] on a 2-core machine (the constants above): SOLVE_ITERATIONS
    x SOLVE_REF_S x (fast steps / SOLVE_REF_STEPS) x (machines / SOLVE_REF_MACHINES)^SOLVE_MACHINE_EXPONENT;
    None while a needed setting is missing.  An order of magnitude where it matters (35 machines and more,
    minutes to hours; below, the solver's fixed costs dominate and it is low), for a warning before a long
    wait, never a refusal: docs/performance.md has its error."""
    T, dD = s.get("T"), s.get("dt_D")
    if T is None or dD is None or not (T > 0 and dD > 0) or counts.generators == 0:
        return None
    return (SOLVE_ITERATIONS * SOLVE_REF_S * (T / dD / SOLVE_REF_STEPS)
            * (counts.generators / SOLVE_REF_MACHINES) ** SOLVE_MACHINE_EXPONENT)


def duration_text(seconds: float) -> str:
    """A duration for a message: seconds below 2 min, minutes below 2 h, hours above (each unit chosen after
    rounding to it, so 119.6 s is "2 min", not "120 s"); "< 1 s" below half a second."""
    if seconds < 0.5:
        return "< 1 s"
    if round(seconds) < 120:
        return f"{round(seconds)} s"
    return f"{round(seconds / 60)} min" if round(seconds / 60) < 120 else f"{seconds / 3600:.1f} h"


def slow_case0_issue(s: dict, counts: Counts, cell_of=lambda k: None, share: float = 1.0,
                     what: str = "Case 0", dt_source: str | None = None, also: str | None = None) -> Issue | None:
    """A warning when Case 0's estimated solve (:func:`case0_solve_s`) x ``share`` exceeds SLOW_CASE0_S, naming
    the cells of the fast steps and what to change; None otherwise.  Validation reports it and the solve logs
    it; ``share``, ``what``, ``dt_source`` (where an LP's own dt_D comes from, in place of dt_D's cell) and
    ``also`` (one more way to shorten it) are an extension's (the security LP: its scenarios' copies of the
    fast grid, and its grid of security_lp)."""
    est = case0_solve_s(s, counts)
    est = None if est is None else est * share
    if est is None or est <= SLOW_CASE0_S:
        return None
    cell = {k: cell_of(k) for k in ("T", "dt_D")}

    def at(k):
        return system_place(k, cell[k])

    G, steps = counts.generators, _count(s["T"] / s["dt_D"])
    ref = SOLVE_ITERATIONS * SOLVE_REF_S
    return Issue("system", cell["dt_D"],
                 f"{what} couples its {G} machines at each of its {steps} fast steps (T = {s['T']:g} s ({at('T')}) / "
                 f"dt_D = {s['dt_D']:g} s ({dt_source or at('dt_D')})): its interior point is estimated at about {duration_text(est)} "
                 f"on 2 cores, where {SOLVE_REF_MACHINES} machines over {SOLVE_REF_STEPS} steps take about "
                 f"{duration_text(ref)} (each iteration factors that coupling: time ~ fast steps x machines^"
                 f"{SOLVE_MACHINE_EXPONENT:g}, docs/performance.md); the standard OPF is not affected. To shorten it: "
                 f"{FEWER_STEPS_OR_MACHINES}" + (f"; {also}" if also else ""), "warning")


def _gib(b: float) -> str:
    return f"{b / 1024**3:.3g} GiB"


def check_size(case: Case, limits: Limits | None = None) -> list[Issue]:
    """Errors for a case whose LP or simulations would exceed ``limits`` (or whose results cannot fit a
    spreadsheet), at the cell that makes it big, the message naming every cell that contributes; and
    for a parameter that makes the simulation too stiff for its integrator (check_stiffness)."""
    cell = lambda k: case.locator.cell("system", k, "value")  # noqa: E731
    return check_sizes(case.settings, Counts.of(case), cell, limits) + check_stiffness(case, limits)


def lp_size_issue(s: dict, counts: Counts, study: str, cell_of=lambda k: None, limits: Limits | None = None,
                  severity: str = "error") -> Issue | None:
    """The issue of ``study``'s LP (:data:`STUDIES`) when its estimated memory exceeds
    ``limits.lp_memory_gib`` (None otherwise), at the cell that makes it big, naming every cell that
    contributes: what a study is refused by when it is built (mgdispatch.opf.problem)."""
    est = estimate_from(s, counts, study)
    limits = limits or Limits.current()
    lp_cap = limits.lp_memory_gib * 1024**3
    if est is None or est.lp_memory_bytes <= lp_cap:
        return None
    N, E, G = counts.buses, counts.lines, counts.generators
    cell = {k: cell_of(k) for k in ("T", "dt_D", "S", "H")}

    def at(k):
        return system_place(k, cell[k])

    n = est.fast_steps if study == "case0" else 1
    terms = {"S": n * E * s["S"], "H": n * G * s["H"], "T": n * (4 * N + 14 * E + 14 * G)}
    cause = max(terms, key=terms.get)
    grid = (f"T = {s['T']:g} s / dt_D = {s['dt_D']:g} s = {est.fast_steps:g} fast steps ({at('T')}, {at('dt_D')}), "
            if study == "case0" else "one step, ")
    fix = "shorten T, coarsen dt_D or use fewer segments" if study == "case0" else "use fewer segments"
    factor = ""
    if est.lp_factor_bytes > 0.5 * est.lp_memory_bytes:  # the machines' coupling, not the rows, makes it big
        cause, fix = "dt_D", FEWER_STEPS_OR_MACHINES
        factor = (f" ({_gib(est.lp_factor_bytes)} of it the interior point's factorization, which couples the {G} "
                  "machines at each fast step: it grows as fast steps x machines^"
                  f"{FACTOR_MACHINE_EXPONENT:g}, docs/performance.md)")
    return Issue("system", cell[cause] if cause != "T" or study == "case0" else None,
                 f"{STUDIES[study]} would have about {est.lp_rows:.3g} rows x {est.lp_columns:.3g} columns and "
                 f"need about {_gib(est.lp_memory_bytes)}{factor}, more than the limit of {_gib(lp_cap)}: {grid}"
                 f"S = {s['S']} ({at('S')}), H = {s['H']} ({at('H')}), {N} buses, {E} lines, {G} generators; {fix}, "
                 f"or {how_to_raise('lp_memory_gib')}", severity)


def check_sizes(s: dict, counts: Counts, cell_of=lambda k: None, limits: Limits | None = None) -> list[Issue]:
    """:func:`check_size` from the system settings ``s`` and the table sizes alone (``cell_of(setting)``:
    the cell of a setting, None for a default).  The LP's memory is checked per study: an error when
    even the standard OPF's LP (one step) is too big; a warning when only Case 0's is (it is refused
    when it is built, mgdispatch.opf.problem.check_lp_size, and the standard OPF still runs)."""
    est = estimate_from(s, counts)
    if est is None:
        return []
    limits = limits or Limits.current()
    N, E, G = counts.buses, counts.lines, counts.generators
    cell = {k: cell_of(k) for k in ("T", "dt_D", "S", "H", "agc_T_sample")}

    def at(k):
        return system_place(k, cell[k])

    grid = (f"T = {s['T']:g} s / dt_D = {s['dt_D']:g} s = {est.fast_steps:g} fast steps ({at('T')}, {at('dt_D')})")
    tables = f"{N} buses, {E} lines, {G} generators"
    out = []
    lp = lp_size_issue(s, counts, "standard", cell_of, limits)
    if lp is None:
        lp = lp_size_issue(s, counts, "case0", cell_of, limits, severity="warning")
        if lp is not None:
            lp = Issue(lp.sheet, lp.cell, lp.message + " (Case 0 is refused when it is built; the standard OPF "
                                                     "runs)", "warning")
    if lp is not None:
        out.append(lp)
    slow = slow_case0_issue(s, counts, cell_of)
    if slow is not None and not any(i.severity == "error" for i in out):
        out.append(slow)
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
    if est.result_rows > SHEET_ROWS - 1 and not any(i.severity == "error" for i in out):
        out.append(Issue("system", cell["T"],
                         f"the results would need {est.result_rows:.3g} rows per sheet ({grid} x {max(N, E, G)} "
                         f"elements), more than a spreadsheet's {SHEET_ROWS:,} rows; shorten T or coarsen dt_D"))
    return out


#: The stability interval of the simulator's integrator on the negative real axis, |h lambda| <= R_STABLE
#: (scipy's RK45, Dormand-Prince 5(4): its stability function from the tableau, 3.3066; 2.3-3.4 for the
#: damped oscillatory modes of a droop loop, 60-88 degrees from that axis).  An explicit integrator takes
#: steps h <= R_STABLE / |lambda| for the fastest mode lambda whatever its accuracy asks, so the cost of a
#: simulation grows with |lambda| beyond R_STABLE / SIM_STEP_S (330 /s): measured on shipboard18_bess
#: (mgdispatch run, LP and three simulations), 14.5 s at K_b = 40 (35 /s), 32 s at 2000 /s, 63 s at
#: 6000 /s, 178 s at 19,000 /s (K_b = 3e8), minutes more at K_b = 1e9 (35,000 /s).
R_STABLE = 3.3


def fastest_modes(case: Case) -> tuple[list[tuple[str, str, float, str, str]], float]:
    """The fastest mode [1/s] each governor, each AVR ((1 + K_A) / T_A, a bound: the bus voltage moves
    by at most the EMF's change) and the batteries give the simulation, estimated from
    their loops (docs/untrusted_workbooks.md, "Stiffness"): rows ``(sheet, key, rate, column, stable
    range of that column)``, the column being the one that sets the rate, and the rate to compare.

    With M_sys = sum M_g (the centre of inertia the batteries measure), per generator the governor
    loop s^2 + s/tau + inv_R/(M tau) (Eqs. 19-20 of one machine) and the damping D/M:
    ``max(1/tau, sqrt(inv_R / (M tau)), D / M)``.  The batteries together (a battery's injection
    moves d(dw_coi)/dt by P_b / M_sys, which its M_b term feeds back): the lag and inertia term
    ``max_b 1/tau_b + sum_b M_b / (tau_b M_sys)`` (the rank-one loop's largest real rate) and the droop
    term ``sqrt(sum_b K_b / (tau_b M_sys))``.  For one unit each is the magnitude of its loop's
    fastest root or a bound on it: within 2 % of the Jacobian's eigenvalues on shipboard18_bess
    (tests/test_limits.py)."""
    def num(x) -> float:
        try:
            x = float(x)
        except (TypeError, ValueError):
            return math.nan
        return x if math.isfinite(x) else math.nan

    G = case.generators
    M = [num(m) for m in G["M"]] if len(G) else []
    M_sys = sum(m for m in M if m > 0)
    out: list[tuple[str, str, float, str, str]] = []
    lam = 0.0
    for key, row in G.iterrows():
        m, d, tau, r = (num(row[c]) for c in ("M", "D", "tau", "inv_R"))
        if not (m > 0 and tau > 0 and d >= 0 and r >= 0):
            continue
        terms = {"tau": 1 / tau, "inv_R": math.sqrt(r / (m * tau)), "D": d / m}
        col = max(terms, key=terms.get)
        rng = {"tau": lambda L, m=m, r=r: f"tau >= {max(1 / L, r / (L * L * m)):.3g} s",
               "inv_R": lambda L, m=m, tau=tau: f"inv_R <= {L * L * m * tau:.3g} (with tau = {tau:g} s, M = {m:g} s)",
               "D": lambda L, m=m: f"D <= {L * m:.3g} (with M = {m:g} s)"}[col]
        out.append(("generators", str(key), terms[col], col, rng))
        k_a, t_a = num(row.get("avr_K")), num(row.get("avr_T"))
        if k_a > 0 and t_a > 0:  # the AVR loop: T_A dE/dt = K_A (V_ref - |V|) - E, d|V|/dE <= 1 at the bus
            out.append(("generators", str(key), (1 + k_a) / t_a, "avr_T",
                        lambda L, k_a=k_a: f"avr_T >= {(1 + k_a) / L:.3g} s (with avr_K = {k_a:g})"))
    st = case.storage
    if len(st) and M_sys > 0:
        rows = {str(k): tuple(num(row[c]) for c in ("tau_b", "K_b", "M_b")) for k, row in st.iterrows()}
        rows = {k: v for k, v in rows.items() if v[0] > 0 and v[1] >= 0 and v[2] >= 0}
        if rows:
            inv_tau = max(1 / t for t, _, _ in rows.values())
            inertia = {k: mb / (t * M_sys) for k, (t, _, mb) in rows.items()}
            droop = {k: kb / (t * M_sys) for k, (t, kb, _) in rows.items()}
            lag = inv_tau + sum(inertia.values())
            osc = math.sqrt(sum(droop.values()))
            if osc >= lag:
                k = max(droop, key=droop.get)
                t = rows[k][0]
                rest = sum(droop.values()) - droop[k]
                rng = lambda L, t=t, rest=rest: (f"K_b <= {max(t * (L * L - rest) * M_sys, 0.0):.3g} (with tau_b = {t:g} "
                                                 f"s, the machines' sum M = {M_sys:g} s)")
                out.append(("storage", k, osc, "K_b", rng))
            elif sum(inertia.values()) >= inv_tau:
                k = max(inertia, key=inertia.get)
                t = rows[k][0]
                rest = sum(inertia.values()) - inertia[k]
                rng = lambda L, t=t, rest=rest: (f"M_b <= {max(t * (L - inv_tau - rest) * M_sys, 0.0):.3g} (with tau_b "
                                                 f"= {t:g} s, the machines' sum M = {M_sys:g} s)")
                out.append(("storage", k, lag, "M_b", rng))
            else:
                k = min(rows, key=lambda k: rows[k][0])
                rest = sum(inertia.values()) - inertia[k]
                mb = rows[k][2]
                rng = lambda L, mb=mb, rest=rest: (f"tau_b >= {(1 + mb / M_sys) / max(L - rest, 1e-300):.3g} s (with "
                                                   f"M_b = {mb:g}, the machines' sum M = {M_sys:g} s)")
                out.append(("storage", k, lag, "tau_b", rng))
    for *_, rate, _, _ in out:
        lam = max(lam, rate)
    return out, lam


def check_stiffness(case: Case, limits: Limits | None = None) -> list[Issue]:
    """An error at the cell of each governor or battery whose loop would be faster than
    ``limits.sim_fastest_mode`` (fastest_modes), with the stable range of that cell: the simulator's
    explicit integrator would take steps of R_STABLE / rate and not finish in any useful time."""
    limits = limits or Limits.current()
    L = limits.sim_fastest_mode
    out = []
    for sheet, key, rate, col, rng in fastest_modes(case)[0]:
        if rate > L:
            out.append(Issue(sheet, case.locator.cell(sheet, key, col),
                             f"{'generator' if sheet == 'generators' else 'storage'} {key!r}: {col} = "
                             f"{case.tables[sheet].loc[key, col]:g}{' s' if col in ('tau', 'tau_b') else ''} makes the simulation's fastest mode about "
                             f"{rate:.3g} /s, beyond the {L:g} /s its integrator takes: its steps would shrink to "
                             f"{R_STABLE / rate:.2g} s (from {SIM_STEP_S:g} s) and the simulations take about "
                             f"{rate * SIM_STEP_S / R_STABLE:.2g} x as long; the stable range is {rng(L)} "
                             f"(docs/untrusted_workbooks.md, \"Stiffness\"), or {how_to_raise('sim_fastest_mode')}"))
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
    share = fast_grid_share(n, event_steps)
    need = (float(LP_BYTES_PER_ENTRY) * (est.lp_rows + est.lp_columns) + est.lp_factor_bytes) * share + BASE_BYTES
    cap = limits.lp_memory_gib * 1024**3
    if need <= cap:
        return []
    return [Issue("contingencies", None,
                  f"the security LP of {len(event_steps)} contingencies would be {share:.3g} x the Case 0 LP and need "
                  f"about {_gib(need)}, more than the limit of {_gib(cap)}: consider fewer rows (considered = no), "
                  f"later events, or {how_to_raise('lp_memory_gib')}")]
