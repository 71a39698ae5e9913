"""The performance work, checked for correctness (never for speed: the speed targets live in
``mgdispatch bench`` and docs/performance.md):

* the compact formulation is the paper formulation's LP: the same optimum (1e-6 relative) on tiny2
  and the shipboard case, every component cites its equation, docs/model.md lists them;
* the clarabel backend (a dependency since it became the bundled workbook's solver) returns a
  SolveStatus, loads the primal solution into the Pyomo variables and agrees with HiGHS;
* the standard form handed to matrix backends, and the benchmark's parsing, tables and doc section.
"""
from __future__ import annotations

import copy
import inspect
import json
import re
import subprocess
import sys

import pyomo.environ as pyo
import pytest

from conftest import ROOT, SHIP, TINY, resolve_function
from mgdispatch.tools import bench
from mgdispatch.opf import model as mgmodel
from mgdispatch.opf.backends import BACKENDS, preferred_formulation, solve
from mgdispatch.opf.clarabel import standard_form
from mgdispatch.opf.solve import build_instance, solve_opf
from mgdispatch.data.records import case_from_records, records_of
from mgdispatch.data.validate import read_case
from mgdispatch.opf.model import COMPACT_EQUATIONS, EQUATIONS, ModelOptions



@pytest.fixture(scope="module")
def tiny():
    return read_case(TINY)


@pytest.fixture(scope="module")
def ship():
    return read_case(SHIP)


# ============================================================================= compact = paper


def test_unknown_formulation_is_refused():
    with pytest.raises(ValueError, match="formulation"):
        ModelOptions(formulation="dense")


@pytest.mark.parametrize("dynamics", [True, False])
def test_compact_is_smaller_and_cites_its_equations(tiny, dynamics):
    paper = build_instance(tiny, dynamics=dynamics, formulation="paper")
    compact = build_instance(tiny, dynamics=dynamics, formulation="compact")
    assert compact.nvariables() < paper.nvariables()
    for name in ("P_ij", "P_ji", "Q_ij", "Q_ji", "P_e", "Q_e"):  # defined quantities: Expressions
        assert isinstance(getattr(compact, name), pyo.Expression), name
        assert isinstance(getattr(paper, name), pyo.Var), name
    comps = list(compact.component_objects((pyo.Constraint, pyo.Objective, pyo.Expression)))
    bad = [(c.name, c.doc) for c in comps if not (c.doc or "").startswith("Eq")]
    assert not bad, bad


def compact_docs_table() -> dict[str, tuple[str, tuple[str, ...]]]:
    """Rows ``| k | function | components | meaning |`` of the compact table in docs/model.md."""
    text = (ROOT / "docs" / "model.md").read_text()
    section = text.split("### The compact formulation", 1)[1].split("###", 1)[0]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"^\|\s*(\d+\w?)\s*\|", line)
        if m:
            cells = line.split("|")
            rows[m.group(1)] = (cells[2].strip().strip("`"), tuple(re.findall(r"`(\w+)`", cells[3])))
    return rows


def test_docs_compact_table_matches_COMPACT_EQUATIONS():
    table = compact_docs_table()
    changed = {k: (f, c) for k, (f, c, m) in COMPACT_EQUATIONS.items() if EQUATIONS.get(k) != (f, c, m)}
    assert table == changed
    assert set(COMPACT_EQUATIONS) == set(EQUATIONS)  # every equation is stated in both formulations


@pytest.mark.parametrize("eq", sorted(COMPACT_EQUATIONS))
def test_each_compact_component_exists_and_cites_its_equation(tiny, eq):
    exact = {"discretization": "exact"} if eq in ("X1", "X2") else {}  # the exact step's rows (Eqs. X1, X2)
    inst = build_instance(tiny, formulation="compact", **exact)
    func, comps, _ = COMPACT_EQUATIONS[eq]
    src = inspect.getsource(resolve_function(func))
    for c in comps:
        comp = getattr(inst, c, None)
        assert comp is not None, f"Eq. ({eq}): {c} is not a component of the compact model"
        assert re.search(rf"\bm\.{c}\b|[\"']{c}[\"']", src), f"{func} neither defines nor uses {c}"
        assert re.search(rf"\({re.escape(eq)}\)", comp.doc or ""), (c, comp.doc)


