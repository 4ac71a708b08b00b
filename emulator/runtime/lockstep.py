"""The lockstep shell: a node driven by the clock's grants, not by the wall clock.

:mod:`protocol.lockstep` has the protocol and the clock's state machine; this
module is the asyncio around them. :func:`serve_lockstep` replaces
:func:`emulator.runtime.shell.serve` for one node: on a grant it fires the
node's timers up to the granted sim time, each at its own time and in order,
as the in-memory network does; datagrams are handed to the node at the
current sim time; after each of those it reports its counts to the clock.
:func:`serve_clock` runs the clock on its own socket (in the ground's
process). Nothing here reads the wall clock for sim time: wall time only
paces the resends of a report or a grant a datagram may have lost, and the
silence after which a process gives up on a clock that is gone.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from collections.abc import Callable, Mapping
from typing import cast

from emulator.runtime.shell import Node, ShellStats, _Endpoint, first_of, send_all
from protocol import lockstep
from protocol.lockstep import Finish, Grant, LockstepClock, Report
from protocol.ports import Address, Peers

__all__ = [
    "LockstepError",
    "LockstepNode",
    "participants",
    "serve_clock",
    "serve_lockstep",
    "uav_index",
]

log = logging.getLogger(__name__)

#: A report with no answer is sent again after this (wall s): a datagram lost.
RESEND_S = 0.25
#: A process that hears nothing from the clock for this long gives up (wall s).
SILENCE_S = 60.0
#: The clock logs who it waits for when a step takes longer than this (wall s).
STALL_S = 10.0
#: A node whose timer does not move when fired is a bug: stop after this many.
MAX_TIMER_CALLS = 10_000


class LockstepError(RuntimeError):
    """The clock went silent, or a node's timers did not advance."""


def participants(peers: Peers) -> dict[int, Address]:
    """Every process of the run by its index: 0 the ground, then the UAVs by sysid."""
    out = {0: peers.ground}
    for sysid in sorted(peers.uavs):
        out[uav_index(peers, sysid)] = peers.uavs[sysid]
    return out


def uav_index(peers: Peers, sysid: int) -> int:
    """UAV ``sysid``'s index in :func:`participants` (the ground is 0)."""
    return 1 + sorted(peers.uavs).index(sysid)


class LockstepNode:
    """A node under the clock's grants, sans-I/O: what the shell and the tests drive.

    Counts the datagrams to and from every process of the run (by port: a
    datagram's source is the sender's socket), fires the node's timers on a
    grant and makes the reports. ``peers``: :func:`participants`. ``start_s``: the
    sim time of what arrives before the first grant (the run's first frame).
    """

    def __init__(
        self, node: Node, me: int, peers: Mapping[int, Address], start_s: float = 0.0
    ) -> None:
        self.node = node
        self.me = me
        n = len(peers)
        self.index = {addr[1]: i for i, addr in peers.items()}
        self.sent = [0] * n
        self.received = [0] * n
        self.seq = 0
        self.step = -1
        self.now_s = start_s
        self.timer_calls = 0

    def datagrams_to_send(self) -> list[tuple[Address, bytes]]:
        """The node's output, counted (the shell sends every one of them)."""
        out = self.node.datagrams_to_send()
        for addr, _ in out:
            i = self.index.get(addr[1])
            if i is not None:
                self.sent[i] += 1
        return out

    def receive_datagram(self, data: bytes, addr: Address) -> None:
        i = self.index.get(addr[1])
        if i is not None:
            self.received[i] += 1
        self.node.receive_datagram(data, addr, self.now_s)

    def run_step(self, grant: Grant) -> list[tuple[Address, bytes]]:
        """Every timer up to the grant, each at its own time and in order (as the
        in-memory network fires them); returns what they sent, counted."""
        out: list[tuple[Address, bytes]] = []
        try:
            for _ in range(MAX_TIMER_CALLS):
                t = self.node.next_timer()
                if t is None or t > grant.until_s or self.node.done:
                    break
                self.now_s = max(self.now_s, t)
                self.timer_calls += 1
                self.node.handle_timer(self.now_s)
                out += self.datagrams_to_send()
                if not self.node.done and self.node.next_timer() == t:
                    raise LockstepError(f"a timer at sim {t} s did not move when fired")
            self.now_s = max(self.now_s, grant.until_s)
        finally:
            self.step = grant.step
        return out

    def report(self) -> Report:
        self.seq += 1
        t = None if self.node.done else self.node.next_timer()
        return Report(
            self.me,
            self.seq,
            self.step,
            self.node.done,
            lockstep.NO_TIMER if t is None else t,
            tuple(self.sent),
            tuple(self.received),
        )


