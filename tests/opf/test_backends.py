"""Tests of the solver registry (mgdispatch.backends), the model exports and the `run`,
`solvers` and `export` commands, on the hand-checkable tiny2 workbook.

Nothing is installed here: glpk and cbc are exercised when their executables are on PATH
(`which glpsol cbc`), and those tests skip cleanly otherwise.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import math
import shutil
import subprocess
import sys

import openpyxl
import pyomo.environ as pyo
import pytest

from conftest import TINY
from mgdispatch import cli
from mgdispatch.data.solver_options import parse_solver_options as parse_native_options
from mgdispatch.opf.backends import BACKENDS, SolveStatus, availability, find, solve, translate
from mgdispatch.opf.export import export
from mgdispatch.opf.solve import build_instance, solve_opf
from mgdispatch.errors import EXIT_MISSING_BACKEND, EXIT_SOLVER_FAILURE, BackendUnavailable, SolveError, SolverOptionError
from mgdispatch.data.records import case_from_records, records_of, write_case
from mgdispatch.data.validate import read_case


def mgdispatch(*args, cwd=None):
    """The installed command, as a user runs it (a fresh interpreter: real exit code and stderr)."""
    return subprocess.run([sys.executable, "-m", "mgdispatch", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


@pytest.fixture(scope="module")
def tiny_case():
    return read_case(TINY)


@pytest.fixture(scope="module")
def available():
    return {r["solver"]: r for r in availability()}


_objectives: dict = {}


def objective_of(case, solver, method="auto"):
    """tiny2's Case 0 LP objective with one backend and method (each solve once per module)."""
    key = (solver, method)
    if key not in _objectives:
        _objectives[key] = solve_opf(case, solver=solver, method=method).summary.objective
    return _objectives[key]


@pytest.fixture(scope="module")
def highs_dispatch(tiny_case):
    return solve_opf(tiny_case, solver="highs", keep_instance=True)


@pytest.fixture(scope="module")
def infeasible_path(tmp_path_factory):
    """tiny2 with its one load at 50 MW > 2 x 20 MW of generation (tiny2_records): infeasible
    from t0 on (and 70 MW after the +40 % step)."""
    recs = records_of(read_case(TINY))
    recs = copy.deepcopy(recs)
    assert sum(g["P_g_max"] for g in recs["generators"]) == 40.0
    recs["loads"][0]["P_d"] = 50.0
    path = tmp_path_factory.mktemp("infeasible") / "tiny2_50MW.xlsx"
    write_case(case_from_records(recs, name="tiny2-50MW"), path)
    return path


# ============================================================================= SolveStatus


def test_solve_status_fields():
    names = [f.name for f in dataclasses.fields(SolveStatus)]
    assert names == ["ok", "termination", "solver", "solver_version", "wall_time_s", "objective", "message",
                     "interface", "options"]


def test_solve_status_of_an_optimal_solve(highs_dispatch):
    st = highs_dispatch.report.solve_status
    inst = highs_dispatch.instance
    assert st.ok is True and st.termination == "optimal" and st.solver == "highs"
    assert st.interface in BACKENDS["highs"].pyomo_names
    assert st.solver_version and st.solver_version[0].isdigit()
    assert st.wall_time_s > 0
    assert st.objective == pytest.approx(pyo.value(inst.objective), rel=1e-12)  # the loaded solution
    assert "optimal" in st.message
    assert st.options == translate(BACKENDS["highs"], read_case(TINY).settings["solver_method"])
    d = st.to_dict()
    assert list(d) == [f.name for f in dataclasses.fields(SolveStatus)]
    json.dumps(d)  # serialisable as is (summary.json)


def test_solve_status_of_an_infeasible_solve(infeasible_path):
    inst = build_instance(read_case(infeasible_path))
    st = solve(inst, "highs", raise_on_failure=False)
    assert st.ok is False and st.objective is None
    assert "infeasible" in st.termination.lower()
    assert "infeasible" in st.message.lower()
    assert all(v.value is None for v in inst.P_m.values())  # nothing loaded


# ============================================================================= registry


