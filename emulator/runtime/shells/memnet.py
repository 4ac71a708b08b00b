"""The in-memory network: the same nodes as over UDP, routed by address, no sockets.

After h11's ConnectionPair: every node sits at the address it would have
over UDP; a datagram sent to an address reaches the node there at once, with
the sender's address as its source, exactly what a UDP socket delivers; a
datagram to an address where nothing listens is dropped and counted, as UDP
drops it. Time is synthetic: the network jumps to the earliest timer. Runs
are as deterministic as over UDP without loss, and as fast as the CPU.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Mapping

from emulator.runtime.shells.shell import Node
from protocol.ports import Address

__all__ = ["InMemoryNetwork"]

log = logging.getLogger(__name__)

#: Start of synthetic time: before any scenario's first timer.
_BEFORE_ANY_S = -1.0e9


class InMemoryNetwork:
    """Nodes by address; :meth:`run` drives them all to completion."""

    def __init__(self, nodes: Mapping[Address, Node] | None = None) -> None:
        self.nodes: dict[Address, Node] = dict(nodes or {})
        #: datagrams sent to an address where no node listens, by that address
        self.undelivered: Counter[Address] = Counter()
        self.delivered = 0
        self.now_s = _BEFORE_ANY_S

    def add(self, addr: Address, node: Node) -> None:
        if addr in self.nodes:
            raise ValueError(f"address {addr[0]}:{addr[1]} is already taken")
        self.nodes[addr] = node

    def deliver(self) -> None:
        """Deliver everything queued, and what that causes, at the current time."""
        pending = True
        while pending:
            pending = False
            for src, node in self.nodes.items():
                for dest, data in node.datagrams_to_send():
                    pending |= self._deliver_one(src, dest, data)

    def send(self, src: Address, dest: Address, data: bytes) -> None:
        """Inject one datagram from ``src`` (a client without a node) and deliver."""
        if self._deliver_one(src, dest, data):
            self.deliver()

    def _deliver_one(self, src: Address, dest: Address, data: bytes) -> bool:
        """Hand ``data`` to the node at ``dest``; False (and counted) if none listens."""
        target = self.nodes.get(dest)
        if target is None:
            self.undelivered[dest] += 1
            return False
        target.receive_datagram(data, src, self.now_s)
        self.delivered += 1
        return True

    def step(self) -> bool:
        """Advance to the earliest timer, fire every timer due, deliver. False when done."""
        # a node's timer moves only when it handles a timer or a datagram: asked once
        timers = [(t, n) for n in self.nodes.values() if (t := n.next_timer()) is not None]
        if not timers or all(n.done for n in self.nodes.values()):
            return False
        self.now_s = max(self.now_s, min(t for t, _ in timers))
        for t, node in timers:
            if t <= self.now_s:
                node.handle_timer(self.now_s)
        self.deliver()
        return True

    def run(self, *, until_s: float | None = None, max_steps: int = 10_000_000) -> float:
        """Step until every node is done (or sim time ``until_s``); returns the time."""
        for _ in range(max_steps):
            if until_s is not None and self._next_time() > until_s:
                self.now_s = max(self.now_s, until_s)
                return self.now_s
            if not self.step():
                return self.now_s
        raise RuntimeError(f"the in-memory network did not finish in {max_steps} steps")

    def _next_time(self) -> float:
        timers = [t for n in self.nodes.values() if (t := n.next_timer()) is not None]
        return min(timers, default=float("inf"))