class _Participant:
    """The asyncio around one :class:`LockstepNode`: the callbacks of :func:`serve_lockstep`."""

    def __init__(
        self,
        node: Node,
        me: int,
        peers: Mapping[int, Address],
        clock: Address,
        on_idle: Callable[[float], None] | None,
        start_s: float,
    ) -> None:
        self.core = LockstepNode(node, me, peers, start_s)
        self.clock = clock
        self.on_idle = on_idle
        self.stats = ShellStats()
        self.finished = asyncio.Event()
        self.failed: LockstepError | None = None
        self.loop = asyncio.get_running_loop()
        self.transport: asyncio.DatagramTransport | None = None
        self.last_heard = time.monotonic()
        self._report_pending = False
        self._resend: asyncio.TimerHandle | None = None

    def send(self, out: list[tuple[Address, bytes]]) -> None:
        assert self.transport is not None
        send_all(self.transport, out, self.stats)

    def report(self) -> None:
        self._report_pending = False
        assert self.transport is not None
        try:
            self.transport.sendto(lockstep.encode(self.core.report()), self.clock)
        except OSError as exc:  # the clock not bound yet: the resend tries again
            log.debug("report to the clock %s failed: %s", self.clock, exc)
        if self._resend is not None:
            self._resend.cancel()
        self._resend = self.loop.call_later(RESEND_S, self._resend_report)

    def _resend_report(self) -> None:
        self._resend = None
        if self.finished.is_set():
            return
        if time.monotonic() - self.last_heard > SILENCE_S:
            self.failed = LockstepError(
                f"no word from the lockstep clock at {self.clock[0]}:{self.clock[1]} "
                f"for {SILENCE_S:.0f} s (step {self.core.step})"
            )
            self.finished.set()
            return
        self.report()

    def report_soon(self) -> None:
        """One report after this burst of datagrams (not one per datagram)."""
        if not self._report_pending:
            self._report_pending = True
            self.loop.call_soon(self.report)

    def on_datagram(self, data: bytes, addr: Address) -> None:
        if lockstep.is_control(data):
            self.on_control(data, addr)
            return
        self.stats.received += 1
        try:
            self.core.receive_datagram(data, addr)
        finally:
            self.after_call()
            self.report_soon()

    def on_control(self, data: bytes, addr: Address) -> None:
        try:
            msg = lockstep.decode(data)
        except ValueError as exc:
            log.warning("from %s:%d: %s", addr[0], addr[1], exc)
            return
        self.last_heard = time.monotonic()
        if isinstance(msg, Finish):
            self.finished.set()
        elif isinstance(msg, Grant):
            if msg.step == self.core.step + 1:
                try:
                    self.send(self.core.run_step(msg))
                finally:
                    self.after_call()
                    self.report()
            elif msg.step <= self.core.step:
                self.report()  # the clock missed this step's report: tell it again

    def after_call(self) -> None:
        self.send(self.core.datagrams_to_send())
        if self.on_idle is not None:
            self.on_idle(self.core.now_s)

    def close(self) -> None:
        if self._resend is not None:
            self._resend.cancel()
        if self.transport is not None:
            self.send(self.core.datagrams_to_send())
            self.transport.close()


