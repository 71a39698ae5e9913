"""The built LP for other tools: LP, MPS and GAMS files through Pyomo's writers."""
from __future__ import annotations

from pathlib import Path

EXPORT_FORMATS = {"lp": "cpxlp", "mps": "mps", "gms": "gams"}


def export(instance, path: str | Path, fmt: str | None = None) -> Path:
    """Write the built instance as LP, MPS or GAMS (.gms, as in the paper's GAMS implementation)."""
    path = Path(path)
    fmt = (fmt or path.suffix.lstrip(".")).lower()
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; use one of {', '.join(EXPORT_FORMATS)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    io_options = {"symbolic_solver_labels": True}
    if fmt == "gms":
        io_options = {"symbolic_solver_labels": True, "solver": "cplex"}
    instance.write(str(path), format=EXPORT_FORMATS[fmt], io_options=io_options)
    return path
