"""Receding-horizon operation (mgdispatch.studies.mpc.loop): the loop against the paper's Case 0, the
forecast models, an interrupted run, flat memory."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from mgdispatch.data.profiles import profile_from_events
from mgdispatch.data.validate import read_case
from mgdispatch.studies.mpc.forecast import Forecast
from mgdispatch.studies.mpc.loop import MpcRun, MpcSettings, solve_stats
from mgdispatch.studies.mpc.output import MpcWriter, prepare, read_intervals, read_trajectories
from mgdispatch.studies.paper.cases import case0

from conftest import DATA, ROOT


class _Rows:
    """A writer that keeps the rows in memory (the loop's only use of it: add, maybe_flush)."""

    def __init__(self):
        self.rows, self.traj = [], []

    def add(self, row, traj):
        self.rows.append(row)
        self.traj.append(traj)

    def maybe_flush(self):
        pass

    def frame(self, strategy=None):
        df = pd.DataFrame(self.rows)
        return df if strategy is None else df[df["strategy"] == strategy].reset_index(drop=True)


def _run(case, forecast="perfect", duration=7.5, window=7.5, baselines=True, **kw):
    truth = profile_from_events(case)
    fc = Forecast(case, truth, forecast, **kw)
    rows = _Rows()
    run = MpcRun(case, truth, MpcSettings(window=window, duration=duration, forecast=fc, baselines=baselines),
                 writer=rows).run()
    return run, rows


@pytest.fixture(scope="module")
def ship():
    return read_case(DATA / "shipboard18.xlsx")


@pytest.fixture(scope="module")
def tiny():
    return read_case(DATA / "tiny2.xlsx")


def test_perfect_forecast_on_the_paper_step_is_case0(ship):
    """Window 7.5 s = the paper's horizon, the paper's step known exactly: the first decision is the
    paper's LP (Case 0's set-points), and the re-solves at 2.5 s and 5 s from the plant's state change
    the last two intervals' set-points only by what the plant did differently from the LP's model.
    Tolerances of the issue: cost within 0.1 %, nadir within 1 mHz of Case 0's simulation."""
    c0 = case0(ship)
    run, rows = _run(ship)
    mpc = run.summary().strategies["mpc"]
    assert mpc.cost_usd == pytest.approx(c0.cost_usd, rel=1e-3)
    assert abs(mpc.nadir_hz - c0.metrics["nadir_hz"].min()) < 1e-3
    # the first interval's set-points are Case 0's (the same LP; its slack's loss mismatch added alike)
    first = rows.traj[0]
    for k, g in enumerate(ship.generators.index):
        assert first[f"P_r[{g}]"].iloc[0] == pytest.approx(c0.setpoints.P_r[0, k] * ship.settings["S_base"], abs=1e-6)
    assert mpc.failed_solves == 0 and run.status == "complete"
    # the baselines ran the same three intervals, and the cost sums the intervals
    df = rows.frame()
    assert sorted(df["strategy"].unique()) == ["mpc", "opf_agc", "opf_primary"]
    assert mpc.cost_usd == pytest.approx(rows.frame("mpc")["cost_usd"].sum(), rel=1e-12)


def test_zero_error_noise_forecast_is_the_perfect_forecast_exactly(tiny):
    a, ra = _run(tiny, "perfect", duration=10.0)
    b, rb = _run(tiny, "noise", duration=10.0, sigma=0.0, bias=0.0, delay=0.0, seed=7)
    cols = [c for c in ra.frame().columns if c not in ("solve_s",)]
    pd.testing.assert_frame_equal(ra.frame()[cols], rb.frame()[cols], check_exact=True)
    for x, y in zip(ra.traj, rb.traj):
        pd.testing.assert_frame_equal(x, y, check_exact=True)


def test_forecast_models(tiny):
    truth = profile_from_events(tiny)
    times = np.arange(150) * 0.05  # the step at 2.5 s is at index 50
    P_true, _ = truth.bus_loads(tiny, times)
    perfect = Forecast(tiny, truth, "perfect").loads(0, 0.0, times)[0]
    assert np.array_equal(perfect, P_true)
    held = Forecast(tiny, truth, "persistence").loads(0, 0.0, times)[0]
    assert np.array_equal(held, np.repeat(P_true[:1], 150, axis=0))  # the load at t0 held
    late = Forecast(tiny, truth, "noise", delay=0.5).loads(0, 0.0, times)[0]
    assert np.array_equal(late[60:], P_true[50:140]) and np.array_equal(late[:10], P_true[:10])  # 0.5 s = 10 steps
    biased = Forecast(tiny, truth, "noise", bias=0.1).loads(0, 0.0, times)[0]
    np.testing.assert_allclose(biased, 1.1 * P_true, rtol=1e-15)
    noisy = Forecast(tiny, truth, "noise", sigma=0.05, seed=3)
    x1, x2 = noisy.loads(4, 10.0, 10.0 + times)[0], noisy.loads(4, 10.0, 10.0 + times)[0]
    assert np.array_equal(x1, x2)  # seeded by (seed, decision): the same draw again
    f = noisy.factors(4, 150, 1)
    assert len(np.unique(f)) == 3  # one draw per set-point interval (50 fast steps each) of the window
    other = Forecast(tiny, truth, "profile", other=truth).loads(0, 0.0, times)[0]
    assert np.array_equal(other, P_true)
    with pytest.raises(ValueError, match="second profile"):
        Forecast(tiny, truth, "profile")


def test_seeded_forecast_error_still_returns_frequency_to_the_band(ship):
    """A 5 % load error per interval and load (seed 2026) under the paper's step: the controller plans
    with the wrong loads every interval, and the measured state corrects each re-solve.  The band is
    the bundled example's +-25 mHz (data_xlsx/shipboard18_mpc.xlsx).  The step takes the frequency out
    of it (interval 1, as with a perfect forecast), and from 5 s on it stays in although the error
    keeps acting: the frequency is off nominal by more than 1 mHz after 7.5 s, where the perfect
    forecast's settles within 0.02 mHz (docs/decisions.md: 17 uHz)."""
    def run(kind, **kw):
        truth = profile_from_events(ship)
        rows = _Rows()
        MpcRun(ship, truth, MpcSettings(7.5, 20.0, Forecast(ship, truth, kind, **kw), f_band_mhz=25.0,
                                        baselines=False), writer=rows).run()
        late = pd.concat(rows.traj).query("t >= 7.5")
        return rows.frame("mpc"), float((late[["f_min_hz", "f_max_hz"]] - 60.0).abs().max().max())

    noisy, off_noisy = run("noise", sigma=0.05, seed=2026)
    perfect, off_perfect = run("perfect")
    assert (noisy["status"] == "ok").all()
    assert noisy["time_outside_band_s"].iloc[1] > 0 and perfect["time_outside_band_s"].iloc[1] > 0
    assert (noisy["time_outside_band_s"].iloc[2:] == 0).all()
    assert off_perfect < 2e-5 and off_noisy > 1e-3


def test_solve_stats():
    s = solve_stats([0.1, 0.2, 0.3, 3.0], budget=2.5)
    assert s.median == pytest.approx(0.25) and s.max == 3.0 and s.over_budget == 1 and s.n == 4
    assert s.p95 == 3.0  # nearest rank: ceil(0.95 * 4) = 4th of 4
    assert solve_stats([], 2.5).n == 0


def test_writer_parts_read_back(tmp_path, tiny):
    out = tmp_path / "run"
    prepare(out)
    w = MpcWriter(out)
    truth = profile_from_events(tiny)
    MpcRun(tiny, truth, MpcSettings(7.5, 5.0, Forecast(tiny, truth)), writer=w).run()
    w.flush()
    iv = read_intervals(out)
    assert len(iv) == 2 * 3 and set(iv["strategy"]) == {"mpc", "opf_agc", "opf_primary"}
    tr = read_trajectories(out, strategy="mpc")
    assert len(tr) == 100 and np.allclose(np.diff(tr["t"]), 0.05)


def test_prepare_refuses_a_folder_of_other_files(tmp_path):
    from mgdispatch.errors import OutputError

    (tmp_path / "mine.txt").write_text("keep me")
    with pytest.raises(OutputError, match="mine.txt"):
        prepare(tmp_path)
    assert (tmp_path / "mine.txt").read_text() == "keep me"


def _cli(*args, **kw):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "mgdispatch", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, **kw)


