"""One implementation per method: the study's batch path and the leader's per-frame path
give the same bits, frame by frame, over the whole flight, for every method and mode."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator import FormationFlight
from emulator.fix.api import FrameInput, RangeInput, SensorReading
from emulator.fix.builtin import EkfEstimator, Settings
from emulator.fix.measurements import Measurements
from emulator.fix.registry import BUILTIN, build
from emulator.study import navigation as nav
from protocol.ranging import RangingMode

#: the whole flight at one epoch a second (the slow tier); its first 120 s (the fast)
RATE_HZ = 1.0
HEAD_S = 120.0
K = 0.5
SPANS = [pytest.param(HEAD_S, id="head"), pytest.param(None, id="whole", marks=pytest.mark.slow)]


def _frame(m: Measurements, d: nav.Draws, b: int, i: int, epoch: int) -> FrameInput:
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


def _draws(
    flight: FormationFlight, span: float | None, seeds: int = 2
) -> tuple[nav.Draws, nav.Setup]:
    t = flight.times(RATE_HZ)
    truth = flight.states(t if span is None else t[t < span])
    setup = nav.Setup(seeds=seeds)
    return nav.draw(truth, setup, K, "white"), setup


@pytest.mark.parametrize("span", SPANS)
@pytest.mark.parametrize(
    ("method", "mode"),
    [("paper", "one_way"), ("closed_form", "one_way"), ("wls", "one_way"),
     ("wls_baro", "one_way"), ("wls_baro", "two_way")],
)  # fmt: skip
def test_a_snapshot_method_is_one_implementation(
    flight: FormationFlight, method: str, mode: str, span: float | None
) -> None:
    d, setup = _draws(flight, span, seeds=1)  # the batch: every epoch of the flight at once
    config = nav.NavConfig("x", mode, True, "snapshot")  # type: ignore[arg-type]
    _, est = build(method, RangingMode(mode), Settings(false_alarm=setup.false_alarm))
    t_n = d.anchors.shape[1]
    batch = est.solve(nav.measurements(d, config, setup))  # type: ignore[attr-defined]
    assert batch.position.shape == (t_n, 3)
    for b in range(1):
        for i in range(t_n):
            one = est.fix(_frame(nav.measurements(d, config, setup, i), d, b, i, i)).solution
            k = b * t_n + i
            assert one is not None
            assert np.array_equal(one.position, batch.position[k], equal_nan=True), (b, i)
            assert np.array_equal(one.bias, batch.bias[k], equal_nan=True), (b, i)
            assert int(one.status) == int(batch.status[k]), (b, i)
            assert int(one.members_used) == int(batch.members_used[k]), (b, i)
            assert np.array_equal(one.covariance, batch.covariance[k], equal_nan=True), (b, i)


@pytest.mark.parametrize("span", SPANS)
@pytest.mark.parametrize("mode", ["one_way", "two_way"])
def test_the_filter_is_one_implementation(
    flight: FormationFlight, mode: str, span: float | None
) -> None:
    """B filters stepped together (the study) and one filter per draw stepped frame by
    frame (the leader): the same states over the whole flight."""
    d, setup = _draws(flight, span)
    config = nav.NavConfig("x", mode, True, "ekf")  # type: ignore[arg-type]
    batch = nav.estimate(d, config, setup)
    t_n = d.anchors.shape[1]
    for b in range(2):
        _, est = build("ekf", RangingMode(mode), Settings(false_alarm=setup.false_alarm,
                                                          ekf=setup.ekf()))  # fmt: skip
        assert isinstance(est, EkfEstimator)
        for i in range(t_n):
            out = est.fix(_frame(nav.measurements(d, config, setup, i), d, b, i, i))
            assert out is not None and out.solution is not None
            assert np.array_equal(out.solution.position, batch.position[b, i]), (b, i)


def test_every_builtin_is_covered() -> None:
    assert set(BUILTIN) == {"paper", "closed_form", "wls", "wls_baro", "ekf"}
