"""The processes of a run: `tsitl uav` and `tsitl ground` (`tsitl up` starts them all:
emulator.processes.up).

Ports (all moved by one ``--base-port B``, default 14600, and by
``--instance I``, 1000 I): UAV sysid N listens on UDP B + N
(14601..14605), the ground on B + 300 (14900); see :mod:`protocol.ports`.
The ground forwards the UAVs' MAVLink to every ``--out HOST:PORT`` (default
127.0.0.1:14550 + I).

"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import signal
import socket
import sys
import time
from typing import Any

from emulator.node import LeaderNode
from emulator.plan.scenario import Scenario
from emulator.processes.counters import counters
from emulator.processes.profiling import profiled
from emulator.runtime.lifetime import (
    die_with_parent,
)
from emulator.runtime.run.layout import RunLayout
from emulator.runtime.run.options import (
    GroundOptions,
    RunOptions,
    UavOptions,
)
from emulator.runtime.run.rundir import claim
from emulator.runtime.shells import eventloop
from emulator.runtime.shells.lockstep import run_auth, serve_clock, serve_lockstep, uav_index
from emulator.runtime.shells.shell import ShellStats, bind_udp, serve
from emulator.runtime.shells.sync import run_token, synchronise
from emulator.view.show import flight_scene
from ground.core.node import GroundConfig, GroundNode
from ground.core.store import RunRecord, unfinished_run
from ground.outputs.report import write_summary
from ground.outputs.view import LiveView
from ground.service import GroundService
from protocol.dialect import Dialect, load_dialect
from protocol.lockstep import Auth
from protocol.ports import Address, Peers, clock_port, ground_port, uav_port
from protocol.signing import wall_10us

__all__ = ["resolve", "run_ground", "run_uav"]

log = logging.getLogger(__name__)


def resolve(peers: Peers) -> Peers:
    """The same peers with every host name looked up once, before the run."""

    def one(addr: Address) -> Address:
        return socket.gethostbyname(addr[0]), addr[1]

    uavs = {s: one(a) for s, a in peers.uavs.items()}
    clock = None if peers.clock is None else one(peers.clock)
    return Peers(uavs, one(peers.ground), tuple(one(a) for a in peers.outputs), clock)


def _bind(opts: RunOptions, port: int, who: str) -> socket.socket:
    """The role's socket; a port in use is an error naming it and the flag that moves it."""
    try:
        return bind_udp((opts.bind, port))
    except OSError as exc:
        raise OSError(
            exc.errno,
            f"cannot bind UDP {opts.bind}:{port} for {who}: {exc.strerror}; "
            f"--base-port or --instance moves every port of the run (now base {opts.ports_base})",
        ) from None


def _auth(opts: RunOptions, layout: RunLayout) -> Auth:
    """The run's lockstep authentication (after the handshake: its token)."""
    token = None if opts.sync_dir is None else run_token(opts.sync_dir)
    fingerprint = json.dumps(opts.fingerprint(layout.scenario), sort_keys=True)
    return run_auth(token, layout.signing_key, fingerprint)


def _install_signals(stop: asyncio.Event) -> None:
    """The first SIGINT, SIGTERM or SIGHUP stops the process; any after it are ignored to the
    end (a second Ctrl-C reaches every process of the group: it must not interrupt one that
    is closing, where asyncio would give SIGINT back to Python's KeyboardInterrupt)."""
    loop = asyncio.get_running_loop()
    signals = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def first() -> None:
        stop.set()
        for sig in signals:
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.remove_signal_handler(sig)  # then the loop's close leaves it ignored
                signal.signal(sig, signal.SIG_IGN)

    for sig in signals:
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, first)


async def _epoch(
    opts: RunOptions, name: str, scenario: Scenario, gconf: GroundConfig
) -> float | None:
    """The run's epoch: given (a restart joins the running flight), else by the handshake."""
    if opts.epoch is not None or opts.sync_dir is None:
        return opts.epoch
    return await synchronise(
        opts.sync_dir, name, opts.fingerprint(scenario), run_wall_s=opts.run_wall_s(gconf)
    )


async def _uav_main(opts: UavOptions) -> int:
    layout = RunLayout.of(opts)
    scenario, config = layout.scenario, layout.nodes[opts.sysid]
    dialect = load_dialect()
    port = uav_port(opts.ports_base, opts.sysid)
    # bound before it says it is ready: nothing sent to it after the start is lost
    sock = _bind(opts, port, f"uav {opts.sysid}")
    node = layout.uav(opts.sysid, dialect, layout.signing(wall_10us(), wall_10us))
    epoch = await _epoch(opts, f"uav{opts.sysid}", scenario, layout.ground)
    node.peers = resolve(node.peers)  # every peer is up now (compose: its name resolves)
    stop = asyncio.Event()
    _install_signals(stop)
    role = "leader" if config.is_leader else "member"
    log.info("uav %d (%s) on %s:%d, frames %s", opts.sysid, role, opts.bind, port, node.frames)
    cpu_at_start = time.process_time()  # what the flight costs, without the imports and set-up
    stats: ShellStats
    if opts.is_lockstep(scenario):
        me = uav_index(node.peers, opts.sysid)
        stats = await serve_lockstep(
            node,
            sock=sock,
            me=me,
            peers=node.peers,
            auth=_auth(opts, layout),
            window_s=layout.ground.frame_s,
            shutdown=stop,
            start_s=opts.start_s,
        )
    else:
        stats = await serve(node, sock=sock, timebase=opts.timebase(epoch), shutdown=stop)
    counted = counters(node, stats)
    if opts.counters_file is not None:
        write_summary(counted, opts.counters_file)
    extra = ""
    if isinstance(node, LeaderNode):
        extra = f", fixes {node.fixes}, late beacons {node.late}, early {node.early}"
    log.info("uav %d done: sent %d, received %d%s", opts.sysid, stats.sent, stats.received, extra)
    print(
        f"uav {opts.sysid} ({role}): sent {stats.sent}, received {stats.received}, "
        f"malformed {node.decoder.stats.malformed}{extra}, timer calls {stats.timer_calls}, "
        f"cpu {time.process_time():.2f} s, {time.process_time() - cpu_at_start:.2f} s flying",
        file=sys.stderr,
    )
    return 0


