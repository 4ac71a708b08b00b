"""A position covariance as a beacon carries it: the six values of a symmetric 3 x 3.

RANGING_BEACON's ``cov_xx`` .. ``cov_zz`` extension fields (protocol/dialect.py)
hold the upper triangle row by row, ECEF m^2: xx, xy, xz, yy, yz, zz. No value
at all means the isotropic ``accuracy_m^2 I`` of the beacon's stated accuracy.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Cov6", "pack_covariance", "unpack_covariance"]

#: xx, xy, xz, yy, yz, zz, m^2
Cov6 = tuple[float, float, float, float, float, float]

_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def pack_covariance(covariance: ArrayLike) -> Cov6:
    """The six values of a symmetric covariance (3, 3) m^2, upper triangle row by row."""
    c = np.asarray(covariance, dtype=float)
    if c.shape != (3, 3):
        raise ValueError(f"covariance: expected shape (3, 3), got {c.shape}")
    a, b, d, e, f, g = (float(c[i, j]) for i, j in _UPPER)
    return (a, b, d, e, f, g)


def unpack_covariance(packed: Cov6 | None, accuracy_m: float) -> NDArray[np.float64]:
    """The covariance (3, 3) m^2 of six packed values, or ``accuracy_m^2 I`` when None."""
    if packed is None:
        return np.eye(3) * float(accuracy_m) ** 2
    if len(packed) != len(_UPPER):
        raise ValueError(f"covariance: expected 6 values, got {len(packed)}")
    xx, xy, xz, yy, yz, zz = packed
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
