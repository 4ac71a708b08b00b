"""A member's own solution without cooperation: its GNSS fix, else dead reckoning from it.

While its GNSS has a fix, the member reports it with the receiver's ``k^2 I``.
Denied, it adds its inertial displacement of each epoch to the last solution
and predicts the covariance of ``[p, u]`` with the inertial model's step
(emulator.coop.steps.predict, the same prediction as every cooperative
filter's): from the last fix's ``k^2`` and the bias's own variance, it grows
with the time since the fix (the velocity noise as a random walk of the
position, the bias as its integrated drift).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from emulator.coop.network import MemberStep
from emulator.coop.steps import predict, start_state
from emulator.models.inertial import InertialConfig

__all__ = ["DeadReckoning"]

F64 = NDArray[np.float64]


class DeadReckoning:
    """One member's GNSS pass-through and dead reckoning (a member estimator, the module's text)."""

    #: it uses no ranges: a member running it sends no cooperative fix
    cooperative = False

    def __init__(self, motion: InertialConfig, start: F64, start_sigma_m: float) -> None:
        self.motion = motion
        self.x, self.p = start_state(np.asarray(start), np.asarray(start_sigma_m), motion)

    def needs_motion(self, denied: bool) -> bool:
        """Whether a step needs the displacement: only while it dead-reckons."""
        return denied

    def step(self, measured: MemberStep) -> tuple[F64, F64]:
        """Take the GNSS fix, or move by the displacement when denied; its position (3,)
        and covariance (3, 3) (the baro and the ranges are not used)."""
        m = measured
        if m.gnss_ecef_m is not None:
            sigma = np.asarray(m.gnss_sigma_m)
            self.x, self.p = start_state(np.asarray(m.gnss_ecef_m), sigma, self.motion)
        elif m.dt_s > 0.0:
            self.x, self.p = predict(self.x, self.p, m.displacement_m, m.dt_s, self.motion)
        return self.x[:3].copy(), self.p[:3, :3].copy()
