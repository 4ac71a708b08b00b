"""The lockstep shell: a node driven by the clock's grants, not by the wall clock.

:mod:`protocol.lockstep` has the protocol and the clock's state machine; this
module is the asyncio around them. :func:`serve_lockstep` replaces
:func:`emulator.runtime.shells.shell.serve` for one node: on a grant it fires the
node's timers up to the granted sim time, each at its own time and in order,
as the in-memory network does; datagrams are handed to the node at the
current sim time; after each of those it reports its counts to the clock.
:func:`serve_clock` runs the clock on its own socket (in the ground's
process). Nothing here reads the wall clock for sim time: wall time only
paces the resends of a report or a grant a datagram may have lost, and the
silence after which a process gives up on a clock that is gone (and the
clock on processes that are gone).

Every message is authenticated under the run's :class:`protocol.lockstep.Auth`
and taken only from the address the run's layout gives its sender (the clock's
for grants, process i's for its reports) with a counter above the last one
seen from there. What fails is counted by reason (``rejected``) and ignored.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import logging
import math
import socket
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import cast

from emulator.runtime.shells.shell import Node, ShellStats, _Endpoint, first_of, send_all
from protocol import lockstep
from protocol.lockstep import (
    Auth,
    Finish,
    Grant,
    LockstepClock,
    RejectedError,
    ReplayWindow,
    Report,
)
from protocol.ports import Address, Peers

__all__ = [
    "ClockDesk",
    "ClockStats",
    "LockstepError",
    "LockstepNode",
    "LockstepStats",
    "participants",
    "run_auth",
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


@dataclass
class LockstepStats(ShellStats):
    """A participant's counts, where its sim time got to, and what it refused."""

    now_s: float = 0.0
    #: the clock said the run is over (not a shutdown)
    finished: bool = False
    rejected: dict[str, int] = field(default_factory=dict)


