"""The thin asyncio shell: moves datagrams between a UDP socket and a sans-I/O node.

After aioquic's adapter: the datagram callback hands each datagram to the
node with its source address and the sim time read from the shared
timebase, one timer handle is re-armed for the node's next timer after
every call, and whatever the node wants sent goes to the address it names.
Nothing here decides anything: no routing, no name lookup (addresses are
resolved before the run), no storage. A send error is counted, never fatal.
(A bounded queue between the callback and the node, hypercorn's way, cost a
task switch per datagram, a fifth of the leader's CPU at 250 frames a second.)
"""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from protocol.ports import Address
from protocol.timebase import Timebase

__all__ = ["IDLE_TICK_S", "Node", "ShellStats", "bind_udp", "first_of", "send_all", "serve"]

log = logging.getLogger(__name__)

#: With no timer left, the shell still calls ``on_idle`` this often (wall s).
IDLE_TICK_S = 0.05
#: Receive buffer of every socket: a burst of a whole frame waits there.
RCVBUF_BYTES = 4 << 20


class Node(Protocol):
    """The sans-I/O interface every node offers its shell."""

    done: bool

    def receive_datagram(self, data: bytes, addr: Address, now_s: float) -> None: ...

    def datagrams_to_send(self) -> list[tuple[Address, bytes]]: ...

    def next_timer(self) -> float | None: ...

    def handle_timer(self, now_s: float) -> None: ...


@dataclass
class ShellStats:
    received: int = 0
    sent: int = 0
    send_errors: int = 0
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


def send_all(
    transport: asyncio.DatagramTransport, out: list[tuple[Address, bytes]], stats: ShellStats
) -> None:
    """Send each (address, datagram), counting it; a send error is counted, never fatal."""
    for addr, data in out:
        try:
            transport.sendto(data, addr)
            stats.sent += 1
        except OSError as exc:
            stats.send_errors += 1
            log.debug("send to %s failed: %s", addr, exc)


async def first_of(*events: asyncio.Event) -> None:
    """Wait until any of ``events`` is set (a shutdown, or the end of the run)."""
    waits = [asyncio.ensure_future(e.wait()) for e in events]
    try:
        await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for fut in waits:
            fut.cancel()


def bind_udp(bind: Address) -> socket.socket:
    """A UDP socket bound to ``bind`` with a 4 MiB receive buffer."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
    try:
        sock.bind(bind)
    except OSError:
        sock.close()
        raise
    return sock


class _Shell:
    """One node on one socket: the callbacks and the timer of :func:`serve`."""

    def __init__(
        self,
        node: Node,
        timebase: Timebase,
        on_idle: Callable[[], None] | None,
    ) -> None:
        self.node = node
        self.timebase = timebase
        self.on_idle = on_idle
        self.stats = ShellStats()
        self.finished = asyncio.Event()
        self.loop = asyncio.get_running_loop()
        self.transport: asyncio.DatagramTransport | None = None
        self.timer: asyncio.TimerHandle | None = None

    def flush(self) -> None:
        assert self.transport is not None
        send_all(self.transport, self.node.datagrams_to_send(), self.stats)

    def after_call(self) -> None:
        self.flush()
        if self.on_idle is not None:
            self.on_idle()
        if self.node.done:
            self.finished.set()
            return
        self.arm()

    def arm(self) -> None:
        """(Re)schedule the node's next timer.

        A timer already due no later than the new one stays: cancelling and
        re-making it on every datagram would starve it whenever datagrams come
        faster than they are handled (the loop runs I/O callbacks first, and a
        cancelled handle that was ready is skipped), so a busy member would
        never send its slot.
        """
        t_next = self.node.next_timer()
        if t_next is None:
            if self.timer is not None:
                self.timer.cancel()
            self.timer = self.loop.call_later(IDLE_TICK_S, self.on_timer)  # keep on_idle ticking
            return
        delay = max(0.0, self.timebase.wall(t_next) - time.time())
        when = self.loop.time() + delay
        if self.timer is not None:
            if not self.timer.cancelled() and self.timer.when() <= when:
                return
            self.timer.cancel()
        self.timer = self.loop.call_later(delay, self.on_timer)

    # try/finally, not except: a bug in a node is reported by asyncio's exception
    # handler, and the node is still driven (its timer re-armed, its output sent)

    def on_timer(self) -> None:
        self.timer = None
        self.stats.timer_calls += 1
        try:
            self.node.handle_timer(self.timebase.sim(time.time()))
        finally:
            self.after_call()

    def on_datagram(self, data: bytes, addr: Address) -> None:
        self.stats.received += 1
        try:
            self.node.receive_datagram(data, addr, self.timebase.sim(time.time()))
        finally:
            self.after_call()

    def close(self) -> None:
        if self.timer is not None:
            self.timer.cancel()
        if self.transport is not None:
            self.flush()
            self.transport.close()


async def serve(
    node: Node,
    *,
    sock: socket.socket,
    timebase: Timebase,
    shutdown: asyncio.Event | None = None,
    on_idle: Callable[[], None] | None = None,
) -> ShellStats:
    """Run ``node`` on the bound UDP socket ``sock`` until it is done or shut down.

    Bind with :func:`bind_udp` before the run starts: what arrives early
    waits in the kernel's buffer. ``on_idle`` is called after every call of
    the node (the ground's store and live table hang there).
    """
    shell = _Shell(node, timebase, on_idle)
    transport, _ = await shell.loop.create_datagram_endpoint(
        lambda: _Endpoint(shell.on_datagram), sock=sock
    )
    shell.transport = transport
    stop = shutdown or asyncio.Event()
    try:
        shell.arm()
        await first_of(stop, shell.finished)
    finally:
        shell.close()
    return shell.stats
