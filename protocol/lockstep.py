"""Lockstep: sim time advanced by messages, not by the wall clock (sans-I/O).

After ArduPilot's and PX4's lockstep SITL. A small clock role (it runs in the
ground process) grants every process of the run a window of sim time; a
process fires its timers in that window, in order, sends what they make, and
reports back. The clock grants the next window only when every process has
reported the last one and the network is quiet: for every pair of processes
(i, j), the datagrams i says it sent to j equal the datagrams j says it
received from i. A slow process therefore slows the run; it never loses a
slot, because nothing happens in sim time while a datagram is on its way.

Why the counts prove quiet (loopback and veth keep a pair's datagrams in
order): take the earliest datagram still in flight, from i to j. Sent
before i's last report, it is in i's count and j's count is short of it.
Sent after, i sent it because it received something after that report,
from some k; that datagram is not in i's received count, so it was sent
after k's last report too, and so on back to a send that some report
counts: the pair is short there. Every process also reports once more
after each burst of datagrams it handles, so the counts catch up.

The window: a grant covers every timer from the earliest one pending to
one TDMA frame later. That is safe because no datagram changes a decision
of its receiver sooner than a frame after it was sent (``lookahead_s``):
a member's beacon matters to the leader at the frame's fix deadline
(several frames on), the leader's two-way beacon goes a frame ahead of the
members' slots, and the ground decides nothing but the end of the run.
A grant per frame, not per timer, is what keeps the messages down to a
dozen a frame.

Messages are one UDP datagram each, a 4-byte magic that no MAVLink frame
starts with (0xFD or 0xFE), so a process tells them from MAVLink by the
first bytes.

Every message is authenticated (docs/SECURITY.md): it carries the run's
nonce, the sender's message counter and the first 16 bytes of an
HMAC-SHA256 under the run's lockstep key (:class:`Auth`). The key is
derived from the run's token, which the start handshake hands every
process, and from the signing key when the run has one. A receiver
refuses (:class:`RejectedError`, counted by reason) what fails the tag, what
belongs to another run, what repeats or goes behind a counter it has
seen, and what is out of bounds: a report of a step not granted yet, a
report whose counts go backwards or whose seq leaps ahead, a grant more
than one window ahead of the receiver or a finish of a step it has not
finished. None of them ends, stalls or advances a run.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
from dataclasses import dataclass, field

__all__ = [
    "MAGIC",
    "Auth",
    "Finish",
    "Grant",
    "LockstepClock",
    "RejectedError",
    "ReplayWindow",
    "Report",
    "decode",
    "encode",
    "is_control",
]

MAGIC = b"TSLK"
_GRANT, _REPORT, _FINISH = 1, 2, 3
#: magic, kind, the run's nonce, the sender's message counter
NONCE_BYTES = 16
_HEAD = struct.Struct(f"<4sB{NONCE_BYTES}sQ")
TAG_BYTES = 16
_GRANT_BODY = struct.Struct("<Id")
_REPORT_BODY = struct.Struct("<HIiBdH")
#: no timer pending (the process is done, or waits for datagrams only)
NO_TIMER = math.inf
#: a grant ends this far (sim s) short of the window's end: timers exactly one
#: frame after the earliest belong to the next window, whatever the rounding
EDGE_S = 1e-6
#: a report's seq may pass the last one seen by at most this much (it grows by one
#: a report; a leap further is not a report of this run's process)
MAX_SEQ_LEAP = 1 << 16
_KEY_LABEL = b"telemetric-sitl lockstep v1"


class RejectedError(ValueError):
    """A lockstep message refused: ``reason`` is what the counters count it as."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass
class ReplayWindow:
    """The counters seen from one sender (DTLS's sliding window): each counter is taken
    once, late ones within ``WINDOW`` of the highest too (UDP may reorder)."""

    WINDOW = 64
    highest: int = -1
    #: bit i: counter ``highest - i`` was taken
    seen: int = 0

    def fresh(self, counter: int) -> bool:
        """Whether ``counter`` is new (not taken, not too old); does not take it."""
        if counter > self.highest:
            return True
        back = self.highest - counter
        return back < self.WINDOW and not (self.seen >> back) & 1

    def take(self, counter: int) -> None:
        if counter > self.highest:
            shift = counter - self.highest
            self.seen = ((self.seen << shift) | 1) & ((1 << self.WINDOW) - 1)
            self.highest = counter
        else:
            self.seen |= 1 << (self.highest - counter)


