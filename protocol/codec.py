"""Datagram codec: typed events (:mod:`protocol.events`) <-> one UDP datagram of MAVLink 2 frames.

One :class:`Encoder` per sender: it owns the pymavlink MAVLink object (and
so its sequence numbers). One :class:`Decoder` per receiver: it parses each
datagram on its own (a malformed datagram cannot poison the next), turns
frames into events, counts what it drops and the sequence gaps per sender.
Malformed or foreign datagrams never raise: a frame is either decoded with a
valid CRC into an event whose values are physically possible, or counted
(``DecoderStats.malformed`` per datagram, ``DecoderStats.rejected`` per frame
by reason). A message id the dialect does not know cannot have its CRC
checked (its CRC_EXTRA is unknown), so it is rejected too. Both take the dialect module
from :func:`protocol.dialect.load_dialect`, loaded once by the process.
"""

from __future__ import annotations

import dataclasses
import logging
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from protocol import wire
from protocol.dialect import Dialect
from protocol.events import (
    Beacon,
    Event,
    FixReport,
    GlobalPosition,
    Heartbeat,
    Other,
    Truth,
    invalid,
)
from protocol.mav import (
    CUSTOM_MODE_FORMATION,
    HEARTBEAT_BASE_MODE,
    MAV_COMP_ID_ONBOARD_COMPUTER,
    MAV_COMP_ID_TELEMETRY_RADIO,
)
from protocol.signing import Signing

__all__ = ["Decoder", "DecoderStats", "Encoder", "param_name", "same_float32"]

log = logging.getLogger(__name__)


def param_name(raw: Any) -> str:
    """A PARAM_* message's ``param_id`` as text (pymavlink gives bytes or str, NUL-padded)."""
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return str(raw).split("\x00", 1)[0]


#: float32 on the wire: a parameter echoed back equal to the value set, within this
F32_REL = 1e-6


def same_float32(echoed: float, value: float) -> bool:
    """Whether a REAL32 parameter echo is the value that was set."""
    return abs(echoed - value) <= F32_REL * max(1.0, abs(value))


_MAV_TYPE_FIXED_WING = 1
#: float32's largest finite magnitude, rounded down: beyond it a figure is sent as inf
_F32_MAX = 3.0e38
#: MAVLink 2: its start byte, and a frame's bytes besides its payload (header 10, CRC 2)
_STX_V2, _MIN_FRAME = 0xFD, 12
#: sequence numbers are mod 256: a jump back of less than half is a reordering, not a gap
_SEQ_HALF = 128
_MAV_AUTOPILOT_GENERIC = 0


#: a beacon's covariance fields when it states none
_NO_COV = (0.0,) * 6


def _f32(v: float) -> float:
    return float(v) if abs(v) < _F32_MAX else float("inf")


