"""The TDMA schedule: frames of equal slots, one slot per UAV.

Frame f starts at f * frame_s; slot s of it at f * frame_s + s * slot_s; a
UAV transmits ``guard_s`` into its slot. Slot 0 is the leader's, slots 1..n
the members' in scenario order. All times are integer picoseconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from protocol.units import PS_PER_S

__all__ = ["TdmaSchedule"]


@dataclass(frozen=True)
class TdmaSchedule:
    frame_ps: int
    slot_ps: int
    guard_ps: int
    #: sysid of the UAV owning each slot, slot 0 first
    owners: tuple[int, ...]
    _slot_of: dict[int, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.slot_ps <= 0 or self.frame_ps <= 0:
            raise ValueError("frame and slot lengths must be positive")
        if not 0 <= self.guard_ps < self.slot_ps:
            raise ValueError(f"guard ({self.guard_ps} ps) must be shorter than a slot")
        if len(self.owners) * self.slot_ps > self.frame_ps:
            raise ValueError(
                f"{len(self.owners)} slots of {self.slot_ps * 1000 / PS_PER_S:g} ms do not fit "
                f"in a {self.frame_ps * 1000 / PS_PER_S:g} ms frame"
            )
        if len(set(self.owners)) != len(self.owners):
            raise ValueError(f"a sysid owns two slots: {self.owners}")
        object.__setattr__(self, "_slot_of", {s: i for i, s in enumerate(self.owners)})

    @classmethod
    def from_ms(
        cls, frame_ms: float, slot_ms: float, guard_ms: float, owners: Sequence[int]
    ) -> TdmaSchedule:
        def ps(ms: float) -> int:
            return round(ms * PS_PER_S / 1000)

        return cls(ps(frame_ms), ps(slot_ms), ps(guard_ms), tuple(owners))

    @property
    def frame_s(self) -> float:
        return self.frame_ps / PS_PER_S

    @property
    def early_ps(self) -> int:
        """How far before its send time a datagram may reach its receiver's sim time.

        In lockstep a process runs one grant ahead of what it has heard: the clock's
        window (one frame) from the earliest pending timer, which is at most the
        longest wait between two slots after the receiver's time. Paced, every
        process reads one wall clock and nothing arrives early. A beacon or a fix
        earlier than this is not the run's (docs/SECURITY.md).
        """
        last_to_next = self.frame_ps - (len(self.owners) - 1) * self.slot_ps
        return self.frame_ps + max(self.slot_ps, last_to_next)

    def close_ps(self, frame: int) -> int:
        """When ``frame``'s slots are over: its last slot's end plus the guard for the light
        time (1 ms: 300 km). The leader solves a frame no sooner, the ground takes no fix
        of it sooner: a complete set of beacons forged ahead only contests the slots."""
        return self.frame_end_ps(frame) + self.guard_ps

    def slot_of(self, sysid: int) -> int:
        try:
            return self._slot_of[sysid]
        except KeyError:
            raise ValueError(f"sysid {sysid} has no slot (slots: {self.owners})") from None

    def slot_start_ps(self, frame: int, slot: int) -> int:
        return frame * self.frame_ps + slot * self.slot_ps

    def send_time_ps(self, frame: int, sysid: int) -> int:
        """The synthetic send timestamp of ``sysid`` in ``frame``."""
        return self.slot_start_ps(frame, self.slot_of(sysid)) + self.guard_ps

    def frame_end_ps(self, frame: int) -> int:
        """End of the last slot of ``frame``."""
        return self.slot_start_ps(frame, len(self.owners))

    def frames_in(self, duration_s: float) -> int:
        """Number of whole frames whose last slot ends within ``duration_s``."""
        last = round(duration_s * PS_PER_S)
        n = last // self.frame_ps
        while n > 0 and self.frame_end_ps(n - 1) > last:
            n -= 1
        return int(n)
