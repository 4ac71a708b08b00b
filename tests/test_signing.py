"""MAVLink 2 signing: forged, unsigned and replayed frames are rejected and counted."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from emulator import FormationFlight, Scenario
from emulator.node import make_node
from emulator.runtime.shells.memnet import InMemoryNetwork
from ground.outputs.report import digest
from protocol.codec import Decoder, Encoder
from protocol.dialect import Dialect
from protocol.events import Beacon, Heartbeat, Other, Truth
from protocol.signing import Signing, load_key, timestamp_10us
from protocol.status import FixStatus
from tests.helpers import MemoryRun, build

KEY = Signing(hashlib.sha256(b"formation").digest())
ATTACKER = ("127.0.0.1", 45000)


def signed_run(
    paper: Scenario, flight: FormationFlight, dialect: Dialect, signing: Signing | None
) -> MemoryRun:
    """The helpers' run with every node signing (and checking) with ``signing``."""
    run = build(paper, flight, dialect, start=100.0, duration=6.0)
    if signing is None:
        return run
    net = InMemoryNetwork()
    for sysid, node in run.uavs.items():
        signed = make_node(node.config, flight, dialect, run.peers, signing)
        run.uavs[sysid] = signed
        net.add(run.peers.uav(sysid), signed)
    from ground.core.node import GroundNode

    run.ground = GroundNode(run.ground.config, dialect, run.peers, signing)
    net.add(run.peers.ground, run.ground)
    run.net = net
    return run


def spoof(run: MemoryRun, dialect: Dialect, frame: int, signing: Signing | None) -> None:
    """A beacon for member 3 in its slot, 500 m off, with its truth sidecar, from
    member 3's own address (on the radio a source is whatever the sender says)."""
    p = (3979211.0 + 500.0, 1417818.0, 4765177.0)
    t_ps = frame * 10**11 + 41 * 10**9
    data = Encoder(dialect, 3, signing=signing).encode(
        [Beacon(3, frame, 2, t_ps, p, 0.0), Truth(3, frame, t_ps, 0.0, p, (0, 0, 0), 0.0)]
    )
    run.net.send(run.peers.uav(3), run.peers.uav(1), data)


def fly_spoofed(
    paper: Scenario,
    flight: FormationFlight,
    dialect: Dialect,
    run_key: Signing | None,
    spoofer_key: Signing | None,
) -> MemoryRun:
    run = signed_run(paper, flight, dialect, run_key)
    frame = -1
    run.spoofed = 0  # type: ignore[attr-defined]
    while run.net.step():
        now = int(run.net.now_s / 0.1)
        if now != frame:
            frame = now
            spoof(run, dialect, frame, spoofer_key)
            run.spoofed += 1  # type: ignore[attr-defined]
    run.rows = sorted(run.ground.take_rows(), key=lambda r: r.frame)
    return run


_CLEAN: dict[tuple[int, int, int], str] = {}


def clean(paper: Scenario, flight: FormationFlight, dialect: Dialect) -> str:
    """The digest of the clean run (flown once per session: the inputs are session fixtures)."""
    key = (id(paper), id(flight), id(dialect))
    if key not in _CLEAN:
        _CLEAN[key] = _clean(paper, flight, dialect)
    return _CLEAN[key]


def _clean(paper: Scenario, flight: FormationFlight, dialect: Dialect) -> str:
    run = signed_run(paper, flight, dialect, KEY)
    run.net.run()
    return digest(run.ground.take_rows())


