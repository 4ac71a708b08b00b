"""The scenario: formation, flight plan, TDMA, clocks, radio, navigation, fix, faults.

A scenario is one TOML file loaded into frozen dataclasses; see README,
"Scenario format". ``scenarios/paper.toml`` is the seed paper's flight
(Tables 1 and 2).

Units: metres, seconds, degrees; ECEF coordinates in the file are in km as
the paper prints them (``*_ecef_km``).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from emulator.truth.config import ConfigError, build, read_extended, read_toml
from emulator.truth.formation import FormationConfig, expand
from emulator.truth.geodesy import ecef2geodetic
from emulator.truth.portable import norm
from protocol.ports import MAX_SYSID
from protocol.ranging import RangingMode

F64 = NDArray[np.float64]

__all__ = [
    "DEFAULT_SCENARIO",
    "BaroConfig",
    "ClockConfig",
    "FaultConfig",
    "FixConfig",
    "FlightConfig",
    "InertialConfig",
    "NavigationConfig",
    "RadioConfig",
    "RangingConfig",
    "Scenario",
    "SecurityConfig",
    "SensorsConfig",
    "TdmaConfig",
    "TurnConfig",
    "UavConfig",
    "load_scenario",
    "shipped_scenarios",
]

#: The seed paper's flight, shipped with the package.
# a wheel installs unpacked, so the resource is a file on disk
DEFAULT_SCENARIO = Path(str(importlib.resources.files("emulator.scenarios") / "paper.toml"))

#: Files beside the scenarios that are not scenarios (the reference digests).
NOT_SCENARIOS = frozenset({"digests.toml"})


def shipped_scenarios() -> list[str]:
    """The file names of the scenarios shipped with the package, sorted."""
    return sorted(
        p.name for p in DEFAULT_SCENARIO.parent.glob("*.toml") if p.name not in NOT_SCENARIOS
    )


MIN_MEMBER_DISTANCE_M = 300.0
#: A member's start point without ``offset_m`` flies at the leader's height: its own
#: may differ by this much, m (the paper prints its points to the metre).
START_HEIGHT_SLACK_M = 5.0
#: Heights a scenario may fly at, m (below the Dead Sea to above any UAV's ceiling).
HEIGHT_RANGE_M = (-500.0, 30_000.0)
#: A start point's distance from the Earth's centre, km: near the surface.
SURFACE_RADIUS_KM = (6300.0, 6450.0)
#: Fractional frequency offsets beyond this are not a clock (1e-3 = 1000 ppm).
MAX_DRIFT = 1e-3
#: Fault indices salt the channel's random streams below 100 (devices/streams.py).
MAX_FAULTS = 99
MAX_MEMBER_DISTANCE_M = 20000.0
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
        if not HEIGHT_RANGE_M[0] < self.height_m < HEIGHT_RANGE_M[1]:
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


#: Allan parameters of a TCXO (Brown & Hwang, Introduction to Random Signals
#: and Applied Kalman Filtering, table 9.2): white frequency h0, random-walk
#: frequency h-2.
TCXO_H0 = 2e-21
TCXO_H_MINUS2 = 2e-20


@dataclass(frozen=True)
class ClockConfig:
    """A clock: local = true + offset_s + drift * true + oscillator phase + N(0, noise_s^2).

    ``oscillator = "tcxo"`` adds the two-state (phase, frequency) random
    process with Allan parameters h0 and h_minus2 (TCXO values unless given).
    """

    offset_s: float = 0.0
    #: fractional frequency offset (1e-6 is 1 ppm; b then moves 300 m/s)
    drift: float = 0.0
    noise_s: float = 0.0
    oscillator: Literal["ideal", "tcxo"] = "ideal"
    h0: float | None = None
    h_minus2: float | None = None

    def __post_init__(self) -> None:
        if not self.noise_s >= 0.0:
            raise ConfigError("", "noise_s", f"expected >= 0, got {self.noise_s}")
        if not abs(self.drift) < MAX_DRIFT:
            raise ConfigError("", "drift", f"expected |drift| < 1e-3, got {self.drift}")
        for name in ("h0", "h_minus2"):
            v = getattr(self, name)
            if v is not None and not v >= 0.0:
                raise ConfigError("", name, f"expected >= 0, got {v}")

    @property
    def allan(self) -> tuple[float, float]:
        """(h0, h-2) in force: zero for an ideal oscillator."""
        if self.oscillator == "ideal":
            return (self.h0 or 0.0, self.h_minus2 or 0.0)
        h0 = TCXO_H0 if self.h0 is None else self.h0
        hm2 = TCXO_H_MINUS2 if self.h_minus2 is None else self.h_minus2
        return (h0, hm2)


@dataclass(frozen=True)
class RadioConfig:
    """The ranging radio's link budget (used where a jammer is active)."""

    frequency_mhz: float = 2400.0
    tx_power_dbm: float = 40.0
    bandwidth_mhz: float = 10.0
    noise_figure_db: float = 5.0
    #: coherent integration of the ranging preamble (the processing gain B * T)
    integration_us: float = 100.0
    bit_rate_kbps: float = 1000.0
    packet_bits: int = 1200
    #: timing-noise floor of the receiver (1-sigma), ps: 33 ps is 1 cm
    timing_floor_ps: float = 33.0

    def __post_init__(self) -> None:
        for name in ("frequency_mhz", "bandwidth_mhz", "integration_us", "bit_rate_kbps"):
            if not getattr(self, name) > 0.0:
                raise ConfigError("", name, f"expected > 0, got {getattr(self, name)}")
        if self.packet_bits < 1:
            raise ConfigError("", "packet_bits", f"expected >= 1, got {self.packet_bits}")
        if not self.timing_floor_ps >= 0.0:
            raise ConfigError("", "timing_floor_ps", f"expected >= 0, got {self.timing_floor_ps}")


