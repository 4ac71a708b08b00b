"""Truth: the formation's flight, the paper's section 2.1 done at constant height.

The leader flies a path parametrised by its arc length ``s`` on the surface
of constant height ``h`` above the WGS-84 ellipsoid. Its state is geodetic
latitude, longitude and azimuth ``(phi, lam, alpha)``, obeying

    dphi/ds   = cos(alpha) / (M + h)
    dlam/ds   = sin(alpha) / ((N + h) cos(phi))
    dalpha/ds = kappa(s) + sin(alpha) tan(phi) / (N + h)

with M, N the meridian and prime-vertical radii of curvature. ``kappa = 0``
is a geodesic of that surface (Clairaut's relation ``(N + h) cos(phi)
sin(alpha) = const``); a constant ``kappa = 1/R`` is a coordinated turn of
radius R in the local horizontal plane. The speed along the path is exactly
``speed_mps`` because ``s = speed * t`` is arc length. Turns roll in and out
with a linear curvature ramp, so curvature is continuous and so are the
velocities of the members, which keep their Table 1 offsets in the leader's
along-track/right-track frame. The equations are integrated once with the
classical fourth-order Runge-Kutta method in equal steps (1 km on the
geodesic; at most 250 m, and at most 1/100 of the radius, in a turn), in
Python floats with the portable elementary functions, so the same bits come
out on every machine (no BLAS inside, unlike scipy's integrators); the dense
output is the cubic Hermite interpolant of the nodes, whose error,
h^4 / (384 R^3), stays below 1e-7 m (tests/test_trajectory.py: Clairaut's
constant on the geodesic, and a turn against a four times finer step).

The paper's own straight leg, eq. (1)-(2), is a straight line in ECEF; it is
available as ``straight = "ecef_chord"`` and sags about 133 m below 1850 m
mid-leg. The paper's turns, eq. (6), are circles in the ECEF x-y plane at
constant z; their height is not constant (see :func:`paper_turn_height_swing`).

Units: metres, seconds; angles in degrees at the interface, radians inside.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import pymap3d.vincenty
from numpy.typing import NDArray

from emulator.truth.elementary import atan2, atan2_f, cos, cos_f, sin, sincos, sincos_f
from emulator.truth.flightplan import FlightPlan
from emulator.truth.geodesy import (
    WGS84_A_M,
    ecef2geodetic_rad,
    enu_basis,
    geodetic2ecef_rad,
    radii_of_curvature,
)
from emulator.truth.leader_path import _Piece, integrate
from emulator.truth.portable import dot, norm

__all__ = ["FlightTruth", "FormationFlight", "paper_turn_height_swing"]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: The shot to the straight leg's end point must land within this, m.
_SHOT_TOL_M = 1e-6
#: Newton's iteration on the shot stops below this miss, m, or after this many steps
_SHOT_STOP_M = 1e-8
_SHOT_ITER = 30


@dataclass(frozen=True)
class FlightTruth:
    """True states of every UAV at an array of times.

    Attributes
    ----------
    t_s : (T,) s
    sysids : (n,) MAVLink system ids, leader first
    position : (T, n, 3) ECEF m
    velocity : (T, n, 3) ECEF m/s
    geodetic : (T, n, 3) latitude deg, longitude deg, height m
    segment : (T,) 0 for the straight leg, 1.. for the turns
    """

    t_s: F64
    sysids: tuple[int, ...]
    position: F64
    velocity: F64
    geodetic: F64
    segment: NDArray[np.int64]


class FormationFlight:
    """The formation's truth model for one scenario (the paper's section 2.1).

    Build once (it integrates the leader's path), then call :meth:`states`
    with any array of times in ``[0, duration_s]``.
    """

    def __init__(self, scenario: FlightPlan) -> None:
        self.scenario = scenario
        fl = scenario.flight
        self.speed = fl.speed_mps
        self.height = fl.height_m
        self.sysids = scenario.sysids
        p0 = scenario.leader.start_ecef_m
        if scenario.leader.end_ecef_km is None:
            raise ValueError(f"scenario {scenario.name!r}: leader.end_ecef_km is required")
        p1 = np.asarray(scenario.leader.end_ecef_km, dtype=float) * 1e3
        phi0, lam0, _ = ecef2geodetic_rad(p0)
        phi1, lam1, _ = ecef2geodetic_rad(p1)
        self._chord: tuple[F64, F64] | None = None
        if fl.straight == "geodesic":
            alpha0, length = self._shoot(float(phi0), float(lam0), float(phi1), float(lam1))
            sol = integrate(
                self.height, [float(phi0), float(lam0), alpha0], 0.0, length, 0, 0, True
            )
            y_end = sol.end
            self._pieces = [_Piece(0.0, length, 0, sol)]
            heading0 = alpha0
        else:
            chord = p1 - p0
            length = float(norm(chord))
            self._chord = (p0, chord / length)
            east, north, _ = enu_basis(phi1, lam1)
            alpha_end = atan2_f(float(dot(chord, east)), float(dot(chord, north)))
            y_end = [float(phi1), float(lam1), alpha_end]
            self._pieces = [_Piece(0.0, length, 0, None)]
            e0, n0, _ = enu_basis(phi0, lam0)
            heading0 = atan2_f(float(dot(chord, e0)), float(dot(chord, n0)))
        self._build_turns(y_end, length)
        self.duration_s = self._pieces[-1].s1 / self.speed
        self.segment_bounds_s = self._segment_bounds()
        self._offsets = self._formation_offsets(float(phi0), float(lam0), heading0)
        log.debug("flight %s: %.1f s, %d pieces", scenario.name, self.duration_s, len(self._pieces))

    # -- construction -------------------------------------------------------------

    def _shoot(self, phi0: float, lam0: float, phi1: float, lam1: float) -> tuple[float, float]:
        """Initial azimuth and length of the constant-height geodesic to (phi1, lam1)."""
        dist, az = pymap3d.vincenty.vdist(
            math.degrees(phi0), math.degrees(lam0), math.degrees(phi1), math.degrees(lam1)
        )
        m1, n1 = (float(r) for r in radii_of_curvature(phi1))
        mh, nh = m1 + self.height, (n1 + self.height) * cos_f(phi1)

        def miss(alpha: float, length: float) -> tuple[float, float]:
            end = integrate(self.height, [phi0, lam0, alpha], 0.0, length, 0, 0, False).end
            return (end[0] - phi1) * mh, (end[1] - lam1) * nh

        # Newton's method with a forward-difference Jacobian, in floats. The start is
        # Vincenty's answer on the ellipsoid, rounded (1e-9 rad, 1 mm), so that every
        # machine iterates from the same bits whatever its trigonometry's last bit.
        x = [
            round(math.radians(float(az)), 9),
            round(float(dist) * (1.0 + self.height / WGS84_A_M), 3),
        ]
        da, dl = 1e-7, 1.0
        err = math.inf
        for _ in range(_SHOT_ITER):
            f0 = miss(x[0], x[1])
            err = max(abs(f0[0]), abs(f0[1]))
            if err < _SHOT_STOP_M:
                break
            fa, fl = miss(x[0] + da, x[1]), miss(x[0], x[1] + dl)
            j00, j10 = (fa[0] - f0[0]) / da, (fa[1] - f0[1]) / da
            j01, j11 = (fl[0] - f0[0]) / dl, (fl[1] - f0[1]) / dl
            det = j00 * j11 - j01 * j10
            x = [x[0] - (j11 * f0[0] - j01 * f0[1]) / det, x[1] - (j00 * f0[1] - j10 * f0[0]) / det]
        if not err <= _SHOT_TOL_M:
            raise RuntimeError(f"could not reach the straight leg's end point: miss {err:.3g} m")
        return x[0], x[1]

    def _build_turns(self, y: list[float], s: float) -> None:
        for index, turn in enumerate(self.scenario.turns, start=1):
            sign = 1.0 if turn.direction == "right" else -1.0
            kappa = sign / turn.radius_m
            ramp = min(self.speed * turn.roll_s, 0.5 * math.radians(turn.angle_deg) * turn.radius_m)
            # heading change = kappa * (L - ramp) when both ramps are linear
            length = math.radians(turn.angle_deg) * turn.radius_m + ramp
            parts = [(ramp, 0.0, kappa / ramp if ramp > 0 else 0.0)]
            parts.append((length - 2.0 * ramp, kappa, 0.0))
            parts.append((ramp, kappa, -kappa / ramp if ramp > 0 else 0.0))
            for part_len, k0, dk in parts:
                if part_len <= 0.0:
                    continue
                sol = integrate(self.height, y, s, s + part_len, k0, dk, dense=True)
                self._pieces.append(_Piece(s, s + part_len, index, sol))
                y, s = sol.end, s + part_len

    def _segment_bounds(self) -> F64:
        bounds = [0.0]
        for a, b in zip(self._pieces, self._pieces[1:], strict=False):
            if b.segment != a.segment:
                bounds.append(a.s1 / self.speed)
        bounds.append(self._pieces[-1].s1 / self.speed)
        return np.asarray(bounds)

    @property
    def planned_offsets(self) -> dict[int, tuple[float, float, float]]:
        """Each member's (along, right, up) offset from the leader, m, by sysid: the
        formation's plan, held all flight (what the leader's flight software may know)."""
        return {
            sysid: (float(o[0]), float(o[1]), float(o[2]))
            for sysid, o in zip(self.sysids[1:], self._offsets[1:], strict=True)
        }

    def _formation_offsets(self, phi0: float, lam0: float, heading0: float) -> F64:
        """Along-track, right-track and up offsets (n, 3) m of every UAV from the leader:
        a member's own ``offset_m``, else its start point's horizontal offset (up 0)."""
        p0 = self.scenario.leader.start_ecef_m
        east, north, _ = enu_basis(np.asarray(phi0), np.asarray(lam0))
        sh, ch = sincos_f(heading0)
        fwd = sh * east + ch * north
        right = ch * east - sh * north
        out = np.zeros((len(self.sysids), 3))
        for i, uav in enumerate(self.scenario.uavs):
            if uav.offset_m is not None and i > 0:
                out[i] = uav.offset_m
                continue
            d = uav.start_ecef_m - p0
            out[i, :2] = (float(dot(d, fwd)), float(dot(d, right)))
        return out

    # -- evaluation ---------------------------------------------------------------

    def _leader_geodetic(self, s: F64) -> tuple[F64, F64, F64, F64, NDArray[np.int64]]:
        """phi, lam, alpha (rad), height (m) and segment of the leader at arc lengths s."""
        ends = np.array([p.s1 for p in self._pieces])
        idx = np.clip(np.searchsorted(ends, s, side="left"), 0, len(self._pieces) - 1)
        phi, lam, alpha = (np.empty_like(s) for _ in range(3))
        height = np.full_like(s, self.height)
        seg = np.empty(s.shape, dtype=np.int64)
        for k in np.unique(idx):
            piece = self._pieces[k]
            sel = idx == k
            seg[sel] = piece.segment
            if piece.sol is None:  # the ECEF chord
                assert self._chord is not None
                p0, u = self._chord
                pos = p0 + s[sel, None] * u
                phi[sel], lam[sel], height[sel] = ecef2geodetic_rad(pos)
                east, north, _ = enu_basis(phi[sel], lam[sel])
                alpha[sel] = atan2(dot(east, u), dot(north, u))
            else:
                y = piece.sol(s[sel])
                phi[sel], lam[sel], alpha[sel] = y[0], y[1], y[2]
        return phi, lam, alpha, height, seg

    def _leader_ecef(self, s: F64) -> tuple[F64, F64, tuple[F64, F64, F64, F64], NDArray[np.int64]]:
        """Position and unit tangent (T, 3) of the leader at arc lengths s.

        Also returns (phi, lam, alpha, height) and the segment. On the ECEF
        chord the position and tangent are the chord's own.
        """
        phi, lam, alpha, h, seg = self._leader_geodetic(s)
        pos = geodetic2ecef_rad(phi, lam, h)
        east, north, _ = enu_basis(phi, lam)
        sa, ca = sincos(alpha)
        tangent = sa[:, None] * east + ca[:, None] * north
        if self._chord is not None:
            on_chord = seg == 0
            p0, u = self._chord
            pos[on_chord] = p0 + s[on_chord, None] * u
            tangent[on_chord] = u
        return pos, np.asarray(tangent), (phi, lam, alpha, h), seg

    def _positions(self, t: F64) -> tuple[F64, NDArray[np.int64]]:
        """ECEF positions (T, n, 3) m and segment (T,) at times t (no range check)."""
        s = np.asarray(t, dtype=float) * self.speed
        leader, _, (phi, lam, alpha, h), seg = self._leader_ecef(s)
        east, north, _ = enu_basis(phi, lam)
        # the formation's frame is horizontal: heading from the azimuth
        sa, ca = sincos(alpha)
        fwd = sa[:, None] * east + ca[:, None] * north
        right = ca[:, None] * east - sa[:, None] * north
        a = self._offsets[:, 0]
        r = self._offsets[:, 1]
        flat = (
            leader[:, None, :]
            + a[None, :, None] * fwd[:, None, :]
            + r[None, :, None] * right[:, None, :]
        )
        # back onto the leader's height: the tangent plane rises d^2 / 2R above it
        mlat, mlon, _ = ecef2geodetic_rad(flat[:, 1:])
        pos = np.empty_like(flat)
        pos[:, 0] = leader
        up = self._offsets[1:, 2]
        pos[:, 1:] = geodetic2ecef_rad(mlat, mlon, h[:, None] + up if up.any() else h[:, None])
        return pos, seg

    def states(self, t_s: F64 | list[float] | float) -> FlightTruth:
        """True position, velocity and geodetic coordinates at times ``t_s`` (s)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        if t.ndim != 1:
            raise ValueError(f"t_s must be a scalar or a 1-D array, got shape {t.shape}")
        bad = (t < 0.0) | (t > self.duration_s) | ~np.isfinite(t)
        if np.any(bad):
            raise ValueError(
                f"t_s = {t[bad][0]!r} is outside the flight [0, {self.duration_s:.3f}] s"
            )
        pos, seg = self._positions(t)
        # central differences; 0.1 ms keeps both rounding (~1e-5 m/s) and the
        # error at a jump of the members' acceleration (~3e-4 m/s) small
        dt = 1e-4
        p_plus, _ = self._positions(t + dt)
        p_minus, _ = self._positions(t - dt)
        vel = (p_plus - p_minus) / (2.0 * dt)
        # the leader's velocity is known exactly: speed along the path's tangent
        _, tangent, _, _ = self._leader_ecef(t * self.speed)
        vel[:, 0] = self.speed * tangent
        lat, lon, alt = ecef2geodetic_rad(pos)
        geod = np.stack([np.degrees(lat), np.degrees(lon), alt], axis=-1)
        return FlightTruth(t, self.sysids, pos, vel, geod, seg)

    def leader_position(self, t_s: F64) -> F64:
        """The leader's ECEF position (T, 3) m at times ``t_s`` (no range check)."""
        return self.leader_state(t_s)[0]

    def leader_state(self, t_s: F64) -> tuple[F64, F64]:
        """The leader's ECEF position and exact velocity (T, 3) at ``t_s``, in one pass."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        pos, tangent, _, _ = self._leader_ecef(t * self.speed)
        return pos, self.speed * tangent

    def times(self, rate_hz: float) -> F64:
        """Sample times from 0 to the end of the flight at ``rate_hz``."""
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        n = math.floor(self.duration_s * rate_hz + 1e-9) + 1
        return np.arange(n) / rate_hz


def paper_turn_height_swing(
    center_ecef: F64, radius_m: float, samples: int = 721
) -> tuple[float, float]:
    """Min and max height (m) along the paper's eq. (6) circle.

    Eq. (6) puts the turn in the ECEF x-y plane at constant z around
    ``center_ecef``; the height above the ellipsoid along it is not constant.
    """
    t = np.linspace(0.0, 2.0 * math.pi, samples)
    p = np.stack(
        [
            center_ecef[0] + radius_m * cos(t),
            center_ecef[1] + radius_m * sin(t),
            np.full_like(t, center_ecef[2]),
        ],
        axis=-1,
    )
    _, _, h = ecef2geodetic_rad(p)
    return float(h.min()), float(h.max())
