"""The leader's clock as a line in time, from both kinds of range (ranging mode both).

For each member the one-way pseudo-range minus the two-way range is the
leader's clock bias at that reception plus timing noise: the members'
navigation error is in both and cancels. :func:`clock_from_both` fits the
line through them and leaves out a member whose two ranges disagree (a
meaconer moves the one-way range twice as much as the two-way one).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.fix.config import RANGE_SIGMA_FLOOR_M
from emulator.fix.snapshot.integrity import MIN_DOF_EXCLUSION, chi2_isf
from emulator.node.radio import RangeMeasurement
from emulator.truth.portable import dot
from protocol.timebase import Instant
from protocol.units import C_MPS

__all__ = ["MIN_LINE_FIT", "ClockLine", "clock_from_both", "epoch_of", "line_fit"]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: A clock line (bias and rate) needs this many members.
MIN_LINE_FIT = 2


def line_fit(t: F64, d: F64) -> tuple[float, float, float]:
    """Least-squares line ``d = c0 + c1 t``: intercept, slope, and the slope's standard
    error from the line's own scatter (NaN with fewer than three points)."""
    tm, dm = float(t.mean()), float(d.mean())
    tc = t - tm
    denom = float(dot(tc, tc))
    if not denom > 0.0:
        return dm, 0.0, math.nan
    slope = float(dot(tc, d - dm)) / denom
    if len(d) < 3:  # noqa: PLR2004 (a line through two points has no scatter)
        return dm - slope * tm, slope, math.nan
    resid = d - dm - slope * tc
    se = math.sqrt(float(dot(resid, resid)) / (len(d) - 2) / denom)
    return dm - slope * tm, slope, se


def epoch_of(ranges: list[RangeMeasurement]) -> Instant:
    """The frame's fix epoch: the mean of its receptions, on the leader's clock."""
    base = ranges[0].t_rx
    offsets = np.array([m.t_rx.minus(base) for m in ranges])
    return base.plus(float(offsets.mean()))


@dataclass(frozen=True)
class ClockLine:
    """The leader's clock bias as a straight line: ``bias_m`` at ``epoch``, ``rate_mps``."""

    epoch: Instant
    bias_m: float
    rate_mps: float

    def at(self, t: Instant) -> float:
        return self.bias_m + self.rate_mps * t.minus(self.epoch)


def clock_from_both(
    ranges: list[tuple[RangeMeasurement, float]], *, integrity: bool, false_alarm: float
) -> tuple[ClockLine, set[int]]:
    """``both``: the clock bias as a line in time (m at an epoch, m/s), and the
    members whose one-way range disagrees with their two-way one (a meaconer).

    For each member d_i = c (t_rx - t_tx) - r_i = b(t_rx_i) + timing noise: the
    members' navigation error is in both ranges and cancels. A straight line
    through d_i against t_rx_i gives b and its rate; a member whose residual
    fails the chi-square test (the radio's 1 cm timing floor, the configured
    false-alarm probability) is left out, the largest first, while two degrees
    of freedom remain.
    """
    measured = [m for m, _ in ranges]
    epoch = epoch_of(measured)
    t = np.array([m.t_rx.minus(epoch) for m in measured])
    d = np.array([C_MPS * m.t_rx.minus(Instant(m.t_tx_ps)) - r for m, r in ranges])
    keep = np.ones(len(d), dtype=bool)
    out: set[int] = set()
    while True:
        tk, dk = t[keep], d[keep]
        if len(dk) < MIN_LINE_FIT:
            return ClockLine(epoch, float(dk.mean()) if len(dk) else float("nan"), 0.0), out
        c0, c1, _ = line_fit(tk, dk)
        res = dk - (c0 + c1 * tk)
        dof = len(dk) - 2
        stat = float(np.sum((res / RANGE_SIGMA_FLOOR_M) ** 2))
        if not integrity or dof < MIN_DOF_EXCLUSION or stat <= chi2_isf(false_alarm, dof):
            return ClockLine(epoch, c0, c1), out
        worst = int(np.flatnonzero(keep)[np.argmax(np.abs(res))])
        keep[worst] = False
        out.add(measured[worst].sysid)
        log.info(
            "both: member %d's one-way and two-way ranges disagree: left out",
            measured[worst].sysid,
        )
