"""emulator/node/base.py: a UAV's TDMA timers, sans-I/O (time passed in)."""

from __future__ import annotations

import pytest

from emulator import FormationFlight, Scenario
from emulator.node import NodeConfig, make_node
from protocol.codec import Decoder
from protocol.dialect import Dialect
from protocol.events import Beacon
from protocol.ports import Peers


def test_a_member_sends_in_its_slot_and_not_before(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    peers = Peers.layout(paper.sysids)
    node = make_node(NodeConfig(paper, 3, duration_s=0.3), flight, dialect, peers)
    # sysid 3 owns slot 2: frame 0 sends at 2 * 20 ms + the 1 ms guard
    assert node.next_timer() == pytest.approx(0.041)
    node.handle_timer(0.0405)
    assert node.datagrams_to_send() == []
    node.handle_timer(0.041)
    beacons = [
        ev
        for addr, d in node.datagrams_to_send()
        if addr == peers.uav(1)
        for ev in Decoder(dialect).decode(d)
        if isinstance(ev, Beacon)
    ]
    assert [(b.frame, b.t_tx_ps) for b in beacons] == [(0, 41_000_000_000)]
    assert node.next_timer() == pytest.approx(0.141)  # frame 1's slot


def test_a_node_is_done_after_its_last_frame(
    paper: Scenario, flight: FormationFlight, dialect: Dialect
) -> None:
    node = make_node(
        NodeConfig(paper, 2, duration_s=0.2), flight, dialect, Peers.layout(paper.sysids)
    )
    for t in (0.021, 0.121):
        node.handle_timer(t)
    assert node.done and node.next_timer() is None
