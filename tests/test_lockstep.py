"""Lockstep: the protocol, the clock, and the nodes under it on a slow, shuffling network."""

from __future__ import annotations

import collections
import collections.abc
import math
import random
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from emulator.modes.simulate import build_network, simulate
from emulator.plan.scenario import DEFAULT_SCENARIO
from emulator.runtime.run.layout import RunLayout
from emulator.runtime.run.options import SimulateOptions
from emulator.runtime.shells.lockstep import ClockDesk, LockstepNode, participants, run_auth
from ground.service import GroundService
from protocol import lockstep
from protocol.lockstep import (
    EDGE_S,
    Auth,
    Finish,
    Grant,
    LockstepClock,
    RejectedError,
    Report,
)
from protocol.ports import Address, Peers

SCENARIOS = Path(DEFAULT_SCENARIO).parent
AUTH = Auth.for_run(bytes(range(16)))


def _report(
    who: int, seq: int, step: int, sent: list[int], received: list[int], **kw: object
) -> Report:
    done = bool(kw.get("done", False))
    t = float(kw.get("next_s", 1.0))  # type: ignore[arg-type]
    return Report(who, seq, step, done, t, tuple(sent), tuple(received))


@given(
    who=st.integers(0, 60),
    seq=st.integers(0, 2**32 - 1),
    step=st.integers(-1, 2**31 - 1),
    done=st.booleans(),
    next_s=st.one_of(st.just(math.inf), st.floats(-1e9, 1e9)),
    counts=st.lists(st.tuples(st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1)), max_size=60),
)
def test_messages_round_trip(
    who: int, seq: int, step: int, done: bool, next_s: float, counts: list[tuple[int, int]]
) -> None:
    r = Report(
        who, seq, step, done, next_s, tuple(c[0] for c in counts), tuple(c[1] for c in counts)
    )
    assert lockstep.decode(lockstep.encode(r, AUTH, seq), AUTH) == (r, seq)
    g = Grant(max(step, 0), next_s)
    assert lockstep.decode(lockstep.encode(g, AUTH, 7), AUTH) == (g, 7)
    fin = Finish(max(step, 0))
    assert lockstep.decode(lockstep.encode(fin, AUTH, 2**64 - 1), AUTH) == (fin, 2**64 - 1)


def _seal(kind: int, body: bytes, auth: Auth = AUTH) -> bytes:
    """A well-tagged message of any ``kind`` and ``body`` (what a buggy sender makes)."""
    head = lockstep.MAGIC + bytes([kind]) + auth.nonce + (1).to_bytes(8, "little")
    return head + body + auth.tag(head + body)


def test_bad_messages_are_named() -> None:
    data = lockstep.encode(_report(1, 1, 0, [0, 1], [2, 3]), AUTH, 1)
    with pytest.raises(RejectedError, match=r"forged: .* under another key, or altered"):
        lockstep.decode(data[:-3], AUTH)
    with pytest.raises(RejectedError, match="malformed: not a lockstep message"):
        lockstep.decode(b"\xfd\x09\x00", AUTH)  # a MAVLink 2 frame's start
    with pytest.raises(RejectedError, match="malformed: unknown lockstep message kind 9"):
        lockstep.decode(_seal(9, bytes(12)), AUTH)
    with pytest.raises(RejectedError, match=r"malformed: truncated lockstep message .kind 2"):
        lockstep.decode(_seal(2, data[30:-20]), AUTH)
    other = Auth.for_run(bytes(16))
    with pytest.raises(RejectedError, match=r"other run: lockstep message .kind 2. of another run"):
        lockstep.decode(lockstep.encode(_report(1, 1, 0, [0, 1], [2, 3]), other, 1), AUTH)
    keyed = Auth.for_run(AUTH.nonce, b"k" * 32)  # the run's token, but not its key
    with pytest.raises(RejectedError, match="forged"):
        lockstep.decode(lockstep.encode(_report(1, 1, 0, [0, 1], [2, 3]), AUTH, 1), keyed)
    with pytest.raises(ValueError, match="sent has 2 counts, received 1"):
        lockstep.encode(Report(0, 1, 0, False, 0.0, (0, 0), (0,)), AUTH, 1)
    clock = LockstepClock(2, 0.1)
    with pytest.raises(
        RejectedError, match="out of layout: report from process 2 with 2 counts; this run has 2"
    ):
        clock.report(_report(2, 1, -1, [0, 0], [0, 0]))
    with pytest.raises(ValueError, match="window_s"):
        LockstepClock(2, 0.0)


