"""emulator/fix/snapshot/estimators.py: one implementation per snapshot method: the study's
batch path and the leader's per-frame path give the same bits, frame by frame, over the
whole flight, for every method and mode."""

from __future__ import annotations

import numpy as np
import pytest

from emulator import FormationFlight
from emulator.fix.config import Settings
from emulator.fix.registry import build
from emulator.study import navigation as nav
from protocol.ranging import RangingMode
from tests.estimator_frames import SPANS, draws, frame_input


@pytest.mark.slow
@pytest.mark.parametrize("span", SPANS)
@pytest.mark.parametrize(
    ("method", "mode"),
    [("paper", "one_way"), ("closed_form", "one_way"), ("wls", "one_way"),
     ("wls_baro", "one_way"), ("wls_baro", "two_way")],
)  # fmt: skip
def test_a_snapshot_method_is_one_implementation(
    flight: FormationFlight, method: str, mode: str, span: float | None
) -> None:
    d, setup = draws(flight, span, seeds=1)  # the batch: every epoch of the flight at once
    config = nav.NavConfig("x", mode, True, "snapshot")  # type: ignore[arg-type]
    _, est = build(method, RangingMode(mode), Settings(false_alarm=setup.false_alarm))
    t_n = d.anchors.shape[1]
    batch = est.solve(nav.measurements(d, config, setup))  # type: ignore[attr-defined]
    assert batch.position.shape == (t_n, 3)
    for b in range(1):
        for i in range(t_n):
            one = est.fix(frame_input(nav.measurements(d, config, setup, i), d, b, i, i)).solution
            k = b * t_n + i
            assert one is not None
            assert np.array_equal(one.position, batch.position[k], equal_nan=True), (b, i)
            assert np.array_equal(one.bias, batch.bias[k], equal_nan=True), (b, i)
            assert int(one.status) == int(batch.status[k]), (b, i)
            assert int(one.members_used) == int(batch.members_used[k]), (b, i)
            assert np.array_equal(one.covariance, batch.covariance[k], equal_nan=True), (b, i)
