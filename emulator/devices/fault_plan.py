"""The scenario's faults: one small frozen dataclass per kind, in one registry.

A ``[[faults]]`` table names its ``kind``; :data:`FAULTS` maps each kind to
its class, which holds that kind's parameters and checks them. The scenario
loader builds the class the kind names (an unknown kind is an error listing
the kinds), the devices and nodes that inject a fault ask ``isinstance``, and
docs/FAULTS.md's table is :func:`markdown_table` (a test keeps them equal).

Every fault has a window of sim time ``[start_s, end_s)`` and the members it
touches (``sysids``; empty: every member).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from emulator.truth.config import ConfigError

__all__ = [
    "FAULTS",
    "MAX_FAULTS",
    "BurstLoss",
    "ClockPpm",
    "ClockRamp",
    "ClockStep",
    "FalsePosition",
    "Fault",
    "GnssJammer",
    "Jammer",
    "LeaderClockFault",
    "Loss",
    "Meaconer",
    "MemberClock",
    "Off",
    "RangeNoise",
    "markdown_table",
]

F64 = NDArray[np.float64]

#: Fault indices salt the channel's random streams below 100 (devices/streams.py).
MAX_FAULTS = 99
NEVER_S = 1.0e9


def _probability(name: str, v: float) -> None:
    if not 0.0 <= v <= 1.0:
        raise ConfigError("", name, f"expected a probability in [0, 1], got {v}")


def _at_least(name: str, v: float, low: float = 0.0) -> None:
    if not v >= low:
        raise ConfigError("", name, f"expected >= {low:g}, got {v}")


@dataclass(frozen=True, kw_only=True)
class Fault:
    """What every fault has: its window of sim time and the members it touches."""

    #: the ``kind`` of the scenario file; what it acts on; one line for the docs
    kind: ClassVar[str] = ""
    acts_on: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    #: whether it must name its members
    names_members: ClassVar[bool] = False

    start_s: float = 0.0
    end_s: float = NEVER_S
    sysids: tuple[int, ...] = ()

    #: the scenario loader builds the class a table's ``kind`` names (emulator.truth.config)
    variant_tag: ClassVar[str] = "kind"

    @classmethod
    def variants(cls) -> Mapping[str, type[Fault]]:
        return FAULTS

    def __post_init__(self) -> None:
        if not self.end_s > self.start_s:
            raise ConfigError(
                "", "end_s", f"expected end_s > start_s ({self.start_s}), got {self.end_s}"
            )
        if self.names_members and not self.sysids:
            raise ConfigError("", "sysids", f"a {self.kind} fault names its members")

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.end_s

    def touches(self, sysid: int) -> bool:
        return not self.sysids or sysid in self.sysids

    @property
    def carriers(self) -> tuple[int, ...]:
        """The UAVs it names besides ``sysids`` (a jammer's carrier)."""
        return ()


@dataclass(frozen=True, kw_only=True)
class Jammer(Fault):
    """A jammer at a fixed point or carried by a UAV: SINR, timing noise, packet loss."""

    kind: ClassVar[str] = "jammer"
    acts_on: ClassVar[str] = "every member's link to the leader"
    summary: ClassVar[str] = (
        "EIRP power_dbm over bandwidth_mhz, at position_ecef_km or on carrier_sysid"
    )

    power_dbm: float
    position_ecef_km: tuple[float, float, float] | None = None
    carrier_sysid: int | None = None
    bandwidth_mhz: float = 20.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _at_least("bandwidth_mhz", self.bandwidth_mhz, 1e-12)
        if (self.position_ecef_km is None) == (self.carrier_sysid is None):
            raise ConfigError(
                "",
                "position_ecef_km",
                "a jammer needs exactly one of position_ecef_km, carrier_sysid",
            )

    @property
    def carriers(self) -> tuple[int, ...]:
        return () if self.carrier_sysid is None else (self.carrier_sysid,)


@dataclass(frozen=True, kw_only=True)
class Loss(Fault):
    kind: ClassVar[str] = "loss"
    acts_on: ClassVar[str] = "the members' links"
    summary: ClassVar[str] = "each beacon lost with probability"

    probability: float

    def __post_init__(self) -> None:
        super().__post_init__()
        _probability("probability", self.probability)


@dataclass(frozen=True, kw_only=True)
class BurstLoss(Fault):
    kind: ClassVar[str] = "burst_loss"
    acts_on: ClassVar[str] = "the members' links"
    summary: ClassVar[str] = "Gilbert-Elliott: good/bad states stepped once a frame"

    p_good_bad: float = 0.05
    p_bad_good: float = 0.3
    loss_good: float = 0.0
    loss_bad: float = 0.9

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("p_good_bad", "p_bad_good", "loss_good", "loss_bad"):
            _probability(name, getattr(self, name))


@dataclass(frozen=True, kw_only=True)
class RangeNoise(Fault):
    kind: ClassVar[str] = "range_noise"
    acts_on: ClassVar[str] = "the members' ranges"
    summary: ClassVar[str] = "white noise sigma_m added to each range"

    sigma_m: float

    def __post_init__(self) -> None:
        super().__post_init__()
        _at_least("sigma_m", self.sigma_m)


@dataclass(frozen=True, kw_only=True)
class Off(Fault):
    kind: ClassVar[str] = "off"
    acts_on: ClassVar[str] = "a member's transmitter"
    summary: ClassVar[str] = "the member stops sending, and comes back at end_s"


@dataclass(frozen=True, kw_only=True)
class LeaderClockFault(Fault):
    """The faults that act on the leader's clock."""

    acts_on: ClassVar[str] = "the leader's clock"


@dataclass(frozen=True, kw_only=True)
class ClockStep(LeaderClockFault):
    kind: ClassVar[str] = "clock_step"
    summary: ClassVar[str] = "the clock jumps by step_s"

    step_s: float


@dataclass(frozen=True, kw_only=True)
class ClockPpm(LeaderClockFault):
    kind: ClassVar[str] = "clock_ppm"
    summary: ClassVar[str] = "the clock runs ppm fast over the window"

    ppm: float


@dataclass(frozen=True, kw_only=True)
class ClockRamp(LeaderClockFault):
    kind: ClassVar[str] = "clock_ramp"
    summary: ClassVar[str] = "the clock's frequency ramps by ppm_per_s"

    ppm_per_s: float


@dataclass(frozen=True, kw_only=True)
class MemberClock(Fault):
    kind: ClassVar[str] = "member_clock"
    acts_on: ClassVar[str] = "a member's clock"
    summary: ClassVar[str] = "the member's clock runs ppm fast (and jumps step_s)"
    names_members: ClassVar[bool] = True

    ppm: float
    step_s: float | None = None


@dataclass(frozen=True, kw_only=True)
class FalsePosition(Fault):
    kind: ClassVar[str] = "false_position"
    acts_on: ClassVar[str] = "a member's reported position"
    summary: ClassVar[str] = "reported position moved by offset_m + ramp_mps (t - start_s), ECEF"
    names_members: ClassVar[bool] = True

    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ramp_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not any((*self.offset_m, *self.ramp_mps)):
            raise ConfigError("", "offset_m", "a false_position fault needs offset_m or ramp_mps")

    def position_offset_m(self, t_s: float) -> F64:
        """The offset (3,) ECEF m at sim time t (0 outside the window)."""
        if not self.active(t_s):
            return np.zeros(3)
        return np.asarray(self.offset_m) + np.asarray(self.ramp_mps) * (t_s - self.start_s)


@dataclass(frozen=True, kw_only=True)
class Meaconer(Fault):
    kind: ClassVar[str] = "meaconer"
    acts_on: ClassVar[str] = "a member's ranging signal"
    summary: ClassVar[str] = "the signal rebroadcast delay_ns late (a range bias of c delay)"
    names_members: ClassVar[bool] = True

    delay_ns: float

    def __post_init__(self) -> None:
        super().__post_init__()
        _at_least("delay_ns", self.delay_ns)


@dataclass(frozen=True, kw_only=True)
class GnssJammer(Fault):
    """A GNSS jammer: every UAV within its reach loses its satellite navigation.

    Its reach is a ``radius_m`` or, given its ``power_dbm`` (EIRP in the GNSS
    band), where the jamming-to-signal ratio at the UAV exceeds
    ``js_limit_db`` (emulator.devices.gnss). ``sysids`` (empty: every UAV)
    limits it to some UAVs, the leader included.
    """

    kind: ClassVar[str] = "gnss_jammer"
    acts_on: ClassVar[str] = "every UAV's GNSS receiver within reach"
    summary: ClassVar[str] = (
        "denies GNSS within radius_m, or where power_dbm gives J/S above js_limit_db, "
        "of position_ecef_km or carrier_sysid"
    )

    position_ecef_km: tuple[float, float, float] | None = None
    carrier_sysid: int | None = None
    radius_m: float | None = None
    power_dbm: float | None = None
    #: the J/S a receiver tracks through, dB (C/A code tracking: about 40 dB)
    js_limit_db: float = 40.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if (self.position_ecef_km is None) == (self.carrier_sysid is None):
            raise ConfigError(
                "",
                "position_ecef_km",
                "a gnss_jammer needs exactly one of position_ecef_km, carrier_sysid",
            )
        if (self.radius_m is None) == (self.power_dbm is None):
            raise ConfigError(
                "", "radius_m", "a gnss_jammer needs exactly one of radius_m, power_dbm"
            )
        if self.radius_m is not None:
            _at_least("radius_m", self.radius_m, 1e-9)

    @property
    def carriers(self) -> tuple[int, ...]:
        return () if self.carrier_sysid is None else (self.carrier_sysid,)


#: Every fault kind by the name the scenario file gives it.
FAULTS: Mapping[str, type[Fault]] = MappingProxyType(
    {
        cls.kind: cls
        for cls in (
            Jammer, Loss, BurstLoss, RangeNoise, Off, ClockStep, ClockPpm, ClockRamp,
            MemberClock, FalsePosition, Meaconer, GnssJammer,
        )
    }
)  # fmt: skip


def required(cls: type[Fault]) -> list[str]:
    """The parameters a kind must be given (the fields without a default)."""
    return [
        f.name
        for f in dataclasses.fields(cls)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]


def parameters(cls: type[Fault]) -> list[str]:
    """A kind's own parameters (beyond the window and sysids), in order."""
    common = {f.name for f in dataclasses.fields(Fault)}
    return [f.name for f in dataclasses.fields(cls) if f.name not in common]


def markdown_table() -> str:
    """docs/FAULTS.md's table of the kinds (made from the registry, kept equal by a test)."""
    lines = [
        "| kind | acts on | parameters (required in bold) | what it does |",
        "|---|---|---|---|",
    ]
    for kind, cls in FAULTS.items():
        need = set(required(cls))
        params = ", ".join(f"**{p}**" if p in need else p for p in parameters(cls)) or "-"
        if cls.names_members:
            params = "**sysids**" + (", " + params if params != "-" else "")
        lines.append(f"| `{kind}` | {cls.acts_on} | {params} | {cls.summary} |")
    return "\n".join(lines) + "\n"
