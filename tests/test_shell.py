"""The asyncio shell over real UDP on loopback: it moves bytes and re-arms the timer."""

from __future__ import annotations

import asyncio
import socket
import time

import pytest

from emulator.runtime.shells.shell import bind_udp, serve
from protocol.ports import Address
from protocol.timebase import Timebase

pytestmark = pytest.mark.slow


class Echo:
    """Answers every datagram to its sender; one timer at sim 0.2 s sends a hello."""

    def __init__(self, hello_to: Address) -> None:
        self.done = False
        self.hello_to = hello_to
        self.seen: list[tuple[bytes, Address]] = []
        self._out: list[tuple[Address, bytes]] = []
        self._timer: float | None = 0.2

    def receive_datagram(self, data: bytes, addr: Address, now_s: float) -> None:
        self.seen.append((data, addr))
        self._out.append((addr, b"echo:" + data))
        self.done = data == b"bye"

    def datagrams_to_send(self) -> list[tuple[Address, bytes]]:
        out, self._out = self._out, []
        return out

    def next_timer(self) -> float | None:
        return self._timer

    def handle_timer(self, now_s: float) -> None:
        if self._timer is not None and now_s >= self._timer:
            self._timer = None
            self._out.append((self.hello_to, b"hello"))
            self._out.append((("127.0.0.1", 9), b"to a closed port"))  # never kills the socket


def sockets() -> tuple[socket.socket, socket.socket, int]:
    """A client socket, and the node's bound socket with its port (both from the OS)."""
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(5.0)
    sock = bind_udp(("127.0.0.1", 0))
    return client, sock, int(sock.getsockname()[1])


def test_shell_answers_the_sender_and_fires_the_timer() -> None:
    client, sock, port = sockets()
    node = Echo(client.getsockname())

    async def main() -> None:
        task = asyncio.ensure_future(serve(node, sock=sock, timebase=Timebase(time.time(), 1.0)))
        await asyncio.sleep(0.05)
        client.sendto(b"ping", ("127.0.0.1", port))
        await asyncio.sleep(0.4)
        client.sendto(b"bye", ("127.0.0.1", port))
        stats = await asyncio.wait_for(task, 5.0)
        assert stats.received == 2 and stats.timer_calls >= 1

    asyncio.run(main())
    got = {client.recv(100) for _ in range(3)}
    client.close()
    assert got == {b"echo:ping", b"hello", b"echo:bye"}
    assert [d for d, _ in node.seen] == [b"ping", b"bye"]


def test_bind_failure_is_an_os_error_naming_nothing_hidden() -> None:
    taken = bind_udp(("127.0.0.1", 0))
    try:
        with pytest.raises(OSError, match="Address already in use"):
            bind_udp(taken.getsockname())
    finally:
        taken.close()


class Faulty(Echo):
    """Raises on one datagram: the shell must keep driving it."""

    def receive_datagram(self, data: bytes, addr: Address, now_s: float) -> None:
        if data == b"boom":
            raise ZeroDivisionError("a bug in a node")
        super().receive_datagram(data, addr, now_s)


def test_a_node_that_raises_is_still_driven() -> None:
    client, sock, port = sockets()
    node = Faulty(client.getsockname())
    errors: list[object] = []

    async def main() -> None:
        asyncio.get_running_loop().set_exception_handler(lambda _loop, ctx: errors.append(ctx))
        task = asyncio.ensure_future(serve(node, sock=sock, timebase=Timebase(time.time(), 1.0)))
        await asyncio.sleep(0.05)
        client.sendto(b"boom", ("127.0.0.1", port))
        await asyncio.sleep(0.4)  # the timer at 0.2 s still fires
        client.sendto(b"bye", ("127.0.0.1", port))
        await asyncio.wait_for(task, 5.0)

    asyncio.run(main())
    got = {client.recv(100) for _ in range(2)}
    client.close()
    assert got == {b"hello", b"echo:bye"} and len(errors) == 1
