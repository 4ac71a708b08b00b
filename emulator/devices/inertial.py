"""Every UAV's inertial sensor: its velocity readings and its displacements.

One device for the leader and the members (the model: emulator.models.inertial).
A reading is truth + bias + white noise per ECEF axis; the bias is a
first-order Gauss-Markov sequence, one value a step of the run, drawn from
the UAV's own stream (devices/streams.py) when first asked for and held over
the step. What each role asks of it:

- the leader's flight software: the velocity it reads in a frame
  (:meth:`InertialSensor.velocity`) and its displacement over the few tens
  of milliseconds of a frame's epoch alignment (:meth:`InertialSensor.displacement`:
  the true one plus the bias times the interval; the white noise averages
  out over that interval far below a millimetre), both at its clock's
  readings;
- a member's flight software: its displacement between two frames, the true
  one plus the accumulated error (:meth:`InertialSensor.drift_m`: the bias
  and the white noise of every step between), and within a frame
  (:meth:`InertialSensor.moved`).

With the default configuration (all zero) every displacement is exact.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from emulator.devices.clock import ClockModel
from emulator.devices.streams import Salt, clock_rng, inertial_noise_rng, member_inertial_rng
from emulator.models.inertial import InertialConfig
from protocol.timebase import Instant

__all__ = ["InertialSensor", "TruthTrack"]

F64 = NDArray[np.float64]

#: A UAV's true ECEF position (or velocity) (T, 3) at true times (T,) s.
TruthTrack = Callable[[F64], F64]


class InertialSensor:
    """One UAV's inertial unit over ``steps`` steps of ``step_s`` from true time ``t0_s``.

    ``rng`` is its stream: the bias table (and, for dead reckoning, the white
    noise of every step after it); ``clock`` reads the leader's times (its
    flight software asks at clock readings); ``noise_rng(frame)`` a velocity
    reading's white noise.
    """

    def __init__(
        self,
        config: InertialConfig,
        position: TruthTrack,
        rng: np.random.Generator,
        *,
        steps: int,
        step_s: float,
        t0_s: float = 0.0,
        velocity: TruthTrack | None = None,
        clock: ClockModel | None = None,
        noise_rng: Callable[[int], np.random.Generator] | None = None,
    ) -> None:
        self.config = config
        self.position = position
        self.velocity_truth = velocity
        self.clock = clock
        self.steps = max(steps, 1)
        self.step_s = step_s
        self.t0_s = t0_s
        self._rng = rng
        self._noise_rng = noise_rng

    @classmethod
    def leader(
        cls,
        config: InertialConfig,
        position: TruthTrack,
        clock: ClockModel,
        *,
        seed: int = 0,
        span_s: tuple[float, float] = (0.0, 0.0),
        frame_s: float = 0.1,
        velocity: TruthTrack | None = None,
    ) -> InertialSensor:
        """The leader's: a step a frame over the run's span, read at its clock's times."""
        steps = max(2, math.ceil((span_s[1] - span_s[0]) / frame_s) + 2)
        return cls(
            config, position, clock_rng(seed, Salt.INERTIAL_BIAS), steps=steps, step_s=frame_s,
            t0_s=span_s[0], velocity=velocity, clock=clock,
            noise_rng=functools.partial(inertial_noise_rng, seed),
        )  # fmt: skip

    @classmethod
    def member(
        cls, config: InertialConfig, position: TruthTrack, *, seed: int, sysid: int,
        frames: range, frame_s: float,
    ) -> InertialSensor:  # fmt: skip
        """A member's: a step a frame of its run (step k is frame ``frames.start + k``)."""
        rng = member_inertial_rng(seed, sysid)
        return cls(config, position, rng, steps=len(frames), step_s=frame_s,
                   t0_s=frames.start * frame_s)  # fmt: skip

    # -- the tables -------------------------------------------------------------------

    @functools.cached_property
    def _bias(self) -> F64:
        """(steps, 3) the bias held over each step, m/s (drawn when first asked for: a
        UAV whose sensor is never read never imports scipy's filter)."""
        c = self.config
        return np.asarray(c.draw_bias(self._rng, (3, self.steps), self.step_s).T)

    @functools.cached_property
    def _drift(self) -> F64:
        """(steps, 3) the error accumulated up to each step from the run's start, m."""
        bias = self._bias  # first: the white noise follows the bias in the stream
        white = self._rng.standard_normal((self.steps, 3))
        c = self.config
        return np.asarray(np.cumsum(self.step_s * (bias + c.velocity_sigma_mps * white), axis=0))

    @property
    def exact(self) -> bool:
        return self.config.exact

    def bias_at(self, step: int) -> F64:
        """The bias (3,) ECEF m/s held over ``step`` (clamped to the table)."""
        if self.config.bias_sigma_mps == 0.0:
            return np.zeros(3)
        return np.asarray(self._bias[min(max(step, 0), self.steps - 1)])

    def bias_mps(self, t_true_s: float) -> F64:
        """The bias (3,) ECEF m/s held at true time ``t_true_s``."""
        return self.bias_at(round((t_true_s - self.t0_s) / self.step_s))

    def drift_m(self, step: int) -> F64:
        """The error (3,) m accumulated up to ``step`` since the run's start: a measured
        displacement between two steps is the true one plus the difference."""
        return np.asarray(self._drift[step])

    # -- what a flight software reads ---------------------------------------------------

    def moved(self, t0_s: float, t1_s: float, step: int) -> F64:
        """The displacement (3,) m it measures from true time ``t0_s`` to ``t1_s`` inside
        ``step``: the true one plus the bias over the interval."""
        p = self.position(np.array([t0_s, t1_s]))
        return np.asarray(p[1] - p[0] + (t1_s - t0_s) * self.bias_at(step))

    def _clock(self) -> ClockModel:
        if self.clock is None:
            raise ValueError("this inertial sensor reads no clock (a member's)")
        return self.clock

    def velocity(self, frame: int, at: Instant) -> F64:
        """The velocity (3,) ECEF m/s it reads in ``frame`` when the clock reads ``at``."""
        if self.velocity_truth is None or self._noise_rng is None:
            raise ValueError("this inertial sensor was made without the UAV's velocity")
        t = self._clock().true_of(at).seconds
        v = self.velocity_truth(np.array([t]))[0]
        noise = self.config.velocity_sigma_mps * self._noise_rng(frame).standard_normal(3)
        return np.asarray(v + self.bias_mps(t) + noise)

    def displacement(self, epoch: Instant, at: list[Instant]) -> F64:
        """p(at_i) - p(epoch), (n, 3) ECEF m, for clock readings near ``epoch``."""
        clock = self._clock()
        t_e = clock.true_of(epoch)
        dt = np.array([clock.true_of(x).minus(t_e) for x in at])
        t0 = t_e.seconds
        p = self.position(np.concatenate([[t0], t0 + dt]))
        moved = np.asarray(p[1:] - p[0])
        if self.config.bias_sigma_mps > 0.0:
            moved = moved + dt[:, None] * self.bias_mps(t0)
        return moved
