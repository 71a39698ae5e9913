"""The folder of an ``mgdispatch mpc`` run: Parquet datasets written as the run goes, summary.json
and the report at the end (docs/mpc.md, "Results").

    OUT/intervals/part-<n>.parquet     one row per strategy and set-point interval
    OUT/trajectories/part-<n>.parquet  one row per strategy and fast step (frequency, P_m, P_r, loads)
    OUT/summary.json                   the run's contract with its ``mpc`` block (also after Ctrl-C)
    OUT/.mpc-run.json                  the marker, written first: what the run is, and its files
    OUT/.mpc.lock                      the lock one live run holds (mgdispatch._fs.FolderLock)
    OUT/report.html, report.md, figures/

Each part is written whole through a temporary file and a rename, at most every
:data:`FLUSH_S` seconds of wall time, so a run stopped at any instant leaves datasets that read
(``pd.read_parquet(OUT / "intervals")``), short of the intervals since the last part.  A folder is
written into only when it is new, empty, or an earlier run's (its marker or summary.json says so,
and it holds nothing but these entries), and by one run at a time; the earlier run's entries are
removed first.
"""
from __future__ import annotations

import time
from pathlib import Path

import pandas as pd

from ..._fs import FolderLock, atomic_write, unwritable_reason, write_json
from ...errors import OutputError

INTERVALS, TRAJECTORIES = "intervals", "trajectories"
#: The run's marker, written (atomically) before anything else: it makes a killed run's folder, which
#: has no summary.json yet, recognisably a run's.  And the lock one live run holds on its folder.
MARKER, LOCK = ".mpc-run.json", ".mpc.lock"
#: Everything an mpc folder holds: only a folder holding nothing else is written into.
ENTRIES = frozenset({INTERVALS, TRAJECTORIES, "summary.json", "report.html", "report.md", "figures", MARKER, LOCK})
#: Wall seconds between parts (and the row count that forces one sooner).
FLUSH_S, FLUSH_ROWS = 2.0, 200_000
#: Rows of a part folded by :meth:`MpcWriter.compact` (what a reader holds at once).
COMPACT_ROWS = 1_000_000


#: What each of an mpc run's subfolders holds: only these files are ever removed from them.
_OURS = {INTERVALS: "part-*.parquet", TRAJECTORIES: "part-*.parquet", "figures": "mpc_*.png"}


def folder_lock(out: Path) -> FolderLock:
    """The lock of an mpc run folder (not taken yet): one live run per folder, its report
    written under the same hold (mgdispatch.cli)."""
    return FolderLock(out, LOCK, "mpc run")


def _temporary(p: Path, names) -> bool:
    """``p`` is the hidden temporary of one of ``names`` (file names or patterns) that a killed write
    left (mgdispatch._fs.atomic_write: ``.<name>.tmp-<pid>-...``), a plain file."""
    from ..._fs import TMP_TAG

    if not (p.name.startswith(".") and TMP_TAG in p.name and p.is_file() and not p.is_symlink()):
        return False
    final = p.name[1:].split(TMP_TAG, 1)[0]
    return any(Path(final).match(n) for n in names)


def _foreign(out: Path) -> list[str]:
    """What in the folder ``out`` is not an mpc run's entry or file (a run's subfolder holding
    anything but its own files, a symlink, a file where a folder belongs, or the reverse)."""
    foreign = []
    for p in out.iterdir():
        if p.name not in ENTRIES:
            if not _temporary(p, ENTRIES):
                foreign.append(p.name)
        elif p.name in _OURS and (p.is_symlink() or not p.is_dir()):
            foreign.append(p.name)
        elif p.name in _OURS:
            foreign += [f"{p.name}/{q.name}" for q in p.iterdir()
                        if not ((q.match(_OURS[p.name]) or _temporary(q, (_OURS[p.name],))) and q.is_file()
                                and not q.is_symlink())]
        elif p.is_symlink() or not p.is_file():
            foreign.append(p.name)
    return sorted(foreign)


