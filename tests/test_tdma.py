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


def test_a_datagram_is_early_beyond_a_window_and_the_longest_wait_between_slots() -> None:
    paper = TdmaSchedule.from_ms(100.0, 20.0, 1.0, (1, 2, 3, 4, 5))
    assert paper.early_ps == 120 * 10**9  # one frame and one slot
    three = TdmaSchedule.from_ms(100.0, 20.0, 1.0, (1, 2, 3))  # slots 3 and 4 idle
    assert three.early_ps == 160 * 10**9  # from slot 2 at 40 ms to the next frame's 0


def test_a_frame_closes_after_its_last_slot_and_the_light_time_guard() -> None:
    paper = TdmaSchedule.from_ms(100.0, 20.0, 1.0, (1, 2, 3, 4, 5))
    assert paper.close_ps(7) == 801 * 10**9  # 700 ms + five slots of 20 ms + 1 ms