@dataclass(frozen=True)
class Auth:
    """A run's lockstep authentication: the HMAC key and the run's nonce."""

    key: bytes
    nonce: bytes

    def __post_init__(self) -> None:
        if len(self.nonce) != NONCE_BYTES:
            raise ValueError(f"a lockstep nonce is {NONCE_BYTES} bytes, got {len(self.nonce)}")
        if len(self.key) < NONCE_BYTES:
            raise ValueError(f"a lockstep key is at least {NONCE_BYTES} bytes, got {len(self.key)}")

    @classmethod
    def for_run(cls, token: bytes, signing_key: bytes | None = None) -> Auth:
        """The run's lockstep key: from its token and, if it has one, its signing key
        (then a process that has the token but not the key cannot take part)."""
        if len(token) != NONCE_BYTES:
            raise ValueError(f"a run token is {NONCE_BYTES} bytes, got {len(token)}")
        secret = token if signing_key is None else signing_key + token
        return cls(hmac.new(secret, _KEY_LABEL + token, hashlib.sha256).digest(), token)

    def tag(self, data: bytes | memoryview) -> bytes:
        return hmac.new(self.key, data, hashlib.sha256).digest()[:TAG_BYTES]


@dataclass(frozen=True)
class Grant:
    """Fire every timer at or before ``until_s`` (sim s); this is step ``step``."""

    step: int
    until_s: float


@dataclass(frozen=True)
class Report:
    """A process's state after a step (or a burst of datagrams within one).

    ``sent[j]`` and ``received[j]``: datagrams to and from process j since the
    start, over the run's own addresses only (a GCS is not counted).
    ``seq`` orders one process's reports (a late datagram never rolls one back).
    ``step``: the last step it finished (-1 before the first grant).
    """

    who: int
    seq: int
    step: int
    done: bool
    next_timer_s: float
    sent: tuple[int, ...]
    received: tuple[int, ...]


@dataclass(frozen=True)
class Finish:
    """Every process is done: stop."""

    step: int


Message = Grant | Report | Finish


def is_control(data: bytes) -> bool:
    return data[:4] == MAGIC


def _body(msg: Message) -> tuple[int, bytes]:
    if isinstance(msg, Grant):
        return _GRANT, _GRANT_BODY.pack(msg.step, msg.until_s)
    if isinstance(msg, Finish):
        return _FINISH, _GRANT_BODY.pack(msg.step, 0.0)
    n = len(msg.sent)
    if len(msg.received) != n:
        raise ValueError(f"sent has {n} counts, received {len(msg.received)}")
    body = _REPORT_BODY.pack(msg.who, msg.seq, msg.step, msg.done, msg.next_timer_s, n)
    return _REPORT, body + struct.pack(f"<{2 * n}I", *msg.sent, *msg.received)


def encode(msg: Message, auth: Auth, counter: int) -> bytes:
    """``msg`` as one datagram, the ``counter``-th message of its sender, with its tag."""
    kind, body = _body(msg)
    data = _HEAD.pack(MAGIC, kind, auth.nonce, counter) + body
    return data + auth.tag(data)


def decode(data: bytes, auth: Auth) -> tuple[Message, int]:
    """A control message and its sender's counter; :class:`RejectedError` naming what is
    wrong with ``data`` (``malformed``, ``forged``, ``other run``)."""
    if len(data) < _HEAD.size + TAG_BYTES or not is_control(data):
        raise RejectedError("malformed", f"not a lockstep message: {data[:8]!r}")
    _, kind, nonce, counter = _HEAD.unpack_from(data)
    view = memoryview(data)
    if not hmac.compare_digest(auth.tag(view[:-TAG_BYTES]), data[-TAG_BYTES:]):
        why = "of another run" if nonce != auth.nonce else "under another key, or altered"
        reason = "other run" if nonce != auth.nonce else "forged"
        raise RejectedError(reason, f"lockstep message (kind {kind}) {why}")
    off, end = _HEAD.size, len(data) - TAG_BYTES
    try:
        if kind in (_GRANT, _FINISH):
            step, until = _GRANT_BODY.unpack_from(data, off)
            if off + _GRANT_BODY.size != end:
                raise struct.error(f"{end - off} bytes of body, expected {_GRANT_BODY.size}")
            return (Grant(step, until) if kind == _GRANT else Finish(step)), counter
        if kind == _REPORT:
            who, seq, step, done, next_s, n = _REPORT_BODY.unpack_from(data, off)
            if off + _REPORT_BODY.size + 8 * n != end:
                raise struct.error(f"{end - off} bytes of body for {n} counts")
            counts = struct.unpack_from(f"<{2 * n}I", data, off + _REPORT_BODY.size)
            return Report(who, seq, step, bool(done), next_s, counts[:n], counts[n:]), counter
    except struct.error as exc:
        why = f"truncated lockstep message (kind {kind}): {exc}"
        raise RejectedError("malformed", why) from None
    raise RejectedError("malformed", f"unknown lockstep message kind {kind}")