def _loop(opts: RunOptions) -> eventloop.EventLoop:
    """``--loop``, where ``auto`` is uvloop in lockstep and asyncio's loop when paced.

    Measured (docs/BENCHMARKS.md): in lockstep uvloop takes 3.7 % less CPU; paced
    at 25, its timers (whole milliseconds, libuv's) made the fix latency p99 49.7 ms
    against asyncio's 8.5 ms, where a slot is 0.8 ms of wall time.
    """
    if opts.loop != "auto":
        return opts.loop
    return "auto" if opts.is_lockstep(opts.load_scenario()) else "asyncio"


def run_uav(opts: UavOptions) -> int:
    """One UAV process until its last frame (or a signal)."""
    die_with_parent()
    with profiled(opts.profile_dir, f"uav{opts.sysid}"):
        return eventloop.run(_uav_main(opts), _loop(opts))


async def _ground_main(opts: GroundOptions) -> dict[str, Any]:
    layout = RunLayout.of(opts)
    scenario, gconf = layout.scenario, layout.ground
    dialect = load_dialect()  # before the clock starts
    record = layout.record
    earlier = None if opts.run_dir is None else unfinished_run(opts.run_dir / "metrics.sqlite")
    resume = earlier is not None and earlier.same_run(record) and not opts.overwrite
    if resume:
        assert opts.run_dir is not None
        run_dir = opts.run_dir  # a restarted ground: reopen the run, keep every row
    else:
        run_dir = claim(opts.run_dir, overwrite=opts.overwrite, results_only=True)
    sock = _bind(opts, ground_port(opts.ports_base), "the ground")
    lockstep = opts.is_lockstep(scenario)
    clock_sock = (
        _bind(opts, clock_port(opts.ports_base), "the lockstep clock") if lockstep else None
    )
    node = layout.ground_node(dialect, layout.signing(wall_10us(), wall_10us))
    epoch = await _epoch(opts, "ground", scenario, gconf)
    node.peers = resolve(node.peers)
    timebase = opts.timebase(epoch)
    stop = asyncio.Event()
    _install_signals(stop)
    service = GroundService(
        node,
        run_dir,
        record,
        progress=opts.progress,
        resume_at_s=timebase.sim(time.time()) if resume else None,
        on_failure=stop.set,  # a full disk ends the run: one error naming the file
        view=None if opts.view_url is None else _live_view(opts.view_url, layout, dialect, record),
    )
    with service:
        extra: dict[str, Any] = {}
        try:
            if clock_sock is not None:  # lockstep: the clock beside the ground's own node
                extra["lockstep"] = await _lockstep_ground(
                    opts, layout, node, clock_sock, sock, stop, service
                )
            else:
                await serve(
                    node,
                    sock=sock,
                    timebase=timebase,
                    shutdown=stop,
                    on_idle=lambda: service.pump(timebase.sim(time.time())),
                )
        finally:
            # lockstep has no wall clock: its run ends where the ground's sim time got to
            end_s = None if clock_sock else timebase.sim(time.time())
            summary = service.finish(end_s, extra=extra)
    return summary


def _live_view(url: str, layout: RunLayout, dialect: Dialect, record: RunRecord) -> LiveView:
    """The ground's live view: its scene, sent to the Rerun viewer at ``url``."""
    from ground.outputs.rerun_view import RerunView  # rerun-sdk: only with a view

    scene = flight_scene(
        layout.flight, dialect, layout.ground.members, layout.scenario.faults, record.start_s
    )
    rid = f"{layout.scenario.name}-seed{record.seed}-{time.strftime('%Y%m%dT%H%M%S')}"
    return LiveView(scene, RerunView.connect(url, scene.sysids, recording_id=rid))


async def _lockstep_ground(
    opts: GroundOptions,
    layout: RunLayout,
    node: GroundNode,
    clock_sock: socket.socket,
    sock: socket.socket,
    stop: asyncio.Event,
    service: GroundService,
) -> dict[str, Any]:
    """The clock and the ground's own node, under it; what each refused.

    The clock ending (the run over, or every process silent) ends the ground's
    node too; a clock that gave up raises its LockstepError here.
    """
    auth = _auth(opts, layout)
    clock = asyncio.ensure_future(
        serve_clock(clock_sock, node.peers, layout.ground.frame_s, auth=auth, shutdown=stop)
    )
    clock.add_done_callback(lambda _: stop.set())
    try:
        mine = await serve_lockstep(
            node,
            sock=sock,
            me=0,
            peers=node.peers,
            auth=auth,
            window_s=layout.ground.frame_s,
            shutdown=stop,
            on_idle=service.pump,
            start_s=opts.start_s,
        )
    finally:
        stop.set()
        ended = await clock
    return {
        "finished": ended.finished,
        "steps": ended.steps,
        "reports": ended.reports,
        "rejected_by_clock": ended.rejected,
        "rejected_by_ground": mine.rejected,
    }


def run_ground(opts: GroundOptions) -> dict[str, Any]:
    """The ground process until the run ends (or a signal); returns the summary."""
    die_with_parent()
    with profiled(opts.profile_dir, "ground"):
        return eventloop.run(_ground_main(opts), _loop(opts))
