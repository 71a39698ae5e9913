"""mgdispatch: dynamics-aware optimal operation of islanded microgrids.

Implements "Dynamics-aware Optimal Operation of Microgrids in Islanded Mode":
a Pyomo AbstractModel (linearized AC power flow with losses, generator swing and
governor dynamics, piecewise-linear cost, frequency-deviation penalty) populated
from Excel workbooks, solved as an LP, and checked in a nonlinear time-domain
simulation.  The package is laid out by pipeline stage (docs/architecture.md):
``data`` (the workbook), ``opf`` (the LP), ``sim`` (the simulator), ``studies`` (the
paper's cases, calibration, the run), ``report``; ``tools`` holds developer tools.

The main entry points are importable from here (loaded on first use)::

    from mgdispatch import read_case, solve_opf, run_cases, make_report
"""
from .errors import MgdispatchError, WorkbookError
from .versions import version as _version

__version__ = _version("mgdispatch") or "0+unknown"

#: Public name -> the module that defines it (imported on first access, so that
#: ``import mgdispatch`` and ``mgdispatch --help`` stay light).
_LAZY = {
    "Case": "mgdispatch.data.case",
    "read_case": "mgdispatch.data.validate",
    "solve_opf": "mgdispatch.opf.solve",
    "build_model": "mgdispatch.opf.model",
    "ModelOptions": "mgdispatch.opf.model",
    "simulate": "mgdispatch.sim",
    "run_cases": "mgdispatch.studies.run",
    "make_report": "mgdispatch.report.write",
}

__all__ = ["MgdispatchError", "WorkbookError", "__version__", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mgdispatch' has no attribute {name!r}")
