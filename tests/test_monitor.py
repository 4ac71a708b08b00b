"""The ground, sans-I/O: the join of fix and truth, and the ground node's routing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ground.core.monitor import GroundMonitor, lost_slots
from ground.core.node import GCS_DATAGRAM_BYTES, MAX_CLIENTS, STREAMS, GroundConfig, GroundNode
from protocol.codec import Decoder, Encoder
from protocol.dialect import Dialect
from protocol.events import Beacon, FixReport, Heartbeat, Other, Truth
from protocol.ports import Peers
from protocol.status import FixStatus
from protocol.tdma import TdmaSchedule

LEADER = (3979461.0, 1418527.0, 4764761.0)  # ZP_V, Table 1, m


def fix(frame: int, offset_m: tuple[float, float, float], **kw: object) -> FixReport:
    pos = tuple(p + d for p, d in zip(LEADER, offset_m, strict=True))
    values: dict[str, object] = dict(
        sysid=1, frame=frame, t_epoch_ps=0, position=pos, bias_m=750.5, gdop=1.0, hdop=1.0,
        vdop=1.0, tdop=1.0, residual_m=0.0, status=0, members_used=4, members_heard=4,
    )  # fmt: skip
    values.update(kw)
    return FixReport(**values)  # type: ignore[arg-type]


def truth(frame: int) -> Truth:
    return Truth(1, frame, frame * 10**11, 0.25, LEADER, (86.1, 0.0, 0.0), 750.0)


def test_join_by_frame_in_either_order_and_errors_in_enu() -> None:
    mon = GroundMonitor(members=4)
    assert mon.add_fix(fix(7, (0.0, 0.0, 10.0))) is None
    r = mon.add_truth(truth(7))
    assert r is not None and r.frame == 7 and r.available
    assert r.err_m == pytest.approx(10.0)
    assert r.bias_err_m == pytest.approx(0.5)
    # at 48.6 N, +10 m along ECEF z is mostly north and up: sin/cos of the latitude
    lat = math.radians(48.6287506)
    assert r.err_n_m == pytest.approx(10.0 * math.cos(lat), abs=0.05)
    assert r.err_u_m == pytest.approx(10.0 * math.sin(lat), abs=0.05)
    assert r.t_s == pytest.approx(0.7 + 0.25e-12)
    assert mon.add_truth(truth(8)) is None
    assert mon.add_fix(fix(8, (0.0, 0.0, 0.0))) is not None
    assert mon.agg.frames == 2 and mon.agg.fixes == 2


def test_three_ranges_with_a_member_excluded_are_a_fix() -> None:
    """Two-way + baro needs three ranges: a member left out (EXCLUDED) still makes a fix."""
    mon = GroundMonitor(members=4)
    mon.add_fix(fix(1, (1.0, 0.0, 0.0), status=int(FixStatus.EXCLUDED), members_used=3))
    r = mon.add_truth(truth(1))
    assert r is not None and r.available and r.err_m == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("status", "used"),
    [
        (int(FixStatus.DEGENERATE), 4),
        (int(FixStatus.NOT_CONVERGED), 5),
        (int(FixStatus.INTEGRITY), 4),
        (0, 2),
    ],
    ids=["degenerate", "not-converged", "integrity", "two-ranges"],
)
def test_unusable_fixes_count_as_frames_not_fixes(status: int, used: int) -> None:
    mon = GroundMonitor(members=4)
    mon.add_fix(fix(1, (5.0, 0.0, 0.0), status=status, members_used=used, members_heard=3))
    r = mon.add_truth(truth(1))
    assert r is not None and not r.available and math.isnan(r.err_m)
    assert mon.agg.frames == 1 and mon.agg.fixes == 0 and mon.agg.lost_slots == 1


def test_warnings_keep_a_fix_usable() -> None:
    mon = GroundMonitor(members=4)
    warn = int(FixStatus.AMBIGUOUS | FixStatus.COMPLEX_ROOTS)
    mon.add_fix(fix(1, (1.0, 0.0, 0.0), status=warn))
    r = mon.add_truth(truth(1))
    assert r is not None and r.available


def test_lost_slots_never_negative() -> None:
    assert lost_slots(4, 2) == 2
    assert lost_slots(4, 6) == 0


def test_fix_report_for_a_frame_without_fix() -> None:
    r = FixReport.unavailable(sysid=1, frame=12, t_epoch_ps=5, members_heard=2)
    assert r.status == FixStatus.UNAVAILABLE and r.members_used == 0 and r.members_heard == 2
    assert all(math.isnan(v) for v in (*r.position, r.bias_m, r.gdop, r.residual_m))


#: the paper's frame: 100 ms, five slots of 20 ms, a 1 ms guard
TDMA = TdmaSchedule.from_ms(100.0, 20.0, 1.0, (1, 2, 3, 4, 5))


def ground(dialect: Dialect, expected: int = 2) -> tuple[GroundNode, Peers]:
    peers = Peers.layout((1, 2, 3, 4, 5), 30000, gcs=[("127.0.0.1", 30099)])
    cfg = GroundConfig(TDMA, expected, 0, 10.0, 0, "closed_form", grace_s=0.5)
    return GroundNode(cfg, dialect, peers), peers


def test_ground_routes_gcs_commands_by_target_sysid(dialect: Dialect) -> None:
    node, peers = ground(dialect)
    gcs = Encoder(dialect, 255)
    cmd = dialect.MAVLink_command_long_message(3, 1, 420, 0, 1, 0, 0, 0, 0, 0, 0)
    node.receive_datagram(gcs.encode([Other(255, cmd)]), peers.gcs, 0.0)
    assert [a for a, _ in node.datagrams_to_send()] == [peers.uav(3)]
    assert node.clients == set()  # the GCS itself is not a client
    everyone = dialect.MAVLink_command_long_message(0, 0, 420, 0, 1, 0, 0, 0, 0, 0, 0)
    other = ("127.0.0.1", 41000)
    node.receive_datagram(gcs.encode([Other(255, everyone)]), other, 0.0)
    assert sorted(a for a, _ in node.datagrams_to_send()) == sorted(peers.uavs.values())
    assert node.clients == set()  # a command routes, but only a HEARTBEAT subscribes
    node.receive_datagram(gcs.encode([Heartbeat(255)]), other, 0.0)
    assert node.clients == {other}
    nobody = dialect.MAVLink_command_long_message(9, 0, 420, 0, 1, 0, 0, 0, 0, 0, 0)
    node.receive_datagram(gcs.encode([Other(255, nobody)]), other, 0.0)
    assert node.datagrams_to_send() == []


def test_gcs_clients_are_heartbeat_senders_and_bounded(dialect: Dialect) -> None:
    """Issue 19: 200 source ports sending one datagram each made 200 permanent
    subscribers; now only a HEARTBEAT subscribes, and the oldest of more than
    MAX_CLIENTS is dropped (a HEARTBEAT renews its place)."""
    node, peers = ground(dialect)
    gcs = Encoder(dialect, 255)
    junk = dialect.MAVLink_command_long_message(9, 0, 420, 0, 1, 0, 0, 0, 0, 0, 0)
    for port in range(41000, 41200):
        node.receive_datagram(gcs.encode([Other(255, junk)]), ("127.0.0.1", port), 0.0)
    assert node.clients == set()
    for port in range(42000, 42000 + MAX_CLIENTS + 4):
        node.receive_datagram(gcs.encode([Heartbeat(255)]), ("127.0.0.1", port), 0.0)
        if port == 42000 + MAX_CLIENTS:  # the first one renews: the second is the oldest
            node.receive_datagram(gcs.encode([Heartbeat(255)]), ("127.0.0.1", 42000), 0.0)
    ports = {p for _, p in node.clients}
    assert len(ports) == MAX_CLIENTS and 42000 in ports and 42001 not in ports
    node.receive_datagram(Encoder(dialect, 2).encode([Heartbeat(2)]), peers.uav(2), 0.0)
    node.handle_timer(TDMA.frame_s)  # the GCS stream goes at the frame's end
    assert len([a for a, _ in node.datagrams_to_send()]) == 1 + MAX_CLIENTS


def test_ground_takes_a_uav_only_from_its_address_and_no_fix_before_its_frame(
    dialect: Dialect,
) -> None:
    """Issue 19: TELEMETRIC_FIX + SIM_TRUTH claiming the leader, from elsewhere or sent
    ahead of their frame, made rows; now they are counted and dropped, and a second
    fix for a frame is counted, not silently dropped."""
    node, peers = ground(dialect, expected=5)
    leader = Encoder(dialect, 1)
    close0 = (TDMA.frame_end_ps(0) + TDMA.guard_ps) / 1e12
    zero = (0.0, 0.0, 0.0)
    data = leader.encode([fix(0, zero), truth(0)])
    node.receive_datagram(data, ("127.0.0.1", 41000), close0)
    node.receive_datagram(leader.encode([fix(3, zero), truth(3)]), peers.uav(1), close0)
    assert node.take_rows() == []
    assert node.rejected == {"sysid from another address": 2, "early": 2}
    node.receive_datagram(data, peers.uav(1), close0)
    assert [r.frame for r in node.take_rows()] == [0]
    node.receive_datagram(leader.encode([fix(0, (1.0, 0.0, 0.0))]), peers.uav(1), close0 + 0.1)
    assert node.rejected["second fix for a frame"] == 1 and node.take_rows() == []


def test_ground_forwards_uav_traffic_less_truth_and_ends_on_sim_time(dialect: Dialect) -> None:
    node, peers = ground(dialect)
    encoder = Encoder(dialect, 2)
    node.receive_datagram(encoder.encode([Heartbeat(2), truth(0)]), peers.uav(2), 0.0)
    node.receive_datagram(encoder.encode([Heartbeat(2)]), peers.uav(2), 0.05)
    assert node.datagrams_to_send() == []  # the GCS stream goes once a frame, at its end
    assert node.next_timer() == pytest.approx(TDMA.frame_s)
    node.handle_timer(TDMA.frame_s)
    out = node.datagrams_to_send()
    assert [a for a, _ in out] == [peers.gcs]  # one datagram with both UAV datagrams' frames
    assert Decoder(dialect).decode(out[0][1]) == [Heartbeat(2), Heartbeat(2)]
    assert node.next_timer() == pytest.approx(10.5)
    node.handle_timer(10.4)
    assert not node.done
    node.handle_timer(10.5)
    assert node.done


def test_ground_forwards_to_every_output_and_ranging_only_when_asked(dialect: Dialect) -> None:
    outputs = [("127.0.0.1", 30099), ("127.0.0.1", 30098)]
    peers = Peers.layout((1, 2, 3, 4, 5), 30000, gcs=outputs)
    beacon = Beacon(2, 0, 1, 5_000_000, (1.0, 2.0, 3.0), 0.5)
    data = Encoder(dialect, 2).encode([Heartbeat(2), beacon, truth(0)])
    for forward, expected in ((False, [Heartbeat]), (True, [Heartbeat, Beacon, Truth])):
        cfg = GroundConfig(TDMA, 2, 0, 10.0, 0, "closed_form", forward_ranging=forward)
        node = GroundNode(cfg, dialect, peers)
        node.receive_datagram(data, peers.uav(2), 0.0)
        node.handle_timer(TDMA.frame_s)
        out = node.datagrams_to_send()
        assert [a for a, _ in out] == outputs
        assert all([type(e) for e in Decoder(dialect).decode(d)] == expected for _, d in out)
    # a command from the second output is the GCS's, not a new client's
    cmd = dialect.MAVLink_command_long_message(3, 1, 420, 0, 1, 0, 0, 0, 0, 0, 0)
    node.receive_datagram(Encoder(dialect, 255).encode([Other(255, cmd)]), outputs[1], 0.0)
    assert node.clients == set()


def test_ground_is_done_when_every_frame_has_its_row(dialect: Dialect) -> None:
    node, peers = ground(dialect, expected=2)
    leader = Encoder(dialect, 1)
    for f in (0, 1):
        node.receive_datagram(leader.encode([fix(f, (0.0, 0.0, 0.0)), truth(f)]), peers.uav(1), 1.0)
    rows = node.take_rows()
    assert [r.frame for r in rows] == [0, 1] and node.done
    # from the last member's send time (81 ms into the frame) to the row, sim s
    assert node.latency_s == pytest.approx([0.919, 0.819])
    assert np.isfinite([r.err_m for r in rows]).all()


def test_the_gcs_stream_is_packed_in_datagrams_under_the_mtu(dialect: Dialect) -> None:
    """Many UAV datagrams in a frame: whole MAVLink frames, at most 1400 bytes a datagram,
    every frame once and in order."""
    node, peers = ground(dialect)
    encoder = Encoder(dialect, 2)
    sent = []
    for k in range(60):
        data = encoder.encode([Heartbeat(2), Heartbeat(2)])
        sent.append(data)
        node.receive_datagram(data, peers.uav(2), k * 1e-3)
    node.handle_timer(TDMA.frame_s)
    out = [d for _, d in node.datagrams_to_send()]
    assert len(out) > 1 and max(map(len, out)) <= GCS_DATAGRAM_BYTES
    assert b"".join(out) == b"".join(sent)
    assert sum(len(Decoder(dialect).decode(d)) for d in out) == 120


def test_the_ground_holds_back_only_the_uavs_periodic_streams(dialect: Dialect) -> None:
    """STREAMS are the UAVs' periodic messages (emulator/node/vehicle.py); an answer goes
    at once, with what the frame held before it."""
    from emulator.node.vehicle import MSG_GPS_RAW_INT, STATUS_MESSAGES

    names = {dialect.mavlink_map[i].msgname for i in (*STATUS_MESSAGES, MSG_GPS_RAW_INT)}
    assert names == STREAMS
    node, peers = ground(dialect)
    encoder = Encoder(dialect, 2)
    node.receive_datagram(encoder.encode([Heartbeat(2)]), peers.uav(2), 0.0)
    assert node.datagrams_to_send() == []
    ack = dialect.MAVLink_command_ack_message(420, 0)
    node.receive_datagram(encoder.encode([Other(2, ack)]), peers.uav(2), 0.01)
    (out,) = node.datagrams_to_send()
    assert [type(e).__name__ for e in Decoder(dialect).decode(out[1])] == ["Heartbeat", "Other"]


def test_a_members_row_is_its_beacon_against_its_truth_in_east_north_up() -> None:
    from ground.core.monitor import member_row
    from ground.outputs.report import summarise_members

    at = (6378137.0 + 1850.0, 0.0, 0.0)  # 0 N 0 E: east is +y, north +z, up +x
    reported = (at[0] + 3.0, 1.0, -2.0)
    beacon = Beacon(3, 7, 3, 0, reported, 0.5, gnss_denied=True)
    row = member_row(beacon, Truth(3, 7, 700_000_000_000, 0.0, at, (0.0, 0.0, 0.0), 0.0))
    assert (row.frame, row.sysid, row.gnss_denied, row.t_s) == (7, 3, True, 0.7)
    assert (row.err_e_m, row.err_n_m, row.err_u_m) == pytest.approx((1.0, -2.0, 3.0), abs=1e-9)
    s = summarise_members([row])["3"]
    assert s["gnss_denied_frames"] == 1 and s["error_h_rms_gnss_m"] is None
    assert s["error_h_rms_denied_m"] == pytest.approx(5.0**0.5)
    assert s["within_3sigma_h"] == 0.0  # sqrt(5) > 3 sqrt(2) 0.5
