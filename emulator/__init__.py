"""telemetric-sitl: the UAV side (truth, the telemetric fix, the node).

Public API::

    from emulator import solve_fix, load_scenario, FormationFlight

Units everywhere: metres, seconds, degrees (geodetic angles); ECEF positions.
"""

from emulator.fix import METHODS, Dop, Fix, FixStatus, dop, solve_fix
from emulator.scenario import Scenario, load_scenario
from emulator.trajectory import FlightTruth, FormationFlight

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
