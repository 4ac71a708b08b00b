"""A member's emulated radio: truth in, what it heard out.

It reads two kinds of beacon, each with the sender's truth sidecar:

- the leader's (two-way ranging): the true arrival solved from truth (the
  light time, this member moving while the signal flies:
  emulator.node.radio.light_time), read on this member's clock; the flight
  software reports that reading in its own beacon (emulator.node.twr);
- another member's (``[navigation] cooperative``): the double-sided two-way
  range between the two at the sender's send time, with the link budget's
  noise (emulator.devices.channel.link_range_sigma_m; two-way ranging
  cancels every clock's offset), as a :class:`Heard`.

The channel (``[[faults]]`` jammer, loss, burst loss, range noise, meaconer)
acts on the links between members through the same
:class:`~emulator.devices.channel.RadioChannel` as the leader's, its SINR at
this receiver; its random draws are the sender's of that frame
(devices/streams.py), so a beacon lost is lost to every receiver at once, as
a broadcast that failed at its source. A delay of the signal moves a two-way
range by half of it (one message of the exchange late). The truth stops
here: the flight software (emulator.node.member_software) never sees it.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.devices.channel import RadioChannel, link_range_sigma_m
from emulator.devices.clock import ClockModel
from emulator.devices.config import RadioConfig
from emulator.devices.streams import member_range_rng
from emulator.node.radio import light_time
from emulator.truth.portable import norm
from emulator.truth.tracks import HermiteTrack
from protocol.covariance import unpack_covariance
from protocol.events import Beacon, Truth
from protocol.timebase import Instant
from protocol.units import C_MPS, PS_PER_S

__all__ = ["Heard", "MemberRadio"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Heard:
    """One neighbour's beacon as the flight software gets it (no truth)."""

    sysid: int
    frame: int
    t_tx_s: float  # the neighbour's send time (its beacon's stamp), s
    range_m: float
    range_var_m2: float
    position: F64  # (3,) its broadcast position, ECEF m
    covariance: F64  # (3, 3) m^2


class MemberRadio:
    """One member's emulated receiver (the module's text).

    ``track()`` makes this member's true track (tabulated once, when the
    first beacon needs it); ``duration_s`` is where the flight ends (a
    leader's beacon read past it finds the member where the flight left it).
    """

    def __init__(
        self,
        *,
        sysid: int,
        seed: int,
        clock: ClockModel,
        track: Callable[[], HermiteTrack],
        duration_s: float,
        radio: RadioConfig,
        channel: RadioChannel | None = None,
        jammers: Callable[[float], dict[int, F64]] | None = None,
    ) -> None:
        self.sysid = sysid
        self.seed = seed
        self.clock = clock
        self._make_track = track
        self.duration_s = duration_s
        self.radio = radio
        self.channel = channel if channel is not None and not channel.idle else None
        self.jammers = jammers
        #: member beacons the channel lost
        self.lost = 0

    @functools.cached_property
    def track(self) -> HermiteTrack:
        return self._make_track()

    def leader_beacon(self, truth: Truth) -> Instant:
        """When this member's clock read the leader's beacon whose truth is ``truth``."""
        t_tx = Instant(truth.t_ps, truth.t_frac_ps)
        end = self.duration_s

        def at(tau: F64) -> F64:
            t = min(max(t_tx.plus(float(tau)).seconds, 0.0), end)
            return np.asarray(self.track.position(np.array([t]))[0])

        tau, _ = light_time(at, np.asarray(truth.position))
        return self.clock.read(t_tx.plus(float(tau)))

    def hear(self, beacon: Beacon, truth: Truth) -> Heard | None:
        """Another member's beacon and its truth: the range, measured (None: lost, or not
        a neighbour's)."""
        if beacon.sysid == self.sysid or truth.frame != beacon.frame:
            return None
        t_tx = (truth.t_ps + truth.t_frac_ps) / PS_PER_S
        p_tx = np.asarray(truth.position)
        _, p_rx = light_time(lambda tau: self.track.position(np.array([t_tx + tau]))[0], p_tx)
        true_range = float(norm(p_rx - p_tx))
        if self.channel is not None:  # the channel's faults on this link
            jam = self.jammers(t_tx) if self.jammers is not None else {}
            eff = self.channel.effect(beacon.frame, t_tx, beacon.sysid, p_tx, p_rx, jam)
            if eff.lost:
                self.lost += 1
                return None
            true_range += 0.5 * C_MPS * eff.delay_s
        sigma = float(link_range_sigma_m(true_range, self.radio))
        noise = float(
            member_range_rng(self.seed, beacon.frame, self.sysid, beacon.sysid).standard_normal()
        )
        cov = unpack_covariance(beacon.covariance_m2, beacon.accuracy_m)
        return Heard(beacon.sysid, beacon.frame, beacon.t_tx_ps / PS_PER_S,
                     true_range + sigma * noise, sigma * sigma,
                     np.asarray(beacon.position, dtype=float), cov)  # fmt: skip
