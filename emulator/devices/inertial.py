"""The leader's inertial sensor: its own displacement over a frame, in its clock's time."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from emulator.devices.clock import ClockModel
from protocol.timebase import Instant

__all__ = ["InertialSensor", "LeaderTruth"]

F64 = NDArray[np.float64]

#: The leader's true ECEF position (T, 3) at true times (T,) s.
LeaderTruth = Callable[[F64], F64]


class InertialSensor:
    """The leader's own motion: truth plus its error (default none: exact dead reckoning)."""

    def __init__(self, leader_position: LeaderTruth, clock: ClockModel) -> None:
        self.leader_position = leader_position
        self.clock = clock

    def displacement(self, epoch: Instant, at: list[Instant]) -> F64:
        """p(at_i) - p(epoch), (n, 3) ECEF m, for clock readings near ``epoch``."""
        t_e = self.clock.true_of(epoch)
        dt = np.array([self.clock.true_of(x).minus(t_e) for x in at])
        t0 = t_e.seconds
        p = self.leader_position(np.concatenate([[t0], t0 + dt]))
        return np.asarray(p[1:] - p[0])
