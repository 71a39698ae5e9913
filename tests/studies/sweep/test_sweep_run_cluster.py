"""mgdispatch sweep against a Dask cluster of its own processes that loses workers (issue 31).

A scheduler and `dask worker` processes (no nanny: a killed worker stays dead, as a preempted node does)
on loopback, on ports the system picks (``--port 0``, the address read from the scheduler file), and
the sweep itself as the ``mgdispatch sweep`` command, so its exit code and messages are the user's. The
definitions are small (tiny2, a few scenarios) so each test takes seconds.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")

from distributed import Client  # noqa: E402
from test_sweep_run import STEP, definition, study  # noqa: E402

from mgdispatch.studies.sweep.rows import read_rows  # noqa: E402

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class Cluster:
    """A scheduler process and the worker processes a test starts; every one ended at teardown."""

    def __init__(self, tmp: Path):
        self.tmp, self.procs, self.workers = tmp, [], []
        file = tmp / "scheduler.json"
        self._start([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                     "--no-dashboard", "--scheduler-file", str(file)])
        deadline = time.time() + 60
        while time.time() < deadline:
            try:
                self.address = json.loads(file.read_text())["address"]
                break
            except (OSError, ValueError, KeyError):
                time.sleep(0.1)
        else:
            raise AssertionError("the scheduler did not start")
        self.client = Client(self.address, timeout="30s")

    def _start(self, cmd: list[str]) -> subprocess.Popen:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV, cwd=self.tmp)
        self.procs.append(proc)
        return proc

    def add_workers(self, n: int = 1) -> None:
        """``n`` worker processes (one thread, no nanny each), started side by side; returns once the
        scheduler counts them."""
        before = self.client.scheduler_info(n_workers=0)["n_workers"]
        for _ in range(n):
            self.workers.append(self._start([sys.executable, "-m", "distributed.cli.dask_worker", self.address,
                                             "--nthreads", "1", "--no-nanny", "--no-dashboard",
                                             "--local-directory", str(self.tmp / "dask")]))
        self.client.wait_for_workers(before + n, timeout=60)

    def busy_worker(self) -> tuple[subprocess.Popen, int]:
        """The worker process running a scenario now, and how many scenarios it holds."""
        pids = self.client.run(os.getpid)  # worker address -> process id
        by_pid = {p.pid: p for p in self.workers}
        for address, keys in self.client.processing().items():
            scen = [k for k in keys if str(k).startswith("run_scenario")]
            if scen and pids.get(address) in by_pid:
                return by_pid[pids[address]], len(scen)
        raise AssertionError("no worker is running a scenario")

    def close(self) -> None:
        self.client.close()
        for p in reversed(self.procs):
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    try:
        yield c
    finally:
        c.close()


def sweep(path: Path, out: Path, address: str, *extra: str) -> subprocess.Popen:
    exe = [sys.executable, "-m", "mgdispatch", "sweep", str(path), "--out", str(out), "--scheduler", address,
           "--no-report", *extra]
    return subprocess.Popen(exe, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)


def first_rows(out: Path, proc: subprocess.Popen, timeout: float = 120) -> None:
    """Until the sweep has written its first part (a scenario finished, the case is on the workers)."""
    deadline = time.time() + timeout
    while not list((out / "rows").glob("*.parquet")):
        assert proc.poll() is None, proc.communicate()
        assert time.time() < deadline, "no rows written"
        time.sleep(0.05)


def rows_once(out: Path, defn) -> None:
    rows, broken = read_rows(out)
    assert broken == []
    assert not rows.duplicated(["scenario_id", "study"]).any()
    assert set(rows["scenario_id"]) == {sc.id for sc in defn.scenarios}
    assert len(rows) == len(defn.scenarios) * len(defn.studies)
    assert (rows["status"] == "ok").all(), rows.loc[rows["status"] != "ok", "message"].tolist()


def test_a_sweep_goes_on_with_the_worker_left_when_one_is_killed(tmp_path, cluster):
    path = study(tmp_path, [{**STEP, "values": "1.1:1.6:0.1"}], studies="0,2")  # 6 scenarios, about 2 s each
    d = definition(path)
    cluster.add_workers(2)
    out = tmp_path / "out"
    proc = sweep(path, out, cluster.address)
    first_rows(out, proc)
    victim, held = cluster.busy_worker()
    victim.send_signal(signal.SIGKILL)  # mid-sweep: the other worker holds the case too, or recomputes it
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert "Traceback" not in stderr
    rows_once(out, d)
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["computed_scenarios"] == 6 and meta["pending_rows"] == 0
    # the killed worker's scenarios, run again on the other: at least the one it was running, at most the
    # ceil(1.1 x 1 thread) = 2 Dask hands a one-thread worker (distributed.scheduler.worker-saturation) and
    # one finished there whose result had not reached the command yet
    assert held >= 1 and 1 <= meta["rerun_scenarios"] <= 3
    assert f"({meta['rerun_scenarios']} rerun after a lost worker)" in stdout
    assert "Dask: 1 worker(s) now" in stderr


def test_a_sweep_whose_only_worker_is_killed_goes_on_with_a_new_one(tmp_path, cluster):
    path = study(tmp_path, [{**STEP, "values": "1.1:1.4:0.1"}], studies="0,2")  # 4 scenarios
    d = definition(path)
    cluster.add_workers(1)
    out = tmp_path / "out"
    proc = sweep(path, out, cluster.address)
    first_rows(out, proc)
    victim, _ = cluster.busy_worker()
    victim.send_signal(signal.SIGKILL)  # the case lived only there (issue 31: it was scattered, so lost)
    victim.wait()
    time.sleep(1.0)  # no worker for a while: the tasks wait for one
    cluster.add_workers(1)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    rows_once(out, d)
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["rerun_scenarios"] >= 1 and meta["pending_rows"] == 0
    assert "Dask: no worker at" in stderr and "waiting up to 10 min 00 s" in stderr  # the default --worker-wait


def test_a_sweep_left_without_workers_stops_after_worker_wait_with_its_rows_kept(tmp_path, cluster):
    path = study(tmp_path, [{**STEP, "values": "1.1:1.4:0.1"}], studies="0,2")  # 4 scenarios
    d = definition(path)
    cluster.add_workers(1)
    out = tmp_path / "out"
    proc = sweep(path, out, cluster.address, "--worker-wait", "2")
    first_rows(out, proc)
    before = len(read_rows(out)[0])
    cluster.busy_worker()[0].send_signal(signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, stderr  # documented: OutputError, exit 1 (docs/sweep.md)
    assert "Traceback" not in stderr
    assert "has had no worker for 2 s (--worker-wait)" in stderr and "run the same command again" in stderr
    rows, _ = read_rows(out)
    assert before <= len(rows) < len(d.scenarios) * 2 and (rows["status"] == "ok").all()  # finished rows kept
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["pending_rows"] == len(d.scenarios) * 2 - len(rows)


# ----------------------------------------------------------------------------- the watch, without a cluster


class FakeClient:
    """What _Watch asks of a Client: the events it subscribes to, the worker count."""

    def __init__(self, n_workers: int):
        self.n_workers, self.handlers = n_workers, {}

    def subscribe_topic(self, topic, handler):
        self.handlers[topic] = handler

    def scheduler_info(self, n_workers=-1):
        return {"n_workers": self.n_workers}


class LostThenFound:
    """A future whose result was on a lost worker (status "lost"): fetching it times out ``waits``
    times while Dask computes it again, then it is finished with its rows."""

    def __init__(self, waits: int, rows):
        self.status, self.waits, self.rows, self.calls = "lost", waits, rows, 0

    def result(self, timeout=None):
        self.calls += 1
        if self.calls <= self.waits:
            raise TimeoutError
        self.status = "finished"
        return self.rows


def test_a_result_lost_before_it_was_fetched_is_waited_for_not_dropped(monkeypatch):
    from mgdispatch.errors import OutputError
    from mgdispatch.studies.sweep import run as sweep_run
    from mgdispatch.studies.sweep.run import Progress, _Watch

    monkeypatch.setattr(sweep_run, "WATCH_S", 0.0)  # look at the cluster on every wait (no timing here)
    rows = [{"scenario_id": "a"}]
    watch = _Watch(FakeClient(1), {"k": "a"}, Progress(1, enabled=False), wait=60.0, where="tcp://x")
    fut = LostThenFound(3, rows)
    assert watch.result(fut) is rows and fut.calls == 4  # before issue 31 a "lost" future was not a row
    # the remove-worker event names the keys the worker ran or held: those not received yet are rerun
    watch.client.handlers["all"]((0.0, {"action": "remove-worker", "processing-tasks": ["k", "other"],
                                        "lost-computed-tasks": []}))
    assert watch.rerun == {"a"}
    # no worker left: the wait for the result ends after worker_wait with the clear error
    watch = _Watch(FakeClient(0), {"k": "a"}, Progress(1, enabled=False), wait=0.0, where="tcp://x")
    with pytest.raises(OutputError, match=r"the Dask cluster at tcp://x has had no worker for 0 s \(--worker-wait\); "
                                          r"1 scenario\(s\) are not computed"):
        watch.result(LostThenFound(10**9, rows))


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_worker_wait_must_be_a_positive_number_of_seconds(value, tmp_path, capsys):
    from mgdispatch.cli import main

    out = tmp_path / "out"
    assert main(["sweep", "--out", str(out), "--scheduler", "tcp://127.0.0.1:1", f"--worker-wait={value}"]) == 1
    assert "--worker-wait must be a positive number of seconds" in capsys.readouterr().err
    assert not out.exists()  # refused before anything is read or written
