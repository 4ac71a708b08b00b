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
    "ClockConfig",
    "FixConfig",
    "FlightConfig",
    "NavigationConfig",
    "Scenario",
    "TdmaConfig",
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
class TdmaConfig:
    """The TDMA frame: slot 0 is the leader's, slots 1..n the members'."""

    frame_ms: float = 100.0
    slot_ms: float = 20.0
    guard_ms: float = 1.0

    def __post_init__(self) -> None:
        for name in ("frame_ms", "slot_ms"):
            if not getattr(self, name) > 0.0:
                raise ConfigError("", name, f"expected > 0, got {getattr(self, name)}")
        if not 0.0 <= self.guard_ms < self.slot_ms:
            raise ConfigError(
                "", "guard_ms", f"expected 0 <= guard_ms < slot_ms, got {self.guard_ms}"
            )


@dataclass(frozen=True)
class ClockConfig:
    """A clock: local = true + offset_s + drift * true + N(0, noise_s^2)."""

    offset_s: float = 0.0
    #: fractional frequency offset (1e-6 is 1 ppm; b then moves 300 m/s)
    drift: float = 0.0
    noise_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.noise_s >= 0.0:
            raise ConfigError("", "noise_s", f"expected >= 0, got {self.noise_s}")
        if not abs(self.drift) < 1e-3:
            raise ConfigError("", "drift", f"expected |drift| < 1e-3, got {self.drift}")


@dataclass(frozen=True)
class NavigationConfig:
    """The members' navigation error: k * N(0, 1) per ECEF axis (paper eq. (34)-(41))."""

    k: float = 0.0
    model: Literal["fixed", "white"] = "fixed"

    def __post_init__(self) -> None:
        if not self.k >= 0.0:
            raise ConfigError("", "k", f"expected k >= 0, got {self.k}")


@dataclass(frozen=True)
class FixConfig:
    """The leader's flight software."""

    method: Literal["paper", "closed_form", "wls"] = "wls"
    #: bring the frame's ranges to one epoch with the leader's own motion
    align: bool = True
    #: correct the ranges for the bias rate estimated from the last fixes
    bias_rate: Literal["estimate", "off"] = "estimate"


@dataclass(frozen=True)
class Scenario:
    name: str
    flight: FlightConfig
    leader: UavConfig
    members: tuple[UavConfig, ...]
    turns: tuple[TurnConfig, ...] = field(default=())
    seed: int = 0
    tdma: TdmaConfig = field(default_factory=TdmaConfig)
    leader_clock: ClockConfig = field(default_factory=ClockConfig)
    navigation: NavigationConfig = field(default_factory=NavigationConfig)
    fix: FixConfig = field(default_factory=FixConfig)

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
        slots = len(sysids)
        if slots * self.tdma.slot_ms > self.tdma.frame_ms:
            raise ConfigError(
                "",
                "tdma.slot_ms",
                f"{slots} slots of {self.tdma.slot_ms} ms do not fit in a "
                f"{self.tdma.frame_ms} ms frame",
            )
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
