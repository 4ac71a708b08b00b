"""The flight's plan: the UAVs and their Table 1/2 points, the straight legs and turns.

Consumed by the formation flight (emulator.truth.trajectory); part of the
scenario file (docs/SCENARIOS.md). Units: metres, seconds, degrees;
ECEF coordinates in km as the paper prints them (``*_ecef_km``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from emulator.truth.config import ConfigError
from emulator.truth.formation import FormationConfig
from protocol.ports import MAX_SYSID

__all__ = [
    "HEIGHT_RANGE_M",
    "SURFACE_RADIUS_KM",
    "FlightConfig",
    "FlightPlan",
    "TurnConfig",
    "UavConfig",
]

#: Heights a scenario may fly at, m (below the Dead Sea to above any UAV's ceiling).
HEIGHT_RANGE_M = (-500.0, 30_000.0)
#: A start point's distance from the Earth's centre, km: near the surface.
SURFACE_RADIUS_KM = (6300.0, 6450.0)


@dataclass(frozen=True)
class UavConfig:
    """One UAV of the formation: its MAVLink sysid and its Table 1/2 points."""

    #: its MAVLink system id, 1..255 (the leader is usually 1)
    sysid: int
    #: a label (the paper's ZP_V, ZP_1 ...)
    name: str
    #: Table 1: where it starts, WGS-84 ECEF
    start_ecef_km: tuple[float, float, float]
    #: The paper's Table 2 point: informative, compared with the model, not forced.
    end_ecef_km: tuple[float, float, float] | None = None
    #: The paper's WGS 84 coordinates of the Table 2 point [lat, lon] in degrees.
    end_latlon_deg: tuple[float, float] | None = None
    #: (along-track, right-track, up) m from the leader, held all flight; without it,
    #: the start point's horizontal offset at the leader's height (the paper's way)
    offset_m: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.sysid <= MAX_SYSID:
            raise ConfigError("", "sysid", f"expected 1..255, got {self.sysid}")
        r = math.dist(self.start_ecef_km, (0.0, 0.0, 0.0))
        if not SURFACE_RADIUS_KM[0] < r < SURFACE_RADIUS_KM[1]:
            raise ConfigError(
                "", "start_ecef_km", f"expected a point near the Earth's surface, |r| = {r:.1f} km"
            )

    @property
    def start_ecef_m(self) -> np.ndarray:
        return np.asarray(self.start_ecef_km, dtype=float) * 1e3


@dataclass(frozen=True)
class TurnConfig:
    """A coordinated, constant-height turn of the leader (the formation follows)."""

    #: which way the leader turns
    direction: Literal["left", "right"]
    #: heading change, > 0
    angle_deg: float
    #: turn radius, > 0 (bank 30 degrees at 86.1 m/s: about 1.3 km)
    radius_m: float
    #: Roll-in and roll-out time: the curvature ramps linearly over it, so that
    #: the members' velocities stay continuous (a rigid formation cannot start
    #: rotating instantly).
    roll_s: float = 3.0

    def __post_init__(self) -> None:
        if not self.angle_deg > 0.0:
            raise ConfigError("", "angle_deg", f"expected > 0, got {self.angle_deg}")
        if not self.radius_m > 0.0:
            raise ConfigError("", "radius_m", f"expected > 0, got {self.radius_m}")
        if not self.roll_s >= 0.0:
            raise ConfigError("", "roll_s", f"expected >= 0, got {self.roll_s}")


@dataclass(frozen=True)
class FlightConfig:
    #: the leader's ground speed
    speed_mps: float
    #: above the WGS-84 ellipsoid
    height_m: float
    #: "geodesic": constant height above the ellipsoid along the geodesic
    #: (default); "ecef_chord": the paper's eq. (1)-(2), a straight ECEF line.
    straight: Literal["geodesic", "ecef_chord"] = "geodesic"

    def __post_init__(self) -> None:
        if not self.speed_mps > 0.0:
            raise ConfigError("", "speed_mps", f"expected a positive speed, got {self.speed_mps}")
        if not HEIGHT_RANGE_M[0] < self.height_m < HEIGHT_RANGE_M[1]:
            raise ConfigError("", "height_m", f"expected -500..30000 m, got {self.height_m}")


class FlightPlan(Protocol):
    """What the formation flight reads of a scenario (emulator.plan.scenario.Scenario)."""

    @property
    def name(self) -> str: ...
    @property
    def flight(self) -> FlightConfig: ...
    @property
    def leader(self) -> UavConfig: ...
    @property
    def members(self) -> tuple[UavConfig, ...]: ...
    @property
    def turns(self) -> tuple[TurnConfig, ...]: ...
    @property
    def formation(self) -> FormationConfig | None: ...
    @property
    def uavs(self) -> tuple[UavConfig, ...]: ...
    @property
    def sysids(self) -> tuple[int, ...]: ...
