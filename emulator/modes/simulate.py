"""The whole run on synthetic time: no sockets, no waiting.

The same sans-I/O nodes as `tsitl up` (every UAV and the ground) at the
addresses the port layout gives them, joined by the in-memory network. The
same digest as over UDP without loss, as fast as the CPU. The fault
experiments (docs/FAULTS.md) and many tests use it.

With ``processes=2`` (what `tsitl simulate` does on a machine of two cores or
more) the ground runs in a process of its own: the data flow of a run is a
chain (members to leader to ground; the ground sends nothing back unless a
GCS talks to it, and in memory none does), so the UAVs' process hands the
ground's process, step by step, what the ground would have received and
when, and the ground replays it through the same node, store, tlog and
plots: the same rows, summary and digest as in one process (tested), with
the ground's work (and its matplotlib import) on the other core.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import sqlite3
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from emulator.runtime.run.layout import RunLayout
from emulator.runtime.run.options import SimulateOptions
from emulator.runtime.run.rundir import claim
from emulator.runtime.shells.memnet import InMemoryNetwork
from emulator.truth.trajectory import FormationFlight
from ground.core.node import GroundNode
from ground.service import GroundService
from protocol.dialect import load_dialect
from protocol.ports import Address

__all__ = ["build_network", "simulate"]

log = logging.getLogger(__name__)

#: In-memory steps the UAVs' process sends the ground's process at a time.
STEPS_PER_BATCH = 256

#: What the ground received in one step of the network: (sim time, [(source, datagram)]).
Step = tuple[float, list[tuple[Address, bytes]]]


def build_network(
    opts: SimulateOptions, flight: FormationFlight | None = None
) -> tuple[InMemoryNetwork, GroundNode, RunLayout]:
    """Every UAV node and the ground on an in-memory network, at their port-layout
    addresses, and the run's layout."""
    layout = RunLayout.of(opts, flight)
    net, _, ground = layout.in_memory(load_dialect())
    return net, ground, layout


def simulate(
    opts: SimulateOptions,
    flight: FormationFlight | None = None,
    *,
    plots: bool = True,
    processes: int = 1,
) -> dict[str, Any]:
    """One run of `tsitl up` in memory; writes RUN_DIR like the ground process does
    (``plots=False``: without its figures, as a campaign's cells). ``processes=2``: the
    ground in a second process (module docstring); the same result."""
    if processes not in (1, 2):
        raise ValueError(f"processes must be 1 or 2, got {processes}")
    net, ground, layout = build_network(opts, flight)
    run_dir = claim(opts.run_dir, overwrite=opts.overwrite)
    if processes == 2:  # noqa: PLR2004 - the ground's own process
        return _with_ground_process(net, ground, opts, flight, run_dir, plots)
    with GroundService(ground, run_dir, layout.record, plots=plots) as service:
        while net.step():
            service.pump(net.now_s)
        return service.finish()


class _GroundTap:
    """At the ground's address in the UAVs' process: keeps what the ground receives."""

    done = True

    def __init__(self) -> None:
        self.received: list[tuple[Address, bytes]] = []

    def receive_datagram(self, data: bytes, addr: Address, now_s: float) -> None:
        self.received.append((addr, bytes(data)))

    def datagrams_to_send(self) -> list[tuple[Address, bytes]]:
        return []

    def next_timer(self) -> float | None:
        return None

    def handle_timer(self, now_s: float) -> None:
        return


def _with_ground_process(
    net: InMemoryNetwork,
    ground: GroundNode,
    opts: SimulateOptions,
    flight: FormationFlight | None,
    run_dir: Path,
    plots: bool,
) -> dict[str, Any]:
    """The UAVs here, the ground in a spawned process fed step by step over a pipe."""
    address = next(a for a, n in net.nodes.items() if n is ground)
    tap = _GroundTap()
    net.nodes[address] = tap
    ctx = multiprocessing.get_context("spawn")  # no fork of a process with BLAS threads
    here, there = ctx.Pipe()
    child = ctx.Process(
        target=_ground_main,
        args=(there, opts, flight, run_dir, plots, logging.getLogger().level),
        name="tsitl-ground",
    )
    child.start()
    there.close()
    try:
        batch: list[Step] = []
        while net.step():
            batch.append((net.now_s, tap.received))
            tap.received = []
            if len(batch) >= STEPS_PER_BATCH:
                here.send(batch)
                batch = []
        here.send(batch)
        here.send(net.now_s)  # the end: the last step's time
        kind, value = here.recv()
    except (BrokenPipeError, EOFError, ConnectionResetError) as exc:
        kind, value = _last_word(here, child, exc)
    finally:
        here.close()
        child.join(timeout=30.0)
        if child.is_alive():
            child.terminate()
    if kind == "error":
        raise value
    summary: dict[str, Any] = value
    return summary


def _last_word(
    conn: Connection, child: multiprocessing.process.BaseProcess, exc: Exception
) -> tuple[str, Any]:
    """What the ground's process said before it stopped reading (an error it raised), or
    a RuntimeError with its exit code when it said nothing."""
    try:
        if conn.poll(5.0):
            word: tuple[str, Any] = conn.recv()
            return word
    except (EOFError, ConnectionResetError):
        pass
    child.join(timeout=10.0)
    raise RuntimeError(
        f"the ground's process ended with code {child.exitcode} (its traceback is above; "
        "a script that calls simulate(processes=2) needs `if __name__ == '__main__':`, "
        "as every spawned process does)"
    ) from exc


def _ground_main(
    conn: Connection,
    opts: SimulateOptions,
    flight: FormationFlight | None,
    run_dir: Path,
    plots: bool,
    log_level: int,
) -> None:
    """The ground's process: the layout's ground node, replayed step by step. What the
    one-process run would raise for the run's files or options goes back to be raised
    there; anything else is a bug, its traceback here and the exit code there."""
    logging.basicConfig(level=log_level, format="%(levelname)s %(name)s: %(message)s")
    try:
        layout = RunLayout.of(opts, flight)
        ground = layout.ground_node(load_dialect(), layout.signing())
        with GroundService(ground, run_dir, layout.record, plots=plots) as service:
            end_s = _replay(conn, ground, service)
            service.pump(end_s)
            summary = service.finish()
    except (OSError, sqlite3.Error, ValueError) as exc:
        conn.send(("error", exc))
        return
    log.debug("ground process %d done", os.getpid())
    conn.send(("summary", summary))


def _replay(conn: Connection, ground: GroundNode, service: GroundService) -> float:
    """Each step as the network took it: the ground's own timers due before it, then at
    its time its timer if due, its datagrams in order, the store. Returns the end time."""
    now = -1.0e9
    while True:
        batch: list[Step] | float = conn.recv()
        if isinstance(batch, float):
            end_s = batch
            break
        for t_s, received in batch:
            now = _own_steps(ground, service, now, t_s)
            now = max(now, t_s)
            due = ground.next_timer()
            if due is not None and due <= now:  # as the network asks, done or not
                ground.handle_timer(now)
            for src, data in received:
                ground.receive_datagram(data, src, now)
            ground.datagrams_to_send()  # to the GCS outputs: no one listens in memory
            service.pump(now)
    now = _own_steps(ground, service, now, float("inf"))
    return max(now, end_s)


def _own_steps(ground: GroundNode, service: GroundService, now: float, before_s: float) -> float:
    """The steps the network took for the ground's timers alone, before ``before_s``."""
    while not ground.done and (due := ground.next_timer()) is not None and due < before_s:
        now = max(now, due)
        ground.handle_timer(now)
        ground.datagrams_to_send()
        service.pump(now)
    return now
