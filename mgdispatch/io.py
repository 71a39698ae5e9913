"""Reading and writing workbooks; a Case to the data dict of ``create_instance``.

* :func:`read_case` opens a workbook (never modifying it), parses every sheet
  against :mod:`mgdispatch.schema`, validates, and returns a :class:`Case` or
  raises :class:`WorkbookError` listing every problem.
* :func:`write_case` writes a Case back in the same layout; :func:`write_template`
  writes an empty workbook plus a ``_schema`` sheet.
* :func:`to_pyomo_data` turns a Case into the ``{None: {...}}`` dict that
  ``AbstractModel.create_instance`` takes (defined with the model).
"""
from __future__ import annotations

import io as _io
import math
import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .case import Case
from .errors import Issue, WorkbookError
from .schema import SCHEMA_SHEET, SETTINGS_HEADER, SHEETS

OLE2_MAGIC = b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1"
ZIP_MAGIC = b"PK\x03\x04"


@dataclass
class RawSheet:
    """Cell values of one sheet as stored (cached values for formulas)."""

    name: str
    header: dict[str, int]  # column name -> 1-based column index (first occurrence)
    rows: list[tuple[int, dict[str, Any]]]  # (Excel row, {column name: value})
    uncached_formulas: set[tuple[int, int]] = field(default_factory=set)  # (row, column index)
    duplicate_headers: list[tuple[str, int]] = field(default_factory=list)
    max_column: int = 0


@dataclass
class RawWorkbook:
    path: str
    sheets: dict[str, RawSheet]


def _not_a_workbook(path: str, why: str) -> WorkbookError:
    return WorkbookError([Issue(None, None, why)], path=path)


def load_bytes(path: str | os.PathLike) -> bytes:
    """Read the file once (it is never opened for writing)."""
    p = Path(path)
    if not p.exists():
        raise _not_a_workbook(str(p), f"file not found: {p}")
    if p.is_dir():
        raise _not_a_workbook(str(p), f"{p} is a folder, not a workbook file")
    try:
        return p.read_bytes()
    except OSError as exc:
        raise _not_a_workbook(str(p), f"cannot read {p}: {exc.strerror or exc}") from None


def _diagnose(path: str, data: bytes) -> str | None:
    """A message when ``data`` is clearly not an .xlsx workbook, else None."""
    if not data:
        return "the file is empty (0 bytes), not an Excel workbook"
    if data.startswith(OLE2_MAGIC):
        if "EncryptionInfo".encode("utf-16-le") in data:
            return ("the workbook is password-protected (encrypted); mgdispatch cannot read it: "
                    "open it in Excel and save it without a password")
        return ("this is a legacy Excel 97-2003 .xls file (or another OLE2 document); "
                "open it in Excel or LibreOffice and save it as .xlsx")
    if not data.startswith(ZIP_MAGIC):
        head = data[:64]
        kind = "a text file (CSV?)" if all(32 <= b < 127 or b in (9, 10, 13) for b in head) else "not a zip archive"
        return f"not an Excel .xlsx workbook: the file is {kind}; save it from Excel as .xlsx"
    try:
        with zipfile.ZipFile(_io.BytesIO(data)) as zf:
            names = set(zf.namelist())
            bad = zf.testzip()
    except zipfile.BadZipFile:
        return "the workbook is truncated or corrupt (the zip container is damaged); re-save or re-copy it"
    except Exception as exc:  # noqa: BLE001 - any zip-level failure means the same to the user
        return f"the workbook is truncated or corrupt ({type(exc).__name__}); re-save or re-copy it"
    if bad is not None:
        return f"the workbook is corrupt (member {bad!r} fails its checksum); re-save or re-copy it"
    if "xl/workbook.xml" not in names:
        return "not an Excel workbook: the zip archive has no xl/workbook.xml (a .docx, .ods or other file?)"
    return None


def _open(path: str, data: bytes, data_only: bool):
    import openpyxl

    try:
        return openpyxl.load_workbook(_io.BytesIO(data), read_only=True, data_only=data_only)
    except Exception as exc:  # noqa: BLE001 - one clear message instead of a traceback
        raise _not_a_workbook(path, f"cannot read the workbook ({type(exc).__name__}: {exc})") from None


