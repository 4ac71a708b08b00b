"""The devices' configurations: clocks, the radio, the sensors, the members' navigation.

Each is a table of the scenario file (docs/SCENARIOS.md), loaded by
the scenario loader (emulator.plan.scenario) and consumed here, in
emulator/devices/. Units: seconds, metres, dB; frequencies in MHz.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from emulator.models.inertial import InertialConfig
from emulator.truth.config import ConfigError, non_negative, positive
from protocol.ranging import RangingMode

__all__ = [
    "MAX_DRIFT",
    "TCXO_H0",
    "TCXO_H_MINUS2",
    "BaroConfig",
    "ClockConfig",
    "NavigationConfig",
    "RadioConfig",
    "RangingConfig",
    "SensorsConfig",
]

#: Fractional frequency offsets beyond this are not a clock (1e-3 = 1000 ppm).
MAX_DRIFT = 1e-3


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

    #: constant offset from true time (2.5 us is a bias b of 749.5 m)
    offset_s: float = 0.0
    #: fractional frequency offset (1e-6 is 1 ppm; b then moves 300 m/s)
    drift: float = 0.0
    #: white timing noise of a reading, 1-sigma
    noise_s: float = 0.0
    #: "tcxo": the two-state phase and frequency random walk of a TCXO (h0, h_minus2)
    oscillator: Literal["ideal", "tcxo"] = "ideal"
    #: white frequency noise, Allan h0 (none: 2e-21 for a tcxo, 0 for ideal)
    h0: float | None = None
    #: random-walk frequency noise, Allan h-2 (none: 2e-20 for a tcxo, 0 for ideal)
    h_minus2: float | None = None

    def __post_init__(self) -> None:
        non_negative(self, "noise_s")
        if not abs(self.drift) < MAX_DRIFT:
            raise ConfigError("", "drift", f"expected |drift| < 1e-3, got {self.drift}")
        non_negative(self, "h0", "h_minus2")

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

    #: carrier frequency (the Friis path loss of every link and of a jammer)
    frequency_mhz: float = 2400.0
    #: each UAV's transmit power
    tx_power_dbm: float = 40.0
    #: receiver bandwidth (thermal noise kTB)
    bandwidth_mhz: float = 10.0
    #: receiver noise figure
    noise_figure_db: float = 5.0
    #: coherent integration of the ranging preamble (the processing gain B * T)
    integration_us: float = 100.0
    #: data rate of a beacon (its packet error rate at a given SINR)
    bit_rate_kbps: float = 1000.0
    #: bits of a beacon datagram (a jammed packet is lost when any bit is)
    packet_bits: int = 1200
    #: timing-noise floor of the receiver (1-sigma), ps: 33 ps is 1 cm
    timing_floor_ps: float = 33.0

    def __post_init__(self) -> None:
        positive(self, "frequency_mhz", "bandwidth_mhz", "integration_us", "bit_rate_kbps")
        if self.packet_bits < 1:
            raise ConfigError("", "packet_bits", f"expected >= 1, got {self.packet_bits}")
        non_negative(self, "timing_floor_ps")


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
        positive(self, "sigma_m")
        non_negative(self, "walk_m_per_sqrt_s")


@dataclass(frozen=True)
class RangingConfig:
    """How the leader ranges: ``one_way`` (the paper's pseudo-ranges, clock bias unknown)
    or ``two_way`` (the leader's beacon and the members' replies: round-trip ranges by
    asymmetric double-sided two-way ranging, no bias; needs ``[fix] method = "wls_baro"``
    or ``"ekf"``); ``both``: two-way ranges for the position and, from the one-way
    pseudo-ranges of the same beacons, the leader's clock bias and drift (the
    difference of the two cancels the members' navigation error), which also
    exposes a meaconer (a delayed signal moves the one-way range twice as much)."""

    #: "one_way" (the paper's), "two_way" or "both" (the class docstring above)
    mode: RangingMode = RangingMode.ONE_WAY


@dataclass(frozen=True)
class SensorsConfig:
    """The leader's own sensors."""

    baro: BaroConfig = field(default_factory=BaroConfig)
    inertial: InertialConfig = field(default_factory=InertialConfig)


@dataclass(frozen=True)
class NavigationConfig:
    """The members' navigation error: k * N(0, 1) per ECEF axis (paper eq. (34)-(41))."""

    #: the members' reported-position error: k * N(0, 1) m per ECEF axis (eq. (34)-(41))
    k: float = 0.0
    #: "fixed": one draw per member for the whole flight; "white": a new draw every frame
    model: Literal["fixed", "white"] = "fixed"
    #: each member's own estimator from the ranges to the other members: a cooperative
    #: method of the registry that a member can fly ("coop_ci": emulator.coop.ci,
    #: or a plug-in's); "none": a denied member dead-reckons. Checked by the scenario.
    cooperative: str = "none"

    def __post_init__(self) -> None:
        if not self.k >= 0.0:
            raise ConfigError("", "k", f"expected k >= 0, got {self.k}")