def run_auth(token: bytes | None, signing_key: bytes | None, fingerprint: str) -> Auth:
    """The run's lockstep authentication: from the handshake's token (and the signing
    key, if any). Without a handshake there is no token: the run's fingerprint
    stands in, and only the key (if any) and the addresses keep others out."""
    if token is None:
        token = hashlib.sha256(fingerprint.encode()).digest()[: lockstep.NONCE_BYTES]
        if signing_key is None:
            log.warning(
                "lockstep without a handshake token or a signing key: its messages are "
                "checked by address and run only (docs/SECURITY.md)"
            )
    return Auth.for_run(token, signing_key)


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
        self,
        node: Node,
        me: int,
        peers: Mapping[int, Address],
        start_s: float = 0.0,
        *,
        auth: Auth,
        clock: Address,
        window_s: float = math.inf,
    ) -> None:
        self.node = node
        self.me = me
        self.auth = auth
        self.clock = clock
        self.counter = 0
        self.from_clock = ReplayWindow()
        #: lockstep messages refused, by reason
        self.rejected: Counter[str] = Counter()
        n = len(peers)
        self.index = {addr[1]: i for i, addr in peers.items()}
        self.sent = [0] * n
        self.received = [0] * n
        self.seq = 0
        self.step = -1
        self.now_s = start_s
        self.timer_calls = 0
        #: the sim time one grant covers: a grant further ahead is refused
        self.window_s = window_s

    def report_datagram(self) -> bytes:
        """:meth:`report`, sealed: the datagram for the clock."""
        self.counter += 1
        return lockstep.encode(self.report(), self.auth, self.counter)

    def control(self, data: bytes, addr: Address) -> Grant | Finish | None:
        """The clock's message in ``data`` from ``addr``; None (counted in ``rejected``)
        for anything not from this run's clock, replayed, or out of bounds."""
        try:
            if addr != self.clock:
                raise RejectedError("out of layout", "a lockstep message not from the run's clock")
            msg, counter = lockstep.decode(data, self.auth)
            if isinstance(msg, Report):
                raise RejectedError("out of layout", "a report sent to a process, not the clock")
            if not self.from_clock.fresh(counter):
                raise RejectedError("replayed", f"counter {counter}")
            self.check(msg)
        except RejectedError as exc:
            if not self.rejected:
                log.warning("lockstep, from %s:%d: %s (counted from now on)", *addr, exc)
            self.rejected[exc.reason] += 1
            return None
        self.from_clock.take(counter)
        return msg

    def check(self, msg: Grant | Finish) -> None:
        """RejectedError (``out of bounds``) for what the clock of this run cannot send now.

        A grant reaches at most one window past the later of this node's sim time
        and its next timer (the clock's window starts at the earliest timer of all);
        a finish is of the step this node finished, once it is done.
        """
        if isinstance(msg, Finish):
            if msg.step != self.step or not self.node.done:
                state = "done" if self.node.done else "not done"
                raise RejectedError(
                    "out of bounds", f"finish of step {msg.step} at step {self.step} ({state})"
                )
            return
        if msg.step > self.step + 1:
            raise RejectedError("out of bounds", f"grant of step {msg.step} at step {self.step}")
        if msg.step == self.step + 1:
            t = self.node.next_timer()
            base = self.now_s if t is None else max(self.now_s, t)
            if not msg.until_s <= base + self.window_s + lockstep.EDGE_S:  # NaN too
                raise RejectedError(
                    "out of bounds",
                    f"grant of step {msg.step} until sim {msg.until_s} s, more than a "
                    f"window ({self.window_s} s) past {base} s",
                )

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
        auth: Auth,
        window_s: float,
    ) -> None:
        self.core = LockstepNode(
            node, me, peers, start_s, auth=auth, clock=clock, window_s=window_s
        )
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
            self.transport.sendto(self.core.report_datagram(), self.clock)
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
        msg = self.core.control(data, addr)
        if msg is None:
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
    auth: Auth,
    window_s: float,
    shutdown: asyncio.Event | None = None,
    on_idle: Callable[[float], None] | None = None,
    start_s: float = 0.0,
) -> LockstepStats:
    """Run ``node`` under the lockstep clock at ``peers.clock`` until it finishes the run.

    ``me``: this process's index in :func:`participants`; ``auth``: the run's
    lockstep authentication; ``window_s``: the sim time a grant covers (one
    TDMA frame). ``on_idle`` gets the sim time after every call of the node
    (the ground's store hangs there); ``start_s``: the sim time of the run's
    first frame. Raises :class:`LockstepError` if the clock falls silent for
    ``SILENCE_S``.
    """
    if peers.clock is None:
        raise ValueError("lockstep needs the clock's address (Peers.clock)")
    shell = _Participant(
        node, me, participants(peers), peers.clock, on_idle, start_s, auth, window_s
    )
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
    s = shell.stats
    return LockstepStats(
        s.received, s.sent, s.send_errors, shell.core.timer_calls, shell.core.now_s,
        shell.finished.is_set(), dict(shell.core.rejected),
    )  # fmt: skip


class ClockDesk:
    """The clock's side, sans-I/O: authenticated reports in, sealed grants out.

    ``addresses``: :func:`participants`. :meth:`receive` takes one datagram and
    returns what to send (the next grant or the finish to every process, the
    current one again to a process that missed it, or nothing).
    """

    def __init__(self, clock: LockstepClock, addresses: Mapping[int, Address], auth: Auth) -> None:
        self.clock = clock
        self.addresses = dict(addresses)
        self.auth = auth
        self.counter = 0
        #: the counters taken from each process
        self.counters = {i: ReplayWindow() for i in self.addresses}
        #: reports refused, by reason
        self.rejected: Counter[str] = Counter()
        self.steps = 0
        self.reports = 0

    def seal(self, msg: Grant | Finish) -> bytes:
        self.counter += 1
        return lockstep.encode(msg, self.auth, self.counter)

    def _accept(self, data: bytes, addr: Address) -> tuple[Report, int]:
        """The report in ``data`` if it is from its process of this run (else RejectedError)."""
        msg, counter = lockstep.decode(data, self.auth)
        if not isinstance(msg, Report):
            raise RejectedError(
                "out of layout", f"the clock takes reports, got {type(msg).__name__}"
            )
        if self.addresses.get(msg.who) != addr:
            raise RejectedError(
                "out of layout", f"report of process {msg.who} from another address"
            )
        if not self.counters[msg.who].fresh(counter):
            raise RejectedError("replayed", f"process {msg.who}: counter {counter}")
        return msg, counter

    def receive(self, data: bytes, addr: Address) -> list[tuple[Address, bytes]]:
        try:
            msg, counter = self._accept(data, addr)
            out = self.clock.report(msg)
            self.counters[msg.who].take(counter)  # only what the clock took
        except RejectedError as exc:
            if not self.rejected:
                log.warning("lockstep clock, from %s:%s: %s (counted from now on)", *addr, exc)
            self.rejected[exc.reason] += 1
            return []
        self.reports += 1
        if out is None:
            # it missed the last grant, or the finish: tell it again
            again = self.clock.current()
            if again is not None and (self.clock.finished or msg.step < self.clock.step):
                return [(self.addresses[msg.who], self.seal(again))]
            return []
        self.steps += 1
        data = self.seal(out)
        return [(a, data) for a in self.addresses.values()]