def _norm_header(v: Any) -> str | None:
    if v is None:
        return None
    s = str(v).strip()
    return s or None


def read_raw(source: str | os.PathLike | bytes, name: str | None = None) -> RawWorkbook:
    """Read every sheet's header and values (cached values for formula cells).

    ``source`` is a path, or the bytes of a workbook (then ``name`` labels it in messages).
    """
    if isinstance(source, (bytes, bytearray)):
        path, data = name or "<workbook>", bytes(source)
    else:
        path = str(source)
        data = load_bytes(path)
    why = _diagnose(path, data)
    if why:
        raise _not_a_workbook(path, why)
    wb = _open(path, data, data_only=True)
    formulas = None  # opened only if a blank cell might be an uncached formula
    sheets: dict[str, RawSheet] = {}
    try:
        for ws in wb.worksheets:
            rows = list(ws.iter_rows(min_row=1, values_only=True))
            if not rows:
                sheets[ws.title] = RawSheet(ws.title, {}, [])
                continue
            header: dict[str, int] = {}
            dups: list[tuple[str, int]] = []
            for j, v in enumerate(rows[0], start=1):
                name = _norm_header(v)
                if name is None:
                    continue
                if name in header:
                    dups.append((name, j))
                else:
                    header[name] = j
            body: list[tuple[int, dict[str, Any]]] = []
            blanks: list[tuple[int, int]] = []
            for i, row in enumerate(rows[1:], start=2):
                if all(v is None or (isinstance(v, str) and not v.strip()) for v in row):
                    continue
                rec = {}
                for name, j in header.items():
                    v = row[j - 1] if j - 1 < len(row) else None
                    rec[name] = v
                    if v is None:
                        blanks.append((i, j))
                body.append((i, rec))
            sheet = RawSheet(ws.title, header, body, duplicate_headers=dups,
                             max_column=max((len(r) for r in rows), default=0))
            if blanks:
                if formulas is None:
                    formulas = _open(path, data, data_only=False)
                sheet.uncached_formulas = _uncached(formulas[ws.title], blanks)
            sheets[ws.title] = sheet
    finally:
        wb.close()
        if formulas is not None:
            formulas.close()
    return RawWorkbook(path, sheets)


def _uncached(ws, blanks: list[tuple[int, int]]) -> set[tuple[int, int]]:
    wanted = set(blanks)
    max_row = max(r for r, _ in wanted)
    out = set()
    for i, row in enumerate(ws.iter_rows(min_row=1, max_row=max_row, values_only=True), start=1):
        for j, v in enumerate(row, start=1):
            if (i, j) in wanted and isinstance(v, str) and v.startswith("="):
                out.add((i, j))
    return out


def read_case(path: str | os.PathLike | bytes, validate: bool = True, name: str | None = None) -> Case:
    """Read a workbook into a :class:`Case`.

    With ``validate=True`` (the default) every check of :mod:`mgdispatch.validate`
    runs and a :class:`WorkbookError` listing all errors is raised if any fails;
    warnings are kept on ``case.warnings``.  With ``validate=False`` values are
    parsed and typed but nothing is raised: the problems found are on
    ``case.issues`` (a template with empty tables can be read that way).
    """
    from . import validate as _validate

    raw = read_raw(path, name=name)
    case, issues = _validate.parse(raw)
    if validate:
        issues += _validate.check_case(case)
    case.issues = issues
    if validate and any(i.severity == "error" for i in issues):
        raise WorkbookError(issues, path=raw.path)
    return case


# ----------------------------------------------------------------------------- writing


def _cell_value(v: Any) -> Any:
    if v is None:
        return None
    if isinstance(v, float) and math.isnan(v):
        return None
    if hasattr(v, "item"):  # numpy scalar
        v = v.item()
    return v


