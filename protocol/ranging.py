"""The ranging mode: what the leader measures, and what each role does for it.

One enum for the scenario file, the leader, the members and the estimators:
every question "does this mode ..." is a property here, asked in one place.
"""

from __future__ import annotations

import enum

__all__ = ["RangingMode"]


class RangingMode(enum.Enum):
    """``one_way``: the members' beacons timed on arrival (pseudo-ranges, clock bias
    unknown; the paper's). ``two_way``: the leader's beacon in slot 0, each member's
    reply timestamps it (double-sided round trips, no clock bias). ``both``: the
    two-way ranges and the one-way pseudo-ranges of the same beacons (the clock
    bias and its rate from their difference)."""

    ONE_WAY = "one_way"
    TWO_WAY = "two_way"
    BOTH = "both"

    @property
    def leader_beacons(self) -> bool:
        """The leader sends its own beacon in slot 0 and members answer it."""
        return self is not RangingMode.ONE_WAY

    @property
    def member_replies(self) -> bool:
        """A member holds its slot for the leader's beacon of the frame (DS-TWR's reply)."""
        return self.leader_beacons

    @property
    def measures_bias(self) -> bool:
        """The leader's clock bias is observed (one-way pseudo-ranges are measured)."""
        return self is not RangingMode.TWO_WAY

    @property
    def min_ranges(self) -> int:
        """Ranges of one frame that determine a fix with a height: four unknowns with the
        clock bias (one-way), three without it (the baro's height is the fourth datum)."""
        return 4 if self is RangingMode.ONE_WAY else 3

    @classmethod
    def parse(cls, value: str) -> RangingMode:
        """The mode named ``value``; a ValueError naming the choices otherwise."""
        try:
            return cls(value)
        except ValueError:
            names = ", ".join(m.value for m in cls)
            raise ValueError(f"expected one of {names}, got {value!r}") from None
