"""One run's layout, built once from its options: every node's configuration by address.

:class:`RunLayout` is what every way of running starts from: ``tsitl up`` (which
prints it and hands its options to the processes), each UAV and ground
process (which builds the same layout and takes its own part), ``tsitl simulate``
and ``tsitl replay`` (which put the layout's nodes on the in-memory network),
lockstep (the layout's addresses are the participants) and the tests. It
holds the scenario and its flight, each UAV's NodeConfig by sysid, the
addresses (Peers: every UAV, the ground, the GCS outputs, the lockstep
clock), the ground's configuration with the TDMA schedule, and the signing
key.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from emulator.node import LeaderNode, MemberNode, NodeConfig, make_node
from emulator.node.config import schedule_of
from emulator.plan.scenario import Scenario
from emulator.runtime.run.options import FlightOptions, RunOptions
from emulator.runtime.shells.memnet import InMemoryNetwork
from emulator.truth.trajectory import FormationFlight
from ground.core.node import GroundConfig, GroundNode
from ground.core.store import RunRecord
from protocol.dialect import Dialect
from protocol.ports import Peers
from protocol.signing import Signing
from protocol.units import PS_PER_S

__all__ = ["RunLayout", "fault_windows", "ground_config", "members_error"]


@dataclass(frozen=True)
class RunLayout:
    """Everything one run is made of (module docstring)."""

    scenario: Scenario
    flight: FormationFlight
    #: every UAV's configuration, by sysid (leader first)
    nodes: Mapping[int, NodeConfig]
    peers: Peers
    ground: GroundConfig
    signing_key: bytes | None = None
    #: what made the run, for the store's run table (None: a layout made by hand)
    made_by: RunRecord | None = None

    @classmethod
    def of(cls, opts: FlightOptions, flight: FormationFlight | None = None) -> RunLayout:
        """The layout of ``opts``: over UDP (RunOptions: the port layout's addresses, the
        ground's grace for late fixes) or in memory (the default addresses; nothing is
        late, so the ground ends when the last fix is due)."""
        scenario = opts.load_scenario()
        flight = flight if flight is not None else FormationFlight(scenario)
        nodes = {s: opts.node_config(scenario, s) for s in scenario.sysids}
        leader = nodes[scenario.leader.sysid]  # built once: the ground's and the record's
        ground = ground_config(
            scenario, flight, leader, grace_s=opts.ground_grace_s(scenario),
            speedup=opts.sim_per_wall,
        )  # fmt: skip
        if isinstance(opts, RunOptions):
            peers = opts.peers(scenario)
            ground = dataclasses.replace(ground, forward_ranging=opts.forward_ranging)
        else:
            peers = Peers.layout(scenario.sysids)
            ground = dataclasses.replace(ground, grace_s=0.0)
        return cls(
            scenario, flight, MappingProxyType(nodes), peers, ground, opts.signing_key(scenario),
            opts.record(leader),
        )  # fmt: skip

    @property
    def record(self) -> RunRecord:
        """What made the run (its options and the leader's configuration)."""
        if self.made_by is None:
            raise ValueError("this run layout was made by hand: it has no record of its options")
        return self.made_by

    @property
    def leader(self) -> NodeConfig:
        return self.nodes[self.scenario.leader.sysid]

    def signing(
        self, timestamp_10us: int = 0, clock_10us: Callable[[], int] | None = None
    ) -> Signing | None:
        """One process's signing (its first timestamp; the wall clock its timestamps
        follow over sockets), or None for an unsigned run."""
        key = self.signing_key
        if key is None:
            return None
        return Signing(key, timestamp_10us=timestamp_10us, clock_10us=clock_10us)

    def uav(
        self, sysid: int, dialect: Dialect, signing: Signing | None = None
    ) -> LeaderNode | MemberNode:
        """The node of UAV ``sysid``."""
        return make_node(self.nodes[sysid], self.flight, dialect, self.peers, signing)

    def ground_node(self, dialect: Dialect, signing: Signing | None = None) -> GroundNode:
        return GroundNode(self.ground, dialect, self.peers, signing)

    def in_memory(
        self, dialect: Dialect, *, uavs: Iterable[int] | None = None, signed: bool = True
    ) -> tuple[InMemoryNetwork, dict[int, LeaderNode | MemberNode], GroundNode]:
        """The layout's UAVs (all, or ``uavs``) and the ground on an in-memory network at
        their addresses (``signed=False``: without the run's signing, as a replay of
        recorded frames)."""
        net = InMemoryNetwork()
        signing = self.signing() if signed else None
        nodes: dict[int, LeaderNode | MemberNode] = {}
        for sysid in self.scenario.sysids if uavs is None else uavs:
            nodes[sysid] = self.uav(sysid, dialect, signing)
            # datagrams that carry their frames: a receiver here reads them unparsed
            nodes[sysid].encoder.local = True
            net.add(self.peers.uav(sysid), nodes[sysid])
        ground = self.ground_node(dialect, signing)
        net.add(self.peers.ground, ground)
        return net, nodes, ground


def ground_config(
    scenario: Scenario,
    flight: FormationFlight,
    leader: NodeConfig,
    *,
    grace_s: float,
    speedup: float,
) -> GroundConfig:
    """The ground's view of a run whose leader flies ``leader``; ``grace_s`` in sim s."""
    frames = leader.frames(flight)
    tdma = schedule_of(scenario)
    return GroundConfig(
        tdma=tdma,
        expected_frames=len(frames),
        first_frame=frames.start,
        end_s=tdma.frame_end_ps(frames.stop - 1) / PS_PER_S + leader.fix_deadline_s,
        seed=leader.seed,
        method=leader.method,
        grace_s=grace_s,
        speedup=speedup,
        deadline_s=leader.fix_deadline_s,
        windows=fault_windows(scenario, flight.duration_s),
        members_error=members_error(scenario),
    )


def members_error(scenario: Scenario) -> str:
    """The members' navigation error in words: what a run's figures and summary show."""
    nav = scenario.navigation
    if nav.k == 0.0:
        return (
            "k = 0 m: the members report their true positions and the ranges are exact, so "
            "the fix error is the solver's rounding (the paper's Figure 10 case)"
        )
    drawn = "a new draw every frame" if nav.model == "white" else "held for the whole flight"
    return f"k = {nav.k:g} m per ECEF axis, {drawn} ({nav.model})"


def fault_windows(scenario: Scenario, duration_s: float) -> tuple[dict[str, Any], ...]:
    """The scenario's fault windows, clipped to the flight, for the summary."""
    return tuple(
        {
            "index": i,
            "kind": f.kind,
            "start_s": f.start_s,
            "end_s": min(f.end_s, duration_s),
            "sysids": list(f.sysids),
        }
        for i, f in enumerate(scenario.faults)
    )