def test_the_clock_waits_for_every_report_and_every_datagram() -> None:
    clock = LockstepClock(3, 0.1)
    assert clock.report(_report(0, 1, -1, [0, 0, 0], [0, 0, 0], next_s=0.3)) is None
    assert clock.report(_report(1, 1, -1, [0, 0, 0], [0, 0, 0], next_s=0.02)) is None
    grant = clock.report(_report(2, 1, -1, [0, 0, 0], [0, 0, 0], next_s=0.04))
    # the window: from the earliest timer, one frame, short of its end
    assert grant == Grant(0, pytest.approx(0.12 - EDGE_S, abs=1e-12))
    # 1 sent two datagrams to 2; 2 has seen one: no grant, and the clock says why
    clock.report(_report(0, 2, 0, [0, 0, 0], [0, 0, 0], next_s=0.3))
    clock.report(_report(1, 2, 0, [0, 0, 2], [0, 0, 0], next_s=0.12))
    assert clock.report(_report(2, 2, 0, [0, 0, 0], [0, 1, 0], next_s=0.14)) is None
    assert clock.waiting_for() == ["process 2: received 1 of 2 from 1"]
    # an old report arriving late changes nothing
    assert clock.report(_report(2, 1, -1, [0, 0, 0], [0, 0, 0], next_s=0.04)) is None
    assert clock.current() == grant
    nxt = clock.report(_report(2, 3, 0, [0, 0, 0], [0, 2, 0], next_s=0.14))
    assert nxt == Grant(1, pytest.approx(0.22 - EDGE_S, abs=1e-12))
    counts = {0: ([0, 0, 0], [0, 0, 0]), 1: ([0, 0, 2], [0, 0, 0]), 2: ([0, 0, 0], [0, 2, 0])}
    for who, (sent, received) in counts.items():
        out = clock.report(_report(who, 9, 1, sent, received, done=True, next_s=math.inf))
    assert out == Finish(1) and clock.finished and clock.current() == Finish(1)


CLOCK: Address = ("127.0.0.1", 14901)
#: where an attacker on the host sends from: no address of the run's layout
ATTACKER: Address = ("127.0.0.1", 40000)

#: an attacker: given the run's state, datagrams (destination index or -1 for the clock,
#: source address, bytes) to slip into the control traffic now
Attack = collections.abc.Callable[["_Run"], list[tuple[int, Address, bytes]]]


class _Run:
    """The nodes of a run under the clock, all as datagrams, on a slow shuffling network."""

    def __init__(self, opts: SimulateOptions, auth: Auth = AUTH) -> None:
        self.net, self.ground, _ = build_network(opts)
        scenario = opts.load_scenario()
        self.addrs = participants(Peers.layout(scenario.sysids))
        self.by_addr = {a: i for i, a in self.addrs.items()}
        frame_s = scenario.tdma.frame_ms / 1000.0
        self.nodes = {
            i: LockstepNode(
                self.net.nodes[a],
                i,
                self.addrs,
                opts.start_s,
                auth=auth,
                clock=CLOCK,
                window_s=frame_s,
            )
            for i, a in self.addrs.items()
        }
        self.clock = LockstepClock(len(self.addrs), frame_s)
        self.desk = ClockDesk(self.clock, self.addrs, auth)
        #: every control datagram that went by: (destination, source, bytes)
        self.heard: list[tuple[int, Address, bytes]] = []


def _lockstep_in_memory(
    opts: SimulateOptions, run_dir: Path, seed: int, attack: Attack | None = None
) -> tuple[dict[str, object], _Run]:
    """The nodes of ``opts`` under the clock, on a network that holds every datagram
    and report for a random while (each pair's datagrams in order, as loopback);
    ``attack`` adds its datagrams to the control traffic at every turn."""
    run = _Run(opts)
    rng = random.Random(seed)
    data: dict[tuple[int, Address], collections.deque[bytes]] = collections.defaultdict(
        collections.deque
    )
    #: (destination index, -1 the clock; source address; datagram)
    control: collections.deque[tuple[int, Address, bytes]] = collections.deque()

    def out(i: int, sent: list[tuple[Address, bytes]]) -> None:
        for dest, d in sent:
            if dest in run.by_addr:
                data[(i, dest)].append(d)
        control.append((-1, run.addrs[i], run.nodes[i].report_datagram()))

    control.extend((-1, run.addrs[i], node.report_datagram()) for i, node in run.nodes.items())
    with GroundService(run.ground, run_dir, RunLayout.of(opts).record, plots=False) as service:
        for _ in range(10_000_000):
            if run.clock.finished and not control:
                break
            if attack is not None:
                control.extend(attack(run))
            pairs = [k for k, q in data.items() if q]
            if pairs and (not control or rng.random() < 0.7):
                src, dest = rng.choice(pairs)
                j = run.by_addr[dest]
                run.nodes[j].receive_datagram(data[(src, dest)].popleft(), run.addrs[src])
                out(j, run.nodes[j].datagrams_to_send())
            elif control:
                # reports and grants reach their ends out of order with each other
                k = rng.randrange(len(control))
                dest_i, src_addr, datagram = control[k]
                del control[k]
                run.heard.append((dest_i, src_addr, datagram))
                if dest_i < 0:
                    for to, answer in run.desk.receive(datagram, src_addr):
                        control.append((run.by_addr[to], CLOCK, answer))
                    continue
                node = run.nodes[dest_i]
                msg = node.control(datagram, src_addr)
                if isinstance(msg, Grant) and msg.step == node.step + 1:
                    out(dest_i, node.run_step(msg) + node.datagrams_to_send())
                elif isinstance(msg, Grant):
                    control.append((-1, run.addrs[dest_i], node.report_datagram()))
            else:
                break  # nothing in flight and no finish: stalled
            service.pump(run.nodes[0].now_s)
        return service.finish(), run


