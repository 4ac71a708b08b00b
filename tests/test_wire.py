"""protocol/wire.py: the hot path's frames are pymavlink's, byte for byte, both ways.

Random events of the five hot messages, signed and unsigned, encoded by the fast
path and by pymavlink (``fast=False``): the same bytes and the same signing state
after. Random datagrams of them, and the same cut, bit-flipped, replayed, under
another key or mixed with other messages, decoded both ways: the same events, the
same counts, the same signing state.
"""

from __future__ import annotations

import hashlib
import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.codec import Decoder, Encoder
from protocol.dialect import Dialect, load_dialect
from protocol.events import Beacon, Event, FixReport, GlobalPosition, Heartbeat, Other, Truth
from protocol.signing import Signing

DIALECT = load_dialect()
KEY = hashlib.sha256(b"wire").digest()

u8 = st.integers(0, 255)
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**62)
f64 = st.floats(-7e6, 7e6, allow_nan=False)
f32 = st.floats(-1e6, 1e6, allow_nan=False, width=32)
frac = st.floats(0.0, 1.0, exclude_max=True, width=32)
vec = st.tuples(f64, f64, f64)


def _events(sysid: int) -> st.SearchStrategy[Event]:
    return st.one_of(
        st.builds(Beacon, st.just(sysid), u32, u8, u64, vec, f32, u64, frac),
        st.builds(Truth, st.just(sysid), u32, u64, frac, vec, vec, f64),
        st.builds(
            FixReport,
            st.just(sysid),
            u32,
            u64,
            vec,
            f64,
            f32,
            f32,
            f32,
            f32,
            f32,
            st.integers(0, 2**16 - 1),
            u8,
            u8,
            f32,
            f32,
        ),
        st.builds(Heartbeat, st.just(sysid)),
        st.builds(
            GlobalPosition,
            st.just(sysid),
            u32,
            st.floats(-90, 90),
            st.floats(-180, 180),
            st.floats(-1000, 20000),
            st.tuples(*[st.floats(-300, 300)] * 3),
        ),
    )


def _signing(signed: bool, link: int, ts: int) -> Signing | None:
    return Signing(KEY, link, ts) if signed else None


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(
    sysid=st.integers(1, 250),
    batches=st.lists(st.lists(_events(3), min_size=1, max_size=5), min_size=1, max_size=6),
    signed=st.booleans(),
    link=u8,
    ts=st.integers(0, 2**46),
)
def test_the_fast_encoder_writes_pymavlinks_bytes(
    sysid: int, batches: list[list[Event]], signed: bool, link: int, ts: int
) -> None:
    batches = [[_as(ev, sysid) for ev in b] for b in batches]
    fast = Encoder(DIALECT, sysid, signing=_signing(signed, link, ts))
    slow = Encoder(DIALECT, sysid, signing=_signing(signed, link, ts), fast=False)
    for batch in batches:
        assert fast.encode(batch) == slow.encode(batch)
    assert fast.seq == slow.seq


def _as(ev: Event, sysid: int) -> Event:
    return type(ev)(**{**ev.__dict__, "sysid": sysid})  # type: ignore[arg-type]


def _decoded(dec: Decoder, data: bytes) -> list[tuple[str, bytes]]:
    """Each event (another message by its type and fields) with its frame's bytes."""
    out = []
    for ev, raw in dec.decode_raw(data):
        text = f"Other {ev.msg.to_dict()}" if isinstance(ev, Other) else repr(ev)
        out.append((text, raw))
    return out


def _state(dec: Decoder) -> Any:
    s = dec._signing  # the signing state both paths keep
    stats = dec.stats
    rejected = {k: v for k, v in stats.rejected.items() if v}
    counts = (stats.datagrams, stats.frames, stats.malformed, rejected, stats.seq_gaps)
    if s is None:
        return counts
    return counts, dict(s.stream_timestamps), s.timestamp


@settings(max_examples=150, deadline=None)
@given(
    batches=st.lists(
        st.tuples(st.integers(2, 5), st.lists(_events(0), min_size=1, max_size=4)),
        min_size=1,
        max_size=8,
    ),
    signed=st.booleans(),
    local=st.booleans(),
    damage=st.lists(
        st.tuples(
            st.sampled_from(["flip", "cut", "replay", "wrong key", "other msg", "none"]),
            st.integers(0, 10_000),
        ),
        max_size=8,
    ),
)
@pytest.mark.slow
def test_the_fast_decoder_reads_what_pymavlink_reads(
    batches: list[tuple[int, list[Event]]],
    signed: bool,
    local: bool,
    damage: list[tuple[str, int]],
) -> None:
    """``local``: the datagrams as the in-memory network hands them over (objects that
    carry their frames), to the fast decoder; pymavlink reads their bytes."""
    base_ts = 2_000_000_000_000
    encoders = {
        s: Encoder(DIALECT, s, signing=_signing(signed, 0, base_ts + 1000 * s), local=local)
        for s in range(2, 6)
    }
    datagrams = [encoders[s].encode([_as(ev, s) for ev in evs]) for s, evs in batches]
    whole = list(datagrams)  # damage is done to the genuine ones (never empty)
    for kind, n in damage:
        d = whole[n % len(whole)]
        if kind == "flip":
            b = bytearray(d)
            b[n % len(b)] ^= 1 << (n % 8)
            datagrams.append(bytes(b))
        elif kind == "cut":
            datagrams.append(d[: n % len(d)])
        elif kind == "replay":
            datagrams.append(d)
        elif kind == "wrong key":
            other = Encoder(DIALECT, 4, signing=Signing(bytes(32), 0, base_ts + 10**9))
            datagrams.append(other.encode([Heartbeat(4)]))
        elif kind == "other msg":  # a status message beside a hot one: pymavlink's part
            msg = DIALECT.MAVLink_vfr_hud_message(1.0, 2.0, 3, 4, 5.0, 6.0)
            datagrams.append(encoders[2].encode([Heartbeat(2), Other(2, msg)]))
    key = _signing(signed, 0, base_ts + 5000)
    run = frozenset({1, 2, 3, 4, 5})
    fast = Decoder(DIALECT, signing=key, run_sysids=run)
    slow = Decoder(DIALECT, signing=key, run_sysids=run, fast=False)
    for d in datagrams:
        assert _decoded(fast, d) == _decoded(slow, bytes(d))
        assert _state(fast) == _state(slow)


