"""MATPOWER case files (``.m``, case format version 2) as mgdispatch workbooks: ``mgdispatch import``.

:func:`read_matpower` turns a case file into the records of a workbook (the plain ``{"system":
{...}, sheet: [rows]}`` of :mod:`mgdispatch.data.records`) and the notes of the import (what was
dropped or changed, and why); :func:`records_from_matpower` returns the records alone;
:func:`import_matpower` writes the workbook through the same reader and checks every workbook
goes through (``case_from_records``, ``write_case``).

What is imported from which MATPOWER column, which values are assumed by which rule (the machine
dynamics MATPOWER does not hold) and what is refused is in docs/matpower_import.md; every value
of the workbook gets a provenance row, ``imported: <file> <table>.<COLUMN>`` or ``assumed: <rule>``
(only the file's base name, never a folder).

A case file is untrusted input, like a workbook (docs/untrusted_workbooks.md):

* it is read once, only if it is a regular file within ``Limits.workbook_mib`` (checked with
  ``stat`` before it is opened, so a FIFO cannot block, and again on the open file);
* it must be a *plain* case file: ``function mpc = name``, then assignments of literal numbers,
  strings and matrices of numbers to ``mpc.<field>``, each once.  Anything else (the unit
  conversions some distribution cases run after their tables, an expression such as ``50/3``,
  commas, several rows on one line, block comments) is refused at its line, because a parser that
  runs no code would read such a file differently from MATLAB, silently;
* the checked text is parsed by ``matpowercaseframes.CaseFrames`` (a maintained parser) from a
  private temporary copy, with ``load_case_engine=None``: its own regular-expression reader, never
  Octave or MATLAB, so nothing in the file is run;
* every number used must be finite; a NaN or an infinity is refused naming its table, row and
  column.
"""
from __future__ import annotations

import math
import os
import re
import stat
import tempfile
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import MgdispatchError, listed
from ..limits import Limits, how_to_raise

MIB = 1024 * 1024

#: Provenance prefixes: a value read from the case file, and one filled by a documented rule.
IMPORTED, ASSUMED = "imported", "assumed"

#: Dynamics MATPOWER does not hold, per unit on the machine's own rating (docs/matpower_import.md):
#: the isolated power station of Saadat, Power System Analysis (McGraw-Hill, 1999), Ch. 12 (load
#: frequency control): inertia constant H = 5 s, speed droop R = 5 %, load damping D = 0.8 (a 1 %
#: frequency change changes the load by 0.8 %), governor 0.2 s and turbine 0.5 s time constants.
H_S = 5.0
DROOP = 0.05
D_PU = 0.8
T_GOVERNOR_S, T_TURBINE_S = 0.2, 0.5
TAU_S = T_GOVERNOR_S + T_TURBINE_S  # one lag with the same mean delay as the two in series
#: Transient reactance x'_d on the machine base: typical average values of Grainger & Stevenson,
#: Power System Analysis (McGraw-Hill, 1994), Table A.1 (from Kimbark): turbo-generator 0.23 pu,
#: synchronous condenser 0.40 pu.
XD_PRIME_GENERATOR, XD_PRIME_CONDENSER = 0.23, 0.40
#: A synchronous condenser (PMAX = PMIN = 0) keeps its reactive range and inertia, no active range
#: (P_g_max = 0) and no prime mover, so no governor (inv_R = 0): the schema's unit without active
#: range (docs/model.md), no placeholder that would leave the LP ill-conditioned (issue 26).
CONDENSER_P_MAX_MW = 0.0
CONDENSER_INV_R = 0.0
#: f_nom when not given: MATPOWER files hold no frequency; its IEEE test cases are North American.
F_NOM_DEFAULT = 60.0
#: V_base when no bus has a BASE_KV (as case14): a placeholder; mgdispatch computes nothing from it.
V_BASE_PLACEHOLDER_KV = 1.0

DEFAULT_REFERENCE_SOURCE = "published AC OPF optimum"

#: MATPOWER's column names (matpowercaseframes.constants.COLUMNS) that are read, per table; a
#: table with fewer columns is refused.
BUS_COLS = ("BUS_I", "BUS_TYPE", "PD", "QD", "GS", "BS", "BUS_AREA", "VM", "VA", "BASE_KV", "ZONE", "VMAX", "VMIN")
GEN_COLS = ("GEN_BUS", "PG", "QG", "QMAX", "QMIN", "VG", "MBASE", "GEN_STATUS", "PMAX", "PMIN")
GEN_OPTIONAL = ("PC1", "PC2", "QC1MIN", "QC1MAX", "QC2MIN", "QC2MAX", "RAMP_AGC", "RAMP_10", "RAMP_30", "RAMP_Q")
BRANCH_COLS = ("F_BUS", "T_BUS", "BR_R", "BR_X", "BR_B", "RATE_A", "RATE_B", "RATE_C", "TAP", "SHIFT", "BR_STATUS")
BRANCH_OPTIONAL = ("ANGMIN", "ANGMAX")
GENCOST_COLS = ("MODEL", "STARTUP", "SHUTDOWN", "NCOST")

#: mpc fields the importer reads; any other field of the file is named in a note and ignored.
READ_FIELDS = ("version", "baseMVA", "bus", "gen", "branch", "gencost", "dcline")

_NAME = re.compile(r"function\s+mpc\s*=\s*[A-Za-z]\w*")
_ASSIGN = re.compile(r"mpc\.([A-Za-z]\w*)\s*=\s*(.*)")
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:Inf|inf|NaN|nan)")
_SCALAR = re.compile(rf"(?:{_NUMBER.pattern}|'[^']*'|\"[^\"]*\")\s*;?")


class MatpowerError(MgdispatchError):
    """A MATPOWER case file that cannot be imported (bad input, exit code 1); the message names
    the file and, where there is one, the table, row and column or the line."""


