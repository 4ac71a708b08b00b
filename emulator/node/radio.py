"""The leader's emulated radio: truth in, measurements out; and the light time every radio solves.

:func:`light_time` is the one solution of the signal's flight for a moving
receiver, the leader's and the members' alike. The leader's radio takes
each member's beacon with its truth sidecar, solves the true arrival time
from truth (light time, the leader moving while the signal
flies), applies the channel and the runtime link faults, reads the arrival
on the leader's clock, strips the truth and hands the flight software a
:class:`RangeMeasurement`. The flight software never sees truth.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from emulator.devices.channel import RadioChannel
from emulator.devices.clock import ClockModel
from emulator.devices.faults import RuntimeFaults
from emulator.devices.inertial import TruthTrack
from emulator.truth.portable import norm
from protocol.events import Beacon, Truth
from protocol.timebase import Instant
from protocol.units import C_MPS

__all__ = [
    "LIGHT_TIME_ITERATIONS",
    "LeaderRadio",
    "PendingFrame",
    "RangeMeasurement",
    "light_time",
]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: Each iteration shrinks the error by v/c ~ 3e-7: from the receiver's 0.24 mm of
#: motion while the signal flies, the second leaves 7e-11 m.
LIGHT_TIME_ITERATIONS = 2


def light_time(
    receiver_at: Callable[[F64], F64], p_tx: F64, iterations: int = LIGHT_TIME_ITERATIONS
) -> tuple[F64, F64]:
    """The light time tau (...,) s of signals sent from ``p_tx`` (..., 3) ECEF m to a
    moving receiver, |p_rx(t_tx + tau) - p_tx| = c tau by fixed-point iteration from
    tau = 0, and the receiver's position then.

    ``receiver_at(tau)`` is the receiver's true position (..., 3) at each send time
    plus ``tau``: the caller states how its times are kept (floats, Instants) and
    where its track ends.
    """
    tau = np.zeros(np.shape(p_tx)[:-1])
    p_rx = np.asarray(p_tx)
    for _ in range(iterations):
        p_rx = receiver_at(tau)
        tau = np.asarray(norm(p_rx - p_tx) / C_MPS)
    return tau, p_rx


@dataclass(frozen=True)
class RangeMeasurement:
    """What the flight software gets for one member in one frame (no truth)."""

    sysid: int
    frame: int
    t_tx_ps: int
    t_rx: Instant  # leader's clock
    position: tuple[float, float, float]  # the member's reported position
    #: the member's stated accuracy of that position (its beacon's), m
    accuracy_m: float = 0.0
    #: two-way: the member's clock reading of the leader's beacon of this frame
    t_rx_leader: Instant | None = None


@dataclass
class PendingFrame:
    """One frame's member beacons and their truth sidecars as they come, by sysid: what
    the radio reads once the frame is whole (a slot two senders claim is left out)."""

    pairs: dict[int, tuple[Beacon | None, Truth | None]] = field(default_factory=dict)
    #: members for which two different beacons or sidecars came: left out
    contested: set[int] = field(default_factory=set)

    def add(self, ev: Beacon | Truth) -> str | None:
        """Keep ``ev``; a reason when it is a repeat or contradicts what came before."""
        if ev.sysid in self.contested:
            return "contested slot"
        beacon, truth = self.pairs.get(ev.sysid, (None, None))
        old = beacon if isinstance(ev, Beacon) else truth
        if old is not None:
            if old == ev:
                return "repeated"  # the same datagram twice: harmless
            self.contested.add(ev.sysid)  # never first-come-wins
            self.pairs.pop(ev.sysid, None)
            return "contested slot"
        self.pairs[ev.sysid] = (ev, truth) if isinstance(ev, Beacon) else (beacon, ev)
        return None

    def complete(self, members: int) -> bool:
        whole = sum(1 for b, t in self.pairs.values() if b and t)
        return whole + len(self.contested) >= members

    def measured(self) -> list[tuple[Beacon, Truth]]:
        """The members with both halves, by sysid."""
        pairs = [(b, t) for b, t in self.pairs.values() if b is not None and t is not None]
        return sorted(pairs, key=lambda bt: bt[0].sysid)


class LeaderRadio:
    """The leader's emulated receiver: truth in, measurements out.

    ``channel`` (the scenario's channel faults) and ``runtime`` (link faults set
    over MAVLink) decide per beacon whether it is lost and how late it arrives;
    ``jammers(t)`` gives the true positions of the jammers active at sim time t.
    """

    def __init__(
        self,
        leader_position: TruthTrack,
        clock: ClockModel,
        *,
        channel: RadioChannel | None = None,
        runtime: RuntimeFaults | None = None,
        jammers: Callable[[float], dict[int, F64]] | None = None,
        seed: int = 0,
    ) -> None:
        self.leader_position = leader_position
        self.clock = clock
        self.channel = channel
        self.runtime = runtime
        self.jammers = jammers
        self.seed = seed
        self.lost = 0

    def arrival_delays(self, t_tx_s: F64, p_tx: F64) -> F64:
        """Light time tau (n,) s from each member's send (t_tx_s (n,), p_tx (n, 3)) to the
        leader: :func:`light_time` on the leader's track."""
        tau, _ = light_time(lambda dt: self.leader_position(t_tx_s + dt), p_tx)
        return tau

    def receive(self, pairs: list[tuple[Beacon, Truth]]) -> list[RangeMeasurement]:
        """Measurements of one batch of member beacons (each with its truth)."""
        if not pairs:
            return []
        t_true = [Instant(tr.t_ps, tr.t_frac_ps) for _, tr in pairs]
        t_s = np.array([t.seconds for t in t_true])
        p_tx = np.array([tr.position for _, tr in pairs])
        tau = self.arrival_delays(t_s, p_tx)
        impaired = (self.channel is not None and not self.channel.idle) or (
            self.runtime is not None and not self.runtime.idle
        )
        p_rx = self.leader_position(t_s + tau) if impaired else None
        out = []
        for k, ((beacon, _), t0, dt) in enumerate(zip(pairs, t_true, tau, strict=True)):
            delay = 0.0
            if p_rx is not None:
                lost, delay = self._impair(beacon, float(t_s[k]), p_tx[k], p_rx[k])
                if lost:
                    self.lost += 1
                    continue
            t_rx_local = self.clock.read(t0.plus(float(dt) + delay))
            out.append(
                RangeMeasurement(
                    beacon.sysid,
                    beacon.frame,
                    beacon.t_tx_ps,
                    t_rx_local,
                    beacon.position,
                    beacon.accuracy_m,
                    (
                        Instant(beacon.t_rx_leader_ps, beacon.t_rx_leader_frac)
                        if beacon.t_rx_leader_ps
                        else None
                    ),
                )
            )
        return out

    def _impair(self, beacon: Beacon, t_s: float, p_tx: F64, p_rx: F64) -> tuple[bool, float]:
        """Lost?, and the extra delay (s): the channel's faults, then the runtime ones."""
        lost, delay = False, 0.0
        if self.channel is not None and not self.channel.idle:
            jam = self.jammers(t_s) if self.jammers is not None else {}
            eff = self.channel.effect(beacon.frame, t_s, beacon.sysid, p_tx, p_rx, jam)
            lost, delay = eff.lost, eff.delay_s
        if self.runtime is not None and not self.runtime.idle:
            r_lost, garbage, r_delay = self.runtime.effect(beacon.frame, beacon.sysid, self.seed)
            lost |= r_lost or garbage
            delay += r_delay
        return lost, delay
