"""The validated case: settings plus one DataFrame per table sheet.

A :class:`Case` is what every later stage reads (model data, simulator,
reports).  It keeps the workbook's units (MW, MVAr, per-unit impedances) and
remembers where each value came from in the workbook, so that checks made after
reading can still name the Excel cell.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import pandas as pd

from .schema import SHEETS


@dataclass
class Locator:
    """Where a record or setting sits in the workbook (1-based Excel rows, column letters)."""

    rows: dict[str, dict[str, int]] = field(default_factory=dict)  # sheet -> key -> row
    letters: dict[str, dict[str, str]] = field(default_factory=dict)  # sheet -> column -> letter
    #: (sheet, key, column) of every value that failed to parse (reported there; None/NaN in the Case), so a
    #: later check can tell such a cell from a blank one (a setting's column is "value")
    failed: set[tuple[str, str, str]] = field(default_factory=set)

    def cell(self, sheet: str, key: str | None = None, column: str | None = None) -> str | None:
        """``D7`` for a value, ``7:7`` for a whole row, the column letter range for a column, else None."""
        row = self.rows.get(sheet, {}).get(key) if key is not None else None
        letter = self.letters.get(sheet, {}).get(column) if column is not None else None
        if row is not None and letter is not None:
            return f"{letter}{row}"
        if row is not None:
            return f"{row}:{row}"
        if letter is not None:
            return f"{letter}:{letter}"
        return None


class Reference(NamedTuple):
    """A published value the case's results are compared with (a row of the ``references`` sheet)."""

    value: float
    source: str


