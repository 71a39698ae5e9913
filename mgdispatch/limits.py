"""Size limits on what a workbook may make mgdispatch read, build and simulate.

A workbook from someone else must never hang the machine or exhaust its memory, so everything
that grows with the workbook is checked against a limit *before* the work starts: the file and
the uncompressed parts of the .xlsx before any XML is parsed (:mod:`mgdispatch.data.xlsx`), a
load-profile file and its rows before any value is converted (:mod:`mgdispatch.data.load_profile`), the
LP and the simulations estimated from the settings and the table sizes before anything is built
(:mod:`mgdispatch.data.size`).  docs/untrusted_workbooks.md lists them with their reasons.

The limits are deliberately a setting of the *user*, never of the workbook: a workbook cannot
raise them.  Raise one for a bigger machine with the environment variable ``MGDISPATCH_LIMITS``
(``"lp_memory_gib=64,sim_memory_gib=16"``), the CLI's ``--limit lp_memory_gib=64`` (which sets
that variable for the run and for the processes it starts), or ``Limits(...)`` passed to
:func:`mgdispatch.data.validate.read_case`.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, fields, replace

from .errors import MgdispatchError

#: The environment variable holding raised limits, ``name=value`` pairs separated by commas.
ENV = "MGDISPATCH_LIMITS"


@dataclass(frozen=True)
class Limits:
    """Every limit, with its default (documented in docs/untrusted_workbooks.md)."""

    workbook_mib: float = 50.0  # the .xlsx file itself
    part_mib: float = 100.0  # one part (sheet XML, shared strings ...) of the .xlsx, uncompressed
    unzipped_mib: float = 500.0  # all parts of the .xlsx together, uncompressed
    zip_entries: int = 10_000  # parts in the .xlsx (Excel writes a few dozen)
    lp_memory_gib: float = 8.0  # estimated memory to build and solve the Case 0 LP
    sim_memory_gib: float = 4.0  # estimated memory of the three simulations' trajectories
    sim_restarts: int = 5_000  # integrator restarts per simulation (events, set-point intervals, AGC samples)
    sweep_scenarios: int = 10_000  # scenarios of one sweep (each an LP and simulations: about 3-7 s on one core)
    profile_rows: int = 5_000_000  # rows of a load profile (mgdispatch mpc: a sheet, a .csv or .parquet file)
    profile_mib: float = 500.0  # a load-profile file (.csv, .parquet) itself
    mpc_intervals: int = 50_000  # set-point intervals of one mpc run (about 35 h at 2.5 s; each a re-solve)
    sim_fastest_mode: float = 2000.0  # 1/s: the fastest mode a governor or battery may give the simulation
    # (the explicit integrator's step is ~3.3 / that rate: 1.65 ms, a sixth of its largest; data/size.py)

    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    def raised(self, text: str | None) -> "Limits":
        """These limits with ``"name=value,name=value"`` applied (ValueError naming the bad part)."""
        changes = {}
        kinds = {f.name: f.type for f in fields(self)}
        for part in (text or "").replace(";", ",").split(","):
            part = part.strip()
            if not part:
                continue
            name, sep, value = (s.strip() for s in part.partition("="))
            if not sep or name not in kinds:
                raise ValueError(f"limit {part!r}: expected name=value with name one of {', '.join(kinds)}")
            try:
                number = float(value)
            except ValueError:
                raise ValueError(f"limit {part!r}: {value!r} is not a number") from None
            if not number > 0 or number != number or number == float("inf"):
                raise ValueError(f"limit {part!r}: must be a positive finite number")
            if kinds[name] == "int":  # 1e9 and 20.0 are whole numbers too
                if number != int(number):
                    raise ValueError(f"limit {part!r}: {name} must be an integer")
                number = int(number)
            changes[name] = number
        return replace(self, **changes)

    @classmethod
    def current(cls) -> "Limits":
        """The defaults, raised (or lowered) by ``MGDISPATCH_LIMITS``."""
        try:
            return cls().raised(os.environ.get(ENV))
        except ValueError as exc:
            raise MgdispatchError(f"environment variable {ENV}: {exc}") from None


def how_to_raise(name: str) -> str:
    """The sentence every refusal ends with."""
    return (f"if this machine can take it, raise the limit: --limit {name}=VALUE, or the environment "
            f"variable {ENV}={name}=VALUE")
