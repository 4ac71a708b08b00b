"""The leader: its emulated radio, its inertial sensor and its flight software.

Data flow of one frame (DESIGN.md):

1. :class:`LeaderRadio` takes each member's datagram with its truth sidecar,
   solves the true arrival time from truth (light time, the leader moving
   while the signal flies), reads it on the leader's clock, strips the truth
   and hands the flight software a :class:`RangeMeasurement`.
2. :class:`FlightSoftware` turns the frame's measurements into pseudo-ranges
   ``rho_i = c (t_rx_i - t_tx_i)``, brings them to one epoch and solves the
   fix. It never sees truth: its only other input is its own inertial
   velocity and acceleration (:class:`InertialSensor`, an emulated sensor).

Epoch alignment (the model): the ranges of one frame are received at
different instants t_i (20 ms apart; the leader moves 1.7 m per slot). The
fix epoch t_e is their mean. The leader's inertial navigation gives its own
displacement D_i = p(t_i) - p(t_e) over those few tens of milliseconds (dead
reckoning; the emulated sensor is exact by default), so each range is a range
from p(t_e) to the shifted anchor a_i - D_i. A velocity-and-acceleration
(second-order) model instead leaves the jerk term, ~1e-6 m in a turn, which
this geometry turns into centimetres. The bias moves too: b(t_i) = b(t_e) +
bdot (t_i - t_e), with bdot the slope of a straight-line fit to the last 50
fixes' biases, so rho_i + bdot (t_e - t_i) is referred to t_e.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.clock import C_MPS, ClockModel
from emulator.commands import RuntimeLink
from emulator.fix import Fix, FixStatus, Method, solve_fix
from emulator.link import LinkModel
from protocol.codec import Beacon, Truth
from protocol.timebase import Instant

__all__ = [
    "C_MPS",
    "ClockModel",
    "FixOutput",
    "FlightSoftware",
    "InertialSensor",
    "LeaderRadio",
    "RangeMeasurement",
]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class RangeMeasurement:
    """What the flight software gets for one member in one frame (no truth)."""

    sysid: int
    frame: int
    t_tx_ps: int
    t_rx: Instant  # leader's clock
    position: tuple[float, float, float]  # the member's reported position


#: The leader's true ECEF position (T, 3) at true times (T,) s.
LeaderTruth = Callable[[F64], F64]


class LeaderRadio:
    """The leader's emulated receiver: truth in, measurements out.

    ``channel`` (the scenario's channel faults) and ``runtime`` (link faults set
    over MAVLink) decide per beacon whether it is lost and how late it arrives;
    ``jammers(t)`` gives the true positions of the jammers active at sim time t.
    """

    def __init__(
        self,
        leader_position: LeaderTruth,
        clock: ClockModel,
        *,
        channel: LinkModel | None = None,
        runtime: RuntimeLink | None = None,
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
        self.last_sinr_db: dict[int, float] = {}

    def arrival_delays(self, t_tx_s: F64, p_tx: F64, iterations: int = 1) -> F64:
        """Light time tau (n,) s: |p_leader(t_tx + tau) - p_tx| = c tau, by iteration.

        Each iteration shrinks the error by v/c ~ 3e-7: from the leader's 0.24 mm
        of motion while the signal flies, one leaves 7e-11 m.
        """
        tau = np.linalg.norm(self.leader_position(t_tx_s) - p_tx, axis=-1) / C_MPS
        for _ in range(iterations):
            tau = np.linalg.norm(self.leader_position(t_tx_s + tau) - p_tx, axis=-1) / C_MPS
        return np.asarray(tau)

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
                    beacon.sysid, beacon.frame, beacon.t_tx_ps, t_rx_local, beacon.position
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
            if eff.sinr_db is not None:
                self.last_sinr_db[beacon.sysid] = eff.sinr_db
        if self.runtime is not None and not self.runtime.idle:
            r_lost, garbage, r_delay = self.runtime.effect(beacon.frame, beacon.sysid, self.seed)
            lost |= r_lost or garbage
            delay += r_delay
        return lost, delay


class InertialSensor:
    """The leader's own motion: truth plus its error (default none)."""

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