def test_solvers_command_prints_the_table_with_highs(available):
    out = mgdispatch("solvers")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert lines[0].split() == ["solver", "available", "interface", "version", "license"]
    rows = {ln.split()[0]: ln.split() for ln in lines[1:]}
    assert set(rows) == set(BACKENDS)
    assert rows["highs"][1] == "yes" and rows["highs"][2] in BACKENDS["highs"].pyomo_names
    for name, r in available.items():
        assert rows[name][1] == ("yes" if r["available"] else "no"), name
    # independent evidence for the shell-based backends: their executables on PATH
    assert available["glpk"]["available"] == (shutil.which("glpsol") is not None)
    assert available["cbc"]["available"] == (shutil.which("cbc") is not None)


#: Native option names per backend, from each solver's option reference: HiGHS "Options"
#: (time_limit, *_tolerance, threads, solver, run_crossover), glpsol --help (--tmlim, --interior),
#: CBC (seconds, primalTolerance, dualTolerance, threads, barrier, dualSimplex), CPLEX (timelimit,
#: simplex.tolerances.feasibility, threads, lpmethod 2 = dual simplex, 4 = barrier), Gurobi
#: (TimeLimit, FeasibilityTol, OptimalityTol, Threads, Method 1 = dual simplex, 2 = barrier),
#: Xpress (maxtime, feastol, threads, defaultalg 2 = dual, 4 = barrier), MOSEK
#: (dparam.optimizer_max_time, dparam.intpnt_tol_pfeas, iparam.num_threads, iparam.optimizer),
#: Clarabel DefaultSettings (time_limit, tol_feas, tol_gap_abs, tol_gap_rel, max_threads; interior
#: point only).  ``methods``: the native options of each common method besides "auto" (= {}).
EXPECTED_TRANSLATION = {
    "highs": dict(time="time_limit", tol=("primal_feasibility_tolerance", "dual_feasibility_tolerance",
                                          "ipm_optimality_tolerance"), threads="threads",
                  methods={"ipm": {"solver": "ipm", "run_crossover": "off"}, "simplex": {"solver": "simplex"},
                           "pdlp": {"solver": "pdlp"}}),
    "glpk": dict(time="tmlim", tol=(), threads=None, methods={"simplex": {}}),
    "cbc": dict(time="seconds", tol=("primalTolerance", "dualTolerance"), threads="threads",
                methods={"ipm": {"barrier": ""}, "simplex": {"dualSimplex": ""}}),
    "cplex": dict(time="timelimit", tol=("simplex_tolerances_feasibility",), threads="threads",
                  methods={"ipm": {"lpmethod": 4}, "simplex": {"lpmethod": 2}}),
    "gurobi": dict(time="TimeLimit", tol=("FeasibilityTol", "OptimalityTol"), threads="Threads",
                   methods={"ipm": {"Method": 2}, "simplex": {"Method": 1}, "pdlp": {"Method": 2}}),
    "xpress": dict(time="maxtime", tol=("feastol",), threads="threads",
                   methods={"ipm": {"defaultalg": 4}, "simplex": {"defaultalg": 2}}),
    "mosek": dict(time="dparam.optimizer_max_time", tol=("dparam.intpnt_tol_pfeas",), threads="iparam.num_threads",
                  methods={"ipm": {}, "simplex": {"iparam.optimizer": "free_simplex"}}),
    "clarabel": dict(time="time_limit", tol=("tol_feas", "tol_gap_abs", "tol_gap_rel"), threads="max_threads",
                     methods={"ipm": {}}),
}


#: A native option of each backend that the translation does not produce (on its allow-list,
#: mgdispatch.data.solver_options.ALLOWED), to show that native options are added.
NATIVE_EXTRA = {"highs": {"random_seed": 7}, "glpk": {"nopresol": ""}, "cbc": {"randomSeed": 7},
                "cplex": {"randomseed": 7}, "gurobi": {"Seed": 7}, "xpress": {"randomseed": 7},
                "mosek": {"iparam.intpnt_max_iterations": 7}, "clarabel": {"max_iter": 7}}


def test_every_backend_has_an_expected_translation():
    assert set(BACKENDS) == set(EXPECTED_TRANSLATION)


