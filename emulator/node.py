"""The UAV node, sans-I/O: a state machine fed with datagrams and timer calls.

After aioquic: ``receive_datagram(data, now_s)``, ``handle_timer(now_s)``,
``next_timer()``, ``datagrams_to_send()``; time is passed in (sim seconds)
and the node never touches a socket or a clock. Destinations are names
("uav1".."uavN", "ground"); the shell maps them to addresses.

A member sends, in its slot of every frame, one datagram to the leader and
the ground: HEARTBEAT (first frame of each second), GLOBAL_POSITION_INT,
RANGING_BEACON and SIM_TRUTH. The leader collects a frame's beacons, runs
its radio and flight software once the frame is complete (or at its
deadline), and sends the ground TELEMETRIC_FIX with its SIM_TRUTH; in its own
slot it sends HEARTBEAT and GLOBAL_POSITION_INT from its latest fix.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import pymap3d
from numpy.typing import NDArray

from emulator.clock import ClockModel
from emulator.commands import CommandHandler, RuntimeLink
from emulator.fix import FixStatus, Method
from emulator.leader import (
    FixOutput,
    FlightSoftware,
    InertialSensor,
    LeaderRadio,
)
from emulator.link import LinkModel
from emulator.scenario import ClockConfig, Scenario
from emulator.trajectory import FormationFlight, HermiteTrack
from protocol.codec import (
    Beacon,
    Decoder,
    Event,
    FixReport,
    GlobalPosition,
    Heartbeat,
    Link,
    Other,
    Truth,
)
from protocol.tdma import TdmaSchedule
from protocol.timebase import PS_PER_S, Instant

__all__ = ["NodeConfig", "UavNode", "schedule_of"]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]


def schedule_of(scenario: Scenario) -> TdmaSchedule:
    t = scenario.tdma
    return TdmaSchedule.from_ms(t.frame_ms, t.slot_ms, t.guard_ms, scenario.sysids)


@dataclass(frozen=True)
class NodeConfig:
    """One UAV process's run: the scenario plus what the command line sets."""

    scenario: Scenario
    sysid: int
    start_s: float = 0.0
    duration_s: float | None = None  # default: to the end of the flight
    seed: int = 0
    k: float = 0.0
    model: str = "fixed"
    method: Method = "closed_form"
    align: bool = True
    bias_rate: bool = True
    fix_deadline_s: float = 0.5

    def __post_init__(self) -> None:
        if not (np.isfinite(self.k) and self.k >= 0.0):
            raise ValueError(f"k must be a finite number >= 0, got {self.k}")
        if self.model not in ("fixed", "white"):
            raise ValueError(f"model must be 'fixed' or 'white', got {self.model!r}")
        if self.duration_s is not None and not self.duration_s > 0.0:
            raise ValueError(f"duration must be positive, got {self.duration_s} s")

    def frames(self, flight: FormationFlight) -> range:
        """The frames this run flies: whole frames inside [start, start + duration]."""
        tdma = schedule_of(self.scenario)
        end = flight.duration_s if self.duration_s is None else self.start_s + self.duration_s
        end = min(end, flight.duration_s)
        first = int(np.ceil(self.start_s / tdma.frame_s - 1e-9))
        last = tdma.frames_in(end)
        if last <= first:
            raise ValueError(
                f"no whole TDMA frame between {self.start_s} s and {end} s of the flight"
            )
        return range(first, last)


def _ned(lat_deg: float, lon_deg: float, v: F64) -> tuple[float, float, float]:
    e, n, u = pymap3d.ecef2enuv(v[0], v[1], v[2], lat_deg, lon_deg)
    return float(n), float(e), float(-u)


@dataclass
class _Pending:
    pairs: dict[int, tuple[Beacon | None, Truth | None]] = field(default_factory=dict)

    def complete(self, members: int) -> bool:
        return sum(1 for b, t in self.pairs.values() if b and t) >= members


