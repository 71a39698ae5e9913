"""Size blow-ups are refused at validate, at the cell that causes them, before anything is built;
the limits are the user's to raise (mgdispatch.limits, mgdispatch.data.size).

The LP counts are checked against instances Pyomo actually builds (an independent count); the
memory figure per row and column is a measured one (docs/performance.md) and only its use is tested.
"""
from __future__ import annotations

import pytest

from mgdispatch.cli import main
from mgdispatch.data.records import case_from_records, records_of
from mgdispatch.data.size import SIM_STEP_S, estimate
from mgdispatch.data.validate import read_case, validate_workbook
from mgdispatch.errors import WorkbookError
from mgdispatch.limits import ENV, Limits

from conftest import SHIP, TINY


def variant(src, name="variant", limits=None, **settings):
    rec = records_of(read_case(src))
    rec["system"].update(settings)
    if "T" in settings:  # contingencies after a shortened horizon would be errors (t <= T - dt_D)
        rec["contingencies"] = [r for r in rec.get("contingencies", []) if r["t"] < settings["T"]]
    return case_from_records(rec, name) if limits is None else _with_limits(rec, name, limits)


def _with_limits(rec, name, limits):
    import io

    from mgdispatch.data.xlsx_write import build_workbook

    buf = io.BytesIO()
    build_workbook(rec).save(buf)
    return read_case(buf.getvalue(), name=name, limits=limits)


def errors_of(src, **settings) -> list[str]:
    with pytest.raises(WorkbookError) as exc:
        variant(src, **settings)
    return [str(i) for i in exc.value.issues if i.severity == "error"]


def issues_of(src, **settings) -> list[str]:
    """Every issue (errors and warnings) of the variant, whether it is refused or not."""
    try:
        return [str(i) for i in variant(src, **settings).issues]
    except WorkbookError as exc:
        return [str(i) for i in exc.issues]


@pytest.mark.parametrize("src, settings", [
    (TINY, {}), (SHIP, {}), (SHIP, {"S": 3, "H": 5, "T": 5.0}), (SHIP, {"S": 7, "H": 2, "T": 10.0}),
])
def test_lp_size_estimate_matches_the_built_instance(src, settings):
    """The estimate counts the paper formulation exactly when every line has both flow limits (the
    shipboard case), bounds it otherwise (tiny2 has none), and bounds the compact formulation's
    rows + columns: the counts Pyomo reports for the built instances are the independent check."""
    from mgdispatch.opf.solve import build_instance

    case = variant(src, **settings)
    est = estimate(case)
    paper = build_instance(case, formulation="paper")
    compact = build_instance(case, formulation="compact")
    assert est.lp_columns == paper.nvariables()  # the variables do not depend on the limits
    if case.lines[["P_ij_max", "Q_ij_max"]].notna().all().all():
        assert est.lp_rows == paper.nconstraints()
    assert est.lp_rows >= paper.nconstraints()
    assert est.lp_rows + est.lp_columns >= compact.nvariables() + compact.nconstraints()
    assert est.fast_steps == len(paper.TD) and est.setpoint_intervals == len(paper.TS)


def test_sim_points_estimate_bounds_the_simulated_instants():
    """The three simulations of tiny2 keep no more instants than estimated (their own count)."""
    from mgdispatch.studies.paper.cases import run_case_studies

    case = read_case(TINY)
    results = run_case_studies(case)
    est = estimate(case)
    for r in results.values():
        assert len(r.sim.t) <= est.sim_points
    assert est.sim_points >= case.settings["T"] / SIM_STEP_S


