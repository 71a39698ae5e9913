"""The OPF: ``params`` (Case -> model data), ``model`` (the Pyomo AbstractModel of Section III),
``backends`` (the solver registry), ``clarabel`` (the in-process matrix backend), ``solve``
(build, solve, extract), ``results`` (pandas tables), ``export`` (LP/MPS/GAMS files)."""
