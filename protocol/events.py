"""The events a datagram carries: what each MAVLink frame means to the emulator.

Plain frozen dataclasses, independent of pymavlink: the codec
(:mod:`protocol.codec`) turns them into MAVLink 2 frames and back, and
:func:`invalid` says why an event's values are physically impossible (the
decoder drops such a frame before anyone sees it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from protocol.status import FixStatus

__all__ = [
    "MAX_ECEF_M",
    "MAX_TIME_PS",
    "Beacon",
    "Event",
    "FixReport",
    "GlobalPosition",
    "Heartbeat",
    "Other",
    "Truth",
    "Vec3",
    "as_vec3",
    "invalid",
]

Vec3 = tuple[float, float, float]


def as_vec3(v: Any) -> Vec3:
    """A 3-vector (an array, say) as the plain float triple an event holds."""
    return float(v[0]), float(v[1]), float(v[2])


@dataclass(frozen=True)
class Beacon:
    """RANGING_BEACON: a member's send timestamp and reported position."""

    sysid: int
    frame: int
    slot: int
    t_tx_ps: int
    position: Vec3
    accuracy_m: float
    #: two-way ranging: the sender's clock reading of the leader's beacon of this
    #: frame, ps and fraction (0: none heard)
    t_rx_leader_ps: int = 0
    t_rx_leader_frac: float = 0.0
    #: the sender has no GNSS: ``position`` is its own navigation solution
    gnss_denied: bool = False
    #: the position's covariance, m^2: xx, xy, xz, yy, yz, zz (None: accuracy_m^2 I)
    covariance_m2: tuple[float, float, float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.t_tx_ps < 0:
            raise ValueError(f"t_tx_ps must be >= 0, got {self.t_tx_ps}")
        if self.covariance_m2 is not None and len(self.covariance_m2) != 6:  # noqa: PLR2004
            raise ValueError(f"covariance_m2: expected 6 values, got {len(self.covariance_m2)}")


@dataclass(frozen=True)
class Truth:
    """SIM_TRUTH: the sender's true state (simulation only)."""

    sysid: int
    frame: int
    t_ps: int
    t_frac_ps: float
    position: Vec3
    velocity: Vec3
    bias_m: float


@dataclass(frozen=True)
class FixReport:
    """TELEMETRIC_FIX: the leader's fix of one frame."""

    sysid: int
    frame: int
    t_epoch_ps: int
    position: Vec3
    bias_m: float
    gdop: float
    hdop: float
    vdop: float
    tdop: float
    residual_m: float
    status: int
    members_used: int
    members_heard: int
    #: horizontal and vertical 1-sigma from the estimator's covariance, m (NaN: none)
    sigma_h_m: float = float("nan")
    sigma_v_m: float = float("nan")

    @classmethod
    def unavailable(cls, sysid: int, frame: int, t_epoch_ps: int, members_heard: int) -> FixReport:
        """The report of a frame without a fix: NaN position and figures, UNAVAILABLE."""
        nan = float("nan")
        return cls(
            sysid=sysid,
            frame=frame,
            t_epoch_ps=t_epoch_ps,
            position=(nan, nan, nan),
            bias_m=nan,
            gdop=nan,
            hdop=nan,
            vdop=nan,
            tdop=nan,
            residual_m=nan,
            status=int(FixStatus.UNAVAILABLE),
            members_used=0,
            members_heard=members_heard,
        )


@dataclass(frozen=True)
class Heartbeat:
    sysid: int
    #: in a signed run: it came unsigned, from a GCS (protocol/codec.py UNSIGNED_READ_ONLY)
    unsigned: bool = field(default=False, compare=False)


@dataclass(frozen=True)
class GlobalPosition:
    """GLOBAL_POSITION_INT, in its natural units."""

    sysid: int
    time_boot_ms: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    velocity_ned: Vec3


@dataclass(frozen=True)
class Other:
    """Any other MAVLink message, kept as pymavlink's object."""

    sysid: int
    msg: Any
    #: in a signed run: it came unsigned, from a GCS (protocol/codec.py UNSIGNED_READ_ONLY)
    unsigned: bool = field(default=False, compare=False)


Event = Beacon | Truth | FixReport | Heartbeat | GlobalPosition | Other


#: The largest timestamp a message may carry, ps (2^62 ps: 53 days of sim time).
MAX_TIME_PS = 2**62
#: The largest ECEF coordinate a position may have, m (well beyond any orbit we model).
MAX_ECEF_M = 1.0e8


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _beacon_problem(ev: Beacon) -> str | None:
    x, y, z = ev.position
    if not (_finite(x, y, z, ev.accuracy_m) and max(abs(x), abs(y), abs(z)) < MAX_ECEF_M):
        return "beacon position not finite or out of range"
    if not (0 <= ev.t_tx_ps < MAX_TIME_PS and ev.frame >= 0):
        return "beacon time or frame out of range"
    if not (0 <= ev.t_rx_leader_ps < MAX_TIME_PS and 0.0 <= ev.t_rx_leader_frac < 1.0):
        return "beacon's two-way time out of range"
    return None


def _truth_problem(ev: Truth) -> str | None:
    if not (_finite(*ev.position, *ev.velocity, ev.bias_m) and 0.0 <= ev.t_frac_ps < 1.0):
        return "truth not finite or fraction outside [0, 1)"
    if not (0 <= ev.t_ps < MAX_TIME_PS and ev.frame >= 0):
        return "truth time or frame out of range"
    return None


def invalid(ev: Event) -> str | None:
    """Why an event's values are impossible, or None: checked before anyone sees them
    (the first problem found, in the order below)."""
    if isinstance(ev, Beacon):
        return _beacon_problem(ev)
    if isinstance(ev, Truth):
        return _truth_problem(ev)
    if isinstance(ev, FixReport) and ev.frame < 0:
        return "fix frame out of range"
    return None
