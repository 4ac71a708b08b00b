"""The leader's inertial sensor: its velocity and its displacement over a frame.

A velocity reading is truth + bias + white noise per ECEF axis
(:class:`~emulator.plan.scenario.InertialConfig`); the bias is a first-order
Gauss-Markov process drawn once a frame from the seed and held in between.
The displacement over the few tens of milliseconds of a frame's epoch
alignment is the true one plus the bias times the interval (the white
noise averages out over that interval far below a millimetre). With the
default configuration (all zero) both are exact.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from emulator.devices.clock import ClockModel
from emulator.devices.config import InertialConfig
from emulator.devices.streams import Salt, clock_rng, inertial_noise_rng
from emulator.truth.elementary import exp_f
from protocol.timebase import Instant

__all__ = ["InertialSensor", "LeaderTruth", "gauss_markov"]

F64 = NDArray[np.float64]

#: The leader's true ECEF position (T, 3) at true times (T,) s.
LeaderTruth = Callable[[F64], F64]


def gauss_markov(
    rng: np.random.Generator, shape: tuple[int, ...], sigma: float, tau_s: float, dt_s: float
) -> F64:
    """First-order Gauss-Markov sequences along axis 1 of ``shape`` (stationary from the start).

    x[0] ~ N(0, sigma^2); x[t + 1] = a x[t] + sigma sqrt(1 - a^2) w, a = exp(-dt / tau).
    """
    w = rng.standard_normal(shape)
    if sigma == 0.0:
        return np.zeros(shape)
    a = exp_f(-dt_s / tau_s)
    x0 = sigma * w[:, :1]
    drive = sigma * math.sqrt(1.0 - a * a) * w[:, 1:]
    from scipy import signal  # only with a bias: its import is 0.3 s of start-up

    rest = signal.lfilter([1.0], [1.0, -a], drive, axis=1, zi=a * x0)[0]
    return np.concatenate([x0, rest], axis=1)


class InertialSensor:
    """The leader's own motion as its inertial unit measures it."""

    def __init__(
        self,
        leader_position: LeaderTruth,
        clock: ClockModel,
        config: InertialConfig | None = None,
        *,
        seed: int = 0,
        span_s: tuple[float, float] = (0.0, 0.0),
        frame_s: float = 0.1,
        leader_velocity: LeaderTruth | None = None,
    ) -> None:
        self.leader_position = leader_position
        self.leader_velocity = leader_velocity
        self.clock = clock
        self.config = config or InertialConfig()
        self.seed = seed
        self.frame_s = frame_s
        self.t0 = span_s[0]
        n = max(2, math.ceil((span_s[1] - span_s[0]) / frame_s) + 2)
        c = self.config
        rng = clock_rng(seed, Salt.INERTIAL_BIAS)
        # (3, n): one Gauss-Markov sequence per axis
        self._bias = gauss_markov(rng, (3, n), c.bias_sigma_mps, c.bias_tau_s, frame_s)

    def bias_mps(self, t_true_s: float) -> F64:
        """The velocity bias (3,) ECEF m/s held at true time t."""
        k = min(max(round((t_true_s - self.t0) / self.frame_s), 0), self._bias.shape[1] - 1)
        return np.asarray(self._bias[:, k])

    @property
    def exact(self) -> bool:
        c = self.config
        return c.velocity_sigma_mps == 0.0 and c.bias_sigma_mps == 0.0

    def velocity(self, frame: int, at: Instant) -> F64:
        """The velocity (3,) ECEF m/s it reads in ``frame`` when the clock reads ``at``."""
        if self.leader_velocity is None:
            raise ValueError("this inertial sensor was made without the leader's velocity")
        t = self.clock.true_of(at).seconds
        v = self.leader_velocity(np.array([t]))[0]
        noise = self.config.velocity_sigma_mps * inertial_noise_rng(
            self.seed, frame
        ).standard_normal(3)
        return np.asarray(v + self.bias_mps(t) + noise)

    def displacement(self, epoch: Instant, at: list[Instant]) -> F64:
        """p(at_i) - p(epoch), (n, 3) ECEF m, for clock readings near ``epoch``."""
        t_e = self.clock.true_of(epoch)
        dt = np.array([self.clock.true_of(x).minus(t_e) for x in at])
        t0 = t_e.seconds
        p = self.leader_position(np.concatenate([[t0], t0 + dt]))
        moved = np.asarray(p[1:] - p[0])
        if self.config.bias_sigma_mps > 0.0:
            moved = moved + dt[:, None] * self.bias_mps(t0)
        return moved
