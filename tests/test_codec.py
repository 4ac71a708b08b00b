"""protocol/codec.py: events to MAVLink 2 datagrams and back, and what the decoder drops."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol import dialect
from protocol.codec import Decoder, Encoder
from protocol.events import Beacon, FixReport, GlobalPosition, Heartbeat, Truth
from protocol.mav import MAV_COMP_ID_TELEMETRY_RADIO


class _RobustOnly(Decoder):
    """The decoder without its fast path: pymavlink's robust parser for every datagram."""

    def _frames(self, datagram: bytes) -> None:
        return None


def test_round_trip_every_event() -> None:
    link, dec = Encoder(dialect.load_dialect(), 3), Decoder(dialect.load_dialect())
    events = [
        Heartbeat(3),
        GlobalPosition(3, 123456, 48.6287506, 19.6192240, 1850.0, (1.25, 86.0, -0.5)),
        Beacon(3, 9, 2, 957_123_456_789_012, (3979461.123456789, 1418527.5, 4764761.25), 0.5),
        Truth(3, 9, 957_123_456_789_012, 0.375, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0), 749.48),
        FixReport(
            3, 9, 10**15, (1.5, 2.5, 3.5), 749.5, 2.0, 1.5, 70000.0, 120.0, 1e-6, 1, 4, 4, 0.5, 2.0
        ),
    ]
    got = dec.decode(link.encode(events))
    assert got[0] == events[0]
    assert got[2] == events[2]  # picoseconds and doubles exactly
    assert got[3] == events[3]
    gpi = got[1]
    assert isinstance(gpi, GlobalPosition)
    assert gpi.lat_deg == pytest.approx(48.6287506, abs=1e-7)
    assert gpi.alt_m == pytest.approx(1850.0, abs=1e-3)
    assert gpi.velocity_ned == pytest.approx((1.25, 86.0, -0.5), abs=0.01)
    fix = got[4]
    assert isinstance(fix, FixReport)
    assert fix.position == events[4].position and fix.bias_m == 749.5
    assert fix.vdop == pytest.approx(70000.0)
    assert (fix.sigma_h_m, fix.sigma_v_m) == (0.5, 2.0)  # the covariance's, in the extensions
    assert dec.stats.malformed == 0
    assert dec.stats.frames == 5


def test_sequence_numbers_per_link_and_gaps() -> None:
    link, dec = Encoder(dialect.load_dialect(), 2), Decoder(dialect.load_dialect())
    for _ in range(3):
        dec.decode(link.encode([Heartbeat(2)]))
    link.encode([Heartbeat(2)])  # lost on the way
    link.encode([Heartbeat(2)])
    dec.decode(link.encode([Heartbeat(2)]))
    assert dec.stats.seq_gaps == 2
    assert link.seq == 6


@pytest.mark.parametrize(
    "data",
    [b"", b"garbage", b"\xfd" * 40, b"\xfe\x09" + bytes(20)],
    ids=["empty", "text", "magic-only", "mavlink1-ish"],
)
def test_malformed_datagrams_are_counted_and_dropped(data: bytes) -> None:
    dec = Decoder(dialect.load_dialect())
    assert dec.decode(data) == []
    assert dec.stats.malformed == 1


def test_truncated_and_corrupted_frames() -> None:
    link, dec = Encoder(dialect.load_dialect(), 2), Decoder(dialect.load_dialect())
    good = link.encode([Heartbeat(2), Beacon(2, 1, 1, 5, (1.0, 2.0, 3.0), 0.0)])
    assert len(dec.decode(good[:-4])) == 1  # the complete first frame survives
    corrupt = bytearray(good)
    corrupt[15] ^= 0xFF  # inside the first frame's payload: bad CRC
    events = dec.decode(bytes(corrupt))
    assert all(isinstance(e, Beacon) for e in events)
    assert dec.stats.malformed == 2


@given(st.binary(max_size=300))
def test_decoder_never_raises(data: bytes) -> None:
    Decoder(dialect.load_dialect()).decode(data)


def test_the_gcs_stream_has_no_sequence_gaps_by_pymavlink_count() -> None:
    """A member's datagram: HEARTBEAT, GLOBAL_POSITION_INT (for a GCS), RANGING_BEACON and
    SIM_TRUTH (never forwarded). The last two go out under the radio's component with
    their own sequence, so the frames a GCS gets count no loss in pymavlink's own
    per-(system, component) accounting (``mav_loss``), over many datagrams."""
    d = dialect.load_dialect()
    link = Encoder(d, 3)
    gcs = d.MAVLink(None)
    gcs.robust_parsing = True
    seqs: dict[tuple[int, int], list[int]] = {}
    for frame in range(300):
        data = link.encode(
            [
                Heartbeat(3),
                GlobalPosition(3, frame * 100, 48.6, 19.1, 1850.0, (0.0, 86.1, 0.0)),
                Beacon(3, frame, 2, frame * 10**11, (1.0, 2.0, 3.0), 0.5),
                Truth(3, frame, frame * 10**11, 0.0, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), 0.0),
            ]
        )
        for msg in gcs.parse_buffer(data) or []:
            key = (msg.get_srcSystem(), msg.get_srcComponent())
            seqs.setdefault(key, []).append(msg.get_seq())
    # what the ground forwards: the autopilot component's frames only
    forwarded = seqs[(3, 1)]
    assert len(forwarded) == 600
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(forwarded))
    radio = seqs[(3, MAV_COMP_ID_TELEMETRY_RADIO)]
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(radio))


@given(
    cuts=st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=3),
    trim=st.integers(0, 20),
)
def test_the_fast_path_decodes_what_the_robust_parser_does(
    cuts: list[tuple[int, int]], trim: int
) -> None:
    """Whole frames split by their lengths and decoded one by one give the events and
    the counts pymavlink's robust parser gives, for intact and for damaged datagrams."""
    m = dialect.load_dialect()
    beacon = Beacon(2, 7, 1, 123_456_789, (3979461.0, 1418527.0, 4764761.0), 0.5)
    truth = Truth(2, 7, 5, 0.25, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0), 0.0)
    data = bytearray(Encoder(m, 2).encode([Heartbeat(2), beacon, truth]))
    for at, value in cuts:
        data[at % len(data)] = value
    damaged = bytes(data[: len(data) - trim])
    fast, robust = Decoder(m), _RobustOnly(m)
    got, want = fast.decode_raw(damaged), robust.decode_raw(damaged)
    assert got == want
    assert (fast.stats.malformed, fast.stats.frames, fast.stats.rejected) == (
        robust.stats.malformed,
        robust.stats.frames,
        robust.stats.rejected,
    )
