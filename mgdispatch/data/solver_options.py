"""What a workbook may ask of an LP solver: the known backends and their allowed native options.

A workbook may come from anyone, and its ``system.solver_options`` (``"key=value; key=value"``)
go to the solver as they are.  Solvers also take options that read or write files (a HiGHS
``log_file``, a GLPK ``--write``, a Gurobi ``ResultFile`` ...), so the options are checked
against an allow-list per backend (:data:`ALLOWED`): tolerances, iteration and time limits,
method and algorithm switches, presolve, crossover and scaling switches, thread counts and random
seeds, each with its type and range.  Nothing else passes: no option that names a file, a path,
a log or any output, and no free text (a text value is one of fixed choices), so no path can
arrive through a value either.  :data:`FILE_OPTIONS` lists the options known to name files so
that the refusal can say why; any other name outside the allow-list is refused as well (with a
did-you-mean for a misspelling).

The backend names are those of ``mgdispatch.opf.backends.BACKENDS`` (tests/data/test_solver_options.py
holds the two together, and checks every option mgdispatch generates itself against this table).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..errors import Issue
from .case import Case
from .parse import did_you_mean


@dataclass(frozen=True)
class Opt:
    """One allowed native option: its type (``kind``), range or choices, and what it does."""

    kind: str  # "float", "int", "bool" (0 or 1), "choice" (one of fixed strings), "action" (no value)
    meaning: str
    gt: float | None = None  # value > gt
    ge: float | None = None  # value >= ge
    le: float | None = None  # value <= le
    choices: tuple[str, ...] = ()

    def describe(self) -> str:
        """What a valid value looks like, e.g. ``a number > 0`` or ``one of on, off``."""
        if self.kind == "choice":
            return "one of " + ", ".join(self.choices)
        if self.kind == "bool":
            return "0 or 1 (off or on)"
        if self.kind == "action":
            return "no value (a switch, given from Python as an empty string)"
        what = "a number" if self.kind == "float" else "an integer"
        bounds = [f"> {self.gt:g}"] if self.gt is not None else []
        bounds += [f">= {self.ge:g}"] if self.ge is not None else []
        bounds += [f"<= {self.le:g}"] if self.le is not None else []
        return f"{what} {' and '.join(bounds)}".strip()

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not valid for this option (None when it is)."""
        if self.kind == "choice":
            return None if isinstance(value, str) and value in self.choices else "is not " + self.describe()
        if self.kind == "action":
            return None if value is None or value == "" else "takes " + self.describe()
        if self.kind == "bool":
            return None if isinstance(value, (bool, int)) and value in (0, 1) else "is not " + self.describe()
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return "is not " + self.describe()
        if self.kind == "int" and not isinstance(value, int):
            return "is not " + self.describe()
        if not math.isfinite(value):
            return "is not a finite number"
        if ((self.gt is not None and not value > self.gt) or (self.ge is not None and not value >= self.ge)
                or (self.le is not None and not value <= self.le)):
            return "is out of range: give " + self.describe()
        return None


def real(meaning: str, *, gt: float | None = None, ge: float | None = None, le: float | None = None) -> Opt:
    return Opt("float", meaning, gt=gt, ge=ge, le=le)


def integer(meaning: str, *, ge: int | None = None, le: int | None = None) -> Opt:
    return Opt("int", meaning, ge=ge, le=le)


def switch(meaning: str) -> Opt:
    return Opt("bool", meaning)


def one_of(meaning: str, *choices: str) -> Opt:
    return Opt("choice", meaning, choices=choices)


def action(meaning: str) -> Opt:
    return Opt("action", meaning)


#: Thread counts above this are refused: HiGHS spends ~40 s creating 10,000 threads and aborts at 100,000.
MAX_THREADS = 256

#: The LP methods each backend offers (``system.solver_method``); mgdispatch.opf.backends.BACKENDS maps
#: them to native options (tests/data/test_solver_options.py holds the two together).
METHODS: dict[str, tuple[str, ...]] = {
    "highs": ("auto", "ipm", "simplex", "pdlp"), "glpk": ("auto", "simplex"), "cbc": ("auto", "ipm", "simplex"),
    "cplex": ("auto", "ipm", "simplex"), "gurobi": ("auto", "ipm", "simplex", "pdlp"),
    "xpress": ("auto", "ipm", "simplex"), "mosek": ("auto", "ipm", "simplex"), "clarabel": ("auto", "ipm"),
}

