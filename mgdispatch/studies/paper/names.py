"""The paper's case studies (Sec. IV-B): their names, simulator modes and order, in one place.

The paper's published numbers are not here: they are data of the workbook that reproduces the paper
(``data_xlsx/shipboard18.xlsx``, sheet ``references``), read through :meth:`mgdispatch.data.case.Case.reference`,
so a report, the CLI and the calibration compare with what a workbook names and with nothing else.
"""
from __future__ import annotations

#: The three case studies of Sec. IV-B: key -> what is compared.
CASE_NAMES = {"0": "dynamics-aware OPF", "1": "standard OPF + primary control + AGC",
              "2": "standard OPF + primary control"}
#: Key -> the simulator's set-point mode (mgdispatch.sim.simulate.MODES).
CASE_MODES = {"0": "dynopf", "1": "agc", "2": "primary"}
#: The keys, in the paper's order.
CASE_KEYS = tuple(CASE_NAMES)