@dataclass(frozen=True)
class FixOutput:
    """The flight software's result for one frame."""

    frame: int
    epoch: Instant  # leader's clock
    fix: Fix | None  # None when fewer than four ranges
    members_heard: int

    @property
    def available(self) -> bool:
        return self.fix is not None and bool(self.fix.ok)

    @property
    def status(self) -> int:
        return int(FixStatus.UNAVAILABLE) if self.fix is None else int(self.fix.status)


class FlightSoftware:
    """The leader's telemetric fix, frame by frame (sans-I/O, no truth)."""

    def __init__(
        self,
        ins: InertialSensor,
        *,
        method: Method = "wls",
        align: bool = True,
        bias_rate: bool = True,
    ) -> None:
        self.ins = ins
        self.method = method
        self.align = align
        self.bias_rate = bias_rate
        self._history: list[tuple[Instant, F64, float]] = []  # epoch, position, bias

    HISTORY = 50

    def _bias_rate(self) -> float:
        """Slope of a straight line through the last fixes' biases, m/s."""
        if not self.bias_rate or len(self._history) < 2:
            return 0.0
        t_ref = self._history[-1][0]
        t = np.array([h[0].minus(t_ref) for h in self._history])
        b = np.array([h[2] for h in self._history])
        tc = t - t.mean()
        denom = float(tc @ tc)
        return float(tc @ (b - b.mean()) / denom) if denom > 0 else 0.0

    def _remember(self, epoch: Instant, position: F64, bias: float) -> None:
        """Keep the fix for the bias rate; restart the line when the clock jumps.

        A bias further from the line's prediction than five times the line's
        own scatter (plus 1 m) is a clock step or a frequency change: the
        history restarts from the last fix, so the rate is relearnt in two
        frames instead of fifty.
        """
        h = self._history
        if len(h) >= 3:
            t_ref = h[-1][0]
            t = np.array([x[0].minus(t_ref) for x in h])
            b = np.array([x[2] for x in h])
            slope = self._bias_rate()
            resid = b - (b.mean() + slope * (t - t.mean()))
            predicted = b.mean() + slope * (epoch.minus(t_ref) - t.mean())
            if abs(bias - predicted) > 5.0 * float(np.sqrt(np.mean(resid**2))) + 1.0:
                del h[:-1]
        h.append((epoch, position, bias))
        del h[: -self.HISTORY]

    def solve(self, frame: int, ranges: list[RangeMeasurement]) -> FixOutput:
        heard = len(ranges)
        if heard == 0:
            return FixOutput(frame, Instant(0), None, 0)
        base = ranges[0].t_rx
        offsets = np.array([m.t_rx.minus(base) for m in ranges])
        epoch = base.plus(float(offsets.mean()))
        if heard < 4:
            return FixOutput(frame, epoch, None, heard)
        rho = np.array([C_MPS * m.t_rx.minus(Instant(m.t_tx_ps)) for m in ranges])
        anchors = np.array([m.position for m in ranges], dtype=float)
        d = np.array([epoch.minus(m.t_rx) for m in ranges])  # t_e - t_i
        # one inertial call: the displacement to every reception and to the last fix
        at = [m.t_rx for m in ranges] + ([self._history[-1][0]] if self._history else [])
        moved = self.ins.displacement(epoch, at)
        if self.align:
            anchors = anchors - moved[:heard]
            rho = rho + self._bias_rate() * d
        prior = None
        if self._history:
            # the previous fix carried forward by dead reckoning
            prior = self._history[-1][1] - moved[heard]
        fix = solve_fix(anchors, rho, prior=prior, method=self.method)
        if fix.ok:
            self._remember(epoch, fix.position.copy(), float(fix.bias))
        return FixOutput(frame, epoch, fix, heard)
