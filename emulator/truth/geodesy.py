"""Geodesy: WGS-84 and local east/north/up frames, in one place.

Every WGS-84 constant and every ENU frame of the project comes from here, in
pymap3d's parameter order (ECEF x, y, z, then the reference latitude,
longitude, height). The conversions a run stores are written here with the
bit-portable elementary functions of :mod:`emulator.truth.elementary` (the C
library's sin and atan2 differ in their last bit from one CPU to another);
they agree with pymap3d to 1e-9 m (tests/test_geodesy.py). pymap3d remains the
reference, and does what no digest sees (the plots' local frames).

Units: metres; angles in degrees unless a name says ``_rad``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

from emulator.truth.elementary import atan2, atan2_f, sincos, sincos_f
from emulator.truth.portable import cross, norm, outer_sandwich

__all__ = [
    "INV_A2",
    "INV_B2",
    "WGS84_A_M",
    "WGS84_B_M",
    "WGS84_E2",
    "WGS84_F",
    "GeodeticTrack",
    "ecef2enu_error",
    "ecef2geodetic",
    "ecef2geodetic_deg",
    "ecef2geodetic_rad",
    "ecef2local_en",
    "ecef2local_enu",
    "ecef2nedv",
    "enu_basis",
    "enu_rotation",
    "enu_rotation_one",
    "geodetic2ecef_rad",
    "radii_of_curvature",
    "sigma_hv",
]

F64 = NDArray[np.float64]
_R = F64 | float

#: WGS-84 semi-major axis, m, and flattening (NIMA TR8350.2).
WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
#: WGS-84 semi-minor axis a (1 - f), m.
WGS84_B_M = 6356752.314245179

#: the second eccentricity squared, e^2 / (1 - e^2)
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)
#: the radians in a degree (a multiplication, as math.radians does)
RAD_PER_DEG = math.pi / 180.0

#: the ellipsoid normal's scale, (x/a^2, y/a^2, z/b^2): the up of every ENU frame here
INV_A2 = 1.0 / WGS84_A_M**2
INV_B2 = 1.0 / WGS84_B_M**2


def radii_of_curvature(phi_rad: F64 | float) -> tuple[F64, F64]:
    """Meridian (M) and prime-vertical (N) radii of curvature of WGS-84, m."""
    sp = sincos(phi_rad)[0]
    w2 = 1.0 - WGS84_E2 * sp * sp
    n = WGS84_A_M / np.sqrt(w2)
    m = WGS84_A_M * (1.0 - WGS84_E2) / (w2 * np.sqrt(w2))
    return np.asarray(m), np.asarray(n)


def enu_basis(phi_rad: F64, lam_rad: F64) -> tuple[F64, F64, F64]:
    """East, north and up unit vectors in ECEF, each (..., 3), at geodetic phi, lam (rad)."""
    (sp, cp), (sl, cl) = sincos(phi_rad), sincos(lam_rad)
    east = np.stack([-sl, cl, np.zeros_like(sl)], axis=-1)
    north = np.stack([-sp * cl, -sp * sl, cp], axis=-1)
    up = np.stack([cp * cl, cp * sl, sp], axis=-1)
    return east, north, up


def enu_rotation(position: F64) -> F64:
    """Rows east, north, up (..., 3, 3) at ECEF ``position`` (..., 3) m.

    Up is the normal of the ellipsoid through the point, (x/a^2, y/a^2, z/b^2)
    normalised: exact on the ellipsoid, within 1e-7 rad at aircraft heights,
    and far cheaper than a geodetic conversion for a rotation.
    """
    x, y, z = position[..., 0], position[..., 1], position[..., 2]
    up = np.stack([x * INV_A2, y * INV_A2, z * INV_B2], axis=-1)
    up /= norm(up)[..., None]
    east = np.stack([-y, x, np.zeros_like(x)], axis=-1)
    east /= norm(east)[..., None]
    north = cross(up, east)
    return np.stack([east, north, up], axis=-2)


def sigma_hv(covariance: ArrayLike, position: ArrayLike) -> tuple[F64, F64]:
    """Horizontal sqrt(east^2 + north^2) and vertical 1-sigma (...,) m of ECEF position
    covariances (..., 3, 3) m^2 (a larger covariance: its first three rows) at ECEF
    ``position`` (..., 3) m: what every fix states, the leader's and the members'."""
    c = np.asarray(covariance, dtype=float)[..., :3, :3]
    enu = outer_sandwich(enu_rotation(np.asarray(position, dtype=float)), c)
    with np.errstate(invalid="ignore"):
        return np.sqrt(enu[..., 0, 0] + enu[..., 1, 1]), np.sqrt(enu[..., 2, 2])


def enu_rotation_one(position: F64) -> F64:
    """:func:`enu_rotation` of one point (3,) in float arithmetic: the same frame to
    rounding, without the batch's stacks and norms (the leader's DOP once a frame)."""
    x, y, z = position.tolist()
    ux, uy, uz = x * INV_A2, y * INV_A2, z * INV_B2
    nu = math.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux / nu, uy / nu, uz / nu
    ne = math.sqrt(x * x + y * y)
    ex, ey = -y / ne, x / ne
    return np.array([[ex, ey, 0.0], [-uz * ey, uz * ex, ux * ey - uy * ex], [ux, uy, uz]])


def geodetic2ecef_rad(phi_rad: F64, lam_rad: F64, h_m: F64 | float) -> F64:
    """ECEF (..., 3) m of geodetic latitude, longitude (rad) and height (m), broadcast."""
    phi, lam, h = np.broadcast_arrays(
        np.asarray(phi_rad, dtype=float),
        np.asarray(lam_rad, dtype=float),
        np.asarray(h_m, dtype=float),
    )
    (sp, cp), (sl, cl) = sincos(phi), sincos(lam)
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sp * sp)
    return np.stack(
        [(n + h) * cp * cl, (n + h) * cp * sl, (n * (1.0 - WGS84_E2) + h) * sp], axis=-1
    )


def _geodetic(
    x: _R,
    y: _R,
    z: _R,
    sc: Callable[[_R], tuple[_R, _R]],
    at2: Callable[[_R, _R], _R],
    sqrt: Callable[[_R], _R],
) -> tuple[_R, _R, _R]:
    """Latitude, longitude (rad), height (m) of ECEF x, y, z: Bowring's formula, then two
    fixed-point steps of tan(phi) = (z + e^2 N sin(phi)) / p, each shrinking the error by
    e^2 (Bowring, Survey Review 23, 1976; Hofmann-Wellenhof et al., GNSS, 2008, sec. 2.2).
    One body for arrays and floats: ``sc``, ``at2`` and ``sqrt`` are the kind's."""
    p = sqrt(x * x + y * y)
    st, ct = sc(at2(z * WGS84_A_M, p * WGS84_B_M))
    phi = at2(z + WGS84_EP2 * WGS84_B_M * st * st * st, p - WGS84_E2 * WGS84_A_M * ct * ct * ct)
    for _ in range(2):
        sp, _cp = sc(phi)
        n = WGS84_A_M / sqrt(1.0 - WGS84_E2 * sp * sp)
        phi = at2(z + WGS84_E2 * n * sp, p)
    sp, cp = sc(phi)
    n = WGS84_A_M / sqrt(1.0 - WGS84_E2 * sp * sp)
    h = p * cp + z * sp - WGS84_A_M * WGS84_A_M / n
    return phi, at2(y, x), h


