"""The allow-list of solver-native options (mgdispatch.data.solver_options): a workbook, the
Python API and ``bench --config`` may give tolerances, limits, method switches, threads and seeds,
never an option that makes the solver read or write files; a refusal names the cell.

The allow-list is checked against the solvers themselves where they are here (highspy, clarabel,
glpsol, cbc); validation itself needs no solver.
"""
from __future__ import annotations

import io
import re
import shutil
import subprocess

import openpyxl
import pytest

from conftest import ROOT, SHIP, TINY
from mgdispatch import cli
from mgdispatch.data.records import records_of
from mgdispatch.data.solver_options import (ALLOWED, FILE_OPTIONS, MAX_THREADS, check_native_options, check_solver_settings,
                                            parse_solver_options)
from mgdispatch.data.validate import read_case, validate_workbook
from mgdispatch.data.xlsx_write import build_workbook, save_workbook
from mgdispatch.errors import EXIT_BAD_INPUT, SolverOptionError, WorkbookError
from mgdispatch.opf import backends
from mgdispatch.opf import solve as solve_module
from mgdispatch.opf.backends import BACKENDS, translate
from mgdispatch.tools.bench import Config


@pytest.fixture(scope="module")
def tiny_records():
    return records_of(read_case(TINY))


def workbook_bytes(records, **system) -> bytes:
    """tiny2 with some system settings changed, as the bytes of an .xlsx (not validated)."""
    recs = {**records, "system": {**records["system"], **system}}
    buf = io.BytesIO()
    build_workbook(recs).save(buf)
    return buf.getvalue()


def write_workbook(path, records, **system):
    recs = {**records, "system": {**records["system"], **system}}
    return save_workbook(build_workbook(recs), path)


def setting_cell(path_or_bytes, name: str) -> str:
    """``system!B<row>`` of a setting in a written workbook."""
    src = io.BytesIO(path_or_bytes) if isinstance(path_or_bytes, bytes) else path_or_bytes
    ws = openpyxl.load_workbook(src)["system"]
    row = next(r for r in range(2, ws.max_row + 1) if ws.cell(r, 1).value == name)
    return f"system!B{row}"


def files_under(path) -> set:
    return {p.relative_to(path) for p in path.rglob("*")}


# ============================================================================= hostile workbooks