class Encoder:
    """Encodes events from one sender (sysid, compid) into datagrams."""

    def __init__(
        self,
        dialect: Dialect,
        sysid: int,
        compid: int = 1,
        *,
        signing: Signing | None = None,
        fast: bool = True,
        local: bool = False,
    ) -> None:
        """``fast``: the hot messages through :mod:`protocol.wire` (the same bytes as
        pymavlink's, which ``fast=False`` makes). ``local``: datagrams for the in-memory
        network, :class:`wire.Datagram` objects that carry what they were made of."""
        self.sysid = sysid
        self._m = dialect
        self._fast = fast
        #: make :class:`wire.Datagram` objects (for the in-memory network)
        self.local = local
        self._layouts, _ = wire.layouts(dialect)
        # three streams, each with its own sequence (pymavlink and a GCS count loss per
        # system and component): the autopilot's (HEARTBEAT, GLOBAL_POSITION_INT, command
        # answers); the ranging radio's beacons and the simulation's truth, which the
        # ground never forwards (sharing one sequence made every forwarded datagram look
        # like a lost frame); and the telemetric navigation's TELEMETRIC_FIX, which a GCS
        # without the dialect cannot parse (in the autopilot's sequence it would count
        # as lost too)
        self._mav = self._stream(sysid, compid, signing)
        self._radio = self._stream(sysid, MAV_COMP_ID_TELEMETRY_RADIO, signing)
        self._nav = self._stream(sysid, MAV_COMP_ID_ONBOARD_COMPUTER, signing)
        # ours: pymavlink only advances its own in send()
        self._seqs = {id(m): 0 for m in (self._mav, self._radio, self._nav)}
        #: the wall clock the signing timestamps follow (None: they count frames only)
        self._clock = None if signing is None else signing.clock_10us

    def _stream(self, sysid: int, compid: int, signing: Signing | None) -> Any:
        mav = self._m.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        if signing is not None:  # pymavlink signs in pack() and advances the timestamp
            mav.signing.secret_key = signing.key
            mav.signing.link_id = signing.link_id
            mav.signing.timestamp = signing.timestamp_10us
            mav.signing.sign_outgoing = True
        return mav

    @property
    def seq(self) -> int:
        """The next sequence number of the stream a GCS sees."""
        return self._seqs[id(self._mav)]

    def _args(self, ev: Event) -> tuple[str, tuple[Any, ...]] | None:
        """A hot event's message name and its fields in declaration order (None: Other)."""
        if isinstance(ev, Beacon):
            return "RANGING_BEACON", (
                ev.t_tx_ps, *ev.position, ev.frame, _f32(ev.accuracy_m), ev.slot,
                ev.t_rx_leader_ps, ev.t_rx_leader_frac, int(ev.gnss_denied),
                *(_NO_COV if ev.covariance_m2 is None else map(_f32, ev.covariance_m2)),
            )  # fmt: skip
        if isinstance(ev, Truth):
            return "SIM_TRUTH", (
                ev.t_ps, *ev.position, ev.bias_m, ev.t_frac_ps, ev.frame, *ev.velocity,
            )  # fmt: skip
        if isinstance(ev, FixReport):
            return "TELEMETRIC_FIX", (
                ev.t_epoch_ps, *ev.position, ev.bias_m, ev.frame, _f32(ev.gdop), _f32(ev.hdop),
                _f32(ev.vdop), _f32(ev.tdop), _f32(ev.residual_m), ev.status, ev.members_used,
                ev.members_heard, _f32(ev.sigma_h_m), _f32(ev.sigma_v_m),
            )  # fmt: skip
        if isinstance(ev, Heartbeat):
            return "HEARTBEAT", (
                _MAV_TYPE_FIXED_WING, _MAV_AUTOPILOT_GENERIC, HEARTBEAT_BASE_MODE,
                CUSTOM_MODE_FORMATION, 4, 3,  # MAV_STATE_ACTIVE, MAVLink 3
            )  # fmt: skip
        if isinstance(ev, GlobalPosition):
            vn, ve, vd = ev.velocity_ned
            return "GLOBAL_POSITION_INT", (
                ev.time_boot_ms & 0xFFFFFFFF,
                round(ev.lat_deg * 1e7),
                round(ev.lon_deg * 1e7),
                round(ev.alt_m * 1000.0),
                round(ev.alt_m * 1000.0),
                max(-32768, min(32767, round(vn * 100.0))),
                max(-32768, min(32767, round(ve * 100.0))),
                max(-32768, min(32767, round(vd * 100.0))),
                65535,
            )
        return None

    def _message(self, ev: Event) -> Any:
        """The event as pymavlink's message object (the reference the fast path equals)."""
        hot = self._args(ev)
        if hot is None:
            assert isinstance(ev, Other)
            return ev.msg
        name, args = hot
        return self._layouts[name].reference(*args)

    def encode(self, events: Iterable[Event]) -> bytes:
        """One datagram holding one MAVLink 2 frame per event."""
        frames: list[bytes] = []
        parts: list[tuple[wire.Layout | None, bytes | None, bytes, int, int, bool]] = []
        if self._clock is not None:  # never behind the wall clock: a restarted peer's
            now = self._clock()  # decoder takes a new stream only within a minute of it
            for mav in (self._mav, self._radio, self._nav):
                mav.signing.timestamp = max(mav.signing.timestamp, now)
        for ev in events:
            mav = (
                self._radio
                if isinstance(ev, Beacon | Truth)
                else self._nav
                if isinstance(ev, FixReport)
                else self._mav
            )
            seq = mav.seq = self._seqs[id(mav)]
            hot = self._args(ev) if self._fast else None
            layout = payload = None
            if hot is not None:
                layout = self._layouts[hot[0]]
                payload = layout.payload.pack(*layout.to_wire(hot[1]))
                frame = wire.framed(mav, layout, payload)
            else:
                frame = self._message(ev).pack(mav)
            if self.local:
                parts.append(
                    (layout, payload, frame, mav.srcComponent, seq, mav.signing.sign_outgoing)
                )
            frames.append(frame)
            self._seqs[id(mav)] = (seq + 1) % 256
        if self.local:
            return wire.Datagram.of(self.sysid, parts)
        return b"".join(frames)


