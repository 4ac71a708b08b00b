"""The in-memory network routes what UDP does: GCS commands, their answers, parameters."""

from __future__ import annotations

import time

import pytest

from emulator import FormationFlight, Scenario
from emulator.runtime.shells.memnet import InMemoryNetwork
from protocol.codec import Decoder, Encoder
from protocol.dialect import Dialect
from protocol.events import Event, Other
from protocol.mav import (
    FAILURE_TYPE_OFF,
    FAILURE_TYPE_OK,
    FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL,
    MAV_CMD_INJECT_FAILURE,
)
from protocol.ports import Address
from tests.helpers import MemoryRun, build

GCS_SYSID = 255


class Gcs:
    """A GCS on the in-memory network: sends what a test queues, keeps what it receives."""

    def __init__(self, dialect: Dialect) -> None:
        self.encoder = Encoder(dialect, GCS_SYSID)
        self.decoder = Decoder(dialect)
        self.done = True
        self.got: list[tuple[Address, Event]] = []
        self._out: list[tuple[Address, bytes]] = []

    def send(self, addr: Address, *msgs: object) -> None:
        self._out.append((addr, self.encoder.encode([Other(GCS_SYSID, m) for m in msgs])))

    def receive_datagram(self, data: bytes, addr: Address, now_s: float) -> None:
        self.got += [(addr, ev) for ev in self.decoder.decode(data)]

    def datagrams_to_send(self) -> list[tuple[Address, bytes]]:
        out, self._out = self._out, []
        return out

    def next_timer(self) -> float | None:
        return None

    def handle_timer(self, now_s: float) -> None:
        return

    def answers(self, kind: str, sysid: int) -> list[object]:
        return [
            ev.msg
            for _, ev in self.got
            if isinstance(ev, Other) and ev.sysid == sysid and ev.msg.get_type() == kind
        ]


def with_gcs(
    paper: Scenario, flight: FormationFlight, dialect: Dialect, duration: float = 3.0
) -> tuple[MemoryRun, Gcs]:
    run = build(paper, flight, dialect, start=0.0, duration=duration)
    gcs = Gcs(dialect)
    run.net.add(run.peers.gcs, gcs)
    return run, gcs


