"""The nonlinear time-domain simulator (numpy/scipy only; knows nothing of workbooks or Pyomo).

``network`` (AC network, power flow, loads), ``machines`` (classical machines, governors, the t0
equilibrium), ``control`` (set-point schedule, primary control, AGC), ``storage`` (batteries with
frequency droop and virtual inertia, their set-point schedule), ``simulate`` (the
integration and its result, generator trips, dense output), ``extrema`` (exact frequency nadir,
RoCoF and largest deviation on the dense output), ``from_case`` (a Case as the simulator's inputs).
"""
from ..errors import SimulationError
from .control import AGCSettings, SetpointSchedule
from .extrema import max_deviation, nadir, rocof
from .machines import InitialState, SimMachines, initialize
from .network import LoadProfile, PowerFlowResult, SimNetwork, ac_power_flow, line_flows
from .simulate import MODES, SimResult, simulate
from .storage import SimStorage, StorageSchedule

__all__ = ["AGCSettings", "InitialState", "LoadProfile", "MODES", "PowerFlowResult", "SetpointSchedule",
           "SimMachines", "SimNetwork", "SimResult", "SimStorage", "SimulationError", "StorageSchedule",
           "ac_power_flow", "initialize",
           "line_flows", "max_deviation", "nadir", "rocof", "simulate"]
