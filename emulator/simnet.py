"""The whole run in one process, on synthetic time: no sockets, no waiting.

The same sans-I/O nodes as `tsitl up` (five UAVs and the ground), joined by
an in-memory network where a datagram arrives at once (after h11's
ConnectionPair). Runs are as deterministic as over UDP without loss, and
as fast as the CPU: the whole flight in about a minute on one core. The fault
experiments (docs/FAULTS.md) and many tests use it.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from emulator.launcher import RunOptions, ground_config
from emulator.node import UavNode
from emulator.shell import Node
from emulator.trajectory import FormationFlight
from ground.service import GroundNode, finish
from protocol.timebase import Timebase

__all__ = ["run", "simulate"]


def run(nodes: Mapping[str, Node], *, max_steps: int = 10_000_000) -> float:
    """Run every node to completion; datagrams arrive at once. Returns the end time."""
    now = -1.0e9
    for _ in range(max_steps):
        timers = [t for n in nodes.values() if (t := n.next_timer()) is not None]
        if not timers or all(n.done for n in nodes.values()):
            return now
        now = max(now, min(timers))
        for node in nodes.values():
            t = node.next_timer()
            if t is not None and t <= now:
                node.handle_timer(now)
        pending = True
        while pending:
            pending = False
            for node in nodes.values():
                for dest, data in node.datagrams_to_send():
                    if dest in nodes:
                        nodes[dest].receive_datagram(data, now)
                        pending = True
    raise RuntimeError("the in-memory network did not finish")


def simulate(opts: RunOptions, flight: FormationFlight | None = None) -> dict[str, Any]:
    """One run of `tsitl up` in memory; writes RUN_DIR like the ground does."""
    started = time.time()
    scenario = opts.scenario()
    flight = flight if flight is not None else FormationFlight(scenario)
    nodes: dict[str, Node] = {
        f"uav{s}": UavNode(opts.node_config(scenario, s), flight) for s in scenario.sysids
    }
    gconf = ground_config(opts, scenario, flight)
    ground = GroundNode(
        type(gconf)(**{**gconf.__dict__, "grace_s": 0.0, "progress": False}), Timebase(0.0, 1.0)
    )
    nodes["ground"] = ground
    run(nodes)
    return finish(ground, started)
