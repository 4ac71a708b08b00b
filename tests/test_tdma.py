"""protocol/tdma.py: the TDMA schedule."""

from __future__ import annotations

import pytest

from protocol.tdma import TdmaSchedule


def test_tdma_schedule() -> None:
    tdma = TdmaSchedule.from_ms(100.0, 20.0, 1.0, (1, 2, 3, 4, 5))
    assert tdma.slot_of(1) == 0 and tdma.slot_of(5) == 4
    assert tdma.send_time_ps(0, 1) == 1_000_000_000
    assert tdma.send_time_ps(7, 3) == 7 * 10**11 + 2 * 2 * 10**10 + 10**9
    assert tdma.frame_end_ps(0) == 10**11
    assert tdma.frames_in(1.0) == 10
    assert tdma.frames_in(1.05) == 10
    with pytest.raises(ValueError, match="sysid 9 has no slot"):
        tdma.slot_of(9)
    with pytest.raises(ValueError, match="do not fit"):
        TdmaSchedule.from_ms(50.0, 20.0, 1.0, (1, 2, 3))
    with pytest.raises(ValueError, match="guard"):
        TdmaSchedule.from_ms(100.0, 20.0, 20.0, (1, 2))
