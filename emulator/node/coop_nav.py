"""A member's cooperative navigation: its own filter from the ranges to the other members.

With ``[navigation] cooperative = "coop_ci"`` every member sends its beacon
to every UAV, and each member's emulated ranging radio turns the beacons it
hears into ranges: truth in (the sender's SIM_TRUTH and this member's own
track, light time solved for its motion), the double-sided two-way range
out, with the link budget's noise (emulator.devices.channel.link_range_sigma_m;
two-way ranging cancels every clock's offset, emulator.node.twr). The truth
is stripped there; the flight software, :class:`CooperativeNav`, gets the
range, the neighbour's broadcast position and its covariance, and steps the
member's :class:`~emulator.fix.coop_filter.MemberFilter` once a frame in
its slot with its inertial displacement, its GNSS fix (unless denied) and
its baro.

Which beacons a step uses: those of two frames before (frame f - 2 at the
slot of frame f). A lockstep grant spans one frame, so a beacon of the
frame before may or may not be in when the slot fires over UDP; two frames
back it always is, in memory and over UDP alike, and the run's digest is
the same. The range was measured when the neighbour sent; the filter stands
at this member's slot, so the neighbour's position is carried forward by
this member's own inertial displacement since then (exact to the sensor's
bias times 0.2 s, millimetres), which leaves the range a range between the
two at the neighbour's send time.

The channel (``[[faults]]`` jammer, loss, burst loss, range noise, meaconer)
acts on these links too, through the same :class:`~emulator.devices.channel.RadioChannel`
as the leader's, its SINR at this receiver; its random draws are the sender's
of that frame (devices/streams.py), so a beacon lost is lost to every
receiver at once, as a broadcast that failed at its source. A delay of the
signal moves a two-way range by half of it (one message of the exchange
late). Left out: the leader as an anchor (its beacon carries no position).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emulator.devices.baro import Barometer
from emulator.devices.channel import RadioChannel, link_range_sigma_m
from emulator.devices.config import RadioConfig
from emulator.devices.gnss import Navigator
from emulator.devices.streams import member_range_rng
from emulator.fix.coop_filter import MemberFilter
from emulator.fix.network import MotionModel
from emulator.truth.geodesy import ecef2geodetic
from emulator.truth.portable import norm
from emulator.truth.tracks import HermiteTrack
from protocol.events import Beacon, Truth
from protocol.units import C_MPS, PS_PER_S

__all__ = ["BEACON_AGE_FRAMES", "CooperativeNav", "Heard"]

F64 = NDArray[np.float64]

#: a step in frame f uses the beacons of frame f - BEACON_AGE_FRAMES (module text)
BEACON_AGE_FRAMES = 2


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


class CooperativeNav:
    """One member's radio (truth in, ranges out) and its cooperative flight software."""

    def __init__(
        self,
        *,
        sysid: int,
        seed: int,
        navigator: Navigator,
        track: HermiteTrack,
        motion: MotionModel,
        baro: Barometer,
        radio: RadioConfig,
        frame_s: float,
        start: F64,
        start_sigma_m: float,
        channel: RadioChannel | None = None,
        jammers: Callable[[float], dict[int, F64]] | None = None,
    ) -> None:
        self.sysid = sysid
        self.channel = channel if channel is not None and not channel.idle else None
        self.jammers = jammers
        self.seed = seed
        self.navigator = navigator
        self.track = track
        self.baro = baro
        self.radio = radio
        self.frame_s = frame_s
        self.filter = MemberFilter(motion, start, start_sigma_m)
        #: heard beacons by frame, then sender
        self._heard: dict[int, dict[int, Heard]] = {}
        self._last: tuple[int, float, F64] | None = None  # (frame, t_s, true position)
        #: ranges used by the last step; beacons the channel lost
        self.used = 0
        self.lost = 0

    # -- the radio ------------------------------------------------------------------

    def hear(self, beacon: Beacon, truth: Truth) -> None:
        """A neighbour's beacon and its truth sidecar: the range, measured (truth stops here)."""
        if beacon.sysid == self.sysid or truth.frame != beacon.frame:
            return
        t_tx = (truth.t_ps + truth.t_frac_ps) / PS_PER_S
        p_tx = np.asarray(truth.position)
        tau = 0.0
        for _ in range(2):  # light time, this member moving while the signal flies
            p_rx = self.track.position(np.array([t_tx + tau]))[0]
            tau = float(norm(p_rx - p_tx)) / C_MPS
        true_range = float(norm(p_rx - p_tx))
        if self.channel is not None:  # the channel's faults on this link
            jam = self.jammers(t_tx) if self.jammers is not None else {}
            eff = self.channel.effect(beacon.frame, t_tx, beacon.sysid, p_tx, p_rx, jam)
            if eff.lost:
                self.lost += 1
                return
            true_range += 0.5 * C_MPS * eff.delay_s
        sigma = float(link_range_sigma_m(true_range, self.radio))
        noise = float(
            member_range_rng(self.seed, beacon.frame, self.sysid, beacon.sysid).standard_normal()
        )
        c = beacon.covariance_m2
        if c is None:
            cov = np.eye(3) * float(beacon.accuracy_m) ** 2
        else:
            cov = np.array([[c[0], c[1], c[2]], [c[1], c[3], c[4]], [c[2], c[4], c[5]]])
        heard = Heard(beacon.sysid, beacon.frame, beacon.t_tx_ps / PS_PER_S,
                      true_range + sigma * noise, sigma * sigma,
                      np.asarray(beacon.position, dtype=float), cov)  # fmt: skip
        self._heard.setdefault(beacon.frame, {})[beacon.sysid] = heard

    # -- the flight software --------------------------------------------------------

    def step(self, frame: int, t_s: float, p_true: F64, gnss: F64 | None) -> tuple[F64, F64]:
        """The filter at this member's slot of ``frame`` (sim time ``t_s``, truly at
        ``p_true``: for its sensors), with its GNSS fix ``gnss`` (None: denied)."""
        if self._last is None:
            dt, disp = 0.0, np.zeros(3)
        else:
            f0, _, p0 = self._last
            dt = (frame - f0) * self.frame_s
            drift = self.navigator.drift_m(frame) - self.navigator.drift_m(f0)
            disp = p_true - p0 + drift
        _, _, h_true = ecef2geodetic(p_true)
        baro = self.baro.read(frame, t_s, h_true)
        ranges = []
        for h in self._heard.pop(frame - BEACON_AGE_FRAMES, {}).values():
            # the neighbour's position carried to now by this member's own displacement
            moved = self._displacement(frame, h.t_tx_s, t_s)
            ranges.append((h.range_m, h.range_var_m2, h.position + moved, h.covariance))
        for old in [f for f in self._heard if f < frame - BEACON_AGE_FRAMES]:
            del self._heard[old]
        k = self.navigator.receiver.sigma_m
        pos, cov = self.filter.step(dt, disp, gnss, k, baro, self.baro.config.sigma_m, ranges)
        self._last = (frame, t_s, p_true)
        self.used = len(ranges)
        return pos, cov

    def _displacement(self, frame: int, t0_s: float, t1_s: float) -> F64:
        """This member's inertial displacement from ``t0_s`` to ``t1_s``: the true one plus
        its velocity bias over the interval."""
        p = self.track.position(np.array([t0_s, t1_s]))
        k = min(max(frame - self.navigator.frames.start, 0), len(self.navigator.bias_mps) - 1)
        return np.asarray(p[1] - p[0] + (t1_s - t0_s) * self.navigator.bias_mps[k])