def _a_runs(out: Path) -> bool:
    """The folder is an mpc run's: its marker says so, or (a run from before markers) its
    summary.json has an ``mpc`` block."""
    import json

    for name, key in ((MARKER, "mgdispatch_mpc_run"), ("summary.json", "mpc")):
        try:
            if isinstance(json.loads((out / name).read_text())[key], dict):
                return True
        except (OSError, ValueError, KeyError, TypeError):
            pass
    return False


def prepare(out: Path, lock: FolderLock | None = None, marker: dict | None = None) -> None:
    """Make ``out`` ready for a run: create it, or clear an earlier run's files.  A folder is an earlier
    run's (a finished, stopped or killed one) when its marker or its summary.json says so (_a_runs) and
    it holds nothing but a run's entries, each subfolder only its own files (the hidden temporaries of
    a killed run aside); anything else is the user's and is refused, never deleted: a file, a symlink,
    a folder of other files.  ``lock`` (folder_lock(out)) is taken once the folder is found fit,
    before anything in it changes, and held by the caller (without one, prepare takes its own and
    releases it on return); then the run's marker (``marker``: what the run is) is written, and only
    then is the earlier run's content removed, so a run killed at any instant leaves a folder the next
    one recognises."""
    if lock is None:
        with folder_lock(out) as own:
            return prepare(out, own, marker)
    from ..._fs import remove_stale

    out = Path(out)
    why = unwritable_reason(out)
    if why:
        raise OutputError(f"cannot write the run into {out}: {why}")
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise OutputError(f"{out} exists and is not a folder; choose another --out")
    for held in (False, True):  # checked before the lock (which creates its file), and again under it
        if held:
            lock.acquire()
            for name in ENTRIES:  # the temporaries a killed run left beside its entries
                remove_stale(out / name)
        if not out.exists():
            continue
        foreign = _foreign(out)
        if foreign:
            raise OutputError(f"{out} holds files that are not an mgdispatch mpc run's ({', '.join(foreign[:5])}"
                              f"{' ...' if len(foreign) > 5 else ''}); choose another --out or an empty folder")
        if {p.name for p in out.iterdir()} - {LOCK} and not _a_runs(out):
            raise OutputError(f"{out} is not empty and is not an mgdispatch mpc run's (no {MARKER}, and no "
                              "summary.json of a run); choose another --out or an empty folder")
    write_json(out / MARKER, {"mgdispatch_mpc_run": dict(marker or {}), "files": {
        "entries": sorted(ENTRIES), **{f"{k}/": v for k, v in _OURS.items()}}})
    for p in out.iterdir():
        if p.name in (MARKER, LOCK):
            continue
        for q in (list(p.iterdir()) if p.is_dir() else [p]):
            q.unlink()
        if p.is_dir():
            p.rmdir()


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
        """Fold each dataset's parts into parts of at most :data:`COMPACT_ROWS` rows (a finished run: a
        few files instead of one per 2 s), streamed part by part, so memory stays that of one part.
        A folded part is written before the parts it holds are removed, so a reader in between sees
        some rows twice and keeps one (:func:`read_intervals`, :func:`read_trajectories` drop repeats)."""
        import pyarrow.parquet as pq

        self.flush()
        for folder in (INTERVALS, TRAJECTORIES):
            old = _parts(self.out, folder)
            groups, rows = [[]], 0
            for p in old:
                n = pq.ParquetFile(p).metadata.num_rows
                if groups[-1] and rows + n > COMPACT_ROWS:
                    groups.append([])
                    rows = 0
                groups[-1].append(p)
                rows += n
            for group in groups:
                if len(group) < 2:
                    continue
                self._part += 1

                def fold(tmp, group=group):
                    schema = pq.read_schema(group[0])
                    with pq.ParquetWriter(tmp, schema) as w:
                        for p in group:
                            w.write_table(pq.read_table(p).cast(schema))

                atomic_write(self.out / folder / f"part-{self._part:06d}.parquet", fold, suffix=".parquet")
                for p in group:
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