def test_ctrl_c_leaves_the_results_readable_and_says_where_it_stopped(tmp_path):
    out = tmp_path / "run"
    p = _cli("mpc", str(DATA / "tiny2.xlsx"), "--duration", "3000", "--out", str(out))
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "intervals").glob("part-*.parquet"))) < 2:
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    s = json.loads((out / "summary.json").read_text())["mpc"]
    assert s["status"] == "interrupted" and 0 < s["stopped_at_s"] < 3000
    iv = read_intervals(out)
    assert len(iv) > 0 and iv["t_s"].max() < s["stopped_at_s"]
    assert f"interrupted; results up to t = {s['stopped_at_s']:g} s" in err
    assert "Interrupted at t = " in (out / "report.html").read_text()  # the report of what was done


def _peak_rss_mib(workbook, duration: float, out) -> float:
    code = ("import resource, sys; from mgdispatch.cli import main; "
            f"rc = main(['-q', 'mpc', {str(workbook)!r}, '--duration', '{duration:g}', '--out', "
            f"{str(out)!r}, '--no-report']); "
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024); sys.exit(rc)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=1200,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    return float(r.stdout.strip().splitlines()[-1])


def test_memory_is_flat_over_the_duration(tmp_path):
    """20 minutes of simulated time against 4 (480 intervals against 96): peak resident memory within
    10 % (the intervals are written out as the run goes; only per-interval numbers stay).  tiny2 with
    the controller alone (baselines = no), each run in a fresh process.  What it catches: the short
    run peaks at about 245 MiB (measured), so anything kept per interval from 65 kB on (24.5 MiB over
    the 384 extra intervals).  It ran 30 against 5 minutes (from 41 kB on) until the suite had to fit
    CI's 30 minutes; the long run takes about 100 s here."""
    from mgdispatch.data.records import records_of, write_mpc

    book = write_mpc({"mpc": {"baselines": "no"}}, tmp_path / "tiny2_mpc.xlsx",
                     with_case=records_of(read_case(DATA / "tiny2.xlsx")))
    short = _peak_rss_mib(book, 240.0, tmp_path / "short")
    long = _peak_rss_mib(book, 1200.0, tmp_path / "long")
    assert long <= 1.10 * short, (short, long)


