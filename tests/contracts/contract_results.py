"""The runs of the result-file contract test (tests/contracts/test_result_files_contract.py): the files that
``mgdispatch mpc`` (summary.json with its ``mpc`` block) and ``mgdispatch sweep`` (sweep.json) write,
and the key order of ``mgdispatch run``'s summary.json (tests/contracts/contract_workbooks.py's runs; that
stored file is sorted, so it cannot say the order).  Run by hand to write the stored expectation:
``python tests/contracts/contract_results.py DIR`` (never from a test)."""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from contract_workbooks import RUNS, VOLATILE as RUN_VOLATILE, strip, workbook
import pandas as pd

from mgdispatch.cli import main
from mgdispatch.data.records import write_study

ROOT = Path(__file__).resolve().parents[2]
MPC_BOOK = ROOT / "data_xlsx" / "shipboard18_mpc.xlsx"
TINY = ROOT / "data_xlsx" / "tiny2.xlsx"
EXPECTED = ROOT / "tests" / "expected" / "result_files_contract.json"
#: ``mgdispatch mpc`` on the bundled example, 10 s simulated (four set-point intervals of 2.5 s)
MPC_ARGS = ("--duration", "10", "--no-report")
#: what changes from run to run or machine to machine in these files, beyond contract_workbooks.VOLATILE:
#: compared by key, not value (wall times, the rate against them, the profile's path, solve-time stats)
VOLATILE = {*RUN_VOLATILE, "wall_s", "real_time_factor", "seconds", "solve_s", "profile", "case_fingerprint"}


def strip_all(value):
    """``value`` with every volatile field's value blanked (its keys kept)."""
    return strip(value, volatile=VOLATILE)


def key_paths(value, path="") -> list[str]:
    """Every key path of ``value``, in the file's order (lists by index; not into a volatile field,
    whose keys, e.g. the stages timed, come in the order they ran)."""
    out = []
    if isinstance(value, dict):
        for k, v in value.items():
            out.append(f"{path}.{k}")
            if k not in VOLATILE:
                out += key_paths(v, f"{path}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out += key_paths(v, f"{path}[{i}]")
    return out


def sweep_study(folder: Path) -> Path:
    """A tiny sweep: tiny2's load step at two values, Cases 0 and 1."""
    shutil.copy(TINY, folder / "tiny2.xlsx")
    return write_study({"study": {"case_workbook": "tiny2.xlsx", "studies": "0, 1"},
                        "sweep": [{"axis": "step", "sheet": "events", "key": "*", "column": "scale_P",
                                   "values": "1.1, 1.2"}]}, folder / "study.xlsx", overwrite=True)


def run_mpc(folder: Path) -> dict:
    out = folder / "mpc"
    code = main(["mpc", str(MPC_BOOK), *MPC_ARGS, "--out", str(out), "-q"])
    assert code == 0, code
    return json.loads((out / "summary.json").read_text())


def comparable_rows(records: list[dict]) -> list[dict]:
    """The rows by axis value and study, ``scenario_id`` blanked: the id hashes the case's fingerprint
    (sweep.scenario_id), which is volatile (every setting the schema adds changes it)."""
    return sorted(({**r, "scenario_id": None} for r in records), key=lambda r: (r["step"], r["study"]))


def run_sweep(folder: Path) -> tuple[dict, list[dict]]:
    """sweep.json, and the rows (by scenario and study, in the dataset's column order, without the
    columns that differ from run to run: sweep_rows.RUN_COLUMNS)."""
    from mgdispatch.studies.sweep.rows import RUN_COLUMNS, read_rows

    out = folder / "sweep"
    code = main(["sweep", str(sweep_study(folder)), "--out", str(out), "--workers", "0", "--no-report", "-q"])
    assert code == 0, code
    rows, _ = read_rows(out)
    rows = rows.drop(columns=list(RUN_COLUMNS))
    records = [{k: (None if v is None or v is pd.NA else v.item() if hasattr(v, "item") else v) for k, v in r.items()}
               for r in rows.to_dict("records")]
    return json.loads((out / "sweep.json").read_text()), comparable_rows(records)


def write_expected(folder: Path) -> None:  # pragma: no cover (run by hand, never from a test)
    from mgdispatch.studies.run import run_cases

    out = {"_about": "summary.json of `mgdispatch mpc` and sweep.json of `mgdispatch sweep` on the runs of "
                     "tests/contracts/contract_results.py, and the key order of `mgdispatch run`'s summary.json on the runs "
                     "of tests/contracts/contract_workbooks.py, written by the code before the typed results (issue 25 item "
                     "2, from commit 895612d), volatile values blanked, keys in the files' order. Never "
                     "regenerate from a test run.",
           "mpc": strip_all(run_mpc(folder)), "run_key_order": {}}
    out["sweep"], out["sweep_rows"] = run_sweep(folder)
    out["sweep"] = strip_all(out["sweep"])
    for name, book, case in RUNS:
        run_cases(workbook(book, folder), cases=case, out=folder / name)
        out["run_key_order"][name] = key_paths(json.loads((folder / name / "summary.json").read_text()))
    EXPECTED.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":  # pragma: no cover
    write_expected(Path(sys.argv[1]))
