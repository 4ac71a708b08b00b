"""emulator/fix/api.py: the estimator API, its inputs and its checks."""

from __future__ import annotations

import numpy as np

from emulator.fix.api import RANGES_BOUND, checked_covariance


def test_ranges_bound_is_an_explicit_choice() -> None:
    assert checked_covariance(RANGES_BOUND, "x") is None
    assert checked_covariance(np.eye(4), "x") is not None


def test_needs_say_what_is_missing() -> None:
    from emulator.fix.api import Needs
    from protocol.ranging import RangingMode

    one_way = Needs()
    assert one_way.missing(RangingMode.ONE_WAY, ("baro",)) is None
    why = one_way.missing(RangingMode.BOTH, ())
    assert why is not None and "'both' is not one it uses (it uses: one_way)" in why
    baro = Needs(modes=frozenset(RangingMode), baro=True)
    assert baro.missing(RangingMode.TWO_WAY, ()) == (
        "it needs the leader's baro, which the scenario does not fit"
    )
    assert one_way.ranges_needed(RangingMode.ONE_WAY) == 4
    assert baro.ranges_needed(RangingMode.TWO_WAY) == 3
    assert Needs(min_ranges=5).ranges_needed(RangingMode.ONE_WAY) == 5
