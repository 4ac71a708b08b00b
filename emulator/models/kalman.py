"""The scalar Kalman update every filter of the project makes: the leader's EKF, each
member's cooperative filter and the study's distributed filters.

One measurement ``z = h x + e``, ``var e = r``, taken into the state ``x (..., n)``
with covariance ``P (..., n, n)`` in Joseph form (Bucy & Joseph, Filtering for
Stochastic Processes, 1968; Bar-Shalom, Li & Kirubarajan, sec. 5.2.3), which
keeps ``P`` symmetric and positive definite in floating point:

    s = h P h' + r,  k = P h' / s,  x += k nu,  P = (I - k h) P (I - k h)' + r k k'

Only bit-portable arithmetic (emulator.truth.portable), over any leading axes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from emulator.truth.portable import dot, matvec, outer_sandwich

__all__ = ["scalar_update", "symmetric"]

F64 = NDArray[np.float64]


def symmetric(p: F64) -> F64:
    """(P + P') / 2 of covariances (..., n, n): rounding's asymmetry removed."""
    return np.asarray(0.5 * (p + np.swapaxes(p, -1, -2)))


def scalar_update(
    x: F64, p: F64, h: F64, innovation: F64, var: F64, use: ArrayLike = True
) -> tuple[F64, F64, F64]:
    """One scalar update of every filter of the batch: x (..., n), P (..., n, n), rows
    ``h`` (..., n), ``innovation`` (...) and its variance ``var`` (...), m^2.

    A filter whose ``use`` is False, whose innovation is not finite or whose variance
    is infinite keeps its state. Returns x, P and the normalised innovation squared
    (NaN where not used).
    """
    ph = matvec(p, h)
    s = dot(h, ph) + var
    nis = innovation**2 / s
    ok = np.asarray(use, dtype=bool) & np.isfinite(innovation) & np.isfinite(s) & (s > 0.0)
    k = np.where(ok[..., None], ph / np.where(ok, s, 1.0)[..., None], 0.0)
    x = x + k * np.where(ok, innovation, 0.0)[..., None]
    a = np.eye(x.shape[-1]) - (k[..., :, None] * h[..., None, :])
    p = outer_sandwich(a, p) + np.where(ok, var, 0.0)[..., None, None] * (
        k[..., :, None] * k[..., None, :]
    )
    return x, p, np.where(ok, nis, np.nan)
