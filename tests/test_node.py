"""The UAV node and the ground monitor, sans-I/O, on an in-memory network."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from emulator import FormationFlight, Scenario
from emulator import simnet as memnet
from emulator.node import NodeConfig, UavNode
from emulator.scenario import ClockConfig
from ground.service import GroundConfig, GroundNode
from protocol.codec import Heartbeat, Link
from protocol.timebase import Timebase


def fly(
    scenario: Scenario,
    flight: FormationFlight,
    tmp_path: Path,
    *,
    start: float,
    duration: float,
    **node_kw: object,
) -> tuple[list, dict[str, UavNode]]:  # type: ignore[type-arg]
    nodes: dict[str, object] = {}
    uavs = {}
    for s in scenario.sysids:
        cfg = NodeConfig(scenario, s, start_s=start, duration_s=duration, **node_kw)  # type: ignore[arg-type]
        uavs[f"uav{s}"] = UavNode(cfg, flight)
    nodes.update(uavs)
    leader = uavs[f"uav{scenario.leader.sysid}"]
    frames = leader.frames
    gconf = GroundConfig(
        run_dir=tmp_path,
        leader_sysid=scenario.leader.sysid,
        sysids=scenario.sysids,
        members=4,
        expected_frames=len(frames),
        end_s=start + duration + 1.0,
        seed=0,
        method="closed_form",
        grace_s=0.0,
        progress=False,
    )
    ground = GroundNode(gconf, Timebase(0.0, 1.0))
    nodes["ground"] = ground
    memnet.run(nodes)  # type: ignore[arg-type]
    rows = ground.store.all()
    ground.store.close()
    return rows, uavs


def ideal(scenario: Scenario) -> Scenario:
    return dataclasses.replace(scenario, leader_clock=ClockConfig())


def test_k0_ideal_clock_through_a_turn_is_exact(
    paper: Scenario, flight: FormationFlight, tmp_path: Path
) -> None:
    # 948-1020 s: the end of the straight leg, the roll-in and most of turn 1
    rows, _ = fly(ideal(paper), flight, tmp_path, start=948.0, duration=72.0)
    assert len(rows) == 720 and all(r.available for r in rows)
    err = np.array([r.err_m for r in rows])
    assert err.mean() <= 0.01
    assert np.percentile(err, 99) <= 0.01


def test_without_epoch_alignment_the_error_is_metres(
    paper: Scenario, flight: FormationFlight, tmp_path: Path
) -> None:
    rows, _ = fly(ideal(paper), flight, tmp_path, start=948.0, duration=20.0, align=False)
    err = np.array([r.err_m for r in rows if r.available])
    assert err.mean() > 1.0


def test_default_clock_bias_within_a_centimetre(
    paper: Scenario, flight: FormationFlight, tmp_path: Path
) -> None:
    clock = paper.leader_clock
    assert clock.offset_s > 0 and 0 < clock.drift * 299792458.0 * 0.1 < 1e-3  # < 1 mm per frame
    rows, _ = fly(paper, flight, tmp_path, start=0.0, duration=30.0)
    bias_err = np.array([r.bias_err_m for r in rows])
    assert np.abs(bias_err).max() <= 0.01
    true_bias = np.array([r.true_bias_m for r in rows])
    assert true_bias[0] == pytest.approx(299792458.0 * 2.5e-6, abs=0.01)


def test_same_seed_same_errors_and_k_changes_them(
    paper: Scenario, flight: FormationFlight, tmp_path: Path
) -> None:
    a, _ = fly(paper, flight, tmp_path / "a", start=100.0, duration=5.0, k=0.5, seed=3)
    b, _ = fly(paper, flight, tmp_path / "b", start=100.0, duration=5.0, k=0.5, seed=3)
    c, _ = fly(paper, flight, tmp_path / "c", start=100.0, duration=5.0, k=0.5, seed=4)
    assert [r.err_m for r in a] == [r.err_m for r in b]
    assert [r.err_m for r in a] != [r.err_m for r in c]
    assert np.mean([r.err_m for r in a]) > 1.0  # k = 0.5 in this geometry: metres (REPRODUCTION.md)


def test_lost_member_makes_frames_unavailable(
    paper: Scenario, flight: FormationFlight, tmp_path: Path
) -> None:
    scenario = ideal(paper)
    nodes: dict[str, object] = {}
    for s in scenario.sysids:
        if s == 4:
            continue  # this member never flies
        nodes[f"uav{s}"] = UavNode(
            NodeConfig(scenario, s, start_s=10.0, duration_s=2.0, fix_deadline_s=0.3), flight
        )
    gconf = GroundConfig(tmp_path, 1, scenario.sysids, 4, 20, 13.0, 0, "closed_form", 0.0, False)
    ground = GroundNode(gconf, Timebase(0.0, 1.0))
    nodes["ground"] = ground
    memnet.run(nodes)  # type: ignore[arg-type]
    rows = ground.store.all()
    assert len(rows) == 20
    assert not any(r.available for r in rows)
    assert all(r.members_heard == 3 and r.status & 16 for r in rows)
    assert ground.monitor.agg.lost_slots == 20


def test_leader_ignores_garbage_and_foreign_traffic(
    paper: Scenario, flight: FormationFlight
) -> None:
    leader = UavNode(NodeConfig(paper, 1, start_s=0.0, duration_s=1.0), flight)
    leader.receive_datagram(b"\x00garbage", 0.0)
    leader.receive_datagram(Link(77).encode([Heartbeat(77)]), 0.0)
    assert leader.decoder.stats.malformed == 1
    assert leader.fixes == 0


def test_node_rejects_unknown_sysid(paper: Scenario, flight: FormationFlight) -> None:
    with pytest.raises(ValueError, match="sysid 9 is not in the scenario"):
        UavNode(NodeConfig(paper, 9), flight)
    with pytest.raises(ValueError, match="no whole TDMA frame"):
        UavNode(NodeConfig(paper, 1, start_s=2000.0, duration_s=1.0), flight)


def test_ground_routes_gcs_traffic_to_the_target_sysid() -> None:
    from ground.monitor import GroundMonitor
    from protocol.codec import Other
    from protocol.dialect import load

    mon = GroundMonitor(1, (1, 2, 3, 4, 5), 4)
    m = load()
    cmd = m.MAVLink_command_long_message(3, 1, 420, 0, 1, 0, 0, 0, 0, 0, 0)
    mon.receive_datagram(Link(255).encode([Other(255, cmd)]), 0.0)
    out = mon.datagrams_to_send()
    assert [dest for dest, _ in out] == ["register-sender", "uav3"]
    everyone = m.MAVLink_command_long_message(0, 0, 420, 0, 1, 0, 0, 0, 0, 0, 0)
    mon.receive_datagram(Link(255).encode([Other(255, everyone)]), 0.0)
    dests = [dest for dest, _ in mon.datagrams_to_send()]
    assert sorted(d for d in dests if d.startswith("uav")) == [f"uav{i}" for i in range(1, 6)]
    # UAV traffic goes to the GCS, less the simulation-only truth
    from protocol.codec import Truth

    mon.receive_datagram(
        Link(2).encode([Heartbeat(2), Truth(2, 0, 0, 0.0, (0, 0, 0), (0, 0, 0), 0.0)]), 0.0
    )
    out = mon.datagrams_to_send()
    assert [dest for dest, _ in out] == ["gcs", "clients"]
    from protocol.codec import Decoder

    assert Decoder().decode(out[0][1]) == [Heartbeat(2)]
