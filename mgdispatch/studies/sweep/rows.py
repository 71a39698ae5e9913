"""One scenario's studies as result rows, and the Parquet dataset the rows live in.

:func:`run_scenario` is the unit of work a sweep hands to an engine (in-process or a Dask worker): it
applies the scenario to the case, runs each requested study and returns one row per study.  A study
that fails (an infeasible LP, a simulation that breaks down, any error) is a row with ``status``
``failed`` and the message; it never ends the sweep.

The dataset is a folder of Parquet parts, each holding the rows that finished in a few seconds of a
sweep, written to a temporary file and renamed into place (a crash never leaves a half-written part
under a part's name; a temporary name starts with ``.``, which Parquet readers skip).  Part names
grow with the time they are written; :func:`read_rows` reads every complete part and keeps the last
row of each (scenario, study), so a row computed again (``--retry-failed``) replaces the earlier
one.  Every part is tagged (Parquet key-value metadata :data:`TAG`).  An entry of ``rows/`` that is not
one of the sweep's parts (a folder, a link, a truncated or garbled file, a foreign Parquet file:
:func:`_load` says what a part is) is reported by name and left out; a sweep run moves it to
``rows.bad/`` with a note, so ``pandas.read_parquet("OUT/rows")`` keeps working, and computes its
rows again.  :func:`compact` folds the parts into one at the end of a sweep.
"""
from __future__ import annotations

import itertools
import json
import logging
import math
import os
import re
import socket
import stat
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ... import __version__
from ..._fs import atomic_write, move_aside
from ...data.case import Case
from ...stages import Stages
from .definition import KEY_COLUMNS, METRICS, ROW_COLUMNS, STUDIES, Axis, apply

log = logging.getLogger(__name__)

#: A row's ``status``: computed, failed while computing, refused before computing (a bound, a check).
STATUSES = ("ok", "failed", "invalid")
#: Columns that differ between two runs of the same scenario (timings, where it ran): left out when two
#: runs are compared.
RUN_COLUMNS = ("solve_s", "simulate_s", "total_s", "worker", "mgdispatch")


def _worker() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


@dataclass
class SweepRow:
    """One study of one scenario (a row of the dataset): its key, the scenario's axis values, the
    status (STATUSES) and message, the cost and frequency metrics (NaN where the study has none or
    failed: sweep.METRICS, in that order), whether every scenario of the security study was
    secure (None for the cases), where it ran and which mgdispatch.  ``to_json()`` is the row as the
    dataset's columns read it (:func:`frame`)."""

    scenario_id: str
    study: str
    values: dict[str, float]
    status: str = "ok"
    message: str = ""
    cost_usd: float = math.nan
    nadir_hz: float = math.nan
    nadir_t_s: float = math.nan
    rocof_max_hz_s: float = math.nan
    rocof_windowed_hz_s: float = math.nan
    settling_s: float = math.nan
    df_T_mhz: float = math.nan
    shed_mw: float = math.nan
    storage_cost_usd: float = math.nan
    solve_s: float = math.nan
    simulate_s: float = math.nan
    total_s: float = math.nan
    secure: bool | None = None
    worker: str = field(default_factory=_worker)
    mgdispatch: str = __version__

    def __post_init__(self):
        self.values = {k: float(v) for k, v in self.values.items()}

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def failed(self, exc: BaseException) -> "SweepRow":
        """This row as the failure ``exc`` (its type and message, at most 2000 characters)."""
        self.status = "failed"
        self.message = f"{type(exc).__name__}: {exc}"[:2000]
        return self

    def to_json(self) -> dict[str, Any]:
        return {"scenario_id": self.scenario_id, "study": self.study, **self.values, "status": self.status,
                "message": self.message, **{m: getattr(self, m) for m in METRICS}, "secure": self.secure,
                "worker": self.worker, "mgdispatch": self.mgdispatch}


def empty_row(scenario_id: str, study: str, values: dict[str, float], status: str = "ok",
              message: str = "") -> SweepRow:
    """A row without results yet (or of a scenario refused, ``status`` invalid, or lost, failed)."""
    return SweepRow(scenario_id, study, values, status, message)


