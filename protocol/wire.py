"""MAVLink 2 frames of the hot-path messages, packed and parsed with precompiled structs.

Every frame of a run is one of five messages: HEARTBEAT, GLOBAL_POSITION_INT,
RANGING_BEACON, SIM_TRUTH and TELEMETRIC_FIX. pymavlink builds an object per
message and parses byte by byte; here each message's layout (its id, its
CRC_EXTRA, its fields in wire order) is read once from pymavlink's generated
classes (so from protocol/telemetric.xml and the standard definitions) into a
``struct.Struct``, and a frame is one ``pack`` or ``unpack``, one CRC call
(the same fastcrc pymavlink uses) and, signed, one SHA-256.

:func:`framed` is what pymavlink's ``message.pack(mav)`` writes, byte for byte,
and advances the same state (the signing timestamp); :class:`Parser` reads a
datagram of such frames as pymavlink's parser would, and checks signatures
under the standard's rules, committing nothing unless the whole datagram
passes: anything else (another message, a bad CRC or signature, a cut frame)
goes to pymavlink's robust parser with its state untouched. The equivalence
is tested both ways, signed and unsigned (tests/test_wire.py).
"""

from __future__ import annotations

import hashlib
import operator
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from fastcrc.crc16 import mcrf4xx

from protocol.dialect import Dialect
from protocol.events import Beacon, Event, FixReport, GlobalPosition, Heartbeat, Truth

__all__ = ["HOT_MESSAGES", "Datagram", "Frame", "Layout", "Parser", "framed", "layouts"]

HOT_MESSAGES = ("HEARTBEAT", "GLOBAL_POSITION_INT", "RANGING_BEACON", "SIM_TRUTH", "TELEMETRIC_FIX")

_STX_V2 = 0xFD
_HEADER = struct.Struct("<BBBBBBBHB")
#: a frame without payload or signature: the header (10 bytes) and the CRC (2)
_BARE = 12
_CRC = struct.Struct("<H")
_SIGNED = 0x01
_SIGNATURE_LEN = 13
_LINK_TS = struct.Struct("<BQ")
#: a new stream's first timestamp may be this far behind the receiver's (the standard: 1 min)
_NEW_STREAM_10US = 6000 * 1000


#: One decoded frame: its event (None: not a hot message, pymavlink's to read), its
#: bytes, its component id, sequence number and whether it was signed
Frame = tuple[Event | None, bytes, int, int, bool]


def _beacon(sysid: int, v: Sequence[Any]) -> Event:
    cov = (v[10], v[11], v[12], v[13], v[14], v[15])
    return Beacon(sysid, v[4], v[6], v[0], (v[1], v[2], v[3]), v[5], v[7], v[8], bool(v[9]),
                  cov if any(cov) else None)  # fmt: skip


def _truth(sysid: int, v: Sequence[Any]) -> Event:
    return Truth(sysid, v[6], v[0], v[5], (v[1], v[2], v[3]), (v[7], v[8], v[9]), v[4])


def _fix(sysid: int, v: Sequence[Any]) -> Event:
    return FixReport(sysid, v[5], v[0], (v[1], v[2], v[3]), v[4], *v[6:16])


def _heartbeat(sysid: int, v: Sequence[Any]) -> Event:
    return Heartbeat(sysid)


def _global_position(sysid: int, v: Sequence[Any]) -> Event:
    velocity = (v[5] / 100.0, v[6] / 100.0, v[7] / 100.0)
    return GlobalPosition(sysid, v[0], v[1] / 1e7, v[2] / 1e7, v[3] / 1000.0, velocity)


#: each hot message's event, from its fields in declaration order (as protocol/codec.py
#: makes it of pymavlink's message)
_EVENTS: dict[str, Callable[[int, Sequence[Any]], Event]] = {
    "RANGING_BEACON": _beacon,
    "SIM_TRUTH": _truth,
    "TELEMETRIC_FIX": _fix,
    "HEARTBEAT": _heartbeat,
    "GLOBAL_POSITION_INT": _global_position,
}