def test_a_run_too_long_or_a_window_too_big_is_refused_before_anything_runs(tiny, tmp_path):
    from mgdispatch.errors import WorkbookError
    from mgdispatch.limits import Limits
    from mgdispatch.studies.mpc.loop import check_run_size

    truth = profile_from_events(tiny)
    with pytest.raises(WorkbookError, match="mpc_intervals"):
        check_run_size(tiny, MpcSettings(7.5, 2.5 * 11, Forecast(tiny, truth)), Limits(mpc_intervals=10))
    with pytest.raises(WorkbookError, match="window's LP"):  # 1e6 s window: 2e7 fast steps
        check_run_size(tiny, MpcSettings(1e6, 7.5, Forecast(tiny, truth)), Limits())
    check_run_size(tiny, MpcSettings(7.5, 2.5 * 10, Forecast(tiny, truth)), Limits(mpc_intervals=10))  # at the limit
    # the window's LP is a Case 0 LP, checked as one (issue 26: at read, Case 0's estimate is only a warning);
    # 75 s window: 1,500 fast steps of tiny2, mgdispatch.data.size's estimate
    from mgdispatch.data.size import estimate

    w = tiny.copy()
    w.settings["T"] = 75.0
    gib = estimate(w).lp_memory_bytes / 1024**3
    assert estimate(w, "standard").lp_memory_bytes / 1024**3 < 0.3 < gib
    with pytest.raises(WorkbookError, match="window's LP .*the Case 0 LP would have about"):
        check_run_size(tiny, MpcSettings(75.0, 75.0, Forecast(tiny, truth)), Limits(lp_memory_gib=0.3))


def test_band_M1_holds_a_measured_P_m_below_P_min_and_is_unused_otherwise(tiny):
    """Eq. (M1): tiny2 with unit 2's P_min raised to its dispatch (2.5 MW = 0.25 pu on S_base 10 MVA)
    and a measured state with P_m of unit 2 at 0.24 pu (0.01 pu below P_min) and the frequency 2e-3 pu
    high: without (M1) the LP has no solution (P_m(t0) is fixed below its bound), with it the LP
    holds exactly that deficit at t0 and nowhere else, and keeps the set-points within range.  From
    the LP's own steady state (M1) is unused: the optimum is the steady LP's (to the solver's 1e-8)."""
    from mgdispatch.errors import SolveError
    from mgdispatch.opf.params import MeasuredState
    from mgdispatch.opf.persistent import Dispatcher

    r0 = Dispatcher(tiny).solve().results
    steady = MeasuredState.from_results(r0, 0.0)
    w = tiny.copy()
    w.generators.at["2", "P_g_min"] = 2.5
    hot = MeasuredState({g: 2e-3 for g in steady.dw}, steady.delta, {**steady.P_m, "2": 0.24})
    with pytest.raises(SolveError, match="Infeasible"):
        Dispatcher(w, measured=hot, electrical_limits=False).solve()
    d = Dispatcher(w, measured=hot, electrical_limits=False, prime_mover_band=True)
    d.solve()
    used = {k: v.value for k, v in d.instance.P_m_under.items() if v.value > 1e-7}
    assert list(used) == [("2", 0)] and used[("2", 0)] == pytest.approx(0.01, abs=1e-7)
    assert min(d.instance.P_r["2", s].value for s in d.instance.TS) >= 0.25 - 1e-8
    same = Dispatcher(tiny, measured=steady, electrical_limits=False, prime_mover_band=True).solve().results
    assert same.summary.objective == pytest.approx(r0.summary.objective, rel=1e-7)