def _metrics_of(cr) -> dict[str, float]:
    """A case study's cost and frequency metrics over its generators (the lowest nadir, the largest
    |RoCoF|, the latest settling (NaN when one never settles), the largest |deviation at T|)."""
    m = cr.metrics
    i = m["nadir_hz"].to_numpy().argmin()
    settle = m["settling_s"].to_numpy(dtype=float)
    return {"cost_usd": float(cr.cost_usd), "nadir_hz": float(m["nadir_hz"].iloc[i]),
            "nadir_t_s": float(m["nadir_t_s"].iloc[i]), "rocof_max_hz_s": float(m["rocof_max_hz_s"].max()),
            "settling_s": math.nan if np.isnan(settle).any() else float(settle.max()),
            "df_T_mhz": float(m["df_T_mhz"].abs().max()),
            "storage_cost_usd": cr.storage_cost_usd if cr.storage else math.nan}


def _seconds(timings: dict[str, float], prefixes: tuple[str, ...], stage: str) -> float:
    return float(sum(v for k, v in timings.items() if k.startswith(prefixes) and k.endswith(stage)))


def run_scenario(case: Case, axes: dict[str, Axis], scenario_id: str, values: dict[str, float],
                 studies: list[str]) -> list[SweepRow]:
    """The rows of one scenario: one per study of ``studies`` (module docstring), each solved with
    the case's own solver (system.solver: part of the scenario's id)."""
    from ..paper.cases import case0, case1, case2
    from ...opf.solve import solve_opf

    try:
        work = apply(case, axes, values)
    except ValueError as exc:
        return [empty_row(scenario_id, s, values).failed(exc) for s in studies]
    rows, results = {}, {}
    timings: dict[str, float] = {}
    stages = Stages(timings_s=timings)
    opf, opf_error = None, None
    if any(s in studies for s in ("1", "2", "security")):
        try:
            opf = solve_opf(work, dynamics=False, stages=stages.sub("opf"))
        except Exception as exc:  # noqa: BLE001 - a scenario's failure is its row, not the sweep's end
            opf_error = exc
    for key, run in (("0", case0), ("1", case1), ("2", case2)):
        if key not in studies and not ("security" in studies):
            continue
        row = empty_row(scenario_id, key, values)
        t0 = time.perf_counter()
        try:
            if key != "0" and opf_error is not None:
                raise opf_error
            kw = {} if key == "0" else {"opf": opf}
            results[key] = run(work, stages=stages.sub(f"case{key}"), **kw)
            pre = ("case0_",) if key == "0" else ("opf_",)
            row = replace(row, **_metrics_of(results[key]), solve_s=_seconds(timings, pre, "solve"),
                          simulate_s=_seconds(timings, (f"case{key}_",), "simulate"))
        except Exception as exc:  # noqa: BLE001
            row.failed(exc)
        row.total_s = time.perf_counter() - t0 if row.ok else math.nan
        rows[key] = row
    if "security" in studies:
        rows["security"] = _security_row(work, scenario_id, values, results)
    return [rows[s] for s in studies]


def _security_row(work: Case, scenario_id: str, values: dict[str, float], results: dict) -> SweepRow:
    """The security study: the secured dispatch's base-case cost, and over the base case and every
    contingency (simulated): the lowest nadir, the largest RoCoF over the system's rocof_window
    (``rocof_windowed_hz_s``: the study's own measure, not the instantaneous ``rocof_max_hz_s`` of the
    cases), the largest load shed, all secure."""
    from ..security.study import run_security_study

    row = empty_row(scenario_id, "security", values)
    t0 = time.perf_counter()
    try:
        missing = [k for k in ("0", "1", "2") if k not in results]
        if missing:
            raise RuntimeError(f"the security study needs Cases 0, 1 and 2, and Case(s) {', '.join(missing)} failed")
        study = run_security_study(work, cases=results)
        out = study.outcomes["secure"]
        worst = min(out, key=lambda o: o.nadir_hz)
        rocofs = [o.rocof_hz_s for o in out if o.rocof_hz_s is not None]
        row = replace(row, cost_usd=float(out[0].cost_usd), nadir_hz=float(worst.nadir_hz),
                      nadir_t_s=float(worst.nadir_t_s), rocof_windowed_hz_s=float(max(rocofs)) if rocofs else math.nan,
                      shed_mw=float(max(o.shed_mw for o in out)), secure=bool(all(o.secure for o in out)),
                      solve_s=_seconds(study.timings_s, ("",), "solve"),
                      simulate_s=float(study.timings_s.get("simulate", math.nan)))
        row.total_s = time.perf_counter() - t0
    except Exception as exc:  # noqa: BLE001
        row.failed(exc)
    return row