@dataclass
class LockstepClock:
    """The clock role: reports in, grants out. ``processes``: how many take part
    (their ``who`` is 0..processes-1); ``window_s``: the sim time one grant covers."""

    processes: int
    window_s: float
    step: int = -1
    until_s: float = -math.inf
    finished: bool = False
    reports: list[Report | None] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.processes < 1:
            raise ValueError(f"processes: expected at least 1, got {self.processes}")
        if not (math.isfinite(self.window_s) and self.window_s > 2 * EDGE_S):
            raise ValueError(
                f"window_s: expected a finite time > {2 * EDGE_S} s, got {self.window_s}"
            )
        self.reports = [None] * self.processes

    def current(self) -> Grant | Finish | None:
        """What a process that missed it should be told again (None before the start)."""
        if self.finished:
            return Finish(self.step)
        return None if self.step < 0 else Grant(self.step, self.until_s)

    def report(self, r: Report) -> Grant | Finish | None:
        """Take one report; the next grant (or the finish) when the run may go on."""
        if not 0 <= r.who < self.processes or len(r.sent) != self.processes:
            raise RejectedError(
                "out of layout",
                f"report from process {r.who} with {len(r.sent)} counts; this run has "
                f"{self.processes} processes",
            )
        old = self.reports[r.who]
        self._check_bounds(r, old)
        if old is None or r.seq > old.seq:
            self.reports[r.who] = r
        return None if self.finished else self._advance()

    def _check_bounds(self, r: Report, old: Report | None) -> None:
        """What no process of this run can report (RejectedError ``out of bounds``)."""
        why = None
        if r.step > self.step:
            why = f"step {r.step}, but the clock has granted up to step {self.step}"
        elif math.isnan(r.next_timer_s):
            why = "a next timer that is NaN"
        elif old is not None and r.seq > old.seq:
            if r.seq - old.seq > MAX_SEQ_LEAP:
                why = f"seq {r.seq} leaps from {old.seq}"
            elif r.step < old.step:
                why = f"step {r.step} after step {old.step}"
            elif any(
                a < b for a, b in zip(r.sent + r.received, old.sent + old.received, strict=True)
            ):
                why = "counts lower than its last report's"
        if why is not None:
            raise RejectedError("out of bounds", f"report from process {r.who}: {why}")

    def waiting_for(self) -> list[str]:
        """Why the clock has not granted the next step: what each process still owes."""
        why = []
        for i, r in enumerate(self.reports):
            if r is None or r.step < self.step:
                why.append(f"process {i}: no report of step {self.step}")
                continue
            for j, s in enumerate(self.reports):
                if s is not None and r.sent[j] != s.received[i]:
                    why.append(f"process {j}: received {s.received[i]} of {r.sent[j]} from {i}")
        return why

    def _quiet(self) -> bool:
        reports = self.reports
        for r in reports:
            if r is None or r.step < self.step:
                return False
        for i, r in enumerate(reports):
            for j, s in enumerate(reports):
                assert r is not None and s is not None
                if r.sent[j] != s.received[i]:
                    return False
        return True

    def _advance(self) -> Grant | Finish | None:
        if not self._quiet():
            return None
        reports = [r for r in self.reports if r is not None]
        if all(r.done for r in reports):
            self.finished = True
            return Finish(self.step)
        first = min(r.next_timer_s for r in reports)
        if not math.isfinite(first):
            # nobody has a timer but somebody is not done: give it the next window
            first = self.until_s + EDGE_S
        self.step += 1
        self.until_s = max(first, self.until_s) + self.window_s - EDGE_S
        return Grant(self.step, self.until_s)
