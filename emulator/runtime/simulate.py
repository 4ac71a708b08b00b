"""The whole run in one process, on synthetic time: no sockets, no waiting.

The same sans-I/O nodes as `tsitl up` (every UAV and the ground) at the
addresses the port plan gives them, joined by the in-memory network. The
same digest as over UDP without loss, as fast as the CPU. The fault
experiments (docs/FAULTS.md) and many tests use it.
"""

from __future__ import annotations

from typing import Any

from emulator.runtime.memnet import InMemoryNetwork
from emulator.runtime.options import SimulateOptions
from emulator.runtime.plan import RunPlan
from emulator.runtime.rundir import claim
from emulator.truth.trajectory import FormationFlight
from ground.node import GroundNode
from ground.service import GroundService
from protocol.dialect import load_dialect

__all__ = ["build_network", "simulate"]


def build_network(
    opts: SimulateOptions, flight: FormationFlight | None = None
) -> tuple[InMemoryNetwork, GroundNode]:
    """Every UAV node and the ground on an in-memory network, at their port-plan addresses."""
    net, _, ground = RunPlan.of(opts, flight).in_memory(load_dialect())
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