@pytest.mark.parametrize("template", ["log_file={d}/x.log", "solution_file={d}/s.txt; write_solution_to_file=true"])
def test_highs_file_options_are_refused_by_validate_and_run(tmp_path, tiny_records, capsys, template):
    """A workbook asking HiGHS to write a log or solution file where it likes: `validate` and
    `run` exit 1 at the cell, saying the option names a file; nothing is written."""
    wb = write_workbook(tmp_path / "hostile.xlsx", tiny_records, solver="highs",
                        solver_options=template.format(d=tmp_path))
    cell = setting_cell(wb, "solver_options")
    before = files_under(tmp_path)
    assert cli.main(["validate", str(wb)]) == EXIT_BAD_INPUT
    out = capsys.readouterr()
    assert f"{cell}: solver_options: highs option" in out.out and "names a file" in out.out, out
    assert cli.main(["run", str(wb), "--case", "0", "--no-simulate"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert cell in err and "names a file" in err and "Traceback" not in err, err
    assert files_under(tmp_path) == before  # no log, no solution file, nothing else


def test_api_refuses_file_options_before_solving(tmp_path):
    """solve(native=...) and translate check the backend's allow-list too (a SolverOptionError,
    exit code 1, a ValueError): the Python API cannot make HiGHS write a file either."""
    inst = solve_module.build_instance(read_case(TINY))
    log = tmp_path / "x.log"
    with pytest.raises(SolverOptionError, match="names a file") as err:
        backends.solve(inst, "highs", native={"log_file": str(log)})
    assert err.value.exit_code == EXIT_BAD_INPUT and isinstance(err.value, ValueError)
    assert not log.exists()
    with pytest.raises(SolverOptionError, match="did you mean 'time_limit'"):
        translate(BACKENDS["highs"], native={"time_limt": 1})
    with pytest.raises(SolverOptionError, match="names a file"):
        solve_module.solve_opf(read_case(TINY), native={"write_model_file": str(tmp_path / "m.lp")})
    assert files_under(tmp_path) == set()


MISSPELLED = {"highs": ("time_limt", "time_limit"), "glpk": ("tmlm", "tmlim"), "cbc": ("secnds", "seconds"),
              "cplex": ("timelimt", "timelimit"), "gurobi": ("TimeLimt", "TimeLimit"), "xpress": ("maxtme", "maxtime"),
              "mosek": ("dparam.optimizer_max_tim", "dparam.optimizer_max_time"), "clarabel": ("max_itr", "max_iter")}


def test_misspellings_cover_every_backend():
    assert set(MISSPELLED) == set(BACKENDS) == set(ALLOWED) == set(FILE_OPTIONS)


@pytest.mark.parametrize("solver", sorted(BACKENDS))
def test_a_misspelled_option_is_refused_for_every_backend(tiny_records, solver):
    """No backend silently ignores a misspelled option: validation refuses it with a did-you-mean
    (no solver needs to be installed)."""
    wrong, right = MISSPELLED[solver]
    data = workbook_bytes(tiny_records, solver=solver, solver_options=f"{wrong}=1")
    errors = [str(i) for i in validate_workbook(data) if i.severity == "error"]
    cell = setting_cell(data, "solver_options")
    assert any(e.startswith(f"{cell}: ") and f"did you mean {right!r}" in e for e in errors), errors
    assert len(errors) == 1, errors


@pytest.mark.parametrize("text", ["abc", "=1", "k=", "time_limit=1; abc"])
def test_malformed_solver_options_is_a_validate_error(tmp_path, tiny_records, capsys, text):
    wb = write_workbook(tmp_path / "bad.xlsx", tiny_records, solver_options=text)
    cell = setting_cell(wb, "solver_options")
    assert cli.main(["validate", str(wb)]) == EXIT_BAD_INPUT
    out = capsys.readouterr().out
    assert f"{cell}: solver_options: solver option" in out and "key=value" in out, out
    assert cli.main(["run", str(wb), "--case", "0", "--no-simulate"]) == EXIT_BAD_INPUT  # not a traceback
    assert cell in capsys.readouterr().err


def test_solver_name_and_good_options(tiny_records):
    """system.solver must be a known backend (case does not matter, as for `find`); options that
    are allowed pass; the bundled workbooks validate."""
    good = workbook_bytes(tiny_records, solver="HiGHS",
                          solver_options="solver=ipm; run_crossover=off\ntime_limit=60; threads=1; random_seed=3")
    assert [i for i in validate_workbook(good) if i.severity == "error"] == []
    bad = workbook_bytes(tiny_records, solver="higs", solver_options="time_limit=60")
    errors = [str(i) for i in validate_workbook(bad) if i.severity == "error"]
    assert errors == [f"{setting_cell(bad, 'solver')}: solver 'higs' is not a known backend (did you mean 'highs'?); "
                      f"known: {', '.join(BACKENDS)} (see `mgdispatch solvers`)"]
    for path in (TINY, SHIP):
        assert check_solver_settings(read_case(path)) == []
    out_of_range = workbook_bytes(tiny_records, solver_options="time_limit=-1; solver=../x; threads=1.5")
    errors = [str(i) for i in validate_workbook(out_of_range) if i.severity == "error"]
    assert len(errors) == 3 and "out of range" in errors[0] and "not one of" in errors[1], errors
    assert "not an integer" in errors[2]


def test_parse_solver_options():
    assert parse_solver_options("a=1; b = 2.5;c=off\nd=1e-7") == {"a": 1, "b": 2.5, "c": "off", "d": 1e-7}
    assert parse_solver_options(None) == {} and parse_solver_options(" ; \n") == {}
    for text, words in (("abc", "key=value"), ("=1", "no name"), ("k=", "no value"), ("a=1; a=2", "twice")):
        with pytest.raises(ValueError, match=words):
            parse_solver_options(text)


# ============================================================================= --solver override, bench


def test_solver_override_checks_the_workbook_options_for_that_solver(tmp_path, tiny_records, capsys, monkeypatch):
    """Options valid for system.solver (highs) but not for the run's solver (glpk): refused at the
    cell before any model is built or solver looked up (so glpk need not be installed)."""
    def must_not_run(*a, **k):
        raise AssertionError("the options must be refused before this")

    monkeypatch.setattr(solve_module, "build_instance", must_not_run)
    monkeypatch.setattr(backends, "find", must_not_run)
    wb = write_workbook(tmp_path / "highs.xlsx", tiny_records, solver="highs", solver_options="run_crossover=off")
    cell = setting_cell(wb, "solver_options")
    case = read_case(wb)  # valid for highs
    with pytest.raises(WorkbookError) as err:
        solve_module.solve_opf(case, solver="glpk")
    assert str(err.value.issues[0]).startswith(f"{cell}: solver_options 'run_crossover=off' not valid for glpk: "
                                               f"glpk option 'run_crossover' is not allowed")
    assert cli.main(["run", str(wb), "--case", "0", "--no-simulate", "--solver", "glpk"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert f"{cell}: solver_options 'run_crossover=off' not valid for glpk" in err, err


def test_bench_config_options_pass_the_same_check():
    ok = Config.parse("workbook:case0:paper:highs:ipm:run_crossover=on;time_limit=300")
    assert ok.options == (("run_crossover", "on"), ("time_limit", 300))
    with pytest.raises(ValueError, match="names a file"):
        Config.parse("workbook:case0:paper:highs:ipm:log_file=bench.log")
    with pytest.raises(ValueError, match="did you mean 'max_iter'"):
        Config.parse("workbook:case0:compact:clarabel:ipm:max_itr=5")


# ============================================================================= the table itself


@pytest.mark.parametrize("name", sorted(BACKENDS))
def test_every_option_mgdispatch_generates_is_allowed(name):
    b = BACKENDS[name]
    generated = {}
    for method in b.methods:
        opts = translate(b, method, time_limit=10.0, tolerance=1e-7, threads=2)
        assert check_native_options(name, opts) == [], (method, opts)
        generated.update(opts)
    assert {b.time_limit, b.threads, *b.tolerance} - {None} <= set(generated)


@pytest.mark.parametrize("name", sorted(BACKENDS))
def test_no_free_text_and_no_file_option_is_allowed(name):
    """Text values come from fixed choices without a path separator; no allowed name is a known
    file option; every entry says what it does."""
    files = {k.lower() for k in FILE_OPTIONS[name]}
    for k, opt in ALLOWED[name].items():
        assert k.lower() not in files, k
        assert opt.kind in ("float", "int", "bool", "choice", "action") and opt.meaning, k
        words = {w.lower() for w in re.split(r"[_.]|(?<=[a-z])(?=[A-Z])", k)}
        assert not words & {"file", "path", "dir", "directory", "log", "output", "write", "solution", "model"}, k
        for c in opt.choices:
            assert re.fullmatch(r"[A-Za-z0-9_.]+", c) and c != "file", (k, c)


def test_highs_names_are_real_highs_options():
    """Every allowed HiGHS option and every listed HiGHS file option is a real option of the
    installed HiGHS (so the file list is not vacuous), of the type the table says; every choice
    and the integer bounds are accepted, one past an upper bound is not."""
    highspy = pytest.importorskip("highspy")
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    ok, T = highspy.HighsStatus.kOk, highspy.HighsOptionType
    assert h.getOptionType("no_such_option_xyz")[0] != ok  # the check can fail
    kinds = {"float": T.kDouble, "int": T.kInt, "choice": T.kString, "bool": T.kBool}
    for k, opt in ALLOWED["highs"].items():
        status, kind = h.getOptionType(k)
        assert status == ok and kind == kinds[opt.kind], (k, kind)
        for c in opt.choices:
            assert h.setOptionValue(k, c) == ok, (k, c)
        if opt.kind == "int":
            for bound in (opt.ge, opt.le):
                if bound is not None:
                    assert h.setOptionValue(k, int(bound)) == ok, (k, bound)
            if opt.le is not None and opt.le != MAX_THREADS:  # MAX_THREADS is mgdispatch's own cap, below HiGHS's
                assert h.setOptionValue(k, int(opt.le) + 1) != ok, k
    for k in FILE_OPTIONS["highs"]:
        assert h.getOptionType(k)[0] == ok, k


def test_clarabel_names_are_its_settings():
    clarabel = pytest.importorskip("clarabel")
    import numpy as np
    import scipy.sparse as sp

    kinds = {"float": float, "int": int, "bool": bool, "choice": str}
    for k, opt in ALLOWED["clarabel"].items():
        settings = clarabel.DefaultSettings()
        assert hasattr(settings, k), k
        assert type(getattr(settings, k)) is kinds[opt.kind], k
        for c in opt.choices:  # Clarabel checks a choice when the solver is made
            settings.verbose = False
            setattr(settings, k, c)
            clarabel.DefaultSolver(sp.csc_matrix((1, 1)), np.array([1.0]), sp.csc_matrix(np.array([[1.0]])),
                                   np.array([1.0]), [clarabel.NonnegativeConeT(1)], settings)


def test_glpk_names_are_glpsol_options():
    glpsol = shutil.which("glpsol")
    if not glpsol:
        pytest.skip("glpsol is not installed")
    text = subprocess.run([glpsol, "--help"], capture_output=True, text=True, timeout=60).stdout
    options = set(re.findall(r"--([a-z]+)", text))
    assert "tmlim" in options and "nosuchoption" not in options
    assert set(ALLOWED["glpk"]) <= options, set(ALLOWED["glpk"]) - options
    assert set(FILE_OPTIONS["glpk"]) <= options, set(FILE_OPTIONS["glpk"]) - options


def test_cbc_names_are_cbc_parameters():
    """cbc's own help for each name (``cbc -name?? -quit``) names exactly that parameter (cbc
    also takes abbreviations: the full name is the one shown with its optional part in brackets)."""
    cbc = shutil.which("cbc")
    if not cbc:
        pytest.skip("cbc is not installed")

    def full_name(name):
        out = subprocess.run([cbc, f"-{name}??", "-quit"], capture_output=True, text=True, timeout=60,
                             stdin=subprocess.DEVNULL).stdout
        m = re.search(r"^(\S+) : ", out, re.M)
        return m.group(1).replace("(", "").replace(")", "") if m else None

    assert full_name("nosuchoption") is None  # the check can fail
    for k in [*ALLOWED["cbc"], *FILE_OPTIONS["cbc"]]:
        assert full_name(k) == k, k


def test_docs_list_the_allow_list_as_the_code_has_it():
    """docs/untrusted_workbooks.md holds render_markdown() between its markers (regenerate with
    `python -m mgdispatch.data.solver_options` and paste)."""

    from mgdispatch.data.solver_options import render_markdown

    text = (ROOT / "docs" / "untrusted_workbooks.md").read_text()
    begin = "<!-- BEGIN generated by `python -m mgdispatch.data.solver_options` -->\n"
    block = text[text.index(begin) + len(begin):text.index("<!-- END generated -->")]
    assert block == render_markdown()


def test_methods_match_the_backends_and_a_missing_method_is_a_validate_error(tmp_path):
    """METHODS (data layer) == the methods BACKENDS maps (opf layer); a method the solver lacks is an
    error at system!B<row> at validate (it was exit 3, 'missing backend', at run time)."""
    from mgdispatch.data.records import case_from_records, records_of
    from mgdispatch.data.solver_options import METHODS
    from mgdispatch.data.validate import read_case
    from mgdispatch.errors import WorkbookError
    from mgdispatch.opf.backends import BACKENDS

    assert {k: tuple(b.methods) for k, b in BACKENDS.items()} == METHODS
    rec = records_of(read_case(TINY))
    rec["system"].update(solver="clarabel", solver_method="simplex")
    with pytest.raises(WorkbookError, match=r"system!B\d+: solver_method 'simplex' is not offered by clarabel"):
        case_from_records(rec, "method")


def test_thread_counts_are_bounded():
    """threads=100000 made HiGHS abort after two minutes; every backend's thread option has a cap."""
    from mgdispatch.data.solver_options import ALLOWED, MAX_THREADS, check_native_options

    for backend, options in ALLOWED.items():
        for name, opt in options.items():
            if "thread" in name.lower():
                assert opt.le == MAX_THREADS, (backend, name)
                assert check_native_options(backend, {name: MAX_THREADS + 1})