@pytest.mark.parametrize("settings, cell, what", [
    # the issue's horizon and step: Case 0's LP (a warning at validate, refused when built, issue 26)
    ({"T": 1e5, "dt_D": 1e-6}, "T", "warning: the Case 0 LP would have about"),
    ({"S": 10**6}, "S", "the standard OPF's LP would have about"),  # too big even for one step: an error
    ({"H": 10**6}, "H", "the standard OPF's LP would have about"),
    ({"agc_T_sample": 1e-6}, "agc_T_sample", "the simulations would keep about"),
])
def test_size_blow_ups_are_refused_at_their_cell(settings, cell, what):
    base = read_case(SHIP)
    where = f"system!{base.locator.cell('system', cell, 'value')}"
    errs = issues_of(SHIP, **settings) if what.startswith("warning") else errors_of(SHIP, **settings)
    mine = [e for e in errs if e.startswith(f"{where}: {what}")]
    assert mine, errs
    assert "--limit" in mine[0] and ENV in mine[0]
    for k in settings:  # every cell that contributes is named
        assert f"system!{base.locator.cell('system', k, 'value')}" in mine[0]


def test_a_raised_limit_lets_the_same_case_validate():
    """S = 2,000,000 on the shipboard case: the standard OPF's one step alone has 18 lines x 2e6 loss
    segments = 3.6e7 columns, some 137 GiB estimated (x 4096 B): refused at the default 8 GiB, accepted
    when the user raises lp_memory_gib (nothing is built here)."""
    with pytest.raises(WorkbookError, match="standard OPF's LP .* more than the limit of 8 GiB"):
        variant(SHIP, S=2_000_000)
    case = variant(SHIP, S=2_000_000, limits=Limits(lp_memory_gib=1e6))
    assert estimate(case, "standard").lp_columns > 3.6e7


def test_the_lp_memory_is_checked_per_study(monkeypatch):
    """Issue 26 item 3: S = 2000 on the shipboard case, about 5.4e6 columns and 21 GiB for Case 0's 150
    steps but 0.4 GiB for the standard OPF's one (the estimate's formulas): the workbook reads with a
    warning naming Case 0's LP; the standard OPF is not refused, Case 0 is when it is built, at S's
    cell, and builds with the limit raised."""
    from mgdispatch.opf.problem import check_lp_size
    from mgdispatch.opf.solve import opf_problem

    case = variant(SHIP, S=2000)
    assert estimate(case).lp_columns > 5e6 and estimate(case).lp_memory_bytes > 8 * 1024**3
    assert estimate(case, "standard").lp_memory_bytes < 1024**3
    where = f"system!{case.locator.cell('system', 'S', 'value')}"
    warned = [str(w) for w in case.warnings if "the Case 0 LP would have about" in w.message]
    assert warned and warned[0].startswith(where) and "the standard OPF runs" in warned[0]
    check_lp_size(opf_problem(case, dynamics=False))  # not refused
    with pytest.raises(WorkbookError) as exc:
        opf_problem(case).build()
    assert str(exc.value.issues[0]).startswith(f"{where}: the Case 0 LP would have about")
    check_lp_size(opf_problem(case), Limits(lp_memory_gib=64))


def test_the_cli_limit_option_and_the_environment(tmp_path, capsys, monkeypatch):
    from mgdispatch.data.records import write_case

    path = tmp_path / "big.xlsx"
    write_case(variant(SHIP, S=2_000_000, limits=Limits(lp_memory_gib=1e6)), path)
    assert main(["validate", str(path)]) == 1
    assert "lp_memory_gib" in capsys.readouterr().out
    assert main(["--limit", "lp_memory_gib=1000", "validate", str(path)]) == 0
    capsys.readouterr()
    monkeypatch.setenv(ENV, "lp_memory_gib=100000")  # Case 0 too: 5.4e9 columns x 4096 B, some 20,600 GiB
    assert validate_workbook(path) == []
    assert main(["--limit", "lp_memory_gb=64", "validate", str(path)]) == 1
    assert "expected name=value with name one of" in capsys.readouterr().err