def test_compact_folds_the_parts_and_a_reader_in_between_sees_each_row_once(tmp_path, tiny):
    out = tmp_path / "run"
    prepare(out)
    w = MpcWriter(out)
    truth = profile_from_events(tiny)
    run = MpcRun(tiny, truth, MpcSettings(7.5, 5.0, Forecast(tiny, truth)), writer=w)
    w.maybe_flush = w.flush  # a part per interval
    run.run()
    before_iv, before_tr = read_intervals(out), read_trajectories(out)
    assert len(list((out / "intervals").glob("part-*.parquet"))) == 2
    # a compaction interrupted after writing the folded part: old and new parts side by side
    import shutil
    keep = tmp_path / "old"
    shutil.copytree(out / "intervals", keep)
    w.compact()
    assert len(list((out / "intervals").glob("part-*.parquet"))) == 1
    pd.testing.assert_frame_equal(read_intervals(out), before_iv)
    pd.testing.assert_frame_equal(read_trajectories(out), before_tr)
    for p in keep.iterdir():
        shutil.copy(p, out / "intervals" / p.name)
    pd.testing.assert_frame_equal(read_intervals(out).sort_values(["interval", "strategy"], ignore_index=True),
                                  before_iv.sort_values(["interval", "strategy"], ignore_index=True))


def test_prepare_never_deletes_user_files_of_our_names(tmp_path):
    """A folder holding a report.md and figures/fig1.pdf of the user's (the names of a run's entries) is
    refused and left as it was; an earlier run's folder (summary.json with an mpc block, only its own
    files) is cleared."""
    from mgdispatch.errors import OutputError

    user = tmp_path / "user"
    (user / "figures").mkdir(parents=True)
    (user / "report.md").write_text("my notes")
    (user / "figures" / "fig1.pdf").write_bytes(b"%PDF")
    with pytest.raises(OutputError, match="figures/fig1.pdf"):
        prepare(user)
    (user / "figures" / "fig1.pdf").unlink()
    with pytest.raises(OutputError, match="not an mgdispatch mpc run's"):  # names fine, but no mpc summary.json
        prepare(user)
    assert (user / "report.md").read_text() == "my notes"
    run = tmp_path / "run"
    (run / "intervals").mkdir(parents=True)
    (run / "intervals" / "part-000001.parquet").write_bytes(b"x")
    (run / "summary.json").write_text(json.dumps({"mpc": {"status": "complete"}}))
    (run / "intervals" / ".part-000002.parquet.tmp-99999-abc.parquet").write_bytes(b"half")  # a killed write's
    (run / ".summary.json.tmp-99999-abc.json").write_text("{")
    prepare(run)
    assert sorted(p.name for p in run.iterdir()) == [".mpc-run.json", ".mpc.lock"]  # the marker and the lock alone


def test_a_failed_redispatch_holds_the_set_points_and_the_agc_integrator(tiny, monkeypatch):
    """The baselines' standard OPF failing at the second decision: both baselines hold their set-points
    for that interval (status failed, counted), and the AGC's integrator is not restarted there (it is
    at every successful re-dispatch)."""
    from mgdispatch.errors import SolveError

    truth = profile_from_events(tiny)
    run = MpcRun(tiny, truth, MpcSettings(7.5, 10.0, Forecast(tiny, truth)), writer=_Rows())
    run._start()
    calls, solve = [], run.opf.solve

    def flaky():
        if run.n == 2:
            raise SolveError("no optimum (a test)")
        return solve()

    monkeypatch.setattr(run.opf, "solve", flaky)
    agc = run.strategies["opf_agc"].plant
    advance = agc.advance
    monkeypatch.setattr(agc, "advance", lambda *a, **kw: calls.append(kw["reset_agc"]) or advance(*a, **kw))
    run.run()
    df = run.writer.frame()
    failed = df[df["status"] == "failed"]
    assert sorted(failed["strategy"]) == ["opf_agc", "opf_primary"] and set(failed["interval"]) == {2}
    assert calls == [True, True, False, True]  # interval 2: the held base points keep what z integrated
    assert run.summary().strategies["opf_agc"].failed_solves == 1
    held = [t for t in run.writer.traj if t["strategy"].iloc[0] == "opf_primary"]
    assert held[2]["P_r[2]"].iloc[0] == held[1]["P_r[2]"].iloc[0]


