"""The UAV nodes, sans-I/O: one class per role over a shared TDMA base.

:class:`~emulator.node.member.MemberNode` reports position and send time in
its slot; :class:`~emulator.node.leader.LeaderNode` is the leader's radio
(:mod:`emulator.node.radio`) and flight software
(:mod:`emulator.node.flight_software`). :func:`make_node` picks the role by
the scenario's leader.
"""

from __future__ import annotations

from emulator.node.config import NodeConfig, schedule_of
from emulator.node.leader import LeaderNode
from emulator.node.member import MemberNode
from emulator.truth.trajectory import FormationFlight
from protocol.dialect import Dialect
from protocol.ports import Peers
from protocol.signing import Signing

__all__ = ["LeaderNode", "MemberNode", "NodeConfig", "make_node", "schedule_of"]


def make_node(
    config: NodeConfig,
    flight: FormationFlight,
    dialect: Dialect,
    peers: Peers,
    signing: Signing | None = None,
) -> LeaderNode | MemberNode:
    """The node of ``config.sysid``: the leader, or a member."""
    role = LeaderNode if config.is_leader else MemberNode
    return role(config, flight, dialect, peers, signing)