async def serve_lockstep(
    node: Node,
    *,
    sock: socket.socket,
    me: int,
    peers: Peers,
    shutdown: asyncio.Event | None = None,
    on_idle: Callable[[float], None] | None = None,
    start_s: float = 0.0,
) -> ShellStats:
    """Run ``node`` under the lockstep clock at ``peers.clock`` until it finishes the run.

    ``me``: this process's index in :func:`participants`. ``on_idle`` gets the
    sim time after every call of the node (the ground's store hangs there);
    ``start_s``: the sim time of the run's first frame.
    Raises :class:`LockstepError` if the clock falls silent for ``SILENCE_S``.
    """
    if peers.clock is None:
        raise ValueError("lockstep needs the clock's address (Peers.clock)")
    shell = _Participant(node, me, participants(peers), peers.clock, on_idle, start_s)
    transport, _ = await shell.loop.create_datagram_endpoint(
        lambda: _Endpoint(shell.on_datagram), sock=sock
    )
    shell.transport = transport
    stop = shutdown or asyncio.Event()
    try:
        shell.report()  # here, with my first timer: the clock starts when all are
        await first_of(stop, shell.finished)
    finally:
        shell.close()
    if shell.failed is not None:
        raise shell.failed
    shell.stats.timer_calls = shell.core.timer_calls
    return shell.stats


class _ClockEndpoint(asyncio.DatagramProtocol):
    """The clock's socket: reports in, grants out to every process's address."""

    def __init__(self, clock: LockstepClock, addresses: Mapping[int, Address]) -> None:
        self.clock = clock
        self.addresses = dict(addresses)
        self.transport: asyncio.DatagramTransport | None = None
        self.finished = asyncio.Event()
        self.steps = 0
        self.reports = 0
        self.last_step_wall = time.monotonic()
        self.warned_at = 0.0

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def _send(self, msg: Grant | Finish, to: list[Address]) -> None:
        assert self.transport is not None
        data = lockstep.encode(msg)
        for addr in to:
            try:
                self.transport.sendto(data, addr)
            except OSError as exc:  # a process not bound yet, or gone: its resend asks
                log.debug("grant to %s failed: %s", addr, exc)

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        try:
            msg = lockstep.decode(data)
            if not isinstance(msg, Report):
                raise ValueError(f"the clock takes reports, got {type(msg).__name__}")
            out = self.clock.report(msg)
        except ValueError as exc:
            log.warning("lockstep clock, from %s:%s: %s", addr[0], addr[1], exc)
            return
        self.reports += 1
        if out is None:
            # it missed the last grant, or the finish: tell it again
            again = self.clock.current()
            if again is not None and (self.clock.finished or msg.step < self.clock.step):
                self._send(again, [self.addresses[msg.who]])
            self._check_stall()
            return
        self.steps += 1
        self.last_step_wall = time.monotonic()
        self._send(out, list(self.addresses.values()))
        if isinstance(out, Finish):
            self.finished.set()

    def _check_stall(self) -> None:
        now = time.monotonic()
        if now - self.last_step_wall > STALL_S and now - self.warned_at > STALL_S:
            self.warned_at = now
            why = "; ".join(self.clock.waiting_for()[:4])
            log.warning(
                "lockstep: step %d waits %.0f s: %s",
                self.clock.step,
                now - self.last_step_wall,
                why,
            )

    def error_received(self, exc: Exception) -> None:
        log.debug("lockstep clock: %s", exc)


async def serve_clock(
    sock: socket.socket, peers: Peers, window_s: float, shutdown: asyncio.Event | None = None
) -> LockstepClock:
    """The lockstep clock of the run on ``sock`` until every process is done.

    Grants go to each process's address in :func:`participants`; a Finish goes
    out again to any process that reports after the end (its Finish was lost).
    """
    addresses = participants(peers)
    clock = LockstepClock(len(addresses), window_s)
    loop = asyncio.get_running_loop()
    endpoint = _ClockEndpoint(clock, addresses)
    transport, _ = await loop.create_datagram_endpoint(lambda: endpoint, sock=sock)
    stop = shutdown or asyncio.Event()
    try:
        await first_of(stop, endpoint.finished)
        # linger a moment: a process whose Finish was lost reports again and hears it
        await asyncio.sleep(2 * RESEND_S)
    finally:
        transport.close()
    log.info("lockstep clock: %d steps, %d reports", endpoint.steps, endpoint.reports)
    return clock
