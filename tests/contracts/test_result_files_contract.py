"""The files ``mgdispatch mpc`` and ``mgdispatch sweep`` write are contracts (docs/mpc.md "Results",
docs/sweep.md): the typed results (issue 25 item 2: dataclasses behind summary.json, sweep.json and
the sweep's rows) must leave them as they were.  Each is compared field by field, and key by key in
the file's order, with the file the code before the typed results wrote
(tests/expected/result_files_contract.json, written by ``python tests/contracts/contract_results.py DIR``
on commit 895612d): the same key paths in the same order, the same types, strings and flags,
numbers to 1e-6 relative (+1e-9 absolute).  The tolerance: the same LPs with the same solvers
(Clarabel for mpc's re-solves, HiGHS for tiny2's), so the difference is the solvers' run-to-run
noise (tests/contracts/test_summary_contract.py measured 3e-9 relative on the objective); 1e-6 is far below
any change of a formulation or of an accounting.  Wall times, versions, paths, the case fingerprint
and solve-time statistics are compared by key only (contract_results.VOLATILE).  The key order of
``mgdispatch run``'s summary.json is checked here too (its stored values, sorted, are
tests/contracts/test_summary_contract.py's)."""
from __future__ import annotations

import json

import pytest

from contract_results import EXPECTED, comparable_rows, key_paths, run_mpc, run_sweep, strip_all
from contract_workbooks import RUNS, workbook
from mgdispatch.studies.run import run_cases
from test_summary_contract import differences, nadir_against_samples

STORED = json.loads(EXPECTED.read_text())


def same(ours, theirs) -> list[str]:
    """The field differences and, when there are none, the key order's."""
    found = differences(ours, theirs)
    if not found and key_paths(ours) != key_paths(theirs):
        a, b = key_paths(ours), key_paths(theirs)
        i = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
        found = [f"key order: {a[i:i + 3]} where the file had {b[i:i + 3]}"]
    return found


def test_mpc_summary_json_is_the_file_it_was(tmp_path):
    diff = same(strip_all(run_mpc(tmp_path)), STORED["mpc"])
    assert not diff, "\n".join(diff[:40])


def test_sweep_json_and_rows_are_what_they_were(tmp_path):
    """The rows' nadirs are the exact ones since issue 27 (test_summary_contract.OUTPUT_DT's bounds
    against the stored samples'); every other field as it was."""
    info, rows = run_sweep(tmp_path)
    stored = comparable_rows(STORED["sweep_rows"])
    diff = [d for i, (a, b) in enumerate(zip(rows, stored)) for d in nadir_against_samples(a, b, f"row {i}")]
    diff += same(strip_all(info), STORED["sweep"]) + same(rows, stored)
    assert not diff, "\n".join(diff[:40])


@pytest.mark.parametrize("name,book,case", RUNS, ids=[r[0] for r in RUNS])
def test_run_summary_json_keeps_its_key_order(name, book, case, tmp_path):
    run_cases(workbook(book, tmp_path), cases=case, out=tmp_path / name)
    ours = key_paths(json.loads((tmp_path / name / "summary.json").read_text()))
    assert ours == STORED["run_key_order"][name]


def test_the_key_order_is_checked():
    """Not vacuous: the same fields in another order are found."""
    base = STORED["mpc"]
    swapped = {**{k: base[k] for k in reversed(list(base))}}
    assert same(swapped, base) and not same(base, base)
