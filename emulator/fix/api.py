"""The estimator API (version 2): what every fix method, built-in or yours, implements.

An estimator is one object the leader's flight software builds once and calls
once a frame with a :class:`FrameInput`: everything the leader measured in
the frame and nothing of truth. It answers an :class:`EstimatorFix` or None
(no fix this frame). The same objects run in the leader, in replay and in the
navigation study; the built-ins are registered by name in
:mod:`emulator.fix.registry`, and so is yours::

    [fix]
    method = "mypackage.mymodule:MyEstimator"   # or an entry point's name

    [fix.options]                 # keyword arguments of MyEstimator(...)
    iterations = 5

``MyEstimator(**options)`` is built once; its class attribute ``needs``
(:class:`Needs`) says which ranging modes and sensors it uses, and a
scenario that lacks one is refused when the run is planned, with one error
naming the method. docs/PLUGINS.md walks through two complete examples.

Covariance: every fix states one. Give the (4, 4) covariance of x, y, z
(ECEF m) and b (m), symmetric and positive definite, or :data:`RANGES_BOUND`
to have the run report the Cramér-Rao bound of the ranges the fix used (an
explicit choice: it ignores the baro or any prior the estimator used, so it
overstates sigma_v when a height was used). Anything else marks the frame
unusable with the reason, as an exception in ``fix()`` does: the run goes on,
counts the frame in its summary's ``estimator_errors`` and logs the first
traceback.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Final, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from protocol.ranging import RangingMode

if TYPE_CHECKING:
    from emulator.fix.snapshot.solve import Fix

__all__ = [
    "RANGES_BOUND",
    "Estimator",
    "EstimatorError",
    "EstimatorFix",
    "FixEpoch",
    "FrameInput",
    "Needs",
    "RangeInput",
    "SensorReading",
    "checked_covariance",
]

F64 = NDArray[np.float64]
Vec3 = tuple[float, float, float]

#: Where a fix stands in time: the frame's epoch (the mean of its receptions) or its
#: last reception (a filter that steps from range to range ends there).
FixEpoch = Literal["epoch", "last_rx"]


class _RangesBound:
    """The covariance sentinel: "report the Cramér-Rao bound of my ranges"."""

    def __repr__(self) -> str:
        return "RANGES_BOUND"


#: An estimator's explicit choice of no covariance of its own (module docstring).
RANGES_BOUND: Final = _RangesBound()


class EstimatorError(ValueError):
    """An estimator's answer that the run cannot use (the message says why)."""


@dataclass(frozen=True)
class RangeInput:
    """One member's measurements of the frame.

    ``reported_ecef_m`` is the position the member reported; ``anchor_ecef_m``
    is that position moved by the leader's own displacement between this
    reception and the fix epoch (inertial dead reckoning), so that a range to
    the anchor is a range from the leader at the epoch (equal to the reported
    position when ``[fix] align = false``). ``one_way_m`` is c (t_rx - t_tx),
    ``pseudorange_m`` the same referred to the epoch with the leader's clock
    rate (both NaN in two_way mode); ``two_way_m`` the double-sided round-trip
    range at the reception (NaN in one_way mode).
    """

    sysid: int
    reported_ecef_m: Vec3
    anchor_ecef_m: Vec3
    sigma_m: float  # the member's stated accuracy, at least 1 cm
    t_rx_s: float  # reception, on the leader's clock, s
    t_tx_s: float  # the member's send timestamp, s
    one_way_m: float
    pseudorange_m: float
    two_way_m: float


@dataclass(frozen=True)
class SensorReading:
    """The leader's own sensors at one instant of its clock (NaN / None: not fitted)."""

    t_s: float
    baro_height_m: float  # above the WGS-84 ellipsoid
    velocity_ecef_mps: Vec3 | None  # the inertial velocity
    #: the clock bias measured directly (ranging mode both: one-way minus two-way), m
    clock_bias_m: float = math.nan