_MOSEK_OPTIMIZERS = ("free", "intpnt", "primal_simplex", "dual_simplex", "free_simplex")

#: The native options a workbook (or ``native=`` / ``bench --config``) may give, per backend.
ALLOWED: dict[str, dict[str, Opt]] = {
    "highs": {
        "time_limit": real("time limit [s]", gt=0),
        "primal_feasibility_tolerance": real("primal feasibility tolerance", gt=0),
        "dual_feasibility_tolerance": real("dual feasibility tolerance", gt=0),
        "ipm_optimality_tolerance": real("interior-point optimality tolerance", gt=0),
        "simplex_iteration_limit": integer("simplex iteration limit", ge=0),
        "ipm_iteration_limit": integer("interior-point iteration limit", ge=0),
        "pdlp_iteration_limit": integer("PDLP iteration limit", ge=0),
        "solver": one_of("LP algorithm", "choose", "simplex", "ipm", "ipx", "pdlp"),
        "simplex_strategy": integer("simplex variant (0 choose, 1 dual, 4 primal ...)", ge=0, le=4),
        "run_crossover": one_of("crossover after the interior point", "on", "off", "choose"),
        "presolve": one_of("presolve", "on", "off", "choose"),
        "simplex_scale_strategy": integer("simplex scaling (0 off ... 4)", ge=0, le=4),
        "parallel": one_of("parallel simplex", "on", "off", "choose"),
        "threads": integer("threads (0 = automatic)", ge=0, le=MAX_THREADS),
        "random_seed": integer("random seed", ge=0),
    },
    "glpk": {  # glpsol command-line options: --tmlim N, and switches without a value
        "tmlim": integer("time limit [s] (whole seconds)", ge=1),
        "simplex": action("simplex method (the default)"),
        "primal": action("primal simplex"),
        "dual": action("dual simplex"),
        "presol": action("LP presolver on"),
        "nopresol": action("LP presolver off"),
        "scale": action("scaling on"),
        "noscale": action("scaling off"),
        "steep": action("steepest-edge pricing"),
        "nosteep": action("textbook pricing"),
        "relax": action("Harris' two-pass ratio test"),
        "norelax": action("textbook ratio test"),
        "flip": action("long-step ratio test"),
    },
    "cbc": {  # cbc command-line parameters (full names)
        "seconds": real("time limit [s]", gt=0),
        "primalTolerance": real("primal feasibility tolerance", gt=0),
        "dualTolerance": real("dual feasibility tolerance", gt=0),
        "maxIterations": integer("iteration limit", ge=0),
        "threads": integer("threads", ge=0, le=MAX_THREADS),
        "randomSeed": integer("random seed of Clp (0 = time of day)", ge=0),
        "presolve": one_of("presolve ('file' is not allowed: it writes the model)", "on", "off", "more"),
        "crossover": one_of("crossover after the barrier", "on", "off", "maybe", "presolve"),
        "scaling": one_of("scaling", "off", "equilibrium", "geometric", "automatic", "dynamic", "rowsonly"),
        "perturbation": one_of("perturbation", "on", "off"),
        "primalPivot": one_of("primal pivot choice", "automatic", "exact", "dantzig", "partial", "steepest"),
        "dualPivot": one_of("dual pivot choice", "automatic", "dantzig", "partial", "steepest"),
        "barrier": action("solve with the barrier (interior point) method"),
        "dualSimplex": action("solve with the dual simplex"),
        "primalSimplex": action("solve with the primal simplex"),
        "eitherSimplex": action("solve with the primal or dual simplex"),
    },
    "cplex": {  # Pyomo's cplex names: the parameter path with '_' for '.'
        "timelimit": real("time limit [s]", gt=0),
        "simplex_tolerances_feasibility": real("simplex feasibility tolerance", gt=0),
        "simplex_tolerances_optimality": real("simplex optimality tolerance", gt=0),
        "barrier_convergetol": real("barrier convergence tolerance", gt=0),
        "simplex_limits_iterations": integer("simplex iteration limit", ge=0),
        "barrier_limits_iteration": integer("barrier iteration limit", ge=0),
        "lpmethod": integer("LP algorithm (0 auto, 1 primal, 2 dual, 4 barrier ...)", ge=0, le=6),
        "barrier_crossover": integer("crossover (-1 none, 0 auto, 1 primal, 2 dual)", ge=-1, le=2),
        "preprocessing_presolve": integer("presolve (0 off, 1 on)", ge=0, le=1),
        "read_scale": integer("scaling (-1 none, 0 equilibration, 1 aggressive)", ge=-1, le=1),
        "parallel": integer("parallel mode (-1 opportunistic, 0 auto, 1 deterministic)", ge=-1, le=1),
        "threads": integer("threads (0 = automatic)", ge=0, le=MAX_THREADS),
        "randomseed": integer("random seed", ge=0),
    },
    "gurobi": {
        "TimeLimit": real("time limit [s]", gt=0),
        "FeasibilityTol": real("primal feasibility tolerance", gt=0),
        "OptimalityTol": real("dual feasibility tolerance", gt=0),
        "BarConvTol": real("barrier convergence tolerance", gt=0),
        "IterationLimit": real("simplex iteration limit", ge=0),
        "BarIterLimit": integer("barrier iteration limit", ge=0),
        "Method": integer("LP algorithm (-1 auto, 0 primal, 1 dual, 2 barrier, 3-5 concurrent)", ge=-1, le=5),
        "Presolve": integer("presolve (-1 auto, 0 off, 1 conservative, 2 aggressive)", ge=-1, le=2),
        "Crossover": integer("crossover strategy (-1 auto, 0 off, 1-4)", ge=-1, le=4),
        "ScaleFlag": integer("scaling (-1 auto, 0 off, 1-3)", ge=-1, le=3),
        "Threads": integer("threads (0 = automatic)", ge=0, le=MAX_THREADS),
        "Seed": integer("random seed", ge=0),
    },
    "xpress": {
        "maxtime": real("time limit [s]", gt=0),
        "feastol": real("primal feasibility tolerance", gt=0),
        "optimalitytol": real("reduced-cost (optimality) tolerance", gt=0),
        "bargapstop": real("barrier relative gap tolerance", gt=0),
        "lpiterlimit": integer("simplex iteration limit", ge=0),
        "bariterlimit": integer("barrier iteration limit", ge=0),
        "defaultalg": integer("LP algorithm (1 auto, 2 dual, 3 primal, 4 barrier)", ge=1, le=4),
        "presolve": integer("presolve (-1 .. 3; 0 off)", ge=-1, le=3),
        "crossover": integer("crossover (-1 auto, 0 off, 1 primal first, 2 dual first)", ge=-1, le=2),
        "scaling": integer("scaling (a bit map)", ge=0),
        "threads": integer("threads (-1 = automatic)", ge=-1, le=MAX_THREADS),
        "randomseed": integer("random seed", ge=0),
    },
    "mosek": {  # Pyomo's mosek names: "dparam.x" (float), "iparam.x" (int, or "enumtype.value")
        "dparam.optimizer_max_time": real("time limit [s]", gt=0),
        "dparam.intpnt_tol_pfeas": real("interior-point primal feasibility tolerance", gt=0),
        "dparam.intpnt_tol_dfeas": real("interior-point dual feasibility tolerance", gt=0),
        "dparam.intpnt_tol_rel_gap": real("interior-point relative gap tolerance", gt=0),
        "dparam.basis_tol_x": real("basis primal feasibility tolerance", gt=0),
        "dparam.basis_tol_s": real("basis dual feasibility tolerance", gt=0),
        "iparam.intpnt_max_iterations": integer("interior-point iteration limit", ge=0),
        "iparam.sim_max_iterations": integer("simplex iteration limit", ge=0),
        "iparam.optimizer": one_of("LP algorithm", *_MOSEK_OPTIMIZERS,
                                   *(f"optimizertype.{o}" for o in _MOSEK_OPTIMIZERS)),
        "iparam.presolve_use": one_of("presolve", "presolvemode.on", "presolvemode.off", "presolvemode.free"),
        "iparam.intpnt_basis": one_of("crossover to a basis", "basindtype.never", "basindtype.always",
                                      "basindtype.if_feasible"),
        "iparam.intpnt_scaling": one_of("interior-point scaling", "scalingtype.free", "scalingtype.none"),
        "iparam.sim_scaling": one_of("simplex scaling", "scalingtype.free", "scalingtype.none"),
        "iparam.num_threads": integer("threads (0 = automatic)", ge=0, le=MAX_THREADS),
    },
    "clarabel": {  # clarabel.DefaultSettings fields; a boolean field takes 0 or 1 (bool("false") is True)
        "time_limit": real("time limit [s]", gt=0),
        "max_iter": integer("iteration limit", ge=1),
        "tol_feas": real("feasibility tolerance", gt=0),
        "tol_gap_abs": real("absolute duality-gap tolerance", gt=0),
        "tol_gap_rel": real("relative duality-gap tolerance", gt=0),
        "tol_infeas_abs": real("absolute infeasibility tolerance", gt=0),
        "tol_infeas_rel": real("relative infeasibility tolerance", gt=0),
        "tol_ktratio": real("kappa/tau tolerance", gt=0),
        "reduced_tol_feas": real("feasibility tolerance of an 'almost solved' stop", gt=0),
        "reduced_tol_gap_abs": real("absolute gap tolerance of an 'almost solved' stop", gt=0),
        "reduced_tol_gap_rel": real("relative gap tolerance of an 'almost solved' stop", gt=0),
        "max_step_fraction": real("largest step toward the cone boundary", gt=0, le=1),
        "direct_solve_method": one_of("linear-system solver", "auto", "qdldl", "faer"),
        "presolve_enable": switch("presolve"),
        "equilibrate_enable": switch("equilibration (scaling)"),
        "equilibrate_max_iter": integer("equilibration iterations", ge=0),
        "iterative_refinement_enable": switch("iterative refinement of each linear solve"),
        "max_threads": integer("threads (0 = automatic)", ge=0, le=MAX_THREADS),
    },
}