def test_results_that_cannot_fit_a_sheet_are_refused_even_with_raised_limits():
    """T / dt_D x max(|N|, |E|, |G|) rows in res_bus: 18 x 60,000 = 1,080,000 > 1,048,575."""
    with pytest.raises(WorkbookError, match="more than a spreadsheet's 1,048,576 rows"):
        variant(SHIP, T=3000.0, limits=Limits(lp_memory_gib=1e6, sim_memory_gib=1e6))


@pytest.mark.parametrize("sheet, column, value", [
    ("generators", "a", 1e308),  # the issue's OverflowError in the cost segments
    ("generators", "b", -1e308),
    ("lines", "x", 1e-300),
    ("loads", "P_d", 1e10),
])
def test_absurd_magnitudes_are_caught_at_their_cell(sheet, column, value):
    case = read_case(TINY)
    rec = records_of(case)
    rows = rec[sheet]
    rows[0][column] = value
    with pytest.raises(WorkbookError) as exc:
        case_from_records(rec, "absurd")
    errs = [str(i) for i in exc.value.issues if i.severity == "error"]
    assert len(errs) == 1, errs
    assert f"is outside the magnitudes mgdispatch accepts for column {column!r}" in errs[0]
    assert errs[0].startswith(f"{sheet}!")


def test_magnitudes_the_bundled_cases_use_are_accepted():
    """Zero (lossless lines, zero cost constants) and every bundled value stay valid."""
    for src in (TINY, SHIP):
        assert [i for i in validate_workbook(src) if i.severity == "error"] == []


def test_limits_parse_and_refuse():
    assert Limits().raised("lp_memory_gib=16, part_mib=200").lp_memory_gib == 16.0
    assert Limits().raised("zip_entries=20").zip_entries == 20
    for bad in ("lp_memory_gib", "lp_memory_gib=-1", "lp_memory_gib=inf", "nope=3", "zip_entries=2.5"):
        with pytest.raises(ValueError):
            Limits().raised(bad)


def test_an_integer_limit_takes_a_whole_number_written_as_a_float(capsys):
    """Issue 32: ``--limit sim_restarts=1e9`` was refused as "not a number"; a whole number in any
    notation is the integer, a fraction is refused as not an integer (at the command line too)."""
    lim = Limits().raised("sim_restarts=1e9, zip_entries=20.0")
    assert lim.sim_restarts == 10**9 and isinstance(lim.sim_restarts, int) and lim.zip_entries == 20
    with pytest.raises(ValueError, match="sim_restarts must be an integer"):
        Limits().raised("sim_restarts=2.5")
    assert main(["--limit", "sim_restarts=1e3.5", "validate", str(TINY)]) == 1
    assert "'1e3.5' is not a number" in capsys.readouterr().err
    assert main(["--limit", "mpc_intervals=0.5", "validate", str(TINY)]) == 1
    assert "mpc_intervals must be an integer" in capsys.readouterr().err
    assert main(["--limit", "sim_restarts=1e9", "validate", str(TINY)]) == 0


def test_simulation_restarts_are_limited():
    """Every set-point interval, event and AGC sample restarts the integrator (20,000 events took
    115 s); tiny2 has T / dt_S intervals plus its events, refused under a limit below that."""
    case = read_case(TINY)
    est = estimate(case)
    assert est.sim_restarts == est.setpoint_intervals + len(case.tables["events"])
    rec = records_of(case)
    with pytest.raises(WorkbookError, match="restart their integrator about"):
        _with_limits(rec, "restarts", Limits(sim_restarts=est.sim_restarts - 1))
    _with_limits(rec, "restarts", Limits(sim_restarts=est.sim_restarts))


BESS = SHIP.with_name("shipboard18_bess.xlsx")


def _set(src, sheet, column, value, limits=None):
    rec = records_of(read_case(src))
    for row in rec[sheet]:
        row[column] = value
    return _with_limits(rec, f"{column}={value:g}", limits or Limits())


