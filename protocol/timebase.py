"""Synthetic time: picosecond instants and the shared scenario timebase.

Every process shares the scenario epoch (a wall-clock instant) and a speedup
factor: sim time t = (wall - epoch) * speedup. Timestamps on the wire are
computed from the TDMA schedule, never read from the OS clock, so results
depend on the seed only.

An :class:`Instant` is an integer number of picoseconds since the scenario
epoch plus a fraction of a picosecond: differences of nearby instants stay
exact to ~1e-10 ps (3e-11 m of range), which float seconds at t ~ 1000 s
(0.1 ps, 3e-5 m) would not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.units import PS_PER_S

__all__ = ["Instant", "Timebase"]


@dataclass(frozen=True, order=True)
class Instant:
    """``ps + frac`` picoseconds since the scenario epoch, 0 <= frac < 1."""

    ps: int
    frac: float = 0.0

    @classmethod
    def from_seconds(cls, t_s: float) -> Instant:
        return cls(0).plus(t_s)

    def plus(self, dt_s: float) -> Instant:
        """This instant moved by a small interval ``dt_s`` (seconds)."""
        total = self.frac + dt_s * PS_PER_S
        whole = math.floor(total)
        frac = total - whole
        if frac >= 1.0:  # a tiny negative total rounds to exactly 1
            whole, frac = whole + 1, 0.0
        return Instant(self.ps + int(whole), frac)

    def minus(self, other: Instant) -> float:
        """``self - other`` in seconds, exact for nearby instants."""
        return ((self.ps - other.ps) + (self.frac - other.frac)) / PS_PER_S

    @property
    def seconds(self) -> float:
        """Seconds since the epoch (float: ~0.1 ps resolution at 1000 s)."""
        return (self.ps + self.frac) / PS_PER_S


@dataclass(frozen=True)
class Timebase:
    """Wall clock <-> sim time for one run: t = (wall - epoch) * speedup."""

    epoch_wall_s: float
    speedup: float = 1.0

    def __post_init__(self) -> None:
        if not self.speedup > 0.0:
            raise ValueError(f"speedup must be positive, got {self.speedup}")

    def sim(self, wall_s: float) -> float:
        return (wall_s - self.epoch_wall_s) * self.speedup

    def wall(self, sim_s: float) -> float:
        return self.epoch_wall_s + sim_s / self.speedup