@pytest.mark.parametrize("name", sorted(EXPECTED_TRANSLATION))
def test_option_translation(name):
    b, exp = BACKENDS[name], EXPECTED_TRANSLATION[name]
    assert set(b.methods) == {"auto"} | set(exp["methods"])
    assert translate(b) == {}  # "auto": the solver's own default
    for method, native in exp["methods"].items():
        assert translate(b, method) == native, method
    opts = translate(b, "auto", time_limit=12.5, tolerance=1e-8, threads=3, native=NATIVE_EXTRA[name])
    want = dict(NATIVE_EXTRA[name])
    if exp["time"]:
        want[exp["time"]] = 13 if name == "glpk" else 12.5  # glpsol takes whole seconds (rounded up)
    for t in exp["tol"]:
        want[t] = 1e-8
    if exp["threads"]:
        want[exp["threads"]] = 3
    assert opts == want
    # native options override the translated ones (they are the user's last word)
    assert translate(b, "auto", time_limit=1.0, native={exp["time"]: 2})[exp["time"]] == 2
    with pytest.raises(SolverOptionError, match="no method"):
        translate(b, "no-such-method")


def test_highs_accepts_every_translated_option():
    """Each option name and value the translation produces is a valid HiGHS option (highspy
    setOptionValue returns kOk; an unknown name returns kError)."""
    import highspy

    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    b = BACKENDS["highs"]
    assert h.setOptionValue("no_such_option_xyz", 1) == highspy.HighsStatus.kError  # the check can fail
    for method in b.methods:
        for k, v in translate(b, method, time_limit=10.0, tolerance=1e-7, threads=1).items():
            assert h.setOptionValue(k, v) == highspy.HighsStatus.kOk, (method, k, v)


def test_clarabel_option_names_are_its_settings():
    clarabel = pytest.importorskip("clarabel")
    settings = clarabel.DefaultSettings()
    assert not hasattr(settings, "no_such_setting_xyz")
    for k in translate(BACKENDS["clarabel"], "ipm", time_limit=10.0, tolerance=1e-7, threads=1):
        assert hasattr(settings, k), k


def test_glpk_advertises_no_interior_point():
    """Pyomo's glpk interface cannot parse glpsol's --interior solution file, so glpk offers simplex only."""
    with pytest.raises(SolverOptionError, match="no method 'ipm'"):  # bad input (exit 1), not a missing solver
        translate(BACKENDS["glpk"], "ipm")
    assert translate(BACKENDS["glpk"], time_limit=99.2)["tmlim"] == 100  # glpsol takes whole seconds


@pytest.mark.parametrize("name", ["glpk", "cbc"])
def test_shell_solvers_accept_the_translated_options(tiny_case, available, name):
    """glpsol exits non-zero on an unknown or malformed option, so an optimal solve with the time
    limit, tolerance and threads translated shows that the native names and values are right.
    The time limit is a float, as system.time_limit is read from a workbook (schema type float)."""
    if not available[name]["available"]:
        pytest.skip(f"{name} is not installed")
    st = solve(build_instance(tiny_case), name, time_limit=100.0, tolerance=1e-7, threads=1)
    assert st.ok and st.options[EXPECTED_TRANSLATION[name]["time"]] == 100.0


def test_parse_native_options():
    assert parse_native_options("a=1; b = 2.5;c=off\nd=x") == {"a": 1, "b": 2.5, "c": "off", "d": "x"}
    assert parse_native_options(None) == {} and parse_native_options("") == {}
    with pytest.raises(ValueError, match="key=value"):
        parse_native_options("novalue")


def test_unknown_solver_raises_backend_unavailable():
    with pytest.raises(BackendUnavailable, match="unknown solver 'nosuchsolver'"):
        find("nosuchsolver")
    assert BackendUnavailable("x").exit_code == EXIT_MISSING_BACKEND == 3


def test_unavailable_solver_raises_backend_unavailable(tiny_case, available):
    if available["cplex"]["available"]:
        pytest.skip("cplex is installed here")
    with pytest.raises(BackendUnavailable, match="not installed"):
        find("cplex")
    with pytest.raises(BackendUnavailable):
        solve_opf(tiny_case, solver="cplex")


