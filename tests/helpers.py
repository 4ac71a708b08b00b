"""Shared helpers: a whole run of given nodes on the in-memory network."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from emulator.node import LeaderNode, MemberNode, NodeConfig
from emulator.plan.scenario import Scenario
from emulator.runtime.run.layout import RunLayout, ground_config
from emulator.runtime.shells.memnet import InMemoryNetwork
from emulator.truth.trajectory import FormationFlight
from ground.core.monitor import FixRow
from ground.core.node import GroundNode
from protocol.dialect import Dialect
from protocol.ports import Peers


@dataclass
class MemoryRun:
    net: InMemoryNetwork
    peers: Peers
    uavs: dict[int, LeaderNode | MemberNode]
    ground: GroundNode
    rows: list[FixRow]

    @property
    def leader(self) -> LeaderNode:
        node = self.uavs[min(self.uavs)]
        assert isinstance(node, LeaderNode)
        return node


def layout_of(
    scenario: Scenario, flight: FormationFlight, *, start: float, duration: float, **node_kw: object
) -> RunLayout:
    """The in-memory layout of ``scenario`` (a scenario object, not a file: tests change
    them with dataclasses.replace), every UAV flying ``node_kw``."""
    nodes = {
        s: NodeConfig(scenario, s, start_s=start, duration_s=duration, **node_kw)  # type: ignore[arg-type]
        for s in scenario.sysids
    }
    gconf = ground_config(scenario, flight, nodes[scenario.leader.sysid], grace_s=0.0, speedup=1.0)
    return RunLayout(scenario, flight, nodes, Peers.layout(scenario.sysids), gconf)


def build(
    scenario: Scenario,
    flight: FormationFlight,
    dialect: Dialect,
    *,
    start: float,
    duration: float,
    skip: Iterable[int] = (),
    **node_kw: object,
) -> MemoryRun:
    """Every UAV of ``scenario`` (but ``skip``) and the ground at the port layout's addresses."""
    layout = layout_of(scenario, flight, start=start, duration=duration, **node_kw)
    flying = [s for s in scenario.sysids if s not in set(skip)]
    net, uavs, ground = layout.in_memory(dialect, uavs=flying)
    return MemoryRun(net, layout.peers, uavs, ground, [])


def fly(
    scenario: Scenario,
    flight: FormationFlight,
    dialect: Dialect,
    *,
    start: float,
    duration: float,
    before: Callable[[MemoryRun], None] | None = None,
    **kw: object,
) -> MemoryRun:
    """Build, run to the end, and collect the ground's rows in frame order."""
    run = build(scenario, flight, dialect, start=start, duration=duration, **kw)  # type: ignore[arg-type]
    if before is not None:
        before(run)
    run.net.run()
    run.rows = sorted(run.ground.take_rows(), key=lambda r: r.frame)
    return run
