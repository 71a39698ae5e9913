"""The folder of an ``mgdispatch mpc`` run: Parquet datasets written as the run goes, summary.json
and the report at the end (docs/mpc.md, "Results").

    OUT/intervals/part-<n>.parquet     one row per strategy and set-point interval
    OUT/trajectories/part-<n>.parquet  one row per strategy and fast step (frequency, P_m, P_r, loads)
    OUT/summary.json                   the run's contract with its ``mpc`` block (also after Ctrl-C)
    OUT/report.html, report.md, figures/

Each part is written whole through a temporary file and a rename, at most every
:data:`FLUSH_S` seconds of wall time, so a run stopped at any instant leaves datasets that read
(``pd.read_parquet(OUT / "intervals")``), short of the intervals since the last part.  A folder is
written into only when it is new, empty, or an earlier run's (it holds nothing but these
entries); the earlier run's entries are then removed first.
"""
from __future__ import annotations

import shutil
import time
from pathlib import Path

import pandas as pd

from .._fs import atomic_write, unwritable_reason, write_json
from ..errors import OutputError

INTERVALS, TRAJECTORIES = "intervals", "trajectories"
#: Everything an mpc folder holds: only a folder holding nothing else is written into.
ENTRIES = frozenset({INTERVALS, TRAJECTORIES, "summary.json", "report.html", "report.md", "figures"})
#: Wall seconds between parts (and the row count that forces one sooner).
FLUSH_S, FLUSH_ROWS = 2.0, 200_000


def prepare(out: Path) -> None:
    """Make ``out`` ready for a run: create it, or clear an earlier run's entries; refuse a file, a
    folder holding anything else (it is the user's, not ours), or one that cannot be written."""
    out = Path(out)
    why = unwritable_reason(out)
    if why:
        raise OutputError(f"cannot write the run into {out}: {why}")
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise OutputError(f"{out} exists and is not a folder; choose another --out")
    if out.exists():
        foreign = sorted(p.name for p in out.iterdir() if p.name not in ENTRIES)
        if foreign:
            raise OutputError(f"{out} holds files that are not an mgdispatch mpc run's ({', '.join(foreign[:5])}"
                              f"{' ...' if len(foreign) > 5 else ''}); choose another --out or an empty folder")
        for p in out.iterdir():
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
    out.mkdir(parents=True, exist_ok=True)


class MpcWriter:
    """Collects the intervals' rows and trajectories and writes them as Parquet parts."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self._rows: list[dict] = []
        self._traj: list[pd.DataFrame] = []
        self._n_traj = 0
        self._part = 0
        self._last = time.perf_counter()
        self.parts_written = 0

    def add(self, row: dict, trajectory: pd.DataFrame) -> None:
        self._rows.append(row)
        self._traj.append(trajectory)
        self._n_traj += len(trajectory)

    def maybe_flush(self) -> None:
        if time.perf_counter() - self._last >= FLUSH_S or self._n_traj >= FLUSH_ROWS:
            self.flush()

    def flush(self) -> None:
        """Write what is collected as one part of each dataset (nothing when there is nothing)."""
        self._last = time.perf_counter()
        if not self._rows:
            return
        self._part += 1
        name = f"part-{self._part:06d}.parquet"
        rows, traj = pd.DataFrame(self._rows), pd.concat(self._traj, ignore_index=True)
        # the trajectories first: a part of intervals never names an interval whose trajectory is missing
        for folder, df in ((TRAJECTORIES, traj), (INTERVALS, rows)):
            atomic_write(self.out / folder / name, lambda tmp, df=df: df.to_parquet(tmp, engine="pyarrow", index=False),
                         suffix=".parquet")
        self.parts_written += 1
        self._rows, self._traj, self._n_traj = [], [], 0

    def compact(self) -> None:
        """Fold each dataset's parts into one (a finished run: a few files instead of one per 2 s).  The
        folded part is written before the parts it holds are removed, so a reader in between sees some
        rows twice and keeps one (:func:`read_intervals`, :func:`read_trajectories` drop repeats)."""
        self.flush()
        for folder, read in ((INTERVALS, read_intervals), (TRAJECTORIES, read_trajectories)):
            old = _parts(self.out, folder)
            if len(old) < 2:
                continue
            df = read(self.out)
            self._part += 1
            new = self.out / folder / f"part-{self._part:06d}.parquet"
            atomic_write(new, lambda tmp, df=df: df.to_parquet(tmp, engine="pyarrow", index=False), suffix=".parquet")
            for p in old:
                p.unlink()

    def write_summary(self, summary: dict) -> Path:
        return write_json(self.out / "summary.json", summary)


def _parts(out: Path, folder: str) -> list[Path]:
    d = Path(out) / folder
    return sorted(d.glob("part-*.parquet")) if d.is_dir() else []


def read_intervals(out: Path) -> pd.DataFrame:
    """Every interval's row of a run folder (empty frame when none was written)."""
    parts = _parts(out, INTERVALS)
    if not parts:
        return pd.DataFrame()
    df = pd.concat([pd.read_parquet(p, engine="pyarrow") for p in parts], ignore_index=True)
    return df.drop_duplicates(["strategy", "interval"], keep="last", ignore_index=True)


def read_trajectories(out: Path, strategy: str | None = None, columns: list[str] | None = None,
                      every: int = 1) -> pd.DataFrame:
    """The trajectories of a run folder (one strategy, some columns, every ``every``-th row of each
    part's strategy: a long run's figures need not read every row).  Rows a compaction left twice
    are read once (by strategy and ``t``, when ``columns`` holds it)."""
    frames = []
    for p in _parts(out, TRAJECTORIES):
        df = pd.read_parquet(p, engine="pyarrow", columns=None if columns is None else ["strategy", *columns])
        if strategy is not None:
            df = df[df["strategy"] == strategy]
        if every > 1:
            df = df[df.groupby("strategy", sort=False).cumcount() % every == 0]
        frames.append(df)
    if not frames:
        return pd.DataFrame()
    df = pd.concat(frames, ignore_index=True)
    return df.drop_duplicates(["strategy", "t"], keep="last", ignore_index=True) if "t" in df else df
