"""The UAV nodes, sans-I/O, on the in-memory network: members, leader, their base."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from emulator import FormationFlight, Scenario
from emulator.devices.config import ClockConfig
from emulator.node import LeaderNode, MemberNode, NodeConfig, make_node
from protocol.codec import Decoder
from protocol.dialect import Dialect
from protocol.events import Beacon, FixReport
from protocol.ports import Peers
from protocol.status import FixStatus
from protocol.units import C_MPS
from tests.helpers import fly


def ideal(scenario: Scenario) -> Scenario:
    return dataclasses.replace(scenario, leader_clock=ClockConfig())


def test_one_class_per_role(paper: Scenario, flight: FormationFlight, dialect: Dialect) -> None:
    peers = Peers.layout(paper.sysids)
    leader = make_node(NodeConfig(paper, 1, duration_s=1.0), flight, dialect, peers)
    member = make_node(NodeConfig(paper, 3, duration_s=1.0), flight, dialect, peers)
    assert isinstance(leader, LeaderNode) and isinstance(member, MemberNode)
    with pytest.raises(ValueError, match="is the scenario's leader"):
        MemberNode(NodeConfig(paper, 1, duration_s=1.0), flight, dialect, peers)
    with pytest.raises(ValueError, match="is a member"):
        LeaderNode(NodeConfig(paper, 2, duration_s=1.0), flight, dialect, peers)


@pytest.mark.slow
def test_k0_ideal_clock_through_a_turn_is_exact(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    # 948-1020 s: the end of the straight leg, the roll-in and most of turn 1
    run = fly(ideal(paper), flight, dialect, start=948.0, duration=72.0)
    assert len(run.rows) == 720 and all(r.available for r in run.rows)
    err = np.array([r.err_m for r in run.rows])
    assert err.mean() <= 0.01
    assert np.percentile(err, 99) <= 0.01


def test_without_epoch_alignment_the_error_is_metres(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run = fly(ideal(paper), flight, dialect, start=948.0, duration=20.0, align=False)
    err = np.array([r.err_m for r in run.rows if r.available])
    assert err.mean() > 1.0


def test_default_clock_bias_within_a_centimetre(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    clock = paper.leader_clock
    assert clock.offset_s > 0 and 0 < clock.drift * C_MPS * 0.1 < 1e-3  # < 1 mm per frame
    run = fly(paper, flight, dialect, start=0.0, duration=30.0)
    bias_err = np.array([r.bias_err_m for r in run.rows])
    assert np.abs(bias_err).max() <= 0.01
    assert run.rows[0].true_bias_m == pytest.approx(C_MPS * 2.5e-6, abs=0.01)


def test_same_seed_same_errors_and_k_changes_them(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    def errors(seed: int) -> list[float]:
        run = fly(paper, flight, dialect, start=100.0, duration=5.0, k=0.5, seed=seed)
        return [r.err_m for r in run.rows]

    a, b, c = errors(3), errors(3), errors(4)
    assert a == b
    assert a != c
    assert np.mean(a) > 1.0  # k = 0.5 in this geometry: metres (REPRODUCTION.md)


def test_lost_member_makes_frames_unavailable(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    run = fly(
        ideal(paper), flight, dialect, start=10.0, duration=2.0, fix_deadline_s=0.3, skip=(4,)
    )
    assert len(run.rows) == 20
    assert not any(r.available for r in run.rows)
    assert all(r.members_heard == 3 and r.status & FixStatus.UNAVAILABLE for r in run.rows)
    assert run.ground.monitor.agg.lost_slots == 20
    # nobody sent to the missing member; the stream to the (absent) GCS is UDP's loss
    assert set(run.net.undelivered) == {run.peers.gcs}


def test_leader_counts_garbage_and_ignores_foreign_beacons(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    from protocol.codec import Encoder

    peers = Peers.layout(paper.sysids)
    leader = make_node(NodeConfig(paper, 1, start_s=0.0, duration_s=1.0), flight, dialect, peers)
    assert isinstance(leader, LeaderNode)
    src = ("127.0.0.1", 9)
    leader.receive_datagram(b"\x00garbage", src, 0.0)
    beacon = Beacon(1, 0, 0, 1_000, (0.0, 0.0, 0.0), 0.0)  # "from" the leader itself
    leader.receive_datagram(Encoder(dialect, 1).encode([beacon]), src, 0.0)
    assert leader.decoder.stats.malformed == 1
    leader.handle_timer(0.001)  # its first slot: HEARTBEAT to the ground
    assert [addr for addr, _ in leader.datagrams_to_send()] == [peers.ground]
    # the ten frames expire with nothing usable: ten UNAVAILABLE reports, no fix
    leader.handle_timer(10.0)
    assert leader.fixes == 0
    (out,) = leader.datagrams_to_send()  # one call, one address: one datagram
    assert out[0] == peers.ground
    reports = [e for e in Decoder(dialect).decode(out[1]) if isinstance(e, FixReport)]
    assert [r.frame for r in reports] == list(range(10))
    assert leader.rejected["not a member of the scenario"] == 0  # its own beacon: ignored


def test_a_restarted_leader_reports_only_frames_still_due(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    peers = Peers.layout(paper.sysids)
    cfg = NodeConfig(paper, 1, start_s=0.0, duration_s=10.0, fix_deadline_s=0.5)
    leader = make_node(cfg, flight, dialect, peers)
    assert isinstance(leader, LeaderNode)
    from protocol.codec import Decoder
    from protocol.events import FixReport

    # started 5 s into the run: frame f's fix is due at 0.1 f + 0.6 s, so frames
    # 0..43 are past and never reported; frame 44 is due now
    leader.handle_timer(5.0)
    out = [ev for _, d in leader.datagrams_to_send() for ev in Decoder(dialect).decode(d)]
    reports = [ev for ev in out if isinstance(ev, FixReport)]
    assert [r.frame for r in reports] == [44] and leader.fixes == 0
