"""protocol/events.py: the events a datagram carries, and which values are impossible."""

from __future__ import annotations

import math

import numpy as np

from protocol.events import (
    MAX_ECEF_M,
    MAX_TIME_PS,
    Beacon,
    FixReport,
    Heartbeat,
    Truth,
    as_vec3,
    invalid,
)


def test_as_vec3_is_a_plain_float_triple() -> None:
    v = as_vec3(np.array([1.0, 2.5, -3.0]))
    assert v == (1.0, 2.5, -3.0) and all(type(x) is float for x in v)


def test_impossible_values_are_named() -> None:
    good = Beacon(2, 5, 1, 1_000, (4e6, 1e6, 4e6), 0.5)
    assert invalid(good) is None and invalid(Heartbeat(2)) is None
    assert invalid(Beacon(2, 5, 1, 1_000, (math.nan, 0.0, 0.0), 0.5)) == (
        "beacon position not finite or out of range"
    )
    assert invalid(Beacon(2, 5, 1, 1_000, (2 * MAX_ECEF_M, 0.0, 0.0), 0.5)) is not None
    assert (
        invalid(Beacon(2, -1, 1, 1_000, (0.0, 0.0, 0.0), 0.5))
        == "beacon time or frame out of range"
    )
    assert invalid(Beacon(2, 5, 1, MAX_TIME_PS, (0.0, 0.0, 0.0), 0.5)) is not None
    truth = Truth(2, 5, 100, 1.5, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    assert invalid(truth) == "truth not finite or fraction outside [0, 1)"
    bad_fix = FixReport.unavailable(1, -3, 0, 4)
    assert invalid(bad_fix) == "fix frame out of range"