def _objectives(case, solver, method="ipm"):
    out = {}
    for f in ("paper", "compact"):
        d = solve_opf(case, solver=solver, method=method, formulation=f)
        assert d.report.lp_formulation == f
        out[f] = d
    return out


def test_compact_reaches_the_paper_optimum_with_the_exact_step(tiny):
    """discretization = exact (Eq. X1) in both formulations: the same LP, objectives within 1e-6 relative
    (measured 3.5e-8 with HiGHS)."""
    from mgdispatch.opf.solve import solve_opf as solve

    obj = [solve(tiny, solver="highs", formulation=f, discretization="exact").report.objective
           for f in ("paper", "compact")]
    assert obj[1] == pytest.approx(obj[0], rel=1e-6)


@pytest.mark.parametrize("solver", ["highs", "clarabel"])
def test_compact_reaches_the_paper_optimum_on_tiny2(tiny, solver):
    """Same LP, same optimum: objectives within 1e-6 relative (measured 1e-9 with HiGHS ipm, 1e-9
    with Clarabel); the LP cost and the P_m at the end of the horizon agree too."""
    d = _objectives(tiny, solver)
    a, b = (d[f].record() for f in ("paper", "compact"))
    assert b["objective"] == pytest.approx(a["objective"], rel=1e-6)
    assert b["cost_lp_usd"] == pytest.approx(a["cost_lp_usd"], rel=1e-6)
    ga, gb = (d[f].results.gen["P_m"].groupby(level="gen").last() for f in ("paper", "compact"))
    assert (ga - gb).abs().max() < 1e-5


def test_compact_reaches_the_paper_optimum_on_the_shipboard_case(ship):
    """The bundled case: objectives within 1e-6 relative (measured 3e-8 with Clarabel, 4e-8 with
    HiGHS simplex), the loss relaxation exact in both (gap < 1e-6 MW), the same LP cost."""
    d = _objectives(ship, "clarabel", "ipm")
    a, b = (d[f].record() for f in ("paper", "compact"))
    assert b["objective"] == pytest.approx(a["objective"], rel=1e-6)
    assert b["cost_lp_usd"] == pytest.approx(a["cost_lp_usd"], rel=1e-6)
    for s in (a, b):
        assert s["loss_relaxation_gap_MW"] < 1e-6 and s["loss_domain_max_used"] < 0.999
    # the compact results tables carry the same columns, the flows and outputs evaluated from their Expressions
    ra, rb = d["paper"].results, d["compact"].results
    assert list(ra.gen.columns) == list(rb.gen.columns) and list(ra.line.columns) == list(rb.line.columns)
    assert (rb.line["P_ij"] + rb.line["P_ji"]).abs().max() < 1e-12  # Eq. (3): P_ji = -P_ij exactly


def test_compact_keeps_a_lossless_line_to_one_cut(tiny):
    """tiny2's line has r = 0: all S cuts would read P_loss >= 0; one is kept."""
    inst = build_instance(tiny, formulation="compact")
    assert len(inst.ineq_loss) == len(inst.TD)


# ============================================================================= backends


def test_formulation_follows_the_backend(tiny):
    assert preferred_formulation("highs") == "paper" and preferred_formulation("HiGHS") == "paper"
    assert preferred_formulation("clarabel") == "compact"
    assert preferred_formulation("no-such-solver") == "paper"
    assert {b.formulation for b in BACKENDS.values()} <= set(mgmodel.FORMULATIONS)
    assert solve_opf(tiny).report.lp_formulation == "paper"  # the workbook's highs


def test_standard_form_merges_ranged_rows_and_keeps_bounds():
    m = pyo.ConcreteModel()
    m.x = pyo.Var(bounds=(0, 3))
    m.y = pyo.Var(bounds=(-1, None))
    m.z = pyo.Var()
    m.eq = pyo.Constraint(expr=m.x + m.y == 1)
    m.rng = pyo.Constraint(expr=pyo.inequality(0, m.x - m.z, 2))
    m.ge = pyo.Constraint(expr=m.x >= 0.5)
    m.obj = pyo.Objective(expr=m.x + 2 * m.y + 3, sense=pyo.maximize)
    lp = standard_form(m)
    assert lp.A.shape == (3, 3)  # the ranged row once
    assert list(lp.row_lo) == [1, 0, 0.5] and list(lp.row_hi) == [1, 2, float("inf")]
    assert list(lp.col_lo) == [0, -1, -float("inf")] and list(lp.col_hi) == [3, float("inf"), float("inf")]
    assert lp.sense == -1 and list(lp.c) == [-1, -2, 0] and lp.c0 == -3  # the minimized objective