FaultKind = Literal[
    "jammer",
    "loss",
    "burst_loss",
    "range_noise",
    "off",
    "clock_step",
    "clock_ppm",
    "clock_ramp",
    "member_clock",
    "false_position",
    "meaconer",
]

_REQUIRED: dict[str, tuple[str, ...]] = {
    "jammer": ("power_dbm",),
    "loss": ("probability",),
    "burst_loss": (),
    "range_noise": ("sigma_m",),
    "off": (),
    "clock_step": ("step_s",),
    "clock_ppm": ("ppm",),
    "clock_ramp": ("ppm_per_s",),
    "member_clock": ("ppm",),
    "false_position": (),
    "meaconer": ("delay_ns",),
}


@dataclass(frozen=True)
class FaultConfig:
    """One `[[faults]]` entry: a kind, a window of sim time and its parameters.

    ``sysids`` names the members whose links (or clocks) it touches; empty
    means every member. Clock faults other than ``member_clock`` act on the
    leader's clock.
    """

    kind: FaultKind
    start_s: float = 0.0
    end_s: float = 1.0e9
    sysids: tuple[int, ...] = ()
    # jammer: a fixed position or a carrier UAV, its EIRP and bandwidth
    position_ecef_km: tuple[float, float, float] | None = None
    carrier_sysid: int | None = None
    power_dbm: float | None = None
    bandwidth_mhz: float = 20.0
    # loss: independent per beacon
    probability: float | None = None
    # burst_loss: Gilbert-Elliott two-state channel, stepped once a frame
    p_good_bad: float = 0.05
    p_bad_good: float = 0.3
    loss_good: float = 0.0
    loss_bad: float = 0.9
    # range_noise: added to each range, 1 sigma
    sigma_m: float | None = None
    # clocks
    step_s: float | None = None
    ppm: float | None = None
    ppm_per_s: float | None = None
    # false_position: the member reports its position moved by offset_m + ramp_mps * (t - start)
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ramp_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # meaconer: the member's ranging signal rebroadcast late (a range bias of c * delay)
    delay_ns: float | None = None

    def __post_init__(self) -> None:
        if not self.end_s > self.start_s:
            raise ConfigError(
                "", "end_s", f"expected end_s > start_s ({self.start_s}), got {self.end_s}"
            )
        for name in _REQUIRED[self.kind]:
            if getattr(self, name) is None:
                raise ConfigError("", name, f"missing key (a {self.kind} fault needs it)")
        for name in ("probability", "p_good_bad", "p_bad_good", "loss_good", "loss_bad"):
            v = getattr(self, name)
            if v is not None and not 0.0 <= v <= 1.0:
                raise ConfigError("", name, f"expected a probability in [0, 1], got {v}")
        if self.sigma_m is not None and not self.sigma_m >= 0.0:
            raise ConfigError("", "sigma_m", f"expected >= 0, got {self.sigma_m}")
        if not self.bandwidth_mhz > 0.0:
            raise ConfigError("", "bandwidth_mhz", f"expected > 0, got {self.bandwidth_mhz}")
        if self.kind == "jammer" and (self.position_ecef_km is None) == (
            self.carrier_sysid is None
        ):
            raise ConfigError(
                "",
                "position_ecef_km",
                "a jammer needs exactly one of position_ecef_km, carrier_sysid",
            )
        if self.kind in ("member_clock", "false_position", "meaconer") and not self.sysids:
            raise ConfigError("", "sysids", f"a {self.kind} fault names its members")
        if self.kind == "false_position" and not any((*self.offset_m, *self.ramp_mps)):
            raise ConfigError("", "offset_m", "a false_position fault needs offset_m or ramp_mps")
        if self.delay_ns is not None and not self.delay_ns >= 0.0:
            raise ConfigError("", "delay_ns", f"expected >= 0, got {self.delay_ns}")

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.end_s

    def touches(self, sysid: int) -> bool:
        return not self.sysids or sysid in self.sysids

    def position_offset_m(self, t_s: float) -> F64:
        """A false_position fault's offset (3,) ECEF m at sim time t (0 outside its window)."""
        if not self.active(t_s):
            return np.zeros(3)
        return np.asarray(self.offset_m) + np.asarray(self.ramp_mps) * (t_s - self.start_s)


