"""protocol/status.py: FixStatus flags and the one rule for a usable fix."""

from __future__ import annotations

import numpy as np

from protocol.status import MIN_RANGES, MIN_RANGES_AIDED, UNUSABLE, FixStatus, usable


def test_warnings_keep_a_fix_errors_do_not() -> None:
    warnings = [FixStatus.OK, FixStatus.AMBIGUOUS, FixStatus.COMPLEX_ROOTS, FixStatus.EXCLUDED]
    errors = [FixStatus.DEGENERATE, FixStatus.NOT_CONVERGED, FixStatus.UNAVAILABLE,
              FixStatus.SUSPECT, FixStatus.INTEGRITY, FixStatus.ESTIMATOR_ERROR]  # fmt: skip
    assert usable([int(f) for f in warnings]).all()
    assert not usable([int(f) for f in errors]).any()
    assert all(f & UNUSABLE for f in errors) and not any(f & UNUSABLE for f in warnings)


def test_too_few_ranges_is_no_fix() -> None:
    assert MIN_RANGES == 4 and MIN_RANGES_AIDED == 3
    got = usable(np.zeros(4, dtype=np.int64), np.array([4, 3, 2, 0]))
    assert got.tolist() == [True, True, False, False]


def test_the_flags_fit_the_wire() -> None:
    """TELEMETRIC_FIX.status is a uint16: every flag, and all of them at once, fit."""
    assert max(int(f) for f in FixStatus) < 2**16
    assert sum(int(f) for f in FixStatus) < 2**16
