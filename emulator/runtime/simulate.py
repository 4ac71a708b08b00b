"""The whole run in one process, on synthetic time: no sockets, no waiting.

The same sans-I/O nodes as `tsitl up` (every UAV and the ground) at the
addresses the port plan gives them, joined by the in-memory network. The
same digest as over UDP without loss, as fast as the CPU. The fault
experiments (docs/FAULTS.md) and many tests use it.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from emulator.node import make_node
from emulator.runtime.memnet import InMemoryNetwork
from emulator.runtime.options import SimulateOptions
from emulator.runtime.rundir import claim
from emulator.truth.trajectory import FormationFlight
from ground.node import GroundNode
from ground.service import GroundService
from protocol.dialect import load_dialect
from protocol.ports import Peers

__all__ = ["build_network", "simulate"]


def build_network(
    opts: SimulateOptions, flight: FormationFlight | None = None
) -> tuple[InMemoryNetwork, GroundNode]:
    """Every UAV node and the ground on an in-memory network, at their port-plan addresses."""
    scenario = opts.load_scenario()
    flight = flight if flight is not None else FormationFlight(scenario)
    dialect = load_dialect()
    peers = Peers.plan(scenario.sysids)  # the default port plan's addresses, in memory
    signing = opts.signing(scenario)
    net = InMemoryNetwork()
    for sysid in scenario.sysids:
        node = make_node(opts.node_config(scenario, sysid), flight, dialect, peers, signing)
        net.add(peers.uav(sysid), node)
    # in memory nothing is late: the ground ends when the last fix is due
    gconf = dataclasses.replace(opts.ground_config(scenario, flight), grace_s=0.0)
    ground = GroundNode(gconf, dialect, peers, signing)
    net.add(peers.ground, ground)
    return net, ground


def simulate(
    opts: SimulateOptions, flight: FormationFlight | None = None, *, plots: bool = True
) -> dict[str, Any]:
    """One run of `tsitl up` in memory; writes RUN_DIR like the ground process does
    (``plots=False``: without its figures, as a campaign's cells)."""
    net, ground = build_network(opts, flight)
    run_dir = claim(opts.run_dir, overwrite=opts.overwrite)
    record = opts.record(opts.load_scenario())
    with GroundService(ground, run_dir, record, plots=plots) as service:
        while net.step():
            service.pump(net.now_s)
        return service.finish()
