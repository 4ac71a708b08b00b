"""Lockstep: the protocol, the clock, and the nodes under it on a slow, shuffling network."""

from __future__ import annotations

import collections
import math
import random
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from emulator.plan.scenario import DEFAULT_SCENARIO
from emulator.runtime.lockstep import LockstepNode, participants
from emulator.runtime.options import SimulateOptions
from emulator.runtime.simulate import build_network, simulate
from ground.service import GroundService
from protocol import lockstep
from protocol.lockstep import EDGE_S, Finish, Grant, LockstepClock, Report
from protocol.ports import Address, Peers

SCENARIOS = Path(DEFAULT_SCENARIO).parent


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
    assert lockstep.decode(lockstep.encode(r)) == r
    g = Grant(max(step, 0), next_s)
    assert lockstep.decode(lockstep.encode(g)) == g
    assert lockstep.decode(lockstep.encode(Finish(max(step, 0)))) == Finish(max(step, 0))


def test_bad_messages_are_named() -> None:
    data = lockstep.encode(_report(1, 1, 0, [0, 1], [2, 3]))
    with pytest.raises(ValueError, match="truncated lockstep message"):
        lockstep.decode(data[:-3])
    with pytest.raises(ValueError, match="not a lockstep message"):
        lockstep.decode(b"\xfd\x09\x00")  # a MAVLink 2 frame's start
    with pytest.raises(ValueError, match="unknown lockstep message kind 9"):
        lockstep.decode(lockstep.MAGIC + b"\x09" + bytes(12))
    with pytest.raises(ValueError, match="sent has 2 counts, received 1"):
        lockstep.encode(Report(0, 1, 0, False, 0.0, (0, 0), (0,)))
    clock = LockstepClock(2, 0.1)
    with pytest.raises(ValueError, match="report from process 2 with 2 counts; this run has 2"):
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


def _lockstep_in_memory(opts: SimulateOptions, run_dir: Path, seed: int) -> dict[str, object]:
    """The nodes of ``opts`` under the clock, on a network that holds every datagram
    and report for a random while (each pair's datagrams in order, as loopback)."""
    net, ground = build_network(opts)
    scenario = opts.load_scenario()
    addrs = participants(Peers.plan(scenario.sysids))
    by_addr = {a: i for i, a in addrs.items()}
    nodes = {i: LockstepNode(net.nodes[a], i, addrs, opts.start_s) for i, a in addrs.items()}
    clock = LockstepClock(len(addrs), scenario.tdma.frame_ms / 1000.0)
    rng = random.Random(seed)
    data: dict[tuple[int, Address], collections.deque[bytes]] = collections.defaultdict(
        collections.deque
    )
    control: collections.deque[Report | tuple[int, Grant]] = collections.deque()

    def out(i: int, sent: list[tuple[Address, bytes]]) -> None:
        for dest, d in sent:
            if dest in by_addr:
                data[(i, dest)].append(d)
        control.append(nodes[i].report())

    control.extend(node.report() for node in nodes.values())
    with GroundService(ground, run_dir, opts.record(scenario), plots=False) as service:
        for _ in range(10_000_000):
            if clock.finished:
                break
            pairs = [k for k, q in data.items() if q]
            if pairs and (not control or rng.random() < 0.7):
                src, dest = rng.choice(pairs)
                j = by_addr[dest]
                nodes[j].receive_datagram(data[(src, dest)].popleft(), addrs[src])
                out(j, nodes[j].datagrams_to_send())
            else:
                # reports and grants reach their ends out of order with each other
                k = rng.randrange(len(control))
                msg = control[k]
                del control[k]
                if isinstance(msg, Report):
                    answer = clock.report(msg)
                    if isinstance(answer, Grant):
                        control.extend((i, answer) for i in nodes)
                else:
                    i, grant = msg
                    out(i, nodes[i].run_step(grant) + nodes[i].datagrams_to_send())
            service.pump(nodes[0].now_s)
        assert clock.finished
        return service.finish()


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
        s = _lockstep_in_memory(opts, tmp_path / f"lockstep{seed}", seed)
        assert s["digest"] == expected["digest"]
        assert s["lost_slots"] == 0 and s["frames"] == expected["frames"]
        assert s["availability"] == expected["availability"]
