"""The leader: collects a frame's beacons, runs its radio and flight software, reports.

In its own slot it sends HEARTBEAT and GLOBAL_POSITION_INT (from its latest
fix) to the ground. Once a frame is complete (every member's beacon and
truth sidecar in) or its deadline has passed, the radio turns the pairs into
measurements, the flight software solves the fix, and the leader sends the
ground TELEMETRIC_FIX with its own SIM_TRUTH for the error.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
from numpy.typing import NDArray

from emulator.devices.baro import Barometer
from emulator.devices.channel import RadioChannel
from emulator.devices.clock import ClockModel
from emulator.devices.fault_plan import LeaderClockFault
from emulator.devices.gnss import denied, gnss_jammers
from emulator.devices.inertial import InertialSensor
from emulator.fix.filter.ekf import EkfConfig
from emulator.node.base import TdmaNode
from emulator.node.config import NodeConfig
from emulator.node.flight_software import FixOutput, FlightSoftware
from emulator.node.radio import LeaderRadio, PendingFrame, RangeMeasurement
from emulator.node.twr import ds_twr_range_m
from emulator.node.vehicle import MSG_GPS_RAW_INT, gps_raw, status_messages
from emulator.truth.geodesy import GeodeticTrack, ecef2geodetic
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
from protocol.ports import Peers
from protocol.signing import Signing
from protocol.status import FixStatus
from protocol.timebase import Instant
from protocol.units import PS_PER_S

__all__ = ["LeaderNode"]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]


class LeaderNode(TdmaNode):
    """The formation's leader: its radio and its flight software."""

    def __init__(
        self,
        config: NodeConfig,
        flight: FormationFlight,
        dialect: Dialect,
        peers: Peers,
        signing: Signing | None = None,
    ) -> None:
        if not config.is_leader:
            raise ValueError(f"sysid {config.sysid} is a member, not the scenario's leader")
        super().__init__(config, flight, dialect, peers, signing)
        sc = config.scenario
        clock_faults = tuple(f for f in sc.faults if isinstance(f, LeaderClockFault))
        self.clock = ClockModel(sc.leader_clock, config.seed, clock_faults, self.span_s)
        # its own truth, tabulated once for the run (the radio asks ~10 times a frame)
        self.track = HermiteTrack.leader(flight, *self.span_s)
        self.radio = LeaderRadio(
            self.track.position,
            self.clock,
            channel=RadioChannel(sc.faults, sc.radio, config.seed, self.tdma.frame_s),
            runtime=self.faults,
            jammers=self.jammer_positions,
            seed=config.seed,
        )
        self.baro = Barometer(sc.sensors.baro, config.seed, self.span_s, self.tdma.frame_s)
        ins = sc.sensors.inertial
        self.fsw = FlightSoftware(
            InertialSensor.leader(
                ins,
                self.track.position,
                self.clock,
                seed=config.seed,
                span_s=self.span_s,
                frame_s=self.tdma.frame_s,
                velocity=self.track.velocity,
            ),
            method=config.method,
            mode=sc.ranging.mode,
            options=sc.fix.options,
            align=config.align,
            bias_rate=config.bias_rate,
            baro=self._read_baro,
            baro_sigma_m=sc.sensors.baro.sigma_m,
            ekf=EkfConfig.for_sensors(sc.leader_clock, ins),
            integrity=sc.fix.integrity,
            false_alarm=sc.fix.false_alarm,
            plan=flight.planned_offsets,
        )
        self.members = len(sc.members)
        self._member_sysids = frozenset(m.sysid for m in sc.members)
        self.last_fix: FixOutput | None = None
        #: beacons that came after their frame was solved
        self.late = 0
        #: beacons that came before their slot allows (TdmaSchedule.early_ps)
        self.early = 0
        self.early_s = self.tdma.early_ps / PS_PER_S
        #: frames in which a member's slot was contested
        self.suspect_frames = 0
        self.fixes = 0
        self._pending: dict[int, PendingFrame] = {}
        #: two-way ranging ([ranging] mode): frames measured, waiting for the next one
        self.mode = sc.ranging.mode
        self.two_way = self.mode.leader_beacons
        #: (its measurements, how many of its slots were contested)
        self._measured: dict[int, tuple[list[RangeMeasurement], int]] = {}
        #: the first frame this leader transmits in (a restarted one joins later)
        self._first_beacon = self.frames.start
        self._to_solve = self.frames.start
        #: the last usable fix as GLOBAL_POSITION_INT reports it: (lat, lon, alt), NED velocity
        self._last_geo: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
        #: the leader's truth at each frame's end: the fixes' geodetic conversion, to first
        #: order from it (what GLOBAL_POSITION_INT and GPS_RAW_INT report)
        t_end = np.array([self.tdma.frame_end_ps(f) for f in self.frames]) / PS_PER_S
        self._geo = GeodeticTrack(self.track.position(t_end))
        #: the leader's own GNSS, by frame: denied by a GNSS jammer within reach (its fix
        #: does not use GNSS; a GCS sees the loss in SYS_STATUS)
        jammers = gnss_jammers(sc.faults)
        self._gnss_denied = np.zeros(len(self.frames), dtype=bool)
        if jammers:
            st = flight.states(np.minimum(t_end, flight.duration_s))
            self._gnss_denied = denied(jammers, st.sysids, t_end, st.position)[:, 0]

    # -- TdmaNode hooks -----------------------------------------------------------

    def next_timer(self) -> float | None:
        times = [t] if (t := super().next_timer()) is not None else []
        if self._to_solve < self.frames.stop:
            # two-way: a frame's ranges need the next frame's beacons too
            last = min(self._to_solve + self.two_way, self.frames.stop - 1)
            times.append(self._deadline_s(last))
            if self._complete(last):
                times.append(self._close_s(last))
        return min(times) if times else None

    def _complete(self, frame: int) -> bool:
        """Every member's beacon of ``frame`` (and, two-way, of the frames before) is in."""
        first = self._to_solve
        return all(
            f in self._measured or (f in self._pending and self._pending[f].complete(self.members))
            for f in range(first, frame + 1)
        )

    def _busy(self) -> bool:
        return super()._busy() or self._to_solve < self.frames.stop

    def _join(self, now_ps: int) -> None:
        """A leader (re)started into a running flight solves only frames still due.

        The frames whose deadline passed before it started are not its to
        report: the ground has their rows already, or counts them lost.
        """
        super()._join(now_ps)
        self._first_beacon = self._next_frame
        now_s = now_ps / PS_PER_S
        while self._to_solve < self.frames.stop and self._deadline_s(self._to_solve) < now_s:
            self._to_solve += 1

    def handle_timer(self, now_s: float) -> None:
        # the frames closed by now first: the slot sent at now_s reports their fix (a
        # leader just (re)started joins first: the frames already past are not its)
        if self._joined:
            self._solve_ready(now_s)
        super().handle_timer(now_s)

    def _on_timer(self, now_s: float) -> None:
        self._solve_ready(now_s)

    def _on_events(self, events: list[Event], now_s: float) -> None:
        for ev in events:
            self._collect(ev, now_s)
        # complete frames only (and only once closed): a frame expires in handle_timer,
        # which the shell calls once the queue is empty, so a busy leader loses nothing
        self._solve_ready(now_s, expire=False)

    def _streams(self) -> dict[int, int]:
        return {MSG_GPS_RAW_INT: 1}  # with every fix

    def _transmit(self, frame: int) -> None:
        sysid = self.config.sysid
        events: list[Event] = []
        if self._heartbeat_due(frame):  # once a second: what a GCS shows of the vehicle
            events.append(Heartbeat(sysid))
        if self._status_due(frame):
            t_true = self.clock.true_of(Instant(self._send_time_ps(frame))).seconds
            t = np.array([t_true, t_true - self.tdma.frame_s])
            p, v = self.track.position(t[:1])[0], self.track.velocity(t)
            boot = round(self._send_time_ps(frame) / PS_PER_S * 1000.0)
            gnss = not self._gnss_denied[frame - self.frames.start]
            extras = status_messages(
                self._dialect, boot, p, v[0], v[1], self.tdma.frame_s, gnss=gnss
            )
            events += self._due_status(frame, extras)
        if self._last_geo is not None:  # the last usable fix, converted once when made
            (lat, lon, alt), ned = self._last_geo
            boot_ms = round(self._send_time_ps(frame) / PS_PER_S * 1000.0)
            events.append(GlobalPosition(sysid, boot_ms, lat, lon, alt, ned))
        if events:
            self._send(self.peers.ground, events)
        if self.two_way:  # the leader's own beacon, and its truth for the members' radios
            # one frame ahead in wall time: its send time is the slot's (synthetic), and a
            # member reads it only once it has arrived in sim time, but over UDP a datagram
            # sent in the slot itself can come after the member's own slot (a lost range)
            if frame == self._first_beacon:
                self._send_beacon(frame)
            if frame + 1 < self.frames.stop:
                self._send_beacon(frame + 1)

    def _send_beacon(self, frame: int) -> None:
        sysid = self.config.sysid
        t_ps = self._send_time_ps(frame)
        t_true = self.clock.true_of(Instant(t_ps))
        t = np.array([t_true.seconds])
        p, v = self.track.position(t)[0], self.track.velocity(t)[0]
        beacon = Beacon(sysid, frame, 0, t_ps, (0.0, 0.0, 0.0), 0.0)
        truth = Truth(sysid, frame, t_true.ps, t_true.frac, as_vec3(p), as_vec3(v), 0.0)
        data = self._encode([beacon, truth])
        self._out += [(self.peers.uav(m.sysid), data) for m in self.config.scenario.members]

    # -- the frame's fix ----------------------------------------------------------

    def _deadline_s(self, frame: int) -> float:
        return self.tdma.frame_end_ps(frame) / PS_PER_S + self.config.fix_deadline_s

    def _close_s(self, frame: int) -> float:
        return self.tdma.close_ps(frame) / PS_PER_S

    def _read_baro(self, frame: int, epoch: Instant) -> float:
        """The baro's reading at the instant the leader's clock reads ``epoch`` (the sensor)."""
        t_true = self.clock.true_of(epoch).seconds
        _, _, h_true = ecef2geodetic(self.track.position(np.array([t_true]))[0])
        return self.baro.read(frame, t_true, h_true)

    def _collect(self, ev: Event, now_s: float) -> None:
        if not isinstance(ev, Beacon | Truth):
            return
        if ev.sysid not in self._member_sysids:
            self.rejected["not a member of the scenario"] += ev.sysid != self.config.sysid
            return
        if ev.frame < self._to_solve or ev.frame >= self.frames.stop:
            late = ev.frame < self._to_solve
            self.late += isinstance(ev, Beacon) and late
            self.rejected["late" if late else "frame outside the run"] += 1
            return
        if now_s < self.tdma.send_time_ps(ev.frame, ev.sysid) / PS_PER_S - self.early_s:
            self.early += isinstance(ev, Beacon)
            self.rejected["early"] += 1
            return
        why = self._pending.setdefault(ev.frame, PendingFrame()).add(ev)
        if why is not None:
            self.rejected[why] += 1

    def _ready(self, frame: int, now_s: float, expire: bool) -> bool:
        """Whether ``frame`` may be measured now: complete and closed, or expired."""
        if expire and now_s >= self._deadline_s(frame):
            return True
        pend = self._pending.get(frame)
        return pend is not None and pend.complete(self.members) and now_s >= self._close_s(frame)

    def _close(self, frame: int, now_s: float, expire: bool) -> bool:
        """Two-way: measure ``frame`` once it is complete or expired; whether it is measured."""
        if frame in self._measured:
            return True
        if not self._ready(frame, now_s, expire):
            return False
        pend = self._pending.pop(frame, PendingFrame())
        self._measured[frame] = (self.radio.receive(pend.measured()), len(pend.contested))
        return True

    def _solve_two_way(self, now_s: float, expire: bool) -> None:
        """Solve frames in order once they and the next frame are measured (DS-TWR)."""
        while self._to_solve < self.frames.stop:
            frame = self._to_solve
            last = frame + 1 == self.frames.stop
            if not self._close(frame, now_s, expire):
                return
            if not (last or self._close(frame + 1, now_s, expire)):
                return
            this, contested = self._measured.pop(frame)
            following = {m.sysid: m for m in self._measured.get(frame + 1, ([], 0))[0]}
            t1 = Instant(self._send_time_ps(frame))
            t5 = Instant(self._send_time_ps(frame + 1))
            ranges = [
                (m, ds_twr_range_m(t1, m, t5, following[m.sysid]))
                for m in this
                if m.sysid in following
            ]
            two_way = [(m, r) for m, r in ranges if r is not None]
            out = self.fsw.solve_two_way(frame, two_way, heard=len(this))
            out = self._heard_contested(out, contested)
            self.suspect_frames += bool(contested)
            self._report(out, suspect=bool(contested))
            self._to_solve += 1

    def _solve_ready(self, now_s: float, *, expire: bool = True) -> None:
        """Solve frames in order: complete and closed ones, and (``expire``) expired ones."""
        if self.two_way:
            self._solve_two_way(now_s, expire)
            return
        while self._to_solve < self.frames.stop:
            frame = self._to_solve
            if not self._ready(frame, now_s, expire):
                return
            pend = self._pending.pop(frame, PendingFrame())
            out = self.fsw.solve(frame, self.radio.receive(pend.measured()))
            out = self._heard_contested(out, len(pend.contested))
            self.suspect_frames += bool(pend.contested)
            self._report(out, suspect=bool(pend.contested))
            self._to_solve += 1

    @staticmethod
    def _heard_contested(out: FixOutput, contested: int) -> FixOutput:
        """A contested slot was heard (twice): it is left out of the fix, but it is not
        a lost slot (the summary counts SUSPECT frames apart)."""
        if not contested:
            return out
        return dataclasses.replace(out, members_heard=out.members_heard + contested)

    def _report(self, out: FixOutput, *, suspect: bool = False) -> None:
        sysid = self.config.sysid
        if out.fix is not None and not suspect:
            self.last_fix = out
        epoch = out.epoch if out.fix is not None else Instant(self.tdma.frame_end_ps(out.frame))
        true_t = self.clock.true_of(epoch)
        t = np.array([true_t.seconds])
        p_true, v_true = self.track.position(t)[0], self.track.velocity(t)[0]
        geo = None
        if out.fix is not None and np.all(np.isfinite(out.fix.position)):
            k = min(max(out.frame - self.frames.start, 0), len(self._geo) - 1)
            # the velocity with it: the inertial one, exact by default
            geo = self._geo.position(k, out.fix.position), self._geo.ned(k, v_true)
            if not suspect:
                self._last_geo = geo
        if out.fix is None:
            report = FixReport.unavailable(sysid, out.frame, epoch.ps, out.members_heard)
            flags = (int(FixStatus.SUSPECT) if suspect else 0) | (
                int(FixStatus.ESTIMATOR_ERROR) if out.error is not None else 0
            )
            if flags:
                report = dataclasses.replace(report, status=report.status | flags)
        else:
            fix, d = out.fix, out.fix.dop
            sigma_h, sigma_v = fix.sigma_hv_m()
            report = FixReport(
                sysid=sysid,
                frame=out.frame,
                t_epoch_ps=epoch.ps,
                position=as_vec3(fix.position),
                # two-way alone has no clock bias; both measures it
                bias_m=float(fix.bias) if self.mode.measures_bias else float("nan"),
                gdop=float(d.gdop),
                hdop=float(d.hdop),
                vdop=float(d.vdop),
                tdop=float(d.tdop),
                residual_m=float(fix.residual_rms_m),
                status=int(fix.status) | (int(FixStatus.SUSPECT) if suspect else 0),
                members_used=int(fix.members_used),
                members_heard=out.members_heard,
                sigma_h_m=float(sigma_h),
                sigma_v_m=float(sigma_v),
            )
            self.fixes += 1
        bias_m = self.clock.bias_m(true_t.seconds)
        truth = Truth(
            sysid, out.frame, true_t.ps, true_t.frac, as_vec3(p_true), as_vec3(v_true), bias_m
        )
        events: list[Event] = [report, truth]
        gps_due = self.rates.due(MSG_GPS_RAW_INT, out.frame)
        if gps_due and geo is not None:
            # GPS_RAW_INT: the telemetric fix for tools that want "GPS" (its quality included)
            gps = gps_raw(
                self._dialect, epoch.ps // 1_000_000, *geo, report.status, report.members_used,
                report.hdop, report.vdop, report.sigma_h_m, report.sigma_v_m,
            )  # fmt: skip
            events.append(Other(sysid, gps))
        self._send(self.peers.ground, events)