def test_signing_keeps_the_digest(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    plain = build(paper, flight, dialect, start=100.0, duration=6.0)
    plain.net.run()
    assert clean(paper, flight, dialect) == digest(plain.ground.take_rows())


def test_without_signing_a_spoofer_spoils_every_frame(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run = fly_spoofed(paper, flight, dialect, None, None)
    suspect = [r for r in run.rows if r.status & FixStatus.SUSPECT]
    assert len(suspect) == len(run.rows) == 60  # every frame contested: no fix trusted


@pytest.mark.parametrize("spoofer", ["unsigned", "wrong key"])
def test_with_signing_every_forged_frame_is_rejected(
    paper: Scenario, flight: FormationFlight, dialect: Dialect, spoofer: str
) -> None:
    key = None if spoofer == "unsigned" else Signing(hashlib.sha256(b"guess").digest(), 0, 10**12)
    run = fly_spoofed(paper, flight, dialect, KEY, key)
    assert all(r.available for r in run.rows) and len(run.rows) == 60
    assert digest(run.rows) == clean(paper, flight, dialect)
    rejected = run.leader.decoder.stats.rejected
    reason = "unsigned" if spoofer == "unsigned" else "bad signature or replay"
    assert rejected[reason] == 2 * run.spoofed  # type: ignore[attr-defined]


def test_a_replayed_genuine_datagram_is_rejected(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run = signed_run(paper, flight, dialect, KEY)
    captured: list[bytes] = []
    member = run.uavs[3]
    original = member.datagrams_to_send

    def tap() -> list[tuple[tuple[str, int], bytes]]:
        out = original()
        captured.extend(d for a, d in out if a == run.peers.uav(1))
        return out

    member.datagrams_to_send = tap  # type: ignore[method-assign]
    run.net.run(until_s=102.0)
    assert captured
    frames = sum(len(Decoder(dialect, signing=KEY).decode(d)) for d in captured[:5])
    for data in captured[:5]:
        run.net.send(ATTACKER, run.peers.uav(1), data)  # the same bytes, later
    assert run.leader.decoder.stats.rejected["bad signature or replay"] == frames >= 15


def test_a_gcs_with_the_key_commands_and_one_without_is_refused(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run = signed_run(paper, flight, dialect, KEY)
    run.net.run(until_s=101.0)
    answers = Decoder(dialect, signing=KEY)
    got: list[object] = []

    class Gcs:
        done = True

        def receive_datagram(self, data: bytes, addr: object, now_s: float) -> None:
            got.extend(ev.msg for ev in answers.decode(data) if isinstance(ev, Other))

        def datagrams_to_send(self) -> list[tuple[tuple[str, int], bytes]]:
            return []

        def next_timer(self) -> None:
            return None

        def handle_timer(self, now_s: float) -> None:
            return

    run.net.add(run.peers.gcs, Gcs())
    ask = dialect.MAVLink_param_request_read_message(2, 1, b"SIM_NAV_K", -1)
    k = run.uavs[2].commands.value("SIM_NAV_K")
    set_k = dialect.MAVLink_param_set_message(2, 1, b"SIM_NAV_K", k + 9.0, 9)
    inject = dialect.MAVLink_command_long_message(2, 1, 420, 0, 1, 0, 0, 0, 0, 0, 0)
    mission = dialect.MAVLink_mission_clear_all_message(2, 1, 0)
    for msg in (ask, set_k, inject, mission):
        unsigned = Encoder(dialect, 255).encode([Other(255, msg)])
        run.net.send(run.peers.gcs, run.peers.ground, unsigned)
    # without the key a GCS reads: its PARAM_SET is answered with the value unchanged,
    # its command DENIED, anything else not taken at all
    answers_of = [
        (m.get_type(), getattr(m, "param_value", getattr(m, "result", None))) for m in got
    ]  # type: ignore[attr-defined]
    assert answers_of == [
        ("PARAM_VALUE", pytest.approx(k)),
        ("PARAM_VALUE", pytest.approx(k)),
        ("COMMAND_ACK", 2),  # MAV_RESULT_DENIED
    ]
    assert run.uavs[2].commands.value("SIM_NAV_K") == k
    assert run.uavs[2].rejected["unsigned command"] == 2
    assert run.ground.decoder.stats.rejected["unsigned"] == 1  # the MISSION_CLEAR_ALL
    got.clear()
    signed = Encoder(dialect, 255, signing=KEY).encode([Other(255, set_k)])
    run.net.send(run.peers.gcs, run.peers.ground, signed)
    assert [m.get_type() for m in got] == ["PARAM_VALUE"]  # type: ignore[attr-defined]
    assert run.uavs[2].commands.value("SIM_NAV_K") == pytest.approx(k + 9.0)


def test_key_files(tmp_path: Path) -> None:
    hexkey = tmp_path / "k.hex"
    hexkey.write_text("00" * 31 + "ff\n")
    assert load_key(hexkey) == bytes(31) + b"\xff"
    phrase = tmp_path / "k.txt"
    phrase.write_text("formation\n")
    assert load_key(phrase) == hashlib.sha256(b"formation").digest()
    with pytest.raises(ValueError, match="empty"):
        (tmp_path / "e").write_text("  \n")
        load_key(tmp_path / "e")
    with pytest.raises(ValueError, match="No such file"):
        load_key(tmp_path / "missing")
    assert timestamp_10us(1_420_070_401.0) == 100_000


def test_unsigned_heartbeat_is_not_accepted_by_a_signing_node(dialect: Dialect) -> None:
    dec = Decoder(dialect, signing=KEY, run_sysids=frozenset({1, 2, 3, 4, 5}))
    assert dec.decode(Encoder(dialect, 2).encode([Heartbeat(2)])) == []
    # a GCS's (sysid 255) may come unsigned: it only subscribes to the stream
    (gcs,) = dec.decode(Encoder(dialect, 255).encode([Heartbeat(255)]))
    assert gcs == Heartbeat(255) and isinstance(gcs, Heartbeat) and gcs.unsigned
    assert dec.decode(Encoder(dialect, 2, signing=KEY).encode([Heartbeat(2)])) == [Heartbeat(2)]


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_over_udp_a_mavutil_gcs_with_the_key_commands(tmp_path: Path) -> None:
    """pymavlink's own signing (setup_signing) against a signed run over loopback."""
    import threading
    import time

    from pymavlink import mavutil

    from emulator.cli import main
    from protocol.ports import ground_port
    from tests.conftest import free_base_port, gcs_port

    key_file = tmp_path / "key.txt"
    key_file.write_text("formation\n")
    key = load_key(key_file)
    base = free_base_port()
    signed = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port(base)}", source_system=255)
    result: list[int] = []
    argv = ["up", "--run-dir", str(tmp_path / "run"), "--base-port", str(base), "--no-progress"]
    argv += ["--gcs", f"127.0.0.1:{gcs_port(base)}", "--duration", "20", "--speedup", "2"]
    argv += ["--signing-key", str(key_file)]
    thread = threading.Thread(target=lambda: result.append(main(argv)), daemon=True)
    thread.start()
    try:
        # mavutil switches to MAVLink 2 (a new parser) on the first frame: sign after it
        assert signed.recv_match(type="HEARTBEAT", blocking=True, timeout=60.0) is not None
        signed.setup_signing(key, sign_outgoing=True)
        hb = signed.recv_match(type="HEARTBEAT", blocking=True, timeout=10.0)
        assert hb is not None and hb.get_signed()  # the stream is signed
        # a client without the key, on its own port, straight to the ground: it may not
        # steer (its PARAM_SET changes nothing), nor send anything but reads; never
        # having sent a HEARTBEAT it gets no stream either
        ground = f"udpout:127.0.0.1:{ground_port(base)}"
        intruder = mavutil.mavlink_connection(ground, source_system=250)
        intruder.mav.param_set_send(2, 1, b"SIM_NAV_K", 9.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        intruder.mav.mission_clear_all_send(2, 1)
        time.sleep(0.5)
        signed.mav.param_request_read_send(2, 1, b"SIM_NAV_K", -1)
        deadline, answers = time.time() + 10.0, []
        while time.time() < deadline and len(answers) < 2:
            msg = signed.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if msg is not None and msg.get_srcSystem() == 2:
                answers.append(msg)
        assert [a.param_id for a in answers] == ["SIM_NAV_K"] * 2
        assert all(a.param_value != 9.0 for a in answers)  # the set answered unchanged
        assert intruder.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0) is None
        intruder.close()
    finally:
        thread.join(timeout=120.0)
        signed.close()
    assert result == [0]
    import json

    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["availability"] == 1.0 and summary["rejected"]["unsigned"] >= 1
    assert summary["processes"]["uav2"]["rejected"]["unsigned command"] == 1


def test_a_process_restarted_70_s_in_takes_the_others_streams(dialect: Dialect) -> None:
    """Issue 19: a leader restarted 70 s into a signed run refused every frame (its
    peers' timestamps had grown by one a frame from their start, more than the
    standard's minute behind its own). Timestamps that follow the wall clock are
    taken as new streams by a decoder started now."""
    start = timestamp_10us(1.79e9)
    later = start + 70 * 100_000  # 70 s on
    wall = {"now": start}
    member = Encoder(dialect, 3, signing=Signing(KEY.key, 0, start, lambda: wall["now"]))
    frozen = Encoder(dialect, 4, signing=Signing(KEY.key, 0, start))  # the old way
    for _ in range(700):  # 70 s of beacons at 10 Hz
        member.encode([Heartbeat(3)])
        frozen.encode([Heartbeat(4)])
    wall["now"] = later
    restarted = Decoder(dialect, signing=Signing(KEY.key, 0, later), run_sysids=frozenset({3, 4}))
    assert restarted.decode(member.encode([Heartbeat(3)])) == [Heartbeat(3)]
    assert restarted.decode(frozen.encode([Heartbeat(4)])) == []
    assert restarted.stats.rejected["bad signature or replay"] == 1
