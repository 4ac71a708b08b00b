"""The snapshot methods of the ranges alone as estimators: ``paper``, ``closed_form``, ``wls``.

Each has a vectorised :meth:`solve` over epochs (:class:`Measurements` with
any leading axes) and a per-frame :meth:`fix` that is :meth:`solve` of the
frame as a batch of one: the leader and replay call ``fix``, the navigation
study calls ``solve`` on thousands of epochs, and the two give the same bits
(tests/test_estimators.py, over the whole flight).

- ``paper``, ``closed_form``, ``wls``: one-way snapshot fixes of the ranges
  alone (:func:`emulator.fix.snapshot.solve.solve_fix`);

(:mod:`emulator.fix.registry` holds the names and what each needs.)
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from emulator.fix.api import EstimatorFix, FrameInput, Needs
from emulator.fix.measurements import Measurements, answer
from emulator.fix.snapshot.solve import Fix, SnapshotMethod, solve_fix
from protocol.ranging import RangingMode

__all__ = ["Snapshot"]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


class Snapshot:
    """``paper``, ``closed_form``, ``wls``: a one-way fix of the frame's ranges alone."""

    needs = Needs(modes=frozenset({RangingMode.ONE_WAY}))

    def __init__(self, method: SnapshotMethod) -> None:
        self.method: SnapshotMethod = method

    def solve(self, m: Measurements) -> Fix:
        return solve_fix(m.anchors, m.ranges, prior=m.prior, method=self.method, sigma_m=m.sigma)

    def fix(self, frame: FrameInput) -> EstimatorFix:
        return answer(self.solve(Measurements.of(frame)))