def ecef2geodetic_rad(p: F64) -> tuple[F64, F64, F64]:
    """Latitude, longitude (rad) and height (m), each (...), of ECEF ``p`` (..., 3) m."""
    a = np.asarray(p, dtype=float)
    if a.size == 3:  # noqa: PLR2004 - one point (the leader's fix, each step): floats, same bits
        one = _geodetic_f(*(float(v) for v in a.reshape(3)))
        return tuple(np.full(a.shape[:-1], v) for v in one)  # type: ignore[return-value]
    phi, lam, h = _geodetic(a[..., 0], a[..., 1], a[..., 2], sincos, atan2, np.sqrt)
    return np.asarray(phi), np.asarray(lam), np.asarray(h)


def _geodetic_f(x: float, y: float, z: float) -> tuple[float, float, float]:
    phi, lam, h = _geodetic(x, y, z, sincos_f, atan2_f, math.sqrt)  # type: ignore[arg-type]
    return float(phi), float(lam), float(h)


def ecef2geodetic(p: ArrayLike) -> tuple[float, float, float]:
    """Latitude, longitude (deg) and height (m) of one ECEF point (3,) m."""
    x, y, z = (float(v) for v in np.asarray(p, dtype=float))
    phi, lam, h = _geodetic_f(x, y, z)
    return phi / RAD_PER_DEG, lam / RAD_PER_DEG, h


def _enuv(v: tuple[float, float, float], phi: float, lam: float) -> tuple[float, float, float]:
    """East, north, up of the ECEF vector ``v`` at geodetic phi, lam (rad)."""
    (sp, cp), (sl, cl) = sincos_f(phi), sincos_f(lam)
    vx, vy, vz = v
    t = cl * vx + sl * vy
    return -sl * vx + cl * vy, -sp * t + cp * vz, cp * t + sp * vz


def ecef2nedv(v: ArrayLike, lat_deg: float, lon_deg: float) -> tuple[float, float, float]:
    """An ECEF vector (3,) as north, east, down at latitude, longitude (deg)."""
    vx, vy, vz = (float(c) for c in np.asarray(v, dtype=float))
    e, n, u = _enuv((vx, vy, vz), lat_deg * RAD_PER_DEG, lon_deg * RAD_PER_DEG)
    return n, e, -u


