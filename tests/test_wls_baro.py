"""emulator/fix/snapshot/wls_baro.py: the height-aided fix, exact on exact data, and its
residual test leaving out the one member that lies."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.fix.config import Settings
from emulator.fix.measurements import Measurements
from emulator.fix.snapshot.wls_baro import WlsBaro
from emulator.truth.geodesy import ecef2geodetic_rad, enu_rotation
from protocol.ranging import RangingMode
from protocol.status import FixStatus

LEADER = np.array([3_979_000.0, 1_418_000.0, 4_765_000.0])


def _frame(mode: RangingMode, bias_m: float = 0.0, lie_m: float = 0.0) -> Measurements:
    """Six members around the leader, the ranges exact (member 2's off by ``lie_m``)."""
    rot = enu_rotation(LEADER)  # rows east, north, up
    enu = np.array([[600, 0, 5], [0, 600, -4], [-600, 0, 3], [0, -600, -6], [420, 420, 2],
                    [-420, 420, -3]], dtype=float)  # fmt: skip
    anchors = LEADER + enu @ rot
    ranges = np.linalg.norm(anchors - LEADER, axis=-1) + bias_m
    ranges[2] += lie_m
    _, _, h = ecef2geodetic_rad(LEADER)
    return Measurements(mode, anchors, ranges, np.full(6, 0.01), np.asarray(h), 0.01)


@pytest.mark.parametrize(
    ("mode", "bias_m"), [(RangingMode.ONE_WAY, 123.4), (RangingMode.TWO_WAY, 0.0)]
)
def test_exact_ranges_and_height_give_the_leader(mode: RangingMode, bias_m: float) -> None:
    fix = WlsBaro().solve(_frame(mode, bias_m))
    assert np.linalg.norm(fix.position - LEADER) < 1e-6
    if mode is RangingMode.ONE_WAY:
        assert float(fix.bias) == pytest.approx(bias_m, abs=1e-6)
    assert int(fix.status) & int(FixStatus.EXCLUDED) == 0 and int(fix.members_used) == 6


def test_the_residual_test_leaves_out_the_member_that_lies() -> None:
    fix = WlsBaro().solve(_frame(RangingMode.TWO_WAY, lie_m=20.0))
    assert int(fix.status) & int(FixStatus.EXCLUDED) and int(fix.members_used) == 5
    assert np.linalg.norm(fix.position - LEADER) < 1e-4
    # without the test the lie moves the fix by metres
    blind = WlsBaro(Settings(integrity=False)).solve(_frame(RangingMode.TWO_WAY, lie_m=20.0))
    assert np.linalg.norm(blind.position - LEADER) > 1.0
