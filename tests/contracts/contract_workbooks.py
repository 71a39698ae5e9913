"""The workbooks of the summary.json contract test (tests/contracts/test_summary_contract.py): tiny2 as
bundled, and tiny2 with two contingencies (a load step and the trip of unit "2") so that the
security study's fields are there too.  Also run by hand to write the stored expectation (see
that test's docstring)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from mgdispatch.data.records import records_of
from mgdispatch.data.validate import read_case
from mgdispatch.data.xlsx_write import build_workbook

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "data_xlsx" / "tiny2.xlsx"
EXPECTED = ROOT / "tests" / "expected" / "summary_contract.json"
#: (name, workbook maker, --case) of every run the contract covers
RUNS = (("all", "tiny2", "all"), ("opf", "tiny2", "opf"), ("security", "tiny2_contingencies", "security"))
#: what changes from run to run or machine to machine, not the contract: compared by key, not value
VOLATILE = {"timings_s", "workbook", "mgdispatch", "solver_version", "iterations"}


def tiny2_contingencies(folder: Path) -> Path:
    r = records_of(read_case(TINY))
    base = dict(scale_P=1.0, considered="yes")
    # the security LP on Case 0's grid, as the stored file's pipeline had it (security_lp = fine, the
    # default since issue 27 item 1, is checked against the simulation in tests/opf/test_security.py)
    r["system"]["security_lp"] = "case0"
    r["contingencies"] = [dict(base, contingency="step", kind="load_step", element="*", t=2.5, scale_P=1.2,
                               scale_Q=1.0),
                          dict(base, contingency="trip2", kind="gen_trip", element="2", t=2.5)]
    path = folder / "tiny2_contingencies.xlsx"
    build_workbook(r).save(path)
    return path


def workbook(name: str, folder: Path) -> Path:
    return TINY if name == "tiny2" else tiny2_contingencies(folder)


def strip(value, key=None, volatile=VOLATILE):
    """``value`` with the volatile fields' values replaced by None (their keys kept)."""
    if key in volatile:
        return {k: None for k in value} if isinstance(value, dict) else None
    if isinstance(value, dict):
        return {k: strip(v, k, volatile) for k, v in value.items()}
    if isinstance(value, list):
        return [strip(v, None, volatile) for v in value]
    return value


def write_expected(folder: Path) -> None:  # pragma: no cover (run by hand, never from a test)
    from mgdispatch.studies.run import run_cases

    out = {"_about": "summary.json of `mgdispatch run --case C` on the workbooks of tests/contracts/contract_workbooks.py, "
                     "written by the pipeline before the one-LP-pipeline redesign (commit a7f7c9c, issue 25), "
                     "volatile values (timings, versions, paths) blanked. Never regenerate from a test run."}
    for name, book, case in RUNS:
        run_cases(workbook(book, folder), cases=case, out=folder / name)
        out[name] = strip(json.loads((folder / name / "summary.json").read_text()))
    EXPECTED.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":  # pragma: no cover
    write_expected(Path(sys.argv[1]))