def test_command_line_window_and_duration_are_whole_intervals(tiny):
    """--window and --duration: positive whole multiples of dt_S = 2.5 s (tiny2); a value that rounds
    to no interval at all (1e-12 s) is refused, not run as zero intervals; inf and nan get the same
    message (issue 32: they were an OverflowError traceback and "cannot convert float NaN")."""
    from types import SimpleNamespace

    from mgdispatch.studies.mpc.run import settings_of

    book = SimpleNamespace(settings={"window": 7.5, "duration": None, "forecast": "perfect", "forecast_sigma": 0.0,
                                     "forecast_bias": 0.0, "forecast_delay": 0.0, "forecast_seed": 0,
                                     "f_band": 100.0, "baselines": "yes"},
                           truth=profile_from_events(tiny), forecast_profile=None)
    assert settings_of(book, tiny, 5.0, 10.0).duration == 10.0
    inf, nan = float("inf"), float("nan")
    for window, duration in ((1e-12, 10.0), (7.5, 1e-12), (7.5, 3.0), (-2.5, 10.0), (inf, 10.0), (nan, 10.0),
                             (7.5, inf), (7.5, nan), (-inf, 10.0)):
        with pytest.raises(ValueError, match="multiple of dt_S"):
            settings_of(book, tiny, window, duration)


def test_a_killed_run_is_replaced_and_a_live_one_is_never_written_into(tmp_path, capsys):
    """Issue 32 items 2-3.  A run killed with SIGKILL (no summary.json yet) left a folder the rerun
    refused ("its summary.json is not an mgdispatch mpc run's"); a second run into the folder of a live
    one cleared it and both wrote into it.  Now the live run's lock (mgdispatch._fs.FolderLock, the
    sweep's) refuses the second one at once, leaving the first's files, and the run's marker, written
    before anything else, makes the killed run's folder recognisably its own."""
    from mgdispatch.cli import main

    out = tmp_path / "run"
    p = _cli("mpc", str(DATA / "tiny2.xlsx"), "--duration", "3000", "--no-report", "--out", str(out))
    try:
        deadline = time.time() + 120
        while time.time() < deadline and len(list((out / "intervals").glob("part-*.parquet"))) < 2:
            time.sleep(0.2)
        parts = sorted((out / "intervals").glob("part-*.parquet"))
        assert len(parts) >= 2, p.stderr.read() if p.poll() is not None else "no parts"
        assert main(["mpc", str(DATA / "tiny2.xlsx"), "--duration", "5", "--no-report", "--out", str(out)]) == 1
        assert "another mpc run (" in capsys.readouterr().err
        assert all(q.exists() for q in parts) and p.poll() is None  # the live run's files and the run untouched
    finally:
        p.kill()  # SIGKILL: no handler runs, no summary.json is written
        p.communicate(timeout=60)
    assert not (out / "summary.json").exists() and (out / ".mpc-run.json").is_file()
    assert main(["mpc", str(DATA / "tiny2.xlsx"), "--duration", "5", "--no-report", "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["mpc"]["status"] == "complete"
    assert read_intervals(out)["t_s"].max() < 5  # the new run's rows alone: the killed run's were removed


def test_a_killed_runs_folder_holds_only_a_runs_entries_to_be_replaced(tmp_path):
    """The marker alone does not make a folder deletable: a file of the user's beside it is refused."""
    from mgdispatch.errors import OutputError

    run = tmp_path / "run"
    prepare(run)
    (run / "intervals").mkdir()
    (run / "intervals" / "part-000001.parquet").write_bytes(b"x")  # no summary.json: the run was killed
    prepare(run)
    assert sorted(p.name for p in run.iterdir()) == [".mpc-run.json", ".mpc.lock"]
    (run / "mine.txt").write_text("keep me")
    with pytest.raises(OutputError, match="mine.txt"):
        prepare(run)
    assert (run / "mine.txt").read_text() == "keep me"