def file_mode() -> int:
    """Permissions of a new ordinary file under the current umask (mkstemp makes 0600 files)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def atomic_write(path: str | os.PathLike, write, suffix: str = ".tmp") -> Path:
    """Write a file through ``write(tmp_path)`` into a temporary file beside ``path``, then
    rename it into place: an interrupted write never leaves a half-written ``path``.
    The one temp-and-rename mechanism of the package (workbooks, results, summaries)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}-", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def _atomic_save(wb, path: Path, overwrite: bool) -> None:
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; refusing to overwrite it (pass overwrite=True / --force)")
    atomic_write(path, wb.save, suffix=".xlsx.tmp")


def records_of(case: Case) -> dict[str, Any]:
    """The case as plain records: ``{"system": {name: value}, sheet: [row dicts]}``."""
    out: dict[str, Any] = {"system": dict(case.settings)}
    for sheet in SHEETS.values():
        if sheet.kind != "table":
            continue
        df = case.tables.get(sheet.name)
        rows = []
        if df is not None:
            for key, row in df.iterrows():
                rec = {c: _cell_value(row.get(c)) for c in sheet.column_names if c != sheet.key}
                if sheet.key:
                    rec[sheet.key] = key
                rows.append(rec)
        out[sheet.name] = rows
    return out


def build_workbook(records: dict[str, Any] | None = None, schema_sheet: bool = False):
    """An openpyxl Workbook in the schema's layout from plain records (missing sheets empty,
    missing settings at their defaults).  Used by write_case, write_template and case_from_records."""
    import openpyxl
    from openpyxl.styles import Font

    records = records or {}
    unknown = set(records) - set(SHEETS)
    if unknown:
        raise ValueError(f"unknown sheet(s) {sorted(unknown)}; known: {list(SHEETS)}")
    wb = openpyxl.Workbook()
    wb.remove(wb.active)
    for sheet in SHEETS.values():
        ws = wb.create_sheet(sheet.name)
        if sheet.kind == "settings":
            ws.append(list(SETTINGS_HEADER))
            values = records.get(sheet.name, {})
            for c in sheet.columns:
                v = values.get(c.name, None if c.required else c.default)
                ws.append([c.name, _cell_value(v), c.unit, c.doc])
        else:
            cols = sheet.column_names
            ws.append(cols)
            for rec in records.get(sheet.name, []):
                bad = set(rec) - set(cols)
                if bad:
                    raise ValueError(f"sheet {sheet.name!r} has no column(s) {sorted(bad)}")
                ws.append([_cell_value(rec.get(c)) for c in cols])
        for cell in ws[1]:
            cell.font = Font(bold=True)
        ws.freeze_panes = "A2"
    if schema_sheet:
        ws = wb.create_sheet(SCHEMA_SHEET)
        ws.append(["sheet", "column", "type", "unit", "default", "bounds", "doc"])
        for sheet in SHEETS.values():
            for c in sheet.columns:
                ws.append([sheet.name, c.name, c.dtype, c.unit, c.default_text(), c.bounds_text(), c.doc])
        for cell in ws[1]:
            cell.font = Font(bold=True)
    return wb


def case_from_records(records: dict[str, Any], validate: bool = True, name: str = "<records>") -> Case:
    """Build a Case from plain records through the same reader and checks a workbook goes through."""
    buf = _io.BytesIO()
    build_workbook(records).save(buf)
    return read_case(buf.getvalue(), validate=validate, name=name)


