"""Processes: `tsitl uav`, `tsitl ground`, and `tsitl up`, which starts them all.

Ports (all moved by one ``--base-port B``, default 14600, and by
``--instance I``, 1000 I): UAV sysid N listens on UDP B + N
(14601..14605), the ground on B + 300 (14900); see :mod:`protocol.ports`.
The ground forwards the UAVs' MAVLink to every ``--out HOST:PORT`` (default
127.0.0.1:14550 + I).

`tsitl up` writes the run's options once, to RUN_DIR/run.toml, and starts
every child with ``--config RUN_DIR/run.toml``: one declaration of each
option, no flags rebuilt from values.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from emulator.node import LeaderNode
from emulator.plan.scenario import Scenario
from emulator.processes.counters import counters, merge_counters
from emulator.processes.mavproxy import MavProxyLaunch, find_mavproxy
from emulator.processes.profiling import profiled
from emulator.processes.supervisor import Child, Supervisor
from emulator.runtime.lifetime import (
    PARENT_ENV,
    Interrupted,
    death_signal,
    die_with_parent,
    signals_interrupt,
    stopping,
    terminate,
)
from emulator.runtime.run.flags import write_options
from emulator.runtime.run.layout import RunLayout
from emulator.runtime.run.options import (
    GroundOptions,
    RunOptions,
    UavOptions,
    UpOptions,
)
from emulator.runtime.run.rundir import claim
from emulator.runtime.shells import eventloop
from emulator.runtime.shells.lockstep import run_auth, serve_clock, serve_lockstep, uav_index
from emulator.runtime.shells.shell import ShellStats, bind_udp, serve
from emulator.runtime.shells.sync import reset, run_token, synchronise
from emulator.view.show import flight_scene
from emulator.view.viewer import ViewServer
from ground.core.node import GroundConfig, GroundNode
from ground.core.store import RunRecord, unfinished_run
from ground.outputs.report import write_summary
from ground.outputs.view import LiveView
from ground.service import GroundService
from protocol.dialect import Dialect, load_dialect
from protocol.lockstep import Auth
from protocol.ports import Address, Peers, clock_port, ground_port, uav_port
from protocol.signing import new_key_file, wall_10us

__all__ = ["resolve", "run_ground", "run_uav", "up"]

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


def _check_signing(opts: UpOptions, scenario: Scenario) -> str | None:
    """The key file the run names (--signing-key, the scenario's), if any; an error for
    --no-signing with one."""
    named = opts.signing_key_file or scenario.security.signing_key_file
    if named is not None and not opts.sign:
        where = "--signing-key" if opts.signing_key_file else "the scenario"
        raise ValueError(
            f"--no-signing, but the run has a signing key ({named}, from {where}): "
            "give one or the other"
        )
    return None if named is None else str(named)


#: a paced run longer than this in wall seconds says how to make it shorter
LONG_WAIT_S = 120.0
LOCKSTEP_PACE = "in lockstep (as fast as the processes go)"


def _pace(speedup: float, sim_s: float) -> str:
    """How long a paced run will take, and how to make it shorter when that is long."""
    wall_s = sim_s / speedup
    pace = f"at speedup {speedup:g} (~{wall_s:.0f} s after start-up"
    if wall_s > LONG_WAIT_S:  # the whole flight at speedup 1 is 19 minutes
        pace += f", {wall_s / 60:.0f} min: --lockstep or --duration S for less"
    return pace + ")"


def up(opts: UpOptions, *, verbose: bool = False) -> int:
    """Start the UAV processes and the ground, wait for them, report; returns the exit code."""
    scenario = opts.load_scenario()
    if opts.is_lockstep(scenario) and opts.restart_on_failure:
        where = "--lockstep" if opts.lockstep else f"{opts.scenario}: [run] lockstep"
        raise ValueError(
            f"{where} and --restart-on-failure: a restarted process joins at the wall "
            "clock's frame, and a lockstep run has no wall clock; use one or the other"
        )
    named_key = _check_signing(opts, scenario)
    run_dir = claim(opts.run_dir, overwrite=opts.overwrite)
    if named_key is None and opts.sign:  # signed by default, with a key of its own
        key = run_dir / "signing.key"
        key.unlink(missing_ok=True)
        opts = dataclasses.replace(opts, signing_key_file=new_key_file(key))
    logs = run_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    sync = run_dir / "sync"
    reset(sync)
    command = opts.command or " ".join(["tsitl", *sys.argv[1:]])
    view = _start_view(opts, run_dir) if opts.view else None
    shared = dataclasses.replace(
        opts,
        sync_dir=sync,
        epoch=None,
        command=command,
        view_url=view.url if view is not None else opts.view_url,
    )
    config = write_options(shared, run_dir / "run.toml", RunOptions)
    exe = [sys.executable, "-m", "emulator.cli"] + (["-v"] if verbose else [])
    layout = RunLayout.of(shared)  # what every process will build from run.toml: checked here
    frames = layout.leader.frames(layout.flight)
    sim_s = len(frames) * scenario.tdma.frame_ms / 1000.0
    pace = _pace(opts.speedup, sim_s) if not opts.is_lockstep(scenario) else LOCKSTEP_PACE
    print(
        f"tsitl up: {scenario.name}, {len(frames)} frames ({sim_s:.1f} s of flight) {pace}, "
        f"run dir {run_dir}",
        flush=True,
    )
    children = [
        Child(
            f"uav{s}",
            [
                *exe,
                "uav",
                "--config",
                str(config),
                "--sysid",
                str(s),
                "--counters",
                str(logs / f"uav{s}.json"),
            ],
            logs / f"uav{s}.log",
        )
        for s in scenario.sysids
    ]
    ground = [*exe, "ground", "--config", str(config), "--run-dir", str(run_dir)]
    # with MAVProxy in the terminal, the live table would write over its console
    ground.append("--progress" if opts.progress and not opts.mavproxy else "--no-progress")
    if shared.view_url is not None:
        ground += ["--view-url", shared.view_url]
    children.append(Child("ground", ground, logs / "ground.log", piped=True))
    env = {**os.environ, PARENT_ENV: str(os.getpid())}  # children die with us
    sup = Supervisor(children, env, sync)
    gcs = _start_mavproxy(shared, run_dir) if opts.mavproxy else None
    try:
        code = _fly(sup, opts, run_dir, scenario.sysids)
        if gcs is not None:
            log.info("MAVProxy ended (%s)", terminate(gcs))
            gcs = None
        if view is not None and code < SIGNALLED:
            _hold_view(view)
        return code
    finally:
        if gcs is not None:
            log.info("MAVProxy ended (%s)", terminate(gcs))
        if view is not None:
            view.stop()


def _start_mavproxy(opts: UpOptions, run_dir: Path) -> subprocess.Popen[bytes]:
    """MAVProxy on the first GCS output, in this terminal (docs/EMULATOR.md, "MAVProxy")."""
    script = find_mavproxy()
    if script is None:
        raise ValueError(
            "--mavproxy: MAVProxy is not installed here or on PATH "
            "(pip install 'telemetric-sitl[gcs]', or make test, which installs every extra)"
        )
    key = None
    if opts.sign and opts.signing_key_file is not None:
        key = Path(opts.signing_key_file).read_text().strip()
    launch = MavProxyLaunch(
        script,
        opts.outputs[0],
        run_dir,
        key_hex=key,
        console=opts.mavproxy_console,
        map=opts.mavproxy_map,
    )
    print(
        f"tsitl up: MAVProxy ({script}) on udpin:{launch.master[0]}:{launch.master[1]}", flush=True
    )
    env = {**os.environ, "MAVLINK20": "1"}
    proc = subprocess.Popen(launch.command(), env=env, cwd=run_dir, preexec_fn=death_signal())  # noqa: PLW1509
    # MAVProxy opens its tlog after its link: once the file is there it takes every
    # frame, the run's first included (its start-up takes seconds on a busy machine)
    tlog = launch.tlog
    deadline = time.monotonic() + MAVPROXY_READY_S
    while not tlog.exists():
        if proc.poll() is not None:
            raise ValueError(f"--mavproxy: MAVProxy exited with code {proc.returncode} at start")
        if time.monotonic() > deadline:
            log.warning(
                "MAVProxy opened no tlog in %.0f s; the run starts anyway", MAVPROXY_READY_S
            )
            break
        time.sleep(0.05)
    print(f"tsitl up: MAVProxy records {tlog}", flush=True)
    return proc


#: how long `up --mavproxy` waits for MAVProxy to open its link and its tlog, s
MAVPROXY_READY_S = 60.0


#: an exit code at or over this is a signal's (128 + its number)
SIGNALLED = 128


def _start_view(opts: UpOptions, run_dir: Path) -> ViewServer:
    """Rerun's viewer for ``--view`` (its files in RUN_DIR/view), or an error saying why not."""
    try:
        server = ViewServer.start(run_dir / "view", web_port=opts.view_port)
    except ImportError as exc:
        raise ValueError(f"--view: {exc}") from exc
    except RuntimeError as exc:
        raise ValueError(f"--view: {exc}") from exc
    print(f"tsitl up: the live view is at {server.page}", flush=True)
    return server


def _hold_view(view: ViewServer) -> None:
    """After the run: the view stays until Ctrl-C (or SIGTERM, SIGHUP)."""
    print(f"tsitl up: the run is over; its view stays at {view.page} until Ctrl-C", flush=True)
    with signals_interrupt():
        try:
            while view.process.poll() is None:
                time.sleep(0.2)
            print(f"tsitl up: the viewer exited ({view.process.returncode})", file=sys.stderr)
        except (KeyboardInterrupt, Interrupted):
            print("tsitl up: the view is closed", file=sys.stderr)


def _fly(sup: Supervisor, opts: UpOptions, run_dir: Path, sysids: tuple[int, ...]) -> int:
    """Start the children, wait for them, report; the exit code (128 + a signal's number)."""
    with signals_interrupt():
        try:
            sup.start()
            if not sup.release():
                return 1
            code = sup.wait(restart_on_failure=opts.restart_on_failure)
            sup.print_output()
            refused = merge_counters(run_dir, [f"uav{s}" for s in sysids])
            if refused:
                said = ", ".join(f"{k} {v}" for k, v in refused.items())
                print(f"refused: {said} (summary.json: processes)", flush=True)
            return code
        except (KeyboardInterrupt, Interrupted) as exc:
            signum = exc.signum if isinstance(exc, Interrupted) else int(signal.SIGINT)
            name = signal.Signals(signum).name
            print(f"tsitl up: {name}, stopping the processes", file=sys.stderr)
            with stopping("tsitl up"):
                sup.stop()
                sup.print_output()
            return SIGNALLED + signum
