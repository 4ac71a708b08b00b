"""Geometry of a fix: dilution of precision and the Cramér-Rao bound.

Both from the line-of-sight matrix H (unit vectors to the anchors and a 1 for
the clock bias), vectorised over leading epoch axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from emulator.fix.solvers import line_of_sight_matrix
from emulator.truth.geodesy import enu_rotation, enu_rotation_one
from emulator.truth.portable import gram, matmul, outer_sandwich, safe_inv

__all__ = ["Dop", "crb", "dop", "safe_inv"]

F64 = NDArray[np.float64]

#: anchors (n, 3), or a matrix (n, n): one epoch
_ONE_EPOCH = 2


@dataclass(frozen=True)
class Dop:
    """Dilution of precision in the local east/north/up frame at the fix, each (...)."""

    gdop: F64
    pdop: F64
    hdop: F64
    vdop: F64
    tdop: F64
    edop: F64
    ndop: F64


def crb(anchors: ArrayLike, position: ArrayLike, sigma_m: ArrayLike) -> F64:
    """Cramér-Rao covariance (..., 4, 4) of (x, y, z, b), ECEF m^2.

    sigma^2 (H^T W H)^-1 with W = diag(1 / sigma_i^2): the bound for unbiased
    estimators under independent Gaussian range noise (Kay, Fundamentals of
    Statistical Signal Processing I, sec. 3.7). ``anchors (..., n, 3)``,
    ``position (..., 3)``, ``sigma_m`` scalar or (..., n) m.
    """
    a = np.asarray(anchors, dtype=float)
    h = line_of_sight_matrix(np.asarray(position, dtype=float), a)
    w = np.broadcast_to(1.0 / np.asarray(sigma_m, dtype=float) ** 2, a.shape[:-1])
    info = gram(h, w)
    return safe_inv(info)


def dop(anchors: ArrayLike, position: ArrayLike) -> Dop:
    """DOP of pseudo-ranging from ``anchors (..., n, 3)`` at ``position (..., 3)``.

    Q = (H^T H)^-1 with H the unit line-of-sight rows and a 1 for the bias;
    the position block is rotated into local east/north/up at the position
    (Misra & Enge, Global Positioning System, sec. 6.1).
    """
    a = np.asarray(anchors, dtype=float)
    p = np.asarray(position, dtype=float)
    if a.ndim == _ONE_EPOCH and p.shape == (3,):
        return _dop_one(a, p)
    h = line_of_sight_matrix(p, a)
    q = safe_inv(gram(h))
    rot = enu_rotation(p)
    # a singular geometry's inverse is inf (its rotation NaN); a numerically singular one
    # can round a variance below zero: NaN there
    with np.errstate(invalid="ignore"):
        q_enu = outer_sandwich(rot, q[..., :3, :3])
        e, n, u = q_enu[..., 0, 0], q_enu[..., 1, 1], q_enu[..., 2, 2]
        return _dop(e, n, u, q[..., 3, 3])


def _dop_one(a: F64, p: F64) -> Dop:
    """:func:`dop` of one epoch with 4x4 and 3x3 products (no batch einsum): the
    leader's call once a frame, about five times faster than the batch path."""
    diff = p - a
    h = np.empty((a.shape[0], 4))
    h[:, :3] = diff / np.sqrt((diff * diff).sum(axis=1))[:, None]
    h[:, 3] = 1.0
    q = safe_inv(gram(h))
    rot = enu_rotation_one(p)
    with np.errstate(invalid="ignore"):  # a singular geometry: inf and NaN, as the batch's
        q_enu = matmul(matmul(rot, q[:3, :3]), rot.T)
        return _dop(q_enu[0, 0], q_enu[1, 1], q_enu[2, 2], q[3, 3])


def _dop(e: F64, n: F64, u: F64, t: F64) -> Dop:
    return Dop(
        gdop=np.sqrt(e + n + u + t),
        pdop=np.sqrt(e + n + u),
        hdop=np.sqrt(e + n),
        vdop=np.sqrt(u),
        tdop=np.sqrt(t),
        edop=np.sqrt(e),
        ndop=np.sqrt(n),
    )
