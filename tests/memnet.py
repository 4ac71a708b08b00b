"""An in-memory network for sans-I/O nodes, on synthetic time (after h11's ConnectionPair)."""

from __future__ import annotations

from collections.abc import Mapping

from emulator.shell import Node


def run(nodes: Mapping[str, Node], *, max_steps: int = 10_000_000) -> float:
    """Run every node to completion; datagrams arrive at once. Returns the end time."""
    now = -1.0
    for _ in range(max_steps):
        timers = [(t, name) for name, n in nodes.items() if (t := n.next_timer()) is not None]
        if not timers or all(n.done for n in nodes.values()):
            return now
        now = max(now, min(timers)[0])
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
