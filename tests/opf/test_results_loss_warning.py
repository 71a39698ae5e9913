"""The warning when the LP's piecewise-linear losses over-state the quadratic loss of its own angles
(issue 26 item 3: a standard OPF 6 % above the AC optimum said nothing)."""
from __future__ import annotations

import copy

import pytest

from conftest import TINY
from mgdispatch.data.records import case_from_records, records_of
from mgdispatch.data.validate import read_case
from mgdispatch.opf.problem import LOSS_MODEL_WARN_SHARE
from mgdispatch.opf.solve import solve_opf


def lossy_tiny(**system):
    """tiny2 with r = 0.01 pu on its line (x = 0.05 pu) and the given system settings."""
    r = copy.deepcopy(records_of(read_case(TINY)))
    r["lines"][0]["r"] = 0.01
    r["system"].update(system)
    return case_from_records(r, name="lossy tiny2")


def test_one_wide_loss_segment_is_warned_about_with_its_closed_form_excess():
    """S = 1 segment on theta_bar = 0.5 rad: the LP's loss is the chord g theta_bar |theta| of g theta^2,
    so at the optimum it exceeds g theta^2 by g |theta| (theta_bar - |theta|) (g = r / (r^2 + x^2) =
    3.846 pu), here about 0.6 MW on a 10 MW load, above the 0.5 % share: warned, with the number
    recomputed from the LP's own angle (1e-6 relative)."""
    case = lossy_tiny(S=1, theta_bar=0.5)
    d = solve_opf(case, dynamics=False)
    line = d.results.line.xs("L1", level="line").iloc[0]
    g = 0.01 / (0.01 ** 2 + 0.05 ** 2)
    th = abs(float(line["theta_ij"]))
    expected = g * th * (0.5 - th) * float(case.settings["S_base"])
    assert d.summary.loss_model_excess_MW == pytest.approx(expected, rel=1e-6)
    assert expected > LOSS_MODEL_WARN_SHARE * 10.0
    warned = [w for w in d.report.warnings if "quadratic loss g theta^2" in w]
    assert warned and f"{expected:.3g} MW" in warned[0] and "raise system.S" in warned[0]


def test_the_default_loss_model_is_not_warned_about():
    """The default S = 10 segments on a domain sized from the flows: the excess is a small share of the
    load (measured 0.013-0.08 % on MATPOWER and PGLib cases), no warning."""
    d = solve_opf(lossy_tiny(), dynamics=False)
    assert 0 <= d.summary.loss_model_excess_MW < LOSS_MODEL_WARN_SHARE * 10.0
    assert not [w for w in d.report.warnings if "quadratic loss g theta^2" in w]