@dataclass
class Case:
    """A read (and normally validated) workbook.

    ``settings`` maps every ``system`` setting to its value (defaults filled in);
    ``tables`` maps every table sheet to a DataFrame indexed by the sheet's key
    (text), with exactly the schema's columns in schema order.
    """

    settings: dict[str, Any]
    tables: dict[str, pd.DataFrame]
    source: str | None = None
    locator: Locator = field(default_factory=Locator)
    issues: list = field(default_factory=list)  # every Issue found when reading (only warnings if validated)

    @property
    def warnings(self) -> list:
        return [i for i in self.issues if i.severity == "warning"]

    # Convenience accessors named after the sheets.
    @property
    def buses(self) -> pd.DataFrame:
        return self.tables["buses"]

    @property
    def lines(self) -> pd.DataFrame:
        return self.tables["lines"]

    @property
    def loads(self) -> pd.DataFrame:
        return self.tables["loads"]

    @property
    def generators(self) -> pd.DataFrame:
        return self.tables["generators"]

    @property
    def events(self) -> pd.DataFrame:
        return self.tables["events"]

    @property
    def agc(self) -> pd.DataFrame:
        return self.tables["agc"]

    @property
    def references(self) -> pd.DataFrame:
        """The ``references`` sheet (indexed by ``quantity``); empty when the workbook names none."""
        return self.tables["references"] if "references" in self.tables else empty_table("references")

    @property
    def contingencies(self) -> pd.DataFrame:
        """The ``contingencies`` sheet (indexed by ``contingency``, every row, considered or not);
        empty, with the schema's columns, when the workbook has none."""
        return self.tables["contingencies"] if "contingencies" in self.tables else empty_table("contingencies")

    @property
    def ufls(self) -> pd.DataFrame:
        """The under-frequency load-shedding stages in service (the ``ufls`` sheet's rows with
        in_service = yes, indexed by ``stage``); empty, with the schema's columns, when there are none."""
        df = self.tables["ufls"] if "ufls" in self.tables else empty_table("ufls")
        return df[df["in_service"] == "yes"] if len(df) else df

    @property
    def storage(self) -> pd.DataFrame:
        """The batteries of the plant: the ``storage`` sheet's rows in service that can charge or
        discharge (P_dis_max or P_ch_max > 0: a converter whose output is clipped to 0 does nothing),
        indexed by ``storage``; empty, with the schema's columns, when there are none."""
        df = self.tables["storage"] if "storage" in self.tables else empty_table("storage")
        if not len(df):
            return df
        return df[(df["in_service"] == "yes") & ((df["P_dis_max"] > 0) | (df["P_ch_max"] > 0))]

    @property
    def provenance(self) -> pd.DataFrame:
        return self.tables["provenance"]

    def reference(self, quantity: str) -> Reference | None:
        """The workbook's published value of ``quantity`` (``case0_cost_usd``, ..., ``savings_pct``,
        ``opf_cost_usd_per_h``) as ``(value, source)``, or None when its references sheet does not name it.
        Nothing else in the package knows a published number: a comparison appears only for these rows."""
        refs = self.references
        if quantity not in refs.index:
            return None
        row = refs.loc[quantity]
        return Reference(float(row["value"]), str(row["source"]))

    @property
    def ref_gen(self) -> str:
        """The reference generator of Eq. (21f): the setting, or the first generator."""
        return self.settings.get("ref_gen") or str(self.generators.index[0])

    @property
    def n_fast(self) -> int:
        """|T^D|: number of fast steps in the horizon."""
        return int(round(self.settings["T"] / self.settings["dt_D"]))

    @property
    def n_slow(self) -> int:
        """|T^S|: number of set-point intervals in the horizon."""
        return int(round(self.settings["T"] / self.settings["dt_S"]))

    def source_of(self, sheet: str, key: str, column: str) -> str | None:
        """Provenance of one value: the most specific matching provenance row
        (exact key and column, then exact column, then exact key, then ``* / *``)."""
        prov = self.tables.get("provenance")
        if prov is None or not len(prov):
            return None
        rows = prov[prov["sheet"] == sheet]
        for k, c in ((key, column), ("*", column), (key, "*"), ("*", "*")):
            hit = rows[(rows["key"] == k) & (rows["column"] == c)]
            if len(hit):
                return str(hit["source"].iloc[-1])
        return None

    def provenance_table(self) -> pd.DataFrame:
        """Every data value of the case with its source (None where undocumented).

        Free-text columns (``notes``) and the solver/report settings are not data and are left out.
        """
        recs = []
        for name, spec in SHEETS.items():
            if name == "provenance":
                continue
            if spec.kind == "settings":
                for c in spec.columns:
                    if c.name in NON_DATA_SETTINGS:
                        continue
                    recs.append((name, c.name, "value", self.source_of(name, c.name, "value")))
                continue
            df = self.tables.get(name)  # an optional sheet a Case built in code may lack: no values
            for key in (df.index if df is not None else ()):
                for c in spec.columns:
                    if c.name == "notes":
                        continue
                    recs.append((name, str(key), c.name, self.source_of(name, str(key), c.name)))
        out = pd.DataFrame(recs, columns=["sheet", "key", "column", "source"])
        out["kind"] = out["source"].map(provenance_kind)
        return out

    def copy(self) -> "Case":
        """An independent copy of the settings and of every table the Case holds (an optional sheet it
        lacks stays absent: its accessor, e.g. :attr:`contingencies`, returns an empty table)."""
        return Case(dict(self.settings), {k: v.copy() for k, v in self.tables.items()}, self.source, self.locator)

    def summary(self) -> dict[str, Any]:
        """A few headline numbers (what ``mgdispatch info`` prints)."""
        s = self.settings
        scale = s["load_scale"]
        return {
            "buses": len(self.buses),
            "lines": len(self.lines),
            "loads": len(self.loads),
            "generators": len(self.generators),
            "events": len(self.events),
            "contingencies": len(self.contingencies),
            "S_base_MVA": s["S_base"],
            "V_base_kV": s["V_base"],
            "f_nom_Hz": s["f_nom"],
            "horizon_s": s["T"],
            "fast_steps": self.n_fast,
            "setpoint_intervals": self.n_slow,
            "load_scale": scale,
            "P_d_total_MW": float(self.loads["P_d"].sum() * scale),
            "Q_d_total_MVAr": float(self.loads["Q_d"].sum() * scale),
            "P_g_max_total_MW": float(self.generators["P_g_max"].sum()),
        }


#: Settings that configure the software rather than describe the system (no provenance needed).
NON_DATA_SETTINGS = frozenset({"solver", "solver_method", "time_limit", "solver_options", "settle_band", "ref_gen"})


#: Every kind :func:`provenance_kind` returns, in report order: the source prefixes, then the rest.
PROVENANCE_KINDS = ("paper", "reconstructed", "calibrated", "imported", "assumed", "other", "undocumented")


def provenance_kind(source: str | None) -> str:
    """The kind of a provenance source, from how it starts: ``paper``, ``reconstructed``,
    ``calibrated``, ``imported`` (read from a source file: ``imported: case9.m bus.PD``) or
    ``assumed`` (filled by a stated rule where the source file holds no value, as
    ``mgdispatch import`` does for the machine dynamics); ``other`` for any other text and
    ``undocumented`` for none."""
    if not isinstance(source, str) or not source.strip():
        return "undocumented"
    s = source.strip().lower()
    for kind in PROVENANCE_KINDS[:5]:
        if s.startswith(kind):
            return kind
    return "other"


def empty_table(sheet: str) -> pd.DataFrame:
    """An empty DataFrame with the sheet's columns, indexed by its key."""
    spec = SHEETS[sheet]
    cols = [c.name for c in spec.columns if c.name != spec.key]
    if spec.key:  # an object index, as a table read from rows has: an empty sheet round-trips unchanged
        return pd.DataFrame(columns=cols, index=pd.Index([], dtype=object, name=spec.key))
    return pd.DataFrame(columns=cols)
