"""A cooperative plug-in: the formation's snapshot network fix, epoch by epoch.

Every epoch, weighted Gauss-Newton on every UAV's position at once from
that epoch's measurements alone: the ranges between every pair, the GNSS
fixes of the UAVs that have one and the baro heights. Its covariance is the
inverse of the Fisher information (emulator.coop.network.snapshot_information),
so on the study's draws it sits on the snapshot bound (Patwari et al.,
"Locating the nodes", IEEE Signal Processing Magazine 22(4), 2005). It forgets
everything between epochs, which is what the inertial estimators improve on.

Named ``coop_snapshot:SnapshotNetwork`` with this folder on the path, in
``build_cooperative`` (the study, the bench) or ``tsitl geometry``'s
comparisons; it offers no ``member`` estimator, so ``[navigation]
cooperative`` cannot fly it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from emulator.coop.network import NetworkEpoch, NetworkFix, snapshot_information
from emulator.models.inertial import InertialConfig
from emulator.truth.geodesy import ecef2geodetic_rad, enu_rotation

F64 = NDArray[np.float64]


class SnapshotNetwork:
    """Snapshot network least squares: ranges, GNSS and baro of one epoch (no motion)."""

    #: it steps one formation at a time
    batched = False

    def __init__(
        self, motion: InertialConfig, *, start: object = None, iterations: int = 8
    ) -> None:
        if iterations < 1:
            raise ValueError(f"iterations: expected at least 1, got {iterations}")
        self.iterations = iterations
        self._x: F64 | None = None

    def step(self, epoch: NetworkEpoch) -> NetworkFix:
        n = epoch.n
        have = ~epoch.denied
        x = epoch.gnss_ecef_m.copy() if self._x is None else self._x.copy()
        x[have] = epoch.gnss_ecef_m[have] if self._x is None else x[have]
        if self._x is None and not have.all():  # no fix: start at the anchors' centre
            x[~have] = epoch.gnss_ecef_m[have].mean(axis=0)
        ranged = np.isfinite(epoch.range_m)
        pairs = epoch.pairs[ranged]
        for _ in range(self.iterations):
            rows, res, w = [], [], []
            for q, (a, b) in zip(np.flatnonzero(ranged), pairs, strict=True):
                d = x[a] - x[b]
                r = float(np.linalg.norm(d))
                row = np.zeros(3 * n)
                row[3 * a : 3 * a + 3], row[3 * b : 3 * b + 3] = d / r, -d / r
                rows.append(row)
                res.append(epoch.range_m[q] - r)
                w.append(1.0 / epoch.range_sigma_m[q] ** 2)
            _, _, h = ecef2geodetic_rad(x)
            up = enu_rotation(x)[:, 2, :]
            for i in range(n):
                if have[i]:
                    for k in range(3):
                        row = np.zeros(3 * n)
                        row[3 * i + k] = 1.0
                        rows.append(row)
                        res.append(epoch.gnss_ecef_m[i, k] - x[i, k])
                        w.append(1.0 / epoch.gnss_sigma_m[i] ** 2)
                row = np.zeros(3 * n)
                row[3 * i : 3 * i + 3] = up[i]
                rows.append(row)
                res.append(epoch.baro_m[i] - h[i])
                w.append(1.0 / epoch.baro_sigma_m**2)
            jac, r_v, w_v = np.array(rows), np.array(res), np.array(w)
            normal = jac.T @ (w_v[:, None] * jac)
            x = x + np.linalg.solve(normal, jac.T @ (w_v * r_v)).reshape(n, 3)
        self._x = x
        sig_g = np.where(have, epoch.gnss_sigma_m, np.inf)
        sig_r = np.where(ranged, epoch.range_sigma_m, np.inf)
        info = snapshot_information(x, epoch.pairs, sig_r, sig_g, epoch.baro_sigma_m)
        cov = np.linalg.inv(info)
        blocks = np.stack([cov[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] for i in range(n)])
        return NetworkFix(x, blocks)