def test_pymavlink_and_the_fast_path_read_each_others_frames(dialect: Dialect) -> None:
    """The fields come back as pymavlink's own parser reads them."""
    beacon = Beacon(3, 1005, 2, 100_501_000_000_000, (3.9e6, 1.4e6, 4.7e6), 0.5, 7, 0.25)
    data = Encoder(dialect, 3, signing=Signing(KEY, 1, 10**12)).encode([beacon])
    mav = dialect.MAVLink(None)
    mav.signing.secret_key = KEY
    (msg,) = mav.parse_buffer(data)
    assert msg.get_signed() and msg.t_tx_ps == beacon.t_tx_ps and msg.frame == 1005
    assert math.isclose(msg.accuracy, 0.5) and msg.t_rx_leader_frac == 0.25
    (ev,) = Decoder(dialect, signing=Signing(KEY, 0, 10**12)).decode(data)
    assert ev == beacon


@pytest.mark.parametrize("signed", [False, True])
def test_a_datagram_with_any_other_message_goes_to_pymavlink(signed: bool) -> None:
    key = _signing(signed, 0, 10**12)
    enc = Encoder(DIALECT, 2, signing=key)
    ack = DIALECT.MAVLink_command_ack_message(420, 0)
    data = enc.encode([Heartbeat(2), Other(2, ack)])
    from protocol.wire import Parser

    state = None if key is None else Decoder(DIALECT, signing=key)._signing
    parser = Parser(DIALECT, state)
    assert parser.parse(data) is None  # not all hot: untouched, pymavlink's
    assert state is None or state.stream_timestamps == {}
    hot = parser.parse(enc.encode([Heartbeat(2), Beacon(2, 5, 1, 10**12, (1.0, 2.0, 3.0), 0.5)]))
    assert hot is not None and [type(f[0]).__name__ for f in hot] == ["Heartbeat", "Beacon"]
    assert state is None or len(state.stream_timestamps) == 2  # two streams (compids) taken
    got = Decoder(DIALECT, signing=key, run_sysids=frozenset({2})).decode(data)
    assert [type(e).__name__ for e in got] == ["Heartbeat", "Other"]


def test_a_local_datagram_is_its_bytes_and_carries_their_frames() -> None:
    """What the in-memory network passes: equal to the bytes, its frames read unparsed
    (the parser is never asked), and a copy of it is plain bytes, parsed as ever."""
    from protocol import wire

    beacon = Beacon(3, 7, 1, 10**12, (3.9e6, 1.4e6, 4.7e6), 0.5, 0, 0.0)
    hud = DIALECT.MAVLink_vfr_hud_message(1.0, 2.0, 3, 4, 5.0, 6.0)
    events: list[Event] = [Heartbeat(3), beacon, Other(3, hud)]
    data = Encoder(DIALECT, 3, local=True).encode(events)
    assert isinstance(data, wire.Datagram)
    assert data == Encoder(DIALECT, 3).encode(events)

    def never(datagram: bytes) -> None:
        raise AssertionError("a local datagram was parsed")

    dec = Decoder(DIALECT)
    assert dec._wire is not None
    dec._wire.parse = never  # type: ignore[method-assign]
    got = dec.decode(data)
    assert got[:2] == events[:2] and isinstance(got[2], Other)
    assert (
        got[2].msg.to_dict() == DIALECT.MAVLink_vfr_hud_message(1.0, 2.0, 3, 4, 5.0, 6.0).to_dict()
    )
    assert type(data[:]) is bytes and type(bytes(data)) is bytes
    assert Decoder(DIALECT).decode(bytes(data))[:2] == events[:2]


def test_a_jammed_members_flag_and_covariance_cross_both_paths(dialect: Dialect) -> None:
    """RANGING_BEACON's extensions (gnss, cov_*): the fast path and pymavlink agree, and a
    beacon that states no covariance sends none (zeros, trimmed) and reads back None."""
    cov = (2.25, 0.5, -0.25, 4.0, 0.125, 9.0)  # float32-exact
    jammed = Beacon(3, 8, 2, 10**12, (3.9e6, 1.4e6, 4.7e6), 1.5, 7, 0.25, True, cov)
    clean = Beacon(3, 9, 2, 10**12 + 10**11, (3.9e6, 1.4e6, 4.7e6), 0.5, 7, 0.25)
    enc = Encoder(dialect, 3)
    data = enc.encode([jammed, clean])
    msgs = dialect.MAVLink(None).parse_buffer(data)
    assert msgs[0].gnss == 1 and (msgs[0].cov_xx, msgs[0].cov_zz) == (2.25, 9.0)
    assert msgs[1].gnss == 0 and msgs[1].cov_yy == 0.0
    assert Decoder(dialect).decode(data) == [jammed, clean]
    assert Encoder(dialect, 3, fast=False).encode([jammed, clean]) == data  # pymavlink's bytes