class UavNode:
    """A member or the leader, by its sysid (the scenario's leader is the leader)."""

    def __init__(self, config: NodeConfig, flight: FormationFlight | None = None) -> None:
        self.config = config
        sc = config.scenario
        if config.sysid not in sc.sysids:
            raise ValueError(f"sysid {config.sysid} is not in the scenario (sysids {sc.sysids})")
        self.flight = flight if flight is not None else FormationFlight(sc)
        self.tdma = schedule_of(sc)
        self.is_leader = config.sysid == sc.leader.sysid
        self.index = sc.sysids.index(config.sysid)
        self.frames = config.frames(self.flight)
        self.link = Link(config.sysid)
        self.decoder = Decoder()
        self._out: list[tuple[str, bytes]] = []
        self._next_frame = self.frames.start  # next frame to transmit in
        self.done = False
        self.leader_name = f"uav{sc.leader.sysid}"
        self._commands: CommandHandler | None = None
        self._joined = False
        self.skipped = 0  # frames that had passed when the process started
        span = (
            self.frames.start * self.tdma.frame_s - 1.0,
            self.frames.stop * self.tdma.frame_s + 1.0,
        )
        self.runtime = RuntimeLink()
        self.nav_k = [config.k]
        if self.is_leader:
            leader_faults = tuple(
                f for f in sc.faults if f.kind in ("clock_step", "clock_ppm", "clock_ramp")
            )
            self.clock = ClockModel(sc.leader_clock, config.seed, leader_faults, span)
            # its own truth, tabulated once for the run (the radio asks ~10 times a frame)
            self.track = HermiteTrack.leader(self.flight, *span)
            channel = LinkModel(sc.faults, sc.radio, config.seed, self.tdma.frame_s)
            self.radio = LeaderRadio(
                self.track.position,
                self.clock,
                channel=channel,
                runtime=self.runtime,
                jammers=self._jammers,
                seed=config.seed,
            )
            self.ins = InertialSensor(self.track.position, self.clock)
            self.fsw = FlightSoftware(
                self.ins, method=config.method, align=config.align, bias_rate=config.bias_rate
            )
            self._pending: dict[int, _Pending] = {}
            self._to_solve = self.frames.start
            self.last_fix: FixOutput | None = None
            self._last_velocity = np.zeros(3)
            self.late = 0
            self.fixes = 0
        else:
            own = tuple(
                f for f in sc.faults if f.kind == "member_clock" and f.touches(config.sysid)
            )
            self.clock = ClockModel(ClockConfig(), config.seed, own, span)
            self._off = [f for f in sc.faults if f.kind == "off" and f.touches(config.sysid)]
            self._nav_unit = np.random.default_rng([config.seed, config.sysid]).standard_normal(3)
            # the member's truth at every send time of the run, in one vectorised call
            t_send = (
                np.array([self.tdma.send_time_ps(f, config.sysid) for f in self.frames]) / PS_PER_S
            )
            states = self.flight.states(t_send)
            self._truth_p = states.position[:, self.index]
            self._truth_v = states.velocity[:, self.index]

    @property
    def commands(self) -> CommandHandler:
        if self._commands is None:
            nav = None if self.is_leader else self.nav_k
            self._commands = CommandHandler(self.config.sysid, self.runtime, self.clock, nav)
        return self._commands

    # -- the sans-I/O interface -------------------------------------------------

    def datagrams_to_send(self) -> list[tuple[str, bytes]]:
        out, self._out = self._out, []
        return out

    def next_timer(self) -> float | None:
        """Sim time (s) of the next timer, or None when nothing is left."""
        times = []
        if self._next_frame < self.frames.stop:
            times.append(self.tdma.send_time_ps(self._next_frame, self.config.sysid) / PS_PER_S)
        if self.is_leader and self._to_solve < self.frames.stop:
            times.append(self._deadline_s(self._to_solve))
        return min(times) if times else None

    def handle_timer(self, now_s: float) -> None:
        now_ps = round(now_s * PS_PER_S)
        if not self._joined:
            # a process (re)started into a running flight skips the slots whose
            # beacons would come too late for the leader anyway (its fix deadline);
            # a start that is merely slow still sends them
            self._joined = True
            too_old = now_ps - round(self.config.fix_deadline_s * PS_PER_S)
            while (
                self._next_frame < self.frames.stop
                and self.tdma.send_time_ps(self._next_frame, self.config.sysid) < too_old
            ):
                self._next_frame += 1
                self.skipped += 1
        while (
            self._next_frame < self.frames.stop
            and self.tdma.send_time_ps(self._next_frame, self.config.sysid) <= now_ps
        ):
            self._transmit(self._next_frame)
            self._next_frame += 1
        if self.is_leader:
            self._solve_ready(now_s)
        self._check_done()

    def receive_datagram(self, data: bytes, now_s: float) -> None:
        events = self.decoder.decode(data)
        replies = []
        for ev in events:
            if isinstance(ev, Other):
                replies += self.commands.handle(ev.msg, now_s)
        if replies:
            # to whoever sent the command: the ground (from a GCS) or a client
            self._out.append(
                ("sender", self.link.encode([Other(self.config.sysid, r) for r in replies]))
            )
        if self.is_leader:
            for ev in events:
                self._leader_event(ev)
            # only complete frames here: a frame expires in handle_timer, which the
            # shell calls once the queue is empty, so a busy leader loses nothing
            self._solve_ready(None)
        self._check_done()

    # -- members and leader -----------------------------------------------------

    def _deadline_s(self, frame: int) -> float:
        return self.tdma.frame_end_ps(frame) / PS_PER_S + self.config.fix_deadline_s

    def _check_done(self) -> None:
        sending = self._next_frame < self.frames.stop
        solving = self.is_leader and self._to_solve < self.frames.stop
        self.done = not sending and not solving

    def _navigation_error(self, frame: int) -> F64:
        k = self.nav_k[0]
        if self.config.model == "white":
            rng = np.random.default_rng([self.config.seed, self.config.sysid, frame])
            return k * rng.standard_normal(3)
        return np.asarray(k * self._nav_unit)

    def _jammers(self, t_s: float) -> dict[int, F64]:
        """True positions of the jammers active at sim time ``t_s``."""
        out: dict[int, F64] = {}
        for i, f in enumerate(self.config.scenario.faults):
            if f.kind != "jammer" or not f.active(t_s):
                continue
            if f.position_ecef_km is not None:
                out[i] = np.asarray(f.position_ecef_km) * 1e3
            else:
                k = self.config.scenario.sysids.index(int(f.carrier_sysid or 0))
                out[i] = self.flight.states([min(t_s, self.flight.duration_s)]).position[0, k]
        return out

    def _transmit(self, frame: int) -> None:
        t_ps = self.tdma.send_time_ps(frame, self.config.sysid)
        t_s = t_ps / PS_PER_S
        events: list[Event] = []
        if frame % round(1.0 / self.tdma.frame_s) == 0:
            events.append(Heartbeat(self.config.sysid))
        boot_ms = round(t_s * 1000.0)
        if self.is_leader:
            fix = self.last_fix
            if fix is not None and fix.fix is not None:
                p = fix.fix.position
                lat, lon, alt = pymap3d.ecef2geodetic(p[0], p[1], p[2])
                v = self._last_velocity
                gpi = GlobalPosition(
                    self.config.sysid,
                    boot_ms,
                    float(lat),
                    float(lon),
                    float(alt),
                    _ned(lat, lon, v),
                )
                events.append(gpi)
            if events:
                self._out.append(("ground", self.link.encode(events)))
            return
        if any(f.active(t_s) for f in self._off):
            return  # silent: the fault "off", as if killed
        lost, garbage, delay = self.runtime.effect(frame, self.config.sysid, self.config.seed)
        if lost:
            return
        # it sends when its own clock reads the slot time: when is that, truly?
        if self.clock.ideal:
            t_true = Instant(t_ps)
            p_true = self._truth_p[frame - self.frames.start]
            v_true = self._truth_v[frame - self.frames.start]
        else:
            t_true = self.clock.true_of(Instant(t_ps))
            st = self.flight.states([min(max(t_true.seconds, 0.0), self.flight.duration_s)])
            p_true, v_true = st.position[0, self.index], st.velocity[0, self.index]
        t_signal = t_true.plus(delay)  # DELAYED and SIM_JAM_NOISE act on the signal
        reported = p_true + self._navigation_error(frame)
        lat, lon, alt = pymap3d.ecef2geodetic(reported[0], reported[1], reported[2])
        events.append(
            GlobalPosition(
                self.config.sysid,
                boot_ms,
                float(lat),
                float(lon),
                float(alt),
                _ned(lat, lon, v_true),
            )
        )
        events.append(
            Beacon(
                self.config.sysid,
                frame,
                self.tdma.slot_of(self.config.sysid),
                t_ps,
                (float(reported[0]), float(reported[1]), float(reported[2])),
                float(self.config.k),
            )
        )
        events.append(
            Truth(
                self.config.sysid,
                frame,
                t_signal.ps,
                t_signal.frac,
                (float(p_true[0]), float(p_true[1]), float(p_true[2])),
                (float(v_true[0]), float(v_true[1]), float(v_true[2])),
                0.0,
            )
        )
        data = self.link.encode(events)
        if garbage:  # FAILURE_TYPE_GARBAGE: every frame's payload corrupted
            data = bytes(b ^ 0x5A if i % 7 == 3 else b for i, b in enumerate(data))
        self._out.append((self.leader_name, data))
        self._out.append(("ground", data))

    def _leader_event(self, ev: Event) -> None:
        if not isinstance(ev, Beacon | Truth) or ev.sysid == self.config.sysid:
            return
        if ev.frame < self._to_solve or ev.frame >= self.frames.stop:
            self.late += isinstance(ev, Beacon) and ev.frame < self._to_solve
            return
        pend = self._pending.setdefault(ev.frame, _Pending())
        beacon, truth = pend.pairs.get(ev.sysid, (None, None))
        if isinstance(ev, Beacon):
            beacon = ev
        else:
            truth = ev
        pend.pairs[ev.sysid] = (beacon, truth)

    def _solve_ready(self, now_s: float | None) -> None:
        """Solve frames in order: complete ones, and (given now_s) expired ones."""
        members = len(self.config.scenario.members)
        while self._to_solve < self.frames.stop:
            frame = self._to_solve
            pend = self._pending.get(frame, _Pending())
            expired = now_s is not None and now_s >= self._deadline_s(frame)
            if not (pend.complete(members) or expired):
                return
            self._pending.pop(frame, None)
            pairs = [(b, t) for b, t in pend.pairs.values() if b is not None and t is not None]
            pairs.sort(key=lambda bt: bt[0].sysid)
            out = self.fsw.solve(frame, self.radio.receive(pairs))
            self._report(out)
            self._to_solve += 1

    def _report(self, out: FixOutput) -> None:
        self.last_fix = out if out.fix is not None else self.last_fix
        epoch = out.epoch if out.fix is not None else Instant(self.tdma.frame_end_ps(out.frame))
        true_t = self.clock.true_of(epoch)
        t = np.array([true_t.seconds])
        p_true, v_true = self.track.position(t), self.track.velocity(t)
        self._last_velocity = v_true[0]  # the inertial velocity, exact by default
        if out.fix is not None:
            fix = out.fix
            d = fix.dop
            pos = (float(fix.position[0]), float(fix.position[1]), float(fix.position[2]))
            report = FixReport(
                self.config.sysid,
                out.frame,
                epoch.ps,
                pos,
                float(fix.bias),
                float(d.gdop),
                float(d.hdop),
                float(d.vdop),
                float(d.tdop),
                float(fix.residual_rms_m),
                int(fix.status),
                len(fix.anchors),
                out.members_heard,
            )
            self.fixes += 1
        else:
            nan = float("nan")
            report = FixReport(
                self.config.sysid,
                out.frame,
                epoch.ps,
                (nan, nan, nan),
                nan,
                nan,
                nan,
                nan,
                nan,
                nan,
                int(FixStatus.UNAVAILABLE),
                0,
                out.members_heard,
            )
        truth = Truth(
            self.config.sysid,
            out.frame,
            true_t.ps,
            true_t.frac,
            (float(p_true[0, 0]), float(p_true[0, 1]), float(p_true[0, 2])),
            (float(v_true[0, 0]), float(v_true[0, 1]), float(v_true[0, 2])),
            self.clock.bias_m(true_t.seconds),
        )
        self._out.append(("ground", self.link.encode([report, truth])))