class _ClockEndpoint(asyncio.DatagramProtocol):
    """The clock's socket around a :class:`ClockDesk`."""

    def __init__(self, desk: ClockDesk) -> None:
        self.desk = desk
        self.clock = desk.clock
        self.transport: asyncio.DatagramTransport | None = None
        self.finished = asyncio.Event()
        self.last_step_wall = time.monotonic()
        self.last_report_wall = time.monotonic()
        self.warned_at = 0.0

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        assert self.transport is not None
        steps, reports = self.desk.steps, self.desk.reports
        for dest, out in self.desk.receive(data, (str(addr[0]), int(addr[1]))):
            try:
                self.transport.sendto(out, dest)
            except OSError as exc:  # a process not bound yet, or gone: its resend asks
                log.debug("grant to %s failed: %s", dest, exc)
        now = time.monotonic()
        if self.desk.reports != reports:
            self.last_report_wall = now
        if self.desk.steps != steps:
            self.last_step_wall = now
        if self.clock.finished:
            self.finished.set()
        self._check_stall()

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

    def silent_for(self) -> float:
        """Wall s since the last report accepted from any process."""
        return time.monotonic() - self.last_report_wall

    def error_received(self, exc: Exception) -> None:
        log.debug("lockstep clock: %s", exc)


@dataclass
class ClockStats:
    """How the clock's run went: its steps, whether it finished, what it refused."""

    steps: int
    reports: int
    finished: bool
    step: int
    rejected: dict[str, int]


async def serve_clock(
    sock: socket.socket,
    peers: Peers,
    window_s: float,
    *,
    auth: Auth,
    shutdown: asyncio.Event | None = None,
    silence_s: float = SILENCE_S,
) -> ClockStats:
    """The lockstep clock of the run on ``sock`` until every process is done.

    Grants go to each process's address in :func:`participants`; a Finish goes
    out again to any process that reports after the end (its Finish was lost).
    Raises :class:`LockstepError` naming what it waited for when no process of
    the run has reported for ``silence_s`` (wall s): a run never hangs.
    """
    addresses = participants(peers)
    clock = LockstepClock(len(addresses), window_s)
    loop = asyncio.get_running_loop()
    desk = ClockDesk(clock, addresses, auth)
    endpoint = _ClockEndpoint(desk)
    transport, _ = await loop.create_datagram_endpoint(lambda: endpoint, sock=sock)
    stop = shutdown or asyncio.Event()
    try:
        while not (stop.is_set() or endpoint.finished.is_set()):
            if endpoint.silent_for() > silence_s:
                why = "; ".join(clock.waiting_for()[:4]) or "nothing"
                raise LockstepError(
                    f"lockstep clock: no report from any process for {silence_s:.0f} s "
                    f"at step {clock.step} (waiting for: {why})"
                )
            endpoint._check_stall()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(first_of(stop, endpoint.finished), RESEND_S)
        if endpoint.finished.is_set():
            # linger a moment: a process whose Finish was lost reports again and hears it
            await asyncio.sleep(2 * RESEND_S)
    finally:
        transport.close()
        if desk.rejected:
            log.warning("lockstep clock refused %s", dict(desk.rejected))
    log.info("lockstep clock: %d steps, %d reports", desk.steps, desk.reports)
    return ClockStats(desk.steps, desk.reports, clock.finished, clock.step, dict(desk.rejected))