def _covariance(msg: Any) -> tuple[float, float, float, float, float, float] | None:
    c = (msg.cov_xx, msg.cov_xy, msg.cov_xz, msg.cov_yy, msg.cov_yz, msg.cov_zz)
    return None if not any(c) else c


def _event(msg: Any) -> Event:
    sysid = int(msg.get_srcSystem())
    name = msg.get_type()
    if name == "RANGING_BEACON":
        return Beacon(
            sysid,
            msg.frame,
            msg.slot,
            msg.t_tx_ps,
            (msg.x, msg.y, msg.z),
            msg.accuracy,
            msg.t_rx_leader_ps,
            msg.t_rx_leader_frac,
            bool(msg.gnss),
            _covariance(msg),
        )
    if name == "SIM_TRUTH":
        return Truth(
            sysid,
            msg.frame,
            msg.t_ps,
            msg.t_frac_ps,
            (msg.x, msg.y, msg.z),
            (msg.vx, msg.vy, msg.vz),
            msg.bias,
        )
    if name == "TELEMETRIC_FIX":
        return FixReport(
            sysid,
            msg.frame,
            msg.t_epoch_ps,
            (msg.x, msg.y, msg.z),
            msg.bias,
            msg.gdop,
            msg.hdop,
            msg.vdop,
            msg.tdop,
            msg.residual,
            msg.status,
            msg.members_used,
            msg.members_heard,
            msg.sigma_h,
            msg.sigma_v,
        )
    if name == "HEARTBEAT":
        return Heartbeat(sysid)
    if name == "GLOBAL_POSITION_INT":
        return GlobalPosition(
            sysid,
            msg.time_boot_ms,
            msg.lat / 1e7,
            msg.lon / 1e7,
            msg.alt / 1000.0,
            (msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0),
        )
    return Other(sysid, msg)


@dataclass
class DecoderStats:
    datagrams: int = 0
    frames: int = 0
    #: datagrams with anything wrong: bad framing or CRC, an unknown or rejected frame
    malformed: int = 0
    #: frames dropped, by reason
    rejected: Counter[str] = field(default_factory=Counter)
    seq_gaps: int = 0
    last_seq: dict[tuple[int, int], int] = field(default_factory=dict)


def _accepted_streams(before: dict[Any, int], msgs: list[Any]) -> dict[Any, int]:
    """Stream timestamps advanced by the frames accepted only.

    pymavlink's check_signature records a frame's timestamp before it checks
    the signature, so one forged frame with a far-future timestamp would make
    every genuine frame after it look like a replay; only signed frames that
    passed may move a stream on.
    """
    out = dict(before)
    for msg in msgs:
        buf = msg.get_msgbuf()
        if msg.get_type() == "BAD_DATA" or not msg.get_signed():
            continue
        key = (buf[-13], msg.get_srcSystem(), msg.get_srcComponent())
        stamp = int.from_bytes(bytes(buf[-12:-6]), "little")
        out[key] = max(out.get(key, 0), stamp)
    return out


