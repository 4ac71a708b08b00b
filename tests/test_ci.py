"""emulator/coop/ci.py: the distributed filter on exact data and by Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.coop.ci import DistributedFilter, FilterStart
from emulator.study import cooperative as coop
from emulator.study import cooperative_bounds as bounds
from tests import coop_draws


@pytest.mark.slow
@pytest.mark.parametrize("intersection", [True, False])
def test_the_filter_is_exact_on_exact_data(intersection: bool) -> None:
    d = coop_draws.exact()
    track = coop.run(lambda: DistributedFilter(intersection=intersection), d, batched=True)
    assert d.denied[-1].sum() == 3  # three UAVs without GNSS by the end
    assert float(np.abs(track.position - d.truth.position[None]).max()) <= 1e-6


def test_the_filter_starts_a_uav_without_gnss_from_its_start() -> None:
    flight = coop_draws.paper_flight()
    setup = coop.CoopSetup(jammers=(coop_draws.jammed(start_s=0.0),), duration_s=10.0, seeds=1,
                           exact=True)  # fmt: skip
    d = coop.draw(flight, setup)
    with pytest.raises(ValueError, match="no GNSS at the first epoch"):
        DistributedFilter().step(d.epochs[0])
    start = FilterStart(d.truth.position[0] + 3.0, 5.0)
    track = coop.run(lambda: DistributedFilter(start=start), d, batched=True)
    err = np.abs(track.position[0, -1] - d.truth.position[-1])
    assert float(err.max()) < 1e-3  # exact ranges and the two anchors pull it in


@pytest.mark.slow
def test_the_distributed_filter_is_consistent_only_with_intersection() -> None:
    setup, d, snap, bound = coop_draws.noisy()
    ci = coop.score(d, coop.run(lambda: DistributedFilter(setup.motion), d, batched=True),
                    snap, bound, from_s=15.0)  # fmt: skip
    naive = coop.score(
        d, coop.run(lambda: DistributedFilter(setup.motion, intersection=False), d, batched=True),
        snap, bound, from_s=15.0,
    )  # fmt: skip
    # covariance intersection is conservative: NEES below the band's top, never above it
    assert ci.nees < ci.nees_band[1]
    # counting a neighbour's information twice: far overconfident
    assert naive.nees > 10.0 * naive.nees_band[1]
    # the denied UAVs within 1.2x their snapshot bound; nothing beats the motion bound
    assert np.all(ci.rms_h_m[ci.denied] <= 1.2 * ci.snapshot_h_m[ci.denied])
    assert np.all(ci.rms_h_m >= 0.7 * ci.motion_h_m)


@pytest.mark.slow
def test_with_no_gnss_at_all_the_filter_holds_the_formation() -> None:
    """The weights near 1 keep covariance intersection from inflating the free directions
    (translation, rotation) ten times a second: the formation's shape holds."""
    flight = coop_draws.paper_flight()
    setup = coop.CoopSetup(jammers=(coop_draws.jammed(keep=(), start_s=5.0),), duration_s=40.0,
                           seeds=4)  # fmt: skip
    d = coop.draw(flight, setup)
    track = coop.run(lambda: DistributedFilter(setup.motion), d, batched=True)
    s = coop.score(d, track, bounds.snapshot_bound(d, setup), bounds.motion_bound(d, setup),
                   from_s=15.0)  # fmt: skip
    assert s.relative_rms_m < 1.0 and s.nees < s.nees_band[1]
