"""Hostile input on the in-memory network: it never crashes, hangs or silently moves a fix.

Every datagram is decoded with a valid CRC or counted malformed; only the
scenario's members are used; a contested slot makes its frame suspect;
impossible values are rejected at decode; the ground joins only the leader's
frames of this run.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from emulator import FormationFlight, Scenario
from ground.outputs.report import digest, summarise
from protocol.codec import Encoder
from protocol.dialect import Dialect
from protocol.events import Beacon, FixReport, Truth
from protocol.status import FixStatus
from tests.helpers import MemoryRun, build

ATTACKER = ("127.0.0.1", 45000)
START, DURATION = 100.0, 6.0


_CLEAN: dict[tuple[int, int, int], str] = {}


def clean_digest(paper: Scenario, flight: FormationFlight, dialect: Dialect) -> str:
    """The digest of the clean run (flown once per session: the inputs are session fixtures)."""
    key = (id(paper), id(flight), id(dialect))
    if key not in _CLEAN:
        _CLEAN[key] = _clean_digest(paper, flight, dialect)
    return _CLEAN[key]


def _clean_digest(paper: Scenario, flight: FormationFlight, dialect: Dialect) -> str:
    run = build(paper, flight, dialect, start=START, duration=DURATION)
    run.net.run()
    return digest(run.ground.take_rows())


def run_with(
    paper: Scenario,
    flight: FormationFlight,
    dialect: Dialect,
    attack: Callable[[MemoryRun, int], None],
) -> tuple[MemoryRun, int]:
    """Step the run, calling ``attack(run, frame)`` once at the start of every frame."""
    run = build(paper, flight, dialect, start=START, duration=DURATION)
    frame, attacks = -1, 0
    while run.net.step():
        now_frame = int(run.net.now_s / 0.1)
        if now_frame != frame:
            frame = now_frame
            attack(run, frame)
            attacks += 1
    run.rows = sorted(run.ground.take_rows(), key=lambda r: r.frame)
    return run, attacks


def test_random_truncated_and_bit_flipped_datagrams(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    rng = np.random.default_rng(5)
    good = Encoder(dialect, 3).encode([Beacon(3, 1000, 2, 10**14, (3.98e6, 1.42e6, 4.76e6), 0.0)])
    sent: dict[str, int] = {"leader": 0, "member": 0, "ground": 0}

    def attack(run: MemoryRun, frame: int) -> None:
        targets = {
            "leader": run.peers.uav(1),
            "member": run.peers.uav(4),
            "ground": run.peers.ground,
        }
        for _ in range(30):
            kind = rng.integers(3)
            if kind == 0:
                data = rng.bytes(int(rng.integers(1, 300)))
            elif kind == 1:
                data = good[: int(rng.integers(1, len(good)))]
            else:
                flipped = bytearray(good)
                flipped[int(rng.integers(len(good)))] ^= 1 << int(rng.integers(8))
                data = bytes(flipped)
            name = ("leader", "member", "ground")[int(rng.integers(3))]
            run.net.send(ATTACKER, targets[name], data)
            sent[name] += 1

    run, _attacks = run_with(paper, flight, dialect, attack)
    assert digest(run.rows) == clean_digest(paper, flight, dialect)
    # every hostile datagram is counted: none decodes (a CRC catches any single bit flip,
    # a flipped message id is an unknown message, a cut frame is incomplete)
    nodes = {"leader": run.uavs[1], "member": run.uavs[4], "ground": run.ground}
    for name, node in nodes.items():
        assert node.decoder.stats.malformed == sent[name] > 500, name
    assert run.ground.decoder.stats.rejected["unknown message id"] > 0
    # so nothing unknown or corrupt reached the GCS stream: only the UAVs' own frames
    assert all(r.available for r in run.rows)


def test_foreign_sysids_are_never_used(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    def attack(run: MemoryRun, frame: int) -> None:
        for sysid in (6, 7, 8, 9):
            enc = Encoder(dialect, sysid)
            p = (3979461.0 + 500.0, 1418527.0, 4764761.0)
            t_ps = (frame + 1) * 10**11 + 10**9
            data = enc.encode(
                [
                    Beacon(sysid, frame + 1, 1, t_ps, p, 0.0),
                    Truth(sysid, frame + 1, t_ps, 0.0, p, (0, 0, 0), 0.0),
                ]
            )
            run.net.send(ATTACKER, run.peers.uav(1), data)

    run, attacks = run_with(paper, flight, dialect, attack)
    assert digest(run.rows) == clean_digest(paper, flight, dialect)
    assert run.leader.rejected["not a member of the scenario"] == 4 * 2 * attacks
    assert all(r.available for r in run.rows)


def test_a_forged_beacon_in_a_members_slot_makes_the_frame_suspect(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    forged_frames = set(range(1005, 1015))

    def attack(run: MemoryRun, frame: int) -> None:
        if frame in forged_frames:
            p = (3979211.0 + 500.0, 1417818.0, 4765177.0)
            t_ps = frame * 10**11 + 2 * 20 * 10**9 + 10**9
            data = Encoder(dialect, 3).encode(
                [Beacon(3, frame, 2, t_ps, p, 0.0), Truth(3, frame, t_ps, 0.0, p, (0, 0, 0), 0.0)]
            )
            run.net.send(run.peers.uav(3), run.peers.uav(1), data)  # its address, spoofed

    run, _attacks = run_with(paper, flight, dialect, attack)
    suspect = {r.frame for r in run.rows if r.status & FixStatus.SUSPECT}
    assert suspect == forged_frames
    assert not any(r.available for r in run.rows if r.frame in forged_frames)
    assert all(r.available for r in run.rows if r.frame not in forged_frames)
    assert run.leader.suspect_frames == len(forged_frames)
    moved = [r.err_m for r in run.rows if r.available]
    assert max(moved) < 0.05  # no frame's fix used the forged anchor
    # a contested slot was heard: SUSPECT frames are counted apart, no slot is lost
    # (before: lost_slots 1 a frame, and the leader's refusals out of the summary)
    s = summarise(
        run.rows, expected_frames=60, members=4, seed=0, method="closed_form", first_frame=1000
    )
    assert s["lost_slots"] == 0 and s["suspect_frames"] == len(forged_frames)
    assert run.leader.rejected["contested slot"] >= len(forged_frames)


@pytest.mark.parametrize("bad", ["nan position", "nan fraction", "t_tx 2^64-1"])
def test_impossible_values_are_rejected_at_decode(
    paper: Scenario, flight: FormationFlight, dialect: Dialect, bad: str
) -> None:
    nan = float("nan")

    def attack(run: MemoryRun, frame: int) -> None:
        t_ps = (frame + 1) * 10**11 + 41 * 10**9
        p = (3979211.0, 1417818.0, 4765177.0)
        ev = {
            "nan position": Beacon(3, frame + 1, 2, t_ps, (nan, p[1], p[2]), 0.0),
            "nan fraction": Truth(3, frame + 1, t_ps, nan, p, (0.0, 0.0, 0.0), 0.0),
            "t_tx 2^64-1": Beacon(3, frame + 1, 2, 2**64 - 1, p, 0.0),
        }[bad]
        run.net.send(ATTACKER, run.peers.uav(1), Encoder(dialect, 3).encode([ev]))

    run, attacks = run_with(paper, flight, dialect, attack)
    assert len(run.rows) == 60 and all(r.available for r in run.rows)
    assert sum(run.leader.decoder.stats.rejected.values()) == attacks
    assert digest(run.rows) == clean_digest(paper, flight, dialect)


def test_forged_fix_reports_outside_the_run_are_refused(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    def attack(run: MemoryRun, frame: int) -> None:
        forged = Encoder(dialect, 1).encode([FixReport.unavailable(1, 500_000 + frame, 0, 4)])
        run.net.send(ATTACKER, run.peers.ground, forged)
        run.net.send(run.peers.uav(1), run.peers.ground, forged)  # the leader's, spoofed

    run, attacks = run_with(paper, flight, dialect, attack)
    assert len(run.rows) == 60 and {r.frame for r in run.rows} == set(range(1000, 1060))
    assert run.ground.rejected["frame outside the run"] == attacks
    assert run.ground.rejected["sysid from another address"] == attacks
    assert digest(run.rows) == clean_digest(paper, flight, dialect)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_over_udp_a_flood_changes_nothing_and_is_counted(  # noqa: PLR0915 - one scene
    tmp_path: Path, dialect: Dialect
) -> None:
    """Random, cut and bit-flipped datagrams, foreign beacons and forged fixes on loopback."""
    import json
    import re
    import socket
    import threading
    import time

    from emulator.cli import main
    from protocol.ports import ground_port, uav_port
    from tests.conftest import free_base_port, gcs_port

    def run(name: str, flood: bool) -> dict[str, object]:
        base = free_base_port()
        argv = ["up", "--run-dir", str(tmp_path / name), "--base-port", str(base)]
        argv += ["--gcs", f"127.0.0.1:{gcs_port(base)}", "--no-progress", "--seed", "7"]
        # unsigned: what the address binding and the checks at decode stop (signing
        # would refuse every forgery as unsigned first: test_signing.py)
        argv += ["--duration", "20", "--speedup", "4", "--no-signing"]
        stop = threading.Event()
        sent = {"n": 0}

        def attack() -> None:
            rng = np.random.default_rng(3)
            good = Encoder(dialect, 3).encode(
                [Beacon(3, 10, 2, 10**12, (3.98e6, 1.42e6, 4.76e6), 0.0)]
            )
            foreign = Encoder(dialect, 8).encode(
                [Beacon(8, 10, 1, 10**12, (3.98e6, 1.42e6, 4.76e6), 0.0)]
            )
            forged = Encoder(dialect, 1).encode([FixReport.unavailable(1, 500_000, 0, 4)])
            targets = [
                ("127.0.0.1", uav_port(base, 1)),
                ("127.0.0.1", uav_port(base, 4)),
                ("127.0.0.1", ground_port(base)),
            ]
            epoch = tmp_path / name / "sync" / "epoch"
            while not epoch.exists() and not stop.is_set():
                time.sleep(0.05)
            time.sleep(0.6)  # the run is under way
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                while not stop.is_set() and sent["n"] < 20_000:
                    pick = int(rng.integers(5))
                    if pick == 0:
                        data = rng.bytes(int(rng.integers(1, 300)))
                    elif pick == 1:
                        data = good[: int(rng.integers(1, len(good)))]
                    elif pick == 2:
                        flipped = bytearray(good)
                        flipped[int(rng.integers(len(good)))] ^= 1 << int(rng.integers(8))
                        data = bytes(flipped)
                    else:
                        data = foreign if pick == 3 else forged
                    s.sendto(data, targets[sent["n"] % 3])
                    sent["n"] += 1
                    if sent["n"] % 50 == 0:
                        time.sleep(0.0125)  # about 4000 a second, for the run's 5 s

        flooder = threading.Thread(target=attack, daemon=True)
        if flood:
            flooder.start()
        try:
            assert main(argv) == 0
        finally:
            stop.set()
            if flood:
                flooder.join(timeout=10.0)
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        summary["sent"] = sent["n"]
        leader_log = (tmp_path / name / "logs" / "uav1.log").read_text()
        summary["leader_malformed"] = int(re.search(r"malformed (\d+)", leader_log).group(1))  # type: ignore[union-attr]
        return summary

    clean = run("clean", flood=False)
    flooded = run("flooded", flood=True)
    assert flooded["digest"] == clean["digest"]
    assert flooded["availability"] == 1.0 and flooded["lost_slots"] == 0
    assert int(flooded["sent"]) > 5_000  # type: ignore[call-overload]
    assert int(flooded["malformed_datagrams"]) > 0 and flooded["leader_malformed"] > 0  # type: ignore[call-overload]
    rejected = flooded["rejected"]
    # the forged fixes come from the attacker's port, not the leader's
    assert isinstance(rejected, dict) and rejected["sysid from another address"] > 0


class _Recorder:
    """Every datagram a member sent the leader in a clean run, with its sim time."""

    def __init__(self, paper: Scenario, flight: FormationFlight, dialect: Dialect) -> None:
        run = build(paper, flight, dialect, start=START, duration=DURATION)
        leader = run.peers.uav(paper.leader.sysid)
        self.sent: list[tuple[float, int, bytes]] = []
        deliver = run.net._deliver_one

        def tap(src: tuple[str, int], dest: tuple[str, int], data: bytes) -> bool:
            if dest == leader and src in run.peers.uavs.values():
                sysid = next(s for s, a in run.peers.uavs.items() if a == src)
                self.sent.append((run.net.now_s, sysid, data))
            return deliver(src, dest, data)

        run.net._deliver_one = tap  # type: ignore[method-assign]
        run.net.run()
        self.digest = digest(run.ground.take_rows())


def _forged(dialect: Dialect, sysid: int, data: bytes, shift_m: float) -> bytes:
    """A member's datagram as an attacker who heard it forges it: the same beacon and
    sidecar, its reported position ``shift_m`` off (unsigned, so it decodes)."""
    from protocol.codec import Decoder

    events = [e for e in Decoder(dialect).decode(data) if isinstance(e, Beacon | Truth)]
    out = [
        e.__class__(**{**e.__dict__, "position": (e.position[0] + shift_m, *e.position[1:])})
        if isinstance(e, Beacon)
        else e
        for e in events
    ]
    return Encoder(dialect, sysid).encode(out)


def _replay_ahead(
    paper: Scenario,
    flight: FormationFlight,
    dialect: Dialect,
    frames_ahead: float,
    *,
    members: set[int],
    spoofed: bool,
) -> tuple[MemoryRun, int]:
    """The run with every recorded beacon of ``members`` forged 500 m off and sent
    ``frames_ahead`` frames before the real one, from the member's address or not."""
    rec = _Recorder(paper, flight, dialect)
    plan = sorted(
        (t - frames_ahead * 0.1, sysid, _forged(dialect, sysid, data, 500.0))
        for t, sysid, data in rec.sent
        if sysid in members
    )
    run = build(paper, flight, dialect, start=START, duration=DURATION)
    for t, sysid, data in plan:
        run.net.run(until_s=t)
        src = run.peers.uav(sysid) if spoofed else ATTACKER
        run.net.send(src, run.peers.uav(paper.leader.sysid), data)
    run.net.run()
    run.rows = sorted(run.ground.take_rows(), key=lambda r: r.frame)
    return run, len(plan)


