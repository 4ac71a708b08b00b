"""Geometry of a fix: dilution of precision and the Cramér-Rao bound.

Both from the line-of-sight matrix H (unit vectors to the anchors and a 1 for
the clock bias), vectorised over leading epoch axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from emulator.kernels.solvers import line_of_sight_matrix
from emulator.truth.geodesy import enu_rotation, enu_rotation_one
from emulator.truth.portable import gram, inv_det_one, outer_sandwich, safe_inv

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
    """:func:`dop` of one epoch in Python floats: the numpy steps of the one-epoch path
    (unit rows, ``portable.gram``, ``portable.inv_det``, ``R Q R^T`` by ``portable.matmul``)
    operation for operation, so the same bits (tests/test_dop.py), without some forty
    calls on 4x4 arrays; the leader's call once a frame."""
    pl = p.tolist()
    h: list[list[float]] = []
    for ax, ay, az in a.tolist():
        dx, dy, dz = pl[0] - ax, pl[1] - ay, pl[2] - az
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        if r == 0.0:  # the position on an anchor: no line of sight, no DOP
            return _dop(math.nan, math.nan, math.nan, math.nan)
        h.append([dx / r, dy / r, dz / r, 1.0])
    g = [[0.0] * 4 for _ in range(4)]
    for j in range(4):
        for k in range(4):
            acc = h[0][j] * h[0][k]
            for row in h[1:]:
                acc = acc + row[j] * row[k]
            g[j][k] = acc
    q, _ = inv_det_one(g)
    rot = enu_rotation_one(p).tolist()
    m = [[(ri[0] * q[0][j] + ri[1] * q[1][j]) + ri[2] * q[2][j] for j in range(3)] for ri in rot]
    e, n, u = ((m[i][0] * rot[i][0] + m[i][1] * rot[i][1]) + m[i][2] * rot[i][2] for i in range(3))
    with np.errstate(invalid="ignore"):  # a singular geometry: NaN, as the batch's
        return _dop(e, n, u, q[3][3])


def _dop(e: F64 | float, n: F64 | float, u: F64 | float, t: F64 | float) -> Dop:
    """The DOPs of the diagonal of Q in east/north/up and the bias (arrays or floats)."""
    return Dop(
        gdop=np.sqrt(e + n + u + t),
        pdop=np.sqrt(e + n + u),
        hdop=np.sqrt(e + n),
        vdop=np.sqrt(u),
        tdop=np.sqrt(t),
        edop=np.sqrt(e),
        ndop=np.sqrt(n),
    )
