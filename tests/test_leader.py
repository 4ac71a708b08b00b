"""The leader's radio (light time, truth stripped) and flight software (epoch, fix)."""

from __future__ import annotations

from emulator import FormationFlight
from emulator.devices.clock import ClockModel
from emulator.devices.config import ClockConfig
from emulator.devices.inertial import InertialSensor
from emulator.models.inertial import InertialConfig
from emulator.node.flight_software import FlightSoftware
from emulator.node.radio import RangeMeasurement
from protocol.timebase import Instant


def test_flight_software_needs_four_ranges(flight: FormationFlight) -> None:
    clock = ClockModel(ClockConfig())
    fsw = FlightSoftware(InertialSensor.leader(InertialConfig(), flight.leader_position, clock))
    three = [RangeMeasurement(s, 0, 0, Instant(10**9 * s), (0.0, 0.0, float(s))) for s in (2, 3, 4)]
    out = fsw.solve(0, three)
    assert out.fix is None and out.members_heard == 3
    assert fsw.solve(0, []).members_heard == 0
