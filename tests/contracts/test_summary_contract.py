"""summary.json is a contract (docs/cli.md, mgdispatch.studies.run): the redesign of the LP pipeline
(issue 25: one problem, one solve loop, one typed Solution) must leave the file as it was.  Each run
of tests/contracts/contract_workbooks.py.RUNS is compared field by field with the file the pipeline before
the redesign wrote (commit a7f7c9c; tests/expected/summary_contract.json, written by
``python tests/contracts/contract_workbooks.py DIR`` on that commit): the same key paths, the same types, the
same strings and flags, numbers to 1e-6 relative (+1e-9 absolute); the cases' nadirs, exact since
issue 27, within the bounds of OUTPUT_DT's comment.  The tolerance: both runs solve
the same LP with the same solver (HiGHS, tiny2's), so the difference is the solver's run-to-run and
machine-to-machine noise, measured at 3e-9 relative on the objective; 1e-6 is far above it and far
below any change of a formulation (a changed row moves the objective by > 1e-4 here).  Timings,
versions, the workbook's path and iteration counts are compared by key only."""
from __future__ import annotations

import json
import math

import pytest

from contract_workbooks import EXPECTED, RUNS, strip, workbook
from mgdispatch.studies.run import run_cases

REL, ABS = 1e-6, 1e-9
#: fields compared more loosely, with why: the largest |RoCoF| is taken over the simulator's stored
#: instants, which are the adaptive integrator's own steps and move with scipy's step-size control
#: (measured: 2.5e-5 relative between two machines with the same code and different scipy builds);
#: a formulation change moves them by far more than 1e-3
LOOSE = {"rocof_max_hz_s": 1e-3}
STORED = json.loads(EXPECTED.read_text())
#: The one change the contract allows (issue 27 item 4): a case's nadir is the exact one on the
#: integrator's dense output (studies.metrics.frequency_metrics), where the stored file has the lowest
#: of the stored samples, spaced OUTPUT_DT (sim.simulate's output_dt).  The true minimum lies within
#: OUTPUT_DT of the lowest sample, so the exact nadir is at most rocof_max * OUTPUT_DT below the stored
#: one (a Lipschitz bound, rocof_max the case's largest |df/dt|, in the same file) and never above it,
#: and its instant within OUTPUT_DT of the stored instant.
OUTPUT_DT = 0.01


def differences(ours, theirs, path="", rel=REL) -> list[str]:
    if isinstance(theirs, dict):
        if not isinstance(ours, dict):
            return [f"{path}: {type(ours).__name__}, expected an object"]
        out = [f"{path}.{k}: missing" for k in theirs if k not in ours]
        out += [f"{path}.{k}: not in the contract" for k in ours if k not in theirs]
        for k in theirs.keys() & ours.keys():
            out += differences(ours[k], theirs[k], f"{path}.{k}", LOOSE.get(k, rel))
        return out
    if isinstance(theirs, list):
        if not isinstance(ours, list) or len(ours) != len(theirs):
            return [f"{path}: {ours!r} != {theirs!r}"]
        return [d for i, (a, b) in enumerate(zip(ours, theirs)) for d in differences(a, b, f"{path}[{i}]", rel)]
    if isinstance(theirs, float) and not isinstance(ours, bool) and isinstance(ours, (int, float)):
        same = (math.isnan(ours) and math.isnan(theirs)) or math.isclose(ours, theirs, rel_tol=rel, abs_tol=ABS)
        return [] if same else [f"{path}: {ours!r} != {theirs!r}"]
    if type(ours) is not type(theirs) or ours != theirs:
        return [f"{path}: {ours!r} ({type(ours).__name__}) != {theirs!r} ({type(theirs).__name__})"]
    return []


def nadir_against_samples(mine: dict, stored: dict, where: str) -> list[str]:
    """``nadir_hz`` and ``nadir_t_s`` of one record (numbers, or per-unit dicts), exact in ``mine``,
    sampled in ``stored``, taken out of both and compared within OUTPUT_DT's bounds."""
    if "nadir_hz" not in stored or "nadir_hz" not in mine:
        return []
    f, t, f_st, t_st = mine.pop("nadir_hz"), mine.pop("nadir_t_s"), stored.pop("nadir_hz"), stored.pop("nadir_t_s")
    rocof = stored["rocof_max_hz_s"]
    if not isinstance(f_st, dict):
        f, t, f_st, t_st, rocof = ({None: v} for v in (f, t, f_st, t_st, rocof))
    out = []
    for g, was in f_st.items():
        if was is None or was != was:  # a failed row: no nadir either way
            if not (f[g] is None or f[g] != f[g]):
                out.append(f"{where} {g}: nadir {f[g]!r} where the file had none")
            continue
        bound = rocof[g] * OUTPUT_DT + ABS
        if not (-ABS <= was - f[g] <= bound) or abs(t[g] - t_st[g]) > OUTPUT_DT + ABS:
            out.append(f"{where} {g}: nadir {f[g]!r} at {t[g]!r} s against the stored {was!r} at {t_st[g]!r} s "
                       f"(at most {bound:.2e} Hz below, {OUTPUT_DT} s apart)")
    return out


def exact_nadir_differences(ours: dict, theirs: dict) -> list[str]:
    """The cases' nadirs of a summary.json (nadir_against_samples), so that every other field is
    compared as before."""
    return [d for k, case in theirs.get("cases", {}).items()
            for d in nadir_against_samples(ours.get("cases", {}).get(k, {}), case, f".cases.{k}")]


@pytest.mark.parametrize("name,book,case", RUNS, ids=[r[0] for r in RUNS])
def test_summary_json_is_the_file_it_was(name, book, case, tmp_path):
    run_cases(workbook(book, tmp_path), cases=case, out=tmp_path / name)
    ours = strip(json.loads((tmp_path / name / "summary.json").read_text()))
    theirs = json.loads(json.dumps(STORED[name]))
    diff = exact_nadir_differences(ours, theirs) + differences(ours, theirs)
    assert not diff, "\n".join(diff[:40])


def test_the_comparison_catches_a_change():
    """The comparison is not vacuous: a changed number, a new key and a changed type are found."""
    base = STORED["all"]
    changed = json.loads(json.dumps(base))
    changed["cases"]["0"]["objective"] *= 1 + 1e-5
    changed["cases"]["0"]["extra"] = 1
    changed["cases"]["0"]["variables"] = float(changed["cases"]["0"]["variables"])
    found = differences(changed, base)
    assert len(found) == 3 and not differences(base, base)


def test_the_exact_nadir_bound_catches_a_nadir_above_the_samples_or_too_far_below():
    """The nadir comparison is not vacuous: a nadir above the stored samples' lowest, one further below
    than the Lipschitz bound allows and an instant moved by more than OUTPUT_DT are each found."""
    base = STORED["all"]
    g = next(iter(base["cases"]["0"]["nadir_hz"]))
    bound = base["cases"]["0"]["rocof_max_hz_s"][g] * OUTPUT_DT
    for field, change in (("nadir_hz", +1e-6), ("nadir_hz", -1.5 * bound), ("nadir_t_s", 2 * OUTPUT_DT)):
        ours = json.loads(json.dumps(base))
        ours["cases"]["0"][field][g] += change
        assert len(exact_nadir_differences(ours, json.loads(json.dumps(base)))) == 1, (field, change)
    assert not exact_nadir_differences(json.loads(json.dumps(base)), json.loads(json.dumps(base)))