# ----------------------------------------------------------------------------- the dataset


ROWS_DIR = "rows"
#: Where the entries of rows/ that are not the sweep's parts are moved (beside rows/, so that
#: ``pandas.read_parquet("OUT/rows")`` reads the sweep's parts alone), each with a line in its NOTES.txt.
BAD_DIR = "rows.bad"
#: The Parquet key-value metadata every part carries: the dataset's format (a part without it, from
#: before the tag, is the sweep's when its columns and values are).
TAG, FORMAT = b"mgdispatch.sweep_rows", 1
_PART = re.compile(r"part-[0-9]{20}-[0-9]+-[0-9]{6}\.parquet")
_SCENARIO_ID = re.compile(r"[0-9a-f]{16}")


def frame(rows: list[SweepRow], axes: list[str]) -> pd.DataFrame:
    """Rows as a DataFrame with the dataset's columns and types (the same in every part)."""
    cols = [*KEY_COLUMNS, *axes, *ROW_COLUMNS]
    records = [r.to_json() for r in rows]
    df = pd.DataFrame([{c: r.get(c, math.nan if c in axes else None) for c in cols} for r in records], columns=cols)
    for c in ("scenario_id", "study", "status", "message", "worker", "mgdispatch"):
        df[c] = df[c].astype(str)
    for c in (*axes, *METRICS):
        df[c] = pd.to_numeric(df[c], errors="coerce").astype("float64")
    df["secure"] = df["secure"].astype("boolean")
    return df


_sequence = itertools.count()


def _part_name() -> str:
    """``part-<ns since the epoch>-<pid>-<n>.parquet``: later parts sort after earlier ones."""
    return f"part-{time.time_ns():020d}-{os.getpid()}-{next(_sequence):06d}.parquet"


def _write(out: Path, df: pd.DataFrame) -> Path:
    """``df`` as a new part, tagged (TAG), atomically."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    tag = json.dumps({"format": FORMAT, "mgdispatch": __version__}).encode()
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), TAG: tag})
    return atomic_write(out / ROWS_DIR / _part_name(), lambda tmp: pq.write_table(table, tmp), suffix=".parquet")


def write_part(out: Path, rows: list[SweepRow], axes: list[str]) -> Path:
    """Rows as one new Parquet part of the dataset, atomically."""
    return _write(out, frame(rows, axes))


class NotAPart(Exception):
    """An entry of rows/ that is not one of the sweep's parts; the message says why."""