def _jacobian_fastest(case) -> float:
    """|lambda| of the fastest eigenvalue of the simulator's own right-hand side at Case 0's t0
    (a finite-difference Jacobian, network solve included): the independent computation."""
    import importlib

    import numpy as np

    from mgdispatch.studies.paper.cases import case0

    sim = importlib.import_module("mgdispatch.sim.simulate")
    got = {}

    class Stop(Exception):
        pass

    def capture(rhs, span, y0, **kw):
        got.update(rhs=rhs, t=span[0], y=np.array(y0, dtype=float))
        raise Stop

    real = sim.solve_ivp
    sim.solve_ivp = capture
    try:
        with pytest.raises(Stop):
            case0(case)
    finally:
        sim.solve_ivp = real
    rhs, t, y = got["rhs"], got["t"], got["y"]
    f0 = np.asarray(rhs(t, y))
    J = np.empty((y.size, y.size))
    for i in range(y.size):
        h = 1e-7 * max(1.0, abs(y[i]))
        yp = y.copy()
        yp[i] += h
        J[:, i] = (np.asarray(rhs(t, yp)) - f0) / h
    return float(np.abs(np.linalg.eigvals(J)).max())


@pytest.mark.parametrize("sheet, column, value", [
    ("storage", "K_b", 1e5),  # the droop's oscillatory pair, sqrt(K_b / (tau_b M_sys))
    ("storage", "M_b", 1e3),  # the lag and virtual inertia, (1 + M_b / M_sys) / tau_b
    ("generators", "tau", 1e-3),  # the governor's lag, 1 / tau
    ("generators", "inv_R", 1e4),  # the governor's pair, sqrt(inv_R / (M tau))
])
def test_the_fastest_mode_estimate_is_the_jacobians(sheet, column, value):
    """The estimate check_stiffness compares with the limit, against the eigenvalues of the simulator's
    Jacobian (within 2 %: the network's coupling and the damping D/M move them a little)."""
    from mgdispatch.data.size import fastest_modes

    case = _set(BESS, sheet, column, value, Limits(sim_fastest_mode=1e9))
    assert fastest_modes(case)[1] == pytest.approx(_jacobian_fastest(case), rel=0.02)


@pytest.mark.parametrize("sheet, column, value, cell, bound", [
    ("storage", "K_b", 1e9, "storage!L2", "K_b <= 3.34e+06"),  # issue 32 item 4: validated, then never finished
    ("storage", "M_b", 1e4, "storage!M2", "M_b <= 1.65e+03"),
    ("generators", "tau", 1e-4, "generators!J2", "tau >= 0.0005 s"),
    ("generators", "inv_R", 1e7, "generators!K2", "inv_R <= 2.18e+06"),
    ("generators", "D", 1e5, "generators!I2", "D <= 7.28e+03"),
])
def test_a_loop_too_stiff_for_the_integrator_is_refused_at_its_cell(sheet, column, value, cell, bound):
    """Issue 32 item 4: storage!K_b = 1e9 validated with one warning and the simulation never finished
    (measured: K_b = 40 runs in 14.5 s, 3e8 in 178 s).  Every governor and battery gain or lag that makes
    a mode beyond sim_fastest_mode (2000 /s) is refused at its cell with its stable range, from the
    bounds of fastest_modes: K_b <= L^2 tau_b M_sys = 2000^2 x 0.05 x 16.69 (shipboard18's sum M);
    M_b <= (L tau_b - 1) M_sys = 99 x 16.69; tau >= 1 / L; inv_R <= L^2 M tau = 4e6 x 3.64 x 0.15 and
    D <= L M = 2000 x 3.64 for its first generator (M = 3.64 s, tau = 0.15 s)."""
    with pytest.raises(WorkbookError) as exc:
        _set(BESS, sheet, column, value)
    errs = [str(i) for i in exc.value.issues if i.severity == "error"]
    assert errs and errs[0].startswith(f"{cell}: ") and bound in errs[0] and "sim_fastest_mode" in errs[0], errs
    _set(BESS, sheet, column, value, Limits(sim_fastest_mode=1e9))  # the user's to raise


