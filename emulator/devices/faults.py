"""Runtime fault state of one UAV: what MAV_CMD_INJECT_FAILURE and SIM_* set.

Sans-I/O and without MAVLink: :class:`emulator.node.commands.CommandHandler`
decodes the commands and changes this state; the member's transmitter and
the leader's radio ask it, beacon by beacon, what happens to the signal.
The failure types are MAVLink's FAILURE_TYPE values (common.xml).
"""

from __future__ import annotations

from dataclasses import dataclass

from emulator.devices.streams import runtime_link_rng
from protocol.mav import (
    FAILURE_TYPE_DELAYED,
    FAILURE_TYPE_GARBAGE,
    FAILURE_TYPE_INTERMITTENT,
    FAILURE_TYPE_OFF,
    FAILURE_TYPE_OK,
    FAILURE_TYPES,
)
from protocol.units import C_MPS

__all__ = [
    "DELAY_S",
    "FAILURE_TYPE_DELAYED",
    "FAILURE_TYPE_GARBAGE",
    "FAILURE_TYPE_INTERMITTENT",
    "FAILURE_TYPE_OFF",
    "FAILURE_TYPE_OK",
    "SUPPORTED_FAILURE_TYPES",
    "RuntimeFaults",
]

SUPPORTED_FAILURE_TYPES = frozenset(FAILURE_TYPES.values())
#: DELAYED: the signal arrives this much late (10 ns: a 3 m range bias).
DELAY_S = 10e-9
#: INTERMITTENT: the probability that a beacon is lost.
INTERMITTENT_LOSS = 0.5


@dataclass
class RuntimeFaults:
    """A UAV's link faults set at runtime."""

    failure: int = FAILURE_TYPE_OK
    loss: float = 0.0
    noise_m: float = 0.0

    def effect(self, frame: int, sysid: int, seed: int) -> tuple[bool, bool, float]:
        """(lost, garbage, delay_s) for ``sysid``'s beacon of ``frame``."""
        if self.failure == FAILURE_TYPE_OFF:
            return True, False, 0.0
        if self.idle:  # nothing to draw: the draws are keyed by frame, none is skipped
            return False, False, 0.0
        rng = runtime_link_rng(seed, frame, sysid)
        lost = float(rng.random()) < self.loss
        if self.failure == FAILURE_TYPE_INTERMITTENT:
            lost |= float(rng.random()) < INTERMITTENT_LOSS
        delay = DELAY_S if self.failure == FAILURE_TYPE_DELAYED else 0.0
        if self.noise_m > 0.0:
            delay += self.noise_m / C_MPS * float(rng.standard_normal())
        return lost, self.failure == FAILURE_TYPE_GARBAGE, delay

    @property
    def idle(self) -> bool:
        return self.failure == FAILURE_TYPE_OK and self.loss == 0.0 and self.noise_m == 0.0