@dataclass(frozen=True)
class FrameInput:
    """What the leader measured in one frame (nothing of truth)."""

    frame: int
    mode: RangingMode
    epoch_s: float  # the fix epoch, on the leader's clock, s (the mean of the receptions)
    ranges: tuple[RangeInput, ...]
    at_epoch: SensorReading
    at_last_rx: SensorReading  # the same sensors at the frame's last reception
    baro_sigma_m: float
    members_heard: int
    #: the previous usable fix carried forward by dead reckoning, and its bias; None at first
    prior_ecef_m: Vec3 | None = None
    prior_bias_m: float | None = None

    @property
    def baro_height_m(self) -> float:
        return self.at_epoch.baro_height_m

    def measured(self) -> tuple[F64, F64, F64]:
        """Anchors (n, 3), the ranges of this mode (n,) and their sigmas (n,) as arrays."""
        anchors = np.array([r.anchor_ecef_m for r in self.ranges], dtype=float)
        if self.mode is RangingMode.ONE_WAY:
            z = np.array([r.pseudorange_m for r in self.ranges])
        else:
            z = np.array([r.two_way_m for r in self.ranges])
        sigma = np.array([r.sigma_m for r in self.ranges])
        return anchors, z, sigma


@dataclass(frozen=True)
class EstimatorFix:
    """An estimator's answer: ECEF position and clock bias (m), covariance, flags."""

    position_ecef_m: Vec3
    bias_m: float
    #: (4, 4) of x, y, z, b in m^2, or RANGES_BOUND (module docstring)
    covariance: F64 | _RangesBound
    #: FixStatus flags (protocol.status): 0 is a clean fix
    status: int = 0
    #: the members whose ranges the fix used (None: all of the frame's)
    members_used: int | None = None
    epoch: FixEpoch = "epoch"
    #: the built-ins' whole solution (roots, DOP, residuals); a plug-in leaves it None
    solution: Fix | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Needs:
    """What an estimator uses: checked against the scenario when the run is planned."""

    modes: frozenset[RangingMode] = frozenset({RangingMode.ONE_WAY})
    baro: bool = False
    inertial: bool = False
    #: the fewest ranges a frame needs for a fix (None: the mode's, protocol.ranging)
    min_ranges: int | None = None
    #: a filter: its covariance carries the past, so the leader does not hold it to the
    #: bound of one frame's planned geometry (emulator.fix.snapshot.plan_check); a snapshot is
    tracking: bool = False

    def ranges_needed(self, mode: RangingMode) -> int:
        return mode.min_ranges if self.min_ranges is None else self.min_ranges

    def missing(self, mode: RangingMode, sensors: Sequence[str]) -> str | None:
        """Why a scenario with ``mode`` and ``sensors`` cannot run this estimator, or None."""
        if mode not in self.modes:
            modes = ", ".join(sorted(m.value for m in self.modes))
            return f"[ranging] mode {mode.value!r} is not one it uses (it uses: {modes})"
        for name in ("baro", "inertial"):
            if getattr(self, name) and name not in sensors:
                return f"it needs the leader's {name}, which the scenario does not fit"
        return None


@runtime_checkable
class Estimator(Protocol):
    """What the leader calls once a frame."""

    def fix(self, frame: FrameInput) -> EstimatorFix | None: ...


def checked_covariance(cov: object, who: str) -> F64 | None:
    """``cov`` as a (4, 4) float array (None for RANGES_BOUND); an EstimatorError naming
    ``who`` when it is not a symmetric, positive definite 4x4 matrix of finite numbers."""
    if cov is RANGES_BOUND:
        return None
    if cov is None:
        raise EstimatorError(
            f"{who}: covariance None; give a (4, 4) matrix or RANGES_BOUND (emulator.fix.api)"
        )
    p = np.asarray(cov, dtype=float)
    if p.shape != (4, 4):
        raise EstimatorError(f"{who}: covariance of shape {p.shape}, expected (4, 4) of x, y, z, b")
    if not bool(np.all(np.isfinite(p))):
        raise EstimatorError(f"{who}: covariance has a value that is not finite")
    scale = float(np.max(np.abs(p)))
    if float(np.max(np.abs(p - p.T))) > 1e-9 * scale:
        raise EstimatorError(f"{who}: covariance is not symmetric")
    if not _positive_definite(p):
        raise EstimatorError(f"{who}: covariance is not positive definite")
    return p


def _positive_definite(p: F64) -> bool:
    """Cholesky in Python floats (a decision only: no BLAS, the same on every machine)."""
    n = p.shape[0]
    low = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = float(p[i, j]) - sum(low[i][k] * low[j][k] for k in range(j))
            if i == j:
                if not s > 0.0:
                    return False
                low[i][i] = math.sqrt(s)
            else:
                low[i][j] = s / low[j][j]
    return True