def test_clarabel_solve_loads_the_solution_and_agrees_with_highs(tiny):
    inst = build_instance(tiny, formulation="compact")
    stats = {}
    st = solve(inst, "clarabel", stats=stats)
    assert st.ok and st.termination == "optimal" and st.solver == "clarabel" and st.interface == "clarabel"
    assert st.objective == pytest.approx(pyo.value(inst.objective), rel=1e-12)  # loaded into the Pyomo vars
    assert all(v.value is not None for v in inst.P_m.values())
    assert stats["iterations"]["ipm"] > 0 and stats["compile_s"] >= 0 and stats["status"] == "Solved"
    ref = solve_opf(tiny, solver="highs", method="simplex").summary.objective
    assert st.objective == pytest.approx(ref, rel=1e-6)
    json.dumps(st.to_dict())


def test_clarabel_reports_an_infeasible_case_as_a_status(tiny):
    recs = copy.deepcopy(records_of(tiny))
    recs["loads"][0]["P_d"] = 50.0  # > 2 x 20 MW of generation
    inst = build_instance(case_from_records(recs), formulation="compact")
    st = solve(inst, "clarabel", raise_on_failure=False)
    assert not st.ok and st.termination == "infeasible" and st.objective is None
    assert "generation limits" in st.message
    assert all(v.value is None for v in inst.P_m.values())  # nothing loaded


class _StallFirst:
    """clarabel.DefaultSolver whose first ``n`` solves report ``status`` (default InsufficientProgress, the
    status of a line search that ends at step 0, seen once on tiny2 with a 75 s horizon and Clarabel's
    default gap of 1e-8) with the real point; the settings of every attempt are recorded."""

    def __init__(self, real, n=1, status="InsufficientProgress"):
        self.real, self.n, self.settings, self.status = real, n, [], status

    def __call__(self, P, q, A, b, cones, settings):
        self.settings.append(settings)
        engine = self.real(P, q, A, b, cones, settings)
        stall = len(self.settings) <= self.n
        stub = self

        class Engine:
            def solve(_):
                sol = engine.solve()
                if not stall:
                    return sol
                from types import SimpleNamespace
                return SimpleNamespace(status=stub.status, x=sol.x, iterations=sol.iterations,
                                       solve_time=sol.solve_time, obj_val=sol.obj_val)

        return Engine()


def test_clarabel_retries_with_shorter_steps_when_it_stalls(tiny, monkeypatch):
    """A stalled first attempt is solved again with max_step_fraction 0.95 (backends.CLARABEL_RETRY);
    the result is optimal and equals HiGHS's to 1e-6; a stall of both attempts is a failure."""
    import clarabel

    from mgdispatch.opf.clarabel import CLARABEL_RETRY

    stub = _StallFirst(clarabel.DefaultSolver)
    monkeypatch.setattr(clarabel, "DefaultSolver", stub)
    d = solve_opf(tiny, solver="clarabel")
    assert d.report.solve_status.ok and d.report.solver_stats["attempts"] == 2 and "second attempt" in d.report.solve_status.message
    assert [s.max_step_fraction for s in stub.settings] == [0.99, CLARABEL_RETRY["max_step_fraction"]]
    ref = solve_opf(tiny, solver="highs", method="ipm").summary.objective
    assert d.summary.objective == pytest.approx(ref, rel=1e-6)

    monkeypatch.setattr(clarabel, "DefaultSolver", _StallFirst(stub.real, n=2))
    inst = build_instance(tiny, formulation="compact")
    st = solve(inst, "clarabel", raise_on_failure=False)
    assert not st.ok and "InsufficientProgress" in st.message


def test_clarabel_retry_shares_the_time_limit(tiny, monkeypatch):
    """time_limit bounds both attempts together: the second gets what the first left over."""
    import clarabel

    stub = _StallFirst(clarabel.DefaultSolver)
    monkeypatch.setattr(clarabel, "DefaultSolver", stub)
    inst = build_instance(tiny, formulation="compact")
    st = solve(inst, "clarabel", time_limit=60.0)
    assert st.ok and len(stub.settings) == 2
    assert stub.settings[0].time_limit == 60.0 and 0 < stub.settings[1].time_limit < 60.0


