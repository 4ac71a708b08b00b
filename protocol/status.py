"""FixStatus: the flags of a telemetric fix, and the one rule for a usable fix.

The flags travel in TELEMETRIC_FIX.status and in metrics.sqlite's ``status``
column; docs/EMULATOR.md ("metrics.sqlite") lists them. Whether a fix is usable
is decided here only (the solver, the leader, the ground and the study ask
:func:`usable`).
"""

from __future__ import annotations

import enum

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["MIN_RANGES", "MIN_RANGES_AIDED", "UNUSABLE", "FixStatus", "usable"]

#: Position and clock bias are four unknowns: a fix needs four ranges.
MIN_RANGES = 4


class FixStatus(enum.IntFlag):
    """Per-epoch flags of a fix; 0 is a clean fix."""

    OK = 0
    #: Both roots are physical and the deciding reference (the prior, or
    #: for n = 4 without one the anchors' local horizontal) does not tell them
    #: apart: the fix may be the other root. A warning, the fix is usable.
    AMBIGUOUS = 1
    #: The quadratic had a negative discriminant (noisy data): the double
    #: root, the closest real answer, was taken. A warning.
    COMPLEX_ROOTS = 2
    #: No root gave positive ranges or the geometry is singular.
    DEGENERATE = 4
    #: Gauss-Newton did not converge within its iterations.
    NOT_CONVERGED = 8
    #: The frame had fewer than four usable ranges: no fix (set by the leader).
    UNAVAILABLE = 16
    #: Two different beacons (or truth sidecars) claimed one member's slot in the
    #: frame: that member was left out and the frame is not trusted (set by the leader).
    SUSPECT = 32
    #: The residual (chi-square) test of the fix failed and no member could be
    #: excluded to pass it: a fault is present and not located (emulator.fix.snapshot.integrity).
    INTEGRITY = 64
    #: The residual test failed with every member and passed with one left
    #: out: that member was excluded and the fix solved without it. A warning.
    EXCLUDED = 128
    #: The estimator raised an error or gave an answer the run cannot use (a covariance
    #: that is not 4x4 positive definite, say): no fix this frame. The leader logs
    #: the first traceback; the summary counts these frames (``estimator_errors``).
    ESTIMATOR_ERROR = 256


#: Any of these flags makes a fix unusable; the others are warnings.
UNUSABLE = (
    FixStatus.DEGENERATE
    | FixStatus.NOT_CONVERGED
    | FixStatus.UNAVAILABLE
    | FixStatus.SUSPECT
    | FixStatus.INTEGRITY
    | FixStatus.ESTIMATOR_ERROR
)


#: With a baro height, three ranges are enough (two-way ranging, or one member
#: left out of four): the fewest a usable fix can have used.
MIN_RANGES_AIDED = MIN_RANGES - 1


def usable(status: ArrayLike, members_used: ArrayLike = MIN_RANGES) -> NDArray[np.bool_]:
    """Whether fixes with these flags (and this many ranges used) are usable, (...) bool.

    The leader decides when a frame has too few ranges for its estimator (it
    flags it UNAVAILABLE); below three no estimator here has a fix.
    """
    s = np.asarray(status, dtype=np.int64)
    return np.asarray(((s & int(UNUSABLE)) == 0) & (np.asarray(members_used) >= MIN_RANGES_AIDED))