@pytest.mark.slow
@pytest.mark.parametrize(
    ("scenario", "duration"),
    [(SCENARIOS / "paper.toml", 20.0), (SCENARIOS / "two-way-ekf.toml", 10.0)],
)
def test_lockstep_gives_the_paced_digest_on_any_interleaving(
    tmp_path: Path, scenario: Path, duration: float
) -> None:
    """The same digest as the in-memory run (which is the paced run's), none lost,
    whatever the order the network delivers in: one-way and two-way ranging."""
    opts = SimulateOptions(scenario=scenario, duration_s=duration, k=0.5, model="white")
    expected = simulate(
        SimulateOptions(**{**opts.__dict__, "run_dir": tmp_path / "mem"}), plots=False
    )
    for seed in range(2):
        s, run = _lockstep_in_memory(opts, tmp_path / f"lockstep{seed}", seed)
        assert run.clock.finished and not run.desk.rejected
        assert s["digest"] == expected["digest"]
        assert s["lost_slots"] == 0 and s["frames"] == expected["frames"]
        assert s["availability"] == expected["availability"]


def _attacker(seed: int) -> tuple[Attack, collections.Counter[str]]:
    """A process on the host that hears every lockstep datagram and sends what it likes
    without the run's token: forgeries, replays, bit flips, another run's messages,
    from its own address and from the run's (spoofed). Returns it and what it sent."""
    rng = random.Random(seed)
    other = Auth.for_run(bytes(16))
    wrong = Auth(b"\x01" * 32, AUTH.nonce)  # the nonce heard on the air, a guessed key
    sent: collections.Counter[str] = collections.Counter()

    def attack(run: _Run) -> list[tuple[int, Address, bytes]]:  # noqa: PLR0911
        if rng.random() > 0.05 or not run.heard:
            return []
        i = rng.choice(sorted(run.nodes))
        node = run.nodes[i]
        kind = rng.choice(["grant", "done", "finish", "replay", "flip", "other run", "seq"])
        sent[kind] += 1
        n = len(run.nodes)
        if kind == "grant":  # a grant far ahead, as the clock, under a guessed key
            g = Grant(node.step + 1, node.now_s + 1e6)
            return [(i, CLOCK, lockstep.encode(g, wrong, 2**40))]
        if kind == "done":  # every process done, to the clock, from the run's addresses
            done = [
                Report(j, 2**31, run.clock.step, True, math.inf, (0,) * n, (0,) * n)
                for j in run.nodes
            ]
            return [(-1, run.addrs[r.who], lockstep.encode(r, wrong, 2**40)) for r in done]
        if kind == "finish":
            return [(j, CLOCK, lockstep.encode(Finish(0), wrong, 2**40)) for j in run.nodes]
        if kind == "seq":  # one report with seq 0xFFFFFFFF, from the attacker's own port
            r = Report(i, 2**32 - 1, run.clock.step, False, 0.0, (0,) * n, (0,) * n)
            return [(-1, ATTACKER, lockstep.encode(r, AUTH, 2**40))]
        dest, src, data = rng.choice(run.heard)
        if kind == "replay":
            return [(dest, src, data)]
        if kind == "flip":
            b = bytearray(data)
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            return [(dest, src, bytes(b))]
        try:  # another run's clock and processes (what it heard was real, or its own)
            msg, _ = lockstep.decode(data, AUTH)
        except RejectedError:
            return []
        return [(dest, src, lockstep.encode(msg, other, 2**40))]

    return attack, sent


