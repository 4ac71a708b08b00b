"""The ground node, sans-I/O: what its shell feeds datagrams and timers.

It joins fixes with truth (:class:`~ground.core.monitor.GroundMonitor`),
forwards the UAVs' MAVLink to the GCS and to every client that spoke to it,
and routes what a GCS or client sends to the UAV named by ``target_system``
(0: all). Answers come back from the UAV to the ground and go out like any
UAV traffic. The GCS stream goes once a frame (at the end of the frame it came in),
its frames packed into a few datagrams: a GCS sees the formation a frame late at
most, and a run sends a datagram a frame to each output, not one per UAV datagram;
a command's answer goes at once.
It carries what a GCS shows (HEARTBEAT,
GLOBAL_POSITION_INT, TELEMETRIC_FIX, command and parameter answers), not
the ranging link's own RANGING_BEACON (its times and positions would let a
listener forge beacons live) nor the simulation-only SIM_TRUTH, unless
``forward_ranging`` asks for them (a third-party recording to replay). Only the
leader's fixes and truth for frames of this run are joined; anything else
is counted in ``rejected``. It ends at the run's end
in sim time, or when every expected frame has its row. No I/O: rows wait in
:meth:`GroundNode.take_rows` for the shell's store.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import Counter, OrderedDict
from dataclasses import dataclass
from typing import Any

from ground.core.monitor import FixRow, GroundMonitor, MemberRow, member_rows
from ground.core.runtime_faults import RuntimeFaultLog
from protocol.codec import Decoder
from protocol.dialect import Dialect
from protocol.events import Beacon, Event, FixReport, Heartbeat, Other, Truth
from protocol.ports import Address, Peers
from protocol.signing import Signing
from protocol.tdma import TdmaSchedule
from protocol.units import PS_PER_S

__all__ = ["GroundConfig", "GroundNode"]

log = logging.getLogger(__name__)

#: GCS clients (besides the --out outputs) that get the stream at once; more drop the
#: oldest (docs/SECURITY.md)
MAX_CLIENTS = 16
#: a member's beacon or truth waiting for its other half: at most this many (a member
#: that sends one and never the other cannot grow the ground)
MAX_MEMBER_HALVES = 4096
#: the UAVs' periodic messages besides the hot ones (emulator/node/vehicle.py); any
#: other message from a UAV answers a GCS and is forwarded at once, not at the frame's end
STREAMS = frozenset({"ATTITUDE", "VFR_HUD", "SYS_STATUS", "GPS_RAW_INT"})
#: the GCS stream goes once a frame in datagrams of whole MAVLink frames up to this size
#: (under an Ethernet MTU's 1472 bytes of UDP payload: no IP fragments on a real link)
GCS_DATAGRAM_BYTES = 1400


@dataclass(frozen=True)
class GroundConfig:
    """What the ground knows of the run."""

    #: the run's TDMA schedule: the UAVs (slot 0 the leader's), the frame and slot times
    tdma: TdmaSchedule
    expected_frames: int
    #: the run's first frame: frames first_frame .. first_frame + expected_frames - 1
    first_frame: int
    #: sim time by which every fix is due: the last frame's end plus the fix deadline
    end_s: float
    seed: int
    method: str
    #: sim seconds to wait after ``end_s`` for late fixes
    grace_s: float = 1.0
    #: sim seconds per wall second (for the latency in wall time)
    speedup: float = 1.0
    #: the leader's fix deadline after a frame's end, sim s
    deadline_s: float = 1.0
    #: the scenario's fault windows: dicts with index, kind, start_s, end_s
    windows: tuple[dict[str, Any], ...] = ()
    #: forward RANGING_BEACON and SIM_TRUTH to the GCS outputs too (a replayable recording)
    forward_ranging: bool = False
    #: the members' navigation error in words (the scenario's [navigation] k and model),
    #: for the summary and the figures' titles
    members_error: str = ""

    @property
    def sysids(self) -> tuple[int, ...]:
        return self.tdma.owners

    @property
    def leader_sysid(self) -> int:
        return self.tdma.owners[0]

    @property
    def members(self) -> int:
        return len(self.tdma.owners) - 1

    @property
    def frame_s(self) -> float:
        return self.tdma.frame_s

    @property
    def frame_end_offset_s(self) -> float:
        """The end of a frame's last slot, from the frame's start, s."""
        return self.tdma.frame_end_ps(0) / PS_PER_S

    @property
    def last_send_offset_s(self) -> float:
        """The last member's synthetic send time within a frame: fix latency counts from it."""
        return self.tdma.send_time_ps(0, self.tdma.owners[-1]) / PS_PER_S

    def frames_due(self, now_s: float) -> int:
        """Frames of the run whose fix was due by sim time ``now_s`` (end plus deadline)."""
        return self._frames_by(now_s - self.deadline_s)

    def frames_ended(self, now_s: float) -> int:
        """Frames of the run whose last slot had ended by ``now_s`` (their fix may be out)."""
        return self._frames_by(now_s)

    def _frames_by(self, t_s: float) -> int:
        n = math.floor((t_s - self.frame_end_offset_s) / self.frame_s + 1e-9) + 1
        return max(0, min(self.expected_frames, n - self.first_frame))


