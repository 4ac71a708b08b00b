"""emulator/node/member.py: a member in its slot, and after a restart."""

from __future__ import annotations

import pytest

from emulator import FormationFlight, Scenario
from emulator.node import NodeConfig, make_node
from protocol.dialect import Dialect
from protocol.events import Beacon, GlobalPosition, Heartbeat, Other, Truth
from protocol.ports import Peers, ground_port, uav_port


def test_member_sends_its_slot_to_the_leader_and_the_ground_by_address(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    from protocol.codec import Decoder

    peers = Peers.layout(paper.sysids, 20000)
    member = make_node(NodeConfig(paper, 3, start_s=0.0, duration_s=1.0), flight, dialect, peers)
    t_first = member.next_timer()
    assert t_first == pytest.approx(2 * 0.020 + 0.001)  # slot 2 of frame 0, after the guard
    member.handle_timer(t_first or 0.0)
    out = member.datagrams_to_send()
    to = [("127.0.0.1", uav_port(20000, 1)), ("127.0.0.1", ground_port(20000))]
    assert [addr for addr, _ in out] == to == [("127.0.0.1", 20001), ("127.0.0.1", 20300)]
    events = Decoder(dialect).decode(out[0][1])
    kinds = [type(e) for e in events]
    # frame 0: the once-a-second HEARTBEAT, ATTITUDE, VFR_HUD, SYS_STATUS too
    assert kinds == [Heartbeat, Other, Other, Other, GlobalPosition, Beacon, Truth]
    names = [e.msg.get_type() for e in events if isinstance(e, Other)]
    assert names == ["ATTITUDE", "VFR_HUD", "SYS_STATUS"]
    beacon = events[5]
    assert isinstance(beacon, Beacon) and beacon.t_tx_ps == 41_000_000_000


def test_a_restarted_member_skips_only_slots_past_the_deadline(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    peers = Peers.layout(paper.sysids)
    cfg = NodeConfig(paper, 2, start_s=0.0, duration_s=10.0, fix_deadline_s=0.5)
    late = make_node(cfg, flight, dialect, peers)
    late.handle_timer(3.0)  # first call 3 s into the run: frames before 2.5 s are dropped
    sent = len(late.datagrams_to_send()) // 2
    # member 2 sends at f * 0.1 + 0.021 s: frames 0..24 are older than 2.5 s, 25..29 are due
    assert late.skipped == 25 and sent == 5