@dataclass
class MatpowerImport:
    """What :func:`read_matpower` found: the workbook's records and the notes of the import."""

    source: str  # the file's base name (the only part of its path that goes into the workbook)
    records: dict[str, Any]
    notes: list[str] = field(default_factory=list)

    def counts(self) -> dict[str, int]:
        return {s: len(self.records.get(s, [])) for s in ("buses", "lines", "loads", "generators")}


# ----------------------------------------------------------------------------- the file


def _fail(name: str, message: str) -> MatpowerError:
    return MatpowerError(f"{name}: {message}")


def read_case_text(path: str | os.PathLike, limits: Limits | None = None) -> str:
    """The text of a case file: a regular file within ``limits.workbook_mib`` (checked before it is
    opened, and on the open file), not binary; UTF-8, else Latin-1 (comments may hold names)."""
    limits = limits or Limits.current()
    p = Path(path)
    cap = int(limits.workbook_mib * MIB)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise MatpowerError(f"file not found: {p}") from None
    except OSError as exc:
        raise MatpowerError(f"cannot read {p}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise MatpowerError(f"{p} is a folder, not a MATPOWER case file")
    if not stat.S_ISREG(st.st_mode):  # /dev/zero, a FIFO (would block), a socket: never opened
        raise MatpowerError(f"{p} is not a regular file (a device, pipe or socket); give a MATPOWER .m case file")
    _check_size(p, st.st_size, cap)
    try:  # O_NONBLOCK: should the path have been swapped for a FIFO meanwhile, open does not block
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except OSError as exc:
        raise MatpowerError(f"cannot read {p}: {exc.strerror or exc}") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise MatpowerError(f"{p} is not a regular file (a device, pipe or socket); give a MATPOWER .m case file")
        chunks, size = [], 0
        while size <= cap:
            chunk = os.read(fd, min(1 << 20, cap + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise MatpowerError(f"cannot read {p}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    _check_size(p, len(data), cap)  # it may have grown since the stat
    if b"\x00" in data:
        raise _fail(p.name, "not a text file (a MATPOWER case is a MATLAB .m text file; is it a .mat or a workbook?)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def _check_size(p: Path, size: int, cap: int) -> None:
    if size > cap:
        raise MatpowerError(f"{p}: the file is {size / MIB:.1f} MiB, larger than the limit of {cap / MIB:.1f} MiB "
                            f"for an input file ({how_to_raise('workbook_mib')})")


#: The column (0-based) that takes a row of each table out of the import, and the rows that stay.
_IN_SERVICE = {"bus": (1, lambda v: v != 4), "gen": (7, lambda v: v > 0), "branch": (10, lambda v: v > 0)}


def table_rows(text: str) -> dict[str, int]:
    """The rows of ``mpc.bus``, ``mpc.gen`` and ``mpc.branch`` the import would keep (isolated buses,
    out-of-service generators and branches left out), counted from the text in one cheap pass before
    anything is parsed: at most what the workbook gets (a row whose status is no number counts; the
    elements at isolated buses do).  The table the parser reads is the first ``mpc.<field> = [``."""
    out = {}
    for table, (col, keep) in _IN_SERVICE.items():
        m = re.search(rf"mpc\.{table}\s*=\s*\[", text)
        if m is None:
            out[table] = 0
            continue
        end = text.find("]", m.end())
        n = 0
        for line in text[m.end(): len(text) if end < 0 else end].split("\n"):
            for row in line.split("%", 1)[0].split(";"):
                tokens = row.split()
                if not tokens:
                    continue
                try:
                    n += bool(keep(float(tokens[col])))
                except (IndexError, ValueError):
                    n += 1  # refused later, at its line; counted meanwhile
        out[table] = n
    return out


def check_import_size(text: str, name: str, limits: Limits) -> None:
    """Refuse a case file whose workbook would be refused for its size (the Case 0 LP, the simulations:
    :func:`mgdispatch.data.size.check_sizes`, the check every workbook goes through) from its table
    sizes and the settings the import gives (the schema's defaults), before anything is parsed or built:
    a 200,000-bus file is refused in a second instead of after minutes and gigabytes."""
    from .schema import SHEETS
    from .size import Counts, check_sizes

    rows = table_rows(text)
    settings = {c.name: c.default for c in SHEETS["system"].columns}
    counts = Counts(buses=rows["bus"], lines=rows["branch"], generators=rows["gen"])
    bad = [i for i in check_sizes(settings, counts, limits=limits) if i.severity == "error"]
    if bad:
        raise _fail(name, f"{rows['bus']} buses, {rows['branch']} branches and {rows['gen']} generators in service: "
                          f"the imported case would be refused: {bad[0].message}")


def check_plain_case(text: str, name: str) -> list[str]:
    """Refuse (at its line) anything in a case file that a parser running no code would read
    differently from MATLAB; return the ``mpc`` fields assigned, in file order.

    Allowed: comments, ``function mpc = <name>`` first, then ``mpc.<field> = <number or 'text'>;``,
    ``mpc.<field> = [ rows of numbers ];`` and ``mpc.<field> = { ... };`` (names), each field once,
    and a closing ``end``.  This is a guard, not a parser: the values are read by matpowercaseframes."""
    fields: dict[str, int] = {}
    state, field_name, started = None, "", False

    def refuse(no: int, why: str) -> MatpowerError:
        return _fail(name, f"line {no}: {why}")

    def check_row(body: str, no: int) -> None:
        body = body.strip()
        if "," in body:
            raise refuse(no, f"commas in mpc.{field_name}: the parser would read '1,5' as 1.5 where MATLAB reads two "
                             "numbers; separate the numbers with spaces")
        if body.endswith(";"):
            body = body[:-1]
        if ";" in body:
            raise refuse(no, f"several rows of mpc.{field_name} on one line: the parser would join them into one row; "
                             "put each row on a line of its own")
        for token in body.split():
            if not _NUMBER.fullmatch(token):
                raise refuse(no, f"mpc.{field_name}: {token[:40]!r} is not a number (the importer runs no MATLAB "
                                 "code, so it evaluates no expression or variable)")

    lines = text.splitlines()
    for no, raw in enumerate(lines, 1):
        if raw.strip() in ("%{", "%}", "#{", "#}"):
            raise refuse(no, "block comments (%{ ... %}) are not supported: the parser would read what they hide")
        code = raw.split("%", 1)[0].strip()
        if not code:
            continue
        if state == "matrix":
            closed = "]" in code
            body, _, tail = code.partition("]")
            check_row(body, no)
            if closed:
                if tail.strip() not in (";", ";;"):
                    raise refuse(no, f"mpc.{field_name} must end with '];' (the parser reads up to the next '];')")
                state = None
            continue
        if state == "cell":
            if "}" in code:
                if not code.rstrip().endswith("};"):
                    raise refuse(no, f"mpc.{field_name} must end with '}};'")
                state = None
            continue
        if not started:
            if not _NAME.fullmatch(code.rstrip(";")):
                raise refuse(no, "not a MATPOWER case file: it must start with 'function mpc = <name>' "
                                 "(MATPOWER case format version 2)")
            started = True
            continue
        if code in ("end", "end;", "endfunction", "return", "return;"):
            continue
        m = _ASSIGN.fullmatch(code)
        if not m:
            raise refuse(no, f"the file runs MATLAB code ({code[:60]!r}) and the importer runs none, so the tables "
                             "would be read without its effect (e.g. impedances in ohms read as per-unit); save "
                             "the case as a plain file first: savecase('plain.m', loadcase('THIS.m')) in MATPOWER")
        field_name, rhs = m.groups()
        if field_name in fields:
            raise refuse(no, f"mpc.{field_name} is assigned twice (first on line {fields[field_name]}): MATLAB keeps the "
                             "last, the parser reads the first")
        fields[field_name] = no
        if rhs.startswith("["):
            rest = rhs[1:]
            if "]" in rest:
                body, _, tail = rest.partition("]")
                check_row(body, no)
                if tail.strip() not in (";", ";;"):
                    raise refuse(no, f"mpc.{field_name} must end with '];'")
            else:
                check_row(rest, no)
                state = "matrix"
        elif rhs.startswith("{"):
            if "}" in rhs:
                if not rhs.rstrip().endswith("};"):
                    raise refuse(no, f"mpc.{field_name} must end with '}};'")
            else:
                state = "cell"
        elif not _SCALAR.fullmatch(rhs):
            raise refuse(no, f"mpc.{field_name} = {rhs.rstrip(';').strip()[:40]!r} is not a literal number or text (the importer "
                             "evaluates no expression)")
    if state is not None:
        raise _fail(name, f"mpc.{field_name} (line {fields[field_name]}) is never closed")
    if not started:
        raise _fail(name, "not a MATPOWER case file: no 'function mpc = <name>' line (MATPOWER case format version 2)")
    # the parser finds a table by its first "mpc.<field> =" anywhere, comments included (one pass: linear)
    seen = Counter(m.group(1) for m in re.finditer(r"mpc\.([A-Za-z]\w*)\s*=", text))
    for f in fields:
        n = seen[f]
        if n != 1:
            raise _fail(name, f"'mpc.{f} =' appears {n} times (also in comments?): the parser would read the first; "
                              "remove the others")
    return list(fields)


def parse_case_text(text: str, name: str):
    """The ``CaseFrames`` of checked case text (parsed from a private temporary copy: never the
    user's path, whose suffix would choose the reader and which could change between check and
    parse; ``load_case_engine=None``: no Octave or MATLAB)."""
    try:
        from matpowercaseframes import CaseFrames
    except ImportError as exc:  # a dependency; only a broken installation lacks it
        raise MatpowerError(f"the MATPOWER parser matpowercaseframes is not installed ({exc}); "
                            "pip install 'matpowercaseframes>=2.1'") from None
    safe = text.encode("ascii", "replace").decode("ascii")  # the parser opens the copy in the locale's encoding
    with tempfile.TemporaryDirectory(prefix="mgdispatch-import-") as tmp:
        copy = Path(tmp) / "case.m"
        copy.write_text(safe, encoding="ascii")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # pandas deprecations inside the parser, mixed-model notices
                return CaseFrames(str(copy), load_case_engine=None, update_index=False)
        except Exception as exc:  # the parser's own errors (ragged rows, too many columns ...)
            why = str(exc).split("\n", 1)[0][:200]
            if "empty sequence" in why:
                why = "a table without rows"
            elif "inhomogeneous" in why or "sequence" in why:
                why = "rows of different lengths (MATLAB refuses such a matrix too)"
            raise _fail(name, f"cannot be read as a MATPOWER case: {why}") from None


# ----------------------------------------------------------------------------- the tables


def _table(cf, attr: str, needed: tuple[str, ...], name: str, optional: tuple[str, ...] = ()):
    """``mpc.<attr>`` as a float numpy array with named columns, every used cell a finite number."""
    import numpy as np
    import pandas as pd

    df = getattr(cf, attr, None)
    if not isinstance(df, pd.DataFrame):
        raise _fail(name, f"no mpc.{attr} table: not a MATPOWER case (format version 2 needs mpc.bus, mpc.gen, "
                          "mpc.branch and, for an OPF, mpc.gencost)")
    if len(df.columns) < len(needed):
        raise _fail(name, f"mpc.{attr} has {len(df.columns)} columns; a MATPOWER {attr} row has at least "
                          f"{len(needed)} ({needed[0]} ... {needed[-1]})")
    use = list(df.columns[: len(needed)]) + [c for c in optional if c in df.columns]
    out = {}
    for col in use:
        values = df[col]
        numbers = pd.to_numeric(values, errors="coerce").to_numpy(dtype=float)
        for i in np.flatnonzero(~np.isfinite(numbers)):
            raw = values.iloc[i]
            what = repr(raw) if isinstance(raw, str) else f"{float(numbers[i])}"
            hint = (" (MATPOWER's Inf for 'no limit' has no counterpart in the workbook: give a finite limit)"
                    if math.isinf(numbers[i]) else "")
            raise _fail(name, f"mpc.{attr} row {i + 1}, column {col}: {what} is not a finite number{hint}")
        out[col] = numbers
    return out, len(df)


def _integer(v: float) -> bool:
    return float(v).is_integer()


def _cost(gc: dict, row: int, name: str, ncols: int, raw) -> tuple[float, float, float, str | None]:
    """(a, b, c) of gencost row ``row`` (0-based) and a per-row provenance note (None: the column's)."""
    model, n = gc["MODEL"][row], gc["NCOST"][row]
    where = f"mpc.gencost row {row + 1}"
    if not _integer(n) or n < 1:
        raise _fail(name, f"{where}: NCOST = {n:g} is not a positive whole number")
    n = int(n)
    if model == 2:
        if 4 + n > ncols:
            raise _fail(name, f"{where}: NCOST = {n} coefficients, but the row has only {ncols - 4}")
        coef = [float(raw[row, 4 + k]) for k in range(n)]  # highest power first: c(n-1) ... c0
        high = [(n - 1 - k, c) for k, c in enumerate(coef) if n - 1 - k >= 3 and c != 0.0]
        if high:
            powers = ", ".join(f"P^{p} coefficient {c:g}" for p, c in high)
            raise _fail(name, f"{where}: a polynomial cost of degree {high[0][0]} ({powers}); mgdispatch's cost is "
                              "quadratic, a P^2 + b P + c (Table II): give at most NCOST = 3 coefficients")
        c2, c1, c0 = ([0.0] * 3 + coef)[-3:]
        if c2 < 0:
            raise _fail(name, f"{where}: a concave cost (C2 = {c2:g} < 0); mgdispatch needs a >= 0 (its piecewise-linear "
                              "cost must be convex)")
        return c2, c1, c0, None
    if model == 1:
        if 4 + 2 * n > ncols:
            raise _fail(name, f"{where}: NCOST = {n} points, but the row has only {(ncols - 4) // 2}")
        if n < 2:
            raise _fail(name, f"{where}: a piecewise-linear cost needs at least 2 points (NCOST = {n})")
        xs = [float(raw[row, 4 + 2 * k]) for k in range(n)]
        ys = [float(raw[row, 5 + 2 * k]) for k in range(n)]
        if any(x1 <= x0 for x0, x1 in zip(xs, xs[1:])):
            raise _fail(name, f"{where}: the points' P values must increase")
        slopes = [(y1 - y0) / (x1 - x0) for x0, x1, y0, y1 in zip(xs, xs[1:], ys, ys[1:])]
        if max(slopes) - min(slopes) > 1e-9 * max(1.0, max(abs(s) for s in slopes)):
            raise _fail(name, f"{where}: a piecewise-linear cost of {n - 1} segments with slopes "
                              f"{', '.join(f'{s:g}' for s in slopes)} $/MWh; mgdispatch's cost is quadratic "
                              "(a, b, c), which represents only a single straight line exactly: convert the cost to "
                              "MODEL 2 (polynomial)")
        b = slopes[0]
        return 0.0, b, ys[0] - b * xs[0], (f"{IMPORTED}: {{file}} gencost row {row + 1}: MODEL 1 (piecewise linear), "
                                           "its points on one line: a = 0, b = the slope, c = the intercept")
    raise _fail(name, f"{where}: MODEL = {model:g}; MATPOWER's cost models are 1 (piecewise linear) and 2 (polynomial)")


def read_matpower(path: str | os.PathLike, reference: float | None = None,
                  reference_source: str = DEFAULT_REFERENCE_SOURCE, f_nom: float | None = None,
                  limits: Limits | None = None) -> MatpowerImport:
    """Read a MATPOWER case file into workbook records (docs/matpower_import.md).

    ``reference`` ($/h, with ``reference_source``) becomes the ``references`` row
    ``opf_cost_usd_per_h``; ``f_nom`` [Hz] replaces the assumed 60 Hz; ``limits`` bounds the file
    size (default :meth:`Limits.current`).  Raises :class:`MatpowerError` naming the table, row and
    column (or the line) of what cannot be imported."""
    import numpy as np
    import pandas as pd

    limits = limits or Limits.current()
    name = "".join(ch if ch.isprintable() else "?" for ch in Path(path).name)
    text = read_case_text(path, limits)
    check_import_size(text, name, limits)
    fields = check_plain_case(text, name)
    cf = parse_case_text(text, name)
    notes: list[str] = []

    def src(table_col: str) -> str:
        return f"{IMPORTED}: {name} {table_col}"

    version = str(getattr(cf, "version", "") or "").strip().strip("'\"")
    if version != "2":
        raise _fail(name, f"MATPOWER case format version {version or '(none: no mpc.version)'}; only version 2 "
                          "(mpc.version = '2') is supported")
    base_mva = getattr(cf, "baseMVA", None)
    if isinstance(base_mva, str) or base_mva is None or not math.isfinite(float(base_mva)) or float(base_mva) <= 0:
        raise _fail(name, f"mpc.baseMVA = {base_mva!r} is not a positive number")
    base_mva = float(base_mva)
    ignored = [f for f in fields if f not in READ_FIELDS]
    if ignored:
        notes.append(f"fields not imported (mgdispatch has no use for them): {', '.join('mpc.' + f for f in ignored)}")

    bus, nb = _table(cf, "bus", BUS_COLS, name)
    gen, ng = _table(cf, "gen", GEN_COLS, name, GEN_OPTIONAL)
    br, nl = _table(cf, "branch", BRANCH_COLS, name, BRANCH_OPTIONAL)
    if not isinstance(getattr(cf, "gencost", None), pd.DataFrame):
        raise _fail(name, "no mpc.gencost: a power-flow case without generator costs cannot be dispatched; "
                          "add the costs (MODEL 2, NCOST <= 3) to import it")
    gc, ngc = _table(cf, "gencost", GENCOST_COLS, name, tuple(cf.gencost.columns[len(GENCOST_COLS):]))
    gc_raw = np.column_stack([gc[c] for c in cf.gencost.columns])  # every column checked finite by _table
    dcline = getattr(cf, "dcline", None)
    if dcline is not None and len(dcline):
        status = (pd.to_numeric(dcline["BR_STATUS"], errors="coerce").fillna(1.0).to_numpy(dtype=float)
                  if "BR_STATUS" in dcline else np.ones(len(dcline)))
        live = [i + 1 for i in np.flatnonzero(status > 0)]
        if live:
            raise _fail(name, f"mpc.dcline row(s) {listed(live, 10)} in service: mgdispatch has no DC lines")

    # ------------------------------------------------------------------ buses
    ids: dict[int, str] = {}
    bus_type: dict[str, int] = {}
    for i in range(nb):
        v = bus["BUS_I"][i]
        if not _integer(v) or v < 1:
            raise _fail(name, f"mpc.bus row {i + 1}, column BUS_I: {v:g} is not a positive whole number")
        t = bus["BUS_TYPE"][i]
        if t not in (1, 2, 3, 4):
            raise _fail(name, f"mpc.bus row {i + 1}, column BUS_TYPE: {t:g} is not 1 (PQ), 2 (PV), 3 (reference) "
                              "or 4 (isolated)")
        if int(v) in ids:
            raise _fail(name, f"mpc.bus row {i + 1}, column BUS_I: bus {int(v)} is given twice")
        ids[int(v)] = str(int(v))
        bus_type[str(int(v))] = int(t)
    isolated = {b for b, t in bus_type.items() if t == 4}

    def bus_of(table: str, row: int, col: str, v: float) -> str:
        if not _integer(v) or int(v) not in ids:
            raise _fail(name, f"mpc.{table} row {row + 1}, column {col}: {v:g} is not a bus of mpc.bus")
        return ids[int(v)]

    bus_rows, load_rows = [], []
    kv_levels = sorted({float(k) for k in bus["BASE_KV"] if k > 0})
    for i in range(nb):
        b = ids[int(bus["BUS_I"][i])]
        if b in isolated:
            continue
        kv = bus["BASE_KV"][i]
        bus_rows.append(dict(bus=b, V_min=float(bus["VMIN"][i]), V_max=float(bus["VMAX"][i]), G_s=float(bus["GS"][i]),
                             B_s=float(bus["BS"][i]), zone=f"{bus['ZONE'][i]:g}",
                             notes=f"MATPOWER bus {b}, type {bus_type[b]}, area {bus['BUS_AREA'][i]:g}"
                                   + (f", {kv:g} kV" if kv > 0 else "")))
        if bus["PD"][i] != 0 or bus["QD"][i] != 0:
            load_rows.append(dict(load_id=f"D{b}", bus=b, P_d=float(bus["PD"][i]), Q_d=float(bus["QD"][i]),
                                  notes=f"the demand of MATPOWER bus {b}"))
    if isolated:
        notes.append(f"{len(isolated)} isolated bus(es) (BUS_TYPE 4) dropped with every element at them: "
                     f"{listed(sorted(isolated, key=int), 10)}")

    # ------------------------------------------------------------------ generators
    if ngc < ng:
        raise _fail(name, f"mpc.gencost has {ngc} rows for {ng} generators: every generator needs a cost row")
    if ngc > ng:
        q_rows = gc_raw[ng:]
        if ngc != 2 * ng:
            raise _fail(name, f"mpc.gencost has {ngc} rows for {ng} generators (MATPOWER allows {ng} or {2 * ng})")
        if np.any(q_rows[:, 4:][np.isfinite(q_rows[:, 4:])] != 0):
            notes.append(f"reactive-power costs (mpc.gencost rows {ng + 1}-{2 * ng}) not imported: mgdispatch "
                         "prices active power only")
    gen_rows, prov_rows = [], []
    out_of_service, at_isolated, absorbing, condensers, small_base, startup = [], [], [], [], [], []
    ignored_cols = set()
    refs = [b for b, t in bus_type.items() if t == 3]
    ref_gen = ""
    for i in range(ng):
        g = f"G{i + 1}"
        where = f"mpc.gen row {i + 1}"
        b = bus_of("gen", i, "GEN_BUS", gen["GEN_BUS"][i])
        if not gen["GEN_STATUS"][i] > 0:
            out_of_service.append(g)
            continue
        if b in isolated:
            at_isolated.append(g)
            continue
        pmin, pmax = float(gen["PMIN"][i]), float(gen["PMAX"][i])
        condenser, extra = False, []
        if pmax < 0 or (pmax == 0 and pmin < 0):
            raise _fail(name, f"{where}: PMAX = {pmax:g} MW, PMIN = {pmin:g} MW: a dispatchable load (MATPOWER's "
                              "negative generator); mgdispatch has no price-responsive loads: make it a fixed load "
                              "(PD of its bus) or remove it")
        if pmax == 0:  # and pmin == 0
            condenser = True
            condensers.append(g)
            pmax = CONDENSER_P_MAX_MW
            prov_rows += [
                (g, "inv_R", f"{ASSUMED}: a synchronous condenser has no prime mover, so no governor: inv_R = "
                             f"{CONDENSER_INV_R:g}"),
                (g, "X_g", f"{ASSUMED}: x'_d = {XD_PRIME_CONDENSER:g} pu on the machine base (a synchronous condenser, "
                           "Grainger & Stevenson 1994 Table A.1) x S_base / S_rated"),
            ]
        elif pmin < 0:  # a unit that can absorb active power (pumped storage): kept as it is
            absorbing.append(g)
        mbase = float(gen["MBASE"][i])
        s_rated = mbase if mbase > 0 else base_mva
        if s_rated < pmax:  # MBASE is then only the base of per-unit machine data, not a rating
            small_base.append(g)
            prov_rows.append((g, "S_rated", f"{ASSUMED}: MBASE (baseMVA where MBASE is 0) below PMAX is no machine "
                                            "rating: S_rated = PMAX, the smallest rating that carries it"))
            extra.append(f"MBASE {mbase:g} MVA < PMAX {pmax:g} MW")
            s_rated = pmax
        elif mbase <= 0:
            prov_rows.append((g, "S_rated", f"{ASSUMED}: MBASE is 0: the system base baseMVA"))
        a, bb, c, cost_note = _cost(gc, i, name, gc_raw.shape[1], gc_raw)
        if cost_note:
            prov_rows += [(g, col, cost_note.format(file=name)) for col in ("a", "b", "c")]
        if gc["STARTUP"][i] != 0 or gc["SHUTDOWN"][i] != 0:
            startup.append(g)
        for col in GEN_OPTIONAL:
            if col in gen and gen[col][i] != 0:
                ignored_cols.add(col)
        k = s_rated / base_mva
        xd = XD_PRIME_CONDENSER if condenser else XD_PRIME_GENERATOR
        gen_rows.append(dict(gen=g, bus=b, P_g_min=pmin, P_g_max=pmax, Q_g_min=float(gen["QMIN"][i]),
                             Q_g_max=float(gen["QMAX"][i]), X_g=xd / k, M=2.0 * H_S * k, D=D_PU * k, tau=TAU_S,
                             inv_R=CONDENSER_INV_R if condenser else k / DROOP, a=a, b=bb, c=c, S_rated=s_rated,
                             notes=f"MATPOWER gen row {i + 1} at bus {b}" + (" (synchronous condenser)" if condenser else "")
                                   + "".join(f"; {e}" for e in extra)))
        if not ref_gen and refs and b == refs[0]:
            ref_gen = g
    if not gen_rows:
        raise _fail(name, "no generator in service (GEN_STATUS > 0) at a connected bus")
    if out_of_service:
        notes.append(f"{len(out_of_service)} generator(s) out of service (GEN_STATUS 0) not imported: "
                     f"{listed(out_of_service, 10)}")
    if at_isolated:
        notes.append(f"{len(at_isolated)} generator(s) at isolated buses dropped: {listed(at_isolated, 10)}")
    if absorbing:
        notes.append(f"units that can absorb active power (PMIN < 0) kept with their negative P_g_min: {listed(absorbing, 10)}")
    if condensers:
        notes.append(f"synchronous condensers (PMAX = PMIN = 0) kept, with their inertia and reactive range, without "
                     f"active range or governor (P_g_max = 0, inv_R = 0): {listed(condensers, 10)}")
    if small_base:
        notes.append(f"MBASE below PMAX, so not a rating: S_rated = PMAX for the dynamics rules: {listed(small_base, 10)}")
    if startup:
        notes.append(f"start-up and shut-down costs (gencost STARTUP, SHUTDOWN) not imported, mgdispatch commits "
                     f"no units: {listed(startup, 10)}")
    if ignored_cols:
        notes.append(f"generator columns not imported (no capability curve, ramp or AGC limits in mgdispatch): "
                     f"{', '.join(c for c in GEN_OPTIONAL if c in ignored_cols)}")
    if len(refs) > 1:
        notes.append(f"{len(refs)} reference buses (BUS_TYPE 3): {listed(refs, 10)}; ref_gen is at the first")
    if refs and not ref_gen:
        notes.append(f"no generator in service at the reference bus {refs[0]}: ref_gen left blank (the first "
                     "generator)")

    # ------------------------------------------------------------------ lines
    line_rows, br_out, br_isolated, angle_limited = [], [], [], []
    for i in range(nl):
        ln = f"L{i + 1}"
        where = f"mpc.branch row {i + 1}"
        f = bus_of("branch", i, "F_BUS", br["F_BUS"][i])
        t = bus_of("branch", i, "T_BUS", br["T_BUS"][i])
        if not br["BR_STATUS"][i] > 0:
            br_out.append(ln)
            continue
        if f in isolated or t in isolated:
            br_isolated.append(ln)
            continue
        r, x, b_ch = float(br["BR_R"][i]), float(br["BR_X"][i]), float(br["BR_B"][i])
        tap, shift, rate = float(br["TAP"][i]), float(br["SHIFT"][i]), float(br["RATE_A"][i])
        if f == t:
            raise _fail(name, f"{where}: F_BUS = T_BUS = {f}: a branch must join two different buses")
        if not x > 0:
            raise _fail(name, f"{where}, column BR_X: x = {x:g} pu; mgdispatch needs x > 0 (a series-capacitor "
                              "compensated or zero-impedance branch cannot be imported: merge the buses or give the "
                              "net reactance)")
        if r < 0:
            raise _fail(name, f"{where}, column BR_R: r = {r:g} pu < 0; mgdispatch needs r >= 0")
        if b_ch < 0:
            raise _fail(name, f"{where}, column BR_B: b = {b_ch:g} pu < 0; mgdispatch needs b_sh = BR_B / 2 >= 0")
        if tap < 0:
            raise _fail(name, f"{where}, column TAP: {tap:g} < 0; a tap ratio is > 0 (0 means a line)")
        if not -90 <= shift <= 90:
            raise _fail(name, f"{where}, column SHIFT: {shift:g} degrees is outside [-90, 90]")
        if rate < 0:
            raise _fail(name, f"{where}, column RATE_A: {rate:g} MVA < 0 (0 means no limit)")
        if "ANGMIN" in br:
            amin, amax = br["ANGMIN"][i], br["ANGMAX"][i]
            if (amin > -360 or amax < 360) and not (amin == 0 and amax == 0):
                angle_limited.append(ln)
        line_rows.append(dict(line=ln, from_bus=f, to_bus=t, r=r, x=x, b_sh=b_ch / 2.0,
                              S_ij_max=rate if rate > 0 else None, tap=tap if tap != 0 else 1.0, shift=shift,
                              notes=f"MATPOWER branch row {i + 1}" + (" (transformer)" if tap not in (0.0, 1.0) or shift
                                                                      else "")))
    if br_out:
        notes.append(f"{len(br_out)} branch(es) out of service (BR_STATUS 0) not imported: {listed(br_out, 10)}")
    if br_isolated:
        notes.append(f"{len(br_isolated)} branch(es) at isolated buses dropped: {listed(br_isolated, 10)}")
    if angle_limited:
        notes.append(f"angle-difference limits (ANGMIN, ANGMAX) not imported, mgdispatch has none: "
                     f"{listed(angle_limited, 10)}")

    # ------------------------------------------------------------------ system
    ref_rows = [i for i in range(nb) if bus["BUS_TYPE"][i] == 3]
    ref_kv = float(bus["BASE_KV"][ref_rows[0]]) if ref_rows else 0.0
    if ref_kv > 0:
        v_base, v_src = ref_kv, src(f"bus.BASE_KV (of the reference bus {ids[int(bus['BUS_I'][ref_rows[0]])]})")
    elif kv_levels:
        v_base = max(kv_levels)
        v_src = f"{ASSUMED}: the reference bus has no BASE_KV: the highest BASE_KV of the file, {v_base:g} kV"
    else:
        v_base = V_BASE_PLACEHOLDER_KV
        v_src = (f"{ASSUMED}: BASE_KV is 0 on every bus of the file: a {v_base:g} kV placeholder (mgdispatch computes "
                 "nothing from V_base; impedances are per-unit already)")
        notes.append(f"no bus has a BASE_KV: V_base = {v_base:g} kV is a placeholder (per-unit data are unaffected)")
    if len(kv_levels) > 1:
        notes.append(f"buses at {len(kv_levels)} voltage levels ({listed([f'{k:g}' for k in kv_levels], 6)} kV): "
                     f"V_base = {v_base:g} kV (per-unit data are unaffected)")
    if f_nom is None:
        f_val, f_src = F_NOM_DEFAULT, (f"{ASSUMED}: MATPOWER files hold no frequency: 60 Hz (its IEEE test cases are "
                                       "North American; give --f-nom 50 for a European case)")
    else:
        if not (isinstance(f_nom, (int, float)) and math.isfinite(f_nom) and f_nom > 0):
            raise MatpowerError(f"f_nom = {f_nom!r}: give a positive frequency in Hz")
        f_val, f_src = float(f_nom), f"{ASSUMED}: MATPOWER files hold no frequency: {f_nom:g} Hz given with --f-nom"
    # an imported network is a transmission-scale one: the network on the fast grid's few network steps
    # (opf.fast_grid; the paper's every-step network grows ~10,000 rows per bus), the paper's one cell away
    # and Clarabel: on Case 0 of an imported network it is 10-20 times faster than HiGHS (docs/performance.md);
    # the exact step (Eq. (X1)): on imported networks its Case 0 trajectory follows the simulation 2-12 times
    # closer than backward Euler's (docs/matpower_import.md)
    system = dict(S_base=base_mva, V_base=v_base, f_nom=f_val, ref_gen=ref_gen, fast_grid="reduced", solver="clarabel",
                  discretization="exact")

    # ------------------------------------------------------------------ provenance
    dyn = "of the machine rating S_rated"
    prov = [dict(sheet="system", key="*", column="value", source=f"{ASSUMED}: mgdispatch default"),
            dict(sheet="system", key="S_base", column="value", source=src("baseMVA")),
            dict(sheet="system", key="V_base", column="value", source=v_src),
            dict(sheet="system", key="f_nom", column="value", source=f_src),
            dict(sheet="system", key="fast_grid", column="value",
                 source=f"{ASSUMED}: reduced for an imported network (docs/matpower_import.md; network = the paper's)"),
            dict(sheet="system", key="discretization", column="value",
                 source=f"{ASSUMED}: exact for an imported network (its Case 0 centre-of-inertia frequency follows "
                        "the simulation 2-12 times closer than with implicit; docs/matpower_import.md)"),
            dict(sheet="system", key="solver", column="value",
                 source=f"{ASSUMED}: clarabel for an imported network (its Case 0 solves 10-20 times faster than with "
                        "HiGHS; docs/matpower_import.md)"),
            dict(sheet="system", key="ref_gen", column="value",
                 source=src("bus.BUS_TYPE (the first generator in service at the reference bus, type 3)") if ref_gen
                 else f"{ASSUMED}: no generator in service at a reference bus: blank (the first generator)")]
    for col, text in (("bus", "bus.BUS_I"), ("V_min", "bus.VMIN"), ("V_max", "bus.VMAX"), ("G_s", "bus.GS"),
                      ("B_s", "bus.BS"), ("zone", "bus.ZONE")):
        prov.append(dict(sheet="buses", key="*", column=col, source=src(text)))
    for col, text in (("load_id", "bus.BUS_I (one load D<bus> per bus with PD or QD not 0)"), ("bus", "bus.BUS_I"),
                      ("P_d", "bus.PD"), ("Q_d", "bus.QD")):
        prov.append(dict(sheet="loads", key="*", column=col, source=src(text)))
    for col, rule in (("shed_max", "0: MATPOWER files say nothing of load shedding, so no load may be shed"),
                      ("voll", "blank: no load may be shed, so no value of lost load")):
        prov.append(dict(sheet="loads", key="*", column=col, source=f"{ASSUMED}: {rule}"))
    for col, text in (("line", "branch row (L<row>, 1-based)"), ("from_bus", "branch.F_BUS"), ("to_bus", "branch.T_BUS"),
                      ("r", "branch.BR_R"), ("x", "branch.BR_X"), ("b_sh", "branch.BR_B / 2 (half at each end)"),
                      ("S_ij_max", "branch.RATE_A (0 = no limit: blank)"), ("tap", "branch.TAP (0 = a line: 1)"),
                      ("shift", "branch.SHIFT (degrees)")):
        prov.append(dict(sheet="lines", key="*", column=col, source=src(text)))
    for col, rule in (("P_ij_max", "blank = no active-power flow limit (MATPOWER rates branches in MVA: RATE_A is "
                                   "S_ij_max)"),
                      ("Q_ij_max", "blank = no reactive-power flow limit (MATPOWER rates branches in MVA: RATE_A is "
                                   "S_ij_max)"),
                      ("length_km", "blank, not in a MATPOWER file (for the record only)"),
                      ("cable", "blank, not in a MATPOWER file (for the record only)")):
        prov.append(dict(sheet="lines", key="*", column=col, source=f"{ASSUMED}: {rule}"))
    for col, text in (("gen", "gen row (G<row>, 1-based)"), ("bus", "gen.GEN_BUS"), ("P_g_min", "gen.PMIN"),
                      ("P_g_max", "gen.PMAX"), ("Q_g_min", "gen.QMIN"), ("Q_g_max", "gen.QMAX"),
                      ("S_rated", "gen.MBASE"),
                      ("a", "gencost.C2 (MODEL 2; 0 when NCOST < 3)"), ("b", "gencost.C1 (MODEL 2; 0 when NCOST < 2)"),
                      ("c", "gencost.C0 (MODEL 2)")):
        prov.append(dict(sheet="generators", key="*", column=col, source=src(text)))
    saadat = "Saadat, Power System Analysis (1999) Ch. 12"
    for col, rule in (
            ("X_g", f"x'_d = {XD_PRIME_GENERATOR:g} pu on the machine base (a turbo-generator, Grainger & Stevenson, "
                    "Power System Analysis (1994) Table A.1) x S_base / S_rated"),
            ("M", f"H = {H_S:g} s on the machine base ({saadat}): M = 2 H S_rated / S_base"),
            ("D", f"D = {D_PU:g} pu on the machine base (load damping 0.8 % per 1 % of frequency, {saadat}): "
                  "D S_rated / S_base"),
            ("tau", f"governor {T_GOVERNOR_S:g} s + turbine {T_TURBINE_S:g} s ({saadat}) as one lag: tau = "
                    f"{TAU_S:g} s"),
            ("inv_R", f"{100 * DROOP:g} % droop {dyn} ({saadat}): inv_R = {1 / DROOP:g} S_rated / S_base")):
        prov.append(dict(sheet="generators", key="*", column=col, source=f"{ASSUMED}: {rule}"))
    for col, rule in (("deadband", "0, no governor deadband (a MATPOWER file has no dynamics)"),
                      ("ramp_rate", "blank, no ramp limit (MATPOWER's RAMP_* columns are of the dispatch, not the governor)"),
                      ("avr_K", "blank, no AVR: the classical constant EMF"), ("avr_T", "blank, no AVR"),
                      ("E_min", "blank, no AVR"), ("E_max", "blank, no AVR")):
        prov.append(dict(sheet="generators", key="*", column=col, source=f"{ASSUMED}: {rule}"))
    prov += [dict(sheet="generators", key=g, column=col, source=text) for g, col, text in prov_rows]
    references = []
    if reference is not None:
        if not (isinstance(reference, (int, float)) and math.isfinite(reference)):
            raise MatpowerError(f"--reference {reference!r}: give the published optimum in $/h, a finite number")
        source_text = str(reference_source).strip() or DEFAULT_REFERENCE_SOURCE
        references.append(dict(quantity="opf_cost_usd_per_h", value=float(reference), source=source_text,
                               notes=f"the standard OPF's optimum of {name} [$/h], given when importing"))
        prov.append(dict(sheet="references", key="opf_cost_usd_per_h", column="*",
                         source=f"{IMPORTED}: given with --reference ({source_text})"))
    records = {"system": system, "buses": bus_rows, "lines": line_rows, "loads": load_rows,
               "generators": gen_rows, "references": references, "provenance": prov}
    return MatpowerImport(source=name, records=records, notes=notes)


def records_from_matpower(path: str | os.PathLike, reference: float | None = None,
                          reference_source: str = DEFAULT_REFERENCE_SOURCE, f_nom: float | None = None,
                          limits: Limits | None = None) -> dict:
    """The workbook records of a MATPOWER case file (:func:`read_matpower` without the notes)."""
    return read_matpower(path, reference=reference, reference_source=reference_source, f_nom=f_nom,
                         limits=limits).records


def _same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """``b`` is the file ``a`` (the same path, relative or absolute, through a symlink or a hard link)."""
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (or cannot be looked at): not the same existing file
        return os.path.realpath(a) == os.path.realpath(b)


def import_matpower(path: str | os.PathLike, out: str | os.PathLike, overwrite: bool = False,
                    reference: float | None = None, reference_source: str = DEFAULT_REFERENCE_SOURCE,
                    f_nom: float | None = None, limits: Limits | None = None,
                    notes: list[str] | None = None) -> Path:
    """Write the workbook of a MATPOWER case file to ``out`` (never over the case file itself, whatever
    ``overwrite`` says; never over another existing file unless ``overwrite``: both checked before the
    case file is read).  The records go through
    ``case_from_records`` (the reader and every check of ``mgdispatch validate``; a
    :class:`~mgdispatch.errors.WorkbookError` if the imported case is not a valid workbook) and
    ``write_case`` (atomically).  The import's notes are appended to ``notes`` when given."""
    from .records import case_from_records, write_case

    out = Path(out)
    if _same_file(path, out):  # whatever overwrite says: the case file would be lost
        raise MatpowerError(f"{out}: the output is the case file being imported ({path}); give another -o file")
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists; refusing to overwrite it (pass overwrite=True / --force)")
    found = read_matpower(path, reference=reference, reference_source=reference_source, f_nom=f_nom, limits=limits)
    case = case_from_records(found.records, name=f"{found.source} (imported)")
    if notes is not None:
        notes.extend(found.notes)
    return write_case(case, out, overwrite=overwrite)