@dataclass(frozen=True)
class BaroConfig:
    """The leader's barometric altimeter (read by methods that use a height: ``wls_baro``)."""

    #: white noise of a reading, 1-sigma, m
    sigma_m: float = 1.0
    #: constant bias, m
    bias_m: float = 0.0
    #: bias random walk, m per sqrt(s)
    walk_m_per_sqrt_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.sigma_m > 0.0:
            raise ConfigError("", "sigma_m", f"expected > 0, got {self.sigma_m}")
        if not self.walk_m_per_sqrt_s >= 0.0:
            raise ConfigError(
                "", "walk_m_per_sqrt_s", f"expected >= 0, got {self.walk_m_per_sqrt_s}"
            )


@dataclass(frozen=True)
class RangingConfig:
    """How the leader ranges: ``one_way`` (the paper's pseudo-ranges, clock bias unknown)
    or ``two_way`` (the leader's beacon and the members' replies: round-trip ranges by
    asymmetric double-sided two-way ranging, no bias; needs ``[fix] method = "wls_baro"``
    or ``"ekf"``); ``both``: two-way ranges for the position and, from the one-way
    pseudo-ranges of the same beacons, the leader's clock bias and drift (the
    difference of the two cancels the members' navigation error), which also
    exposes a meaconer (a delayed signal moves the one-way range twice as much)."""

    mode: Literal["one_way", "two_way", "both"] = "one_way"

    @property
    def kind(self) -> RangingMode:
        return RangingMode(self.mode)


@dataclass(frozen=True)
class InertialConfig:
    """The leader's inertial velocity: truth + bias + white noise, per ECEF axis.

    The bias is a first-order Gauss-Markov process (standard deviation
    ``bias_sigma_mps``, correlation time ``bias_tau_s``): the slowly wandering
    velocity error of an inertial unit aided by air data. All zero (the
    default) is exact dead reckoning, the special case the snapshot fix's
    epoch alignment has always used.
    """

    #: white noise of a velocity reading, 1-sigma per axis, m/s
    velocity_sigma_mps: float = 0.0
    #: bias instability, 1-sigma per axis, m/s
    bias_sigma_mps: float = 0.0
    #: the bias's correlation time, s
    bias_tau_s: float = 300.0

    def __post_init__(self) -> None:
        for name in ("velocity_sigma_mps", "bias_sigma_mps"):
            if not getattr(self, name) >= 0.0:
                raise ConfigError("", name, f"expected >= 0, got {getattr(self, name)}")
        if not self.bias_tau_s > 0.0:
            raise ConfigError("", "bias_tau_s", f"expected > 0, got {self.bias_tau_s}")


