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

from emulator.coop.network import HeardRange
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

    def step(
        self,
        dt: float,
        displacement: F64,
        gnss: F64 | None,
        gnss_sigma_m: float,
        baro_m: float,
        baro_sigma_m: float,
        ranges: list[HeardRange],
    ) -> tuple[F64, F64]:
        """Take the GNSS fix, or move by ``displacement`` over ``dt`` when denied (None);
        its position (3,) and covariance (3, 3)."""
        if gnss is not None:
            self.x, self.p = start_state(np.asarray(gnss), np.asarray(gnss_sigma_m), self.motion)
        elif dt > 0.0:
            self.x, self.p = predict(self.x, self.p, displacement, dt, self.motion)
        return self.x[:3].copy(), self.p[:3, :3].copy()