_MOSEK_FILE_PARAMS = ("bas_sol_file_name", "data_file_name", "debug_file_name", "int_sol_file_name",
                      "itr_sol_file_name", "param_read_file_name", "param_write_file_name",
                      "sensitivity_file_name", "sensitivity_res_file_name", "stat_file_name")

#: Options known to read or write files, per backend (matched without regard to case): refused
#: with the reason.  Not needed for safety (anything outside ALLOWED is refused), only for the message.
FILE_OPTIONS: dict[str, dict[str, str]] = {
    "highs": {
        "log_file": "the log file",
        "solution_file": "the solution file",
        "write_solution_to_file": "writes the solution to a file",
        "read_solution_file": "a solution file to read",
        "write_model_file": "the model file",
        "write_model_to_file": "writes the model to a file",
        "write_presolved_model_file": "the presolved model file",
        "write_presolved_model_to_file": "writes the presolved model to a file",
        "write_basis_file": "the basis file",
        "read_basis_file": "a basis file to read",
        "write_iis_model_file": "the IIS model file",
        "mip_improving_solution_file": "the improving-solutions file",
        "mip_improving_solution_save": "writes improving solutions to a file",
    },
    "glpk": {
        "log": "the log file",
        "output": "the printable solution file",
        "write": "the solution file",
        "read": "a solution file to read",
        "ranges": "the sensitivity report file",
        "display": "the display output file",
        "ini": "an initial basis file to read",
        "wlp": "a model file to write",
        "wmps": "a model file to write",
        "wfreemps": "a model file to write",
        "wglp": "a model file to write",
        "wcnf": "a model file to write",
        "model": "a model file to read",
        "data": "a data file to read",
        "lp": "a model file to read",
        "mps": "a model file to read",
        "freemps": "a model file to read",
        "glp": "a model file to read",
        "math": "a model file to read",
    },
    "cbc": {
        "import": "a model file to read",
        "export": "a model file to write",
        "solution": "the solution file",
        "saveSolution": "the saved solution file",
        "restoreSolution": "a solution file to read",
        "gsolution": "a GLPK solution file to write",
        "basisIn": "a basis file to read",
        "basisOut": "a basis file to write",
        "mipstart": "a start solution file to read",
        "priorityIn": "a priorities file to read",
        "debugIn": "a solution file to read",
        "directory": "the default directory of files",
        "dirSample": "a directory of sample problems",
        "dirNetlib": "a directory of netlib problems",
        "dirMiplib": "a directory of MIPLIB problems",
    },
    "cplex": {
        "workdir": "the working directory for node and temporary files",
        "output_clonelog": "writes clone log files",
        "mip_strategy_file": "writes node files",
    },
    "gurobi": {
        "LogFile": "the log file",
        "ResultFile": "the result file",
        "InputFile": "a file to read",
        "SolFiles": "the prefix of solution files",
        "NodefileDir": "the directory of node files",
    },
    "xpress": {
        "tunerdir": "the tuner's output directory",
    },
    "mosek": {
        **{f"sparam.{p}": "a file name" for p in _MOSEK_FILE_PARAMS},
        **{f"MSK_SPAR_{p.upper()}": "a file name" for p in _MOSEK_FILE_PARAMS},
    },
    "clarabel": {},  # its settings name no files
}


