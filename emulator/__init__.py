"""telemetric-sitl: the UAV side (truth, devices, the fix, the nodes, the runtime).

Public API::

    from emulator import solve_fix, load_scenario, FormationFlight

The names load on first use (PEP 562): importing a subpackage, as ground/
does with the geodesy, does not pull in the solvers and scipy with it.
Units everywhere: metres, seconds, degrees (geodetic angles); ECEF positions.
The layers and what each holds: docs/ARCHITECTURE.md.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from emulator.fix import BUILTIN, Dop, Fix, FixStatus, dop, solve_fix
    from emulator.plan.scenario import Scenario, load_scenario
    from emulator.truth.trajectory import FlightTruth, FormationFlight

#: each public name and the module it comes from
_WHERE = {
    "BUILTIN": "emulator.fix",
    "Dop": "emulator.fix",
    "Fix": "emulator.fix",
    "FixStatus": "emulator.fix",
    "dop": "emulator.fix",
    "solve_fix": "emulator.fix",
    "Scenario": "emulator.plan.scenario",
    "load_scenario": "emulator.plan.scenario",
    "FlightTruth": "emulator.truth.trajectory",
    "FormationFlight": "emulator.truth.trajectory",
}

__all__ = [
    "BUILTIN",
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


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'emulator' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
