"""A plug-in estimator: one-way weighted least squares (Gauss-Newton) in plain numpy.

Fly it from the project's root (Python finds this file through PYTHONPATH)::

    PYTHONPATH=docs/examples tsitl simulate --scenario scenarios/leader-centred.toml \\
        --method wls_oneway:WlsOneWay --duration 60

The leader builds ``WlsOneWay(**options)`` once, from the scenario's
``[fix.options]`` table (here ``iterations`` and ``tolerance_m``), and calls
``fix`` once a frame with the frame's measurements (emulator.fix.api).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from emulator.fix.api import EstimatorFix, FrameInput, Needs
from protocol.ranging import RangingMode
from protocol.status import FixStatus


class WlsOneWay:
    """Weighted least squares of the one-way pseudo-ranges: position and clock bias."""

    #: one-way pseudo-ranges only, no sensor; four ranges for four unknowns
    needs = Needs(modes=frozenset({RangingMode.ONE_WAY}), min_ranges=4)

    def __init__(self, iterations: int = 10, tolerance_m: float = 1e-4) -> None:
        if iterations < 1:
            raise ValueError(f"iterations: expected >= 1, got {iterations}")
        self.iterations = iterations
        self.tolerance_m = tolerance_m

    def fix(self, frame: FrameInput) -> EstimatorFix | None:
        anchors = np.array([r.anchor_ecef_m for r in frame.ranges])
        rho = np.array([r.pseudorange_m for r in frame.ranges])
        w = 1.0 / np.array([r.sigma_m for r in frame.ranges]) ** 2
        if frame.prior_ecef_m is not None and frame.prior_bias_m is not None:
            y = np.array([*frame.prior_ecef_m, frame.prior_bias_m])
        else:  # a kilometre above the anchors' centre (a flat formation is singular in
            # its own plane), and the bias that fits it
            centre = anchors.mean(axis=0)
            centre = centre * (1.0 + 1000.0 / np.linalg.norm(centre))
            y = np.append(centre, np.mean(rho - np.linalg.norm(anchors - centre, axis=1)))
        converged = False
        normal = np.eye(4)
        for _ in range(self.iterations):
            d = y[:3] - anchors
            r = np.linalg.norm(d, axis=1)
            jac = np.column_stack([d / r[:, None], np.ones(len(r))])
            resid = rho - r - y[3]
            normal = jac.T @ (w[:, None] * jac)
            step = np.linalg.solve(normal, jac.T @ (w * resid))
            y = y + step
            if float(np.linalg.norm(step[:3])) < self.tolerance_m:
                converged = True
                break
        status = 0 if converged else int(FixStatus.NOT_CONVERGED)
        return EstimatorFix(_vec(y[:3]), float(y[3]), np.linalg.inv(normal), status)


def _vec(p: Sequence[float]) -> tuple[float, float, float]:
    return float(p[0]), float(p[1]), float(p[2])