def parse_solver_options(text: str | None) -> dict[str, Any]:
    """``"key=value; key=value"`` (``;`` or a new line between options) -> dict, numbers converted
    (``1`` -> int, ``2.5`` / ``1e-7`` -> float, anything else stays text).  A part without ``=``,
    with an empty name or value, or an option given twice raises ValueError."""
    out: dict[str, Any] = {}
    for part in str(text or "").replace("\r", "\n").replace("\n", ";").split(";"):
        part = part.strip()
        if not part:
            continue
        if "=" not in part:
            raise ValueError(f"solver option {part!r} is not of the form key=value")
        k, v = (s.strip() for s in part.split("=", 1))
        if not k:
            raise ValueError(f"solver option {part!r} has no name before '=' (give key=value)")
        if not v:
            raise ValueError(f"solver option {part!r} has no value after '=' (give key=value)")
        if k in out:
            raise ValueError(f"solver option {k!r} is given twice")
        for conv in (int, float):
            try:
                v = conv(v)
                break
            except ValueError:
                continue
        out[k] = v
    return out


def check_native_options(solver: str, options: dict[str, Any] | None) -> list[str]:
    """The problems of ``options`` for the backend ``solver`` (case-insensitive), one string each;
    an empty list when every option is allowed and its value valid."""
    key = str(solver).lower()
    if key not in ALLOWED:
        return [f"unknown solver {solver!r}{did_you_mean(str(solver), list(ALLOWED))}; known: {', '.join(ALLOWED)}"]
    allowed, files = ALLOWED[key], {k.lower(): why for k, why in FILE_OPTIONS[key].items()}
    out = []
    for name, value in (options or {}).items():
        opt = allowed.get(name) if isinstance(name, str) else None
        if opt is not None:
            why = opt.problem(value)
            if why:
                out.append(f"{key} option {name}={value!r} {why}")
        elif str(name).lower() in files:
            out.append(f"{key} option {name!r} names a file ({files[str(name).lower()]}): a workbook may not make "
                       f"the solver read or write files; remove it")
        else:
            out.append(f"{key} option {name!r} is not allowed{did_you_mean(str(name), list(allowed))}; "
                       f"allowed for {key}: {', '.join(allowed)}")
    return out


