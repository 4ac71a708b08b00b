"""emulator/fix/filter/ekf_estimator.py: one implementation of the filter: B filters
stepped together (the study) and one a draw stepped frame by frame (the leader) give the
same bits over the whole flight."""

from __future__ import annotations

import numpy as np
import pytest

from emulator import FormationFlight
from emulator.fix.config import Settings
from emulator.fix.filter.ekf_estimator import EkfEstimator
from emulator.fix.registry import BUILTIN, build
from emulator.study import navigation as nav
from protocol.ranging import RangingMode
from tests.estimator_frames import SPANS, draws, frame_input


@pytest.mark.slow
@pytest.mark.parametrize("span", SPANS)
@pytest.mark.parametrize("mode", ["one_way", "two_way"])
def test_the_filter_is_one_implementation(
    flight: FormationFlight, mode: str, span: float | None
) -> None:
    """B filters stepped together (the study) and one filter per draw stepped frame by
    frame (the leader): the same states over the whole flight."""
    d, setup = draws(flight, span)
    config = nav.NavConfig("x", mode, True, "ekf")  # type: ignore[arg-type]
    batch = nav.estimate(d, config, setup)
    t_n = d.anchors.shape[1]
    for b in range(2):
        _, est = build("ekf", RangingMode(mode), Settings(false_alarm=setup.false_alarm,
                                                          ekf=setup.ekf()))  # fmt: skip
        assert isinstance(est, EkfEstimator)
        for i in range(t_n):
            out = est.fix(frame_input(nav.measurements(d, config, setup, i), d, b, i, i))
            assert out is not None and out.solution is not None
            assert np.array_equal(out.solution.position, batch.position[b, i]), (b, i)


def test_every_builtin_is_covered() -> None:
    assert set(BUILTIN) == {"paper", "closed_form", "wls", "wls_baro", "ekf"}
