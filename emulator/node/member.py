"""A member: in its slot it reports its position and its send time.

Every frame, one datagram to the leader and the ground: HEARTBEAT (first
frame of each second), GLOBAL_POSITION_INT (for any GCS), RANGING_BEACON
(the send timestamp on the member's clock and the full-precision reported
position) and SIM_TRUTH (the true send instant and state, which only the
emulated radios may read).

A node like the leader: its devices (clock, GNSS receiver, inertial sensor,
baro: emulator.devices), its emulated radio (truth in, what it heard out:
emulator.node.member_radio) and its flight software (its own estimator,
emulator.node.member_software). The node alone holds truth: it reads the
devices with it and hands the flight software their measurements.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from emulator.devices.baro import Barometer
from emulator.devices.channel import RadioChannel
from emulator.devices.clock import ClockModel
from emulator.devices.config import ClockConfig
from emulator.devices.fault_plan import FalsePosition, MemberClock, Off
from emulator.devices.gnss import GnssReceiver, denied, gnss_jammers
from emulator.devices.inertial import InertialSensor
from emulator.devices.navigation import MemberNavigation
from emulator.fix.registry import check_member, member_estimator
from emulator.node.base import TdmaNode
from emulator.node.config import NodeConfig
from emulator.node.member_radio import MemberRadio
from emulator.node.member_software import MemberFlightSoftware, Reported
from emulator.node.vehicle import MSG_GPS_RAW_INT, gps_raw, status_messages
from emulator.truth.geodesy import GeodeticTrack, ecef2geodetic, ecef2nedv, sigma_hv
from emulator.truth.tracks import HermiteTrack
from emulator.truth.trajectory import FormationFlight
from protocol.dialect import Dialect
from protocol.events import (
    Beacon,
    Event,
    FixReport,
    GlobalPosition,
    Heartbeat,
    Other,
    Truth,
    as_vec3,
)
from protocol.ports import Address, Peers
from protocol.signing import Signing
from protocol.timebase import Instant
from protocol.units import PS_PER_S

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
        self._gnss = gnss
        self._navigation = gnss.errors
        # the member's truth at every send time of the run, in one vectorised call
        t_send = np.array([self._send_time_ps(f) for f in self.frames]) / PS_PER_S
        states = flight.states(t_send)
        self._truth_p = states.position[:, self.index]
        self._truth_v = states.velocity[:, self.index]
        mask = denied(gnss_jammers(sc.faults), states.sysids, t_send, states.position)
        #: whether a GNSS jammer takes its fix, frame by frame
        self._denied = mask[:, self.index]
        #: what GLOBAL_POSITION_INT reports of them, tabulated (no conversion a frame)
        self._geo = GeodeticTrack(self._truth_p)
        #: two-way ranging: when this member's clock read the leader's beacon, by frame
        self._leader_rx: dict[int, Instant] = {}
        self._leader = sc.leader.sysid
        #: two-way and both: the slot waits for the leader's beacon of its frame
        self._two_way = sc.ranging.mode.member_replies
        #: how long a slot waits for the leader's beacon of its frame (two-way), ps
        self._hold_ps = round(HOLD_FRACTION * config.fix_deadline_s * PS_PER_S)
        frame_s = self.tdma.frame_s
        self.radio = MemberRadio(
            sysid=sysid, seed=config.seed, clock=self.clock,
            track=lambda: HermiteTrack.uav(self.flight, self.index, *self.span_s),
            duration_s=flight.duration_s, radio=sc.radio,
            channel=RadioChannel(sc.faults, sc.radio, config.seed, frame_s),
            jammers=self.jammer_positions,
        )  # fmt: skip
        self.ins = InertialSensor.member(
            sc.sensors.inertial, self._own_position, seed=config.seed,
            sysid=sysid, frames=self.frames, frame_s=frame_s,
        )  # fmt: skip
        #: its own estimator ([navigation] cooperative, through the registry), started
        #: from the fix before its first frame
        first = self.frames.start
        estimator = member_estimator(
            sc.navigation.cooperative, sc.sensors.inertial,
            gnss.fix(max(first - 1, 0), self._truth_p[0]), max(config.k, 0.01),
        )  # fmt: skip
        self.fsw = MemberFlightSoftware(
            estimator, self.ins, frames=self.frames, frame_s=frame_s,
            gnss_sigma_m=gnss.sigma_m, baro_sigma_m=sc.sensors.baro.sigma_m,
        )  # fmt: skip
        self._baro = Barometer(sc.sensors.baro, config.seed, self.span_s, frame_s, sysid=sysid)
        #: the truth of its last step: (frame, position), for the inertial displacement
        self._last_truth: tuple[int, F64] | None = None

    def _own_position(self, t_s: F64) -> F64:
        """Its true positions (T, 3) at true times (T,) s: the radio's track, made when
        first needed."""
        return self.radio.track.position(t_s)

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

    def _streams(self) -> dict[int, int]:
        # cooperative: GPS_RAW_INT with every fix (called before __init__ ends: its config)
        cooperative = check_member(self.config.scenario.navigation.cooperative) is not None
        return {MSG_GPS_RAW_INT: 1} if cooperative else {}

    def _on_events(self, events: list[Event], now_s: float) -> None:
        """The leader's beacon with its truth sidecar: this member's radio reads it (two-way);
        cooperative: every other member's beacon, a range."""
        truths = {(e.sysid, e.frame): e for e in events if isinstance(e, Truth)}
        for e in events:
            if not isinstance(e, Beacon):
                continue
            tr = truths.get((e.sysid, e.frame))
            if tr is None:
                continue
            if e.sysid == self._leader:
                if e.frame in self.frames and e.frame >= self._next_frame:
                    self._leader_rx[e.frame] = self.radio.leader_beacon(tr)
            elif self.fsw.cooperative:
                heard = self.radio.hear(e, tr)
                if heard is not None:
                    self.fsw.hear(heard)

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
        gnss_denied = bool(self._denied[k])
        own = self._position(frame, t_s, p_true, gnss_denied)
        reported = own.position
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
        if own.fix is not None:
            events += self._fix_events(frame, t_ps, own.fix, ned)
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
                own.accuracy_m,
                rx.ps if rx is not None else 0,
                rx.frac if rx is not None else 0.0,
                gnss_denied,
                own.covariance_m2,
            ),
            Truth(sysid, frame, t_signal.ps, t_signal.frac, as_vec3(p_true), as_vec3(v_true), 0.0),
        ]
        data = self._encode(events)
        if garbage:
            data = garble(data)
        leader = self.peers.uav(self.config.scenario.leader.sysid)
        self._out += [(leader, data), (self.peers.ground, data)]
        if self.fsw.cooperative:  # every other member hears it too
            others = (m.sysid for m in self.config.scenario.members if m.sysid != sysid)
            self._out += [(self.peers.uav(s), data) for s in others]

    def _position(self, frame: int, t_s: float, p_true: F64, gnss_denied: bool) -> Reported:
        """What its beacon reports: its devices read at ``p_true`` (its GNSS fix unless
        denied, its inertial displacement since the last step, its baro), handed to its
        flight software."""
        gnss = None if gnss_denied else self._gnss.fix(frame, p_true)
        displacement = None
        if self.fsw.needs_motion(gnss_denied) and self._last_truth is not None:
            f0, p0 = self._last_truth
            start = self.frames.start
            drift = self.ins.drift_m(frame - start) - self.ins.drift_m(f0 - start)
            displacement = p_true - p0 + drift
        baro = math.nan
        if self.fsw.cooperative:
            _, _, h_true = ecef2geodetic(p_true)
            baro = self._baro.read(frame, t_s, h_true)
        self._last_truth = (frame, p_true)
        return self.fsw.step(frame, t_s, displacement, gnss, baro)

    def _fix_events(
        self, frame: int, t_ps: int, fix: tuple[F64, F64], ned: tuple[float, float, float]
    ) -> list[Event]:
        """Its cooperative fix: TELEMETRIC_FIX from its own sysid, and GPS_RAW_INT of it."""
        pos, cov = fix
        h, v = sigma_hv(cov, pos)  # as the leader's fix states them
        sigma_h, sigma_v = float(h), float(v)
        used = self.fsw.used
        nan = float("nan")
        report = FixReport(self.config.sysid, frame, t_ps, as_vec3(pos), nan, nan, nan, nan,
                           nan, nan, 0, used, used, sigma_h, sigma_v)  # fmt: skip
        out: list[Event] = [report]
        if self.rates.due(MSG_GPS_RAW_INT, frame):
            geo = ecef2geodetic(pos)
            gps = gps_raw(self._dialect, t_ps // 1_000_000, geo, ned, report.status,
                          max(used, 3), nan, nan, sigma_h, sigma_v)  # fmt: skip
            out.append(Other(self.config.sysid, gps))
        return out