def test_gcs_sees_every_uav_and_no_truth(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run, gcs = with_gcs(paper, flight, dialect)
    run.net.run()
    kinds = {(ev.sysid, type(ev).__name__) for _, ev in gcs.got}
    assert {s for s, k in kinds if k == "Heartbeat"} == set(paper.sysids)
    assert {s for s, k in kinds if k == "GlobalPosition"} == set(paper.sysids)
    assert not any(k == "Truth" for _, k in kinds)  # simulation only: never forwarded
    assert {addr for addr, _ in gcs.got} == {run.peers.ground}
    assert not run.net.undelivered


def test_fault_command_through_the_ground_and_its_answer(
    paper: Scenario, flight: FormationFlight, dialect: Dialect, monkeypatch: pytest.MonkeyPatch
) -> None:
    run, gcs = with_gcs(paper, flight, dialect, duration=6.0)

    def no_waiting(_: float) -> None:  # in memory nothing waits on a clock
        raise AssertionError("the in-memory network slept")

    monkeypatch.setattr(time, "sleep", no_waiting)
    cmd = dialect.MAVLink_command_long_message(
        3, 1, MAV_CMD_INJECT_FAILURE, 0, FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, FAILURE_TYPE_OFF,
        0, 0, 0, 0, 0,
    )  # fmt: skip
    run.net.run(until_s=2.0)
    gcs.send(run.peers.ground, cmd)
    run.net.deliver()
    acks = gcs.answers("COMMAND_ACK", 3)
    assert [a.result for a in acks] == [0]  # type: ignore[attr-defined]
    assert run.uavs[3].faults.failure == FAILURE_TYPE_OFF

    def heartbeats() -> int:
        return sum(1 for _, ev in gcs.got if ev.sysid == 3 and type(ev).__name__ == "Heartbeat")

    before = heartbeats()
    run.net.run(until_s=4.0)
    # OFF silences the ranging link only: its HEARTBEATs at 2.04 and 3.04 s go on
    assert heartbeats() == before + 2
    ok = dialect.MAVLink_command_long_message(
        3, 1, MAV_CMD_INJECT_FAILURE, 0, FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, FAILURE_TYPE_OK,
        0, 0, 0, 0, 0,
    )  # fmt: skip
    gcs.send(run.peers.ground, ok)
    run.net.run()
    assert run.uavs[3].faults.failure == FAILURE_TYPE_OK
    # the summary's runtime window: from the accepted OFF to the accepted OK, sim time
    [window] = run.ground.runtime_faults.as_dicts(end_s=99.0)
    assert window["kind"] == "runtime link off" and window["sysids"] == [3]
    assert window["start_s"] == pytest.approx(2.0, abs=0.01)
    assert window["end_s"] == pytest.approx(4.0, abs=0.01)
    rows = sorted(run.ground.take_rows(), key=lambda r: r.frame)
    heard = {r.frame: r.members_heard for r in rows}
    assert all(heard[f] == 4 for f in range(0, 19))  # before the command
    assert all(heard[f] == 3 for f in range(22, 39))  # member 3 off
    assert all(heard[f] == 4 for f in range(42, 59))  # cleared
    assert run.net.now_s > 5.9  # the whole 6 s flown (its last timer at 5.98 s), without a sleep


def test_parameters_over_the_ground_by_target_and_broadcast(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run, gcs = with_gcs(paper, flight, dialect)
    run.net.run(until_s=1.0)
    gcs.send(run.peers.ground, dialect.MAVLink_param_request_list_message(2, 1))
    run.net.deliver()
    names = {m.param_id for m in gcs.answers("PARAM_VALUE", 2)}  # type: ignore[attr-defined]
    assert names == {"SIM_CLK_PPM", "SIM_CLK_STEP", "SIM_JAM_LOSS", "SIM_JAM_NOISE", "SIM_NAV_K"}
    gcs.send(run.peers.ground, dialect.MAVLink_param_set_message(0, 1, b"SIM_JAM_LOSS", 0.5, 9))
    run.net.deliver()
    assert all(n.faults.loss == 0.5 for n in run.uavs.values())  # target 0: every UAV
    echoed = {s for s in paper.sysids if gcs.answers("PARAM_VALUE", s)}
    assert echoed == set(paper.sysids)


def test_a_client_other_than_the_gcs_gets_answers_and_the_stream(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run, gcs = with_gcs(paper, flight, dialect)
    client = Gcs(dialect)
    client_addr = ("127.0.0.1", 40000)
    run.net.add(client_addr, client)
    run.net.run(until_s=1.0)
    # a GCS says it is one with a HEARTBEAT (type GCS, no autopilot): then it gets the stream
    client.send(run.peers.ground, dialect.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    client.send(run.peers.ground, dialect.MAVLink_param_request_read_message(4, 1, b"", 2))
    run.net.deliver()
    assert [m.param_id for m in client.answers("PARAM_VALUE", 4)] == ["SIM_JAM_LOSS"]  # type: ignore[attr-defined]
    assert client_addr in run.ground.clients
    run.net.run()
    assert any(type(ev).__name__ == "Heartbeat" for _, ev in client.got)
    # the ground forwards every UAV message, answers included, to the GCS and every client
    assert len(gcs.answers("PARAM_VALUE", 4)) == 1


def test_direct_command_answers_the_sender_address(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run, _gcs = with_gcs(paper, flight, dialect)
    client = Gcs(dialect)
    run.net.add(("127.0.0.1", 40001), client)
    client.send(
        run.peers.uav(5), dialect.MAVLink_param_request_read_message(5, 1, b"SIM_NAV_K", -1)
    )
    run.net.deliver()
    [(src, ev)] = client.got
    assert src == run.peers.uav(5) and isinstance(ev, Other)


def test_undeliverable_datagrams_are_counted_not_raised(dialect: Dialect) -> None:
    net = InMemoryNetwork()
    net.send(("127.0.0.1", 1), ("127.0.0.1", 2), b"x")
    assert net.undelivered == {("127.0.0.1", 2): 1}
    with pytest.raises(ValueError, match="already taken"):
        gcs = Gcs(dialect)
        net.add(("127.0.0.1", 3), gcs)
        net.add(("127.0.0.1", 3), gcs)


def test_a_gcs_sees_healthy_vehicles(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    """Every UAV: HEARTBEAT with the formation mode, ATTITUDE, VFR_HUD, SYS_STATUS once a
    second; the leader: GPS_RAW_INT with each fix (3D, its sigma as h_acc). Commands the
    UAVs do not know: UNSUPPORTED; AUTOPILOT_VERSION on request; FTP: a NAK at once."""
    from protocol.mav import CUSTOM_MODE_FORMATION, HEARTBEAT_BASE_MODE

    run, gcs = with_gcs(paper, flight, dialect, duration=3.0)
    run.net.run(until_s=2.5)
    for sysid in paper.sysids:
        assert {"ATTITUDE", "VFR_HUD", "SYS_STATUS"} <= {
            ev.msg.get_type() for _, ev in gcs.got if isinstance(ev, Other) and ev.sysid == sysid
        }
        hud = gcs.answers("VFR_HUD", sysid)[-1]
        assert hud.groundspeed == pytest.approx(86.1, abs=0.5)  # type: ignore[attr-defined]
        assert 80 < hud.heading < 120  # type: ignore[attr-defined]  # eastward from Sliac
        att = gcs.answers("ATTITUDE", sysid)[-1]
        assert abs(att.roll) < 0.01  # type: ignore[attr-defined]  # the straight leg: wings level
    beats = [ev for _, ev in gcs.got if type(ev).__name__ == "Heartbeat"]
    assert beats
    gps = gcs.answers("GPS_RAW_INT", 1)
    assert len(gps) >= 20 and all(g.fix_type == 3 for g in gps[5:])  # type: ignore[attr-defined]
    assert all(g.satellites_visible == 0 for g in gps)  # type: ignore[attr-defined]
    assert 47.0e7 < gps[-1].lat < 49.0e7  # type: ignore[attr-defined]
    # the DOPs as eph / epv; the covariance as h_acc / v_acc (mm): defined, not "unknown"
    last = gps[-1]
    assert 0 < last.eph < 65535 and 0 < last.epv < 65535  # type: ignore[attr-defined]
    assert last.h_acc > 0 and last.v_acc > 0  # type: ignore[attr-defined]
    unknown = dialect.MAVLink_command_long_message(2, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)
    request = dialect.MAVLink_command_long_message(2, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
    ftp = dialect.MAVLink_file_transfer_protocol_message(0, 2, 1, [7, 0, 0, 4] + [0] * 247)
    gcs.send(run.peers.ground, unknown, request, ftp)
    run.net.deliver()
    acks = {a.command: a.result for a in gcs.answers("COMMAND_ACK", 2)}  # type: ignore[attr-defined]
    assert acks == {400: 3, 512: 0}  # UNSUPPORTED, ACCEPTED
    assert gcs.answers("AUTOPILOT_VERSION", 2)
    (nak,) = gcs.answers("FILE_TRANSFER_PROTOCOL", 2)
    payload = bytes(nak.payload)  # type: ignore[attr-defined]
    assert payload[3] == 129 and payload[5] == 4 and payload[12] == 10  # NAK, FileNotFound
    assert int.from_bytes(payload[0:2], "little") == 8
    # ending the session MAVProxy opened: ACKed (there is none to end), not refused
    end = dialect.MAVLink_file_transfer_protocol_message(0, 2, 1, [8, 0, 0, 1] + [0] * 247)
    gcs.send(run.peers.ground, end)
    run.net.deliver()
    ack = bytes(gcs.answers("FILE_TRANSFER_PROTOCOL", 2)[-1].payload)  # type: ignore[attr-defined]
    assert (ack[3], ack[4], ack[5]) == (128, 0, 1)  # ACK, no data, to TerminateSession
    # the heartbeat's mode, as a GCS decodes it
    raw = Encoder(dialect, 2).encode([beats[0]])
    hb = dialect.MAVLink(None).parse_buffer(raw)[0]
    assert (hb.base_mode, hb.custom_mode) == (HEARTBEAT_BASE_MODE, CUSTOM_MODE_FORMATION)
    from pymavlink import mavutil

    assert mavutil.mode_string_v10(hb) == "AUTO"  # what MAVProxy and mavutil show
    status = gcs.answers("SYS_STATUS", 2)[-1]
    # no fence, and no breach: a tool reading the health bit alone sees it healthy
    assert status.onboard_control_sensors_health & (1 << 20)  # type: ignore[attr-defined]
    assert not status.onboard_control_sensors_present & (1 << 20)  # type: ignore[attr-defined]


def test_a_gcs_sets_and_reads_message_intervals(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    """SET_MESSAGE_INTERVAL changes a stream in whole frames, -1 stops it, 0 restores it;
    GET and the MESSAGE_INTERVAL answer report the interval granted; the TDMA payload
    and streams a UAV does not send are DENIED."""
    run, gcs = with_gcs(paper, flight, dialect, duration=6.0)
    run.net.run(until_s=0.5)

    def command(sysid: int, cmd: int, msg_id: float, interval: float = 0.0) -> tuple[int, int]:
        gcs.got.clear()
        gcs.send(run.peers.ground, dialect.MAVLink_command_long_message(
            sysid, 1, cmd, 0, msg_id, interval, 0, 0, 0, 0, 0))  # fmt: skip
        run.net.deliver()
        (ack,) = gcs.answers("COMMAND_ACK", sysid)
        got = gcs.answers("MESSAGE_INTERVAL", sysid)
        return ack.result, got[0].interval_us if got else None  # type: ignore[attr-defined,return-value]

    def counted(seconds: float) -> dict[tuple[int, str], int]:
        gcs.got.clear()
        run.net.run(until_s=run.net.now_s + seconds)
        out: dict[tuple[int, str], int] = {}
        for _, ev in gcs.got:
            if isinstance(ev, Other):
                key = (ev.sysid, ev.msg.get_type())
                out[key] = out.get(key, 0) + 1
        return out

    assert command(2, 511, 30, 100_000) == (0, 100_000)  # ATTITUDE at 10 Hz
    assert command(2, 511, 74, -1) == (0, -1)  # VFR_HUD off
    assert command(1, 511, 24, 480_000) == (0, 500_000)  # GPS_RAW_INT: 5 frames granted
    assert command(2, 510, 33) == (0, 100_000)  # GLOBAL_POSITION_INT: every slot
    assert command(2, 511, 33, 1_000_000) == (2, None)  # the TDMA payload: DENIED
    assert command(2, 511, 999, 1_000_000) == (2, None)  # not streamed: DENIED
    assert command(2, 510, 999) == (2, None)
    n = counted(2.0)
    assert n[(2, "ATTITUDE")] == 20 and (2, "VFR_HUD") not in n
    assert n[(3, "ATTITUDE")] == 2 and n[(3, "VFR_HUD")] == 2  # the others unchanged
    assert 3 <= n[(1, "GPS_RAW_INT")] <= 4  # 2 Hz (the fixes lag their frames)
    assert command(2, 511, 30, 0) == (0, 1_000_000)  # the default again
    assert command(2, 510, 74) == (0, -1)
    assert counted(2.0)[(2, "ATTITUDE")] == 2