def test_run_with_an_absent_solver_exits_3(available, tmp_path):
    if available["cplex"]["available"]:
        pytest.skip("cplex is installed here")
    out = mgdispatch("run", TINY, "--case", "0", "--solver", "cplex", "--out", tmp_path / "out")
    assert out.returncode == 3, (out.stdout, out.stderr)
    assert "cplex" in out.stderr and "not installed" in out.stderr
    assert "Traceback" not in out.stderr + out.stdout
    assert not (tmp_path / "out" / "summary.json").exists()


# ============================================================================= infeasible


def test_infeasible_case_raises_solve_error(infeasible_path):
    with pytest.raises(SolveError) as err:
        solve_opf(read_case(infeasible_path))
    e = err.value
    assert e.exit_code == EXIT_SOLVER_FAILURE == 2
    assert "infeasible" in str(e).lower()
    assert "generation limits" in str(e)  # says what to check
    assert e.status is not None and not e.status.ok and "infeasible" in e.status.termination.lower()


def test_run_on_an_infeasible_case_exits_2_without_traceback(infeasible_path, tmp_path):
    out = mgdispatch("run", infeasible_path, "--case", "0", "--out", tmp_path / "out")
    assert out.returncode == 2, (out.stdout, out.stderr)
    assert "infeasible" in out.stderr.lower()
    assert "Traceback" not in out.stderr + out.stdout
    assert not (tmp_path / "out" / "summary.json").exists()


# ============================================================================= agreement


@pytest.mark.parametrize("other", ["glpk", "cbc", "clarabel"])
def test_backends_agree_on_tiny2(tiny_case, available, other):
    """The same LP has one optimal value: 1e-6 relative covers the solvers' default
    feasibility/optimality tolerances (measured from HiGHS: glpk 1e-8, cbc 1.3e-7, clarabel 1.7e-7)."""
    if not available[other]["available"]:
        pytest.skip(f"{other} is not installed (only {[n for n, r in available.items() if r['available']]})")
    ref = objective_of(tiny_case, "highs")
    assert objective_of(tiny_case, other) == pytest.approx(ref, rel=1e-6)


def test_highs_ipm_and_simplex_agree(tiny_case):
    """ipm without crossover stops at a tolerance, simplex at a vertex (measured 1.8e-7 relative)."""
    assert objective_of(tiny_case, "highs", "ipm") == pytest.approx(objective_of(tiny_case, "highs", "simplex"),
                                                                     rel=1e-6)


@pytest.mark.parametrize("name,method", [("glpk", "simplex"),
                                         ("cbc", "ipm"), ("cbc", "simplex"), ("clarabel", "ipm")])
def test_every_advertised_method_of_an_installed_backend_solves(tiny_case, available, name, method):
    """Each method a backend advertises (Backend.methods) solves tiny2 to HiGHS's optimum (1e-6 rel).
    (highs's own pdlp is left out: it takes ~120 s on tiny2.)"""
    if not available[name]["available"]:
        pytest.skip(f"{name} is not installed")
    assert objective_of(tiny_case, name, method) == pytest.approx(objective_of(tiny_case, "highs"), rel=1e-6)


# ============================================================================= export


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """`mgdispatch export data_xlsx/tiny2.xlsx -o case0.<fmt>` for lp, mps and gms."""
    folder = tmp_path_factory.mktemp("export")
    paths = {}
    for fmt in ("lp", "mps", "gms"):
        paths[fmt] = folder / f"case0.{fmt}"
        assert cli.main(["-q", "export", str(TINY), "-o", str(paths[fmt])]) == 0
    return paths


@pytest.mark.parametrize("fmt", ["lp", "mps", "gms"])
def test_export_writes_symbolic_constraint_names(tiny_case, exported, fmt):
    text = exported[fmt].read_text()
    inst = build_instance(tiny_case)
    names = [c.local_name for c in inst.component_objects(pyo.Constraint, active=True) if len(c)]  # (12) is empty on a lossless line
    assert len(names) >= 18
    missing = [n for n in names if n not in text]
    assert not missing, f".{fmt} lacks the constraint names {missing}"
    # an index, too, not only the family name: e.g. eq_swing at generator 2, step 0
    assert {"lp": "eq_swing(_2__0)", "mps": "eq_swing(_2__0)", "gms": "eq_swing__2__0_"}[fmt] in text


