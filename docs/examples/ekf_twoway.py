"""A plug-in estimator: a small extended Kalman filter on two-way ranges, baro, inertial.

Fly it from the project's root::

    PYTHONPATH=docs/examples tsitl simulate --scenario scenarios/two-way-baro.toml \\
        --method ekf_twoway:TwoWayEkf --duration 60

State: position and velocity (ECEF, 6). Each frame it predicts with constant
velocity to the frame's epoch, then updates with every two-way range (to the
members' anchors at the epoch), the baro's height (along the local up) and
the inertial velocity. Two-way ranges have no clock bias: the fix reports 0
with a unit variance that says nothing is known of it.
"""

from __future__ import annotations

import numpy as np

from emulator.fix.api import EstimatorFix, FrameInput, Needs
from protocol.ranging import RangingMode

#: WGS-84
A_M, F = 6378137.0, 1.0 / 298.257223563
E2 = F * (2.0 - F)


def _up_and_height(p: np.ndarray) -> tuple[np.ndarray, float]:
    """The local up (ellipsoid normal) and the height at ECEF ``p`` (Bowring, 2 steps)."""
    x, y, z = p
    r = float(np.hypot(x, y))
    lat = float(np.arctan2(z, r * (1.0 - E2)))
    for _ in range(3):
        n = A_M / np.sqrt(1.0 - E2 * np.sin(lat) ** 2)
        h = r / np.cos(lat) - n
        lat = float(np.arctan2(z, r * (1.0 - E2 * n / (n + h))))
    n = A_M / np.sqrt(1.0 - E2 * np.sin(lat) ** 2)
    h = r / np.cos(lat) - n
    lon = float(np.arctan2(y, x))
    up = np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
    return up, float(h)


class TwoWayEkf:
    """Constant-velocity EKF on two-way ranges, the baro and the inertial velocity."""

    needs = Needs(
        modes=frozenset({RangingMode.TWO_WAY, RangingMode.BOTH}), baro=True, inertial=True
    )

    def __init__(self, accel_sigma_mps2: float = 0.5, velocity_sigma_mps: float = 0.1) -> None:
        self.q = accel_sigma_mps2**2
        self.r_vel = velocity_sigma_mps**2
        self.x: np.ndarray | None = None
        self.p = np.eye(6)
        self.t_s = 0.0

    def _update(self, h: np.ndarray, nu: float, var: float) -> None:
        s = float(h @ self.p @ h) + var
        k = self.p @ h / s
        assert self.x is not None
        self.x = self.x + k * nu
        self.p = (np.eye(6) - np.outer(k, h)) @ self.p

    def fix(self, frame: FrameInput) -> EstimatorFix | None:
        anchors = np.array([r.anchor_ecef_m for r in frame.ranges])
        z = np.array([r.two_way_m for r in frame.ranges])
        sigma = np.array([r.sigma_m for r in frame.ranges])
        vel = np.array(frame.at_epoch.velocity_ecef_mps)
        if self.x is None:  # start at the members' centre, at the baro's height
            centre = anchors.mean(axis=0)
            up, h = _up_and_height(centre)
            self.x = np.concatenate([centre + (frame.baro_height_m - h) * up, vel])
            self.p = np.diag([1e4, 1e4, 1e4, 1.0, 1.0, 1.0])
            self.t_s = frame.epoch_s
            passes = 10  # relinearise the first frame: each pass from the same prior
        else:
            dt = frame.epoch_s - self.t_s
            f = np.eye(6)
            f[:3, 3:] = dt * np.eye(3)
            g = np.vstack([0.5 * dt**2 * np.eye(3), dt * np.eye(3)])
            self.x = f @ self.x
            self.p = f @ self.p @ f.T + self.q * g @ g.T
            self.t_s = frame.epoch_s
            passes = 1
        prior = self.p.copy()
        for _ in range(passes):
            self.p = prior.copy()
            for a, zi, si in zip(anchors, z, sigma, strict=True):
                d = self.x[:3] - a
                r = float(np.linalg.norm(d))
                self._update(np.concatenate([d / r, np.zeros(3)]), zi - r, si**2)
            up, h = _up_and_height(self.x[:3])
            self._update(np.concatenate([up, np.zeros(3)]), frame.baro_height_m - h,
                         frame.baro_sigma_m**2)  # fmt: skip
        for axis in range(3):
            h_v = np.zeros(6)
            h_v[3 + axis] = 1.0
            self._update(h_v, float(vel[axis] - self.x[3 + axis]), self.r_vel)
        cov = np.eye(4)
        cov[:3, :3] = 0.5 * (self.p[:3, :3] + self.p[:3, :3].T)
        p = self.x[:3]
        return EstimatorFix((float(p[0]), float(p[1]), float(p[2])), 0.0, cov)
