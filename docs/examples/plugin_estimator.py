"""An estimator of your own in the leader: pseudo-ranges and the baro, solved by scipy.

Run it (from the project's root, so that Python finds this file)::

    PYTHONPATH=docs/examples tsitl simulate --scenario scenarios/leader-centred.toml \\
        --method plugin_estimator:ScipyFix --k 0.5 --model white --duration 60

The leader builds ``ScipyFix()`` once and calls ``fix`` once a frame with what
it measured (emulator.fix.plugin.FrameInput); it gets back a position, a
clock bias, a covariance and status flags, or None for no fix this frame.
"""

from __future__ import annotations

import numpy as np
import pymap3d
from scipy.optimize import least_squares

from emulator.fix.plugin import EstimatorFix, FrameInput
from protocol.status import FixStatus

#: three ranges and a height: as many measurements as unknowns (x, y, z, b)
MIN_RANGES_WITH_BARO = 3


class ScipyFix:
    """Weighted least squares of the pseudo-ranges and the baro height (Trust Region Reflective)."""

    def fix(self, frame: FrameInput) -> EstimatorFix | None:
        if len(frame.ranges) < MIN_RANGES_WITH_BARO or not np.isfinite(frame.baro_height_m):
            return None
        anchors = np.array([r.anchor_ecef_m for r in frame.ranges])
        rho = np.array([r.pseudorange_m for r in frame.ranges])
        sigma = np.array([r.sigma_m for r in frame.ranges])
        if frame.prior_ecef_m is not None and frame.prior_bias_m is not None:
            start = np.array([*frame.prior_ecef_m, frame.prior_bias_m])
        else:  # the anchors' centre, a rough bias from the nearest range
            start = np.append(anchors.mean(axis=0), rho.min() - 300.0)

        def residuals(y: np.ndarray) -> np.ndarray:
            ranges = (rho - np.linalg.norm(anchors - y[:3], axis=1) - y[3]) / sigma
            _, _, h = pymap3d.ecef2geodetic(*y[:3])
            return np.append(ranges, (frame.baro_height_m - h) / frame.baro_sigma_m)

        out = least_squares(residuals, start, method="trf", x_scale=100.0, xtol=1e-12)
        jac = out.jac
        covariance = np.linalg.pinv(jac.T @ jac)
        status = 0 if out.success else int(FixStatus.NOT_CONVERGED)
        return EstimatorFix(tuple(out.x[:3]), float(out.x[3]), covariance, status)
