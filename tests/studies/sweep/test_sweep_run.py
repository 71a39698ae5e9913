"""mgdispatch sweep: the definition by cell, scenarios and their ids, the engines, resume and failures.

The sweeps here run on tiny2 (a 2-bus case whose three studies take about a second per scenario);
the bundled shipboard study is checked at its 40 % point against a plain `mgdispatch run`.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest
from conftest import ROOT, libreoffice_copy, needs_soffice

from mgdispatch.cli import main
from mgdispatch.data.records import write_study
from mgdispatch.data.study import read_study
from mgdispatch.errors import EXIT_SCENARIOS_FAILED, WorkbookError
from mgdispatch.studies.run import run_cases
from mgdispatch.studies.sweep.definition import define_sweep, draw, parse_values
from mgdispatch.studies.sweep.rows import RUN_COLUMNS, read_rows
from mgdispatch.studies.sweep.run import check_folder, run_sweep
from mgdispatch.errors import OutputError

TINY = ROOT / "data_xlsx" / "tiny2.xlsx"
SHIP_STUDY = ROOT / "data_xlsx" / "shipboard18_sweep.xlsx"
STEP = {"axis": "step", "sheet": "events", "key": "*", "column": "scale_P"}


def study(tmp_path: Path, sweep: list[dict], name: str = "study.xlsx", **settings) -> Path:
    """A study workbook beside a copy of tiny2."""
    shutil.copy(TINY, tmp_path / "tiny2.xlsx")
    return write_study({"study": {"case_workbook": "tiny2.xlsx", **settings}, "sweep": sweep}, tmp_path / name,
                       overwrite=True)


def definition(path: Path):
    book, case = read_study(path)
    return define_sweep(book, case)


def comparable(rows: pd.DataFrame) -> pd.DataFrame:
    """The rows without what differs between two runs of a scenario (timings, the worker)."""
    return rows.drop(columns=list(RUN_COLUMNS)).sort_values(["scenario_id", "study"]).reset_index(drop=True)


# ----------------------------------------------------------------------------- the definition


def test_ranges_include_stop_and_round_to_the_decimal_value():
    v = parse_values("1.1:1.8:0.05")
    assert len(v) == 15 and v[0] == 1.1 and v[-1] == 1.8
    assert v[6] == 1.4  # 1.1 + 6 x 0.05 in floating point is 1.4000000000000001; rounded, it is the cell 1.4
    assert parse_values("0:1:0.3") == [0.0, 0.3, 0.6, 0.9]  # 1.0 is not on the steps: not included
    assert parse_values("1.2, 1.4, 2") == [1.2, 1.4, 2.0]
    assert parse_values("1,2; 1,4; 2") == [1.2, 1.4, 2.0]  # with ";" between the values, "," is a decimal comma
    with pytest.raises(ValueError, match="not a number"):
        parse_values("1.2, 1.4; 2")  # ";" separates: "1.2, 1.4" is one (malformed) value
    with pytest.raises(ValueError, match="start:stop:step"):
        parse_values("1.1:0.05:1.8")  # MATLAB's order: from 1.1 a step of 1.8 never reaches 0.05
    with pytest.raises(ValueError, match="not a number"):
        parse_values("1.1, abc")


def test_distributions_are_seeded_and_truncated():
    d = {"name": "truncnormal", "mean": 1.0, "std": 0.05, "low": 0.95, "high": 1.02, "samples": 500, "seed": 5}
    x = draw(d)
    assert x == draw(d)  # the same seed draws the same samples: a rerun finds the same scenarios
    assert min(x) >= 0.95 and max(x) <= 1.02 and len(x) == 500
    assert draw({**d, "seed": 6}) != x
    u = draw({"name": "uniform", "low": 2.0, "high": 3.0, "samples": 200, "seed": 1, "mean": None, "std": None})
    assert 2.0 <= min(u) and max(u) < 3.0


def test_grid_zip_and_parts_make_the_scenarios(tmp_path):
    path = study(tmp_path, [
        {**STEP, "values": "1.1, 1.2, 1.3"},
        {"axis": "kappa", "sheet": "system", "column": "kappa", "values": "10, 20"},  # grid: 3 x 2
        {"axis": "ls", "combine": "zip", "sheet": "system", "column": "load_scale", "values": "0.9, 1.0"},  # with kappa
        {"axis": "mc", "part": "mc", "sheet": "system", "column": "load_scale", "mode": "scale",
         "distribution": "uniform", "low": 0.9, "high": 1.1, "samples": 4, "seed": 1},
    ])
    d = definition(path)
    main_part = [s.values for s in d.scenarios if s.part == "1"]
    assert len(main_part) == 6 and len([s for s in d.scenarios if s.part == "mc"]) == 4
    assert {(v["step"], v["kappa"], v["ls"]) for v in main_part} == {
        (s, k, ls) for s in (1.1, 1.2, 1.3) for k, ls in ((10.0, 0.9), (20.0, 1.0))}
    assert len({s.id for s in d.scenarios}) == 10
    assert definition(path).scenarios == d.scenarios  # ids are stable


def test_scenario_ids_follow_the_case_not_the_notes(tmp_path):
    from openpyxl import load_workbook

    path = study(tmp_path, [{**STEP, "values": "1.2"}])
    first = definition(path).scenarios[0].id
    wb = load_workbook(tmp_path / "tiny2.xlsx")
    ws = wb["loads"]
    col = [c.value for c in ws[1]].index("notes") + 1
    ws.cell(2, col).value = "edited note"
    wb.save(tmp_path / "tiny2.xlsx")
    assert definition(path).scenarios[0].id == first  # notes do not change a result
    col = [c.value for c in ws[1]].index("P_d") + 1
    ws.cell(2, col).value = float(ws.cell(2, col).value) * 1.01
    wb.save(tmp_path / "tiny2.xlsx")
    assert definition(path).scenarios[0].id != first  # a load does


def test_bad_sweep_rows_are_errors_at_their_cells_before_anything_runs(tmp_path):
    path = study(tmp_path, [
        {**STEP, "values": "1.1:0.05:1.8"},  # row 2: empty range (MATLAB order)
        {"axis": "b", "sheet": "generatrs", "key": "*", "column": "P_g_max", "values": "1"},  # row 3: sheet
        {"axis": "c", "sheet": "generators", "key": "*", "column": "P_gmax", "values": "1"},  # row 4: column
        {"axis": "d", "sheet": "loads", "key": "nope", "column": "P_d", "values": "1"},  # row 5: key
        {"axis": "e", "sheet": "system", "column": "kappa", "distribution": "normal", "mean": 20, "std": 2,
         "samples": 3},  # row 6: no seed
        {"axis": "cost_usd", "sheet": "system", "column": "kappa", "values": "1"},  # row 7: a results column
        {"axis": "g", "sheet": "system", "column": "kappa", "values": "1, 2"},
        {"axis": "h", "combine": "zip", "sheet": "system", "column": "dt_D", "values": "0.05"},  # row 9: 1 vs 2
        {"axis": "i", "sheet": "system", "column": "S", "values": "4.5"},  # row 10: a whole number
    ], studies="0,3")
    with pytest.raises(WorkbookError) as exc:
        definition(path)
    where = {i.where for i in exc.value.errors}
    assert {"sweep!H2", "sweep!D3", "sweep!F4", "sweep!E5", "sweep!O6", "sweep!A7", "study!B3"} <= where, where
    msgs = "\n".join(str(i) for i in exc.value.errors)
    assert "did you mean 'P_g_max'" in msgs and "start:stop:step" in msgs and "whole numbers" in msgs
    assert "sweep!H10" in where
    # the zip check needs the rows above it well-formed: it is reported once those are fixed
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "0"]) == 1
    assert not out.exists()  # nothing ran, nothing was written


def test_zip_length_mismatch_and_case_workbook_outside_the_folder(tmp_path):
    path = study(tmp_path, [{"axis": "g", "sheet": "system", "column": "kappa", "values": "1, 2"},
                            {"axis": "h", "combine": "zip", "sheet": "system", "column": "dt_D", "values": "0.05"}])
    with pytest.raises(WorkbookError, match=r"sweep!C3: axis 'h' zips with 'g' above it, but has 1 values against 2"):
        definition(path)
    bad = write_study({"study": {"case_workbook": "../tiny2.xlsx"}, "sweep": [{**STEP, "values": "1.2"}]},
                      tmp_path / "bad.xlsx")
    with pytest.raises(WorkbookError, match=r"study!B2: case_workbook '../tiny2.xlsx' must be the file name"):
        read_study(bad)


def test_a_case_workbook_may_hold_its_own_sweep(tmp_path):
    from mgdispatch.data.records import records_of
    from mgdispatch.data.validate import read_case

    case = read_case(TINY)
    path = write_study({"sweep": [{**STEP, "values": "1.2, 1.3"}]}, tmp_path / "both.xlsx",
                       with_case=records_of(case))
    again = read_case(path)
    assert not [w for w in again.warnings if "unknown sheet" in w.message]  # the study sheets are known
    d = definition(path)
    assert len(d.scenarios) == 2 and d.book.case_path == str(path)


@needs_soffice
def test_libreoffice_round_trip_reads_the_same_study(tmp_path):
    path = study(tmp_path, [{**STEP, "values": "1.1:1.3:0.1"},
                            {"axis": "mc", "part": "mc", "sheet": "system", "column": "load_scale", "mode": "scale",
                             "distribution": "truncnormal", "mean": 1.0, "std": 0.05, "low": 0.9, "high": 1.1,
                             "samples": 3, "seed": 11}])
    converted = libreoffice_copy(path, tmp_path)
    shutil.copy(TINY, converted.parent / "tiny2.xlsx")
    assert definition(converted).scenarios == definition(path).scenarios


def test_study_template_is_a_study_without_axes(tmp_path):
    assert main(["template", str(tmp_path / "t.xlsx"), "--study"]) == 0
    with pytest.raises(WorkbookError) as exc:
        read_study(tmp_path / "t.xlsx")
    text = str(exc.value)
    assert "sweep: the sweep sheet has no axis rows" in text and "study!B2: case_workbook is blank" in text


def test_a_report_folder_is_not_a_sweep_folder(tmp_path):
    (tmp_path / "rep").mkdir()
    (tmp_path / "rep" / "report.md").write_text("mine")
    with pytest.raises(OutputError, match=r"rep is not a sweep folder \(it holds report.md\)"):
        check_folder(tmp_path / "rep")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "report.html").write_text("my own report")  # a name a sweep writes, but no sweep.json
    with pytest.raises(OutputError, match=r"mine is not a sweep folder \(it holds report.html\)"):
        check_folder(tmp_path / "mine")


def test_a_sweep_folder_with_its_report_is_a_sweep_folder(tmp_path):
    """What a sweep and its report write (rows/, sweep.json, report.html, report.md, figures/) can be run
    into again (the resume of docs/sweep.md); a review found report.md refused once the sweep report
    wrote one."""
    out = tmp_path / "out"
    (out / "rows").mkdir(parents=True)
    (out / "figures").mkdir()
    for name in ("sweep.json", "report.html", "report.md"):
        (out / name).write_text("{}")
    check_folder(out)


# ----------------------------------------------------------------------------- running


def test_failed_and_invalid_scenarios_are_rows_and_the_exit_code_says_so(tmp_path, capsys):
    path = study(tmp_path, [{"axis": "ls", "sheet": "system", "column": "load_scale", "values": "1, 30"},
                            {"axis": "kap", "part": "bad", "sheet": "system", "column": "kappa", "values": "-5"}],
                 studies="0,2")
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "0", "--no-report"]) == EXIT_SCENARIOS_FAILED
    rows, _ = read_rows(out)
    assert len(rows) == 6  # 3 scenarios x 2 studies
    ls30 = rows[rows["ls"] == 30.0]
    assert set(ls30["status"]) == {"failed"} and ls30["message"].str.contains("nfeasib").all()  # 30 x the load
    kap = rows[rows["kap"] == -5.0]
    assert set(kap["status"]) == {"invalid"} and kap["message"].str.contains("system!kappa = -5: -5 is out of bounds: kappa must be >= 0").all()
    ok = rows[rows["ls"] == 1.0]
    assert set(ok["status"]) == {"ok"} and ok["nadir_hz"].notna().all()
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["failed_rows"] == 4 and summary["counts"]["0"] == {"ok": 1, "failed": 1, "invalid": 1}
    text = capsys.readouterr()
    assert "study 0: 1 ok, 1 failed, 1 invalid" in text.out and "4 row(s) failed or invalid" in text.err
    assert len(list((out / "rows").glob("part-*.parquet"))) == 1  # the parts folded into one at the end
    # --retry-failed computes the failed scenario again (only it); its new rows replace the old ones
    again = run_sweep(definition(path), out, workers=0, retry_failed=True)
    assert again.computed == 1 and again.present == 2  # the ok rows (an invalid one is checked again every run)
    rows, _ = read_rows(out)
    assert len(rows) == 6 and not rows.duplicated(["scenario_id", "study"]).any()


def test_half_written_and_unreadable_parts_are_never_counted(tmp_path):
    path = study(tmp_path, [{**STEP, "values": "1.2, 1.3"}], studies="2")
    out = tmp_path / "out"
    first = run_sweep(definition(path), out, workers=0)
    assert first.computed == 2
    (out / "rows" / ".part-00000000000000000001-1-000000.parquet.tmp").write_bytes(b"PAR1 half")  # a crash's
    part = next((out / "rows").glob("part-*.parquet"))
    garbage = out / "rows" / "part-00000000000000000000-1-000000.parquet"
    garbage.write_bytes(part.read_bytes()[:100])  # a truncated part (a disk that lost the rename's data)
    rows, broken = read_rows(out)
    assert broken == [garbage.name] and len(rows) == 2
    part.unlink()  # now only the broken part and the temporary are left: nothing counts
    again = run_sweep(definition(path), out, workers=0)
    assert again.present == 0 and again.computed == 2 and again.broken_parts == [garbage.name]
    assert not garbage.exists() and (out / "rows.bad" / garbage.name).exists()  # moved aside, not deleted
    assert len(pd.read_parquet(out / "rows")) == 2  # the temporary starts with ".": Parquet readers skip it


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """A finished sweep of two scenarios (study 2): its study workbook and its folder (one part)."""
    tmp = tmp_path_factory.mktemp("swept")
    path = study(tmp, [{**STEP, "values": "1.2, 1.3"}], studies="2")
    run_sweep(definition(path), tmp / "out", workers=0)
    return path, tmp / "out"


def _copy(swept, tmp_path: Path) -> Path:
    out = tmp_path / "out"
    shutil.copytree(swept[1], out, symlinks=True)
    return out


def _untagged(part: Path, dst: Path, edit=lambda df: df) -> None:
    """``part``'s rows, edited, written by pandas without the sweep's tag (a part from before the tag, or
    another program's file with the sweep's columns)."""
    edit(pd.read_parquet(part)).to_parquet(dst, index=False)


NAME = "part-00000000000000000001-1-000000.parquet"  # sorts before the sweep's own part


@pytest.mark.parametrize("kind", ["a folder", "truncated", "garbled", "empty", "a link to a file", "a dangling link",
                                  "a foreign Parquet file", "a NaN status", "another name"])
def test_what_is_not_a_part_is_moved_aside_so_read_parquet_works(kind, swept, tmp_path, caplog):
    """Issue 32 items 7-9: a folder named like a part stopped the rerun ([Errno 21] Is a directory), a bad
    or foreign file stayed in rows/ (pandas.read_parquet("OUT/rows") failed from then on), and a foreign
    Parquet file was read as a row (one with a NaN status)."""
    out = _copy(swept, tmp_path)
    part = next((out / "rows").glob("part-*.parquet"))
    victim = tmp_path / "victim.parquet"
    shutil.copy(part, victim)
    before = victim.read_bytes()
    entry = out / "rows" / ("notes.txt" if kind == "another name" else NAME)
    if kind == "a folder":
        entry.mkdir()
        (entry / "x.parquet").write_bytes(part.read_bytes())
    elif kind == "truncated":
        entry.write_bytes(part.read_bytes()[:-100])
    elif kind == "garbled":
        entry.write_bytes(b"PAR1" + os.urandom(500) + b"PAR1")
    elif kind == "empty":
        entry.write_bytes(b"")
    elif kind == "a link to a file":
        entry.symlink_to(victim)  # a readable part of this very sweep, but a link: never followed
    elif kind == "a dangling link":
        entry.symlink_to(tmp_path / "nowhere.parquet")
    elif kind == "a foreign Parquet file":
        pd.DataFrame({"a": [1.0], "status": ["ok"]}).to_parquet(entry)
    elif kind == "a NaN status":
        _untagged(part, entry, lambda df: df.assign(status=[None] * len(df)))
    else:
        entry.write_text("my notes")
    caplog.set_level("WARNING")
    s = run_sweep(definition(swept[0]), out, workers=0)
    assert s.computed == 0 and s.present == 2 and s.broken_parts == [entry.name]
    assert f"{entry} is not one of the sweep's parts" in caplog.text
    assert not os.path.lexists(entry)
    moved = out / "rows.bad" / entry.name
    assert os.path.lexists(moved) and moved.is_symlink() == ("link" in kind)  # the link itself, not its target
    assert victim.read_bytes() == before
    assert entry.name in (out / "rows.bad" / "NOTES.txt").read_text()
    assert len(pd.read_parquet(out / "rows")) == 2 and len(read_rows(out)[0]) == 2
    assert check_folder(out) is None  # rows.bad/ belongs to a sweep folder: the next run is not refused


def test_a_part_from_before_the_tag_is_read_and_a_foreign_one_recomputed(swept, tmp_path):
    out = _copy(swept, tmp_path)
    part = next((out / "rows").glob("part-*.parquet"))
    _untagged(part, out / "rows" / NAME)  # the same rows, as mgdispatch wrote them before the tag
    part.unlink()
    rows, bad = read_rows(out)
    assert bad == [] and len(rows) == 2  # the columns and values are the sweep's: no row is computed again
    _untagged(out / "rows" / NAME, out / "rows" / NAME, lambda df: df.assign(scenario_id="not-an-id"))
    rows, bad = read_rows(out)
    assert bad == [NAME] and len(rows) == 0 and (out / "rows" / NAME).exists()  # read_rows alone moves nothing
    s = run_sweep(definition(swept[0]), out, workers=0)
    assert s.computed == 2 and (out / "rows.bad" / NAME).exists()


@pytest.mark.parametrize("name", ["rows", "rows.bad", ".sweep.lock"])
def test_a_sweep_never_writes_through_a_link(name, swept, tmp_path, capsys):
    out = _copy(swept, tmp_path)
    victim = tmp_path / "victim"
    victim.mkdir() if name != ".sweep.lock" else victim.write_text("my file")
    if (out / name).is_dir():
        shutil.rmtree(out / name)
    elif os.path.lexists(out / name):
        (out / name).unlink()
    (out / name).symlink_to(victim)
    assert main(["sweep", str(swept[0]), "--out", str(out), "--workers", "0", "--no-report", "-q"]) == 1
    assert f"{out / name} is a symbolic link" in capsys.readouterr().err
    assert (victim.read_text() == "my file") if name == ".sweep.lock" else list(victim.iterdir()) == []


def test_check_exits_4_when_scenarios_are_invalid(tmp_path, capsys):
    """Issue 32: --check on a definition whose every scenario is invalid exited 0 (a CI gate let it pass);
    it now exits as the sweep would (4, some rows invalid)."""
    bad = study(tmp_path, [{"axis": "kap", "sheet": "system", "column": "kappa", "values": "-5, -1"}])
    assert main(["sweep", str(bad), "--check"]) == EXIT_SCENARIOS_FAILED
    assert "2 invalid" in capsys.readouterr().out
    good = study(tmp_path, [{"axis": "kap", "sheet": "system", "column": "kappa", "values": "5, 10"}], name="good.xlsx")
    assert main(["sweep", str(good), "--check"]) == 0
    assert not (tmp_path / "reports").exists()


def test_serial_and_local_cluster_give_identical_rows(tmp_path):
    path = study(tmp_path, [{**STEP, "values": "1.1, 1.3, 1.5"},
                            {"axis": "kappa", "sheet": "system", "column": "kappa", "values": "10, 40"}])
    d = definition(path)
    serial = run_sweep(d, tmp_path / "serial", workers=0)
    dask = run_sweep(d, tmp_path / "dask", workers=2)
    assert serial.engine == "serial" and dask.engine == "dask:LocalCluster" and dask.workers == 2
    assert len(serial.rows) == 18 and (serial.rows["status"] == "ok").all()
    pd.testing.assert_frame_equal(comparable(serial.rows), comparable(dask.rows), check_exact=True)
    assert dask.rows["worker"].nunique() == 2  # both workers took scenarios


def test_killing_a_worker_mid_sweep_loses_no_scenario_and_duplicates_none(tmp_path):
    from distributed import Client, LocalCluster

    path = study(tmp_path, [{**STEP, "values": "1.05:1.6:0.05"}], studies="0,1,2")
    d = definition(path)
    out = tmp_path / "out"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        pids = client.run(os.getpid)  # worker address -> process id
        result = {}
        t = threading.Thread(target=lambda: result.update(s=run_sweep(d, out, scheduler=cluster.scheduler_address)))
        t.start()
        deadline = time.time() + 120
        while not list((out / "rows").glob("*.parquet")) and time.time() < deadline:
            time.sleep(0.1)
        processing = client.processing()  # worker address -> keys it runs (or holds queued)
        address = next(a for a in pids if processing.get(a))
        victim, victim_busy = pids[address], bool(processing[address])
        os.kill(victim, signal.SIGKILL)  # mid-sweep: the first rows are in, the rest are running or queued
        t.join(timeout=300)
        assert not t.is_alive()
    s = result["s"]
    rows, broken = read_rows(out)
    assert broken == []
    assert len(rows) == 12 * 3 and not rows.duplicated(["scenario_id", "study"]).any()
    assert set(rows["scenario_id"]) == {sc.id for sc in d.scenarios}
    assert (rows["status"] == "ok").all(), rows.loc[rows["status"] != "ok", "message"].tolist()
    assert s.computed == 12 and s.pending == 0
    assert victim_busy, "the killed worker was running a scenario"


def test_an_interrupted_sweep_resumes_with_only_the_missing_scenarios(tmp_path):
    path = study(tmp_path, [{**STEP, "values": "1.05:1.6:0.05"}], studies="0,2")  # 12 scenarios
    out = tmp_path / "out"
    exe = [sys.executable, "-m", "mgdispatch", "sweep", str(path), "--out", str(out), "--workers", "0", "--no-report"]
    proc = subprocess.Popen(exe, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while (not (out / "rows").is_dir() or len(read_rows(out)[0]) < 4) and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "still missing" in err and "run the same command again" in err
    before, _ = read_rows(out)
    complete = before.groupby("scenario_id").size().eq(2).sum()
    assert 2 <= complete < 12
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["interrupted"] and meta["state"] == "interrupted" and meta["pending_rows"] == 24 - len(before)
    again = run_sweep(definition(path), out, workers=0)
    assert again.present == len(before)
    assert again.computed == 12 - complete  # a scenario with one of its two rows in computes only the other
    rows, _ = read_rows(out)
    assert len(rows) == 24 and not rows.duplicated(["scenario_id", "study"]).any()
    third = run_sweep(definition(path), out, workers=0)
    assert third.computed == 0 and third.present == 24


@pytest.mark.slow
def test_the_example_sweeps_40_percent_point_is_todays_run_exactly(tmp_path):
    d = definition(SHIP_STUDY)
    assert len(d.scenarios) == 35 and d.studies == ["0", "1", "2"]
    d.scenarios = [s for s in d.scenarios if s.values.get("step") == 1.4]  # the paper's step, as in the workbook
    assert len(d.scenarios) == 1
    s = run_sweep(d, tmp_path / "out", workers=0)
    ref = run_cases(ROOT / "data_xlsx" / "shipboard18.xlsx", cases="all")
    for key in ("0", "1", "2"):
        row = s.rows[s.rows["study"] == key].iloc[0]
        case = ref.cases[key]
        assert row["cost_usd"] == case.cost_usd  # bit for bit: the same LP and simulation
        assert row["nadir_hz"] == case.metrics.lowest_nadir_hz
        assert row["rocof_max_hz_s"] == max(case.metrics.rocof_max_hz_s.values())


def test_the_scenario_count_is_checked_before_anything_is_drawn_or_built(tmp_path):
    big = [{"axis": f"a{i}", "sheet": "system", "column": "kappa", "values": "1:100000:1"} for i in range(3)]
    for a, col in zip(big, ("kappa", "loss_penalty", "theta_bar_margin")):
        a["column"] = col
    path = study(tmp_path, big)
    t0 = time.perf_counter()
    with pytest.raises(WorkbookError, match=r"makes 1,000,000,000,000,000 scenarios, more than the limit of 10,000; "
                                            r"if this machine can take it, raise the limit: --limit sweep_scenarios"):
        definition(path)
    assert time.perf_counter() - t0 < 30  # counted, not built (building would not end)
    path = study(tmp_path, [{"axis": "mc", "sheet": "system", "column": "kappa", "distribution": "uniform",
                             "low": 1, "high": 2, "samples": 50, "seed": 1}], max_scenarios=20)
    with pytest.raises(WorkbookError, match=r"study!B5: the sweep makes 50 scenarios, more than the limit of 20"):
        definition(path)
    path = study(tmp_path, [{"axis": "mc", "sheet": "system", "column": "kappa", "distribution": "uniform",
                             "low": 1, "high": 2, "samples": 50, "seed": 1}], max_scenarios=10**6)
    book, case = read_study(path)
    from mgdispatch.limits import Limits

    with pytest.raises(WorkbookError, match="more than the limit of 40"):  # the workbook cannot raise the user's limit
        define_sweep(book, case, limits=Limits(sweep_scenarios=40))


def test_overlapping_targets_missing_headers_and_scaled_whole_numbers(tmp_path):
    path = study(tmp_path, [{**STEP, "values": "1.1"},
                            {"axis": "b", "sheet": "events", "key": "step", "column": "scale_P", "values": "1.3"}])
    with pytest.raises(WorkbookError, match=r"sweep!F3: axis 'b' changes events!step!scale_P, which axis 'step' of "
                                            r"the same part changes too"):
        definition(path)
    from openpyxl import load_workbook

    wb = load_workbook(path)
    wb["sweep"].delete_cols(4)  # no "sheet" header
    wb.save(path)
    with pytest.raises(WorkbookError, match="missing column 'sheet'"):
        definition(path)
    path = study(tmp_path, [{"axis": "s", "sheet": "system", "column": "S", "mode": "scale", "values": "1, 1.3"},
                            {"axis": "p", "part": "big", "sheet": "loads", "key": "*", "column": "P_d",
                             "mode": "scale", "values": "1e12"}])
    d = definition(path)
    msgs = {tuple(s.values.items()): s.invalid for s in d.scenarios}
    assert msgs[(("s", 1.0),)] == ""
    assert "S = 5.2" in msgs[(("s", 1.3),)] and "whole number" in msgs[(("s", 1.3),)]  # S = 4 x 1.3, not rounded
    assert "outside the magnitudes" in msgs[(("p", 1e12),)]


def test_a_renamed_axis_keeps_its_rows_and_the_new_name(tmp_path):
    path = study(tmp_path, [{**STEP, "values": "1.1, 1.2"}], studies="2")
    out = tmp_path / "out"
    run_sweep(definition(path), out, workers=0)
    path = study(tmp_path, [{**STEP, "axis": "load_step", "values": "1.1, 1.2, 1.3"}], studies="2")
    s = run_sweep(definition(path), out, workers=0)
    assert s.computed == 1 and s.present == 2  # the ids hold the values set, not the axis names
    assert "step" not in s.rows.columns and sorted(s.rows["load_step"]) == [1.1, 1.2, 1.3]


def test_one_sweep_per_folder(tmp_path):
    from mgdispatch.studies.sweep.run import _lock

    with _lock(tmp_path / "out"):
        with pytest.raises(OutputError, match=r"another sweep \(.*:\d+\) is writing to"):
            _lock(tmp_path / "out")
    _lock(tmp_path / "out").release()  # released with its descriptor (or with its process, however it ends)


def test_a_lost_scheduler_writes_no_failed_rows(tmp_path):
    from distributed import LocalCluster

    path = study(tmp_path, [{**STEP, "values": "1.05:1.6:0.05"}], studies="0,2")
    d = definition(path)
    out = tmp_path / "out"
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None)
    result = {}

    def run():
        try:
            run_sweep(d, out, scheduler=cluster.scheduler_address)
        except OutputError as exc:
            result["error"] = str(exc)

    t = threading.Thread(target=run)
    t.start()
    deadline = time.time() + 120
    while not ((out / "rows").is_dir() and len(read_rows(out)[0])) and time.time() < deadline:
        time.sleep(0.1)
    cluster.close()  # the cluster goes away mid-sweep
    t.join(timeout=120)
    rows, _ = read_rows(out)
    assert "lost" in result.get("error", "") and "run the same command again" in result["error"]
    assert (rows["status"] == "ok").all() and len(rows) < 24  # what finished is kept; nothing lost is a "failed" row