@dataclass(frozen=True)
class SensorsConfig:
    """The leader's own sensors."""

    baro: BaroConfig = field(default_factory=BaroConfig)
    inertial: InertialConfig = field(default_factory=InertialConfig)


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

    #: a method of emulator.fix.registry (checked there, with the ranging mode, when
    #: the run is planned: emulator.node.config), or a plug-in "package.module:Class"
    method: str = "closed_form"
    #: bring the frame's ranges to one epoch with the leader's own motion
    align: bool = True
    #: correct the ranges for the bias rate estimated from the last fixes
    bias_rate: Literal["estimate", "off"] = "estimate"
    #: the residual test and exclusion of one member (wls_baro), the innovation gate (ekf)
    integrity: bool = True
    #: the false-alarm probability of that test, per fix (per range for the gate)
    false_alarm: float = 1e-3
    #: a plug-in's own table: the keyword arguments it is built with
    options: Mapping[str, object] = field(default_factory=lambda: MappingProxyType({}))

    def __post_init__(self) -> None:
        if not 0.0 < self.false_alarm < 1.0:
            raise ConfigError(
                "", "false_alarm", f"expected a probability in (0, 1), got {self.false_alarm}"
            )


@dataclass(frozen=True)
class SecurityConfig:
    """MAVLink 2 signing of every frame of the run (README, "Signing")."""

    #: a key file (64 hex characters, or a passphrase); relative to the scenario file
    signing_key_file: str | None = None


@dataclass(frozen=True)
class RunConfig:
    """How the processes of a run over UDP keep time (docs/LOCKSTEP.md)."""

    #: sim time advanced by the lockstep clock's grants, not by the wall clock
    lockstep: bool = False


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
    radio: RadioConfig = field(default_factory=RadioConfig)
    faults: tuple[FaultConfig, ...] = field(default=())
    security: SecurityConfig = field(default_factory=SecurityConfig)
    sensors: SensorsConfig = field(default_factory=SensorsConfig)
    ranging: RangingConfig = field(default_factory=RangingConfig)
    run: RunConfig = field(default_factory=RunConfig)
    #: the pattern that made ``members`` (emulator/truth/formation.py), if one did
    formation: FormationConfig | None = None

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
        if len(self.faults) > MAX_FAULTS:
            raise ConfigError("", "faults", f"at most {MAX_FAULTS} faults, got {len(self.faults)}")
        for i, fault in enumerate(self.faults):
            for s in (*fault.sysids, *((fault.carrier_sysid,) if fault.carrier_sysid else ())):
                if s not in sysids:
                    raise ConfigError(
                        "", f"faults[{i}].sysids", f"sysid {s} is not in the scenario {sysids}"
                    )
        lead = self.leader.start_ecef_m
        h_lead = float(ecef2geodetic(lead)[2])
        for i, m in enumerate(self.members):
            d = float(norm(m.start_ecef_m - lead))
            # (a millimetre of slack: a generated member at exactly the limit rounds)
            if not MIN_MEMBER_DISTANCE_M - 1e-3 <= d <= MAX_MEMBER_DISTANCE_M + 1e-3:
                raise ConfigError(
                    "",
                    f"members[{i}].start_ecef_km",
                    f"member {m.name} (sysid {m.sysid}) is {d:.1f} m from the leader; "
                    f"expected {MIN_MEMBER_DISTANCE_M:.0f}-{MAX_MEMBER_DISTANCE_M:.0f} m",
                )
            up = float(ecef2geodetic(m.start_ecef_m)[2]) - h_lead
            if m.offset_m is None and abs(up) > START_HEIGHT_SLACK_M:
                raise ConfigError(
                    "",
                    f"members[{i}].start_ecef_km",
                    f"member {m.name} (sysid {m.sysid}) starts {up:+.1f} m from the leader's "
                    "height, but without offset_m a member flies at the leader's height; "
                    "give offset_m = [along, right, up] (m) to fly it there",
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
    p = Path(DEFAULT_SCENARIO if path is None else path)
    table = expand(read_extended(p), str(p), own=read_toml(p))
    scenario = build(Scenario, table, source=str(p))
    key = scenario.security.signing_key_file
    if key is not None and not Path(key).is_absolute():
        security = SecurityConfig(signing_key_file=str(p.resolve().parent / key))
        scenario = dataclasses.replace(scenario, security=security)
    return scenario