def write_case(case: Case, path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Write ``case`` as a workbook in the schema's layout (atomically; never over an existing
    file unless ``overwrite``)."""
    path = Path(path)
    _atomic_save(build_workbook(records_of(case)), path, overwrite)
    return path


def write_template(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """An empty workbook: every sheet with its header (the system sheet with defaults) and a
    ``_schema`` sheet documenting every column, unit, default and bound."""
    path = Path(path)
    _atomic_save(build_workbook({}, schema_sheet=True), path, overwrite)
    return path


# ----------------------------------------------------------------------------- model data


def line_admittance(r: float, x: float) -> tuple[float, float]:
    """g_ij + j b_ij = 1 / (r + j x)."""
    z2 = r * r + x * x
    return r / z2, -x / z2


def dc_flow_estimate(case: Case) -> dict[str, float]:
    """|P_ij| in pu from a lossless DC power flow at the horizon's peak load, generation shared
    in proportion to P_g_max (an estimate of the flow level, used to size the loss domain)."""
    import numpy as np

    from .profiles import bus_loads, fast_times

    S_base = case.settings["S_base"]
    buses = list(case.buses.index)
    if not len(case.lines):
        return {}
    Pd, _ = bus_loads(case, fast_times(case))
    peak = Pd.sum(axis=1).idxmax()
    load = Pd.loc[peak].to_numpy() / S_base
    gens = case.generators
    share = gens["P_g_max"] / gens["P_g_max"].sum()
    inj = -load
    for g, row in gens.iterrows():
        inj[buses.index(row["bus"])] += share[g] * load.sum()
    n = len(buses)
    B = np.zeros((n, n))
    ends = []
    for e, row in case.lines.iterrows():
        i, j = buses.index(row["from_bus"]), buses.index(row["to_bus"])
        y = 1.0 / row["x"]
        B[i, i] += y
        B[j, j] += y
        B[i, j] -= y
        B[j, i] -= y
        ends.append((e, i, j, y))
    theta = np.zeros(n)
    theta[1:] = np.linalg.solve(B[1:, 1:], inj[1:])
    return {e: abs(y * (theta[i] - theta[j])) for e, i, j, y in ends}


def theta_bar_of(case: Case) -> dict[str, float]:
    """theta_bar_ij per line (docs/decisions.md).

    A number in ``theta_bar`` applies to every line, as in the paper.  Blank sizes the
    domain to the flows the case can carry: margin x max(|P_ij| of a DC flow estimate at peak
    load, 10 % of the rating) / |b_ij| -- the smallest domain that does not bind, because a
    wider one lets the LP raise its modelled losses above g theta^2 and burn power as a
    controllable load (the relaxation of Eqs. (10)-(12) is exact only while losses are costly).
    The solve wrapper checks at the solution that no domain binds.
    """
    s = case.settings
    if s.get("theta_bar") is not None:
        return {e: float(s["theta_bar"]) for e in case.lines.index}
    flows = dc_flow_estimate(case)
    out = {}
    for e, row in case.lines.iterrows():
        _, b = line_admittance(row["r"], row["x"])
        rating = row["P_ij_max"] / s["S_base"] if row["P_ij_max"] is not None and math.isfinite(row["P_ij_max"]) else 0.0
        level = max(flows.get(e, 0.0), 0.1 * rating)
        out[e] = float(s["theta_bar_margin"]) * level / abs(b) if level > 0 else 0.2
    return out


def cost_segments(case: Case) -> dict[str, dict[str, Any]]:
    """Breakpoints and slopes of Eqs. (22)-(24) per generator, in per-unit P and $/h."""
    S_base = case.settings["S_base"]
    H = int(case.settings["H"])
    out = {}
    for g, row in case.generators.iterrows():
        lo, hi = float(row["P_g_min"]) / S_base, float(row["P_g_max"]) / S_base
        a, b, c = float(row["a"]), float(row["b"]), float(row["c"])
        cost = lambda p: a * (p * S_base) ** 2 + b * p * S_base + c  # noqa: E731
        pts = [lo + (hi - lo) * h / H for h in range(H + 1)]
        widths = [pts[h] - pts[h - 1] for h in range(1, H + 1)]
        slopes = [(cost(pts[h]) - cost(pts[h - 1])) / widths[h - 1] if widths[h - 1] > 0 else 0.0
                  for h in range(1, H + 1)]
        out[g] = {"breakpoints": pts, "widths": widths, "slopes": slopes, "C_min": cost(lo)}
    return out


def _per_bus_step(table, buses, S_base: float) -> dict:
    """{(bus, k): value / S_base} from a time x bus table (one array pass, not a lookup per cell)."""
    names = list(buses)  # a plain list: iterating a pandas Index once per time step cost 1 s at T = 75 s
    arr = (table[names].to_numpy(dtype=float) / S_base).tolist()
    return {(i, k): v for k, row in enumerate(arr) for i, v in zip(names, row)}


def to_pyomo_data(case: Case, dynamics: bool = True) -> dict:
    """The ``{None: {...}}`` data dict of ``build_model(...).create_instance``.

    The one place where workbook units become model units: powers MW -> pu, loads
    aggregated per bus on the fast grid with load_scale and events, line admittances,
    the loss segments and slopes of Eq. (9), the cost segments and slopes of Eq. (22).
    With ``dynamics=False`` (the standard OPF) T^D and T^S hold the single step t0.
    """
    from .profiles import bus_loads, fast_times, slow_of_fast

    s = case.settings
    S_base = float(s["S_base"])
    buses, lines, gens = case.buses, case.lines, case.generators
    times = fast_times(case) if dynamics else fast_times(case)[:1]
    ts_of = slow_of_fast(case)[: len(times)]
    n_slow = case.n_slow if dynamics else 1
    K = list(range(len(times)))
    Pd, Qd = bus_loads(case, times)
    Sset = list(range(1, int(s["S"]) + 1))
    Hset = list(range(1, int(s["H"]) + 1))

    g_ij, b_ij, seg_width, alpha, loss_icpt = {}, {}, {}, {}, {}
    tbar = theta_bar_of(case)
    for e, row in lines.iterrows():
        g, b = line_admittance(float(row["r"]), float(row["x"]))
        g_ij[e], b_ij[e] = g, b
        w = float(tbar[e]) / len(Sset)
        for sidx in Sset:
            hi, lo = sidx * w, (sidx - 1) * w
            seg_width[e, sidx] = w
            alpha[e, sidx] = g * (hi + lo)  # Eq. (9)
            loss_icpt[e, sidx] = g * lo * lo - alpha[e, sidx] * lo  # the chord's intercept, = -g hi lo
    segs = cost_segments(case)

    def opt_limit(v):
        return float(v) / S_base if v is not None and math.isfinite(v) else float("inf")

    d: dict[str, Any] = {
        "N": list(buses.index), "E": list(lines.index), "G": list(gens.index),
        "S": Sset, "H": Hset, "TD": K, "TS": list(range(n_slow)),
        "S_base": S_base, "omega_s": 2 * math.pi * float(s["f_nom"]), "dt_D": float(s["dt_D"]),
        "kappa": float(s["kappa"]), "loss_penalty": float(s["kappa"] if s.get("loss_penalty") is None else s["loss_penalty"]), "ref_gen": case.ref_gen,
        "V_min": buses["V_min"].to_dict(), "V_max": buses["V_max"].to_dict(),
        "from_bus": lines["from_bus"].to_dict(), "to_bus": lines["to_bus"].to_dict(),
        "g_ij": g_ij, "b_ij": b_ij, "b_sh": {e: float(v) for e, v in lines["b_sh"].items()},
        "P_ij_max": {e: opt_limit(v) for e, v in lines["P_ij_max"].items()},
        "Q_ij_max": {e: opt_limit(v) for e, v in lines["Q_ij_max"].items()},
        "seg_width": seg_width, "alpha": alpha, "loss_icpt": loss_icpt,
        "theta_bar": {e: float(v) for e, v in tbar.items()},
        "bus": gens["bus"].to_dict(),
        "t": {k: float(times[k]) for k in K},
        "ts_of": {k: int(ts_of[k]) for k in K},
        "P_d": _per_bus_step(Pd, buses.index, S_base),
        "Q_d": _per_bus_step(Qd, buses.index, S_base),
        "P_seg": {(g, h): segs[g]["widths"][h - 1] for g in gens.index for h in Hset},
        "beta": {(g, h): segs[g]["slopes"][h - 1] for g in gens.index for h in Hset},
        "C_min": {g: segs[g]["C_min"] for g in gens.index},
    }
    for col in ("P_g_min", "P_g_max", "Q_g_min", "Q_g_max"):
        d[col] = {g: float(v) / S_base for g, v in gens[col].items()}
    for col in ("X_g", "M", "D", "tau", "inv_R", "a", "b", "c"):
        d[col] = {g: float(v) for g, v in gens[col].items()}
    return {None: {k: (v if isinstance(v, dict) else {None: v}) if k not in ("N", "E", "G", "S", "H", "TD", "TS")
                   else {None: v} for k, v in d.items()}}
