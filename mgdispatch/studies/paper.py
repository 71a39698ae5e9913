"""The paper's case studies as published (Sec. IV), in one place.

Everything that compares with the paper (the report, the CLI, the calibration) reads these;
the tests check them against tests/data/expected/shipboard18.json, which cites the same section.
"""
from __future__ import annotations

#: Operation cost of each case over the 7.5 s horizon [$], paper Sec. IV-B.
PUBLISHED_COST_USD = {"0": 1.334, "1": 1.435, "2": 1.249}
#: Savings of Case 0 against Case 1 [%], paper Sec. IV-B: 100 (C1 - C0) / C1.
PUBLISHED_SAVINGS_PCT = 7.04
#: Where the numbers are printed.
SOURCE = "paper Sec. IV-B"

#: The three case studies of Sec. IV-B: key -> what is compared.
CASE_NAMES = {"0": "dynamics-aware OPF", "1": "standard OPF + primary control + AGC",
              "2": "standard OPF + primary control"}
#: Key -> the simulator's set-point mode (mgdispatch.sim.simulate.MODES).
CASE_MODES = {"0": "dynopf", "1": "agc", "2": "primary"}
#: The keys, in the paper's order.
CASE_KEYS = tuple(CASE_NAMES)
