"""The leader's path on the surface of constant height: its ODE, integrated by RK4.

The state (phi, lam, alpha) obeys the equations of emulator.truth.trajectory's
docstring; :func:`integrate` steps them with the classical fourth-order
Runge-Kutta method in Python floats (the same bits on every machine) and
:class:`RungeKuttaPath` is the cubic Hermite dense output of its nodes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.truth.elementary import sincos_f
from emulator.truth.geodesy import WGS84_A_M, WGS84_E2

__all__ = ["RungeKuttaPath", "integrate"]

F64 = NDArray[np.float64]

#: The longest integration step along the path, m, and the step as a fraction of a turn's radius
_MAX_STEP_M = 250.0
_STEP_PER_RADIUS = 0.01
#: ... and on a geodesic (no turn), whose scale is the Earth's radius: RK4's error per
#: step, (h / R)^5 R, and the interpolation's, h^4 / (384 R^3), are below 1e-11 m
_GEODESIC_STEP_M = 1000.0


class RungeKuttaPath:
    """One piece of the leader's path integrated by classical RK4 in equal steps.

    Nodes ``s_k = s0 + k h`` with their states and derivatives; between nodes
    the cubic Hermite interpolant (Hairer, Norsett & Wanner, Solving Ordinary
    Differential Equations I, sec. II.6). All arithmetic is in Python floats
    (IEEE 754, no fused or reordered operations): the bits are the machine's
    last concern.
    """

    def __init__(
        self,
        rhs: Callable[[float, list[float]], list[float]],
        s0: float,
        s1: float,
        y0: list[float],
        max_step_m: float,
        dense: bool = True,
    ) -> None:
        n = max(1, math.ceil((s1 - s0) / max_step_m))
        h = (s1 - s0) / n
        y = list(y0)
        f = rhs(s0, y)
        ys, fs = [y], [f]
        for k in range(n):
            s = s0 + k * h
            k1 = f
            k2 = rhs(s + 0.5 * h, [y[j] + 0.5 * h * k1[j] for j in range(3)])
            k3 = rhs(s + 0.5 * h, [y[j] + 0.5 * h * k2[j] for j in range(3)])
            k4 = rhs(s + h, [y[j] + h * k3[j] for j in range(3)])
            y = [y[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]) for j in range(3)]
            f = rhs(s0 + (k + 1) * h, y)
            if dense:
                ys.append(y)
                fs.append(f)
        self.s0, self.s1, self.step = s0, s1, h
        self.end = y
        self._y = np.array(ys)
        self._f = np.array(fs)

    def __call__(self, s: F64) -> F64:
        """States (3, len(s)) at arc lengths ``s`` inside the piece."""
        u = (np.asarray(s, dtype=float) - self.s0) / self.step
        i = np.clip(np.floor(u).astype(np.int64), 0, len(self._y) - 2)
        x = (u - i)[:, None]
        x2, x3 = x * x, x * x * x
        h10, h01, h11 = x3 - 2.0 * x2 + x, -2.0 * x3 + 3.0 * x2, x3 - x2
        y, f, h = self._y, self._f, self.step
        out = y[i] + (h01 * (y[i + 1] - y[i]) + h * (h10 * f[i] + h11 * f[i + 1]))
        return np.asarray(out.T)


@dataclass(frozen=True)
class _Piece:
    """One integrated piece of the leader's path, valid for s in [s0, s1]."""

    s0: float
    s1: float
    segment: int
    sol: RungeKuttaPath | None  # None: the ECEF chord


def _make_rhs(
    h: float, kappa0: float, dkappa: float, s0: float
) -> Callable[[float, list[float]], list[float]]:
    """Right-hand side with curvature kappa(s) = kappa0 + dkappa * (s - s0)."""

    def rhs(s: float, y: list[float]) -> list[float]:
        phi, _lam, alpha = y
        sp, cp = sincos_f(phi)
        sa, ca = sincos_f(alpha)
        w2 = 1.0 - WGS84_E2 * sp * sp
        n = WGS84_A_M / math.sqrt(w2)
        m = WGS84_A_M * (1.0 - WGS84_E2) / (w2 * math.sqrt(w2))
        kappa = kappa0 + dkappa * (s - s0)
        return [
            ca / (m + h),
            sa / ((n + h) * cp),
            kappa + sa * (sp / cp) / (n + h),
        ]

    return rhs


def integrate(
    h: float, y0: list[float], s0: float, s1: float, kappa0: float, dkappa: float, dense: bool
) -> RungeKuttaPath:
    kmax = max(abs(kappa0), abs(kappa0 + dkappa * (s1 - s0)))
    step = _GEODESIC_STEP_M if kmax == 0.0 else min(_MAX_STEP_M, _STEP_PER_RADIUS / kmax)
    return RungeKuttaPath(_make_rhs(h, kappa0, dkappa, s0), s0, s1, y0, step, dense)