def test_export_format_from_the_option(tmp_path):
    out = tmp_path / "model.txt"
    assert cli.main(["-q", "export", str(TINY), "--format", "lp", "-o", str(out)]) == 0
    assert "c_e_eq_P_balance" in out.read_text()
    with pytest.raises(ValueError, match="unknown export format"):
        export(build_instance(read_case(TINY)), tmp_path / "model.xyz")


@pytest.mark.parametrize("fmt", ["lp", "mps"])
def test_exported_model_solves_to_the_pyomo_objective(tiny_case, exported, highs_dispatch, fmt):
    """highspy reads the file back: the same rows and columns as the instance, and the same optimum
    to 1e-6 relative (measured 3e-8)."""
    import highspy

    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    assert h.readModel(str(exported[fmt])) == highspy.HighsStatus.kOk
    inst = build_instance(tiny_case)
    assert h.getNumRow() == inst.nconstraints()
    from pyomo.core.expr.visitor import identify_variables

    used = {id(v) for c in inst.component_data_objects(pyo.Constraint, active=True) for v in identify_variables(c.body)}
    used |= {id(v) for o in inst.component_data_objects(pyo.Objective, active=True) for v in identify_variables(o.expr)}
    # every variable a row or the objective uses (the loss segments of a lossless line are in none);
    # Pyomo may add ONE_VAR_CONSTANT for a constant objective term
    assert h.getNumCol() >= len(used)
    h.run()
    assert h.getModelStatus() == highspy.HighsModelStatus.kOptimal
    obj = h.getInfo().objective_function_value
    assert obj == pytest.approx(highs_dispatch.report.solve_status.objective, rel=1e-6)


def test_gams_export_is_a_complete_lp_model(exported):
    text = exported["gms"].read_text()
    assert "EQUATIONS" in text and "MODEL GAMS_MODEL" in text
    assert "SOLVE GAMS_MODEL USING lp minimizing GAMS_OBJECTIVE" in text


# ============================================================================= run --out


@pytest.fixture(scope="module")
def run_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "out"
    res = mgdispatch("run", TINY, "--case", "0", "--out", out)
    assert res.returncode == 0, res.stderr
    return out, res


def test_run_writes_summary_json(run_out, highs_dispatch):
    out, res = run_out
    assert "Traceback" not in res.stderr
    summary = json.loads((out / "summary.json").read_text())
    c0 = summary["cases"]["0"]
    for key in ("cost_usd", "objective", "status", "solver", "timings_s", "variables", "constraints"):
        assert key in c0, key
    assert c0["status"] == "optimal" and c0["solver"] == "highs"
    inst = highs_dispatch.instance
    assert (c0["variables"], c0["constraints"]) == (inst.nvariables(), inst.nconstraints())  # 6758, 3751
    assert c0["objective"] == pytest.approx(highs_dispatch.report.solve_status.objective, rel=1e-9)  # same LP, same solver
    # cost_usd: the Table II cost of Case 0's P_m trajectory (LP or simulated); the simulation follows the
    # LP's P_m to < 0.3 MW for < 1 s after the step, so both are within 1 % of the LP's
    assert math.isfinite(c0["cost_usd"])
    assert c0["cost_usd"] == pytest.approx(highs_dispatch.summary.cost_usd, rel=1e-2)
    assert isinstance(c0["timings_s"], dict) and all(v >= 0 for v in c0["timings_s"].values())
    assert isinstance(summary["timings_s"], dict) and summary["timings_s"]


def test_run_writes_results_xlsx(run_out):
    out, _ = run_out
    wb = openpyxl.load_workbook(out / "results.xlsx", read_only=True)
    try:
        assert {"res_gen", "res_bus", "res_line", "res_summary"} <= set(wb.sheetnames)
        header = [c.value for c in next(wb["res_gen"].iter_rows(min_row=1, max_row=1))]
        assert {"gen", "t", "P_m", "P_e", "dw", "P_r"} <= set(header)
        n_rows = wb["res_gen"].max_row - 1
        assert n_rows == 2 * 150  # |G| x |T^D| of tiny2
    finally:
        wb.close()
