"""The thin asyncio shell: moves datagrams between a UDP socket and a node.

Destinations are the node's names, mapped by ``addresses``, and three of
the shell's own: "sender" (the source of the datagram being handled),
"register-sender" (keep that source as a GCS client) and "clients" (every
client kept).

After aioquic's adapter: the datagram callback hands each datagram to the
node with the sim time read from the shared timebase, one timer handle is
re-armed for the node's next timer after every call, and whatever the node
wants sent is sent at once. Nothing here decides anything. (A bounded queue
between the callback and the node, hypercorn's way, cost a task switch per
datagram, a fifth of the leader's CPU at 250 frames a second.)
"""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from protocol.timebase import Timebase

__all__ = ["Node", "ShellStats", "bind_udp", "serve"]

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
    send_errors: int = 0
    unknown_destinations: int = 0
    timer_calls: int = 0


class _Endpoint(asyncio.DatagramProtocol):
    """Feeds each datagram to the node as it arrives (aioquic's pattern)."""

    def __init__(self, on_datagram: Callable[[bytes, Address], None]) -> None:
        self.on_datagram = on_datagram

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        self.on_datagram(data, (str(addr[0]), int(addr[1])))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable from a peer not up yet: it is UDP
        log.debug("udp error: %s", exc)


def bind_udp(bind: Address) -> socket.socket:
    """A UDP socket bound to ``bind`` with a 4 MiB receive buffer."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind(bind)
    return sock


async def serve(
    node: Node,
    *,
    bind: Address,
    addresses: dict[str, Address],
    timebase: Timebase,
    shutdown: asyncio.Event | None = None,
    on_idle: Callable[[], None] | None = None,
    sock: socket.socket | None = None,
) -> ShellStats:
    """Run ``node`` on a UDP socket bound to ``bind`` until it is done or shut down.

    ``sock``, when given, is that socket already bound (see :func:`bind_udp`):
    what arrives before the run starts waits in the kernel's buffer.

    Datagrams go to the node as they arrive, timers are re-armed after every
    call, and whatever the node wants sent is sent at once.
    """
    loop = asyncio.get_running_loop()
    stats = ShellStats()
    finished = asyncio.Event()
    resolved: dict[str, Address] = {}
    timer: list[asyncio.TimerHandle | None] = [None]
    transport_box: list[asyncio.DatagramTransport] = []
    source: list[Address | None] = [None]  # of the datagram being handled: "sender"
    clients: set[Address] = set()  # what the node asked to keep as GCS clients

    def flush() -> None:
        transport = transport_box[0]
        for dest, data in node.datagrams_to_send():
            if dest == "register-sender":  # the node: this sender is a GCS client
                if source[0] is not None and source[0] != addresses.get("gcs"):
                    clients.add(source[0])
                continue
            if dest in ("sender", "clients"):
                targets = [source[0]] if dest == "sender" else sorted(clients)
                for addr in targets:
                    if addr is not None:
                        transport.sendto(data, addr)
                        stats.sent += 1
                continue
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

    def after_call() -> None:
        flush()
        if on_idle is not None:
            on_idle()
        if node.done:
            finished.set()
            return
        arm()

    def arm() -> None:
        if timer[0] is not None:
            timer[0].cancel()
        t_next = node.next_timer()
        if t_next is None:
            timer[0] = loop.call_later(0.05, on_timer)  # keep on_idle ticking
            return
        delay = max(0.0, timebase.wall(t_next) - time.time())
        timer[0] = loop.call_later(delay, on_timer)

    def on_timer() -> None:
        timer[0] = None
        source[0] = None
        stats.timer_calls += 1
        node.handle_timer(timebase.sim(time.time()))
        after_call()

    def on_datagram(data: bytes, addr: Address) -> None:
        stats.received += 1
        source[0] = addr
        node.receive_datagram(data, timebase.sim(time.time()))
        after_call()
        source[0] = None

    if sock is None:
        sock = bind_udp(bind)
    transport, _ = await loop.create_datagram_endpoint(lambda: _Endpoint(on_datagram), sock=sock)
    transport_box.append(transport)
    stop = shutdown or asyncio.Event()
    try:
        arm()
        stopper = asyncio.ensure_future(stop.wait())
        done_wait = asyncio.ensure_future(finished.wait())
        await asyncio.wait({stopper, done_wait}, return_when=asyncio.FIRST_COMPLETED)
        for fut in (stopper, done_wait):
            fut.cancel()
    finally:
        if timer[0] is not None:
            timer[0].cancel()
        flush()
        transport.close()
    return stats
