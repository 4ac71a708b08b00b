"""The leader's barometric altimeter: its height with noise, a bias and a bias random walk.

reading(t) = h_true(t) + bias_m + w(t) + sigma_m * N(0, 1), with w a random
walk of ``walk_m_per_sqrt_s`` (its standard deviation grows as sqrt(t)),
drawn once a frame from the seed and held in between; one white draw per
reading, by frame. Typical MEMS baros (Bosch BMP388 class, in still air):
noise ~0.1-0.5 m, a bias of metres that a flight's weather moves slowly;
the defaults are a clean 1 m sensor, the scale the geometry study assumes.
"""

from __future__ import annotations

import math

import numpy as np

from emulator.devices.config import BaroConfig
from emulator.devices.streams import Salt, baro_noise_rng, clock_rng

__all__ = ["Barometer"]


class Barometer:
    """The emulated altimeter of the leader for one run."""

    def __init__(
        self,
        config: BaroConfig,
        seed: int,
        span_s: tuple[float, float],
        frame_s: float,
        sysid: int | None = None,
    ):
        self.config = config
        self.seed = seed
        #: a member's own baro (None: the leader's, its streams as they always were)
        self.sysid = sysid
        self.frame_s = frame_s
        self.t0 = span_s[0]
        n = max(2, math.ceil((span_s[1] - span_s[0]) / frame_s) + 2)
        steps = clock_rng(seed, Salt.BARO_WALK).standard_normal(n)
        self._walk = np.concatenate([[0.0], np.cumsum(steps[1:])]) * (
            config.walk_m_per_sqrt_s * math.sqrt(frame_s)
        )

    def read(self, frame: int, t_true_s: float, h_true_m: float) -> float:
        """The height (m above the WGS-84 ellipsoid) it reads in ``frame`` at true time t."""
        c = self.config
        k = min(max(round((t_true_s - self.t0) / self.frame_s), 0), len(self._walk) - 1)
        rng = (
            baro_noise_rng(self.seed, frame)
            if self.sysid is None
            else np.random.default_rng([self.seed, int(Salt.BARO_NOISE), frame, self.sysid])
        )
        noise = c.sigma_m * float(rng.standard_normal())
        return h_true_m + c.bias_m + float(self._walk[k]) + noise