def _load(p: Path) -> pd.DataFrame:
    """The rows of part ``p``, or NotAPart: a name a sweep does not write, a symbolic link (never
    followed), a folder, a file Parquet cannot read (truncated, garbled, empty), or a Parquet file
    without the sweep's tag (or another format's), columns (KEY_COLUMNS, ROW_COLUMNS, as text where
    they are text) or values (a scenario id of 16 hex digits, a study of STUDIES, a status of STATUSES)."""
    if not _PART.fullmatch(p.name):
        raise NotAPart("not named like a part (part-<time>-<pid>-<n>.parquet)")
    mode = p.lstat().st_mode
    if not stat.S_ISREG(mode):
        raise NotAPart("a symbolic link (never followed)" if stat.S_ISLNK(mode) else
                       "a folder" if stat.S_ISDIR(mode) else "not a regular file")
    try:
        schema = pq.read_schema(p)  # the footer alone: a foreign file's data is never read
    except Exception as exc:  # noqa: BLE001 - whatever the reader says, the part is unusable
        raise NotAPart(f"cannot be read ({exc})") from None
    tag = (schema.metadata or {}).get(TAG)
    if tag is not None:
        try:
            fmt = json.loads(tag).get("format")
        except (ValueError, AttributeError):
            fmt = None
        if fmt != FORMAT:
            raise NotAPart(f"a format this mgdispatch does not read ({TAG.decode()} = {tag[:80]!r})")
    missing = [c for c in (*KEY_COLUMNS, *ROW_COLUMNS) if c not in schema.names]
    if missing:
        raise NotAPart(f"no column {', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}")
    text = [c for c in ("scenario_id", "study", "status")
            if not (pa.types.is_string(schema.field(c).type) or pa.types.is_large_string(schema.field(c).type))]
    if text:
        raise NotAPart(f"column {text[0]} is not text")
    try:
        df = pq.read_table(p).to_pandas()
    except Exception as exc:  # noqa: BLE001
        raise NotAPart(f"cannot be read ({exc})") from None
    for col, ok in (("scenario_id", lambda v: isinstance(v, str) and _SCENARIO_ID.fullmatch(v) is not None),
                    ("study", lambda v: v in STUDIES), ("status", lambda v: v in STATUSES)):
        bad = df[col][~df[col].map(ok)]
        if len(bad):
            raise NotAPart(f"{col} {bad.iloc[0]!r} in its row {bad.index[0] + 1} is not a sweep's")
    return df


def _read(out: Path, set_aside: bool = False) -> tuple[list[pd.DataFrame], list[Path], list[str]]:
    """The frames of the sweep's parts, the parts, and the other entries of rows/ (their names), each
    named in a warning and, with ``set_aside``, moved to BAD_DIR.  Hidden entries (``.`` or ``_``
    first: temporaries, which Parquet readers skip too) are left alone."""
    folder = out / ROWS_DIR
    frames, read, bad = [], [], []
    entries = sorted(e for e in folder.iterdir() if not e.name.startswith((".", "_"))) if folder.is_dir() else []
    for p in entries:
        try:
            df = _load(p)
        except NotAPart as exc:
            bad.append(p.name)
            if set_aside:
                log.warning("sweep: %s is not one of the sweep's parts (%s); moved to %s, and any rows it was meant "
                            "to hold are computed again", p, exc, move_aside(p, out / BAD_DIR, str(exc)))
            else:
                log.warning("sweep: %s is not one of the sweep's parts (%s); left out", p, exc)
            continue
        frames.append(df)
        read.append(p)
    return frames, read, bad


def _latest(frames: list[pd.DataFrame]) -> pd.DataFrame:
    if not frames:
        return pd.DataFrame(columns=["scenario_id", "study", "status"])
    rows = pd.concat(frames, ignore_index=True)
    return rows.drop_duplicates(["scenario_id", "study"], keep="last").reset_index(drop=True)


def read_rows(out: Path, set_aside: bool = False) -> tuple[pd.DataFrame, list[str]]:
    """The dataset's rows, the last of each (scenario, study) (a DataFrame, possibly empty), and the
    entries of rows/ that are not the sweep's parts (their names: left out, each named in a warning).
    With ``set_aside`` (a sweep holding the folder's lock), those are moved to ``OUT/rows.bad/``."""
    frames, _, bad = _read(out, set_aside)
    return _latest(frames), bad


def compact(out: Path) -> Path | None:
    """Fold every part into one (written first, atomically; the parts it replaces are then deleted,
    any other entry of rows/ is left where it is).  Rows of scenarios outside the current definition
    are kept.  Returns the new part, or None with fewer than two parts."""
    frames, read, _ = _read(out)
    if len(read) < 2:
        return None
    new = _write(out, _latest(frames))
    for p in read:
        p.unlink(missing_ok=True)
    return new