class GroundNode:
    """The monitor with GCS routing and an end-of-run timer."""

    def __init__(
        self,
        config: GroundConfig,
        dialect: Dialect,
        peers: Peers,
        signing: Signing | None = None,
    ) -> None:
        self.config = config
        self.peers = peers
        self.decoder = Decoder(dialect, signing=signing, run_sysids=frozenset(config.sysids))
        self.monitor = GroundMonitor(config.members)
        self.done = False
        #: GCS clients (other than the outputs) that sent a HEARTBEAT, oldest first
        self._clients: OrderedDict[Address, None] = OrderedDict()
        #: sim seconds from a frame's last synthetic send time to its row here (one clock)
        self.latency_s: list[float] = []
        self.rows_made = 0
        #: frames from the UAVs that were not used, by reason
        self.rejected: Counter[str] = Counter()
        #: INJECT_FAILURE and SIM_* changes routed here and accepted by the UAVs
        self.runtime_faults = RuntimeFaultLog()
        self._joined: set[int] = set()
        self._rows: list[FixRow] = []
        self._out: list[tuple[Address, bytes]] = []
        #: frames for the GCS stream since the last flush, and when the flush is due
        self._forward: list[bytes] = []
        self._flush_s: float | None = None
        #: every valid frame from the UAVs, SIM_TRUTH included, with its sim time: the tlog
        self._tlog: list[tuple[float, bytes]] = []
        #: the members' beacons and truth by (sysid, frame), until both halves are in
        self._member_half: dict[tuple[int, int], Beacon | Truth] = {}
        #: the members' joined beacons, truth and fixes, made into rows when taken
        self._member_joined: list[tuple[Beacon, Truth, FixReport | None]] = []
        self._member_fix: dict[tuple[int, int], FixReport] = {}

    # -- the sans-I/O interface -------------------------------------------------

    def datagrams_to_send(self) -> list[tuple[Address, bytes]]:
        out, self._out = self._out, []
        return out

    def next_timer(self) -> float | None:
        end = self.config.end_s + self.config.grace_s
        return end if self._flush_s is None else min(end, self._flush_s)

    def handle_timer(self, now_s: float) -> None:
        if self._flush_s is not None and now_s >= self._flush_s:
            self._flush()
        if now_s >= self.config.end_s + self.config.grace_s:
            self._flush()
            self.done = True

    def receive_datagram(self, data: bytes, addr: Address, now_s: float) -> None:
        forward = []
        answer = False
        for ev, raw in self.decoder.decode_raw(data):
            if ev.sysid not in self.config.sysids:
                self._route_from_client(ev, raw, addr)
                continue
            if self.peers.uavs.get(ev.sysid) != addr:
                self.rejected["sysid from another address"] += 1
                continue
            self._tlog.append((now_s, raw))
            member = ev.sysid != self.config.leader_sysid
            if isinstance(ev, Truth | FixReport) and not (member and isinstance(ev, FixReport)):
                self._join(ev, now_s)
            if isinstance(ev, Beacon | Truth | FixReport) and member:
                self._join_member(ev)
            if isinstance(ev, Truth | Beacon) and not self.config.forward_ranging:
                continue  # simulation only, and the ranging link's own: not for the GCS
            if isinstance(ev, Other):
                self.runtime_faults.answered(ev.sysid, ev.msg, now_s)
                answer |= ev.msg.get_type() not in STREAMS
            forward.append(raw)
        if forward:
            self._forward += forward
            if answer:  # a command's answer goes at once (with what came before it)
                self._flush()
            elif self._flush_s is None:  # at the end of this frame
                frame_s = self.config.frame_s
                self._flush_s = (math.floor(now_s / frame_s + 1e-9) + 1) * frame_s
        if self.rows_made >= self.config.expected_frames:
            self._flush()
            self.done = True

    def _flush(self) -> None:
        """The GCS stream since the last flush: once a frame, in datagrams of at most
        ``GCS_DATAGRAM_BYTES`` of whole frames, to every output and client."""
        frames, self._forward, self._flush_s = self._forward, [], None
        datagrams: list[bytes] = []
        size = 0
        for raw in frames:
            if datagrams and size + len(raw) <= GCS_DATAGRAM_BYTES:
                datagrams[-1] += raw
                size += len(raw)
            else:
                datagrams.append(raw)
                size = len(raw)
        for data in datagrams:
            for dest in (*self.peers.outputs, *self._clients):
                self._out.append((dest, data))

    def _subscribe(self, addr: Address) -> None:
        """A GCS that sent a HEARTBEAT gets the stream; the oldest of more than
        ``MAX_CLIENTS`` is dropped (each HEARTBEAT renews its place)."""
        self._clients.pop(addr, None)
        self._clients[addr] = None
        while len(self._clients) > MAX_CLIENTS:
            gone, _ = self._clients.popitem(last=False)
            log.info("GCS client %s:%d dropped: more than %d clients", *gone, MAX_CLIENTS)

    @property
    def clients(self) -> set[Address]:
        """Addresses (other than the GCS outputs) that get the stream: HEARTBEAT senders."""
        return set(self._clients)

    def take_rows(self) -> list[FixRow]:
        """Rows made since the last call, for the store."""
        out, self._rows = self._rows, []
        return out

    def take_member_rows(self) -> list[MemberRow]:
        """The members' navigation rows made since the last call, for the store."""
        joined, self._member_joined = self._member_joined, []
        return member_rows(joined)

    def take_tlog(self) -> list[tuple[float, bytes]]:
        """(sim time, frame) of every UAV frame received since the last call, for the tlog."""
        out, self._tlog = self._tlog, []
        return out

    # -- inside -------------------------------------------------------------------

    def _join(self, ev: Truth | FixReport, now_s: float) -> None:
        c = self.config
        if ev.sysid != c.leader_sysid:
            self.rejected["fix or truth not from the leader"] += isinstance(ev, FixReport)
            return
        if not c.first_frame <= ev.frame < c.first_frame + c.expected_frames:
            self.rejected["frame outside the run"] += 1
            return
        if now_s < (c.tdma.close_ps(ev.frame) - c.tdma.early_ps) / PS_PER_S:
            self.rejected["early"] += 1  # no fix exists before its frame's slots are over
            return
        if ev.frame in self._joined:
            if isinstance(ev, FixReport):  # two fixes for one frame: say so, keep the first
                if not self.rejected["second fix for a frame"]:
                    log.warning("a second fix for frame %d (counted from now on)", ev.frame)
                self.rejected["second fix for a frame"] += 1
            return
        add = self.monitor.add_truth if isinstance(ev, Truth) else self.monitor.add_fix
        self._keep(add(ev), now_s)  # type: ignore[arg-type]

    def _join_member(self, ev: Beacon | Truth | FixReport) -> None:
        """A member's beacon and its truth of one frame (with its own fix, sent before
        them in the datagram): its navigation error (once)."""
        c = self.config
        if not c.first_frame <= ev.frame < c.first_frame + c.expected_frames:
            return
        key = (ev.sysid, ev.frame)
        if isinstance(ev, FixReport):
            if len(self._member_fix) < MAX_MEMBER_HALVES:
                self._member_fix[key] = ev
            return
        other = self._member_half.pop(key, None)
        if other is None:
            if len(self._member_half) < MAX_MEMBER_HALVES:
                self._member_half[key] = ev
            return
        beacon, truth = (ev, other) if isinstance(ev, Beacon) else (other, ev)
        if isinstance(beacon, Beacon) and isinstance(truth, Truth):
            self._member_joined.append((beacon, truth, self._member_fix.pop(key, None)))

    def _keep(self, row: FixRow | None, now_s: float) -> None:
        if row is None:
            return
        self._joined.add(row.frame)
        c = self.config
        latency = now_s - (row.frame * c.frame_s + c.last_send_offset_s)
        self.latency_s.append(latency)
        self._rows.append(dataclasses.replace(row, latency_s=latency))
        self.rows_made += 1

    def resume(self, frames: set[int]) -> None:
        """Carry on a run whose rows for ``frames`` are stored already (a restarted ground)."""
        self._joined |= frames
        self.rows_made = len(self._joined)

    def _route_from_client(self, ev: Event, raw: bytes, addr: Address) -> None:
        if isinstance(ev, Heartbeat) and addr not in self.peers.outputs:
            self._subscribe(addr)
            return
        target = getattr(ev.msg, "target_system", None) if isinstance(ev, Other) else None
        if target is None:
            return
        sysids = self.config.sysids
        targets = sysids if target == 0 else ((target,) if target in sysids else ())
        assert isinstance(ev, Other)
        self.runtime_faults.routed(ev.msg, targets)
        for sysid in targets:
            self._out.append((self.peers.uav(sysid), raw))
