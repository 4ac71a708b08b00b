"""Every UAV's GNSS receiver, and the ``gnss_jammer`` fault that takes it away.

A receiver's fix is the true position plus its error: ``k * N(0, 1)`` per
ECEF axis, ``fixed`` (one draw for the flight) or ``white`` (one a frame),
the paper's model of a member's navigation error (eq. (34)-(41)) and the
same random stream (emulator.devices.navigation), so a member that keeps
its GNSS reports what it always did. Its covariance is ``k^2 I``.

A ``gnss_jammer`` denies the fix to every UAV within its reach, during its
window. The reach is a radius, or a link budget: the jammer's EIRP
``power_dbm`` in the L1 band less the free-space loss to the UAV (Friis, the
radio channel's :func:`~emulator.devices.channel.fspl_db`) against the
weakest GPS L1 C/A signal a receiver is specified for, -128.5 dBm
(IS-GPS-200, table 3-Va); above ``js_limit_db`` of jamming-to-signal ratio
the receiver loses code tracking (Kaplan & Hegarty, Understanding GPS/GNSS,
3rd ed., sec. 9.2: about 40 dB for C/A code tracking with a narrow loop).

Without GNSS a member reports its own navigation solution, which its flight
software makes (emulator.node.member_software): dead reckoning from its
last GNSS fix with its inertial sensor (emulator.devices.inertial), or its
cooperative fix.

Units: metres, seconds, dBm, dB; positions (..., 3) ECEF m.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from emulator.devices.channel import fspl_db
from emulator.devices.fault_plan import Fault, GnssJammer
from emulator.devices.navigation import ErrorModel, MemberNavigation
from emulator.truth.portable import norm

__all__ = [
    "GNSS_L1_HZ",
    "GNSS_SIGNAL_DBM",
    "GnssReceiver",
    "denied",
    "gnss_jammers",
    "jamming_to_signal_db",
]

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]

#: GPS L1, Hz
GNSS_L1_HZ = 1575.42e6
#: the minimum received power of the GPS L1 C/A signal, dBm (IS-GPS-200)
GNSS_SIGNAL_DBM = -128.5


def jamming_to_signal_db(power_dbm: float, distance_m: F64 | float) -> F64:
    """J/S (dB) at ``distance_m`` from a jammer of EIRP ``power_dbm`` in the L1 band."""
    return np.asarray(power_dbm - fspl_db(distance_m, GNSS_L1_HZ) - GNSS_SIGNAL_DBM)


def gnss_jammers(faults: Sequence[Fault]) -> tuple[GnssJammer, ...]:
    """The scenario's GNSS jammers, in order."""
    return tuple(f for f in faults if isinstance(f, GnssJammer))


def denied(jammers: Sequence[GnssJammer], sysids: Sequence[int], t_s: F64, position: F64) -> B8:
    """Which UAVs have no GNSS: (T, n) for times ``t_s`` (T,) s and true positions
    ``position`` (T, n, 3) of the UAVs ``sysids`` (a carried jammer flies with its
    carrier, one of them)."""
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(position, dtype=float)
    out = np.zeros(p.shape[:2], dtype=bool)
    ids = list(sysids)
    for f in jammers:
        on = (t >= f.start_s) & (t < f.end_s)
        if not on.any():
            continue
        if f.position_ecef_km is not None:
            where = np.broadcast_to(np.asarray(f.position_ecef_km) * 1e3, (len(t), 3))
        else:
            where = p[:, ids.index(int(f.carrier_sysid or 0))]
        d = norm(p - where[:, None, :])
        if f.radius_m is not None:
            reach = d <= f.radius_m
        else:
            reach = jamming_to_signal_db(float(f.power_dbm or 0.0), d) > f.js_limit_db
        touched = np.array([f.touches(s) for s in ids], dtype=bool)
        out |= on[:, None] & reach & touched[None, :]
    return out


class GnssReceiver:
    """One UAV's GNSS: its fix of a frame (truth + error) with its 1-sigma per axis."""

    def __init__(self, k: float, model: ErrorModel, seed: int, sysid: int) -> None:
        self._errors = MemberNavigation(k, model, seed, sysid)

    @property
    def sigma_m(self) -> float:
        """1-sigma per ECEF axis, m (k)."""
        return float(self._errors.k)

    @property
    def errors(self) -> MemberNavigation:
        return self._errors

    def fix(self, frame: int, true_ecef_m: F64) -> F64:
        """The position (3,) ECEF m it reports in ``frame`` (when not denied)."""
        return np.asarray(true_ecef_m + self._errors.error(frame))