def test_a_loop_at_its_stable_bound_is_accepted():
    """K_b at the bound the refusal names (2000 /s: shipboard18_bess ran in 32 s against 14.5 s)."""
    _set(BESS, "storage", "K_b", 3.3e6)
    with pytest.raises(WorkbookError, match="storage!L2"):
        _set(BESS, "storage", "K_b", 3.4e6)


# ----------------------------------------------------------------------------- Case 0's estimated solve time

#: Measured Clarabel (faer) solves of Case 0 on 2 cores (docs/performance.md, "Case 0's work from its machines"):
#: (fast steps, machines, whole solve [s]).
#: case118's second figure is the networks bench's later run (docs/performance.md's MATPOWER table: 249.8 s).
MEASURED_CASE0_SOLVES = ((150, 54, 175.7), (150, 54, 249.8), (150, 35, 47.6))


@pytest.mark.parametrize("steps,machines,measured", MEASURED_CASE0_SOLVES)
def test_the_case0_solve_estimate_is_within_its_stated_error_of_the_measured_solves(steps, machines, measured):
    """The estimate's constants (data.size) against the solves they were fitted on: an order of magnitude
    for a warning, within a factor 2.5 either way from 35 machines up (docs/performance.md, "The time
    estimate": 0.77, 0.54 and 0.50 of the measured); at 110 machines at most the mean of the first 3 iterations measured (83.9 s; a whole
    solve's mean is lower), times the iterations."""
    from mgdispatch.data.size import SOLVE_ITERATIONS, Counts, case0_solve_s

    est = case0_solve_s({"T": steps * 0.05, "dt_D": 0.05}, Counts(buses=100, lines=150, generators=machines))
    assert measured / 2.5 <= est <= 2.5 * measured
    assert case0_solve_s({"T": 7.5, "dt_D": 0.05}, Counts(220, 230, 110)) <= 83.9 * SOLVE_ITERATIONS


def test_both_case0_estimates_are_linear_in_the_fast_steps():
    """Time and factorization memory go as the fast steps (the chain of the fast grid, docs/performance.md:
    half the steps took 0.58 of the time per iteration on case118): doubling T doubles the time estimate,
    and the factorization at 75 steps is half the 591 MiB measured at case118's 150 (analytic, the formula)."""
    from mgdispatch.data.size import Counts, case0_solve_s, factor_bytes

    counts = Counts(buses=118, lines=186, generators=54)
    t150 = case0_solve_s({"T": 7.5, "dt_D": 0.05}, counts)
    assert case0_solve_s({"T": 15.0, "dt_D": 0.05}, counts) == pytest.approx(2 * t150)
    assert case0_solve_s({"T": 7.5, "dt_D": 0.1}, counts) == pytest.approx(t150 / 2)
    assert factor_bytes(75, 54) == pytest.approx(591 * 1024**2 / 2)


def test_durations_are_rounded_before_their_unit_is_chosen():
    from mgdispatch.data.size import duration_text

    assert [duration_text(s) for s in (0.2, 42.4, 119.6, 600, 7199, 72552)] == [
        "< 1 s", "42 s", "2 min", "10 min", "2.0 h", "20.2 h"]


