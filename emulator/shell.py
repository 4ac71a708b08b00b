"""The thin asyncio shell: moves datagrams between a UDP socket and a node.

After hypercorn and aioquic: the receive callback only enqueues into a
bounded queue (and drops on overflow: it is UDP); one loop feeds the node
datagrams and timer calls with the sim time read from the shared timebase,
and sends what the node wants sent. Nothing here decides anything.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from protocol.timebase import Timebase

__all__ = ["Node", "ShellStats", "serve"]

log = logging.getLogger(__name__)

Address = tuple[str, int]


class Node(Protocol):
    done: bool

    def receive_datagram(self, data: bytes, now_s: float) -> None: ...

    def datagrams_to_send(self) -> list[tuple[str, bytes]]: ...

    def next_timer(self) -> float | None: ...

    def handle_timer(self, now_s: float) -> None: ...


@dataclass
class ShellStats:
    received: int = 0
    sent: int = 0
    dropped_queue: int = 0
    send_errors: int = 0
    unknown_destinations: int = 0


class _Receiver(asyncio.DatagramProtocol):
    def __init__(self, queue: asyncio.Queue[bytes], stats: ShellStats) -> None:
        self.queue = queue
        self.stats = stats

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        try:
            self.queue.put_nowait(data)
        except asyncio.QueueFull:
            self.stats.dropped_queue += 1

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable from a peer not up yet: it is UDP
        log.debug("udp error: %s", exc)


async def serve(
    node: Node,
    *,
    bind: Address,
    addresses: dict[str, Address],
    timebase: Timebase,
    shutdown: asyncio.Event | None = None,
    on_idle: Callable[[], None] | None = None,
    queue_size: int = 4096,
) -> ShellStats:
    """Run ``node`` on a UDP socket bound to ``bind`` until it is done or shut down."""
    loop = asyncio.get_running_loop()
    stats = ShellStats()
    queue: asyncio.Queue[bytes] = asyncio.Queue(maxsize=queue_size)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind(bind)
    transport, _ = await loop.create_datagram_endpoint(lambda: _Receiver(queue, stats), sock=sock)
    stop = shutdown or asyncio.Event()
    resolved: dict[str, Address] = {}

    def flush() -> None:
        for dest, data in node.datagrams_to_send():
            addr = addresses.get(dest)
            if addr is None:
                stats.unknown_destinations += 1
                continue
            if dest not in resolved:
                resolved[dest] = (socket.gethostbyname(addr[0]), addr[1])
            try:
                transport.sendto(data, resolved[dest])
                stats.sent += 1
            except OSError as exc:
                stats.send_errors += 1
                log.debug("send to %s failed: %s", dest, exc)

    try:
        while not node.done and not stop.is_set():
            t_next = node.next_timer()
            now = time.time()
            deadline = timebase.wall(t_next) if t_next is not None else now + 0.05
            timeout = max(0.0, deadline - now)
            get = asyncio.ensure_future(queue.get())
            stopper = asyncio.ensure_future(stop.wait())
            await asyncio.wait({get, stopper}, timeout=timeout, return_when=asyncio.FIRST_COMPLETED)
            stopper.cancel()
            if not get.done():
                get.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await get
            if get.done() and not get.cancelled():
                node.receive_datagram(get.result(), timebase.sim(time.time()))
                stats.received += 1
                while not queue.empty():
                    node.receive_datagram(queue.get_nowait(), timebase.sim(time.time()))
                    stats.received += 1
            if t_next is not None and time.time() >= deadline:
                node.handle_timer(timebase.sim(time.time()))
            flush()
            if on_idle is not None:
                on_idle()
    finally:
        flush()
        transport.close()
    return stats
