"""What a ground control station expects of a vehicle, from the flight state.

Once a second (with HEARTBEAT) every UAV sends ATTITUDE (heading from the
velocity, pitch from the climb, bank from the turn: tan(roll) = v psi' / g
for a coordinated turn), VFR_HUD and SYS_STATUS; the leader sends
GPS_RAW_INT with every fix, carrying the telemetric fix's quality: fix type
3D for a usable fix, 1 (no fix) otherwise; eph and epv the HDOP and VDOP x
100 (MAVLink's definition of them), h_acc and v_acc the estimator's 1-sigma
from its covariance, in mm; satellites 0 (there are none).
HEARTBEAT says fixed wing, a defined custom mode (``protocol.mav``:
CUSTOM_MODE_FORMATION, base mode CUSTOM_MODE_ENABLED | AUTO_ENABLED |
SAFETY_ARMED), active.

A GCS may change these streams with MAV_CMD_SET_MESSAGE_INTERVAL and read
them with MAV_CMD_GET_MESSAGE_INTERVAL (:class:`MessageRates`): a message
goes in the UAV's slot, so an interval is a whole number of frames (10 Hz at
most with the paper's 100 ms frame), and the one granted is what
MESSAGE_INTERVAL reports. HEARTBEAT (1 Hz) and GLOBAL_POSITION_INT (every
slot: it is the TDMA payload) keep their rates.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emulator.truth.geodesy import ecef2geodetic, ecef2nedv
from protocol.dialect import Dialect
from protocol.status import usable

__all__ = ["MSG_HEARTBEAT", "STATUS_MESSAGES", "MessageRates", "gps_raw", "status_messages"]

F64 = NDArray[np.float64]

G_MPS2 = 9.80665
#: MAVLink's "unknown" for uint16 fields
UINT16_UNKNOWN = 65535
#: GPS_FIX_TYPE
GPS_FIX_TYPE_NO_FIX, GPS_FIX_TYPE_3D_FIX = 1, 3
#: SYS_STATUS sensor bits: 3D gyro 1, accel 2, absolute pressure 8, GPS 32
_SENSORS = 1 | 2 | 8 | 32
_GPS = 32
#: MAV_SYS_STATUS_GEOFENCE: none here, but healthy (not breached), as ArduPilot reports
#: it; tools that read the health bit alone would otherwise announce a fence breach
_GEOFENCE = 1 << 20

#: message ids of the streams a GCS may set
MSG_SYS_STATUS, MSG_GPS_RAW_INT, MSG_ATTITUDE, MSG_VFR_HUD = 1, 24, 30, 74
#: HEARTBEAT and GLOBAL_POSITION_INT: fixed
MSG_HEARTBEAT, MSG_GLOBAL_POSITION_INT = 0, 33
#: sent together once a second by default, from the flight state
STATUS_MESSAGES = (MSG_ATTITUDE, MSG_VFR_HUD, MSG_SYS_STATUS)


class MessageRates:
    """Which of a UAV's streams go in which frame: every ``n`` frames, or never.

    ``defaults`` maps a message id to its default interval in frames; other
    ids are not streamed by this UAV. :meth:`set` takes a
    SET_MESSAGE_INTERVAL request (µs; 0 the default, -1 off) and returns
    whether it was granted; :meth:`interval_us` is what MESSAGE_INTERVAL
    reports (-1 off, 0 not streamed).
    """

    def __init__(self, frame_s: float, defaults: dict[int, int]) -> None:
        self.frame_us = round(frame_s * 1e6)
        self._defaults = dict(defaults)
        self._every: dict[int, int | None] = dict(defaults)
        self._fixed = {
            MSG_HEARTBEAT: round(1e6 / self.frame_us),
            MSG_GLOBAL_POSITION_INT: 1,
        }

    def due(self, msg_id: int, frame: int) -> bool:
        n = self._fixed.get(msg_id) or self._every.get(msg_id)
        return n is not None and frame % n == 0

    def any_due(self, msg_ids: tuple[int, ...], frame: int) -> bool:
        return any(self.due(i, frame) for i in msg_ids)

    def interval_us(self, msg_id: int) -> int:
        if msg_id in self._fixed:
            return self._fixed[msg_id] * self.frame_us
        if msg_id not in self._every:
            return 0
        n = self._every[msg_id]
        return -1 if n is None else n * self.frame_us

    def set(self, msg_id: int, interval_us: float) -> bool:
        """Grant a request if this UAV streams ``msg_id`` and may change it."""
        if msg_id in self._fixed:
            # the fixed rates: only a request for what they are is granted
            return interval_us in (0, self.interval_us(msg_id))
        if msg_id not in self._defaults or not math.isfinite(interval_us):
            return False
        if interval_us == 0:
            self._every[msg_id] = self._defaults[msg_id]
        elif interval_us < 0:
            self._every[msg_id] = None
        else:
            self._every[msg_id] = max(1, round(interval_us / self.frame_us))
        return True


def status_messages(
    m: Dialect, boot_ms: int, p: F64, v: F64, v_before: F64, dt_s: float, *, gnss: bool = True
) -> list[Any]:
    """ATTITUDE, VFR_HUD and SYS_STATUS of a UAV at position ``p`` with velocity ``v``
    (ECEF), ``v_before`` its velocity ``dt_s`` earlier (for the turn rate); ``gnss`` False:
    its GNSS is denied (SYS_STATUS says the GPS sensor is unhealthy)."""
    lat, lon, alt = ecef2geodetic(p)  # once: both velocities turn at the same place
    vn, ve, vd = ecef2nedv(v, lat, lon)
    vn0, ve0, _ = ecef2nedv(v_before, lat, lon)
    speed_h = math.hypot(vn, ve)
    heading = math.atan2(ve, vn)
    turn = math.remainder(heading - math.atan2(ve0, vn0), 2.0 * math.pi) / dt_s if dt_s > 0 else 0.0
    roll = math.atan(speed_h * turn / G_MPS2)
    pitch = math.atan2(-vd, speed_h)
    heading_deg = math.degrees(heading) % 360.0
    return [
        m.MAVLink_attitude_message(boot_ms, roll, pitch, heading, 0.0, 0.0, turn),
        m.MAVLink_vfr_hud_message(speed_h, speed_h, round(heading_deg) % 360, 50, alt, -vd),
        m.MAVLink_sys_status_message(
            _SENSORS,
            _SENSORS,
            (_SENSORS if gnss else _SENSORS & ~_GPS) | _GEOFENCE,
            100,
            24000,
            -1,
            100,
            0,
            0,
            0,
            0,
            0,
            0,
        ),
    ]


def gps_raw(
    m: Dialect,
    time_us: int,
    geodetic: tuple[float, float, float],
    ned: tuple[float, float, float],
    status: int,
    members_used: int,
    hdop: float,
    vdop: float,
    sigma_h_m: float,
    sigma_v_m: float,
) -> Any:
    """GPS_RAW_INT carrying the leader's telemetric fix at ``geodetic`` (lat, lon deg,
    height m) moving at ``ned`` m/s (see the module's docstring)."""
    lat, lon, alt = geodetic
    vn, ve, _ = ned
    ok = bool(usable(status, members_used))

    def u16(x: float) -> int:
        return UINT16_UNKNOWN if not math.isfinite(x) else max(0, min(UINT16_UNKNOWN - 1, round(x)))

    def u32(x: float) -> int:
        return 0 if not math.isfinite(x) else max(0, min(2**32 - 1, round(x)))

    return m.MAVLink_gps_raw_int_message(
        time_us,
        GPS_FIX_TYPE_3D_FIX if ok else GPS_FIX_TYPE_NO_FIX,
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt * 1000.0),
        u16(hdop * 100.0),
        u16(vdop * 100.0),
        u16(math.hypot(vn, ve) * 100.0),
        u16((math.degrees(math.atan2(ve, vn)) % 360.0) * 100.0),
        0,
        round(alt * 1000.0),
        u32(sigma_h_m * 1000.0),
        u32(sigma_v_m * 1000.0),
        0,
        0,
        0,
    )
