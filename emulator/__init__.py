"""telemetric-sitl: the UAV side (truth, devices, the fix, the nodes, the runtime).

Public API::

    from emulator import solve_fix, load_scenario, FormationFlight

Units everywhere: metres, seconds, degrees (geodetic angles); ECEF positions.
The layers and what each holds: README, "Code map".
"""

from emulator.fix import METHODS, Dop, Fix, FixStatus, dop, solve_fix
from emulator.truth.scenario import Scenario, load_scenario
from emulator.truth.trajectory import FlightTruth, FormationFlight

__all__ = [
    "METHODS",
    "Dop",
    "Fix",
    "FixStatus",
    "FlightTruth",
    "FormationFlight",
    "Scenario",
    "dop",
    "load_scenario",
    "solve_fix",
]
