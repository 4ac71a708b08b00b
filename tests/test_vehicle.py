"""emulator/node/vehicle.py: what a GCS sees of a UAV (streams, GPS_RAW_INT)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator.node.vehicle import MSG_GPS_RAW_INT, MessageRates, gps_raw, status_messages
from emulator.truth.geodesy import geodetic2ecef_rad
from protocol.dialect import Dialect
from protocol.status import FixStatus

HEARTBEAT, GLOBAL_POSITION_INT = 0, 33


def test_streams_follow_set_message_interval() -> None:
    rates = MessageRates(0.1, {MSG_GPS_RAW_INT: 1})
    assert rates.due(HEARTBEAT, 10) and not rates.due(HEARTBEAT, 5)  # once a second
    assert rates.interval_us(GLOBAL_POSITION_INT) == 100_000
    assert rates.set(MSG_GPS_RAW_INT, 500_000) and rates.due(MSG_GPS_RAW_INT, 5)
    assert not rates.due(MSG_GPS_RAW_INT, 6) and rates.interval_us(MSG_GPS_RAW_INT) == 500_000
    assert rates.set(MSG_GPS_RAW_INT, -1) and rates.interval_us(MSG_GPS_RAW_INT) == -1
    assert rates.set(MSG_GPS_RAW_INT, 0) and rates.interval_us(MSG_GPS_RAW_INT) == 100_000
    assert not rates.set(HEARTBEAT, 200_000)  # the fixed rates stay
    assert not rates.set(999, 100_000) and rates.interval_us(999) == 0
    assert not rates.set(MSG_GPS_RAW_INT, math.nan)


def test_gps_raw_carries_the_fix_and_its_quality(dialect: Dialect) -> None:
    ok = gps_raw(dialect, 5, (47.1, 19.2, 1850.0), (3.0, 4.0, 0.0), 0, 4, 1.5, 2.5, 0.4, 0.9)
    assert ok.fix_type == 3 and ok.lat == 471_000_000 and ok.alt == 1_850_000
    assert (ok.eph, ok.epv, ok.vel) == (150, 250, 500)
    assert ok.h_acc == 400 and ok.v_acc == 900
    assert ok.cog == pytest.approx(math.degrees(math.atan2(4.0, 3.0)) * 100.0, abs=1.0)
    bad = gps_raw(dialect, 5, (47.1, 19.2, 1850.0), (0.0, 0.0, 0.0), int(FixStatus.INTEGRITY), 4,
                  math.nan, math.inf, math.nan, math.nan)  # fmt: skip
    assert bad.fix_type == 1 and bad.eph == 65535 and bad.h_acc == 0  # GPS_FIX_TYPE_NO_FIX


def test_status_messages_of_a_coordinated_turn(dialect: Dialect) -> None:
    """86.1 m/s, turning at the rate of a 30 degree bank: ATTITUDE rolls 30 degrees."""
    p = geodetic2ecef_rad(np.radians(47.0), np.radians(19.0), 1850.0)
    lat, lon = math.radians(47.0), math.radians(19.0)
    east = np.array([-math.sin(lon), math.cos(lon), 0.0])
    north = np.array(
        [-math.sin(lat) * math.cos(lon), -math.sin(lat) * math.sin(lon), math.cos(lat)]
    )
    rate = 9.80665 * math.tan(math.radians(30.0)) / 86.1  # rad/s
    dt = 0.1
    v_now = 86.1 * (math.cos(rate * dt) * north + math.sin(rate * dt) * east)
    att, hud, _ = status_messages(dialect, 0, p, v_now, 86.1 * north, dt)
    assert math.degrees(att.roll) == pytest.approx(30.0, abs=0.1)
    assert hud.groundspeed == pytest.approx(86.1, rel=1e-6) and hud.alt == pytest.approx(1850.0)
