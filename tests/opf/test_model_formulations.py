"""The compact formulation is the same LP as the paper-exact one (fewer rows and columns)."""
from __future__ import annotations

import pytest

from conftest import TINY
from mgdispatch.opf.solve import solve_opf
from mgdispatch.data.validate import read_case


@pytest.mark.parametrize("dynamics", [True, False], ids=["case0", "standard_opf"])
def test_compact_reaches_the_paper_optimum(dynamics):
    case = read_case(TINY)
    paper = solve_opf(case, dynamics=dynamics, formulation="paper").results
    compact = solve_opf(case, dynamics=dynamics, formulation="compact").results
    # Same optimum by construction (epigraph cuts of the convex PWL cost and loss, defined
    # quantities as expressions); measured 7e-8 relative on tiny2, tolerance 1e-6 (issue 6).
    assert compact.summary.objective == pytest.approx(paper.summary.objective, rel=1e-6)
    assert compact.summary.cost_usd == pytest.approx(paper.summary.cost_usd, rel=1e-6)
    assert compact.summary.variables <= paper.summary.variables
    P_paper = paper.gen["P_m"].to_numpy()
    P_compact = compact.gen["P_m"].to_numpy()
    assert abs(P_paper - P_compact).max() < 1e-5  # pu; both solvers stop at 1e-7..1e-8 tolerances
