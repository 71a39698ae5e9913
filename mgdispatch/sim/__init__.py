"""The nonlinear time-domain simulator (numpy/scipy only; knows nothing of workbooks or Pyomo).

``network`` (AC network, power flow, loads), ``machines`` (classical machines, governors, the t0
equilibrium), ``control`` (set-point schedule, primary control, AGC), ``simulate`` (the
integration and its result), ``from_case`` (a Case as the simulator's inputs).
"""
from ..errors import SimulationError
from .control import AGCSettings, SetpointSchedule
from .machines import InitialState, SimMachines, initialize
from .network import LoadProfile, PowerFlowResult, SimNetwork, ac_power_flow, line_flows
from .simulate import MODES, SimResult, simulate

__all__ = ["AGCSettings", "InitialState", "LoadProfile", "MODES", "PowerFlowResult", "SetpointSchedule",
           "SimMachines", "SimNetwork", "SimResult", "SimulationError", "ac_power_flow", "initialize",
           "line_flows", "simulate"]