#: What a GCS without the run's key may still send a signed run (it reads, it does not
#: steer): HEARTBEAT (to get the stream), parameter reads, and the commands and
#: PARAM_SET the UAVs answer DENIED (or with the value unchanged).
_READ_ONLY = {0: "HEARTBEAT", 20: "PARAM_REQUEST_READ", 21: "PARAM_REQUEST_LIST"}
UNSIGNED_READ_ONLY = frozenset({**_READ_ONLY, 23: "PARAM_SET", 76: "COMMAND_LONG"})


class Decoder:
    """Parses datagrams into events; counts malformed ones and sequence gaps."""

    def __init__(
        self,
        dialect: Dialect,
        *,
        signing: Signing | None = None,
        run_sysids: frozenset[int] = frozenset(),
        fast: bool = True,
    ) -> None:
        """``signing``: verify every frame; ``run_sysids``: the run's UAVs, whose frames
        must be signed. Frames from others (a GCS) may come unsigned if they are one
        of ``UNSIGNED_READ_ONLY``: they are marked ``unsigned`` and only read from.
        ``fast``: datagrams of hot frames through :mod:`protocol.wire` (``False``: all
        through pymavlink, the reference it is tested against)."""
        self._m = dialect
        self.stats = DecoderStats()
        self._run_sysids = run_sysids
        #: the fast path's parser: decode() keeps no state between unsigned frames
        self._fast = dialect.MAVLink(None)
        #: one signing state for every datagram: it remembers each stream's last timestamp
        self._signing: Any = None
        if signing is not None:
            self._signing = dialect.MAVLinkSigning()
            self._signing.secret_key = signing.key
            self._signing.timestamp = signing.timestamp_10us
            self._signing.allow_unsigned_callback = lambda _mav, msgid: msgid in UNSIGNED_READ_ONLY
        #: whole datagrams of hot frames, signed or not, without pymavlink's objects
        self._wire = wire.Parser(dialect, self._signing, self._other) if fast else None

    def _other(self, frame: bytes, signed: bool) -> Event | None:
        """A frame of a message other than the hot ones, its CRC and signature checked by
        the fast parser, as pymavlink reads it (None: pymavlink cannot read it alone)."""
        try:
            msg = self._fast.decode(bytearray(frame))
        except self._m.MAVError:
            return None
        if msg.get_type() == "BAD_DATA" or msg.get_type().startswith("UNKNOWN_"):
            return None
        if signed:  # as pymavlink's parser marks a frame whose signature it checked
            msg._signed, msg._link_id = True, frame[-13]
        return _event(msg)

    def decode(self, datagram: bytes) -> list[Event]:
        """Events of one datagram; [] (and a count) for anything malformed."""
        return [ev for ev, _ in self.decode_raw(datagram)]

    def _frames(self, datagram: bytes) -> list[Any] | None:
        """The messages of a datagram of whole, valid, unsigned MAVLink 2 frames, each
        decoded by pymavlink on its own (its byte-wise parser is most of the cost);
        None for anything else, which the robust parser then reads."""
        out = []
        at, size, decode = 0, len(datagram), self._fast.decode
        while at < size:
            if size - at < _MIN_FRAME or datagram[at] != _STX_V2 or datagram[at + 2] != 0:
                return None
            end = at + _MIN_FRAME + datagram[at + 1]
            if end > size:
                return None
            try:
                out.append(decode(bytearray(datagram[at:end])))
            except self._m.MAVError:
                return None
            at = end
        return out

    def decode_raw(self, datagram: bytes) -> list[tuple[Event, bytes]]:
        """Events of one datagram, each with its MAVLink frame's bytes."""
        self.stats.datagrams += 1
        if self._signing is None and type(datagram) is wire.Datagram:
            # made in this process (the in-memory network): its frames as parsed
            local = self._local(datagram)
            if local is not None:
                return self._accept(local, False, 0)
        if self._wire is not None and (hot := self._wire.parse(datagram)) is not None:
            return self._accept(hot, False, 0)
        if self._signing is None and (fast := self._frames(datagram)) is not None:
            return self._events(fast, 0)
        # a fresh parser per datagram: a truncated frame cannot eat the next one
        mav = self._m.MAVLink(None)
        mav.robust_parsing = True
        if self._signing is not None:
            mav.signing = self._signing
            bad_sig, unsigned = self._signing.badsig_count, self._signing.reject_count
            streams = dict(self._signing.stream_timestamps)
        try:
            msgs = mav.parse_buffer(datagram) or []
        except (self._m.MAVError, ValueError, TypeError, IndexError, KeyError) as exc:
            log.debug("malformed datagram (%d bytes): %s", len(datagram), exc)
            self.stats.malformed += 1
            return []
        if self._signing is not None:
            forged = self._signing.badsig_count - bad_sig  # pymavlink counts these twice
            self.stats.rejected["bad signature or replay"] += forged
            self.stats.rejected["unsigned"] += self._signing.reject_count - unsigned - forged
            if self._signing.badsig_count != bad_sig:
                self._signing.stream_timestamps = _accepted_streams(streams, msgs)
        return self._events(msgs, mav.buf_len())

    def _local(self, datagram: wire.Datagram) -> list[wire.Frame] | None:
        """The frames of an unsigned datagram made in this process, or None (signed, or
        pymavlink cannot read one of its other messages alone): then its bytes are read."""
        out: list[wire.Frame] = []
        for ev, raw, compid, seq, signed in datagram.frames():
            if signed:
                return None
            if ev is None and (ev := self._other(raw, signed)) is None:
                return None
            out.append((ev, raw, compid, seq, signed))
        return out

    def _events(self, msgs: list[Any], left_over: int) -> list[tuple[Event, bytes]]:
        """The parsed messages of one datagram as events, checked and counted;
        ``left_over`` the bytes of a cut-off tail."""
        return self._accept(*self._from_pymavlink(msgs), left_over)

    def _from_pymavlink(self, msgs: list[Any]) -> tuple[list[wire.Frame], bool]:
        """pymavlink's messages as frames; whether any was bad (and counted)."""
        out: list[wire.Frame] = []
        bad = False
        for msg in msgs:
            kind = msg.get_type()
            if kind == "BAD_DATA" or bytes(msg.get_msgbuf()[:1]) != b"\xfd":
                bad = True
                continue
            if kind.startswith("UNKNOWN_"):  # no CRC_EXTRA: its CRC cannot be checked
                self.stats.rejected["unknown message id"] += 1
                bad = True
                continue
            out.append(
                (
                    _event(msg),
                    bytes(msg.get_msgbuf()),
                    int(msg.get_srcComponent()),
                    int(msg.get_seq()),
                    bool(msg.get_signed()),
                )
            )
        return out, bad

    def _accept(
        self, frames: list[wire.Frame], bad: bool, left_over: int
    ) -> list[tuple[Event, bytes]]:
        """The frames of one datagram whose events pass, checked and counted; ``bad``:
        some were dropped already; ``left_over`` the bytes of a cut-off tail."""
        out: list[tuple[Event, bytes]] = []
        for made, raw, compid, seq, signed in frames:
            assert made is not None
            ev = made
            if self._signing is not None and not signed:
                if ev.sysid in self._run_sysids or not isinstance(ev, Other | Heartbeat):
                    self.stats.rejected["unsigned"] += 1
                    bad = True
                    continue
                ev = dataclasses.replace(ev, unsigned=True)
            why = invalid(ev)
            if why is not None:
                self.stats.rejected[why] += 1
                bad = True
                continue
            self._count_seq((ev.sysid, compid), seq)
            out.append((ev, raw))
        if bad or not out or left_over > 0:  # bad frames, nothing, or a cut-off tail
            self.stats.malformed += 1
        self.stats.frames += len(out)
        return out

    def _count_seq(self, source: tuple[int, int], seq: int) -> None:
        """Gaps per (sysid, compid), as pymavlink and a GCS count them."""
        last = self.stats.last_seq.get(source)
        if last is not None:
            gap = (seq - last - 1) % 256
            if gap < _SEQ_HALF:
                self.stats.seq_gaps += gap
        self.stats.last_seq[source] = seq