@dataclass(frozen=True)
class Layout:
    """One message's frame: id, CRC_EXTRA, payload struct, and its field orders."""

    name: str
    msgid: int
    crc_extra: int
    payload: struct.Struct
    #: declaration-order arguments -> wire-order values
    to_wire: Callable[[Sequence[Any]], tuple[Any, ...]]
    #: wire-order values -> declaration-order values
    to_declared: Callable[[Sequence[Any]], tuple[Any, ...]]
    fieldnames: tuple[str, ...]
    #: (sysid, declaration-order values) -> the event the frame means
    event: Callable[[int, Sequence[Any]], Event]
    #: pymavlink's class of the message: what framed() equals
    reference: type

    @classmethod
    def of(cls, mavcls: Any) -> Layout:
        declared = list(mavcls.fieldnames)
        wire = list(mavcls.ordered_fieldnames)
        if sum(mavcls.lengths) != len(mavcls.lengths):
            raise ValueError(f"{mavcls.msgname}: array fields are not on the fast path")
        to_wire = operator.itemgetter(*[declared.index(n) for n in wire])
        to_declared = operator.itemgetter(*[wire.index(n) for n in declared])
        return cls(
            mavcls.msgname, mavcls.id, mavcls.crc_extra, mavcls.unpacker,
            to_wire, to_declared, tuple(declared), _EVENTS[mavcls.msgname], mavcls,
        )  # fmt: skip


_LAYOUTS: dict[int, tuple[dict[str, Layout], dict[int, Layout]]] = {}


def layouts(dialect: Dialect) -> tuple[dict[str, Layout], dict[int, Layout]]:
    """The hot messages' layouts of ``dialect``, by name and by message id."""
    key = id(dialect)
    if key not in _LAYOUTS:
        by_name = {
            n: Layout.of(getattr(dialect, f"MAVLink_{n.lower()}_message")) for n in HOT_MESSAGES
        }
        _LAYOUTS[key] = (by_name, {lay.msgid: lay for lay in by_name.values()})
    return _LAYOUTS[key]


def framed(mav: Any, layout: Layout, payload: bytes) -> bytes:
    """The frame of one whole (untrimmed) ``payload`` of ``layout``, packed by
    ``layout.payload.pack(*layout.to_wire(args))``: what pymavlink's
    ``layout.reference(*args).pack(mav)`` writes, its state advanced as that would
    (``mav.seq`` is the caller's, as with pymavlink)."""
    end = len(payload)
    while end > 1 and payload[end - 1] == 0:  # MAVLink 2 trims trailing zeros
        end -= 1
    payload = payload[:end]
    signing = mav.signing
    signed = signing.sign_outgoing
    msgid = layout.msgid
    head = _HEADER.pack(
        _STX_V2, end, _SIGNED if signed else 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
        msgid & 0xFFFF, msgid >> 16,
    )  # fmt: skip
    body = head + payload
    crc = mcrf4xx(bytes((layout.crc_extra,)), mcrf4xx(body[1:], 0xFFFF))
    frame = body + _CRC.pack(crc)
    if not signed:
        return frame
    frame += _LINK_TS.pack(signing.link_id, signing.timestamp)[:7]
    frame += hashlib.sha256(signing.secret_key + frame).digest()[:6]
    signing.timestamp += 1
    return frame


class Datagram(bytes):
    """A datagram made in this process, with what each of its frames was made of.

    The in-memory network hands the object itself to the receiver, whose decoder
    (unsigned, protocol/codec.py) then takes its frames from :meth:`frames`
    instead of parsing the bytes: the same frames, events and all, as
    :class:`Parser` and pymavlink make of the bytes (tests/test_wire.py). Any
    other copy of it (a slice, a socket's) is plain bytes, read as ever.
    """

    #: per frame: its layout and whole payload (None, None: another message), its
    #: bytes, component id, sequence number and signed
    parts: tuple[tuple[Layout | None, bytes | None, bytes, int, int, bool], ...]
    sysid: int

    @classmethod
    def of(
        cls,
        sysid: int,
        parts: Sequence[tuple[Layout | None, bytes | None, bytes, int, int, bool]],
    ) -> Datagram:
        out = cls(b"".join(p[2] for p in parts))
        out.parts, out.sysid = tuple(parts), sysid
        return out

    def frames(self) -> list[Frame]:
        """Its frames as :meth:`Parser.parse` reads them (another message's event None)."""
        sysid = self.sysid
        out: list[Frame] = []
        for lay, pay, raw, compid, seq, signed in self.parts:
            ev = None
            if lay is not None and pay is not None:
                ev = lay.event(sysid, lay.to_declared(lay.payload.unpack(pay)))
            out.append((ev, raw, compid, seq, signed))
        return out


