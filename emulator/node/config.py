"""What one UAV process flies: the scenario plus the run's settings, and its frames."""

from __future__ import annotations

import math
from dataclasses import dataclass

from emulator.devices.navigation import ERROR_MODELS, ErrorModel
from emulator.fix.registry import DEFAULT_METHOD, check
from emulator.plan.scenario import Scenario
from emulator.truth.trajectory import FormationFlight
from protocol.tdma import TdmaSchedule

__all__ = ["NodeConfig", "schedule_of"]


def schedule_of(scenario: Scenario) -> TdmaSchedule:
    """The scenario's TDMA schedule: slot 0 the leader's, then the members'."""
    t = scenario.tdma
    return TdmaSchedule.from_ms(t.frame_ms, t.slot_ms, t.guard_ms, scenario.sysids)


@dataclass(frozen=True)
class NodeConfig:
    """One UAV process's run: the scenario plus what the command line sets."""

    scenario: Scenario
    sysid: int
    start_s: float = 0.0
    duration_s: float | None = None  # default: to the end of the flight
    seed: int = 0
    k: float = 0.0
    model: ErrorModel = "fixed"
    method: str = DEFAULT_METHOD
    align: bool = True
    bias_rate: bool = True
    #: beacons of a frame later than this after its end are lost to the fix
    fix_deadline_s: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.k) and self.k >= 0.0):
            raise ValueError(f"k must be a finite number >= 0, got {self.k}")
        if self.model not in ERROR_MODELS:
            raise ValueError(f"model must be 'fixed' or 'white', got {self.model!r}")
        if self.duration_s is not None and not self.duration_s > 0.0:
            raise ValueError(f"duration must be positive, got {self.duration_s} s")
        if self.sysid not in self.scenario.sysids:
            raise ValueError(
                f"sysid {self.sysid} is not in the scenario (sysids {self.scenario.sysids})"
            )
        # the one check of a method, wherever it came from (file, flag, grid, replay)
        check(self.method, self.scenario.ranging.mode)

    @property
    def is_leader(self) -> bool:
        return self.sysid == self.scenario.leader.sysid

    def frames(self, flight: FormationFlight) -> range:
        """The frames this run flies: whole frames inside [start, start + duration]."""
        tdma = schedule_of(self.scenario)
        end = flight.duration_s if self.duration_s is None else self.start_s + self.duration_s
        end = min(end, flight.duration_s)
        first = math.ceil(self.start_s / tdma.frame_s - 1e-9)
        last = tdma.frames_in(end)
        if last <= first:
            raise ValueError(
                f"no whole TDMA frame between {self.start_s} s and {end} s of the flight"
            )
        return range(first, last)
