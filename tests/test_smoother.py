"""emulator/coop/smoother.py: the factor-graph smoother on exact data and by Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.coop.smoother import FactorGraphSmoother
from emulator.study import cooperative as coop
from tests import coop_draws


@pytest.mark.slow
def test_the_smoother_is_exact_on_exact_data() -> None:
    d = coop_draws.exact()
    track = coop.run(FactorGraphSmoother, d, batched=False)
    assert float(np.abs(track.position - d.truth.position[None]).max()) <= 1e-6


def test_the_smoother_refuses_a_batch_and_a_bad_window() -> None:
    with pytest.raises(ValueError, match="window_s"):
        FactorGraphSmoother(window_s=0.0)
    with pytest.raises(ValueError, match="covariance_every"):
        FactorGraphSmoother(covariance_every=0)
    with pytest.raises(ValueError, match="one formation"):
        FactorGraphSmoother().step(coop_draws.exact().epochs[0])


def test_the_covariance_every_n_epochs_keeps_its_age() -> None:
    d = coop_draws.exact()
    est = FactorGraphSmoother(covariance_every=4)
    ages = [est.step(e).covariance_age for e in d.one(0)[:9]]
    assert ages == [0, 1, 2, 3, 0, 1, 2, 3, 0]


@pytest.mark.slow
def test_the_smoother_sits_at_the_motion_bound_and_its_nees_in_band() -> None:
    setup, d, snap, bound = coop_draws.noisy()
    track = coop.run(lambda: FactorGraphSmoother(setup.motion), d, batched=False)
    s = coop.score(d, track, snap, bound, from_s=15.0)
    lo, hi = s.nees_band
    assert lo <= s.nees <= hi
    # its covariance is the bound's (the information recursion on the same model)
    np.testing.assert_allclose(track.covariance[0, -1], bound.marginal[-1], rtol=0.05,
                               atol=1e-4)  # fmt: skip
    # Monte Carlo of 6 draws over 25 s: within a third of the bound either way
    ratio = s.rms_h_m / s.motion_h_m
    assert np.all((ratio > 0.67) & (ratio < 1.5)), ratio
    assert np.all(s.rms_h_m[s.denied] <= 1.2 * s.snapshot_h_m[s.denied])
