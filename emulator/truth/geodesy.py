"""Geodesy: WGS-84 and local east/north/up frames, in one place.

Every WGS-84 constant and every ENU frame of the project comes from here;
the conversions themselves are pymap3d's (one parameter order: ECEF x, y, z,
then the reference latitude, longitude, height).

Units: metres; angles in degrees unless a name says ``_rad``.
"""

from __future__ import annotations

import math

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

from emulator.truth.portable import cross, matvec, norm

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
    "ecef2geodetic_rad",
    "ecef2local_en",
    "ecef2nedv",
    "enu_basis",
    "enu_rotation",
    "enu_rotation_one",
    "geodetic2ecef_rad",
    "radii_of_curvature",
]

F64 = NDArray[np.float64]

#: WGS-84 semi-major axis, m, and flattening (NIMA TR8350.2).
WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
#: WGS-84 semi-minor axis a (1 - f), m.
WGS84_B_M = 6356752.314245179

#: the ellipsoid normal's scale, (x/a^2, y/a^2, z/b^2): the up of every ENU frame here
INV_A2 = 1.0 / WGS84_A_M**2
INV_B2 = 1.0 / WGS84_B_M**2


def radii_of_curvature(phi_rad: F64 | float) -> tuple[F64, F64]:
    """Meridian (M) and prime-vertical (N) radii of curvature of WGS-84, m."""
    w2 = 1.0 - WGS84_E2 * np.sin(phi_rad) ** 2
    n = WGS84_A_M / np.sqrt(w2)
    m = WGS84_A_M * (1.0 - WGS84_E2) / (w2 * np.sqrt(w2))
    return np.asarray(m), np.asarray(n)


def enu_basis(phi_rad: F64, lam_rad: F64) -> tuple[F64, F64, F64]:
    """East, north and up unit vectors in ECEF, each (..., 3), at geodetic phi, lam (rad)."""
    sp, cp, sl, cl = np.sin(phi_rad), np.cos(phi_rad), np.sin(lam_rad), np.cos(lam_rad)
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


def enu_rotation_one(position: F64) -> F64:
    """:func:`enu_rotation` of one point (3,) in float arithmetic: the same frame to
    rounding, without the batch's stacks and norms (the leader's DOP once a frame)."""
    x, y, z = position.tolist()
    ux, uy, uz = x * INV_A2, y * INV_A2, z * INV_B2
    nu = math.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux / nu, uy / nu, uz / nu
    ne = math.hypot(x, y)
    ex, ey = -y / ne, x / ne
    return np.array([[ex, ey, 0.0], [-uz * ey, uz * ex, ux * ey - uy * ex], [ux, uy, uz]])


def geodetic2ecef_rad(phi_rad: F64, lam_rad: F64, h_m: F64 | float) -> F64:
    """ECEF (..., 3) m of geodetic latitude, longitude (rad) and height (m), broadcast."""
    phi, lam, h = np.broadcast_arrays(np.asarray(phi_rad), np.asarray(lam_rad), np.asarray(h_m))
    x, y, z = pymap3d.geodetic2ecef(phi, lam, h, deg=False)
    return np.stack([np.reshape(c, phi.shape) for c in (x, y, z)], axis=-1)


def ecef2geodetic_rad(p: F64) -> tuple[F64, F64, F64]:
    """Latitude, longitude (rad) and height (m), each (...), of ECEF ``p`` (..., 3) m."""
    lat, lon, alt = pymap3d.ecef2geodetic(p[..., 0], p[..., 1], p[..., 2], deg=False)
    shape = p.shape[:-1]
    out = tuple(np.reshape(np.asarray(c, dtype=float), shape) for c in (lat, lon, alt))
    return out[0], out[1], out[2]


def ecef2geodetic(p: ArrayLike) -> tuple[float, float, float]:
    """Latitude, longitude (deg) and height (m) of one ECEF point (3,) m."""
    x, y, z = np.asarray(p, dtype=float)
    lat, lon, alt = pymap3d.ecef2geodetic(x, y, z)
    return float(lat), float(lon), float(alt)


def ecef2nedv(v: ArrayLike, lat_deg: float, lon_deg: float) -> tuple[float, float, float]:
    """An ECEF vector (3,) as north, east, down at latitude, longitude (deg)."""
    vx, vy, vz = np.asarray(v, dtype=float)
    e, n, u = pymap3d.ecef2enuv(vx, vy, vz, lat_deg, lon_deg)
    return float(n), float(e), float(-u)


def ecef2enu_error(error: ArrayLike, at: ArrayLike) -> tuple[float, float, float]:
    """An ECEF error vector (3,) m as east, north, up at the ECEF point ``at`` (3,) m."""
    lat, lon, _ = pymap3d.ecef2geodetic(*np.asarray(at, dtype=float))
    ex, ey, ez = np.asarray(error, dtype=float)
    e, n, u = pymap3d.ecef2enuv(ex, ey, ez, lat, lon)
    return float(e), float(n), float(u)


def ecef2local_en(p: F64, lat0_deg: float, lon0_deg: float, h0_m: float) -> F64:
    """East and north (..., 2) m of ECEF points ``p`` (..., 3) from a geodetic origin."""
    e, n, _ = pymap3d.ecef2enu(p[..., 0], p[..., 1], p[..., 2], lat0_deg, lon0_deg, h0_m)
    return np.stack([np.asarray(e), np.asarray(n)], axis=-1)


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
        self._lat, self._lon, self._alt = np.degrees(phi), np.degrees(lam), h
        m, n = radii_of_curvature(phi)
        self._m_h, self._n_h_cos = m + h, (n + h) * np.cos(phi)
        self._rot = np.stack(enu_basis(phi, lam), axis=-2)  # (F, 3 rows e n u, 3)
        self._p = p

    def __len__(self) -> int:
        return len(self._p)

    def position(self, i: int, p: F64 | None = None) -> tuple[float, float, float]:
        """Latitude, longitude (deg), height (m) of ECEF ``p`` (3,) m near tabulated
        point ``i`` (default: that point itself)."""
        if p is None or not (offset := p - self._p[i]).any():
            return float(self._lat[i]), float(self._lon[i]), float(self._alt[i])
        if not float(np.abs(offset).max()) <= LINEAR_OFFSET_M:  # large, or not finite
            return ecef2geodetic(p)
        e, n, u = matvec(self._rot[i], offset).tolist()
        return (
            float(self._lat[i] + np.degrees(n / self._m_h[i])),
            float(self._lon[i] + np.degrees(e / self._n_h_cos[i])),
            float(self._alt[i] + u),
        )

    def ned(self, i: int, v: F64) -> tuple[float, float, float]:
        """The ECEF vector ``v`` (3,) as north, east, down at tabulated point ``i``."""
        e, n, u = matvec(self._rot[i], v).tolist()
        return n, e, -u
