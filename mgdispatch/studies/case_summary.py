"""The typed summary of one case of a run (``cases.<k>`` of summary.json, mgdispatch.studies.run):
a simulated case study (:class:`CaseSummary`), Case 0's LP without the simulation
(:class:`LPCaseSummary`) and the standard OPF alone (:class:`OPFSummary`).  Readers (the CLI, the
report) use their fields; ``to_json()`` writes the contract's object, key for key in its order."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..opf.problem import Solution


@dataclass(frozen=True)
class LPFields:
    """What a case's summary carries of its LP: the solve and the model (the loss checks where the LP
    has lines)."""

    objective: float
    status: str
    solver: str
    solver_version: str | None
    timings_s: dict[str, float]
    variables: int
    constraints: int
    warnings: list[str]
    lp_formulation: str
    loss_relaxation_gap_MW: float | None = None
    loss_domain_max_used: float | None = None

    @classmethod
    def of(cls, sol: Solution) -> "LPFields":
        s, r = sol.summary, sol.report
        return cls(s.objective, r.status, r.solver, r.solver_version, dict(r.timings_s), s.variables, s.constraints,
                   list(r.warnings), r.lp_formulation, s.loss_relaxation_gap_MW, s.loss_domain_max_used)

    def to_json(self) -> dict[str, Any]:
        """Every field (the loss checks only where there are)."""
        out: dict[str, Any] = {"objective": self.objective, "status": self.status, "solver": self.solver,
                               "solver_version": self.solver_version, "timings_s": dict(self.timings_s),
                               "variables": self.variables, "constraints": self.constraints,
                               "warnings": list(self.warnings), "lp_formulation": self.lp_formulation}
        for name in ("loss_relaxation_gap_MW", "loss_domain_max_used"):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        return out

    def model_json(self) -> dict[str, Any]:
        """What a simulated Case 0 carries of its LP: the objective, the solve's status and solver, the size."""
        return {"objective": self.objective, "status": self.status, "solver": self.solver,
                "variables": self.variables, "constraints": self.constraints, "warnings": list(self.warnings),
                "lp_formulation": self.lp_formulation}


@dataclass(frozen=True)
class FrequencyMetrics:
    """A simulated case's frequency metrics per generator (mgdispatch.studies.metrics.frequency_metrics):
    generator -> value; ``settling_s`` None where the frequency never settles."""

    nadir_hz: dict[str, float]
    nadir_t_s: dict[str, float]
    rocof_max_hz_s: dict[str, float]
    df_T_mhz: dict[str, float]
    settling_s: dict[str, float | None]

    @classmethod
    def of(cls, m) -> "FrequencyMetrics":
        """From the metrics table (generator x metric)."""
        return cls(m["nadir_hz"].to_dict(), m["nadir_t_s"].to_dict(), m["rocof_max_hz_s"].to_dict(),
                   m["df_T_mhz"].to_dict(), {g: (None if np.isnan(v) else v) for g, v in m["settling_s"].items()})

    @property
    def lowest_nadir_hz(self) -> float:
        return min(self.nadir_hz.values())

    def to_json(self) -> dict[str, Any]:
        return {"nadir_hz": dict(self.nadir_hz), "nadir_t_s": dict(self.nadir_t_s),
                "rocof_max_hz_s": dict(self.rocof_max_hz_s), "df_T_mhz": dict(self.df_T_mhz),
                "settling_s": dict(self.settling_s)}


@dataclass(frozen=True)
class CaseSummary:
    """A simulated case study: its cost (Table II's cost of the simulated P_m plus the batteries'),
    the frequency metrics per generator, the stage times, the batteries' metrics (None without
    batteries), and of its LP: for Case 0 the LP's cost and fields (``lp``), for Cases 1 and 2 the
    standard OPF's status (``opf_status``)."""

    key: str
    name: str
    mode: str
    cost_usd: float
    metrics: FrequencyMetrics
    timings_s: dict[str, float]
    storage: dict[str, dict[str, float]] | None = None  # battery -> metrics.storage_metrics
    storage_cost_usd: float | None = None
    cost_lp_usd: float | None = None  # Case 0
    lp: LPFields | None = None  # Case 0
    opf_status: str | None = None  # Cases 1 and 2
    #: the under-frequency load-shedding stages that operated (metrics.ufls_operations; None: no stage in
    #: service) and the shed energy's cost inside cost_usd
    ufls: list[dict[str, Any]] | None = None
    ufls_cost_usd: float | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "mode": self.mode, "cost_usd": self.cost_usd,
                               **self.metrics.to_json(), "timings_s": self.timings_s}
        if self.storage is not None:
            out["storage"] = self.storage
            out["storage_cost_usd"] = self.storage_cost_usd
        if self.ufls is not None:
            out["ufls"] = self.ufls
            out["ufls_cost_usd"] = self.ufls_cost_usd
        if self.lp is not None:
            out.update(cost_lp_usd=self.cost_lp_usd, **self.lp.model_json())
        else:
            out["opf_status"] = self.opf_status
        return out


#: LPCaseSummary's ``cost_source``.
LP_COST_SOURCE = "LP P_m trajectory (not simulated)"


@dataclass(frozen=True)
class LPCaseSummary:
    """Case 0 without the simulation: ``cost_usd`` is the quadratic cost of the LP's P_m."""

    cost_usd: float
    cost_lp_usd: float
    penalty_usd: float
    discretization: str
    lp: LPFields
    cost_source: str = LP_COST_SOURCE
    metrics: None = field(default=None, init=False)  # not simulated
    storage: None = field(default=None, init=False)

    @classmethod
    def of(cls, sol: Solution) -> "LPCaseSummary":
        s = sol.summary
        return cls(s.cost_usd, s.cost_lp_usd, s.penalty_usd, sol.report.discretization, LPFields.of(sol))

    def to_json(self) -> dict[str, Any]:
        return {"cost_usd": self.cost_usd, "cost_lp_usd": self.cost_lp_usd, "penalty_usd": self.penalty_usd,
                "discretization": self.discretization, **self.lp.to_json(), "cost_source": self.cost_source}


@dataclass(frozen=True)
class OPFSummary:
    """The standard OPF alone: the steady dispatch at t0, its cost rate [$/h], the dispatch per
    generator [MW, MVAr], its losses [MW] and the LP's fields."""

    cost_usd_per_h: float
    P_g_MW: dict[str, float]
    Q_g_MVAr: dict[str, float]
    losses_MW: float
    lp: LPFields
    metrics: None = field(default=None, init=False)  # not simulated
    storage: None = field(default=None, init=False)

    def to_json(self) -> dict[str, Any]:
        return {"cost_usd_per_h": self.cost_usd_per_h, "P_g_MW": dict(self.P_g_MW), "Q_g_MVAr": dict(self.Q_g_MVAr),
                "losses_MW": self.losses_MW, **self.lp.to_json()}


#: Any case's summary in RunSummary.cases.
AnyCaseSummary = CaseSummary | LPCaseSummary | OPFSummary
