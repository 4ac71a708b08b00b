"""The scenario: formation, flight plan and (later) radio, clocks and faults.

A scenario is one TOML file loaded into frozen dataclasses; see README,
"Scenario format". ``scenarios/paper.toml`` is the seed paper's flight
(Tables 1 and 2).

Units: metres, seconds, degrees; ECEF coordinates in the file are in km as
the paper prints them (``*_ecef_km``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import pymap3d

from emulator.config import ConfigError, load_toml

__all__ = [
    "DEFAULT_SCENARIO",
    "FlightConfig",
    "Scenario",
    "TurnConfig",
    "UavConfig",
    "load_scenario",
]

#: The seed paper's flight, shipped with the package.
DEFAULT_SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper.toml"

MIN_MEMBER_DISTANCE_M = 300.0
MAX_MEMBER_DISTANCE_M = 1000.0
MIN_MEMBERS = 4


@dataclass(frozen=True)
class UavConfig:
    """One UAV of the formation: its MAVLink sysid and its Table 1/2 points."""

    sysid: int
    name: str
    start_ecef_km: tuple[float, float, float]
    #: The paper's Table 2 point: informative, compared with the model, not forced.
    end_ecef_km: tuple[float, float, float] | None = None
    #: The paper's WGS 84 coordinates of the Table 2 point [lat, lon] in degrees.
    end_latlon_deg: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.sysid <= 255:
            raise ConfigError("", "sysid", f"expected 1..255, got {self.sysid}")
        r = math.dist(self.start_ecef_km, (0.0, 0.0, 0.0))
        if not 6300.0 < r < 6450.0:
            raise ConfigError(
                "", "start_ecef_km", f"expected a point near the Earth's surface, |r| = {r:.1f} km"
            )

    @property
    def start_ecef_m(self) -> np.ndarray:
        return np.asarray(self.start_ecef_km, dtype=float) * 1e3


@dataclass(frozen=True)
class TurnConfig:
    """A coordinated, constant-height turn of the leader (the formation follows)."""

    direction: Literal["left", "right"]
    angle_deg: float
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
    speed_mps: float
    height_m: float
    #: "geodesic": constant height above the ellipsoid along the geodesic
    #: (default); "ecef_chord": the paper's eq. (1)-(2), a straight ECEF line.
    straight: Literal["geodesic", "ecef_chord"] = "geodesic"

    def __post_init__(self) -> None:
        if not self.speed_mps > 0.0:
            raise ConfigError("", "speed_mps", f"expected a positive speed, got {self.speed_mps}")
        if not -500.0 < self.height_m < 30_000.0:
            raise ConfigError("", "height_m", f"expected -500..30000 m, got {self.height_m}")


@dataclass(frozen=True)
class Scenario:
    name: str
    flight: FlightConfig
    leader: UavConfig
    members: tuple[UavConfig, ...]
    turns: tuple[TurnConfig, ...] = field(default=())
    seed: int = 0

    def __post_init__(self) -> None:
        if len(self.members) < MIN_MEMBERS:
            raise ConfigError(
                "",
                "members",
                f"expected at least {MIN_MEMBERS} members for a fix, got {len(self.members)}",
            )
        sysids = [self.leader.sysid, *(m.sysid for m in self.members)]
        if len(set(sysids)) != len(sysids):
            raise ConfigError("", "members", f"sysids must be unique, got {sysids}")
        lead = self.leader.start_ecef_m
        for i, m in enumerate(self.members):
            d = float(np.linalg.norm(m.start_ecef_m - lead))
            if not MIN_MEMBER_DISTANCE_M <= d <= MAX_MEMBER_DISTANCE_M:
                raise ConfigError(
                    "",
                    f"members[{i}].start_ecef_km",
                    f"member {m.name} (sysid {m.sysid}) is {d:.1f} m from the leader; "
                    f"expected {MIN_MEMBER_DISTANCE_M:.0f}-{MAX_MEMBER_DISTANCE_M:.0f} m",
                )

    @property
    def uavs(self) -> tuple[UavConfig, ...]:
        """Leader first, then the members in file order."""
        return (self.leader, *self.members)

    @property
    def sysids(self) -> tuple[int, ...]:
        return tuple(u.sysid for u in self.uavs)


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load a scenario TOML file (default: the paper's flight)."""
    return load_toml(Scenario, DEFAULT_SCENARIO if path is None else path)


def start_geodetic(uav: UavConfig) -> tuple[float, float, float]:
    """Geodetic latitude, longitude (deg) and height (m) of a UAV's start point."""
    x, y, z = uav.start_ecef_m
    lat, lon, h = pymap3d.ecef2geodetic(x, y, z)
    return float(lat), float(lon), float(h)
