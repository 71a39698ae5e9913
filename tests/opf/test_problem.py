"""The one solve loop (mgdispatch.opf.problem): what a repair changes in the LP it solves next."""
from __future__ import annotations

import pytest

from conftest import SHIP
from mgdispatch.data.records import case_from_records, records_of
from mgdispatch.data.validate import read_case
from mgdispatch.opf import problem as problem_module
from mgdispatch.opf.solve import solve_opf


@pytest.fixture(scope="module")
def dumping_ship():
    """The ship's Case 0 on the reduced fast grid at kappa = 1000 $/(pu s): with the blank loss_penalty's
    default the LP uses 13.6 kW of losses as a dump load (measured; the same at kappa 40 on the paper's grid), so the
    loop raises the penalty."""
    r = records_of(read_case(SHIP))
    r["system"] = {**r["system"], "kappa": 1000.0, "fast_grid": "reduced"}
    return case_from_records(r, name="ship at kappa 1000")


def test_a_penalty_repair_sets_the_penalty_in_the_built_lp_and_solves_the_same_lp(dumping_ship, monkeypatch):
    """A repair that raises loss_penalty alone does not build again (one build for two or more solves),
    and what it solves is the LP a build with that penalty in the workbook's cell states: the same
    objective to 1e-9 relative (Clarabel on the same matrices; the two solves differ only in how the
    penalty reached the objective)."""
    builds = []
    real = problem_module.Problem.build

    def counted(self, *a, **k):  # Case 0's builds (not those of the standard OPFs that size its loss domains)
        if self.options.dynamics:
            builds.append(self.what)
        return real(self, *a, **k)

    monkeypatch.setattr(problem_module.Problem, "build", counted)
    d = solve_opf(dumping_ship, solver="clarabel")
    raised = [r for r in d.report.repairs if "loss_penalty raised" in r]
    assert raised and len(raised) == len(d.report.repairs)  # penalty repairs only: the domains were not resized
    assert len(builds) == 1
    assert d.report.loss_gap_MW < 1e-3  # exact after the repair (a gap of 1 W or more would be repaired again)

    r = records_of(dumping_ship)
    r["system"] = {**r["system"], "loss_penalty": d.report.loss_penalty}
    fixed = solve_opf(case_from_records(r, name="penalty in the cell"), solver="clarabel")
    assert fixed.report.repairs == [] and len(builds) == 2
    assert fixed.report.objective == pytest.approx(d.report.objective, rel=1e-9)