def ecef2enu_error(error: ArrayLike, at: ArrayLike) -> tuple[float, float, float]:
    """An ECEF error vector (3,) m as east, north, up at the ECEF point ``at`` (3,) m."""
    x, y, z = (float(c) for c in np.asarray(at, dtype=float))
    phi, lam, _ = _geodetic_f(x, y, z)
    ex, ey, ez = (float(c) for c in np.asarray(error, dtype=float))
    return _enuv((ex, ey, ez), phi, lam)


def ecef2local_enu(p: F64, lat0_deg: float, lon0_deg: float, h0_m: float) -> F64:
    """East, north and up (..., 3) m of ECEF points ``p`` (..., 3) from a geodetic origin
    (the plots' and the live view's local frame: never digested)."""
    e, n, u = pymap3d.ecef2enu(p[..., 0], p[..., 1], p[..., 2], lat0_deg, lon0_deg, h0_m)
    return np.stack([np.asarray(e), np.asarray(n), np.asarray(u)], axis=-1)


def ecef2local_en(p: F64, lat0_deg: float, lon0_deg: float, h0_m: float) -> F64:
    """East and north (..., 2) m of ECEF points ``p`` (..., 3) from a geodetic origin."""
    return ecef2local_enu(p, lat0_deg, lon0_deg, h0_m)[..., :2]


def ecef2geodetic_deg(p: F64) -> F64:
    """Latitude, longitude (deg) and height (m), (..., 3), of ECEF points ``p`` (..., 3)."""
    lat, lon, h = ecef2geodetic_rad(p)
    return np.stack([np.degrees(lat), np.degrees(lon), h], axis=-1)


#: offsets up to this size are taken to first order by :class:`GeodeticTrack` (the
#: second-order term, |d|^2 / 2R, stays below 1 mm); larger ones are converted exactly
LINEAR_OFFSET_M = 100.0


class GeodeticTrack:
    """A track's geodetic coordinates and local frames, tabulated in one call.

    For what a UAV reports each frame (GLOBAL_POSITION_INT: 1e-7 degree and
    millimetre resolution): :meth:`position` of a point a small ECEF offset
    from tabulated point ``i`` (a navigation or fix error, the motion since the
    tabulated instant), to first order in the offset, through the point's meridian and
    prime-vertical radii, so a frame costs no geodetic conversion; an offset
    over :data:`LINEAR_OFFSET_M` is converted exactly. :meth:`ned` turns a
    velocity into north, east, down at the tabulated point.
    """

    def __init__(self, p: F64) -> None:
        phi, lam, h = ecef2geodetic_rad(p)
        m, n = radii_of_curvature(phi)
        # each frame reads one row: as Python floats (the same IEEE steps as numpy's on
        # the row, tests/test_trajectory.py), without a numpy call per component
        self._lat = (phi / RAD_PER_DEG).tolist()
        self._lon = (lam / RAD_PER_DEG).tolist()
        self._alt = h.tolist()
        self._m_h = (m + h).tolist()
        self._n_h_cos = ((n + h) * sincos(phi)[1]).tolist()
        self._rot = np.stack(enu_basis(phi, lam), axis=-2).tolist()  # (F, 3 rows e n u, 3)
        self._p = p.tolist()

    def __len__(self) -> int:
        return len(self._p)

    def position(self, i: int, p: F64 | None = None) -> tuple[float, float, float]:
        """Latitude, longitude (deg), height (m) of ECEF ``p`` (3,) m near tabulated
        point ``i`` (default: that point itself)."""
        if p is None:
            return self._lat[i], self._lon[i], self._alt[i]
        x, y, z = p.tolist()
        x0, y0, z0 = self._p[i]
        offset = (x - x0, y - y0, z - z0)
        if not any(c != 0.0 for c in offset):
            return self._lat[i], self._lon[i], self._alt[i]
        if not all(abs(c) <= LINEAR_OFFSET_M for c in offset):  # large, or not finite
            return ecef2geodetic(p)
        e, n, u = _rotate(self._rot[i], offset)
        return (
            self._lat[i] + n / self._m_h[i] / RAD_PER_DEG,
            self._lon[i] + e / self._n_h_cos[i] / RAD_PER_DEG,
            self._alt[i] + u,
        )

    def ned(self, i: int, v: F64) -> tuple[float, float, float]:
        """The ECEF vector ``v`` (3,) as north, east, down at tabulated point ``i``."""
        e, n, u = _rotate(self._rot[i], v.tolist())
        return n, e, -u


def _rotate(rot: list[list[float]], v: Sequence[float]) -> tuple[float, float, float]:
    """``portable.matvec`` of one 3x3 row-major matrix and a 3-vector, in its order."""
    r0, r1, r2 = rot
    return (
        (r0[0] * v[0] + r0[1] * v[1]) + r0[2] * v[2],
        (r1[0] * v[0] + r1[1] * v[1]) + r1[2] * v[2],
        (r2[0] * v[0] + r2[1] * v[1]) + r2[2] * v[2],
    )
