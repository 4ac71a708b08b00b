"""The leader's frames made from the study's draws: what the one-implementation tests of
tests/test_estimators.py and tests/test_ekf_estimator.py feed both paths."""

from __future__ import annotations

import math

import pytest

from emulator import FormationFlight
from emulator.fix.api import FrameInput, RangeInput, SensorReading
from emulator.fix.measurements import Measurements
from emulator.study import navigation as nav
from protocol.ranging import RangingMode

#: the whole flight at one epoch a second (the slow tier); its first 120 s (the fast)
RATE_HZ = 1.0
HEAD_S = 120.0
K = 0.5
SPANS = [pytest.param(HEAD_S, id="head"), pytest.param(None, id="whole", marks=pytest.mark.slow)]


def frame_input(m: Measurements, d: nav.Draws, b: int, i: int, epoch: int) -> FrameInput:
    """Row ``b`` of the study's measurements of epoch ``i`` as the leader hands a frame."""
    one_way = m.mode is RangingMode.ONE_WAY
    nan = math.nan
    t = float(d.truth.t_s[i])
    ranges = tuple(
        RangeInput(
            sysid=j + 2,
            reported_ecef_m=tuple(float(v) for v in m.anchors[b, j]),  # type: ignore[arg-type]
            anchor_ecef_m=tuple(float(v) for v in m.anchors[b, j]),  # type: ignore[arg-type]
            sigma_m=float(m.sigma[b, j]),
            t_rx_s=t,
            t_tx_s=t,
            one_way_m=float(m.ranges[b, j]) if one_way else nan,
            pseudorange_m=float(m.ranges[b, j]) if one_way else nan,
            two_way_m=nan if one_way else float(m.ranges[b, j]),
        )
        for j in range(m.ranges.shape[-1])
    )
    vel = tuple(float(v) for v in d.velocity[b, i])
    reading = SensorReading(t, float(m.height_m[b]), vel)  # type: ignore[arg-type]
    return FrameInput(epoch, m.mode, t, ranges, reading, reading, m.baro_sigma_m, len(ranges))


def draws(
    flight: FormationFlight, span: float | None, seeds: int = 2
) -> tuple[nav.Draws, nav.Setup]:
    t = flight.times(RATE_HZ)
    truth = flight.states(t if span is None else t[t < span])
    setup = nav.Setup(seeds=seeds)
    return nav.draw(truth, setup, K, "white"), setup
