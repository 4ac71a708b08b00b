"""Your own estimator in the leader's flight software, without forking the project.

Set ``[fix] method = "package.module:Name"`` in the scenario (or ``--method``
on the command line). ``Name`` is a class the leader imports once, builds
with no arguments, and calls once a frame::

    class MyEstimator:
        def fix(self, frame: FrameInput) -> EstimatorFix | None: ...

:class:`FrameInput` holds everything the flight software measured in the
frame, never truth: each member's pseudo-range to its reported position (at
one epoch already: aligned for the leader's own motion and the bias rate,
as the built-in methods get them), with the member's stated sigma, the
leader's baro height and its sigma, and the previous fix carried forward.
Return an :class:`EstimatorFix` (position, clock bias, covariance, status
flags), or None for no fix this frame. docs/examples/plugin_estimator.py is a
complete example; README, "Your own estimator", says how to run it.
"""

from __future__ import annotations

import importlib
import re
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = ["Estimator", "EstimatorFix", "FrameInput", "RangeInput", "is_plugin", "load_estimator"]

F64 = NDArray[np.float64]

_SPEC = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*")


@dataclass(frozen=True)
class RangeInput:
    """One member's pseudo-range of the frame: rho = |p - anchor| + b + error."""

    sysid: int
    anchor_ecef_m: tuple[float, float, float]  # the member's reported position
    pseudorange_m: float
    sigma_m: float  # the member's stated accuracy (at least 1 cm)


@dataclass(frozen=True)
class FrameInput:
    """What the leader measured in one frame (nothing of truth)."""

    frame: int
    epoch_s: float  # the fix epoch, on the leader's clock, s
    ranges: tuple[RangeInput, ...]
    baro_height_m: float  # m above the WGS-84 ellipsoid
    baro_sigma_m: float
    #: the previous fix carried forward by dead reckoning, and its bias; None at first
    prior_ecef_m: tuple[float, float, float] | None
    prior_bias_m: float | None


@dataclass(frozen=True)
class EstimatorFix:
    """An estimator's answer: ECEF position and clock bias (m), covariance, flags."""

    position_ecef_m: tuple[float, float, float]
    bias_m: float
    #: (4, 4) of x, y, z, b in m^2, or None if the estimator has none
    covariance: F64 | None = None
    #: FixStatus flags (protocol.status): 0 is a clean fix
    status: int = 0


@runtime_checkable
class Estimator(Protocol):
    """What the leader calls once a frame."""

    def fix(self, frame: FrameInput) -> EstimatorFix | None: ...


def is_plugin(method: str) -> bool:
    """Whether ``method`` names a plug-in (``package.module:Name``)."""
    return _SPEC.fullmatch(method) is not None


def load_estimator(spec: str) -> Estimator:
    """Import ``package.module:Name``, build it, check it has ``fix``; errors name the spec."""
    if not is_plugin(spec):
        raise ValueError(f"method {spec!r}: expected package.module:Name")
    module_name, _, name = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"method {spec!r}: cannot import {module_name}: {exc}") from None
    cls = getattr(module, name, None)
    if cls is None:
        raise ValueError(f"method {spec!r}: {module_name} has no {name}")
    estimator = cls()
    if not isinstance(estimator, Estimator):
        raise ValueError(f"method {spec!r}: {name} has no fix(frame) method")
    return estimator