def check_solver_settings(case: Case) -> list[Issue]:
    """system.solver names a known backend and system.solver_options pass its allow-list."""
    s = case.settings
    solver, text = s.get("solver"), s.get("solver_options")
    out = []
    if isinstance(solver, str) and solver.strip():
        if solver.lower() not in ALLOWED:
            out.append(Issue("system", case.locator.cell("system", "solver", "value"),
                             f"solver {solver!r} is not a known backend{did_you_mean(solver, list(ALLOWED))}; "
                             f"known: {', '.join(ALLOWED)} (see `mgdispatch solvers`)"))
            solver = None
    else:
        solver = None
    method = s.get("solver_method")
    if solver is not None and method and method not in METHODS[solver.lower()]:
        out.append(Issue("system", case.locator.cell("system", "solver_method", "value"),
                         f"solver_method {method!r} is not offered by {solver}: it has {', '.join(METHODS[solver.lower()])}"))
    if text is None or not str(text).strip():
        return out
    cell = case.locator.cell("system", "solver_options", "value")
    try:
        options = parse_solver_options(text)
    except ValueError as exc:
        return out + [Issue("system", cell, f"solver_options: {exc}")]
    if solver is not None:
        out += [Issue("system", cell, f"solver_options: {p}") for p in check_native_options(solver, options)]
    return out


def render_markdown() -> str:
    """The allow-list as the table of docs/untrusted_workbooks.md (a test keeps the doc in sync)."""
    out = ["| backend | option | value | meaning |", "|---|---|---|---|"]
    for backend, options in ALLOWED.items():
        for name, opt in options.items():
            out.append(f"| {backend} | `{name}` | {opt.describe()} | {opt.meaning} |")
    out += ["", "Refused with the reason \"names a file\" (any other name outside the table is refused too):", ""]
    for backend, files in FILE_OPTIONS.items():
        if files:
            out.append(f"- {backend}: " + ", ".join(f"`{n}`" for n in files))
    return "\n".join(out) + "\n"


if __name__ == "__main__":  # pragma: no cover - documentation generator
    print(render_markdown(), end="")