@pytest.mark.slow
def test_no_forged_replayed_or_altered_lockstep_message_moves_a_run(tmp_path: Path) -> None:
    """An attacker on the host (issue 19: forged grants, done reports and finishes, a
    seq of 0xFFFFFFFF, replays, bit flips, another run's traffic) gets every message
    counted and refused; the run ends where it should, with the unattacked digest."""
    opts = SimulateOptions(scenario=SCENARIOS / "paper.toml", duration_s=10.0, k=0.5)
    expected, _ = _lockstep_in_memory(opts, tmp_path / "clean", 0)
    attack, sent = _attacker(1)
    s, run = _lockstep_in_memory(opts, tmp_path / "attacked", 0, attack)
    assert set(sent) == {"grant", "done", "finish", "replay", "flip", "other run", "seq"}
    assert run.clock.finished and run.clock.step > 0
    assert s["digest"] == expected["digest"] and s["lost_slots"] == 0
    assert s["frames"] == expected["frames"] == 100
    refused = collections.Counter(run.desk.rejected)
    for node in run.nodes.values():
        refused.update(node.rejected)
    assert {"forged", "replayed", "other run", "out of layout"} <= set(refused)
    assert sum(refused.values()) >= sum(sent.values())


def test_a_key_holder_out_of_bounds_is_refused_too() -> None:
    """Bounds hold even under the right key (a bug, not an attacker): no report of a
    step not granted, no seq leap, no counts going back; no grant beyond one window,
    no finish of a step not finished."""
    clock = LockstepClock(2, 0.1)
    clock.report(_report(0, 1, -1, [0, 0], [0, 0], next_s=0.0))
    with pytest.raises(RejectedError, match=r"out of bounds: .*step 3, but the clock has granted"):
        clock.report(_report(1, 1, 3, [0, 0], [0, 0]))
    with pytest.raises(RejectedError, match="seq 4294967295 leaps from 1"):
        clock.report(_report(0, 2**32 - 1, -1, [0, 0], [0, 0]))
    assert clock.report(_report(1, 1, -1, [0, 0], [0, 0], next_s=0.0)) == Grant(
        0, pytest.approx(0.1 - EDGE_S)
    )
    clock.report(_report(0, 2, 0, [0, 3], [0, 0], next_s=0.1))
    with pytest.raises(RejectedError, match="counts lower than its last report's"):
        clock.report(_report(0, 3, 0, [0, 2], [0, 0], next_s=0.1))
    with pytest.raises(RejectedError, match="a next timer that is NaN"):
        clock.report(_report(1, 2, 0, [0, 0], [3, 0], next_s=math.nan))

    opts = SimulateOptions(scenario=SCENARIOS / "paper.toml", duration_s=1.0)
    run = _Run(opts)
    node = run.nodes[1]
    t = node.node.next_timer()
    assert t is not None
    seal = ClockDesk(LockstepClock(len(run.nodes), 0.1), run.addrs, AUTH).seal
    assert node.control(seal(Grant(0, t + 0.1 + 0.5 * EDGE_S)), CLOCK) == Grant(
        0, t + 0.1 + 0.5 * EDGE_S
    )
    assert node.control(seal(Grant(0, t + 0.2)), CLOCK) is None  # more than a window on
    assert node.control(seal(Grant(1, t + 0.2)), CLOCK) is None  # step 0 not run yet
    node.run_step(Grant(0, t + 0.1))
    assert node.control(seal(Grant(1, t + 5.0)), CLOCK) is None
    assert node.control(seal(Grant(3, t + 0.15)), CLOCK) is None
    assert node.control(seal(Finish(0)), CLOCK) is None  # it is not done
    assert node.control(seal(Grant(1, t + 0.15)), ATTACKER) is None
    assert node.rejected == {"out of bounds": 5, "out of layout": 1}


def test_run_auth_needs_the_key_when_there_is_one() -> None:
    token = bytes(range(16))
    assert run_auth(token, None, "x") == Auth.for_run(token)
    assert run_auth(token, b"k" * 32, "x").key != Auth.for_run(token).key
    # no handshake: the fingerprint stands in (the same for every process of the run)
    assert run_auth(None, None, "fp") == run_auth(None, None, "fp") != run_auth(None, None, "f")


def test_a_clock_that_hears_nobody_gives_up_naming_what_it_waited_for() -> None:
    """Issue 19: a forged Finish made the UAVs exit and left `tsitl up` hanging on the
    clock; the clock now ends on its own silence, saying what it waited for."""
    import asyncio
    import socket

    from emulator.runtime.shells.lockstep import LockstepError, serve_clock

    peers = Peers.layout((1, 2, 3), 30000)
    peers = Peers(peers.uavs, peers.ground, peers.outputs, CLOCK)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))

    async def run() -> None:
        await serve_clock(sock, peers, 0.1, auth=AUTH, silence_s=0.3)

    with pytest.raises(
        LockstepError,
        match=r"no report from any process for 0 s at step -1 \(waiting for: process 0: no report",
    ):
        asyncio.run(run())
