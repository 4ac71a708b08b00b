"""A member: in its slot it reports its position and its send time.

Every frame, one datagram to the leader and the ground: HEARTBEAT (first
frame of each second), GLOBAL_POSITION_INT (for any GCS), RANGING_BEACON
(the send timestamp on the member's clock and the full-precision reported
position) and SIM_TRUTH (the true send instant and state, which only the
leader's emulated radio may read).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from emulator.devices.clock import ClockModel
from emulator.devices.config import ClockConfig
from emulator.devices.fault_plan import FalsePosition, MemberClock, Off
from emulator.devices.gnss import GnssReceiver, Navigator, denied, gnss_jammers
from emulator.devices.navigation import MemberNavigation
from emulator.node.base import TdmaNode
from emulator.node.config import NodeConfig
from emulator.node.vehicle import status_messages
from emulator.truth.geodesy import GeodeticTrack, ecef2geodetic, ecef2nedv
from emulator.truth.portable import norm
from emulator.truth.tracks import HermiteTrack
from emulator.truth.trajectory import FormationFlight
from protocol.dialect import Dialect
from protocol.events import Beacon, Event, GlobalPosition, Heartbeat, Truth, as_vec3
from protocol.ports import Address, Peers
from protocol.signing import Signing
from protocol.timebase import Instant
from protocol.units import C_MPS, PS_PER_S

__all__ = ["MemberNode", "garble"]

F64 = NDArray[np.float64]


#: A two-way slot waits for the leader's beacon at most this fraction of the fix deadline.
HOLD_FRACTION = 0.5

#: FAILURE_TYPE_GARBAGE flips every seventh byte from the fourth (no CRC survives).
_GARBLE_EVERY, _GARBLE_FROM, _GARBLE_MASK = 7, 3, 0x5A


def garble(data: bytes) -> bytes:
    """FAILURE_TYPE_GARBAGE: the datagram with every seventh byte flipped."""
    return bytes(
        b ^ _GARBLE_MASK if i % _GARBLE_EVERY == _GARBLE_FROM else b for i, b in enumerate(data)
    )


class MemberNode(TdmaNode):
    """One member of the formation."""

    def __init__(
        self,
        config: NodeConfig,
        flight: FormationFlight,
        dialect: Dialect,
        peers: Peers,
        signing: Signing | None = None,
    ) -> None:
        if config.is_leader:
            raise ValueError(f"sysid {config.sysid} is the scenario's leader, not a member")
        super().__init__(config, flight, dialect, peers, signing)
        sc, sysid = config.scenario, config.sysid
        own = tuple(f for f in sc.faults if isinstance(f, MemberClock) and f.touches(sysid))
        self._false_position = tuple(
            f for f in sc.faults if isinstance(f, FalsePosition) and f.touches(sysid)
        )
        self.clock = ClockModel(ClockConfig(), config.seed, own, self.span_s)
        self._off = [f for f in sc.faults if isinstance(f, Off) and f.touches(sysid)]
        gnss = GnssReceiver(config.k, config.model, config.seed, sysid)
        self._navigation = gnss.errors
        # the member's truth at every send time of the run, in one vectorised call
        t_send = np.array([self._send_time_ps(f) for f in self.frames]) / PS_PER_S
        states = flight.states(t_send)
        self._truth_p = states.position[:, self.index]
        self._truth_v = states.velocity[:, self.index]
        jammers = gnss_jammers(sc.faults)
        mask = (
            denied(jammers, states.sysids, t_send, states.position)[:, self.index]
            if jammers
            else np.zeros(len(self.frames), dtype=bool)
        )
        #: its GNSS, or its dead reckoning while a GNSS jammer denies it
        self._navigator = Navigator(
            gnss, sc.sensors.inertial, frames=self.frames, denied_mask=mask,
            frame_s=self.tdma.frame_s, seed=config.seed, sysid=sysid,
        )  # fmt: skip
        #: what GLOBAL_POSITION_INT reports of them, tabulated (no conversion a frame)
        self._geo = GeodeticTrack(self._truth_p)
        #: two-way ranging: when this member's clock read the leader's beacon, by frame
        self._leader_rx: dict[int, Instant] = {}
        #: this member's truth for the leader's beacons, made at the first one
        self._track: HermiteTrack | None = None
        self._leader = sc.leader.sysid
        #: two-way and both: the slot waits for the leader's beacon of its frame
        self._two_way = sc.ranging.mode.member_replies
        #: how long a slot waits for the leader's beacon of its frame (two-way), ps
        self._hold_ps = round(HOLD_FRACTION * config.fix_deadline_s * PS_PER_S)

    def _hold_until_ps(self, frame: int, due_ps: int) -> int:
        if not self._two_way or frame in self._leader_rx:
            return due_ps
        return due_ps + self._hold_ps

    def receive_datagram(self, data: bytes, addr: Address, now_s: float) -> None:
        super().receive_datagram(data, addr, now_s)
        if self._two_way and self._joined:
            self.handle_timer(now_s)  # a held slot goes as soon as the leader's beacon is in

    @property
    def navigation(self) -> MemberNavigation:
        return self._navigation

    def _true_send(self, frame: int, t_ps: int) -> tuple[Instant, F64, F64]:
        """When the member's clock reads the slot time, truly, and its state then."""
        if self.clock.ideal:
            k = frame - self.frames.start
            return Instant(t_ps), self._truth_p[k], self._truth_v[k]
        t_true = self.clock.true_of(Instant(t_ps))
        st = self.flight.states([min(max(t_true.seconds, 0.0), self.flight.duration_s)])
        return t_true, st.position[0, self.index], st.velocity[0, self.index]

    def _on_events(self, events: list[Event], now_s: float) -> None:
        """The leader's beacon with its truth sidecar: this member's radio reads it (two-way)."""
        beacon = next(
            (e for e in events if isinstance(e, Beacon) and e.sysid == self._leader), None
        )
        truth = next((e for e in events if isinstance(e, Truth) and e.sysid == self._leader), None)
        if beacon is None or truth is None or truth.frame != beacon.frame:
            return
        if beacon.frame not in self.frames or beacon.frame < self._next_frame:
            return
        t_tx = Instant(truth.t_ps, truth.t_frac_ps)
        p_tx = np.asarray(truth.position)
        if self._track is None:  # tabulated once: the flight's own states cost a millisecond
            self._track = HermiteTrack.uav(self.flight, self.index, *self.span_s)
        tau = 0.0
        for _ in range(2):  # light time, the member moving while the signal flies
            t = min(max(t_tx.plus(tau).seconds, 0.0), self.flight.duration_s)
            p_rx = self._track.position(np.array([t]))[0]
            tau = float(norm(p_rx - p_tx)) / C_MPS
        self._leader_rx[beacon.frame] = self.clock.read(t_tx.plus(tau))

    def _transmit(self, frame: int) -> None:
        sysid = self.config.sysid
        t_ps = self._send_time_ps(frame)
        t_s = t_ps / PS_PER_S
        if any(f.active(t_s) for f in self._off):
            return  # silent: the fault "off", as if killed
        lost, garbage, delay_s = self.faults.effect(frame, sysid, self.config.seed)
        t_true, p_true, v_true = self._true_send(frame, t_ps)
        t_signal = t_true.plus(delay_s)  # DELAYED and SIM_JAM_NOISE act on the signal
        k = frame - self.frames.start
        gnss_denied = bool(self._navigator.denied_mask[k])
        accuracy, covariance = self.config.k, None
        if gnss_denied:  # its own navigation solution, and how far to trust it
            nav = self._navigator.report(frame, p_true)
            reported, accuracy = nav.position, nav.sigma_m
            var = accuracy * accuracy
            covariance = (var, 0.0, 0.0, var, 0.0, var)
        else:
            reported = p_true + self._navigation.error(frame)
        for f in self._false_position:  # a false position, offset and ramp
            reported = reported + f.position_offset_m(t_s)
        if self.clock.ideal:  # the tabulated truth: its geodetic table, moved by the error
            lat, lon, alt = self._geo.position(k, reported)
            ned = self._geo.ned(k, v_true)
        else:
            lat, lon, alt = ecef2geodetic(reported)
            ned = ecef2nedv(v_true, lat, lon)
        boot_ms = round(t_s * 1000.0)
        # the telemetry link: HEARTBEAT and position, for the ground and any GCS
        events: list[Event] = []
        if self._heartbeat_due(frame):  # once a second: what a GCS shows of the vehicle
            events.append(Heartbeat(sysid))
        if self._status_due(frame):
            v_before = self._truth_v[k - 1] if k > 0 else v_true
            extras = status_messages(
                self._dialect, boot_ms, p_true, v_true, v_before, self.tdma.frame_s,
                gnss=not gnss_denied,
            )  # fmt: skip
            events += self._due_status(frame, extras)
        events.append(GlobalPosition(sysid, boot_ms, lat, lon, alt, ned))
        rx = self._leader_rx.pop(frame, None)
        if lost:
            # a runtime link fault silences the ranging link only: the vehicle stays
            # visible (a GCS would declare it lost and refuse to command it) and
            # answers commands, so the fault can be cleared over MAVLink
            self._send(self.peers.ground, events)
            return
        events += [
            Beacon(
                sysid,
                frame,
                self.tdma.slot_of(sysid),
                t_ps,
                as_vec3(reported),
                accuracy,
                rx.ps if rx is not None else 0,
                rx.frac if rx is not None else 0.0,
                gnss_denied,
                covariance,
            ),
            Truth(sysid, frame, t_signal.ps, t_signal.frac, as_vec3(p_true), as_vec3(v_true), 0.0),
        ]
        data = self._encode(events)
        if garbage:
            data = garble(data)
        leader = self.peers.uav(self.config.scenario.leader.sysid)
        self._out += [(leader, data), (self.peers.ground, data)]