def test_run_with_clarabel_uses_the_compact_formulation(tmp_path):
    res = subprocess.run([sys.executable, "-m", "mgdispatch", "run", str(TINY), "--case", "0", "--solver", "clarabel",
                          "--no-simulate", "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    c0 = json.loads((tmp_path / "summary.json").read_text())["cases"]["0"]
    assert c0["status"] == "optimal" and c0["solver"] == "clarabel" and c0["lp_formulation"] == "compact"
    res = subprocess.run([sys.executable, "-m", "mgdispatch", "run", str(TINY), "--case", "0", "--solver", "highs",
                          "--no-simulate", "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "summary.json").read_text())["cases"]["0"]["lp_formulation"] == "paper"


# ============================================================================= the benchmark (no timing asserted)


def test_bench_config_specs():
    c = bench.Config.parse("x10:case0:compact:clarabel:ipm:tol_feas=1e-7")
    assert (c.case, c.scope, c.formulation, c.solver, c.method, c.options) == (
        "x10", "case0", "compact", "clarabel", "ipm", (("tol_feas", 1e-7),))
    assert bench.Config.parse("synth-100x20:case0:paper:highs:simplex").case == "synth-100x20"
    for bad in ("workbook:case0:paper", "workbook:week:paper:highs:ipm", "workbook:case0:dense:highs:ipm",
                "moon:case0:paper:highs:ipm", "x10:all:paper:highs:ipm", "synth-foo:case0:paper:highs:ipm",
                "synth-100:case0:paper:highs:ipm", "synth-4x8:case0:paper:highs:ipm",
                "workbook:all:compact:highs:ipm", "workbook:all:paper:highs:ipm:presolve=off"):
        with pytest.raises(ValueError):
            bench.Config.parse(bad)
    names = {c.solver for c in bench.suite("targets", {"highs"})}
    assert names == {"highs"}  # configurations of absent solvers are left out


def _result(case="workbook", error=None, **times):
    cfg = bench.Config(case=case)  # rows are told apart by their configuration (from_json keeps the last)
    if error:
        return bench.Result(cfg, {}, 0, float("nan"), error=error)
    return bench.Result(cfg, {"build": 0.5, "solve": 1.0, "build_solve": 1.5, "total": 2.0, **times}, 3, 200.0,
                        {"ipm": 40}, 1.25, 100, 90, "optimal")


def _saved(results, repeat):
    env = dict(python="3", machine="x", cpus=2, pyomo="6", highspy="1", clarabel="0.11", load_average=[1.0, 1, 1],
               load_average_end=[1.5])
    return bench.to_json(dict(workbook="w.xlsx", repeat=repeat, environment=env, results=results,
                              targets=bench.evaluate_targets(results)))


def test_table_rows_have_the_header_columns_even_for_failures():
    """A failed row (its error holding '|' and a newline, as a worker's stderr can) keeps one line
    and the header's number of cells."""
    out = bench.from_json(_saved([_result(), _result("x10", error="worker failed: a | b\nValueError: x")], 5))
    table = [ln for ln in bench.render_markdown(out).splitlines() if ln.startswith(("| workbook", "| x10", "| case |"))]
    cells = [len(re.split(r"(?<!\\)\|", ln)) for ln in table]
    assert len(table) == 3 and len(set(cells)) == 1, table
    assert "ValueError: x" in table[2] and "a \\| b" in table[2]


def test_saved_runs_merge_and_merge_again(tmp_path):
    """--from-json a --from-json b: one table, each row with its own run count; a merged file merges again."""
    a, b = _saved([_result()], 5), _saved([_result("x10")], 1)
    merged = bench.from_json(a, b)
    assert [r.config.case for r in merged["results"]] == ["workbook", "x10"] and merged["repeat"] == [5, 1]
    text = bench.render_markdown(merged)
    assert "several runs merged" in text and "| x10 | case0 | paper | highs / ipm | 3 |" in text
    again = bench.from_json(bench.to_json(merged), a)  # a's row measured again: replaced, not repeated
    assert [r.config.case for r in again["results"]] == ["workbook", "x10"] and again["repeat"] == [5, 1]
    newer = bench.from_json(a, b, _saved([_result(build_solve=0.9)], 5))
    assert [r.times["build_solve"] for r in newer["results"]] == [0.9, 1.5]  # the later measurement, in place
    with pytest.raises(ValueError):
        bench.from_json()


def test_write_doc_refuses_broken_markers(tmp_path):
    doc = tmp_path / "p.md"
    for text in (f"{bench.END}\nx\n{bench.BEGIN}\n", f"{bench.BEGIN}\nonly the start\n",
                 f"{bench.BEGIN}\n{bench.END}\n{bench.BEGIN}\n{bench.END}\n"):
        doc.write_text(text)
        with pytest.raises(ValueError, match="nothing was written"):
            bench.write_doc(doc, "t\n")
        assert doc.read_text() == text


def test_bench_command_refuses_to_replace_a_json_file(tmp_path):
    out = tmp_path / "b.json"
    out.write_text("mine")
    res = subprocess.run([sys.executable, "-m", "mgdispatch", "bench", str(TINY), "--repeat", "1", "--config",
                          "workbook:case0:paper:highs:ipm", "--json", str(out)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 1 and "exists" in res.stderr and out.read_text() == "mine"
    res = subprocess.run([sys.executable, "-m", "mgdispatch", "bench", "--repeat", "0"], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 1 and "--repeat" in res.stderr


def test_write_doc_replaces_only_the_generated_section(tmp_path):
    doc = tmp_path / "performance.md"
    doc.write_text(f"# Performance\n\nhand-written\n\n{bench.BEGIN}\nold table\n{bench.END}\n\nanalysis kept\n")
    bench.write_doc(doc, "new table\n")
    text = doc.read_text()
    assert "old table" not in text and "new table" in text
    assert text.startswith("# Performance\n\nhand-written") and text.endswith("analysis kept\n")
    fresh = tmp_path / "new.md"
    bench.write_doc(fresh, "t\n")
    assert bench.BEGIN in fresh.read_text()


def test_docs_performance_has_one_generated_section():
    text = (ROOT / "docs" / "performance.md").read_text()
    assert text.count(bench.BEGIN) == 1 and text.count(bench.END) == 1
    assert "mgdispatch bench" in text.split(bench.BEGIN)[0]  # the command is named in the hand-written part


def test_bench_command_runs_a_configuration(tmp_path):
    """`mgdispatch bench` on tiny2, one run: the worker process reports every stage, the peak memory,
    the iteration count and the objective; the table and targets are printed."""
    out = tmp_path / "b.json"
    res = subprocess.run([sys.executable, "-m", "mgdispatch", "-q", "bench", str(TINY), "--repeat", "1",
                          "--config", "workbook:case0:paper:highs:ipm", "--json", str(out)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "| workbook | case0 | paper | highs / ipm |" in res.stdout and "| target |" in res.stdout
    r = json.loads(out.read_text())["results"][0]
    # > 50 MiB: the worker has imported pandas, Pyomo and highspy (each alone 30-60 MiB resident)
    assert r["error"] is None and r["runs"] == 1 and r["peak_rss_mib"] > 50
    assert {"read", "validate", "build", "solve", "extract", "build_solve", "total"} <= set(r["times"])
    assert r["iterations"]["ipm"] > 0 and r["termination"] == "optimal"
    ref = solve_opf(read_case(TINY), solver="highs", method="ipm").summary.objective
    assert r["objective"] == pytest.approx(ref, rel=1e-9)  # the same LP and solver


def test_compact_equals_the_paper_without_loss_penalty(tiny):
    """With loss_penalty = 0 (the paper's objective) nothing prices the relaxed losses, so the two
    formulations are the same LP only if the compact P_loss has the paper's range: the segments
    cap it at sum alpha_s width_s = g theta_bar^2 (Eqs. (9), (13)); on tiny2's lossless line that
    is 0. Same optimum to 1e-6 relative, the same (zero) losses."""
    recs = copy.deepcopy(records_of(tiny))
    recs["system"]["loss_penalty"] = 0.0
    case = case_from_records(recs)
    a, b = (solve_opf(case, solver="highs", method="ipm", formulation=f) for f in ("paper", "compact"))
    assert b.summary.objective == pytest.approx(a.summary.objective, rel=1e-6)
    assert b.results.line["P_loss"].abs().max() < 1e-9 and a.results.line["P_loss"].abs().max() < 1e-9


def test_bench_all_scope_times_the_whole_report():
    """Scope 'all' is `mgdispatch report` (in-process here, one run on tiny2): every stage is timed,
    the total covers the case studies and the report files after them."""
    raw = bench.run_worker(str(TINY), bench.Config(scope="all", formulation="paper", solver="highs"), 1)
    t = raw["runs"][0]["times"]
    assert {"read", "validate", "build", "solve", "case0_simulate", "case1_simulate", "case2_simulate", "plot",
            "write", "report", "run_total", "total"} <= set(t)
    assert t["total"] >= t["run_total"] + t["report"] > t["run_total"] > t["build_solve"] > 0
    assert raw["runs"][0]["formulation_used"] == "paper" and set(raw["runs"][0]["costs"]) == {"0", "1", "2"}


def test_clarabel_takes_faer_where_rows_couple_many_columns():
    """kkt_method: the sum over the rows of nonzeros^2 (each row's clique in the factor) against
    FAER_MIN_CLIQUES = 5e6: 2,000 rows of 50 nonzeros (exactly 5e6) take faer, 1,999 of them QDLDL."""
    import numpy as np
    import scipy.sparse as sp

    from mgdispatch.opf.clarabel import FAER_MIN_CLIQUES, attempt_options, kkt_method

    assert FAER_MIN_CLIQUES == 5e6

    def rows(n):
        return sp.csr_array((np.ones(n * 50), (np.repeat(np.arange(n), 50), np.tile(np.arange(50), n))), shape=(n, 50))

    assert kkt_method(rows(2000)) == "faer" and kkt_method(rows(1999)) == "qdldl"
    assert kkt_method(rows(2000).tocsc()) == "faer" and kkt_method(rows(1999).tocsc()) == "qdldl"  # Clarabel's layout
    first, retry = attempt_options({}, rows(2000))
    assert first["direct_solve_method"] == "faer" and retry["direct_solve_method"] == "qdldl"
    first, retry = attempt_options({"direct_solve_method": "faer"}, rows(1))  # the workbook's choice stays
    assert first["direct_solve_method"] == retry["direct_solve_method"] == "faer"
    assert attempt_options({"max_step_fraction": 0.9}, rows(1))[1] is None


def test_a_stalled_faer_solve_is_solved_again_with_qdldl(tiny, ship, monkeypatch):
    """faer chosen by the LP's structure (here forced: FAER_MIN_CLIQUES = 0) that stalls is solved again
    with QDLDL and the retry's shorter steps; the optimum equals the QDLDL solve's to 1e-6.  The bundled
    ship's Case 0 LP keeps QDLDL (its rows: at most 18 nonzeros)."""
    import clarabel

    from mgdispatch.opf import clarabel as cl

    assert solve_opf(ship, solver="clarabel").report.solver_stats["kkt_method"] == "qdldl"
    ref = solve_opf(tiny, solver="clarabel").summary.objective
    monkeypatch.setattr(cl, "FAER_MIN_CLIQUES", 0.0)
    stub = _StallFirst(clarabel.DefaultSolver)
    monkeypatch.setattr(clarabel, "DefaultSolver", stub)
    d = solve_opf(tiny, solver="clarabel")
    assert d.report.solve_status.ok and d.report.solver_stats["attempts"] == 2
    assert d.report.solver_stats["kkt_method"] == "faer"
    assert [s.direct_solve_method for s in stub.settings] == ["faer", "qdldl"]
    assert d.summary.objective == pytest.approx(ref, rel=1e-6)


def test_an_almost_infeasible_verdict_is_solved_again_before_it_counts(tiny, monkeypatch):
    """Clarabel's AlmostPrimalInfeasible (its reduced tolerances only) on a feasible LP is solved again
    with the retry's settings, which solve it: optimal, the QDLDL solve's objective to 1e-6."""
    import clarabel

    ref = solve_opf(tiny, solver="clarabel").summary.objective
    stub = _StallFirst(clarabel.DefaultSolver, status="AlmostPrimalInfeasible")
    monkeypatch.setattr(clarabel, "DefaultSolver", stub)
    d = solve_opf(tiny, solver="clarabel")
    assert d.report.solve_status.ok and d.report.solver_stats["attempts"] == 2
    assert d.summary.objective == pytest.approx(ref, rel=1e-6)