class Parser:
    """Whole datagrams of hot MAVLink 2 frames, or None (then pymavlink's parser reads it).

    ``signing``: pymavlink's MAVLinkSigning the decoder keeps (its key, its own
    timestamp and every stream's last), read and, for a datagram that passes,
    advanced exactly as pymavlink's check_signature would; None for an unsigned run,
    whose signed frames go to pymavlink.
    """

    def __init__(
        self,
        dialect: Dialect,
        signing: Any = None,
        other: Callable[[bytes, bool], Event | None] | None = None,
    ) -> None:
        """``other(frame, signed)``: the event of a frame of any other message the dialect
        knows, its CRC (and signature) checked here; None if it cannot be read alone
        (then pymavlink's parser reads the datagram). Without it only hot frames pass."""
        _, self._by_id = layouts(dialect)
        self._signing = signing
        self._other = other
        #: CRC_EXTRA of every message the dialect knows, by id
        self._crc_extra: dict[int, int] = {
            msgid: cls.crc_extra for msgid, cls in dialect.mavlink_map.items()
        }

    def parse(self, datagram: bytes) -> list[Frame] | None:
        out: list[Frame] = []
        at, size = 0, len(datagram)
        signing = self._signing
        #: this datagram's stream timestamps, committed only if all of it passes
        streams: dict[tuple[int, int, int], int] = {}
        stamp = 0 if signing is None else int(signing.timestamp)
        while at < size:
            got = self._frame(datagram, at, streams, stamp)
            if got is None:
                return None
            msg, at, stamp = got
            out.append(msg)
        if signing is not None:
            signing.stream_timestamps.update(streams)
            signing.timestamp = stamp
            signing.sig_count += len(out)
            signing.goodsig_count += len(out)
        return out

    def _head(self, d: bytes, at: int) -> tuple[Layout | None, int, int, bool, int] | None:
        """The frame at ``at``: its layout (None: another message's), CRC_EXTRA, payload
        length, signed, end; None if it is not a whole frame of this run's kind (signed
        exactly when the run is) of a hot message, or with ``other`` any known one."""
        if len(d) - at < _BARE or d[at] != _STX_V2:
            return None
        plen, flags = d[at + 1], d[at + 2]
        if flags & ~_SIGNED or d[at + 3]:
            return None
        signed = bool(flags)
        end = at + _BARE + plen + (_SIGNATURE_LEN if signed else 0)
        if end > len(d) or signed != (self._signing is not None):
            return None
        msgid = d[at + 7] | d[at + 8] << 8 | d[at + 9] << 16
        layout = self._by_id.get(msgid)
        if layout is not None:
            return layout, layout.crc_extra, plen, signed, end
        extra = self._crc_extra.get(msgid) if self._other is not None else None
        return None if extra is None else (None, extra, plen, signed, end)

    def _frame(
        self, d: bytes, at: int, streams: dict[tuple[int, int, int], int], stamp: int
    ) -> tuple[Frame, int, int] | None:
        """The frame at ``at``, where the next frame starts, the receiver's timestamp."""
        head = self._head(d, at)
        if head is None:
            return None
        layout, extra, plen, signed, end = head
        crc_at = at + 10 + plen
        crc = mcrf4xx(bytes((extra,)), mcrf4xx(d[at + 1 : crc_at], 0xFFFF))
        if crc != d[crc_at] | d[crc_at + 1] << 8:
            return None
        sysid, compid = d[at + 5], d[at + 6]
        if signed:
            checked = self._signature(d, at, crc_at, (d[crc_at + 2], sysid, compid), streams, stamp)
            if checked is None:
                return None
            stamp = checked
        if layout is None:
            assert self._other is not None
            raw = d[at:end]
            other = self._other(raw, signed)
            return None if other is None else ((other, raw, compid, d[at + 4], signed), end, stamp)
        payload = d[at + 10 : crc_at]
        need = layout.payload.size
        payload = payload + bytes(need - plen) if plen < need else payload[:need]
        ev = layout.event(sysid, layout.to_declared(layout.payload.unpack(payload)))
        return (ev, d[at:end], compid, d[at + 4], signed), end, stamp

    def _signature(
        self,
        d: bytes,
        at: int,
        crc_at: int,
        key: tuple[int, int, int],
        streams: dict[tuple[int, int, int], int],
        stamp: int,
    ) -> int | None:
        """pymavlink's check_signature without its side effects: the receiver's new
        timestamp if the signature and its timestamp pass, else None."""
        signing = self._signing
        ts = int.from_bytes(d[crc_at + 3 : crc_at + 9], "little")
        last = streams.get(key, signing.stream_timestamps.get(key))
        if last is not None and ts <= last:
            return None  # a replay, or a stream gone back
        if last is None and ts + _NEW_STREAM_10US < stamp:
            return None  # a new stream more than a minute behind
        digest = hashlib.sha256(signing.secret_key + d[at : crc_at + 9]).digest()
        if digest[:6] != d[crc_at + 9 : crc_at + 15]:
            return None
        streams[key] = ts
        return max(stamp, ts)