def test_a_case0_estimated_at_hours_is_a_warning_at_the_fast_step_cells():
    """case1354_pegase's counts (260 machines; PGLib-OPF) at the schema's 150 fast steps: estimated in hours,
    warned at dt_D's cell (its default here) with what to change; not an error: the standard OPF runs.
    MATPOWER's case118 (54 machines, 176 s measured) stays below the warning."""
    from mgdispatch.data.schema import SHEETS
    from mgdispatch.data.size import SLOW_CASE0_S, Counts, case0_solve_s, check_sizes

    settings = {c.name: c.default for c in SHEETS["system"].columns}
    big = Counts(buses=1354, lines=1991, generators=260)
    issues = check_sizes(settings, big)
    slow = [i for i in issues if "Case 0 couples its 260 machines" in i.message]
    assert [i.severity for i in slow] == ["warning"]
    assert case0_solve_s(settings, big) > 3600  # 45 iterations x 3.0 s x (260 / 54)^4: about 20 h
    assert "at each of its 150 fast steps" in slow[0].message and "system.dt_D (default)" in slow[0].message
    assert "coarsen dt_D, shorten T, or model fewer machines" in slow[0].message
    assert case0_solve_s(settings, Counts(buses=118, lines=186, generators=54)) < SLOW_CASE0_S
    assert not any("Case 0 couples" in i.message for i in check_sizes(settings, Counts(118, 186, 54)))


def test_a_slow_case0_is_logged_before_the_solve_and_kept_with_the_report(monkeypatch, caplog):
    """With the threshold lowered below the shipboard Case 0's estimate the warning comes before the solve
    (logged) and stays in the report's warnings, at the workbook's dt_D cell."""
    import logging

    import mgdispatch.data.size as size
    from mgdispatch.opf.solve import solve_opf

    case = read_case(SHIP)
    monkeypatch.setattr(size, "SLOW_CASE0_S", 0.0)
    with caplog.at_level(logging.WARNING, logger="mgdispatch.opf.problem"):
        d = solve_opf(case)
    where = f"system!{case.locator.cell('system', 'dt_D', 'value')}"
    logged = [r.getMessage() for r in caplog.records if "Case 0 couples" in r.getMessage()]
    # the message names its cells itself (no "system!B6: warning:" in front of it)
    assert logged and logged[0].startswith("Case 0 couples") and f"dt_D = 0.05 s ({where})" in logged[0]
    assert any(w.startswith("Case 0 couples") and where in w for w in d.report.warnings)
    assert not any("Case 0 couples" in w for w in solve_opf(case, dynamics=False).report.warnings)


def test_case0s_factorization_is_counted_in_its_memory_where_the_machines_make_it_big():
    """case1354_pegase's Case 0 (260 machines, 150 fast steps) was killed by the kernel at 24 GiB in
    Clarabel's factorization, its built LP holding 6.3 GiB (measured, docs/performance.md), where the
    rows-and-columns estimate said about 5.4 GiB: the estimate now holds the factorization, more than 18 GiB
    of it, so Case 0 is refused when it is built (a warning at validate) at dt_D's cell, with what to change."""
    from mgdispatch.data.schema import SHEETS
    from mgdispatch.data.size import Counts, check_sizes, estimate_from, lp_size_issue

    settings = {**{c.name: c.default for c in SHEETS["system"].columns}, "fast_grid": "reduced"}  # as imported
    big = Counts(buses=1354, lines=1991, generators=260)
    est = estimate_from(settings, big)
    assert est.lp_factor_bytes > 18 * 1024**3 and est.lp_memory_bytes > 24 * 1024**3
    assert estimate_from(settings, big, "standard").lp_factor_bytes == 0.0
    issue = lp_size_issue(settings, big, "case0")
    assert issue.severity == "error" and "system.dt_D (default)" in issue.message
    assert "of it the interior point's factorization, which couples the 260 machines" in issue.message
    assert "model fewer machines" in issue.message
    assert lp_size_issue(settings, big, "standard") is None
    warned = [i for i in check_sizes(settings, big) if "the Case 0 LP would have about" in i.message]
    assert [i.severity for i in warned] == ["warning"]
    # MATPOWER's case118 (54 machines): 591 MiB measured above its built LP, within the default 8 GiB
    assert estimate_from(settings, Counts(118, 186, 54)).lp_factor_bytes == pytest.approx(591 * 1024**2)
