"""emulator/fix/measurements.py: a frame as arrays, and a plug-in's answer as a Fix."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator.fix.api import (
    RANGES_BOUND,
    EstimatorError,
    EstimatorFix,
    FrameInput,
    RangeInput,
    SensorReading,
)
from emulator.fix.measurements import Measurements, checked_fix
from protocol.ranging import RangingMode
from protocol.status import FixStatus

LEADER = np.array([4_000_000.0, 1_400_000.0, 4_800_000.0])
ANCHORS = LEADER + np.array([[-300.0, 50.0, 10.0], [-500.0, -80.0, -20.0], [-700.0, 120.0, 60.0],
                             [-860.0, -140.0, -40.0]])  # fmt: skip


def _frame(mode: RangingMode, bias: float = 10.0) -> FrameInput:
    nan = math.nan
    ranges = tuple(
        RangeInput(
            sysid=i + 2,
            reported_ecef_m=tuple(float(v) for v in a),  # type: ignore[arg-type]
            anchor_ecef_m=tuple(float(v) for v in a),  # type: ignore[arg-type]
            sigma_m=0.5,
            t_rx_s=0.02 * (i + 1),
            t_tx_s=0.0,
            one_way_m=float(np.linalg.norm(a - LEADER)) + bias,
            pseudorange_m=float(np.linalg.norm(a - LEADER)) + bias,
            two_way_m=float(np.linalg.norm(a - LEADER)) if mode is not RangingMode.ONE_WAY else nan,
        )
        for i, a in enumerate(ANCHORS)
    )
    reading = SensorReading(0.05, 1850.0, None)
    return FrameInput(3, mode, 0.05, ranges, reading, reading, 1.0, 4)


def test_a_frame_as_arrays_takes_its_mode_ranges() -> None:
    one = Measurements.of(_frame(RangingMode.ONE_WAY))
    two = Measurements.of(_frame(RangingMode.TWO_WAY))
    assert np.array_equal(one.anchors, ANCHORS) and one.sigma.tolist() == [0.5] * 4
    assert np.allclose(one.ranges - two.ranges, 10.0)  # the pseudo-ranges carry the bias
    assert float(one.height_m) == 1850.0 and one.prior is None and one.clock_bias_m is None


def test_a_plugin_answer_becomes_a_checked_fix() -> None:
    frame = _frame(RangingMode.ONE_WAY)
    good = EstimatorFix(tuple(float(v) for v in LEADER), 10.0, RANGES_BOUND)  # type: ignore[arg-type]
    fix = checked_fix(frame, good, "mine:Est")
    assert bool(fix.ok) and float(fix.residual_rms_m) < 1e-6 and fix.method == "mine:Est"
    assert int(fix.members_used) == 4 and fix.given_covariance is None
    lost = EstimatorFix((math.nan, 0.0, 0.0), 10.0, RANGES_BOUND)
    assert int(checked_fix(frame, lost, "m:E").status) & FixStatus.DEGENERATE
    with pytest.raises(EstimatorError, match="members_used 7 of a frame of 4"):
        checked_fix(frame, EstimatorFix((0.0, 0.0, 0.0), 0.0, RANGES_BOUND, members_used=7), "m:E")
    with pytest.raises(EstimatorError, match="method 'm:E': position or bias not numbers"):
        checked_fix(frame, EstimatorFix(("x", 0.0, 0.0), 0.0, RANGES_BOUND), "m:E")  # type: ignore[arg-type]
