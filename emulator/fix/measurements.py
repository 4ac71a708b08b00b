"""Measurements as arrays and fixes as answers: what the estimators' two paths share.

:class:`Measurements` holds epochs' measurements as arrays with any leading
axes (none for one frame, the leader's; thousands for the study's batch);
:func:`one_root_fix` makes the Fix of an estimator with one solution,
:func:`answer` a Fix as the estimator API's answer, and :func:`checked_fix`
a plug-in's answer as a Fix (checked).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.fix.api import (
    RANGES_BOUND,
    EstimatorError,
    EstimatorFix,
    FrameInput,
    checked_covariance,
)
from emulator.fix.snapshot.solve import Fix
from emulator.truth.portable import norm
from protocol.ranging import RangingMode
from protocol.status import FixStatus

__all__ = ["Measurements", "answer", "checked_fix", "one_root_fix"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True)
class Measurements:
    """Epochs' measurements as arrays (leading axes: the epochs; none for one frame)."""

    mode: RangingMode
    anchors: F64  # (..., n, 3) at the epoch
    ranges: F64  # (..., n): pseudo-ranges at the epoch (one_way), two-way ranges otherwise
    sigma: F64  # (..., n)
    height_m: F64  # (...) the baro's
    baro_sigma_m: float
    prior: F64 | None = None  # (..., 3) the previous fix carried forward
    clock_bias_m: F64 | None = None  # (...) measured directly (both)

    @classmethod
    def of(cls, frame: FrameInput) -> Measurements:
        anchors, z, sigma = frame.measured()
        clock = frame.at_epoch.clock_bias_m
        return cls(
            mode=frame.mode,
            anchors=anchors,
            ranges=z,
            sigma=sigma,
            height_m=np.asarray(frame.at_epoch.baro_height_m),
            baro_sigma_m=frame.baro_sigma_m,
            prior=None if frame.prior_ecef_m is None else np.array(frame.prior_ecef_m),
            clock_bias_m=None if math.isnan(clock) else np.asarray(clock),
        )


def one_root_fix(
    position: F64,
    bias: F64,
    status: I64,
    res: F64,
    m: Measurements,
    method: str,
    covariance: F64 | None,
    used: I64 | None = None,
) -> Fix:
    """A Fix of epochs from an estimator with one solution (no second root)."""
    shape = np.shape(bias)
    return Fix(
        position=position,
        bias=np.asarray(bias),
        status=np.asarray(status, dtype=np.int64),
        residual_rms_m=np.asarray(np.sqrt(np.mean(res**2, axis=-1))),
        chi2=np.asarray(np.sum((res / m.sigma) ** 2, axis=-1)),
        alt_position=position,
        alt_bias=np.asarray(bias),
        root_separation_m=np.zeros(shape),
        iterations=np.zeros(shape, dtype=np.int64),
        method=method,
        anchors=m.anchors,
        sigma_m=np.asarray(m.sigma),
        given_covariance=covariance,
        used=used,
    )


def answer(fix: Fix, epoch: str = "epoch") -> EstimatorFix:
    """One frame's Fix as the estimator API's answer (the solution kept whole)."""
    cov = fix.given_covariance
    used = None if fix.used is None else int(fix.used)
    p = fix.position
    return EstimatorFix(
        position_ecef_m=(float(p[0]), float(p[1]), float(p[2])),
        bias_m=float(fix.bias),
        covariance=RANGES_BOUND if cov is None else cov,
        status=int(fix.status),
        members_used=used,
        epoch="last_rx" if epoch == "last_rx" else "epoch",
        solution=fix,
    )


def checked_fix(frame: FrameInput, out: EstimatorFix, method: str) -> Fix:
    """A plug-in's answer to ``frame`` as a Fix, checked: an EstimatorError naming
    ``method`` when the run cannot use it (emulator.fix.api)."""
    who = f"method {method!r}"
    cov = checked_covariance(out.covariance, who)
    try:
        position = np.array(out.position_ecef_m, dtype=float).reshape(3)
        bias = float(out.bias_m)
    except (TypeError, ValueError) as exc:
        raise EstimatorError(f"{who}: position or bias not numbers: {exc}") from None
    finite = bool(np.all(np.isfinite(position)) and np.isfinite(bias))
    status = int(out.status) | (0 if finite else int(FixStatus.DEGENERATE))
    m = Measurements.of(frame)
    res = m.ranges - norm(m.anchors - position)
    if frame.mode is RangingMode.ONE_WAY:
        res = res - bias
    n = len(frame.ranges)
    used = n if out.members_used is None else int(out.members_used)
    if not 0 <= used <= n:
        raise EstimatorError(f"{who}: members_used {used} of a frame of {n} ranges")
    return one_root_fix(
        position, np.asarray(bias), np.asarray(status), res, m, method, cov, np.asarray(used)
    )