MEMBERS = {2, 3, 4, 5}


def test_beacons_forged_ahead_from_their_own_addresses_are_refused_as_early(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    """Issue 19: all four members forged two frames ahead, 500 m off, moved 398 of 400
    fixes; now they come before their slots allow and are refused (counted early):
    the clean digest, no frame suspect."""
    run, forged = _replay_ahead(paper, flight, dialect, 2.0, members=MEMBERS, spoofed=True)
    assert forged == 4 * 60
    assert digest(run.rows) == clean_digest(paper, flight, dialect)
    assert run.leader.early == forged and run.leader.suspect_frames == 0


def test_beacons_forged_from_another_address_are_refused(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run, forged = _replay_ahead(paper, flight, dialect, 0.5, members=MEMBERS, spoofed=False)
    assert digest(run.rows) == clean_digest(paper, flight, dialect)
    # each datagram carries a beacon and its sidecar (and HEARTBEAT/GPI some frames)
    assert run.leader.rejected["sysid from another address"] >= 2 * forged


def test_a_complete_set_forged_just_ahead_cannot_preempt_the_real_beacons(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    """Forged less than a frame ahead (inside what lockstep may deliver early), from the
    members' own addresses: the leader solves no frame before its last slot, so the
    real beacons arrive and contest every slot: every frame SUSPECT and no fix, never
    a fix 500 m off (before: 'forging only the last member one frame early also wins')."""
    for members in (MEMBERS, {5}):
        run, _forged = _replay_ahead(paper, flight, dialect, 0.5, members=members, spoofed=True)
        assert run.leader.suspect_frames == len(run.rows) == 60
        assert all(r.status & FixStatus.SUSPECT and not r.available for r in run.rows)
        assert run.leader.rejected["contested slot"] >= 60
