"""emulator/node/clock_line.py: the leader's clock as a line, from both kinds of range."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.node.clock_line import clock_from_both, epoch_of, line_fit
from emulator.node.radio import RangeMeasurement
from protocol.timebase import Instant
from protocol.units import C_MPS, PS_PER_S


def _both(
    bias_m: float, rate_mps: float, meaconed_m: dict[int, float]
) -> list[tuple[RangeMeasurement, float]]:
    """Five members' one-way measurements and two-way ranges of one frame: the one-way
    range minus the two-way one is the leader's bias (a meaconer adds its delay)."""
    out = []
    for i in range(5):
        t_rx = 0.02 * (i + 1)
        r = 500.0 + 100.0 * i
        one_way = r + bias_m + rate_mps * t_rx + meaconed_m.get(i + 2, 0.0)
        t_tx = round((t_rx - one_way / C_MPS) * PS_PER_S)
        m = RangeMeasurement(i + 2, 0, t_tx, Instant.from_seconds(t_rx), (0.0, 0.0, 0.0), 0.5)
        out.append((m, r))
    return out


def test_the_line_is_the_bias_and_its_rate() -> None:
    line, out = clock_from_both(_both(700.0, 300.0, {}), integrity=True, false_alarm=1e-3)
    assert not out
    epoch = epoch_of([m for m, _ in _both(0.0, 0.0, {})])
    assert line.at(epoch) == pytest.approx(700.0 + 300.0 * 0.06, abs=1e-3)
    assert line.rate_mps == pytest.approx(300.0, rel=1e-4)


def test_a_meaconer_is_left_out() -> None:
    """12 m (40 ns) on member 4's one-way range: it fails the line's test and goes."""
    line, out = clock_from_both(_both(700.0, 0.0, {4: 12.0}), integrity=True, false_alarm=1e-3)
    assert out == {4}
    assert line.bias_m == pytest.approx(700.0, abs=1e-3)
    kept, none = clock_from_both(_both(700.0, 0.0, {4: 12.0}), integrity=False, false_alarm=1e-3)
    assert not none and abs(kept.bias_m - 700.0) > 1.0  # without the test it spoils the line


def test_line_fit_and_its_standard_error() -> None:
    t = np.array([0.0, 0.1, 0.2, 0.3])
    c0, c1, se = line_fit(t, 2.0 + 5.0 * t)
    assert (c0, c1) == pytest.approx((2.0, 5.0)) and se == pytest.approx(0.0, abs=1e-12)
    assert line_fit(np.zeros(3), np.ones(3))[1] == 0.0  # no spread in time: no slope
