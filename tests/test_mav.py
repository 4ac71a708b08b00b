"""protocol/mav.py: the MAVLink numbers written out here are common.xml's."""

from __future__ import annotations

from pymavlink.dialects.v20 import common

from protocol import mav


def test_every_number_is_the_standard_one() -> None:
    for name in mav.__all__:
        value = getattr(mav, name)
        if isinstance(value, int) and hasattr(common, name):
            assert getattr(common, name) == value, name
    assert mav.FAILURE_TYPE_OFF == common.FAILURE_TYPE_OFF
    assert mav.MAV_CMD_INJECT_FAILURE == common.MAV_CMD_INJECT_FAILURE
    assert mav.MAV_COMP_ID_ONBOARD_COMPUTER == common.MAV_COMP_ID_ONBOARD_COMPUTER
    assert set(mav.FAILURE_TYPES.values()) <= {
        getattr(common, n) for n in dir(common) if n.startswith("FAILURE_TYPE_")
    }
