"""The one version lookup: mgdispatch's own version and those of the packages it runs on."""
from __future__ import annotations

from importlib import metadata

#: The distributions whose versions a report or benchmark records.
DEPENDENCIES = ("pyomo", "highspy", "clarabel", "numpy", "scipy", "pandas", "matplotlib", "openpyxl", "defusedxml")


def version(dist: str) -> str | None:
    """The installed version of distribution ``dist``, or None when it is not installed."""
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def versions(dists=DEPENDENCIES) -> dict[str, str | None]:
    """{distribution: version or None} for ``dists``."""
    return {d: version(d) for d in dists}
