"""Case 0 with a load step no dispatch can carry ends with that verdict (issue 26: "a clear
'infeasible load step' verdict"), named at its events row, not a bare "infeasible" (opf.solve)."""
from __future__ import annotations

import pytest

from conftest import TINY
from mgdispatch.data.records import case_from_records, records_of
from mgdispatch.data.validate import read_case
from mgdispatch.errors import SolveError
from mgdispatch.opf.solve import solve_opf


def stepped(scale: float):
    """tiny2 (two 20 MW units, one 10 MW load) with its step at 2.5 s set to ``scale`` x the load."""
    r = records_of(read_case(TINY))
    r["events"] = [{**r["events"][0], "scale_P": scale}]
    return case_from_records(r, name=f"tiny2 x{scale:g}")


def test_a_step_beyond_the_units_is_an_infeasible_load_step_at_its_cell():
    """x4.5: 45 MW of load against 40 MW of units (P_g_max 20 + 20): the standard OPF at the loads
    after the event is infeasible, and the error says so at events!B2 (the row's t), with the totals."""
    with pytest.raises(SolveError) as exc:
        solve_opf(stepped(4.5), solver="highs")
    text = str(exc.value)
    assert text.startswith("infeasible load step: the loads from the event at t = 2.5 s (events!B2) are infeasible")
    assert "45 MW of load above the generation limits, 40 MW of P_g_max" in text


def test_a_step_the_units_carry_is_solved_as_before():
    """x1.4, tiny2's own step (14 MW against 40 MW): optimal, no verdict."""
    assert solve_opf(stepped(1.4), solver="highs").report.status == "optimal"


def test_a_load_the_units_cannot_carry_before_any_event_is_named_so():
    """load_scale 4.2: 42 MW against 40 MW from t0 on; the verdict is the load at t0, not the step
    (a review found it blamed on the step)."""
    r = records_of(read_case(TINY))
    r["system"] = {**r["system"], "load_scale": 4.2}
    with pytest.raises(SolveError) as exc:
        solve_opf(case_from_records(r, name="tiny2 x4.2"), solver="highs")
    assert str(exc.value).startswith("infeasible load: the loads at t0 are infeasible in the standard OPF itself")
    assert "42 MW of load above the generation limits, 40 MW of P_g_max" in str(exc.value)


def test_an_infeasible_load_through_the_voltage_limits_carries_the_standard_opfs_diagnosis():
    """tiny2 with 5 pu of line charging and units that absorb no reactive power (tests/opf/
    test_solve_standard.py): Case 0's verdict names the loads at t0 and gives the standard OPF's own
    diagnosis, the voltage limits and the buses beyond them."""
    from mgdispatch.opf.solve import VOLTAGE_VERDICT

    r = records_of(read_case(TINY))
    charged = {**r, "lines": [{**ln, "b_sh": 5.0} for ln in r["lines"]],
               "generators": [{**g, "Q_g_min": 0.0} for g in r["generators"]]}
    with pytest.raises(SolveError) as exc:
        solve_opf(case_from_records(charged), solver="highs")
    text = str(exc.value)
    assert text.startswith("infeasible load: the loads at t0") and VOLTAGE_VERDICT in text and "buses!B2" in text


def test_where_the_standard_opfs_size_the_domains_an_infeasible_step_is_named_before_case0_is_built(monkeypatch):
    """With the standard OPFs of the load instants asked for on any network (PRESIZE_MIN_BUSES = 0; by
    default from 31 buses) and theta_bar blank, the x4.5 step above is found infeasible by them: the same verdict, and Case 0's
    LP is never built (PGLib's case179_goc ran Case 0 out to the bench's 240 s before)."""
    from mgdispatch.opf import problem as problem_module
    from mgdispatch.opf import solve as solve_module

    monkeypatch.setattr(solve_module, "PRESIZE_MIN_BUSES", 0)
    builds = []
    real = problem_module.Problem.build

    def counted(self, *a, **k):
        builds.append(self.options.dynamics)
        return real(self, *a, **k)

    monkeypatch.setattr(problem_module.Problem, "build", counted)
    def blank(case):  # the standard OPFs size the domains of a blank theta_bar only (tiny2 sets one)
        r = records_of(case)
        r["system"] = {**r["system"], "theta_bar": None}
        return case_from_records(r, name="tiny2, theta_bar blank")

    with pytest.raises(SolveError) as exc:
        solve_opf(blank(stepped(4.5)), solver="highs")
    assert str(exc.value).startswith("infeasible load step: the loads from the event at t = 2.5 s (events!B2)")
    assert builds and True not in builds  # standard OPFs only
    assert solve_opf(blank(stepped(1.4)), solver="highs").report.status == "optimal" and True in builds
